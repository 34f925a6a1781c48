batch_size: 64
env_kwargs:
  max_steps: 20
  mode: respawn
  robot_area: 4.0
  robot_min_travel: 3.0
learning_rate: lin_1e-3
n_envs: 4
n_epochs: 2
n_steps: 16
n_timesteps: 640
normalize:
  norm_obs_keys:
  - ego
policy: MultiSocPolicy
policy_kwargs:
  architecture: compact
run_callbacks:
- sb3_multisoc.callbacks.GumbelTemperatureCallback
- sb3_multisoc.buffers.BatchedSequencesCallback
- sb3_multisoc.training.PaperEvalCallback:
    env_id: R2H3
    eval_freq: 256
    n_episodes: 2
    seed: 1000000
- sb3_multisoc.resume.StopCallback:
    stop_at: 300
    time_limit_s: null
- sb3_multisoc.callbacks.TimeLimitBootstrapCallback
train_env_kwargs:
  reward:
    goal_reward: 10.0
vec_env_kwargs:
  stagger_time_limits: true
