"""The ``random_obstacles`` scenario: a closed room with random boxes, pillars and wall segments.

* the layout: inside the room, a mix of the three kinds within ``geometry.obstacle_size``, no overlaps, the free
  floor in one piece; a function of the config (same seed, same map, in the engine and the classical robots' map;
  another seed, another map);
* starts and goals in free space with a path between them (on a finer grid than the spawn checks'), over many resets
  and several layout seeds, respawns and new human goals; the same seed gives the same episode;
* PettingZoo's API and seed tests, and a respawn-mode vec env;
* bad configs raise a ``ValueError`` naming the field.
"""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import multicrowdnav
from multicrowdnav import MultiCrowdNavEnv, make_config, scenario_random
from multicrowdnav.obstacles import Circle, FreeSpace, ObstacleMap, Polygon, box
from multicrowdnav.registry import SCENARIO_CLASSES
from multicrowdnav.scenario_random import RandomObstacles
from multicrowdnav.scenarios import make_scenario

from .helpers import assert_starts_keep_clear, respawns_and_new_goals

LAYOUT_SEEDS = (0, 1, 2, 3)


def _env(env_id: str = "R3H10", layout_seed: int = 0, **overrides) -> MultiCrowdNavEnv:
    geometry = {"layout_seed": layout_seed, **overrides.pop("geometry", {})}
    return MultiCrowdNavEnv(env_id, scenario="random_obstacles", geometry=geometry, **overrides)


def _scenario(env_id: str = "R3H10", **geometry) -> RandomObstacles:
    return make_scenario(make_config(env_id, scenario="random_obstacles", geometry=geometry))


def _map_arrays(obstacles: ObstacleMap) -> tuple[np.ndarray, ...]:
    return obstacles.kernel_arrays()


def _assert_spawn_ok(env: MultiCrowdNavEnv, entities: np.ndarray, *, starts: bool = True) -> None:
    """Goals (and starts, if ``starts``) of ``entities`` lie in the room, keep ``radius + spawn_margin`` from every
    obstacle, and (starts) a path joins each start to its goal on a 0.05 m grid of the entity's own radius."""
    w, cfg = env.world, env.config
    obstacles = env.scenario.obstacles
    need = w.radius[entities] + cfg.spawn_margin - 1e-9
    inner = 0.5 * cfg.geometry.arena_size - need
    points = [w.goal[entities]] + ([w.position[entities]] if starts else [])
    for p in points:
        assert (obstacles.clearance(p) >= need).all()
        assert (np.abs(p) <= inner[:, None]).all()
    if not starts:
        return
    for i in entities.tolist():
        space = _fine_grid(obstacles, env.scenario._grid_radius(w, i), 0.5 * cfg.geometry.arena_size)
        assert space.connected(w.position[i], w.goal[i]), (i, w.position[i], w.goal[i])


_FINE_GRIDS: dict[tuple[int, float], tuple[ObstacleMap, FreeSpace]] = {}


def _fine_grid(obstacles: ObstacleMap, radius: float, h: float) -> FreeSpace:
    """A free-space grid of the room with 0.05 m cells (half the spawn checks'), for discs of ``radius``; humans use
    the largest radius they can draw, as the spawn checks do."""
    key = (id(obstacles), float(radius))
    if key not in _FINE_GRIDS or _FINE_GRIDS[key][0] is not obstacles:
        _FINE_GRIDS[key] = (obstacles, FreeSpace(obstacles, radius, (-h, -h, h, h), cell=0.05))
    return _FINE_GRIDS[key][1]


# --------------------------------------------------------------------------------------------- the layout
def test_registered_with_four_walls_and_the_obstacles() -> None:
    assert SCENARIO_CLASSES["random_obstacles"] is RandomObstacles
    assert "random_obstacles" in multicrowdnav.SCENARIOS
    scenario = _scenario(n_obstacles=11)
    assert len(scenario.layout) == 11 and len(scenario.obstacles) == 4 + 11
    assert scenario.obstacles.shapes[4:] == scenario.layout
    assert _scenario(n_obstacles=0).layout == ()


