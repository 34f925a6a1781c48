batch_size: 1200
clip_range: 0.2
ent_coef: 0.0
env_kwargs:
  mode: respawn
gae_lambda: 0.95
gamma: 0.99
learning_rate: 0.0005
max_grad_norm: 0.5
n_envs: 16
n_epochs: 5
n_steps: 50
n_timesteps: 1000000.0
normalize: true
policy: AttnGraphPolicy
policy_kwargs:
  architecture: compact
vf_coef: 0.5
