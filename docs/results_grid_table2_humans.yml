# The paper's Table II, block 2 (human-policy robustness), with our R3H17 model (docs/results_table2_humans.md),
# produced by:
#   sb3-multisoc grid docs/results_grid_table2_humans.yml --out docs/results_table2_humans.md --n-workers 2
# (--n-workers changes the speed only, never the numbers).
title: "Table II, block 2: human-policy robustness, with our R3H17 model"
description: |
  The paper's test protocol: 1000 episodes of at most 150 steps (37.5 s), seed 1000 (episode `k` uses seed
  `1000 + k`), deterministic actions; every robot of an episode counts as one outcome. The model was trained among
  ORCA humans, as the paper's, and is tested among ORCA humans, a mix of ORCA and social-force humans (ORCA+SF),
  and ORCA humans who see only 180 degrees ahead (ORCA+FoV). Rows named `paper:` quote the paper's Table II (its
  intrusion ratio is printed here in % like ours).

  * `MultiSoc (ours, R3H17)` is the shipped `multisoc_r3h17` (compact MultiSoc, zoo entry `R3H17-cpu`, started
    from `multisoc_r1h20_base`, shipped as `multisoc_r1h20` when the run started; its card gives the command,
    budget and curve).
  * `ORCA robot (full responsibility)` is the built-in `orca-full` controller on the same episodes. The R5H20
    model's rows on these conditions are in docs/results_table2.md.
episodes: 1000
seed: 1000
max_steps: 150
models:
  MultiSoc (ours, R3H17): multisoc_r3h17
  ORCA robot (full responsibility): orca-full
trained_on:
  MultiSoc (ours, R3H17): R3H17
  "paper: MultiSoc (R3H17)": R3H17
conditions:
  R3H17: {robots: 3, humans: 17, human_policy: orca}
  R3H17 mixed: {robots: 3, humans: 17, human_policy: orca+sf}
  R3H17 fov: {robots: 3, humans: 17, human_policy: orca+fov}
paper_rows:  # the paper's rows (sb3_multisoc/evaluation/paper.py)
  "paper: MultiSoc (R3H17)": {}
