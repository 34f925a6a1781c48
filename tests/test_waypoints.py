"""The map planner (multicrowdnav.planning) and the robot.waypoints option of the engine."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import multicrowdnav
from multicrowdnav.obstacles import Circle, ObstacleMap, box, wall
from multicrowdnav.planning import NODE_OFFSET, WaypointPlanner, inflate_circle, inflate_polygon

CLEARANCE = 0.45


def _length(path: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def _taut_length(start: np.ndarray, goal: np.ndarray, centers: np.ndarray, radius: float) -> float:
    """Length of the shortest path from ``start`` to ``goal`` passing below discs (the lower chain of the convex
    hull of both ends and the discs), for ends above the discs."""
    angles = np.linspace(0.0, 2.0 * np.pi, 20000, endpoint=False)
    ring = np.concatenate([c + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1) for c in centers])
    points = sorted(map(tuple, np.concatenate([[start, goal], ring])))

    def cross(o: tuple, a: tuple, b: tuple) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple] = []
    for p in points:  # Andrew's monotone chain, lower hull from the leftmost point to the rightmost
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    return _length(np.array(lower))


def _assert_clear(obstacles: ObstacleMap, path: np.ndarray, clearance: float) -> None:
    """Every point of the polyline keeps ``clearance`` (to within the arcs' discretisation) from the obstacles."""
    for a, b in itertools.pairwise(path):
        points = a + np.linspace(0.0, 1.0, 200)[:, None] * (b - a)
        assert obstacles.clearance(points).min() >= clearance - 1e-6


def test_inflated_shapes_contain_the_exact_offset_and_stay_close() -> None:
    square = np.array(box((0.0, 0.0), (2.0, 2.0)).vertices)
    inflated, convex = inflate_polygon(square, 0.5)
    assert convex.all() and len(inflated) == 8  # two arc pieces per 90-degree corner
    shape = ObstacleMap([multicrowdnav.obstacles.Polygon(vertices=tuple(map(tuple, inflated)))])
    # every point at distance <= 0.5 of the square is inside the inflated polygon, which reaches at most 8% further
    angles = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    for corner in square:
        ring = corner + 0.5 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        assert (shape.clearance(ring) <= 1e-9).all()
    assert np.linalg.norm(inflated, axis=1).max() <= math.hypot(1, 1) + 0.5 / math.cos(math.pi / 8) + 1e-9
    octagon = inflate_circle((1.0, 2.0), 0.8)
    assert np.allclose(np.linalg.norm(octagon - [1.0, 2.0], axis=1), 0.8 / math.cos(math.pi / 8))


def test_straight_line_when_nothing_is_in_the_way() -> None:
    planner = WaypointPlanner(ObstacleMap([box((0.0, 5.0), (1.0, 1.0))]), CLEARANCE)
    path = planner.path(np.array([-3.0, 0.0]), np.array([3.0, 0.0]))
    assert np.array_equal(path, [[-3.0, 0.0], [3.0, 0.0]])


def test_path_around_an_l_shaped_wall_is_the_shortest() -> None:
    # an L: a wall down from (0, 1) to (0, -3), another west from (0, 1); the start in the L's pocket, the goal east
    obstacles = ObstacleMap([wall((0.0, -3.0), (0.0, 1.0), 0.2), wall((0.0, 1.0), (-3.0, 1.0), 0.2)])
    planner = WaypointPlanner(obstacles, CLEARANCE)
    start, goal = np.array([-1.5, -1.0]), np.array([2.0, -1.0])
    path = planner.path(start, goal)
    _assert_clear(obstacles, path, CLEARANCE)
    # the short way is under the vertical wall's lower end (over the top it must also round the western wall)
    assert path[1:-1, 1].min() <= -3.0 - CLEARANCE
    # the exact shortest path keeping a clearance r is the taut string around the discs of radius r at the wall's
    # two lower corners; the planner's keeps r = CLEARANCE + NODE_OFFSET, rounding its corners with 45-degree pieces
    exact = _taut_length(start, goal, np.array([[-0.1, -3.0], [0.1, -3.0]]), CLEARANCE)
    offset = _taut_length(start, goal, np.array([[-0.1, -3.0], [0.1, -3.0]]), CLEARANCE + NODE_OFFSET)
    assert exact <= _length(path) <= offset * 1.01
    distances = planner.goal_distances(goal)
    assert math.isclose(_length(path), planner.waypoints(start[None], goal[None], distances[None])[1][0])


def test_path_through_a_doorway_and_out_of_a_u_trap() -> None:
    doorway = multicrowdnav.make_config("R1H0", scenario="doorway")
    from multicrowdnav.scenarios import make_scenario

    obstacles = make_scenario(doorway).obstacles
    planner = WaypointPlanner(obstacles, CLEARANCE)
    path = planner.path(np.array([-4.0, 3.0]), np.array([4.0, 3.0]))
    _assert_clear(obstacles, path, CLEARANCE)
    assert len(path) == 4 and np.all(np.abs(path[1:3, 1]) < 0.6)  # through the door, the gap of its two jambs
    # a U open to the west, the robot inside, the goal behind its closed eastern side
    trap = ObstacleMap([wall((-1.0, 1.5), (2.0, 1.5), 0.2), wall((2.0, 1.5), (2.0, -1.5), 0.2),
                        wall((2.0, -1.5), (-1.0, -1.5), 0.2)])
    planner = WaypointPlanner(trap, CLEARANCE)
    path = planner.path(np.array([1.0, 0.0]), np.array([4.0, 0.0]))
    _assert_clear(trap, path, CLEARANCE)
    assert path[1, 0] < -1.0  # first out of the opening, away from the goal
    assert abs(_length(path) - planner.waypoints(np.array([[1.0, 0.0]]), np.array([[4.0, 0.0]]),
                                                 planner.goal_distances(np.array([4.0, 0.0]))[None])[1][0]) < 1e-9


def test_unreachable_goal_has_no_path() -> None:
    closed = ObstacleMap([Circle(center=(0.0, 0.0), radius=0.5), wall((-2.0, 2.0), (2.0, 2.0)),
                          wall((2.0, 2.0), (2.0, -2.0)), wall((2.0, -2.0), (-2.0, -2.0)),
                          wall((-2.0, -2.0), (-2.0, 2.0))])
    planner = WaypointPlanner(closed, CLEARANCE)
    with pytest.raises(ValueError, match="no path"):
        planner.path(np.array([1.2, 1.2]), np.array([5.0, 5.0]))
    _, length, _ = planner.waypoints(np.array([[1.2, 1.2]]), np.array([[5.0, 5.0]]),
                                     planner.goal_distances(np.array([5.0, 5.0]))[None])
    assert length[0] == np.inf


def test_a_goal_behind_a_closed_wall_is_an_error_at_reset() -> None:
    # a closed box room in an open scene: a goal inside it cannot be reached from outside, which the engine refuses
    # when it plans (at a reset or respawn), naming the robot, never an endless episode
    room = [{"start": [-1.5, -1.5], "end": [1.5, -1.5]}, {"start": [1.5, -1.5], "end": [1.5, 1.5]},
            {"start": [1.5, 1.5], "end": [-1.5, 1.5]}, {"start": [-1.5, 1.5], "end": [-1.5, -1.5]}]
    config = multicrowdnav.make_config("R1H0", obstacles=room, robot={"waypoints": True})
    engine = multicrowdnav.batched.BatchedMultiCrowdNav(config, 1, auto_reset=False)
    engine.reset(seeds=[0])
    engine.batch.position[0, 0] = [-5.0, 0.0]
    engine.batch.goal[0, 0] = [0.0, 0.0]
    with pytest.raises(ValueError, match="robot 0 of copy 0: its goal .* cannot be reached"):
        engine._plan_goals(0, [0])


@pytest.mark.parametrize("scenario", ["circle_crossing", "multi_robot", "square_crossing"])
def test_waypoints_change_nothing_without_walls(scenario: str) -> None:
    n_humans = 0 if scenario == "multi_robot" else 6
    plain = multicrowdnav.parallel_env(f"R3H{n_humans}", scenario=scenario)
    planned = multicrowdnav.parallel_env(f"R3H{n_humans}", scenario=scenario, robot={"waypoints": True})
    assert planned.engine.planner is None
    rng = np.random.default_rng(0)
    for env_seed in (0, 1):
        a, _ = plain.reset(seed=env_seed)
        b, _ = planned.reset(seed=env_seed)
        for _ in range(60):
            if not plain.agents:
                break
            actions = {agent: rng.uniform(-1, 1, 2) for agent in plain.agents}
            for obs_a, obs_b in zip(a.values(), b.values(), strict=True):
                for key in obs_a:
                    assert np.array_equal(obs_a[key], obs_b[key])
            a, ra, *_ = plain.step(actions)
            b, rb, *_ = planned.step(actions)
            assert ra == rb


def test_observed_goal_is_the_waypoint_and_reward_counts_path_progress() -> None:
    config = multicrowdnav.make_config("R1H0", scenario="doorway", robot={"waypoints": True})
    env = multicrowdnav.parallel_env(config)
    env.reset(seed=0)
    engine = env.engine
    engine.batch.position[0, 0] = [-4.0, 3.0]
    engine.batch.goal[0, 0] = [4.0, 3.0]
    engine.batch.prev_position[0, 0] = [-4.0, 3.0]
    engine._plan_goals(0, [0])
    engine.sense()
    obs, _ = engine.observe()
    waypoint = engine.waypoint[0, 0]
    assert np.allclose(obs["ego"][0, 4:6], waypoint - [-4.0, 3.0], atol=1e-6)  # goal relative to the position
    assert abs(waypoint[1]) < 0.6 and waypoint[0] < 0  # the near jamb of the door
    path_before = engine.path_distance[0, 0]
    # a step towards the waypoint: the reward's progress term is the path's shortening, not the straight line's
    direction = (waypoint - [-4.0, 3.0]) / np.linalg.norm(waypoint - [-4.0, 3.0])
    _, rewards, *_ = env.step({"robot_0": direction.astype(np.float32)})
    progress = path_before - engine.path_distance[0, 0]
    assert progress == pytest.approx(0.25, abs=1e-6)
    straight = 8.0 - np.linalg.norm(engine.batch.goal[0, 0] - engine.batch.position[0, 0])
    assert straight < 0.25 - 0.05  # the straight-line progress would be smaller
    assert rewards["robot_0"] == pytest.approx(config.reward.potential_factor * progress, abs=1e-6)


def test_orca_full_with_waypoints_goes_through_the_door() -> None:
    from sb3_multisoc.evaluation import evaluate
    from sb3_multisoc.evaluation.controllers import make_controller_factory

    factory = make_controller_factory("orca-full")
    plain = evaluate(factory, "R3H0", n_episodes=6, seed=1000, scenario="doorway")
    planned = evaluate(factory, "R3H0", n_episodes=6, seed=1000, scenario="doorway", robot={"waypoints": True})
    assert planned.metrics["success_rate"] >= 0.9
    assert planned.metrics["success_rate"] > plain.metrics["success_rate"] + 0.2


def test_waypoint_episodes_are_deterministic_and_pass_the_api_test() -> None:
    env = multicrowdnav.parallel_env("R3H5", scenario="intersection", robot={"waypoints": True})
    parallel_api_test(env, num_cycles=200)
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=7)
        trace = []
        for _ in range(40):
            if not env.agents:
                break
            obs, rewards, *_ = env.step({agent: obs[agent]["ego"][4:6] for agent in env.agents})
            trace.append((env.engine.waypoint.copy(), sorted(rewards.items())))
        runs.append(trace)
    assert len(runs[0]) == len(runs[1])
    for (wa, ra), (wb, rb) in zip(*runs, strict=True):
        assert np.array_equal(wa, wb) and ra == rb


