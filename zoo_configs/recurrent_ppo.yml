# RecurrentPPO hyperparameters, rl-baselines3-zoo format: one entry per env preset, `default` for the rest.
# n_envs counts simulator copies (the paper's rollout threads); each copy adds one sub-env per robot, and
# n_timesteps, batch_size and every frequency count agent-steps (sub-env steps), as SB3 does.
# Paper (Table "MAPPO hyperparameters"): 16 threads, rollout 50, 2 minibatches, 5 epochs, lr 4e-5,
# clip 0.2, entropy 0, value coef 0.5, gamma 0.99, GAE 0.95, grad norm 0.5, 20M env steps. MAPPO counts
# steps of the vectorised env, each of which moves every robot: 20M env steps are 2e7 x R agent-steps, and a
# rollout of 16 x R x 50 agent-steps in 2 minibatches means batch_size = 16 x R x 50 / 2 = 400 x R
# (tests/test_cli.py derives both for every paper entry).
default: &paper
  policy: MultiSocPolicy
  n_timesteps: !!float 1e8  # 20M env steps x 5 robots (the paper's R5H20; set -n for other robot counts)
  n_envs: 16
  n_steps: 50
  batch_size: 2000        # 2 minibatches per rollout with 5 robots x 16 copies x 50 steps
  n_epochs: 5
  learning_rate: !!float 4e-5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  normalize: false
  policy_kwargs:
    architecture: paper
    n_head: 4
  env_kwargs:
    mode: respawn
  callback:
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback

R1H20:
  <<: *paper
  n_timesteps: !!float 2e7
  batch_size: 400

R5H20:
  <<: *paper

R6H6:
  <<: *paper
  n_timesteps: !!float 1.2e8
  batch_size: 2400

R3H0:
  <<: *paper
  n_timesteps: !!float 6e7
  batch_size: 1200

# CPU-friendly: the compact architecture and a larger learning rate
R5H20-compact:
  <<: *paper
  env: R5H20
  n_timesteps: !!float 2e6
  learning_rate: lin_3e-4
  policy_kwargs:
    architecture: compact

# a tiny budget for smoke tests and the demo
R2H0-tiny:
  policy: MultiSocPolicy
  callback:  # the Edge-Selector's temperature schedule (policy_kwargs.gumbel_schedule)
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback
  env: R2H0
  n_timesteps: 2048
  n_envs: 4
  n_steps: 32
  batch_size: 128
  n_epochs: 2
  learning_rate: !!float 1e-3
  policy_kwargs:
    architecture: compact
  env_kwargs:
    mode: respawn
    robot_area: 4.0
    robot_min_travel: 3.0
    max_steps: 40

# the shipped demo model (sb3_multisoc/pretrained/demo.zip): compact MultiSoc, 3 robots among 5 ORCA humans
R3H5-demo: &demo_recipe
  policy: MultiSocPolicy
  callback:  # the Edge-Selector's temperature schedule (policy_kwargs.gumbel_schedule)
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback
  env: R3H5
  n_timesteps: !!float 3e6
  n_envs: 16
  n_steps: 50
  batch_size: 1200
  n_epochs: 5
  learning_rate: !!float 5e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  normalize: true
  policy_kwargs:
    architecture: compact
    # the shipped model's sizes: the compact preset of its time (the preset's node and GAT layers are now 48)
    node_hidden: 64
    node_size: 64
    gat_hidden: 64
    gat_width: 64
  env_kwargs:
    mode: respawn

# AttnGraph-style baseline (Liu et al. 2023) with the same PPO settings as MultiSoc
R1H20-attngraph:
  <<: *paper
  env: R1H20
  policy: AttnGraphPolicy
  n_timesteps: !!float 2e7
  batch_size: 400
  policy_kwargs:
    architecture: paper
  callback: null

R5H20-attngraph:
  <<: *paper
  env: R5H20
  policy: AttnGraphPolicy
  policy_kwargs:
    architecture: paper
  callback: null

