# The general policy with and without the ORCA shield (docs/GENERALIST.md), produced by:
#   sb3-multisoc grid docs/generalist_grid_shield.yml --out docs/generalist_matrix_shield.md --n-workers 2
# The cells of docs/generalist_grid.yml on 100 episodes each (the shield costs about 0.5 s of CPU per 3-robot
# episode among walls), both rows on the same episodes.
title: "multisoc_generalist with and without the ORCA shield"
description: |
  The paper's test protocol on 100 episodes per cell (seed 1000: episode `k` uses seed `1000 + k`, the first 100 of
  the 1000 of docs/generalist_matrix.md), at most 150 steps, deterministic actions, humans that ignore the robots;
  every robot of an episode counts as one outcome. `+ shield` passes every action of `multisoc_generalist` through
  one ORCA step of its robot against what it perceives and the walls of the map (`--shield orca`, full
  responsibility); `orca-full` with waypoints is the reference.
episodes: 100
seed: 1000
max_steps: 150
models:
  multisoc_generalist: {model: multisoc_generalist, waypoints: true}
  multisoc_generalist + shield: {model: multisoc_generalist, waypoints: true, shield: orca}
  ORCA robot (full responsibility), waypoints: {model: orca-full, waypoints: true}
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