def test_respawn_mode_replans_new_goals() -> None:
    import sb3_multisoc

    venv = sb3_multisoc.make_vec_env("R3H4", n_copies=2, seed=0, scenario="doorway", robot={"waypoints": True},
                                     monitor=False)
    venv.reset()
    engine = venv.venv
    rng = np.random.default_rng(0)
    done_any = False
    for _ in range(150):
        _, _, dones, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))
        done_any |= bool(dones.any())
        # after every step (respawns included) the waypoint is what the planner gives for the current state
        position = engine.batch.position[:, :3].reshape(-1, 2)
        goal = engine.batch.goal[:, :3].reshape(-1, 2)
        distances = np.stack([engine.planner.goal_distances(g) for g in goal])
        waypoint, _, _ = engine.planner.waypoints(position, goal, distances)
        assert np.array_equal(waypoint.reshape(2, 3, 2), engine.waypoint)
    assert done_any


# ------------------------------------------------------------------- waypoints that never point through a wall
#: a 0.2 m wall along x = 0 from y = -3 to 3 (faces at x = -0.1 and 0.1)
THIN_WALL = ObstacleMap([wall((0.0, -3.0), (0.0, 3.0), 0.2)])


def _plan_one(planner: WaypointPlanner, start, goal, look_ahead: float = 1.5):
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    distances = planner.goal_distances(goal)
    waypoint, length, _, ahead = planner.plan(start[None], goal[None], distances[None], look_ahead)
    return waypoint[0], float(length[0]), ahead[0]


