# The general policy with the ORCA shield (docs/GENERALIST.md), produced by:
#   sb3-multisoc grid docs/generalist_grid_shield.yml --out docs/generalist_matrix_shield.md --n-workers 2
# The cells of docs/generalist_grid.yml on the same 1000 episodes each (its table has the unshielded model,
# the specialists and the classical robots); the shield plans every robot of a step in one compiled call: this
# grid took 31 minutes on 2 cores shared with three training runs.
title: "multisoc_generalist_v1 with the ORCA shield"
description: |
  The paper's test protocol on 1000 episodes per cell (seed 1000: episode `k` uses seed `1000 + k`, the episodes of
  docs/generalist_matrix.md, where the model without the shield, the specialists and the classical
  robots are), at most 150 steps, deterministic actions, humans that ignore the robots; every robot of an episode
  counts as one outcome. `+ shield` passes every action of `multisoc_generalist_v1` through one ORCA step of its robot
  against what it perceives and the walls of the map (`--shield orca`, full responsibility).
episodes: 1000
seed: 1000
max_steps: 150
models:
  multisoc_generalist_v1 + shield: {model: multisoc_generalist_v1, waypoints: true, shield: orca}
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