# the demo's fallback when no model is shipped: learns to reach goals in about 30 s on 2 cores
R1H0-quick:
  policy: MultiSocPolicy
  callback:  # the Edge-Selector's temperature schedule (policy_kwargs.gumbel_schedule)
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback
  env: R1H0
  n_timesteps: 30000
  n_envs: 16
  n_steps: 32
  batch_size: 256
  n_epochs: 4
  learning_rate: !!float 3e-3
  gamma: 0.95
  policy_kwargs:
    architecture: compact
  env_kwargs:
    mode: respawn
    robot_area: 4.0
    robot_min_travel: 3.0
    max_steps: 40

# The equal-budget comparison in docs/baselines.md: the AttnGraph-style baseline trained exactly like the demo
# model (same recipe, 1M agent-steps on R3H5, compact sizes; about 10 min on one core)
R3H5-attngraph:
  <<: *demo_recipe
  policy: AttnGraphPolicy
  callback: null  # no Edge-Selector, so no temperature schedule
  n_timesteps: !!float 1e6
  policy_kwargs:
    architecture: compact

# CPU recipe for R1H20 (docs/RESULTS.md, "Training recipe"): compact MultiSoc, 64 copies (the single-robot
# copies are cheap: more of them step faster), 2 minibatches of 1600, the copies' time limits staggered, a
# goal reward of 10 for training only (evaluations keep the paper's reward), VecNormalize on `ego` only
# (node rows are relative positions in metres, shared by every slot), exploration std 0.6 (log_std -0.5),
# and the Gumbel temperature from 0.05 (the reference code's effective schedule): the paper table's start of
# 5, annealed over 10% of a 2e7 budget, flattens the Edge-Selector's gradient for 2M steps and learned less
# than half as fast on 2 seeds
R1H20-cpu: &r1h20_cpu
  policy: MultiSocPolicy
  callback:  # the Edge-Selector's temperature schedule (policy_kwargs.gumbel_schedule)
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback
  env: R1H20
  n_timesteps: !!float 2e7
  n_envs: 64
  n_steps: 50
  batch_size: 1600
  n_epochs: 5
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 1.0
  normalize:
    norm_obs_keys: [ego]
  policy_kwargs:
    architecture: compact
    log_std_init: -0.5
    gumbel_schedule:
      start: 0.05
  env_kwargs:
    mode: respawn
  train_env_kwargs:
    reward:
      goal_reward: 10.0
  vec_env_kwargs:
    stagger_time_limits: true

# CPU recipe for R5H20: R1H20-cpu's settings with 16 copies of 5 robots (80 sub-envs, a rollout of 4000
# agent-steps in 2 minibatches of 2000) and the paper's budget of 2e7 env steps (1e8 agent-steps)
R5H20-cpu:
  <<: *r1h20_cpu
  env: R5H20
  n_timesteps: !!float 1e8
  n_envs: 16
  batch_size: 2000

# Our equal-budget comparison for Table I (the paper's AttnGraph rows are its authors' pre-trained model, not one
# trained like MultiSoc): the AttnGraph-style baseline trained exactly like multisoc_r1h20 (R1H20-cpu's settings,
# seed 1, compared at the same agent-steps); only the policy differs
R1H20-attngraph-cpu:
  <<: *r1h20_cpu
  policy: AttnGraphPolicy
  callback: null  # no Edge-Selector, so no temperature schedule
  policy_kwargs:
    architecture: compact
    log_std_init: -0.5

# CPU recipe for R3H0 (pure multi-robot, Table II block 1): R1H20-cpu's settings with 32 copies of 3 robots
# (96 sub-envs, a rollout of 4800 agent-steps in 2 minibatches of 2400) and the paper's budget of 2e7 env
# steps (6e7 agent-steps)
R3H0-cpu:
  <<: *r1h20_cpu
  env: R3H0
  n_timesteps: !!float 6e7
  n_envs: 32
  batch_size: 2400

# CPU recipe for R10H0 (Table II block 1's second model): R1H20-cpu's settings with 8 copies of 10 robots (80
# sub-envs, a rollout of 4000 agent-steps in 2 minibatches of 2000) and the paper's budget of 2e7 env steps (2e8
# agent-steps)
R10H0-cpu:
  <<: *r1h20_cpu
  env: R10H0
  n_timesteps: !!float 2e8
  n_envs: 8
  batch_size: 2000

