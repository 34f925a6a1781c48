"""The ``wall_rays`` observation key (robot.wall_rays): a range profile of the static obstacles only."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

import multicrowdnav
from multicrowdnav import ObservationLayout
from multicrowdnav.obstacles import Circle, ObstacleMap, Polygon, box, wall
from multicrowdnav.sensing import ray_directions, wall_rays

SETTINGS = settings(max_examples=25, deadline=None, database=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
#: a walled scene: a wall, a box and a pillar (as tests/test_obstacle_sensing.py's)
SCENE = [{"start": [-3.0, 1.0], "end": [3.0, 1.0]},
         {"vertices": [[-1.0, -3.0], [1.0, -3.0], [1.0, -2.0], [-1.0, -2.0]]},
         {"center": [3.0, -2.0], "radius": 0.5}]


def _reference(origin: np.ndarray, shapes, n_rays: int, reach: float) -> np.ndarray:
    """Brute force, independent of the kernel: each ray as a shapely segment cut by every polygon, and marched then
    bisected against every circle's inside test."""
    out = np.ones(n_rays)
    for k in range(n_rays):
        angle = 2.0 * math.pi * k / n_rays
        direction = np.array([math.cos(angle), math.sin(angle)])
        ray = shapely.LineString([origin, origin + reach * direction])
        best = reach
        for shape in shapes:
            if isinstance(shape, Polygon):
                hit = ray.intersection(shapely.Polygon(shape.vertices))
                if not hit.is_empty:
                    best = min(best, shapely.Point(origin).distance(hit))
            else:
                centre = np.array(shape.center)
                steps = np.linspace(0.0, reach, 4001)
                inside = np.linalg.norm(origin + steps[:, None] * direction - centre, axis=1) <= shape.radius
                if inside.any():
                    first = int(np.argmax(inside))
                    low, high = steps[max(first - 1, 0)], steps[first]
                    for _ in range(60):
                        middle = 0.5 * (low + high)
                        if np.linalg.norm(origin + middle * direction - centre) <= shape.radius:
                            high = middle
                        else:
                            low = middle
                    best = min(best, high)
        out[k] = best / reach
    return out


def _random_shapes(rng: np.random.Generator, n: int) -> list:
    shapes = []
    for _ in range(n):
        kind = rng.integers(3)
        centre = rng.uniform(-4.0, 4.0, 2)
        if kind == 0:
            shapes.append(box(tuple(centre), tuple(rng.uniform(0.2, 2.0, 2))))
        elif kind == 1:
            shapes.append(Circle(center=tuple(centre), radius=float(rng.uniform(0.1, 1.0))))
        else:
            angle = rng.uniform(0.0, math.pi)
            half = 0.5 * rng.uniform(0.5, 3.0) * np.array([math.cos(angle), math.sin(angle)])
            shapes.append(wall(tuple(centre - half), tuple(centre + half), float(rng.uniform(0.05, 0.3))))
    return shapes


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), n_shapes=st.integers(1, 8), n_rays=st.sampled_from([7, 36, 72]),
       reach=st.floats(1.0, 8.0))
def test_ranges_match_a_brute_force_reference_on_random_maps(seed, n_shapes, n_rays, reach) -> None:
    rng = np.random.default_rng(seed)
    shapes = _random_shapes(rng, n_shapes)
    obstacles = ObstacleMap(shapes)
    origins = rng.uniform(-5.0, 5.0, (6, 2))
    origins = origins[obstacles.clearance(origins) > 1e-3]  # centres inside an obstacle read 0 (tested below)
    got = wall_rays(origins[None], np.full((1, len(origins)), reach), n_rays, obstacles)[0]
    for origin, profile in zip(origins, got, strict=True):
        assert np.allclose(profile, _reference(origin, shapes, n_rays, reach), atol=1e-6)
    assert got.dtype == np.float32 and ((got >= 0.0) & (got <= 1.0)).all()


