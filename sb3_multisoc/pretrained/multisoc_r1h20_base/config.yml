batch_size: 1600
clip_range: 0.2
ent_coef: 0.0
env_kwargs:
  mode: respawn
gae_lambda: 0.95
gamma: 0.99
learning_rate: 0.0003
max_grad_norm: 1.0
n_envs: 64
n_epochs: 5
n_steps: 50
n_timesteps: 20000000.0
normalize:
  norm_obs_keys:
  - ego
policy: MultiSocPolicy
policy_kwargs:
  architecture: compact
  gumbel_schedule:
    start: 0.05
  log_std_init: -0.5
train_env_kwargs:
  reward:
    goal_reward: 10.0
vec_env_kwargs:
  stagger_time_limits: true
vf_coef: 0.5
