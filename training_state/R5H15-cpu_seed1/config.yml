batch_size: 2000
clip_range: 0.2
ent_coef: 0.0
env_kwargs:
  mode: respawn
gae_lambda: 0.95
gamma: 0.99
learning_rate: 0.0003
max_grad_norm: 1.0
n_envs: 16
n_epochs: 5
n_steps: 50
n_timesteps: 5000000
normalize:
  norm_obs_keys:
  - ego
policy: MultiSocPolicy
policy_kwargs:
  architecture: compact
  gumbel_schedule:
    start: 0.05
  log_std_init: -0.5
run_callbacks:
- sb3_multisoc.callbacks.GumbelTemperatureCallback
- sb3_multisoc.buffers.BatchedSequencesCallback
- sb3_multisoc.training.PaperEvalCallback:
    env_id: R5H15
    eval_freq: 500000
    n_episodes: 100
    seed: 1000
- sb3_multisoc.resume.StopCallback:
    stop_at: null
    time_limit_s: 3300.0
- sb3_multisoc.callbacks.TimeLimitBootstrapCallback
train_env_kwargs:
  reward:
    goal_reward: 10.0
vec_env_kwargs:
  stagger_time_limits: true
vf_coef: 0.5
