# The oracle's column of the general policy's matrix (docs/GENERALIST.md), produced by:
#   sb3-multisoc grid docs/oracle_grid.yml --out docs/oracle_matrix.md --n-workers 1
title: The clairvoyant oracle on the general policy's cells (its limit; 100 episodes a cell)
description: '`oracle` (docs/baselines_obstacles.md) on the cells of docs/generalist_grid.yml: the first 100 of
  the matrix''s 1000 episodes (seed 1000), the same episodes. Privileged: it reads the humans'' future. Prioritised
  planning in robot index order; a strong reference, not a proof of optimality.

  '
episodes: 100
seed: 1000
max_steps: 150
models:
  oracle (clairvoyant): oracle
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
