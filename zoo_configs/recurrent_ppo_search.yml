# Search spaces of `sb3-multisoc tune` (docs/tuning.md), keyed like recurrent_ppo.yml: an entry's name, or
# `default` for entries without one. `--search-space FILE` replaces this file.
# Each key is a hyperparameter of the entry (a dotted key sets a nested field and keeps the others, e.g.
# policy_kwargs.log_std_init) with a distribution:
#   {type: float, low: L, high: H[, log: true][, step: S]}
#   {type: int, low: L, high: H[, log: true][, step: S]}
#   {type: categorical, choices: [A, B, ...]}   (numbers, strings such as lin_3e-4, booleans)
# Hyperparameters not listed keep the entry's value. n_timesteps is not searched: it is the -n budget.
# batch_size must divide the rollout (n_envs x robots x n_steps agent-steps), so its choices depend on the entry.

# the paper's entries (16 copies x R robots x 50 steps a rollout: the batch size is left to the entry)
default:
  learning_rate: {type: float, low: 1.0e-5, high: 1.0e-3, log: true}
  n_epochs: {type: int, low: 3, high: 10}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99, 0.995]}
  gae_lambda: {type: float, low: 0.9, high: 1.0}
  clip_range: {type: categorical, choices: [0.1, 0.2, 0.3]}
  max_grad_norm: {type: float, low: 0.3, high: 2.0, log: true}

# the CPU recipe for R1H20: a rollout of 64 copies x 1 robot x 50 steps = 3200 agent-steps
R1H20-cpu:
  learning_rate: {type: float, low: 1.0e-5, high: 1.0e-3, log: true}
  n_epochs: {type: int, low: 3, high: 10}
  batch_size: {type: categorical, choices: [800, 1600, 3200]}
  gamma: {type: categorical, choices: [0.98, 0.99, 0.995]}
  gae_lambda: {type: float, low: 0.9, high: 1.0}
  max_grad_norm: {type: float, low: 0.3, high: 2.0, log: true}
  policy_kwargs.log_std_init: {type: float, low: -1.5, high: 0.0}

# the CPU recipe for R5H20: a rollout of 16 copies x 5 robots x 50 steps = 4000 agent-steps
R5H20-cpu:
  learning_rate: {type: float, low: 1.0e-5, high: 1.0e-3, log: true}
  n_epochs: {type: int, low: 3, high: 10}
  batch_size: {type: categorical, choices: [1000, 2000, 4000]}
  gamma: {type: categorical, choices: [0.98, 0.99, 0.995]}
  gae_lambda: {type: float, low: 0.9, high: 1.0}
  max_grad_norm: {type: float, low: 0.3, high: 2.0, log: true}
  policy_kwargs.log_std_init: {type: float, low: -1.5, high: 0.0}

# a tiny space for smoke tests (a rollout of 4 copies x 2 robots x 32 steps = 256 agent-steps)
R2H0-tiny:
  learning_rate: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  n_epochs: {type: int, low: 1, high: 3}
  batch_size: {type: categorical, choices: [64, 128, 256]}
  policy_kwargs.log_std_init: {type: float, low: -1.0, high: 0.0}
