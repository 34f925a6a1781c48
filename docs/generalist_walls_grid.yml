# Walled cells with 1 and 10 robots (docs/GENERALIST.md), produced by:
#   sb3-multisoc grid docs/generalist_walls_grid.yml --out docs/generalist_walls_matrix.md --n-workers 2
title: 'Walled cells with 1 and 10 robots: the general policies and orca-full'
description: 'The paper''s protocol (1000 episodes a cell, seed 1000) on the walled scenes of the matrix with 1
  and 10 robots among 10 ORCA humans: v2 (as trained: waypoints, look-ahead, wall rays), v2 with the ORCA shield,
  v1 (waypoints) and `orca-full` (waypoints).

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
  multisoc_generalist_v1:
    model: multisoc_generalist_v1
    waypoints: true
  ORCA robot (full responsibility), waypoints:
    model: orca-full
    waypoints: true
conditions:
  R1H10 doorway:
    robots: 1
    humans: 10
    scenario: doorway
  R10H10 doorway:
    robots: 10
    humans: 10
    scenario: doorway
  R1H10 random obstacles:
    robots: 1
    humans: 10
    scenes:
      scenes:
      - scenario: random_obstacles
        n_humans:
        - 10
        - 10
  R10H10 random obstacles:
    robots: 10
    humans: 10
    scenes:
      scenes:
      - scenario: random_obstacles
        n_humans:
        - 10
        - 10