def test_layouts_mix_the_kinds_inside_the_room_within_the_sizes_and_do_not_overlap() -> None:
    low, high = 0.4, 1.2
    kinds = set()
    for seed in LAYOUT_SEEDS:
        scenario = _scenario(layout_seed=seed, n_obstacles=10, obstacle_size=(low, high))
        g = scenario.config.geometry
        for shape in scenario.layout:
            shape_map = ObstacleMap([shape])
            x0, y0, x1, y1 = shape_map.bounds()
            assert max(-x0, -y0, x1, y1) <= 0.5 * g.arena_size + 1e-9  # inside the room
            if isinstance(shape, Circle):
                kinds.add("pillar")
                assert low <= 2.0 * shape.radius <= high
            else:
                v = np.array(shape.vertices)
                sides = np.hypot(*(np.roll(v, -1, axis=0) - v).T)
                if np.isclose(sides.min(), g.wall_thickness) and sides.max() > g.wall_thickness:
                    kinds.add("wall")
                    assert low - 1e-9 <= sides.max() <= high + 1e-9
                else:
                    kinds.add("box")
                    assert (sides >= low - 1e-9).all() and (sides <= high + 1e-9).all()
                    assert np.isin(v[:, 0], v[[0, 2], 0]).all()  # axis-aligned
        # no overlaps: the points of each shape keep clear of the others (vertices and centres)
        for k, shape in enumerate(scenario.layout):
            others = ObstacleMap(scenario.layout[:k] + scenario.layout[k + 1:])
            inside = np.array([shape.center]) if isinstance(shape, Circle) else np.array(shape.vertices).mean(0)[None]
            assert (others.clearance(inside) > 0.0).all()
    assert kinds == {"box", "pillar", "wall"}


@pytest.mark.parametrize("seed", LAYOUT_SEEDS)
def test_the_free_floor_is_one_piece_with_enough_room(seed: int) -> None:
    """Every cell of the spawn grid that keeps radius + spawn_margin from the obstacles is in one component."""
    scenario = _scenario(layout_seed=seed, n_obstacles=12)
    cfg = scenario.config
    need = cfg.robot.radius + cfg.spawn_margin
    h = 0.5 * cfg.geometry.arena_size
    axis = np.arange(-h + 0.025, h, 0.05)
    points = np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)
    points = points[scenario.obstacles.clearance(points) >= need]
    assert len(points) * 0.05**2 >= scenario_random._MIN_FREE_FLOOR * (2.0 * h) ** 2
    space = scenario.free_space(cfg.robot.radius)
    labels = np.array([space.label(p) for p in points[::7]])
    assert (labels >= 0).all() and len(set(labels.tolist())) == 1


def test_the_layout_is_a_function_of_the_config() -> None:
    from sb3_multisoc.baselines.classical import scene_obstacles

    first = _scenario(layout_seed=5)
    again = _scenario(layout_seed=5)
    assert first.layout == again.layout
    env = _env(layout_seed=5)
    for a, b in zip(_map_arrays(env.world.obstacles), _map_arrays(first.obstacles), strict=True):
        np.testing.assert_array_equal(a, b)  # what the engine simulates
    for a, b in zip(_map_arrays(scene_obstacles(env.config)), _map_arrays(first.obstacles), strict=True):
        np.testing.assert_array_equal(a, b)  # what the classical robots plan with
    layouts = {repr(_scenario(layout_seed=seed).layout) for seed in range(6)}
    assert len(layouts) == 6  # another seed, another map
    # the counts and the humans do not change the map of a seed; more obstacles extend it
    assert _scenario("R1H0", layout_seed=5).layout == first.layout
    assert make_scenario(make_config("R3H10", scenario="random_obstacles", geometry={"layout_seed": 5},
                                     human={"policy": "sf", "radius": 0.4})).layout == first.layout
    assert _scenario(layout_seed=5, n_obstacles=12).layout[:8] == first.layout


# --------------------------------------------------------------------------------------------- spawning
@pytest.mark.parametrize("seed", LAYOUT_SEEDS)
def test_starts_and_goals_are_free_and_connected_over_resets(seed: int) -> None:
    env = _env("R4H12", layout_seed=seed, human={"randomize_attributes": True})
    everyone = np.arange(env.world.n_entities)
    travel = env.scenario.robot_travel
    for episode in range(15):
        env.reset(seed=100 * seed + episode)
        _assert_spawn_ok(env, everyone)
        assert_starts_keep_clear(env)
        w = env.world
        robots = w.robots
        assert (np.hypot(*(w.goal[robots] - w.position[robots]).T) >= travel).all()


def test_respawns_and_new_human_goals_keep_clear_and_connected() -> None:
    env = _env("R4H10", layout_seed=2, mode="respawn", max_steps=100)
    env.reset(seed=7)
    rng = np.random.default_rng(0)
    w = env.world

    def towards_the_goals() -> dict[str, np.ndarray]:
        # with noise: robots and humans finish, so both rules run
        return {a: (w.goal[j] - w.position[j]) + rng.normal(0.0, 0.3, 2) for j, a in enumerate(env.possible_agents)
                if a in env.agents}

    respawns, new_goals = respawns_and_new_goals(env, 400, towards_the_goals, _assert_spawn_ok)
    assert respawns >= 5 and new_goals >= 5, (respawns, new_goals)


