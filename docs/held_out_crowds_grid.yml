# The held-out crowd table of issue 43 (docs/HELD_OUT_CROWDS.md): every shipped model, the generalist and the
# classical robots with waypoints on six cells, among ORCA humans and among the humans of each JuPedSim model. The
# full table (15 models x 48 conditions x 1000 episodes) is
#   sb3-multisoc grid docs/held_out_crowds_grid.yml --out docs/held_out_crowds_full.md --n-workers 2
# (--n-workers changes the speed only, never the numbers). The reduced table of docs/HELD_OUT_CROWDS.md runs a
# subset of these cells through the same evaluation (scripts/held_out_table.py, which reads this file):
#   python scripts/held_out_table.py run --episodes 200 --crowds orca collision_free_speed social_force
#   python scripts/held_out_table.py table --doc docs/HELD_OUT_CROWDS.md
# A condition's label is "<cell> / <crowd>": scripts/held_out_table.py groups the table by the part before " / ".
title: "Held-out crowds: the models among JuPedSim's humans, beside ORCA's"
description: |
  The paper's test protocol on every cell (at most 150 steps, seed 1000, episode `k` seeded `1000 + k`,
  deterministic actions, humans that ignore the robots, every robot one outcome), among ORCA humans (what every
  model was trained among) and among the humans of each of JuPedSim's operational models (`human.policy:
  jupedsim`, `human.jupedsim_model`; docs/scenarios.md), which no model has seen.

  * The shipped models as trained (no waypoints; those trained without obstacles are blind to the walls:
    docs/baselines_obstacles.md). `multisoc_generalist_v1`, `orca-full` and `sf` with waypoints (`robot.waypoints`).
  * `multisoc_r3h0` and `multisoc_r10h0` were trained without humans.
episodes: 1000
seed: 1000
max_steps: 150
models:
  multisoc_r1h20: multisoc_r1h20
  multisoc_r1h20_base: multisoc_r1h20_base
  multisoc_r5h20: multisoc_r5h20
  multisoc_r3h17: multisoc_r3h17
  multisoc_r5h15_nhead2: multisoc_r5h15_nhead2
  multisoc_r5h15_nhead4: multisoc_r5h15_nhead4
  multisoc_r5h15_nhead8: multisoc_r5h15_nhead8
  multisoc_r3h0: multisoc_r3h0
  multisoc_r10h0: multisoc_r10h0
  attngraph_r1h20: attngraph_r1h20
  attngraph_r1h20_base: attngraph_r1h20_base
  attngraph_r3h5: attngraph_r3h5
  multisoc_generalist_v1, waypoints: {model: multisoc_generalist_v1, waypoints: true}
  orca-full, waypoints: {model: orca-full, waypoints: true}
  sf, waypoints: {model: sf, waypoints: true}
trained_on:
  multisoc_r1h20: R1H20
  multisoc_r1h20_base: R1H20
  multisoc_r5h20: R5H20
  multisoc_r3h17: R3H17
  multisoc_r5h15_nhead2: R5H15
  multisoc_r5h15_nhead4: R5H15
  multisoc_r5h15_nhead8: R5H15
  multisoc_r3h0: R3H0
  multisoc_r10h0: R10H0
  attngraph_r1h20: R1H20
  attngraph_r1h20_base: R1H20
  attngraph_r3h5: R3H5
conditions:
  R1H20 / orca: {robots: 1, humans: 20}
  R1H20 / collision_free_speed: {robots: 1, humans: 20, human_policy: jupedsim, human.jupedsim_model: collision_free_speed}
  R1H20 / collision_free_speed_v2: {robots: 1, humans: 20, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v2}
  R1H20 / collision_free_speed_v3: {robots: 1, humans: 20, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v3}
  R1H20 / anticipation_velocity: {robots: 1, humans: 20, human_policy: jupedsim, human.jupedsim_model: anticipation_velocity}
  R1H20 / generalized_centrifugal_force: {robots: 1, humans: 20, human_policy: jupedsim, human.jupedsim_model: generalized_centrifugal_force}
  R1H20 / social_force: {robots: 1, humans: 20, human_policy: jupedsim, human.jupedsim_model: social_force}
  R1H20 / warp_driver: {robots: 1, humans: 20, human_policy: jupedsim, human.jupedsim_model: warp_driver}
  R5H20 / orca: {robots: 5, humans: 20}
  R5H20 / collision_free_speed: {robots: 5, humans: 20, human_policy: jupedsim, human.jupedsim_model: collision_free_speed}
  R5H20 / collision_free_speed_v2: {robots: 5, humans: 20, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v2}
  R5H20 / collision_free_speed_v3: {robots: 5, humans: 20, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v3}
  R5H20 / anticipation_velocity: {robots: 5, humans: 20, human_policy: jupedsim, human.jupedsim_model: anticipation_velocity}
  R5H20 / generalized_centrifugal_force: {robots: 5, humans: 20, human_policy: jupedsim, human.jupedsim_model: generalized_centrifugal_force}
  R5H20 / social_force: {robots: 5, humans: 20, human_policy: jupedsim, human.jupedsim_model: social_force}
  R5H20 / warp_driver: {robots: 5, humans: 20, human_policy: jupedsim, human.jupedsim_model: warp_driver}
  R3H10 square_crossing / orca: {robots: 3, humans: 10, scenario: square_crossing}
  R3H10 square_crossing / collision_free_speed: {robots: 3, humans: 10, scenario: square_crossing, human_policy: jupedsim, human.jupedsim_model: collision_free_speed}
  R3H10 square_crossing / collision_free_speed_v2: {robots: 3, humans: 10, scenario: square_crossing, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v2}
  R3H10 square_crossing / collision_free_speed_v3: {robots: 3, humans: 10, scenario: square_crossing, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v3}
  R3H10 square_crossing / anticipation_velocity: {robots: 3, humans: 10, scenario: square_crossing, human_policy: jupedsim, human.jupedsim_model: anticipation_velocity}
  R3H10 square_crossing / generalized_centrifugal_force: {robots: 3, humans: 10, scenario: square_crossing, human_policy: jupedsim, human.jupedsim_model: generalized_centrifugal_force}
  R3H10 square_crossing / social_force: {robots: 3, humans: 10, scenario: square_crossing, human_policy: jupedsim, human.jupedsim_model: social_force}
  R3H10 square_crossing / warp_driver: {robots: 3, humans: 10, scenario: square_crossing, human_policy: jupedsim, human.jupedsim_model: warp_driver}
  R3H10 corridor / orca: {robots: 3, humans: 10, scenario: corridor}
  R3H10 corridor / collision_free_speed: {robots: 3, humans: 10, scenario: corridor, human_policy: jupedsim, human.jupedsim_model: collision_free_speed}
  R3H10 corridor / collision_free_speed_v2: {robots: 3, humans: 10, scenario: corridor, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v2}
  R3H10 corridor / collision_free_speed_v3: {robots: 3, humans: 10, scenario: corridor, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v3}
  R3H10 corridor / anticipation_velocity: {robots: 3, humans: 10, scenario: corridor, human_policy: jupedsim, human.jupedsim_model: anticipation_velocity}
  R3H10 corridor / generalized_centrifugal_force: {robots: 3, humans: 10, scenario: corridor, human_policy: jupedsim, human.jupedsim_model: generalized_centrifugal_force}
  R3H10 corridor / social_force: {robots: 3, humans: 10, scenario: corridor, human_policy: jupedsim, human.jupedsim_model: social_force}
  R3H10 corridor / warp_driver: {robots: 3, humans: 10, scenario: corridor, human_policy: jupedsim, human.jupedsim_model: warp_driver}
  R3H10 doorway / orca: {robots: 3, humans: 10, scenario: doorway}
  R3H10 doorway / collision_free_speed: {robots: 3, humans: 10, scenario: doorway, human_policy: jupedsim, human.jupedsim_model: collision_free_speed}
  R3H10 doorway / collision_free_speed_v2: {robots: 3, humans: 10, scenario: doorway, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v2}
  R3H10 doorway / collision_free_speed_v3: {robots: 3, humans: 10, scenario: doorway, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v3}
  R3H10 doorway / anticipation_velocity: {robots: 3, humans: 10, scenario: doorway, human_policy: jupedsim, human.jupedsim_model: anticipation_velocity}
  R3H10 doorway / generalized_centrifugal_force: {robots: 3, humans: 10, scenario: doorway, human_policy: jupedsim, human.jupedsim_model: generalized_centrifugal_force}
  R3H10 doorway / social_force: {robots: 3, humans: 10, scenario: doorway, human_policy: jupedsim, human.jupedsim_model: social_force}
  R3H10 doorway / warp_driver: {robots: 3, humans: 10, scenario: doorway, human_policy: jupedsim, human.jupedsim_model: warp_driver}
  R3H10 intersection / orca: {robots: 3, humans: 10, scenario: intersection}
  R3H10 intersection / collision_free_speed: {robots: 3, humans: 10, scenario: intersection, human_policy: jupedsim, human.jupedsim_model: collision_free_speed}
  R3H10 intersection / collision_free_speed_v2: {robots: 3, humans: 10, scenario: intersection, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v2}
  R3H10 intersection / collision_free_speed_v3: {robots: 3, humans: 10, scenario: intersection, human_policy: jupedsim, human.jupedsim_model: collision_free_speed_v3}
  R3H10 intersection / anticipation_velocity: {robots: 3, humans: 10, scenario: intersection, human_policy: jupedsim, human.jupedsim_model: anticipation_velocity}
  R3H10 intersection / generalized_centrifugal_force: {robots: 3, humans: 10, scenario: intersection, human_policy: jupedsim, human.jupedsim_model: generalized_centrifugal_force}
  R3H10 intersection / social_force: {robots: 3, humans: 10, scenario: intersection, human_policy: jupedsim, human.jupedsim_model: social_force}
  R3H10 intersection / warp_driver: {robots: 3, humans: 10, scenario: intersection, human_policy: jupedsim, human.jupedsim_model: warp_driver}
