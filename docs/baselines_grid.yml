# Baselines table (docs/baselines.md), produced by:
#   sb3-multisoc grid docs/baselines_grid.yml --out docs/baselines.md --n-workers 2
# (--n-workers changes the speed only, never the numbers). About 20 minutes on 2 CPU cores.
title: Baselines
description: |
  Every controller on the paper's four test conditions (Table I): 1 robot among 20 humans (R1H20), 5 robots
  among 20 (R5H20), 6 among 6 (R6H6) and 3 robots alone (R3H0). The paper's test protocol: 1000 episodes of at
  most 150 steps (37.5 s), seed 1000 (episode `k` uses seed `1000 + k`), ORCA humans that ignore the robots,
  deterministic actions; every robot of an episode counts as one outcome. Metrics as in the paper (intrusion
  ratio in %, travel time and length over successful robots) plus the mean minimum distance to humans and SPL.

  * `straight-to-goal`, `ORCA robot`, `social-force robot`: the built-in classical controllers (`goal`, `orca`,
    `sf`), acting only on what the robot observes. `ORCA robot (full responsibility)` (`orca-full`) takes all
    of the avoidance instead of ORCA's reciprocal half, since the humans do not react to robots.
  * `MultiSoc` is the shipped demo model (`sb3_multisoc/pretrained/demo.zip`) and `AttnGraph` the AttnGraph-style
    baseline (`sb3_multisoc/pretrained/attngraph_r3h5/`), trained **exactly alike**: compact sizes (89k and 55k
    parameters), the same PPO settings (zoo entries `R3H5-demo` and `R3H5-attngraph`), seed 0, on R3H5 for about
    1.0M agent-steps on one CPU core; each is the best of its periodic evaluations (30 episodes on R3H5, seeds
    1000-1029, scenes that do not occur in this table).
  * This is an equal-budget comparison at 1/20 of the paper's 20M steps with compact sizes, not a reproduction
    of the paper's numbers: both learned models are trained on 3 robots among 5 humans and tested out of
    distribution here (the paper trains on R1H20 and R5H20). Paper-size models at 20M steps need a GPU.
  * Reading it: at this budget both learned models trail the ORCA robot wherever 20 humans are present (they
    were trained among 5), and MultiSoc beats AttnGraph on every condition and on every metric except intrusion
    at R5H20 and R6H6 and collisions at R3H0 (success 65 vs 27% at R1H20, 56 vs 21% at R5H20, 84 vs 63% at
    R6H6, 95 vs 74% at R3H0).
  * Among obstacles: [baselines_obstacles.md](baselines_obstacles.md) runs the built-in controllers and the shipped
    `multisoc_r1h20_base` and `multisoc_r5h20` on R3H10 in the `doorway`, `corridor`, `intersection` and
    `square_crossing` scenarios (200 episodes each). The classical robots plan with the scene's walls and never hit
    one, but stay far below their open-space numbers (`orca-full`: 15.3% success at the doorway, where half of the
    ORCA robots time out against the wall beside the door, 19.8% in the corridor, 61.0% at the intersection). The
    shipped models were trained without obstacles and are blind to the walls: 98-100% of their robots collide in
    the walled scenes, against 95.5% success for `multisoc_r5h20` (3.7% intrusion) in the open square crossing.
episodes: 1000
seed: 1000
max_steps: 150
models:
  straight-to-goal: goal
  ORCA robot: orca
  ORCA robot (full responsibility): orca-full
  social-force robot: sf
  MultiSoc: sb3_multisoc/pretrained/demo.zip
  AttnGraph: sb3_multisoc/pretrained/attngraph_r3h5/attngraph_r3h5.zip
trained_on:
  MultiSoc: R3H5, 1.0M steps
  AttnGraph: R3H5, 1.0M steps
conditions:
  R1H20: {robots: 1, humans: 20}
  R5H20: {robots: 5, humans: 20}
  R6H6: {robots: 6, humans: 6}
  R3H0: {robots: 3, humans: 0}
