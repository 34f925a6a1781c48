"""Obstacle sensing: walls block lines of sight; robots sense obstacle points as graph nodes (the 3-label layout)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from multicrowdnav import MultiCrowdNavEnv, ObservationLayout
from multicrowdnav.batched import BatchedMultiCrowdNav
from multicrowdnav.config import make_config
from multicrowdnav.observation import (
    LABELS_WITH_OBSTACLES,
    build_batch_observations,
    node_feature_size,
    observation_space,
)
from multicrowdnav.obstacles import Circle, ObstacleMap, Polygon, box, wall
from multicrowdnav.sensing import obstacle_nodes, visibility_matrix

#: a wall, a box and a pillar around the origin
SCENE = (
    {"start": [-3.0, 1.0], "end": [3.0, 1.0]},
    {"vertices": [[-1.0, -3.0], [1.0, -3.0], [1.0, -2.0], [-1.0, -2.0]]},
    {"center": [3.0, -2.0], "radius": 0.5},
)


def _env(env_id: str = "R2H5", obstacles=SCENE, **overrides) -> MultiCrowdNavEnv:
    env = MultiCrowdNavEnv(make_config(env_id, obstacles=list(obstacles), **overrides))
    env.reset(seed=0)
    return env


def _place(env: MultiCrowdNavEnv, position, heading=None, velocity=None) -> tuple[dict, np.ndarray]:
    """Put every entity at ``position`` (heading, velocity), sense, and return ``engine.observe()``."""
    world = env.world
    position = np.asarray(position, dtype=np.float64)
    velocity = np.zeros_like(position) if velocity is None else np.asarray(velocity, dtype=np.float64)
    world.position[:] = position
    world.prev_position[:] = position - velocity * world.time_step
    world.velocity[:] = velocity
    world.heading[:] = 0.0 if heading is None else heading
    env.engine.sense()
    return env.engine.observe()


def _random_free_positions(env: MultiCrowdNavEnv, rng: np.random.Generator, half_width: float = 6.0) -> np.ndarray:
    """One position per entity, clear of every obstacle (by the entity's radius) and of the other entities."""
    world = env.world
    obstacles = world.obstacles
    out = np.zeros((world.n_entities, 2))
    for i in range(world.n_entities):
        while True:
            p = rng.uniform(-half_width, half_width, 2)
            clear = obstacles.clearance(p) > world.radius[i] + 0.05
            if clear and (i == 0 or np.hypot(*(out[:i] - p).T).min() > world.radius[i] + world.radius[:i].max()):
                out[i] = p
                break
    return out


# ---------------------------------------------------------------------- independent references
def _hidden_by_sampling(obstacles: ObstacleMap, p: np.ndarray, q: np.ndarray, n: int = 2000) -> bool:
    """The open segment ``p``-``q`` passes through the inside of an obstacle (tested at ``n`` points)."""
    s = np.linspace(0.0, 1.0, n + 2)[1:-1]
    s = s[s < 1.0 - 1e-4 / max(np.hypot(*(q - p)), 1e-9)]  # not right at q, which lies on an obstacle's surface
    return bool((obstacles.clearance(p + s[:, None] * (q - p)) < -1e-9).any())


def _expected_obstacle_points(
    obstacles: ObstacleMap, p: np.ndarray, heading: float, radius: float, sensor_range: float, fov_deg: float
) -> list[np.ndarray]:
    """The obstacle points a robot at ``p`` senses, by brute force (nearest points, sampled lines of sight)."""
    candidates = []
    for e in range(obstacles.n_vertices):
        a, b = obstacles.vertex[e], obstacles.vertex[obstacles.next_vertex[e]]
        t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        candidates.append(a + t * (b - a))
    for c, r in zip(obstacles.circle_center, obstacles.circle_radius, strict=True):
        candidates.append(c + r * (p - c) / np.hypot(*(p - c)))
    out: list[np.ndarray] = []
    for q in candidates:
        d = q - p
        dist = float(np.hypot(*d))
        if dist - radius > sensor_range:
            continue
        if fov_deg < 360.0:
            angle = (math.atan2(d[1], d[0]) - heading + math.pi) % (2 * math.pi) - math.pi
            if abs(angle) > math.radians(fov_deg) / 2:
                continue
        if _hidden_by_sampling(obstacles, p, q):
            continue
        if any(np.abs(q - kept).max() < 1e-6 for kept in out):
            continue
        out.append(q)
    return out


def _obstacle_rows(obs: dict, row: int, layout: ObservationLayout) -> np.ndarray:
    nodes = obs["nodes"][row]
    filled = obs["node_mask"][row] > 0
    return nodes[filled & (nodes[:, layout.label_obstacle] == 1.0)]


def _as_set(points) -> list[tuple[float, float]]:
    """Hand-built points (exact up to float32) as a sorted list, for readable comparisons."""
    return sorted((round(float(x), 4), round(float(y), 4)) for x, y in points)


def _assert_same_points(got, expected, atol: float = 1e-4) -> None:
    """The same points in any order (float32 observations against float64 references)."""
    got = np.asarray(got, dtype=np.float64).reshape(-1, 2)
    expected = np.asarray(expected, dtype=np.float64).reshape(-1, 2)
    assert len(got) == len(expected), (got, expected)
    if len(got):
        gap = np.abs(got[:, None] - expected[None]).max(axis=-1)
        assert (gap.min(axis=0) < atol).all() and (gap.min(axis=1) < atol).all(), (got, expected)


def _same_draws(env: MultiCrowdNavEnv, like: MultiCrowdNavEnv) -> None:
    """Give ``env`` the radii, preferred speeds and goals of ``like`` (the spawns may differ with the map)."""
    for name in ("radius", "v_pref", "goal"):
        getattr(env.world, name)[:] = getattr(like.world, name)


# ---------------------------------------------------------------------- layout
def test_layout_with_obstacles_decodes_and_names_the_obstacle_label() -> None:
    plain = ObservationLayout.from_space(observation_space(6, 3))
    assert plain == ObservationLayout(n_nodes=7, n_predictions=3) and not plain.has_obstacles
    with pytest.raises(ValueError, match="is_obstacle"):
        _ = plain.label_obstacle
    space = observation_space(6, 3, obstacles=True)
    layout = ObservationLayout.from_space(space)
    assert layout == ObservationLayout(n_nodes=7, n_predictions=3, label_names=LABELS_WITH_OBSTACLES)
    assert layout.has_obstacles and layout.n_labels == 3
    assert space["nodes"].shape == (7, 2 * 4 + 3) == (7, node_feature_size(3, obstacles=True))
    assert (layout.label_robot, layout.label_human, layout.label_obstacle) == (8, 9, 10)
    assert layout.labels == slice(8, 11) and plain.labels == slice(8, 10)
    assert layout.space() == space
    assert ObservationLayout.from_observation(space.sample()) == layout
    for k in (0, 1, 5):  # every K, both label counts
        for obstacles in (False, True):
            s = observation_space(2, k, obstacles=obstacles)
            assert ObservationLayout.from_space(s) == ObservationLayout.for_scene(3, k, obstacles)
    with pytest.raises(ValueError, match="label_names"):
        ObservationLayout(3, 1, label_names=("is_robot", "is_human", "is_obstacle", "is_door"))
    bad = spaces.Dict({**observation_space(2, 0).spaces, "nodes": spaces.Box(-1, 1, shape=(3, 3))})
    with pytest.raises(ValueError, match="MultiCrowdNav observation"):
        ObservationLayout.from_space(bad)


def test_engine_space_has_obstacle_layout_only_with_obstacles() -> None:
    with_walls = _env()
    assert ObservationLayout.from_space(with_walls.observation_space("robot_0")).has_obstacles
    without = MultiCrowdNavEnv("R2H5")
    cfg = without.config
    assert without.observation_space("robot_0") == observation_space(cfg.max_observed, cfg.n_predictions)


# ---------------------------------------------------------------------- line of sight
def test_wall_blocks_the_visibility_matrix_both_ways() -> None:
    obstacles = ObstacleMap([wall([-2.0, 0.0], [2.0, 0.0])])
    position = np.array([[0.0, -1.0], [0.0, 1.0], [1.0, -1.5], [5.0, 1.0]])  # 0 | 1 across the wall
    n = len(position)
    args = (np.zeros(n), np.full(n, 0.3), np.full(n, 10.0), np.full(n, 2 * math.pi))
    plain = visibility_matrix(position, *args)
    sees = visibility_matrix(position, *args, obstacles=obstacles)
    assert plain.all()
    assert not sees[0, 1] and not sees[1, 0]  # straight through the wall
    assert not sees[2, 1] and not sees[1, 2]
    assert sees[0, 2] and sees[2, 0]  # same side
    assert sees[1, 3] and sees[0, 3] and sees[2, 3]  # (5, 1) is past the wall's end from 0 and 2
    np.testing.assert_array_equal(np.diag(sees), True)
    # an empty map is the plain kernel
    np.testing.assert_array_equal(visibility_matrix(position, *args, obstacles=ObstacleMap()), plain)


def test_pillar_blocks_and_grazing_does_not() -> None:
    obstacles = ObstacleMap([Circle(center=(0.0, 0.0), radius=0.5)])
    # pairs across the pillar (radius 0.5) at heights 0, 0.4 (through it), 0.5 (tangent) and 0.6 (above it)
    position = np.array([[x, y] for y in (0.0, 0.4, 0.5, 0.6) for x in (-2.0, 2.0)])
    n = len(position)
    sees = visibility_matrix(position, np.zeros(n), np.full(n, 0.1), np.full(n, 10.0), np.full(n, 2 * math.pi),
                             obstacles=obstacles)
    assert [bool(sees[2 * m, 2 * m + 1]) for m in range(4)] == [False, False, True, True]
    np.testing.assert_array_equal(sees, sees.T)


def test_visibility_matrix_matches_sampled_lines_of_sight() -> None:
    env = _env("R3H12", robot={"sensor_range": 20.0})
    rng = np.random.default_rng(1)
    world = env.world
    for _ in range(5):
        position = _random_free_positions(env, rng)
        _place(env, position, heading=rng.uniform(-math.pi, math.pi, world.n_entities))
        plain = visibility_matrix(world.position, world.heading, world.radius, env.engine._sensor_range,
                                  env.engine._fov)
        for i in range(world.n_entities):
            for k in range(world.n_entities):
                if i != k:
                    hidden = _hidden_by_sampling(world.obstacles, position[i], position[k])
                    assert env.visibility[i, k] == (plain[i, k] and not hidden), (i, k)
                    # the kernel's test is ObstacleMap.blocked's, exactly
                    assert hidden == bool(world.obstacles.blocked(position[i], position[k])), (i, k)


def test_entity_behind_a_wall_is_not_in_the_observation() -> None:
    env = _env("R1H2", obstacles=[{"start": [-3.0, 1.0], "end": [3.0, 1.0]}], robot={"sensor_range": 20.0})
    # robot at the origin; human 1 straight behind the wall, human 2 on the robot's side
    obs, n_unobserved = _place(env, [[0.0, 0.0], [0.0, 2.0], [1.0, -1.0]])
    layout = ObservationLayout.from_space(env.observation_space("robot_0"))
    assert not env.visibility[0, 1] and not env.visibility[1, 0] and env.visibility[0, 2]
    humans = obs["nodes"][0][(obs["node_mask"][0] > 0) & (obs["nodes"][0][:, layout.label_human] == 1.0)]
    np.testing.assert_allclose(humans[:, layout.node_position(0)], [[1.0, -1.0]])
    assert n_unobserved[0] == 0  # a hidden entity is not "seen but dropped"
    # with the wall gone both are seen
    open_env = _env("R1H2", obstacles=[{"start": [10.0, 10.0], "end": [11.0, 10.0]}], robot={"sensor_range": 20.0})
    obs, _ = _place(open_env, [[0.0, 0.0], [0.0, 2.0], [1.0, -1.0]])
    humans = obs["nodes"][0][(obs["node_mask"][0] > 0) & (obs["nodes"][0][:, layout.label_human] == 1.0)]
    assert _as_set(humans[:, 0:2]) == _as_set([[0.0, 2.0], [1.0, -1.0]])


# ---------------------------------------------------------------------- obstacle nodes
def test_box_nodes_are_nearest_points_with_corners_merged_and_the_back_edge_hidden() -> None:
    obstacles = ObstacleMap([box([0.0, 3.0], [2.0, 2.0])])  # x in [-1, 1], y in [2, 4]
    args = (np.zeros(1), np.full(1, 0.3), np.full(1, 10.0), np.full(1, 2 * math.pi), obstacles)
    points, count = obstacle_nodes(np.array([[0.0, 0.0]]), *args)
    # bottom edge: its foot (0, 2); the side edges: the corners (+-1, 2); the top edge's (0, 4) is behind the box
    assert _as_set(points[0, : count[0]]) == _as_set([[0.0, 2.0], [1.0, 2.0], [-1.0, 2.0]])
    points, count = obstacle_nodes(np.array([[3.0, 0.0]]), *args)
    # the corner (1, 2) is the nearest point of both the bottom and the right edge: one node
    assert _as_set(points[0, : count[0]]) == _as_set([[1.0, 2.0], [1.0, 4.0], [-1.0, 2.0]])


def test_obstacle_nodes_in_the_observation() -> None:
    env = _env("R1H1", obstacles=[{"start": [-3.0, 1.0], "end": [3.0, 1.0]}], robot={"sensor_range": 20.0})
    layout = ObservationLayout.from_space(env.observation_space("robot_0"))
    obs, n_unobserved = _place(env, [[0.0, 0.0], [0.5, -0.5]])
    nodes, mask, visibility = obs["nodes"][0], obs["node_mask"][0], obs["visibility"][0]
    # slot 0 the robot, slot 1 the human (0.71 m), then the wall's front foot (0, 0.9) and its corners
    np.testing.assert_array_equal(mask, [1.0] * 5 + [0.0] * (layout.n_nodes - 5))
    np.testing.assert_allclose(nodes[1, 0:2], [0.5, -0.5])
    np.testing.assert_allclose(nodes[2, 0:2], [0.0, 0.9], atol=1e-6)
    assert _as_set(nodes[3:5, 0:2]) == _as_set([[-3.0, 0.9], [3.0, 0.9]])
    # labels, static predictions, padding
    np.testing.assert_array_equal(nodes[1, layout.labels], [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(nodes[2:5, layout.labels], [[0.0, 0.0, 1.0]] * 3)
    for step in range(1, layout.n_predictions + 1):
        np.testing.assert_array_equal(nodes[2:5, layout.node_position(step)], nodes[2:5, layout.node_position(0)])
    np.testing.assert_array_equal(nodes[5:], 0.0)
    # visibility: the robot sees every node; an obstacle node sees only itself
    np.testing.assert_array_equal(visibility[0, :5], 1.0)
    np.testing.assert_array_equal(visibility[2:5, :5], np.eye(5)[2:5])
    np.testing.assert_array_equal(visibility[1, 2:5], 0.0)
    np.testing.assert_array_equal(visibility[5:], 0.0)
    np.testing.assert_array_equal(visibility[:, 5:], 0.0)
    assert n_unobserved[0] == 0
    assert env.observation_space("robot_0").contains({k: v[0] for k, v in obs.items()})


def test_obstacle_nodes_share_the_slots_and_only_entities_count_as_unobserved() -> None:
    obstacles = [{"start": [-3.0, 1.0], "end": [3.0, 1.0]}]
    env = _env("R1H3", obstacles=obstacles, max_observed=2, robot={"sensor_range": 20.0})
    layout = ObservationLayout.from_space(env.observation_space("robot_0"))
    # the wall's foot (0.9 m) comes before humans at 1.5 m and 2 m: one human fits, two are dropped
    obs, n_unobserved = _place(env, [[0.0, 0.0], [1.5, 0.0], [-2.0, 0.0], [0.0, -2.5]])
    nodes = obs["nodes"][0]
    np.testing.assert_allclose(nodes[1, 0:2], [0.0, 0.9], atol=1e-6)
    assert nodes[1, layout.label_obstacle] == 1.0
    np.testing.assert_allclose(nodes[2, 0:2], [1.5, 0.0])
    assert n_unobserved[0] == 2
    # with the humans near, the wall points are the ones dropped, and they are not counted
    obs, n_unobserved = _place(env, [[0.0, 0.0], [0.6, 0.0], [-0.7, 0.0], [0.0, -0.8]])
    assert (obs["nodes"][0][:, layout.label_obstacle] == 0.0).all()
    assert n_unobserved[0] == 1


def test_range_and_field_of_view_cut_obstacle_nodes() -> None:
    obstacles = ObstacleMap([wall([-3.0, 1.0], [3.0, 1.0])])  # front edge y = 0.9
    p = np.array([[0.0, 0.0]])
    radius = np.full(1, 0.3)
    full = np.full(1, 2 * math.pi)
    # range is measured from the robot's surface: the foot is 0.9 - 0.3 = 0.6 m away
    for sensor_range, expected in ((0.59, 0), (0.61, 1)):
        _, count = obstacle_nodes(p, np.zeros(1), radius, np.full(1, sensor_range), full, obstacles)
        assert count[0] == expected
    # facing away from the wall (90 deg FoV), nothing; facing it, the foot only (the corners are at +-73 deg)
    points, count = obstacle_nodes(p, np.full(1, -math.pi / 2), radius, np.full(1, 10.0), np.radians([90.0]),
                                   obstacles)
    assert count[0] == 0
    points, count = obstacle_nodes(p, np.full(1, math.pi / 2), radius, np.full(1, 10.0), np.radians([90.0]),
                                   obstacles)
    assert _as_set(points[0, : count[0]]) == _as_set([[0.0, 0.9]])


def test_nearer_wall_hides_the_one_behind() -> None:
    obstacles = ObstacleMap([wall([-3.0, 1.0], [3.0, 1.0]), wall([-1.0, 3.0], [1.0, 3.0]),
                             Circle(center=(0.0, 5.0), radius=0.5)])
    points, count = obstacle_nodes(np.array([[0.0, 0.0]]), np.zeros(1), np.full(1, 0.3), np.full(1, 20.0),
                                   np.full(1, 2 * math.pi), obstacles)
    # the second wall and the pillar lie entirely in the first wall's shadow
    assert _as_set(points[0, : count[0]]) == _as_set([[0.0, 0.9], [3.0, 0.9], [-3.0, 0.9]])


@pytest.mark.parametrize("fov_deg", [360.0, 150.0])
def test_observation_matches_brute_force(fov_deg: float) -> None:
    env = _env("R3H6", max_observed=40, robot={"sensor_range": 6.0, "fov_deg": fov_deg})
    layout = ObservationLayout.from_space(env.observation_space("robot_0"))
    world = env.world
    rng = np.random.default_rng(2)
    n_obstacle_nodes = 0
    for _ in range(6):
        position = _random_free_positions(env, rng)
        obs, n_unobserved = _place(env, position, heading=rng.uniform(-math.pi, math.pi, world.n_entities),
                                   velocity=rng.uniform(-1, 1, (world.n_entities, 2)))
        np.testing.assert_array_equal(n_unobserved, 0)
        for j in range(world.n_robots):
            expected = _expected_obstacle_points(world.obstacles, position[j], world.heading[j], world.radius[j],
                                                 6.0, fov_deg)
            got = _obstacle_rows(obs, j, layout)
            _assert_same_points(got[:, 0:2], [q - position[j] for q in expected])
            n_obstacle_nodes += len(expected)
            # slots sorted by distance to the node, entities and obstacle points together
            filled = obs["node_mask"][j] > 0
            distance = np.hypot(*obs["nodes"][j][filled][1:, 0:2].T)
            assert (np.diff(distance) >= -1e-6).all()
            # padding is zero
            np.testing.assert_array_equal(obs["nodes"][j][~filled], 0.0)
            np.testing.assert_array_equal(obs["visibility"][j][~filled], 0.0)
            np.testing.assert_array_equal(obs["visibility"][j][:, ~filled], 0.0)
            # the entity slots are the entities j sees (lines of sight included)
            entities = obs["nodes"][j][filled & (obs["nodes"][j][:, layout.label_obstacle] == 0.0)][1:]
            seen = [k for k in range(world.n_entities) if k != j and env.visibility[j, k]]
            _assert_same_points(entities[:, 0:2], position[seen] - position[j])
    assert n_obstacle_nodes > 10  # the scenes did exercise obstacle nodes


def test_obstacle_list_order_does_not_change_observations() -> None:
    env = _env("R3H6", robot={"sensor_range": 8.0, "fov_deg": 200.0})
    shuffled = (
        Circle(center=(3.0, -2.0), radius=0.5),
        Polygon(vertices=((1.0, -2.0), (1.0, -3.0), (-1.0, -3.0), (-1.0, -2.0))),  # clockwise, another start
        SCENE[0],
    )
    other = _env("R3H6", obstacles=shuffled, robot={"sensor_range": 8.0, "fov_deg": 200.0})
    _same_draws(other, env)
    rng = np.random.default_rng(3)
    for _ in range(5):
        position = _random_free_positions(env, rng)
        heading = rng.uniform(-math.pi, math.pi, env.world.n_entities)
        velocity = rng.uniform(-1, 1, (env.world.n_entities, 2))
        a, unobserved_a = _place(env, position, heading, velocity)
        b, unobserved_b = _place(other, position, heading, velocity)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        np.testing.assert_array_equal(unobserved_a, unobserved_b)


def test_without_obstacles_the_observation_is_the_plain_one() -> None:
    """A map with no obstacle runs today's kernels; an obstacle nobody senses changes only the label column."""
    plain = _env("R3H8", obstacles=())
    far = _env("R3H8", obstacles=[{"center": [500.0, 500.0], "radius": 1.0}])
    _same_draws(far, plain)
    assert not hasattr(plain.engine, "_obstacle_nodes")
    rng = np.random.default_rng(4)
    layout = ObservationLayout.from_space(far.observation_space("robot_0"))
    for _ in range(5):
        position = rng.uniform(-6, 6, (plain.world.n_entities, 2))
        heading = rng.uniform(-math.pi, math.pi, plain.world.n_entities)
        velocity = rng.uniform(-1, 1, (plain.world.n_entities, 2))
        a, unobserved_a = _place(plain, position, heading, velocity)
        b, unobserved_b = _place(far, position, heading, velocity)
        assert a["nodes"].shape[-1] + 1 == b["nodes"].shape[-1]
        np.testing.assert_array_equal(b["nodes"][..., layout.label_obstacle], 0.0)
        np.testing.assert_array_equal(np.delete(b["nodes"], layout.label_obstacle, axis=-1), a["nodes"])
        for key in ("ego", "node_mask", "visibility"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        np.testing.assert_array_equal(unobserved_a, unobserved_b)
        # and the plain path equals build_batch_observations without obstacle arguments
        engine, world = plain.engine, plain.world
        direct, _ = build_batch_observations(
            world.position[None], world.velocity[None], world.goal[None], world.heading[None], world.radius[None],
            world.v_pref[None], engine.predictions, world.is_robot, engine.visibility, world.n_robots,
            plain.config.max_observed,
        )
        for key in a:
            np.testing.assert_array_equal(a[key], direct[key], err_msg=key)


def test_batched_engine_keeps_each_copys_obstacle_nodes_through_respawns_and_resets() -> None:
    config = make_config("R2H4", obstacles=list(SCENE), mode="respawn", max_steps=8)
    engine = BatchedMultiCrowdNav(config, n_copies=3)
    engine.reset(seeds=[0, 1, 2])
    rng = np.random.default_rng(5)
    events = 0
    for _ in range(20):
        obs, _, _, truncated, infos = engine.step(rng.uniform(-1, 1, (engine.n_envs, 2)).astype(np.float32))
        events += int(truncated.any()) + sum("robot_episode_done" in info for info in infos)
        # the step re-sensed only the copies that respawned or reset: a full sense gives the same observation
        engine.sense()
        fresh, _ = engine.observe()
        one, _ = engine.observe(slice(1, 2))
        for key, value in obs.items():
            np.testing.assert_array_equal(value, fresh[key], err_msg=key)
            np.testing.assert_array_equal(one[key], value[2:4], err_msg=key)
            assert all(engine.observation_space[key].contains(row) for row in value), key
    assert events > 0


def test_observations_stay_in_the_space_over_a_rollout() -> None:
    env = _env("R3H8")
    space = env.observation_space("robot_0")
    rng = np.random.default_rng(6)
    n_obstacle_nodes = 0
    layout = ObservationLayout.from_space(space)
    obs, _ = env.reset(seed=6)
    for _ in range(60):
        if not env.agents:
            obs, _ = env.reset()
        for o in obs.values():
            assert space.contains(o)
            n_obstacle_nodes += int((o["nodes"][:, layout.label_obstacle] == 1.0).sum())
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    assert n_obstacle_nodes > 0


# ---------------------------------------------------------------------- policies and controllers
def _obstacle_batch(env_id: str = "R3H6", n_steps: int = 8) -> tuple[spaces.Dict, dict[str, th.Tensor]]:
    env = _env(env_id, mode="respawn")
    rng = np.random.default_rng(7)
    obs, _ = env.reset(seed=7)
    batch: dict[str, list] = {key: [] for key in obs["robot_0"]}
    for _ in range(n_steps):
        for agent in env.agents:
            for key, value in obs[agent].items():
                batch[key].append(value)
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    return env.observation_space("robot_0"), {key: th.as_tensor(np.stack(v)) for key, v in batch.items()}


def test_multisoc_and_attngraph_run_forward_and_backward_on_obstacle_observations() -> None:
    from sb3_multisoc.policies import MultiSocExtractor
    from sb3_multisoc.policies.attngraph import AttnGraphExtractor

    space, batch = _obstacle_batch()
    layout = ObservationLayout.from_space(space)
    assert (batch["nodes"][..., layout.label_obstacle] == 1.0).any()
    n = batch["ego"].shape[0]
    th.manual_seed(0)
    extractors = (
        MultiSocExtractor(space, node_hidden=16, node_size=16, n_head=4, gat_hidden=16, gat_width=16, gat_heads=2,
                          ego_hidden=16, embed_size=8),
        AttnGraphExtractor(space, node_hidden=16, node_size=16, hh_heads=2, ego_hidden=16, embed_size=8),
    )
    for extractor in extractors:
        features = extractor(batch)
        assert features.shape == (n, extractor.features_dim) and th.isfinite(features).all()
        features.square().mean().backward()
        grads = [p.grad for p in extractor.parameters() if p.grad is not None]
        assert grads and all(th.isfinite(g).all() for g in grads)
        # obstacle nodes reach the output: dropping them from the graph changes it
        no_walls = dict(batch, node_mask=batch["node_mask"] * (batch["nodes"][..., layout.label_obstacle] == 0))
        with th.no_grad():
            assert not th.allclose(extractor(no_walls), features.detach())


def test_attngraph_tells_obstacle_points_from_humans() -> None:
    from sb3_multisoc.policies.attngraph import AttnGraphExtractor

    space, batch = _obstacle_batch()
    layout = ObservationLayout.from_space(space)
    th.manual_seed(0)
    extractor = AttnGraphExtractor(space, node_hidden=16, node_size=16, hh_heads=2, ego_hidden=16, embed_size=8)
    with th.no_grad():
        base = extractor(batch)
        relabelled = dict(batch, nodes=batch["nodes"].clone())
        column = relabelled["nodes"][..., layout.label_obstacle]
        relabelled["nodes"][..., layout.label_obstacle] = th.where(batch["node_mask"] > 0, 1.0 - column, column)
        assert not th.allclose(extractor(relabelled), base)


@pytest.mark.parametrize("controller", ["orca", "sf"])
def test_classical_controllers_avoid_obstacle_points(controller: str) -> None:
    from sb3_multisoc.baselines.classical import ORCARobotController, SocialForceRobotController, observed_scene

    env = _env("R1H1", obstacles=[{"start": [-3.0, 1.0], "end": [3.0, 1.0]}], robot={"sensor_range": 10.0})
    # robot at the origin, its goal straight through the wall; the human far to the side
    env.world.goal[0] = [0.0, 4.0]
    obs, _ = _place(env, [[0.0, 0.0], [-5.0, -5.0]])
    observation = {k: v[0] for k, v in obs.items()}
    scene = observed_scene(observation, env.config.time_step)
    assert scene.is_obstacle.sum() == 3 and not scene.is_human[scene.is_obstacle].any()
    np.testing.assert_array_equal(scene.velocity[scene.is_obstacle], 0.0)
    make = ORCARobotController if controller == "orca" else SocialForceRobotController
    action = make(time_step=env.config.time_step).velocity(observation)
    assert np.isfinite(action).all()
    # the wall point straight ahead slows the robot's approach compared with an empty scene
    free = dict(observation, node_mask=np.eye(1, len(observation["node_mask"]), dtype=np.float32)[0])
    free_action = make(time_step=env.config.time_step).velocity(free)
    assert action[1] < free_action[1] - 1e-3


@pytest.mark.slow
def test_recurrent_ppo_learns_from_and_acts_on_an_obstacle_env() -> None:
    """Training on a scene with obstacles updates the weights of the ``is_obstacle`` node input (its gradient
    is nonzero only through obstacle nodes of the rollouts), and the trained policy acts on obstacle observations."""
    from sb3_contrib import RecurrentPPO

    from sb3_multisoc.vec_env import make_vec_env

    space, batch = _obstacle_batch()
    observations = {k: v.numpy() for k, v in batch.items()}
    n = batch["ego"].shape[0]
    layout = ObservationLayout.from_space(space)
    # the is_obstacle column among each node MLP's inputs: MultiSoc takes every node column, AttnGraph the
    # trajectory and then that label
    column = {"MultiSocPolicy": layout.label_obstacle, "AttnGraphPolicy": layout.trajectory.stop}
    for policy in ("MultiSocPolicy", "AttnGraphPolicy"):
        venv = make_vec_env("R2H3", n_copies=2, obstacles=list(SCENE), max_steps=30)
        assert ObservationLayout.from_space(venv.observation_space).has_obstacles
        model = RecurrentPPO(policy, venv, n_steps=32, batch_size=32, n_epochs=1, seed=0,
                             policy_kwargs={"architecture": "compact"})
        node_inputs = {name: p for name, p in model.policy.named_parameters() if name.endswith("node_mlp.0.weight")}
        assert node_inputs, [name for name, _ in model.policy.named_parameters()]
        before = {name: p[:, column[policy]].detach().clone() for name, p in node_inputs.items()}
        model.learn(256)
        assert model.num_timesteps == 256
        venv.close()
        for name, p in node_inputs.items():
            assert not th.equal(p[:, column[policy]], before[name]), f"{policy}: {name} learnt nothing from obstacles"
        # the trained recurrent policy acts on obstacle observations
        assert model.observation_space == space
        actions, _ = model.predict(observations, episode_start=np.ones(n), deterministic=True)
        assert actions.shape == (n, 2) and np.isfinite(actions).all()


def test_parallel_api_with_obstacles() -> None:
    from pettingzoo.test import parallel_api_test

    parallel_api_test(MultiCrowdNavEnv(make_config("R2H5", obstacles=list(SCENE))), num_cycles=200)