def _assert_in_sight(obstacles: ObstacleMap, start, *targets) -> None:
    for target in targets:
        assert not obstacles.blocked(np.asarray(start, dtype=float), target), (start, target)


@pytest.mark.parametrize("start", [(-0.3, 0.0), (-0.45, 0.0), (-0.15, 2.9), (-0.4, -2.95)])
def test_a_robot_by_a_wall_never_observes_its_goal_through_it(start) -> None:
    """Issue 45's case: within the margin of a thin wall with its goal straight behind it, the robot once observed
    the goal through the wall (a 2.3 m straight line); it now plans from its free point round the wall's end."""
    planner = WaypointPlanner(THIN_WALL, CLEARANCE)
    goal = np.array([2.0, 0.0])
    waypoint, length, ahead = _plan_one(planner, start, goal)
    _assert_in_sight(THIN_WALL, start, waypoint, ahead)
    assert not np.array_equal(waypoint, goal) and abs(waypoint[1]) > 3.0  # round one end of the wall
    free = planner.free_point(np.array(start))
    around = min(np.linalg.norm(np.array(start) - end) + np.linalg.norm(end - goal) for end in ([0, 3], [0, -3]))
    assert around <= length < around + 2.0  # round an end of the wall, not through it
    path = planner.path(np.array(start), goal)
    assert np.allclose(path[1], free) and math.isclose(_length(path), length, rel_tol=1e-9)
    assert free[0] <= -0.1 - CLEARANCE or abs(free[1]) >= 3.0 + CLEARANCE * 0.9  # out of the inflated wall


