# The shipped demo model: what `sb3-multisoc demo` evaluates.
description: compact MultiSoc, 64-wide node and GAT layers (89k parameters), 3 robots among 5 ORCA humans, 1.0M agent-steps
env: R3H5
env_kwargs: {}
# trained with: sb3-multisoc train --env R3H5-demo --seed 0 --save-freq 200000 --eval-freq 200000
#   --eval-episodes 30   (zoo_configs/recurrent_ppo.yml; VecNormalize statistics in vecnormalize.pkl)
# best periodic evaluation (30 episodes, seed 1000) at 1,000,032 agent-steps: success 94.4%, collision 5.6%
# (full curve in demo_training_evaluations.csv; stopped by Ctrl-C at 1,154,400 agent-steps, one core, ~40 min)
