# The general policy's matrix (docs/GENERALIST.md), produced by:
#   sb3-multisoc grid docs/generalist_grid.yml --out docs/generalist_matrix.md --n-workers 2
# (--n-workers changes the speed only, never the numbers). The shield's row is in generalist_grid_shield.yml, on
# the same episodes.
title: "One policy for every scene: multisoc_generalist_v1 against the specialists and the classical robots"
description: |
  The paper's test protocol on every cell: 1000 episodes of at most 150 steps, seed 1000 (episode `k` uses seed
  `1000 + k`), deterministic actions, humans that ignore the robots; every robot of an episode counts as one
  outcome. The cells are the scenes of issue 27: circle crossing among ORCA humans (R1H20, R5H20, R10H20), R3H17
  among ORCA+SF and ORCA+FoV humans, robots only (R3H0, R10H0, R20H0), the square crossing, the corridor, the doorway
  and the intersection (R3H10), and R3H10 in random obstacle layouts (a new layout every episode, drawn from its
  seed).

  * `multisoc_generalist_v1` trained over the scene distribution of the zoo entry `generalist-cpu`, with waypoints
    (`robot.waypoints`), so it is tested with them. With the ORCA shield (`--shield orca`): generalist_grid_shield.yml.
  * The specialists are the shipped models of the paper's settings, as trained (no waypoints, no obstacle label:
    blind to the walls, see docs/baselines_obstacles.md); the best of them for a cell is the cell's specialist.
  * `orca-full` and `sf` are the classical robots with waypoints, their strongest form among walls
    (docs/baselines_obstacles.md).
episodes: 1000
seed: 1000
max_steps: 150
models:
  multisoc_generalist_v1: {model: multisoc_generalist_v1, waypoints: true}
  multisoc_r1h20: multisoc_r1h20
  multisoc_r5h20: multisoc_r5h20
  multisoc_r3h17: multisoc_r3h17
  multisoc_r10h0: multisoc_r10h0
  ORCA robot (full responsibility), waypoints: {model: orca-full, waypoints: true}
  social-force robot, waypoints: {model: sf, waypoints: true}
conditions:
  R1H20: {robots: 1, humans: 20}
  R5H20: {robots: 5, humans: 20}
  R10H20: {robots: 10, humans: 20}
  R3H17 ORCA+SF: {robots: 3, humans: 17, human_policy: orca+sf}
  R3H17 ORCA+FoV: {robots: 3, humans: 17, human_policy: orca+fov}
  R3H0: {robots: 3, humans: 0}
  R10H0: {robots: 10, humans: 0}
  R20H0: {robots: 20, humans: 0}
  R3H10 square_crossing: {robots: 3, humans: 10, scenario: square_crossing}
  R3H10 corridor: {robots: 3, humans: 10, scenario: corridor}
  R3H10 doorway: {robots: 3, humans: 10, scenario: doorway}
  R3H10 intersection: {robots: 3, humans: 10, scenario: intersection}
  R3H10 random obstacles:
    robots: 3
    humans: 10
    scenes: {scenes: [{scenario: random_obstacles, n_humans: [10, 10]}]}
