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
