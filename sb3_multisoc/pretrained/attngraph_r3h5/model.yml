# The AttnGraph-style baseline of docs/baselines.md, trained exactly like the shipped MultiSoc demo model.
description: compact AttnGraphPolicy (55k parameters), 3 robots among 5 ORCA humans, 1.0M agent-steps
env: R3H5
env_kwargs: {}
# trained with: sb3-multisoc train --env R3H5-attngraph --seed 0 --num-threads 1 --save-freq 200000
#   --eval-freq 200000 --eval-episodes 30   (zoo_configs/recurrent_ppo.yml; about 11 min on one core, shared)
# best periodic evaluation (30 episodes, seed 1000) at 1,000,032 agent-steps: success 74.4%, collision 5.6%
# (curve in training_evaluations.csv; the MultiSoc demo model had 94.4% / 5.6% at the same step count)
