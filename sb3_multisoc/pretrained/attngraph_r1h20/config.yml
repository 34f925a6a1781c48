batch_size: 1600
clip_range: 0.2
ent_coef: 0.0
env_kwargs:
  mode: respawn
gae_lambda: 0.95
gamma: 0.99
learning_rate: 0.0001
max_grad_norm: 1.0
n_envs: 64
n_epochs: 5
n_steps: 50
n_timesteps: 2000000
normalize:
  norm_obs_keys:
  - ego
policy: AttnGraphPolicy
policy_kwargs:
  architecture: compact
  log_std_init: -0.5
run_callbacks:
- sb3_multisoc.buffers.BatchedSequencesCallback
- sb3_multisoc.training.PaperEvalCallback:
    env_id: R1H20
    eval_freq: 250000
    n_episodes: 200
    seed: 1000
- sb3_multisoc.resume.StopCallback:
    stop_at: null
    time_limit_s: 3600.0
- sb3_multisoc.callbacks.TimeLimitBootstrapCallback
train_env_kwargs:
  reward:
    goal_reward: 10.0
vec_env_kwargs:
  stagger_time_limits: true
vf_coef: 0.5