def test_a_robot_nearer_a_wall_than_the_clearance_plans_a_finite_path() -> None:
    """A robot closer to a wall than the clearance, its goal out of sight behind a second wall: a path of finite
    length (a planner whose robot-to-node sight lines are blocked by the shape containing the robot finds none)."""
    obstacles = ObstacleMap([wall((0.0, -3.0), (0.0, 3.0), 0.2), wall((2.0, -1.0), (2.0, 5.0), 0.2)])
    planner = WaypointPlanner(obstacles, CLEARANCE)
    start, goal = np.array([-0.42, 1.0]), np.array([4.0, 2.0])
    assert obstacles.clearance(start) < CLEARANCE
    waypoint, length, ahead = _plan_one(planner, start, goal)
    assert math.isfinite(length)
    _assert_in_sight(obstacles, start, waypoint, ahead)
    engine_like = planner.waypoints(start[None], goal[None], planner.goal_distances(goal)[None])
    assert math.isfinite(engine_like[1][0])


def test_free_points_in_a_corner_and_by_a_pillar() -> None:
    # a room corner: two walls meeting at (0, 0); a robot 0.35 m from both lies inside both inflated walls
    corner = ObstacleMap([wall((-0.1, 0.0), (4.0, 0.0), 0.2), wall((0.0, -0.1), (0.0, 4.0), 0.2)])
    planner = WaypointPlanner(corner, CLEARANCE)
    start = np.array([0.45, 0.45])
    free = planner.free_point(start)
    # the nearest free point is the reflex corner of the union, where both inflated faces (at 0.55) cross
    assert np.allclose(free, [0.1 + CLEARANCE, 0.1 + CLEARANCE], atol=1e-5)
    waypoint, length, ahead = _plan_one(planner, start, [3.0, 3.0])
    assert np.array_equal(waypoint, [3.0, 3.0]) and math.isfinite(length)
    # a pillar: inside its inflated octagon, with the goal behind it
    pillar = ObstacleMap([Circle(center=(0.0, 0.0), radius=0.3)])
    planner = WaypointPlanner(pillar, CLEARANCE)
    for angle in np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False):
        start = 0.65 * np.array([math.cos(angle), math.sin(angle)])
        waypoint, length, ahead = _plan_one(planner, start, -3.0 * start / 0.65)
        assert math.isfinite(length)
        _assert_in_sight(pillar, start, waypoint, ahead)


