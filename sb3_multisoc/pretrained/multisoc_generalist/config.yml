batch_size: 1900
callback:
- sb3_multisoc.run.callbacks.GumbelTemperatureCallback
- sb3_multisoc.run.imitation.CriticWarmupCallback:
    n_updates: 10
- sb3_multisoc.run.imitation.ImitationTermCallback:
    anneal_updates: 500
    coef: 1.0
    expert: orca-full
clip_range: 0.2
ent_coef: 0.0
env_kwargs:
  mode: respawn
  robot:
    wall_rays: 72
    waypoint_look_ahead: 1.5
    waypoints: true
  scenes:
    copies_per_engine: 2
    robots:
    - 1
    - 3
    - 5
    - 10
    scenes:
    - human_policies:
      - orca
      - sf
      - orca+sf
      - orca+fov
      n_humans:
      - 5
      - 25
      scenario: circle_crossing
      weight: 3
    - human_policies:
      - orca
      - sf
      - orca+sf
      - orca+fov
      n_humans:
      - 5
      - 15
      scenario: square_crossing
      weight: 1
    - n_humans:
      - 0
      - 0
      scenario: multi_robot
      weight: 1
    - geometry:
        corridor_width:
        - 3.0
        - 5.0
      human_policies:
      - orca
      - sf
      - orca+sf
      n_humans:
      - 0
      - 10
      scenario: corridor
      weight: 1
    - geometry:
        door_width:
        - 1.2
        - 2.0
      human_policies:
      - orca
      - sf
      - orca+sf
      n_humans:
      - 0
      - 10
      scenario: doorway
      weight: 1.5
    - geometry:
        corridor_width:
        - 3.0
        - 5.0
      human_policies:
      - orca
      - sf
      - orca+sf
      n_humans:
      - 0
      - 10
      scenario: intersection
      weight: 1.5
    - human_policies:
      - orca
      - sf
      - orca+sf
      n_humans:
      - 0
      - 9
      scenario: random_obstacles
      weight: 2
gae_lambda: 0.95
gamma: 0.99
learning_rate: 0.0001
max_grad_norm: 1.0
n_envs: 16
n_epochs: 5
n_steps: 50
n_timesteps: 30000000
normalize:
  norm_obs_keys:
  - ego
policy: MultiSocPolicy
policy_kwargs:
  architecture: compact
  edge_sampling: argmax
  ego_position: false
  gumbel_schedule:
    start: 0.05
  log_std_init: -0.5
run_callbacks:
- sb3_multisoc.run.callbacks.GumbelTemperatureCallback
- sb3_multisoc.run.imitation.CriticWarmupCallback:
    n_updates: 10
- sb3_multisoc.run.imitation.ImitationTermCallback:
    anneal_updates: 500
    coef: 1.0
    expert: orca-full
- sb3_multisoc.policies.buffers.BatchedSequencesCallback
- sb3_multisoc.run.training.PaperEvalCallback:
    env_id: R3H10
    eval_freq: 250000
    n_episodes: 100
    seed: 1000000
- sb3_multisoc.run.resume.StopCallback:
    stop_at: null
    time_limit_s: 5700.0
- sb3_multisoc.run.callbacks.TimeLimitBootstrapCallback
train_env_kwargs:
  reward:
    goal_reward: 10.0
vec_env_kwargs:
  stagger_time_limits: true
vf_coef: 0.5
