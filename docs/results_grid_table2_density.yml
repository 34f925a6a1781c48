# The paper's Table II, block 4 (the density factor N_head of the Edge-Selector), with our three R5H15 models
# (docs/results_table2_density.md), produced by:
#   sb3-multisoc grid docs/results_grid_table2_density.yml --out docs/results_table2_density.md --n-workers 2
# (--n-workers changes the speed only, never the numbers).
title: "Table II, block 4: the density factor N_head, with our models"
description: |
  The paper's test protocol for this block: 400 episodes of at most 150 steps (37.5 s), seed 1000 (episode `k`
  uses seed `1000 + k`), ORCA humans, deterministic actions; every robot of an episode counts as one outcome.
  Rows named `paper:` quote the paper's Table II (its intrusion ratio is printed here in % like ours).

  * `MultiSoc N_head=k (ours)` is the shipped `multisoc_r5h15_nheadk`: compact MultiSoc trained on R5H15 with the
    zoo entry `R5H15-nhead2-cpu`, `R5H15-cpu` (N_head 4, the compact preset's) or `R5H15-nhead8-cpu`. The three
    differ only in N_head: the same settings, seed 0 and agent-step budget (their cards give the commands and
    curves).
  * `ORCA robot (full responsibility)` is the built-in `orca-full` controller on the same episodes.
episodes: 400
seed: 1000
max_steps: 150
models:
  MultiSoc N_head=2 (ours): multisoc_r5h15_nhead2
  MultiSoc N_head=4 (ours): multisoc_r5h15_nhead4
  MultiSoc N_head=8 (ours): multisoc_r5h15_nhead8
  ORCA robot (full responsibility): orca-full
trained_on:
  MultiSoc N_head=2 (ours): R5H15
  MultiSoc N_head=4 (ours): R5H15
  MultiSoc N_head=8 (ours): R5H15
  "paper: MultiSoc N_head=2": R5H15
  "paper: MultiSoc N_head=4": R5H15
  "paper: MultiSoc N_head=8": R5H15
conditions:
  R5H15: {robots: 5, humans: 15}
paper_rows:  # the paper's rows (sb3_multisoc/evaluation/paper.py)
  "paper: MultiSoc N_head=2": {n_head: 2}
  "paper: MultiSoc N_head=4": {n_head: 4}
  "paper: MultiSoc N_head=8": {n_head: 8}