def test_a_robot_in_a_door_jamb_observes_a_waypoint_in_sight() -> None:
    from multicrowdnav.scenarios import make_scenario

    obstacles = make_scenario(multicrowdnav.make_config("R1H0", scenario="doorway")).obstacles
    planner = WaypointPlanner(obstacles, CLEARANCE)
    jambs = obstacles.vertex[np.abs(obstacles.vertex[:, 1]) == np.abs(obstacles.vertex[:, 1]).min()]
    rng = np.random.default_rng(0)
    checked = 0
    for corner in jambs:
        for _ in range(40):  # points between 0.31 and 0.44 m of the jamb's corner: inside its inflated shape
            angle = rng.uniform(0.0, 2.0 * np.pi)
            start = corner + rng.uniform(0.31, 0.44) * np.array([math.cos(angle), math.sin(angle)])
            if obstacles.clearance(start) <= 0.3:
                continue
            for goal in ([-4.0, 3.0], [4.0, -3.0], [4.0, 3.0], [-4.0, -3.0]):
                waypoint, length, ahead = _plan_one(planner, start, goal)
                assert math.isfinite(length)
                _assert_in_sight(obstacles, start, waypoint, ahead)
                checked += 1
    assert checked > 100


WALLED_SCENARIOS = ["corridor", "doorway", "intersection", "random_obstacles"]


@pytest.mark.parametrize("scenario", WALLED_SCENARIOS)
def test_the_observed_waypoint_is_always_in_sight_in_every_walled_scenario(scenario: str) -> None:
    """Property over many resets: the segment from each robot to its observed waypoint (and to its look-ahead point)
    crosses no real obstacle, for the robots where the scenario spawns them and for robots put anywhere within the
    margin of a wall (closer than the clearance), with the engine's own goals."""
    config = multicrowdnav.make_config("R3H0", scenario=scenario, robot={"waypoints": True,
                                                                       "waypoint_look_ahead": 1.5})
    engine = multicrowdnav.batched.BatchedMultiCrowdNav(config, 4, auto_reset=False)
    obstacles = engine.batch.obstacles
    planner = engine.planner
    x0, y0, x1, y1 = obstacles.bounds()
    rng = np.random.default_rng(1)
    near_walls = 0
    for seed in range(6):
        engine.reset(seeds=[10 * seed + c for c in range(4)])
        position = engine.batch.position[:, :3].reshape(-1, 2)
        for p, w, a in zip(position, engine.waypoint.reshape(-1, 2), engine.look_ahead_point.reshape(-1, 2),
                           strict=True):
            _assert_in_sight(obstacles, p, w, a)
        goal = engine.batch.goal[:, :3].reshape(-1, 2)
        distances = engine.node_distance.reshape(len(goal), -1)
        # robots moved to random points within the clearance of a wall (where a robot of radius 0.3 can be)
        points = rng.uniform([x0, y0], [x1, y1], size=(4000, 2))
        gap = obstacles.clearance(points)
        points = points[(gap > config.robot.radius) & (gap < CLEARANCE)][: 20 * len(goal)]
        near_walls += len(points)
        index = np.arange(len(points)) % len(goal)
        waypoint, length, _, ahead = planner.plan(points, goal[index], distances[index], 1.5)
        assert not obstacles.blocked(points, waypoint).any()
        assert not obstacles.blocked(points, ahead).any()
    assert near_walls > 300


