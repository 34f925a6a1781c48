# Obstacle baselines table (docs/baselines_obstacles.md), produced by:
#   sb3-multisoc grid docs/baselines_obstacles_grid.yml --out docs/baselines_obstacles.md --n-workers 1
# (--n-workers changes the speed only, never the numbers). About 25 minutes on one shared CPU core (batched
# evaluation, beside two training runs). The classical robots' rows reproduce digit for digit; the models' to within
# the float effects of batched matrix products (one digit of one rate moved).
title: Baselines with obstacles
description: |
  Every built-in controller and the two shipped paper-setting models among walls: 3 robots and 10 ORCA humans in
  the scenarios of [scenarios.md](scenarios.md) with their default sizes, `doorway` (a 12 m x 8 m room split by a
  wall with a 1.2 m door, traffic both ways), `corridor` (a 16 m x 4 m hallway, two groups crossing),
  `intersection` (two such corridors crossing) and `square_crossing` (CrowdNav's square crossing, no walls, for
  reference). The test protocol of [baselines.md](baselines.md) (at most 150 steps, seed 1000, humans that ignore
  the robots, deterministic actions, every robot one outcome), but **200 episodes** per cell instead of the
  paper's 1000, for time: a rate of 50% is known to about +-2 points (one standard error, were the 600 robots of a
  cell independent).

  * `straight-to-goal` (`goal`) ignores everyone and every wall: the no-avoidance reference.
  * `ORCA robot` (`orca`, `orca-full`) and `social-force robot` (`sf`) plan with the scene's static map, as the
    humans do (`sb3_multisoc.baselines.classical`): RVO2's obstacle lines with the humans' `time_horizon_obst` (5 s) for
    ORCA, the humans' wall term (`sf_wall_a`, `sf_wall_b`) for the social force; the observed obstacle points are
    left out. They are local planners that head straight for the goal: none of them plans a path round a wall.
  * `MultiSoc R1H20` and `MultiSoc R5H20` are the shipped `multisoc_r1h20_base` and `multisoc_r5h20` (see their model
    cards), **trained without obstacles**: their observation has no obstacle label, so the controller drops the
    obstacle nodes from what the robots observe (`ModelController`, with a warning). They are **blind to the
    walls** here: this measures how far a crowd-only policy gets in a walled scene, not what MultiSoc can learn
    with obstacles.
  * Reading it: among walls every controller is far below its open-space numbers. The shipped models drive
    straight into the walls (collisions 98-100% in the three walled scenes; 70-98% of their robots hit a wall,
    most of the others another robot), while they stay the best controller in the open square (95.5% success
    for `multisoc_r5h20`, 3.7% intrusion, against 94.2% and 33.6% for `orca-full`). The map-aware classical
    robots never touch a wall in these episodes (no obstacle collision); their failures are collisions with
    humans, who ignore them, and, in the doorway, the local minimum of a wall between robot and goal: half of
    the ORCA robots time out (`orca` 13.7% success, 51.2% timeouts; `sf` 73.7% timeouts), most of them still on
    their own side, against the wall beside the door. Among the walls the best is `orca-full`: 15.3% success at
    the doorway, 19.8% in the corridor, 61.0% at the intersection.
  * The rows `..., waypoints` run the same classical robots on the same episodes with `robot.waypoints` (the
    `waypoints: true` of their grid entries): each robot plans its shortest path on the scene's map, inflated by its
    radius plus 0.15 m (`multicrowdnav.planning`), and heads for the next waypoint of it instead of its goal. In the
    open square the path is the straight line and the rows equal the plain ones.
    Waypoints take the robots round the walls, but the humans, who ignore them, still collide with them in the
    narrow parts: `orca-full` goes from 15.3% to 24.5% success at the doorway (timeouts 51.5% -> 38.0%, collisions
    33.2% -> 37.5%) and from 61.0% to 63.8% at the intersection; the corridor is unchanged (its robots see their
    goals: the path is the straight line). Without humans the same robots reach 97.8% at the doorway with
    waypoints, 41.1% without (30 episodes of R3H0).
episodes: 200
seed: 1000
max_steps: 150
models:
  straight-to-goal: goal
  ORCA robot: orca
  ORCA robot (full responsibility): orca-full
  social-force robot: sf
  MultiSoc R1H20: multisoc_r1h20_base
  MultiSoc R5H20: multisoc_r5h20
  ORCA robot, waypoints: {model: orca, waypoints: true}
  ORCA robot (full responsibility), waypoints: {model: orca-full, waypoints: true}
  social-force robot, waypoints: {model: sf, waypoints: true}
trained_on:
  MultiSoc R1H20: R1H20, no obstacles
  MultiSoc R5H20: R5H20, no obstacles
conditions:
  R3H10 doorway: {robots: 3, humans: 10, scenario: doorway}
  R3H10 corridor: {robots: 3, humans: 10, scenario: corridor}
  R3H10 intersection: {robots: 3, humans: 10, scenario: intersection}
  R3H10 square_crossing: {robots: 3, humans: 10, scenario: square_crossing}