def test_the_same_seeds_give_the_same_episode() -> None:
    def run(seed: int, layout_seed: int) -> np.ndarray:
        env = _env(layout_seed=layout_seed, mode="respawn", max_steps=40)
        env.reset(seed=seed)
        rng = np.random.default_rng(1)
        out = [np.concatenate([env.world.position, env.world.goal])]
        for _ in range(40):
            if not env.agents:
                break
            env.step({a: rng.uniform(-1.0, 1.0, 2) for a in env.agents})
            out.append(np.concatenate([env.world.position, env.world.goal]))
        return np.stack(out)

    first = run(5, 1)
    np.testing.assert_array_equal(first, run(5, 1))
    assert not np.array_equal(first, run(6, 1))
    assert not np.array_equal(first[0], run(5, 2)[0])  # another map, other starts


def test_a_crowded_room_spawns() -> None:
    env = _env("R5H20", geometry={"n_obstacles": 12})
    for seed in range(3):
        env.reset(seed=seed)
        _assert_spawn_ok(env, np.arange(env.world.n_entities))


# --------------------------------------------------------------------------------------------- APIs
@pytest.mark.parametrize("mode", ["episode", "respawn"])
def test_parallel_api(mode: str) -> None:
    parallel_api_test(_env(mode=mode), num_cycles=100)
    parallel_seed_test(lambda: _env(mode=mode))


def test_a_respawn_vec_env_steps() -> None:
    from sb3_multisoc import make_vec_env

    venv = make_vec_env("R3H6", n_copies=2, scenario="random_obstacles", seed=0)
    assert venv.num_envs == 6
    obs = venv.reset()
    rng = np.random.default_rng(0)
    finished = 0
    for _ in range(200):
        obs, rewards, dones, infos = venv.step(rng.uniform(-1.0, 1.0, (venv.num_envs, 2)))
        finished += int(dones.sum())
        assert np.isfinite(rewards).all()
        assert all(np.isfinite(v).all() for v in (obs.values() if isinstance(obs, dict) else [obs]))
    assert finished > 0
    venv.close()


def test_the_renderer_draws_the_room() -> None:
    env = multicrowdnav.parallel_env("R3H10", scenario="random_obstacles", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0


# --------------------------------------------------------------------------------------------- bad configs
@pytest.mark.parametrize(
    ("env_id", "geometry", "name"),
    [
        ("R2H4", {"arena_size": 2.0}, "geometry.arena_size"),
        ("R2H4", {"obstacle_size": (0.5, 6.0)}, "geometry.obstacle_size"),
        ("R2H4", {"n_obstacles": 30}, "geometry.n_obstacles"),
        ("R1H0", {"n_obstacles": 1, "obstacle_size": (2.4, 2.5), "arena_size": 5.0}, "geometry.obstacle_size"),
        ("R3H60", {}, "n_humans"),
        ("R40H0", {}, "n_robots"),
    ],
)
def test_a_room_that_cannot_hold_it_raises_naming_the_field(env_id: str, geometry: dict, name: str) -> None:
    with pytest.raises(ValueError, match="allowed") as info:
        _env(env_id, geometry=geometry)
    assert name in str(info.value) and "\n" not in str(info.value)


def test_the_geometry_fields_are_range_checked() -> None:
    for geometry, name in [
        ({"n_obstacles": 51}, "geometry.n_obstacles"),
        ({"n_obstacles": 2.5}, "geometry.n_obstacles"),
        ({"layout_seed": -1}, "geometry.layout_seed"),
        ({"obstacle_size": (1.0, 0.5)}, "geometry.obstacle_size"),
        ({"obstacle_size": (0.0, 0.5)}, r"geometry.obstacle_size\[0\]"),
        ({"arena_size": 0.0}, "geometry.arena_size"),
    ]:
        with pytest.raises(ValueError, match=name):
            make_config("R2H4", scenario="random_obstacles", geometry=geometry)
    g = make_config("R2H4", scenario="random_obstacles", geometry={"obstacle_size": [0.2, 0.8]}).geometry
    assert g.obstacle_size == (0.2, 0.8) and (g.arena_size, g.n_obstacles, g.layout_seed) == (10.0, 8, 0)


def test_a_layout_that_finds_no_place_raises_naming_the_count(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scenario_random, "_LAYOUT_TRIES", 0)
    with pytest.raises(ValueError, match="geometry.n_obstacles=8 .*layout_seed=3.*allowed"):
        _env(layout_seed=3)


def test_extra_obstacles_that_cut_the_room_raise_naming_them() -> None:
    cut = [box((0.0, 0.0), (0.2, 10.0))]  # a wall across the whole room
    with pytest.raises(ValueError, match="obstacles=.*allowed"):
        _env(obstacles=cut)
    pillar = Circle(center=(0.0, 0.0), radius=0.5)  # an extra pillar is kept, and avoided by the layout
    scenario = _env(obstacles=[pillar]).scenario
    assert scenario.obstacles.shapes[-1] == pillar
    assert (ObstacleMap(scenario.layout).clearance(np.array([[0.0, 0.0]])) > 0.5 - 0.1).all()  # to a grid cell
    assert all(isinstance(s, (Circle, Polygon)) for s in scenario.layout)