def test_exact_values_and_edge_cases() -> None:
    obstacles = ObstacleMap([wall((1.0, -3.0), (1.0, 3.0), 0.2), Circle(center=(-2.0, 0.0), radius=0.5)])
    got = wall_rays(np.zeros((1, 1, 2)), np.full((1, 1), 5.0), 8, obstacles)[0, 0] * 5.0
    assert np.allclose(got, [0.9, 0.9 * math.sqrt(2), 5.0, 5.0, 1.5, 5.0, 5.0, 0.9 * math.sqrt(2)], atol=1e-6)
    # inside an obstacle: 0 on every ray; no obstacle: 1 on every ray
    inside = wall_rays(np.array([[[1.0, 0.0], [-2.0, 0.1]]]), np.full((1, 2), 5.0), 8, obstacles)
    assert (inside == 0.0).all()
    assert (wall_rays(np.zeros((2, 3, 2)), np.full((2, 3), 5.0), 8, ObstacleMap()) == 1.0).all()
    assert np.allclose(ray_directions(4), [[1, 0], [0, 1], [-1, 0], [0, -1]], atol=1e-15)
    with pytest.raises(ValueError, match="n_rays=0"):
        ray_directions(0)


def _env(n_rays: int = 36, env_id: str = "R2H6", **overrides):
    config = multicrowdnav.make_config(env_id, obstacles=SCENE, robot={"wall_rays": n_rays}, **overrides)
    return multicrowdnav.parallel_env(config)


def test_humans_and_robots_are_never_in_the_profile() -> None:
    env = _env()
    obs, _ = env.reset(seed=0)
    engine = env.engine
    world = engine.batch
    world.position[0, 0] = [0.0, 0.0]
    world.position[0, 1] = [0.7, 0.0]  # the other robot, and every human, packed round robot 0
    world.position[0, 2:] = 0.8 * np.stack([np.cos(np.arange(6)), np.sin(np.arange(6))], axis=1)
    engine.sense()
    crowded, _ = engine.observe()
    reach = world.radius[0, 0] + engine.config.robot.sensor_range
    alone = wall_rays(world.position[:, :2], np.full((1, 2), reach), 36, world.obstacles)
    assert np.array_equal(crowded["wall_rays"], alone.reshape(2, 36))
    world.position[0, 1:] = [20.0, 20.0]
    engine.sense()
    empty, _ = engine.observe()
    assert np.array_equal(empty["wall_rays"][0], crowded["wall_rays"][0])


def test_the_profile_is_in_the_world_frame_of_the_nodes() -> None:
    """Rays are fixed to the world's axes (the frame of ``nodes``): the robot's heading does not turn them, and a
    map turned by one ray's angle about the robot shifts the profile by one ray."""
    n_rays = 24
    env = _env(n_rays)
    env.reset(seed=0)
    engine, world = env.engine, env.engine.batch
    world.position[0, :2] = [[0.2, -0.4], [10.0, 10.0]]
    profiles = []
    for heading in (0.0, 1.0, -2.5):
        world.heading[0, 0] = heading
        engine.sense()
        profiles.append(engine.observe()[0]["wall_rays"][0])
    assert all(np.array_equal(profiles[0], p) for p in profiles[1:])
    shapes = engine.batch.obstacles.shapes
    origin = np.array([0.2, -0.4])
    step = 2.0 * math.pi / n_rays
    rotation = np.array([[math.cos(step), -math.sin(step)], [math.sin(step), math.cos(step)]])

    def turn(point):
        return tuple(origin + rotation @ (np.asarray(point) - origin))

    turned = ObstacleMap([Polygon(vertices=tuple(turn(v) for v in s.vertices)) if isinstance(s, Polygon)
                          else Circle(center=turn(s.center), radius=s.radius) for s in shapes])
    reach = np.full((1, 1), world.radius[0, 0] + engine.config.robot.sensor_range)
    shifted = wall_rays(origin[None, None], reach, n_rays, turned)[0, 0]
    assert np.allclose(shifted, np.roll(profiles[0], 1), atol=1e-5)


