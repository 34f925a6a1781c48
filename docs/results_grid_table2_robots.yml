# The paper's Table II, block 1 (pure multi-agent scalability), with our models (docs/results_table2_robots.md),
# produced by:
#   sb3-multisoc grid docs/results_grid_table2_robots.yml --out docs/results_table2_robots.md --n-workers 2
# (--n-workers changes the speed only, never the numbers).
title: "Table II, block 1: robots without humans, with our models"
description: |
  The paper's test protocol: 1000 episodes of at most 150 steps (37.5 s), seed 1000 (episode `k` uses seed
  `1000 + k`), deterministic actions; every robot of an episode counts as one outcome. No humans: the robots
  start and aim at random points of the square, as in training. Rows named `paper:` quote the paper's Table II
  (its intrusion ratio is printed here in % like ours; ours counts humans only, so it is 0 without humans, while
  the paper's counts other robots too).

  * `MultiSoc (ours, R3H0)` is the shipped `multisoc_r3h0` (compact MultiSoc trained on R3H0 with the zoo entry
    `R3H0-cpu`; its card gives the command, budget and curve).
  * `MultiSoc (ours, R10H0)` is the shipped `multisoc_r10h0` (the same recipe with 10 robots, `R10H0-cpu`).
episodes: 1000
seed: 1000
max_steps: 150
models:
  MultiSoc (ours, R3H0): multisoc_r3h0
  MultiSoc (ours, R10H0): multisoc_r10h0
trained_on:
  MultiSoc (ours, R3H0): R3H0
  MultiSoc (ours, R10H0): R10H0
  "paper: MultiSoc (R3H0)": R3H0
  "paper: MultiSoc (R10H0)": R10H0
conditions:
  R3H0: {robots: 3, humans: 0}
  R10H0: {robots: 10, humans: 0}
  R20H0: {robots: 20, humans: 0}
paper_rows:  # the paper's rows (sb3_multisoc/evaluation/paper.py)
  "paper: MultiSoc (R3H0)": {}
  "paper: MultiSoc (R10H0)": {}
