# The paper's Table I with our models (docs/results_table1.md), produced by:
#   sb3-multisoc grid docs/results_grid.yml --out docs/results_table1.md --n-workers 2
# (--n-workers changes the speed only, never the numbers). About 15 minutes on 2 CPU cores.
title: "Table I: the baseline comparison, with our models"
description: |
  The paper's test protocol: 1000 episodes of at most 150 steps (37.5 s), seed 1000 (episode `k` uses seed
  `1000 + k`), ORCA humans that ignore the robots, deterministic actions; every robot of an episode counts as
  one outcome. Rows named `paper:` quote the paper's Table I (it gives no timeout rate, no minimum distance and
  no SPL; its intrusion ratio is printed here in % like ours).

  * `MultiSoc (ours)` is the shipped `multisoc_r1h20`: compact MultiSoc trained on R1H20 with the zoo entry
    `R1H20-cpu` (`multisoc_r1h20_base`, 9.0M agent-steps), then 2M agent-steps more at a learning rate of 1e-4.
    Its card, `sb3_multisoc/pretrained/multisoc_r1h20/README.md`, gives the commands, budget and curve.
    `ORCA robot (full responsibility)` is the built-in `orca-full` controller on the same episodes.
  * The R5H20-trained MultiSoc (`multisoc_r5h20`) at R1H20, R5H20 and R6H6 is in Table II's file
    (docs/results_table2.md), run on the same episodes.
  * `MultiSoc (ours), robots as humans` is the same model with the other robots labelled as humans in its
    observations (`--robots-as-humans`; at R1H20, with no other robot, it is the same row): trained with one robot,
    it has only ever seen the robot label on its own node.
  * `AttnGraph (ours)` is the shipped `attngraph_r1h20`: the AttnGraph-style policy trained exactly like
    `multisoc_r1h20` (zoo entry `R1H20-attngraph-cpu`, the same settings, seeds and fine-tuning; only the policy
    differs): the equal-budget comparison, which the paper does not make (its AttnGraph rows are, by its
    footnote 4, "a pre-trained version of the model provided by authors").
episodes: 1000
seed: 1000
max_steps: 150
models:
  MultiSoc (ours): multisoc_r1h20
  "MultiSoc (ours), robots as humans": {model: multisoc_r1h20, robots_as_humans: true}
  AttnGraph (ours): attngraph_r1h20
  ORCA robot (full responsibility): orca-full
trained_on:
  MultiSoc (ours): R1H20
  "MultiSoc (ours), robots as humans": R1H20
  AttnGraph (ours): R1H20
  "paper: AttnGraph": R1H20
  "paper: MultiSoc": R1H20
  "paper: MultiSoc (R5H20)": R5H20
conditions:
  R1H20: {robots: 1, humans: 20}
  R5H20: {robots: 5, humans: 20}
  R6H6: {robots: 6, humans: 6}
paper_rows:  # the paper's rows (sb3_multisoc/evaluation/paper.py) on each condition it reports
  "paper: AttnGraph": {model: AttnGraph, table: I}
  "paper: MultiSoc": {table: I}
  "paper: MultiSoc (R5H20)": {table: I}