# CPU recipe for R3H17 (Table II block 2, human-policy robustness; trained with ORCA humans as in the paper):
# R1H20-cpu's settings with 32 copies of 3 robots (96 sub-envs, a rollout of 4800 agent-steps in 2 minibatches
# of 2400) and the paper's budget of 2e7 env steps (6e7 agent-steps)
R3H17-cpu:
  <<: *r1h20_cpu
  env: R3H17
  n_timesteps: !!float 6e7
  n_envs: 32
  batch_size: 2400

# CPU recipes for R5H15 (Table II block 4, the density factor N_head of the Edge-Selector): R5H20-cpu's settings
# with N_head 2, 4 (the compact preset's) and 8; the three differ only in n_head
R5H15-cpu: &r5h15_cpu
  <<: *r1h20_cpu
  env: R5H15
  n_timesteps: !!float 1e8
  n_envs: 16
  batch_size: 2000

R5H15-nhead2-cpu:
  <<: *r5h15_cpu
  policy_kwargs:
    architecture: compact
    n_head: 2
    log_std_init: -0.5
    gumbel_schedule:
      start: 0.05

R5H15-nhead8-cpu:
  <<: *r5h15_cpu
  policy_kwargs:
    architecture: compact
    n_head: 8
    log_std_init: -0.5
    gumbel_schedule:
      start: 0.05

# The general policy (multisoc_generalist): one MultiSoc policy over a distribution of scenes (docs/GENERALIST.md).
# Each episode draws its scene from `scenes` (env_kwargs.scenes, docs/scenarios.md): the scenario, the number of
# humans, their policy and the geometry; copies have 1, 3, 5 or 10 robot slots (16 copies, 76 sub-envs, a rollout of
# 3800 agent-steps in 2 minibatches of 1900), two copies share a scene. Robots plan around the walls on the map
# (robot.waypoints): they observe their next waypoint and are rewarded for progress along the path. The rest is
# R1H20-cpu's recipe, with argmax edges while training (edge_sampling: Gumbel-sampled edges among the points of a
# wall make PPO's ratios noise) and without the absolute position (ego_position: false). The shipped model was
# trained in two phases (its card has the commands): from scratch with -params learning_rate:0.0003 to 15M
# agent-steps, then from its best checkpoint with -i at this entry's 1e-4 (docs/GENERALIST.md compares the
# recipes, including warm starts from multisoc_r5h20 with the obstacle label added)
generalist-cpu: &generalist_cpu
  <<: *r1h20_cpu
  env: R3H10
  n_timesteps: !!float 3e7
  n_envs: 16
  batch_size: 1900
  learning_rate: !!float 1e-4
  policy_kwargs:
    architecture: compact
    log_std_init: -0.5
    gumbel_schedule:
      start: 0.05
    edge_sampling: argmax
    ego_position: false  # relative quantities only (docs/GENERALIST.md: the absolute position carried a prior)
  env_kwargs:
    mode: respawn
    robot: {waypoints: true}
    scenes:
      robots: [1, 3, 5, 10]
      copies_per_engine: 2
      scenes:
        - {scenario: circle_crossing, weight: 3, n_humans: [5, 25], human_policies: [orca, sf, orca+sf, orca+fov]}
        - {scenario: square_crossing, weight: 1, n_humans: [5, 15], human_policies: [orca, sf, orca+sf, orca+fov]}
        - {scenario: multi_robot, weight: 1, n_humans: [0, 0]}
        - {scenario: corridor, weight: 1, n_humans: [0, 10], human_policies: [orca, sf, orca+sf],
           geometry: {corridor_width: [3.0, 5.0]}}
        - {scenario: doorway, weight: 1.5, n_humans: [0, 10], human_policies: [orca, sf, orca+sf],
           geometry: {door_width: [1.2, 2.0]}}
        - {scenario: intersection, weight: 1.5, n_humans: [0, 10], human_policies: [orca, sf, orca+sf],
           geometry: {corridor_width: [3.0, 5.0]}}
        - {scenario: random_obstacles, weight: 2, n_humans: [0, 9], human_policies: [orca, sf, orca+sf]}