def test_option_off_is_todays_observation_and_on_adds_only_the_key() -> None:
    plain = multicrowdnav.parallel_env("R2H4", obstacles=SCENE)
    unset = multicrowdnav.parallel_env("R2H4", obstacles=SCENE, robot={"wall_rays": 0})
    rays = _env(16, "R2H4")
    assert plain.observation_space("robot_0") == unset.observation_space("robot_0")
    assert "wall_rays" not in plain.observation_space("robot_0").spaces
    space = rays.observation_space("robot_0")
    assert space["wall_rays"] == multicrowdnav.observation.spaces.Box(0.0, 1.0, (16,), np.float32)
    assert rays.engine.layout == ObservationLayout.for_scene(21, 5, obstacles=True, wall_rays=16)
    assert ObservationLayout.from_space(space).n_wall_rays == 16
    assert ObservationLayout.from_space(plain.observation_space("robot_0")).n_wall_rays == 0
    rng = np.random.default_rng(0)
    outs = [env.reset(seed=5)[0] for env in (plain, unset, rays)]
    for _ in range(25):
        for key in ("ego", "nodes", "node_mask", "visibility"):
            for agent in outs[0]:
                assert np.array_equal(outs[0][agent][key], outs[1][agent][key])
                assert np.array_equal(outs[0][agent][key], outs[2][agent][key])
        assert set(outs[0]["robot_0"]) == set(ObservationLayout.KEYS)
        assert space.contains(outs[2]["robot_0"])
        if not plain.agents:
            break
        actions = {agent: rng.uniform(-1, 1, 2).astype(np.float32) for agent in plain.agents}
        outs = [env.step(actions)[0] for env in (plain, unset, rays)]


def test_deterministic_and_pettingzoo_conformant() -> None:
    parallel_api_test(_env(12), num_cycles=100)
    runs = []
    for _ in range(2):
        env = _env(12, scenario="doorway")
        obs, _ = env.reset(seed=9)
        trace = []
        for _ in range(20):
            if not env.agents:
                break
            trace.append(np.stack([obs[a]["wall_rays"] for a in env.agents]))
            obs, *_ = env.step({a: obs[a]["ego"][4:6] for a in env.agents})
        runs.append(trace)
    assert len(runs[0]) == 20
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b)


def test_scene_distributions_share_one_space_and_open_scenes_read_max_range() -> None:
    import sb3_multisoc
    from multicrowdnav.distribution import SceneMixtureEngine

    scenes = {"scenes": [{"scenario": "circle_crossing", "n_humans": [2, 4]},
                         {"scenario": "doorway", "n_humans": [0, 2]},
                         {"scenario": "random_obstacles", "n_humans": [0, 2]}]}
    config = multicrowdnav.make_config("R2H4", scenes=scenes, robot={"wall_rays": 20}, max_steps=20,
                                       mode="respawn")
    seen = set()
    for seed in range(4):
        engine = SceneMixtureEngine(config, n_copies=6)
        obs, _ = engine.reset(seeds=[10 * seed + c for c in range(6)])
        assert obs["wall_rays"].shape == (12, 20)
        assert all(e.observation_space == engine.observation_space for e in engine.engines)
        for g, e in enumerate(engine.engines):  # copies 2 g and 2 g + 1 share engine g: rows 4 g .. 4 g + 3
            profile = obs["wall_rays"][4 * g: 4 * g + 4]
            open_scene = e.batch.obstacles.empty
            seen.add(open_scene)
            assert (profile == 1.0).all() if open_scene else (profile < 1.0).any()
    assert seen == {True, False}
    # SB3's side: the vec env's observations are in its space, and the shipped policy builds on it and acts
    from sb3_contrib import RecurrentPPO

    venv = sb3_multisoc.make_vec_env(config, n_copies=2, seed=0, monitor=False)
    first = venv.reset()
    assert venv.observation_space.contains({key: value[0] for key, value in first.items()})
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0,
                         policy_kwargs={"architecture": "compact"})
    actions, _ = model.predict(first, deterministic=True)
    assert actions.shape == (venv.num_envs, 2)