def test_look_ahead_point_lies_on_the_path_a_set_distance_ahead() -> None:
    doorway = multicrowdnav.make_config("R1H0", scenario="doorway")
    from multicrowdnav.scenarios import make_scenario

    obstacles = make_scenario(doorway).obstacles
    planner = WaypointPlanner(obstacles, CLEARANCE, sight_clearance=0.3)
    start, goal = np.array([-4.0, 3.0]), np.array([4.0, 3.0])
    path = planner.path(start, goal)
    waypoint, length, ahead = _plan_one(planner, start, goal, look_ahead=1.5)
    assert np.array_equal(waypoint, path[1])
    assert math.isclose(np.linalg.norm(ahead - start), 1.5, rel_tol=1e-9)  # on the first, long leg
    # near the door's first corner the point is past the corner, further than the corner itself
    near = path[1] + 0.3 * (start - path[1]) / np.linalg.norm(start - path[1])
    waypoint, _, ahead = _plan_one(planner, near, goal, look_ahead=1.5)
    assert np.allclose(waypoint, path[1])
    assert np.linalg.norm(ahead - near) > 0.6
    _assert_in_sight(obstacles, near, ahead)
    assert obstacles.clearance(near + np.linspace(0, 1, 100)[:, None] * (ahead - near)).min() >= 0.3 - 1e-6
    # short of the goal: the goal itself
    _, _, ahead = _plan_one(planner, goal - [0.5, 0.0], goal, look_ahead=1.5)
    assert np.array_equal(ahead, goal)


def test_look_ahead_off_changes_nothing_and_needs_waypoints() -> None:
    """``waypoint_look_ahead`` unset and 0 give the same episodes bit for bit, in a walled scene and an open one."""
    for scenario, n_humans in (("doorway", 3), ("circle_crossing", 5)):
        envs = [multicrowdnav.parallel_env(f"R2H{n_humans}", scenario=scenario, robot=robot)
                for robot in ({"waypoints": True}, {"waypoints": True, "waypoint_look_ahead": 0.0})]
        traces = []
        for env in envs:
            obs, _ = env.reset(seed=3)
            trace = []
            for _ in range(30):
                if not env.agents:
                    break
                trace.append({a: {k: v.copy() for k, v in o.items()} for a, o in obs.items()})
                obs, rewards, *_ = env.step({a: obs[a]["ego"][4:6] for a in env.agents})
                trace.append(dict(rewards))
            traces.append(trace)
        assert len(traces[0]) == len(traces[1]) > 10
        for a, b in zip(*traces, strict=True):
            if isinstance(next(iter(a.values())), dict):
                for agent in a:
                    for key in a[agent]:
                        assert np.array_equal(a[agent][key], b[agent][key])
            else:
                assert a == b
    with pytest.raises(ValueError, match="robot.waypoint_look_ahead=1.5 needs robot.waypoints=True"):
        multicrowdnav.parallel_env("R1H0", scenario="doorway", robot={"waypoint_look_ahead": 1.5})
    with pytest.raises(ValueError, match="robot.waypoint_look_ahead"):
        multicrowdnav.make_config("R1H0", robot={"waypoint_look_ahead": -1.0})


def test_look_ahead_in_an_open_scene_is_on_the_straight_line() -> None:
    env = multicrowdnav.parallel_env("R2H4", robot={"waypoints": True, "waypoint_look_ahead": 1.5})
    obs, _ = env.reset(seed=0)
    world = env.engine.batch
    for j, agent in enumerate(env.agents):
        to_goal = world.goal[0, j] - world.position[0, j]
        expected = to_goal * min(1.0, 1.5 / np.linalg.norm(to_goal))
        assert np.allclose(obs[agent]["ego"][4:6], expected, atol=1e-6)