# generalist-cpu with a wall term in the training reward (docs/GENERALIST.md, fourth leg): within 0.2 m of a wall
# or an obstacle, the robot's reward loses 2.5 per metre inside, like the humans' discomfort distance. The periodic
# evaluations keep the paper's reward (train_env_kwargs changes the training env only)
generalist-cpu-walls:
  <<: *generalist_cpu
  train_env_kwargs:
    reward:
      goal_reward: 10.0
      obstacle_discomfort_dist: 0.2
      obstacle_discomfort_factor: 2.5

# Issue 40's quick loop (docs/GENERALIST.md, "Perception"): walled scenes without humans, waypoints on, 1 and 3
# robots, 1.2-2.0 m doors. walls-quick sees the walls as obstacle nodes only (the representation of
# multisoc_generalist); walls-quick-rays adds the range profile of the walls (robot.wall_rays: 72, read by a
# circular convolution beside the ego vector; the obstacle nodes are then hidden from the Edge-Selector) and
# observes the point 1.5 m ahead on the planned path instead of the next corner
walls-quick: &walls_quick
  <<: *generalist_cpu
  n_timesteps: !!float 4e5
  learning_rate: !!float 3e-4
  env_kwargs:
    mode: respawn
    robot: {waypoints: true}
    scenes: &walls_quick_scenes
      robots: [1, 3]
      copies_per_engine: 2
      scenes:
        - {scenario: corridor, n_humans: [0, 0], geometry: {corridor_width: [3.0, 5.0]}}
        - {scenario: doorway, n_humans: [0, 0], geometry: {door_width: [1.2, 2.0]}}
        - {scenario: intersection, n_humans: [0, 0], geometry: {corridor_width: [3.0, 5.0]}}
        - {scenario: random_obstacles, n_humans: [0, 0]}

walls-quick-rays: &walls_quick_rays
  <<: *walls_quick
  env_kwargs:
    mode: respawn
    robot: {waypoints: true, wall_rays: 72, waypoint_look_ahead: 1.5}
    scenes: *walls_quick_scenes

# PPO after a head start by imitation (sb3-multisoc pretrain --env walls-quick-rays, docs/guide.md): the critic
# learns alone for the first 10 updates, so that PPO's first steps do not erase the cloned policy
walls-quick-rays-ft:
  <<: *walls_quick_rays
  callback:
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback
    - sb3_multisoc.run.imitation.CriticWarmupCallback: {n_updates: 10}

# a gentler PPO after the clone: a third of the learning rate, the critic alone for 20 updates (docs/GENERALIST.md:
# with walls-quick-rays-ft the first 200k agent-steps of PPO lost 15 points of a DAgger clone's 91-92%)
walls-quick-rays-ft-gentle:
  <<: *walls_quick_rays
  learning_rate: !!float 1e-4
  callback:
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback
    - sb3_multisoc.run.imitation.CriticWarmupCallback: {n_updates: 20}

# PPO after the clone with a fading cloning term (issue 41 §2): orca-full labels every rollout's states and the
# policy is pulled toward its actions before each PPO update, the term falling to 0 over 250 updates (about 400k
# agent-steps); the critic alone for the first 10 updates as walls-quick-rays-ft
walls-quick-rays-ft-bc:
  <<: *walls_quick_rays
  callback:
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback
    - sb3_multisoc.run.imitation.CriticWarmupCallback: {n_updates: 10}
    - sb3_multisoc.run.imitation.ImitationTermCallback: {expert: orca-full, coef: 1.0, anneal_updates: 250}

# the same with a constant term (it never fades: PPO improves the clone within the expert's pull)
walls-quick-rays-ft-bc-const:
  <<: *walls_quick_rays
  callback:
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback
    - sb3_multisoc.run.imitation.CriticWarmupCallback: {n_updates: 10}
    - sb3_multisoc.run.imitation.ImitationTermCallback: {expert: orca-full, coef: 1.0, anneal_updates: null}

