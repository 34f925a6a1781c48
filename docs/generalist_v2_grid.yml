# The second general policy's matrix (docs/GENERALIST.md), produced by:
#   sb3-multisoc grid docs/generalist_v2_grid.yml --out docs/generalist_v2_matrix.md --n-workers 2
title: 'The second general policy: multisoc_generalist (v2) on the matrix''s cells'
description: 'The paper''s protocol on the cells of docs/generalist_grid.yml (1000 episodes a cell, seed 1000, the
  same episodes as its matrix, where v1, the specialists, `orca-full` and `sf` are). `multisoc_generalist` (v2)
  observes its waypoints with the 1.5 m look-ahead and 72 wall rays, as trained (zoo entry `generalist-v2-bc`);
  with the ORCA shield (`--shield orca`) in the second row of each cell.

  '
episodes: 1000
seed: 1000
max_steps: 150
models:
  multisoc_generalist (v2):
    model: multisoc_generalist
    env_kwargs: &id001
      robot.waypoints: true
      robot.wall_rays: 72
      robot.waypoint_look_ahead: 1.5
  multisoc_generalist (v2) + shield:
    model: multisoc_generalist
    env_kwargs: *id001
    shield: orca
conditions:
  R1H20:
    robots: 1
    humans: 20
  R5H20:
    robots: 5
    humans: 20
  R10H20:
    robots: 10
    humans: 20
  R3H17 ORCA+SF:
    robots: 3
    humans: 17
    human_policy: orca+sf
  R3H17 ORCA+FoV:
    robots: 3
    humans: 17
    human_policy: orca+fov
  R3H0:
    robots: 3
    humans: 0
  R10H0:
    robots: 10
    humans: 0
  R20H0:
    robots: 20
    humans: 0
  R3H10 square_crossing:
    robots: 3
    humans: 10
    scenario: square_crossing
  R3H10 corridor:
    robots: 3
    humans: 10
    scenario: corridor
  R3H10 doorway:
    robots: 3
    humans: 10
    scenario: doorway
  R3H10 intersection:
    robots: 3
    humans: 10
    scenario: intersection
  R3H10 random obstacles:
    robots: 3
    humans: 10
    scenes:
      scenes:
      - scenario: random_obstacles
        n_humans:
        - 10
        - 10
