# The paper's Table II (model qualification), the parts our shipped models cover (docs/results_table2.md),
# produced by:
#   sb3-multisoc grid docs/results_grid_table2.yml --out docs/results_table2.md --n-workers 2
# (--n-workers changes the speed only, never the numbers).
title: "Table II: scalability and human-policy robustness, with our models"
description: |
  The paper's test protocol: 1000 episodes of at most 150 steps (37.5 s), seed 1000 (episode `k` uses seed
  `1000 + k`), deterministic actions; every robot of an episode counts as one outcome. The models were trained
  among ORCA humans and are tested among the human policy in brackets. Rows named `paper:` quote the paper's
  Table II (its intrusion ratio is printed here in % like ours).

  * `MultiSoc (ours, R5H20)` is the shipped `multisoc_r5h20` (compact MultiSoc trained on R5H20 with the zoo
    entry `R5H20-cpu`; its card gives the command, budget and curve).
  * Block 3 (scalability) is the paper's: the R5H20-trained model tested with 1, 5 and 10 robots among 20
    humans. R6H6 adds Table I's R5H20-trained row (quoted from Table I).
  * Block 2 (human-policy robustness, R3H17 with ORCA, ORCA+SF and ORCA+FoV humans): the paper trains a model on
    R3H17 for it; ours is the R5H20 model tested on R3H17, so its rows answer the same question with a model
    trained on another setting.
  * Blocks 1 (pure multi-agent, models trained on R3H0 and R10H0) and 4 (the density factor N_head 2/4/8, three
    models trained on R5H15) have their own files: docs/results_table2_robots.md and
    docs/results_table2_density.md; block 2's R3H17 model is in docs/results_table2_humans.md. The built-in
    `orca-full` robot's rows on R1H20 and R5H20 are in Table I.
episodes: 1000
seed: 1000
max_steps: 150
models:
  MultiSoc (ours, R5H20): multisoc_r5h20
trained_on:
  MultiSoc (ours, R5H20): R5H20
  "paper: MultiSoc (R5H20)": R5H20
  "paper: MultiSoc (R3H17)": R3H17
conditions:
  R1H20: {robots: 1, humans: 20}
  R5H20: {robots: 5, humans: 20}
  R10H20: {robots: 10, humans: 20}
  R6H6: {robots: 6, humans: 6}
  R3H17: {robots: 3, humans: 17, human_policy: orca}
  R3H17 mixed: {robots: 3, humans: 17, human_policy: orca+sf}
  R3H17 fov: {robots: 3, humans: 17, human_policy: orca+fov}
paper_rows:  # the paper's rows (sb3_multisoc/evaluation/paper.py) on each condition it reports; R6H6 is Table I's
  "paper: MultiSoc (R5H20)": {}
  "paper: MultiSoc (R3H17)": {}