# Ablations of walls-quick-rays (docs/GENERALIST.md, "Perception"): the rays without the look-ahead, and the rays
# with the obstacle nodes kept as Edge-Selector candidates
walls-quick-rays-only: &walls_quick_rays_only
  <<: *walls_quick
  env_kwargs:
    mode: respawn
    robot: {waypoints: true, wall_rays: 72}
    scenes: *walls_quick_scenes

walls-quick-rays-nodes:
  <<: *walls_quick_rays_only
  policy_kwargs:
    architecture: compact
    log_std_init: -0.5
    gumbel_schedule:
      start: 0.05
    edge_sampling: argmax
    ego_position: false
    wall_nodes: true

# The second general policy (issue 42): generalist-cpu's distribution with issue 40's perception (the wall rays,
# obstacle nodes hidden, the 1.5 m look-ahead), lr 3e-4 as the quick loop, to be started from a clone of orca-full
# (`sb3-multisoc pretrain --env generalist-v2 --demo-noise 0.4 ...`, docs/GENERALIST.md); the critic learns alone for
# the first 10 PPO updates
generalist-v2: &generalist_v2
  <<: *generalist_cpu
  learning_rate: !!float 3e-4
  callback:
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback
    - sb3_multisoc.run.imitation.CriticWarmupCallback: {n_updates: 10}
  env_kwargs:
    mode: respawn
    robot: {waypoints: true, wall_rays: 72, waypoint_look_ahead: 1.5}
    scenes:
      robots: [1, 3, 5, 10]
      copies_per_engine: 2
      scenes:
        - {scenario: circle_crossing, weight: 3, n_humans: [5, 25], human_policies: [orca, sf, orca+sf, orca+fov]}
        - {scenario: square_crossing, weight: 1, n_humans: [5, 15], human_policies: [orca, sf, orca+sf, orca+fov]}
        - {scenario: multi_robot, weight: 1, n_humans: [0, 0]}
        - {scenario: corridor, weight: 1, n_humans: [0, 10], human_policies: [orca, sf, orca+sf],
           geometry: {corridor_width: [3.0, 5.0]}}
        - {scenario: doorway, weight: 1.5, n_humans: [0, 10], human_policies: [orca, sf, orca+sf],
           geometry: {door_width: [1.2, 2.0]}}
        - {scenario: intersection, weight: 1.5, n_humans: [0, 10], human_policies: [orca, sf, orca+sf],
           geometry: {corridor_width: [3.0, 5.0]}}
        - {scenario: random_obstacles, weight: 2, n_humans: [0, 9], human_policies: [orca, sf, orca+sf]}

# PPO after a DAgger clone of orca-full (issue 41 §2, issue 42 §2) at lr 1e-4, with a cloning term on the states
# PPO visits, fading over 500 updates (about 1.9M agent-steps); the critic alone for the first 10 updates
generalist-v2-bc:
  <<: *generalist_v2
  learning_rate: !!float 1e-4
  callback:
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback
    - sb3_multisoc.run.imitation.CriticWarmupCallback: {n_updates: 10}
    - sb3_multisoc.run.imitation.ImitationTermCallback: {expert: orca-full, coef: 1.0, anneal_updates: 500}

# Issue 40 §5 with humans: generalist-v2's perception (rays, obstacle nodes hidden, the 1.5 m look-ahead) trained
# by PPO from scratch at lr 3e-4, no clone and no critic warm-up: against generalist-cpu from scratch at lr 3e-4 (the
# obstacle nodes, docs/curves/generalist_scratch_nopos_lr3e-4_seed*.csv) on equal agent-step budgets
generalist-v2-scratch: &generalist_v2_scratch
  <<: *generalist_v2
  callback:
    - sb3_multisoc.run.callbacks.GumbelTemperatureCallback

# the same with the node positions divided by the robot's sensor range (5 m) before the node MLP
generalist-v2-scratch-scaled:
  <<: *generalist_v2_scratch
  policy_kwargs:
    architecture: compact
    log_std_init: -0.5
    gumbel_schedule:
      start: 0.05
    edge_sampling: argmax
    ego_position: false
    node_position_scale: 5.0
