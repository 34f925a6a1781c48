"""The scenarios with zones (corridor, doorway, intersection, square crossing) and spawning with obstacles.

* PettingZoo's API and seed tests on every scenario, in both modes;
* starts and goals keep ``radius + spawn_margin`` from every obstacle, and a free-space path joins each start to its
  goal, over many resets, respawns and new human goals; each scenario's own spawn and goal rules;
* the same seed gives the same episode;
* bad geometry, obstacles over a spawn area and obstacles that cut a route raise a ``ValueError`` naming the
  parameter (``geometry.<field>``, ``obstacles[i]``);
* ``scenario=`` from ids with H0, ``--scenario`` on both command lines, and ``env_kwargs`` from YAML;
* the renderer draws the obstacles.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import multicrowdnav
from multicrowdnav import MultiCrowdNavEnv, make_config
from multicrowdnav.obstacles import Circle, box, wall
from multicrowdnav.registry import SCENARIO_CLASSES
from multicrowdnav.rendering import OBSTACLE_FILL
from multicrowdnav.scenarios import Corridor, Doorway, Intersection, SquareCrossing, ZoneScenario

from .helpers import assert_starts_keep_clear, respawns_and_new_goals

ZONE_SCENARIOS = ("corridor", "doorway", "intersection", "square_crossing")
#: every scene with obstacles or zones: the four, and the paper's circle crossing with a pillar and a wall
SCENES = {
    **{name: {"scenario": name} for name in ZONE_SCENARIOS},
    "circle_crossing+obstacles": {
        "scenario": "circle_crossing",
        "obstacles": [Circle(center=(0.0, 0.0), radius=1.5), {"start": [3.0, -4.0], "end": [3.0, 4.0]}],
    },
}


def _env(scene: str, env_id: str = "R3H10", **overrides) -> MultiCrowdNavEnv:
    return MultiCrowdNavEnv(env_id, **{**SCENES[scene], **overrides})


def _assert_spawn_ok(env: MultiCrowdNavEnv, entities: np.ndarray, *, starts: bool = True) -> None:
    """Starts (if ``starts``) and goals of ``entities`` keep radius + spawn_margin from the obstacles, and a
    free-space path joins each start to its goal."""
    scenario, w = env.scenario, env.world
    need = w.radius[entities] + env.config.spawn_margin - 1e-9
    assert (scenario.obstacles.clearance(w.goal[entities]) >= need).all()
    if not starts:
        return
    assert (scenario.obstacles.clearance(w.position[entities]) >= need).all()
    for i in entities.tolist():
        space = scenario.free_space(scenario._grid_radius(w, i))
        assert space.connected(w.position[i], w.goal[i]), (i, w.position[i], w.goal[i])


def test_every_scenario_is_registered() -> None:
    assert {name: SCENARIO_CLASSES[name] for name in ZONE_SCENARIOS} == {
        "corridor": Corridor, "doorway": Doorway, "intersection": Intersection, "square_crossing": SquareCrossing,
    }
    for name in ZONE_SCENARIOS:
        assert name in multicrowdnav.SCENARIOS
        assert issubclass(SCENARIO_CLASSES[name], ZoneScenario)
    assert len(_env("corridor").scenario.obstacles) == 4
    assert len(_env("doorway").scenario.obstacles) == 6
    assert len(_env("intersection").scenario.obstacles) == 8
    assert _env("square_crossing").scenario.obstacles.empty


# --------------------------------------------------------------------------------------------- PettingZoo
@pytest.mark.parametrize("mode", ["episode", "respawn"])
@pytest.mark.parametrize("scene", list(SCENES))
def test_parallel_api(scene: str, mode: str) -> None:
    parallel_api_test(_env(scene, mode=mode), num_cycles=100)


@pytest.mark.parametrize("mode", ["episode", "respawn"])
@pytest.mark.parametrize("scene", list(SCENES))
def test_parallel_seed(scene: str, mode: str) -> None:
    parallel_seed_test(lambda: _env(scene, mode=mode))


# --------------------------------------------------------------------------------------------- spawning
@pytest.mark.parametrize("scene", list(SCENES))
def test_starts_and_goals_keep_clear_of_obstacles_and_are_connected_over_resets(scene: str) -> None:
    env = _env(scene, "R4H12", human={"randomize_attributes": True})
    everyone = np.arange(env.world.n_entities)
    for seed in range(25):
        env.reset(seed=seed)
        _assert_spawn_ok(env, everyone)
        assert_starts_keep_clear(env)  # starts keep clear of each other too


@pytest.mark.parametrize("scene", list(SCENES))
def test_respawns_and_new_human_goals_keep_clear_and_connected(scene: str) -> None:
    env = _env(scene, "R4H12", mode="respawn", max_steps=100)
    env.reset(seed=7)
    rng = np.random.default_rng(0)
    respawns, new_goals = respawns_and_new_goals(
        env, 600, lambda: {a: rng.uniform(-1.0, 1.0, 2) for a in env.agents}, _assert_spawn_ok
    )
    assert respawns >= 5 and new_goals >= 5, (respawns, new_goals)


def _side(point: np.ndarray) -> str:
    """The arm or end of the scenes along x and y a point lies in."""
    x, y = point
    if abs(x) >= abs(y):
        return "east" if x > 0 else "west"
    return "north" if y > 0 else "south"


@pytest.mark.parametrize("scene", ["corridor", "doorway"])
def test_corridor_and_doorway_routes_go_from_one_end_to_the_other(scene: str) -> None:
    env = _env(scene, "R2H4")
    for seed in range(20):
        env.reset(seed=seed)
        w = env.world
        assert (np.sign(w.position[:, 0]) == -np.sign(w.goal[:, 0])).all()
        depth = env.config.geometry.zone_depth
        half = 0.5 * (env.config.geometry.corridor_length if scene == "corridor" else env.config.geometry.room_length)
        assert (np.abs(w.position[:, 0]) >= half - depth).all() and (np.abs(w.goal[:, 0]) >= half - depth).all()


def test_intersection_routes_go_from_one_arm_to_another() -> None:
    env = _env("intersection", "R3H6")
    seen = set()
    for seed in range(30):
        env.reset(seed=seed)
        w = env.world
        for i in range(w.n_entities):
            start, goal = _side(w.position[i]), _side(w.goal[i])
            assert start != goal
            seen.add((start, goal))
    assert len(seen) == 12  # every ordered pair of arms: straight on and turning


def test_square_crossing_humans_cross_along_x_and_robots_along_y() -> None:
    env = _env("square_crossing", "R3H8")
    half = 0.5 * env.config.geometry.square_width
    for seed in range(20):
        env.reset(seed=seed)
        w = env.world
        humans, robots = w.humans, w.robots
        assert (np.sign(w.position[humans, 0]) == -np.sign(w.goal[humans, 0])).all()
        assert (np.sign(w.position[robots, 1]) == -np.sign(w.goal[robots, 1])).all()
        assert np.abs(np.concatenate([w.position, w.goal])).max() <= half


@pytest.mark.parametrize("scene", ZONE_SCENARIOS)
def test_a_human_at_its_goal_gets_a_new_one_by_the_scenarios_rule(scene: str) -> None:
    env = _env(scene, "R1H6")
    env.reset(seed=3)
    w = env.world
    i = w.n_robots
    w.position[i] = w.goal[i]
    w.prev_position[i] = w.goal[i]
    old = w.goal[i].copy()
    env.step({a: np.zeros(2) for a in env.agents})
    new = w.goal[i]
    assert not np.array_equal(new, old)
    if scene in ("corridor", "doorway", "square_crossing"):
        assert np.sign(new[0]) == -np.sign(old[0])  # back to the other end (half)
    else:
        assert _side(new) != _side(old)  # another arm


@pytest.mark.parametrize("scene", list(SCENES))
def test_the_same_seed_gives_the_same_episode(scene: str) -> None:
    def run(seed: int) -> np.ndarray:
        env = _env(scene, mode="respawn", max_steps=60)
        env.reset(seed=seed)
        rng = np.random.default_rng(1)
        out = [env.world.position.copy()]
        for _ in range(60):
            if not env.agents:
                break
            env.step({a: rng.uniform(-1.0, 1.0, 2) for a in env.agents})
            out.append(np.concatenate([env.world.position, env.world.goal]))
        return np.stack(out[1:])

    first = run(5)
    np.testing.assert_array_equal(first, run(5))
    assert not np.array_equal(first, run(6))


def test_crowded_scenes_spawn() -> None:
    """At the paper's densest setting the zones fill and grow, and every spawn still keeps its clearance."""
    for scene in ZONE_SCENARIOS:
        env = _env(scene, "R5H20")
        for seed in range(3):
            env.reset(seed=seed)
            _assert_spawn_ok(env, np.arange(env.world.n_entities))


# --------------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("scenario", "geometry", "name"),
    [
        ("corridor", {"corridor_width": 1.0}, "geometry.corridor_width"),
        ("corridor", {"zone_depth": 0.9}, "geometry.zone_depth"),
        ("corridor", {"zone_depth": 9.0}, "geometry.zone_depth"),
        ("corridor", {"corridor_length": 5.0}, "geometry.corridor_length"),
        ("doorway", {"door_width": 0.6}, "geometry.door_width"),
        ("doorway", {"door_width": 8.5}, "geometry.door_width"),
        ("doorway", {"room_width": 1.0, "door_width": 0.9}, "geometry.room_width"),
        ("doorway", {"room_length": 4.0}, "geometry.room_length"),
        ("intersection", {"corridor_width": 0.8}, "geometry.corridor_width"),
        ("intersection", {"corridor_length": 9.0}, "geometry.corridor_length"),
    ],
)
def test_geometry_that_leaves_no_room_raises_naming_the_parameter(scenario, geometry, name) -> None:
    with pytest.raises(ValueError, match="allowed") as info:
        MultiCrowdNavEnv("R2H4", scenario=scenario, geometry=geometry)
    assert name in str(info.value) and "\n" not in str(info.value)


def test_geometry_fields_are_range_checked_by_the_config() -> None:
    with pytest.raises(ValueError, match="geometry.door_width"):
        make_config("R2H4", geometry={"door_width": -1.0})
    with pytest.raises(ValueError, match="geometry.wall_thickness"):
        make_config("R2H4", **{"geometry.wall_thickness": math.nan})
    with pytest.raises(ValueError, match=r"'geometry\.door_widht'.*door_width"):
        make_config("R2H4", geometry={"door_widht": 1.0})


def test_the_geometry_check_uses_the_largest_human() -> None:
    MultiCrowdNavEnv("R1H4", scenario="doorway", geometry={"door_width": 0.8})
    with pytest.raises(ValueError, match="geometry.door_width"):
        MultiCrowdNavEnv("R1H4", scenario="doorway", geometry={"door_width": 0.8},
                         human={"randomize_attributes": True, "radius_range": (0.3, 0.5)})
    MultiCrowdNavEnv("R1H0", scenario="doorway", geometry={"door_width": 0.8}, human={"radius": 0.5})


def test_too_many_entities_for_the_floor_raise_naming_the_count() -> None:
    with pytest.raises(ValueError, match="n_humans=60 is too many"):
        MultiCrowdNavEnv("R3H60", scenario="corridor")
    with pytest.raises(ValueError, match="n_robots=60 is too many"):
        MultiCrowdNavEnv("R60H0", scenario="corridor")
    MultiCrowdNavEnv("R3H60", scenario="corridor", geometry={"corridor_length": 30.0})


@pytest.mark.parametrize(
    ("scenario", "obstacles", "index"),
    [
        ("corridor", [Circle(center=(20.0, 20.0), radius=1.0), box((-6.5, 0.0), (3.2, 4.2))], 1),
        ("doorway", [box((4.5, 0.0), (3.2, 8.2))], 0),
        ("intersection", [box((0.0, 6.5), (4.2, 3.2))], 0),
        ("square_crossing", [box((2.5, 0.0), (5.2, 10.2))], 0),
        ("circle_crossing", [box((0.0, 0.0), (30.0, 30.0))], 0),
        ("multi_robot", [box((0.0, 0.0), (30.0, 30.0))], 0),
    ],
)
def test_obstacles_covering_a_spawn_area_raise_naming_them(scenario, obstacles, index) -> None:
    env_id = "R2H0" if scenario == "multi_robot" else "R2H4"
    with pytest.raises(ValueError, match=rf"obstacles\[{index}\].*covers the .*allowed") as info:
        MultiCrowdNavEnv(env_id, scenario=scenario, obstacles=obstacles)
    assert "\n" not in str(info.value)


def test_obstacles_that_cut_every_route_raise_naming_them() -> None:
    cut = {"start": [0.0, -2.5], "end": [0.0, 2.5], "thickness": 0.3}
    with pytest.raises(ValueError, match=r"obstacles\[1\].* cuts the west zone \(robots\) off from the east zone"):
        MultiCrowdNavEnv("R2H4", scenario="corridor", obstacles=[Circle(center=(0.0, 1.0), radius=0.2), cut])
    door = box((0.0, 0.0), (0.5, 1.5))  # fills the doorway's door
    with pytest.raises(ValueError, match=r"obstacles\[0\].* cuts"):
        MultiCrowdNavEnv("R2H4", scenario="doorway", obstacles=[door])
    # a wall with a gap leaves a way: spawning works, through the gap
    env = MultiCrowdNavEnv("R2H4", scenario="corridor", obstacles=[wall((0.0, -2.0), (0.0, 0.5), 0.3)])
    env.reset(seed=0)
    _assert_spawn_ok(env, np.arange(env.world.n_entities))


def test_a_small_obstacle_in_a_zone_is_kept_clear_of() -> None:
    pillar = Circle(center=(-6.5, 0.0), radius=0.8)
    env = MultiCrowdNavEnv("R3H10", scenario="corridor", obstacles=[pillar])
    assert len(env.scenario.obstacles) == 5  # the corridor's 4 walls, then the config's pillar
    for seed in range(10):
        env.reset(seed=seed)
        assert (np.hypot(*(env.world.position - (-6.5, 0.0)).T) >= 0.8 + env.world.radius + 0.25 - 1e-9).all()


# --------------------------------------------------------------------------------------------- ids, CLI, YAML
def test_an_explicit_scenario_wins_over_the_h0_default() -> None:
    assert make_config("R3H0").scenario == "multi_robot"
    assert make_config("R3H0", scenario="corridor").scenario == "corridor"
    assert make_config("R3H0", scenario="circle_crossing").scenario == "circle_crossing"
    assert make_config("R3H10", scenario="doorway").scenario == "doorway"
    env = MultiCrowdNavEnv("R3H0", scenario="intersection")
    env.reset(seed=0)
    assert env.world.n_humans == 0 and len(env.scenario.obstacles) == 8


def test_multicrowdnav_simulate_takes_a_scenario(capsys) -> None:
    from multicrowdnav.cli import main

    assert main(["simulate", "--env", "R2H2", "--scenario", "doorway", "--out", "", "--max-steps", "8",
                 "--json"]) == 0
    assert set(json.loads(capsys.readouterr().out)) == {"robot_0", "robot_1"}
    with pytest.raises(SystemExit):
        main(["simulate", "--scenario", "hallway"])


def test_sb3_multisoc_evaluate_takes_a_scenario(capsys, tmp_path) -> None:
    from sb3_multisoc.evaluation import evaluate
    from sb3_multisoc.evaluation.controllers import GoalSeekingController
    from sb3_multisoc.run.cli import build_parser, main

    assert main(["evaluate", "goal", "--robots", "2", "--humans", "2", "--scenario", "corridor", "--episodes", "2",
                 "--max-steps", "10", "--out-dir", str(tmp_path), "--format", "json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    # the CLI ran the corridor's episodes: its metrics are those of the same evaluation in the corridor, and not
    # those of the default circle crossing
    corridor = evaluate(GoalSeekingController, "R2H2", n_episodes=2, seed=1000, max_steps=10, scenario="corridor")
    circle = evaluate(GoalSeekingController, "R2H2", n_episodes=2, seed=1000, max_steps=10)
    assert printed == pytest.approx(corridor.metrics)
    assert printed != pytest.approx(circle.metrics)
    saved = json.loads((tmp_path / "eval_goal_R2H2_corridor_orca_seed1000.json").read_text())
    assert saved["config"]["scenario"] == "corridor" and saved["config"]["max_steps"] == 10
    args = build_parser().parse_args(["train", "--env", "R2H0-tiny", "--scenario", "intersection"])
    assert args.scenario == "intersection"
    with pytest.raises(SystemExit):
        main(["render", "goal", "--scenario", "hallway"])


def test_env_kwargs_from_yaml_pick_the_scenario() -> None:
    import yaml

    from sb3_multisoc.vec_env import make_vec_env

    env_kwargs = yaml.safe_load("env_kwargs: {scenario: corridor, geometry: {corridor_width: 3.5}}")["env_kwargs"]
    venv = make_vec_env("R2H2", n_copies=2, monitor=False, **env_kwargs)
    try:
        venv.reset()
        assert venv.config.scenario == "corridor" and venv.config.geometry.corridor_width == 3.5
    finally:
        venv.close()


@pytest.mark.slow
def test_sb3_multisoc_train_takes_a_scenario(tmp_path, monkeypatch) -> None:
    import yaml

    from sb3_multisoc.run.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["train", "--env", "R2H0-tiny", "--scenario", "corridor", "-n", "128", "--seed", "0", "--verbose",
                 "0", "--device", "cpu", "-params", "n_steps:16", "n_envs:2", "batch_size:32", "n_epochs:1"]) == 0
    run = tmp_path / "logs" / "recurrent_ppo" / "R2H0-tiny_1"
    assert yaml.safe_load((run / "config.yml").read_text())["env_kwargs"]["scenario"] == "corridor"


# --------------------------------------------------------------------------------------------- rendering
def test_the_renderer_draws_the_obstacles() -> None:
    def frame(**overrides) -> np.ndarray:
        env = MultiCrowdNavEnv("R1H2", render_mode="rgb_array", **overrides)
        env.reset(seed=0)
        return env.render()

    fill = (frame(scenario="corridor") == OBSTACLE_FILL).all(axis=-1)
    assert fill.sum() > 500
    assert not (frame() == OBSTACLE_FILL).all(axis=-1).any()
    pillar = (frame(obstacles=[Circle(center=(0.0, 0.0), radius=1.0)]) == OBSTACLE_FILL).all(axis=-1)
    # a 1 m pillar at 32 px/m: about pi * 32^2 pixels, less what the entities cover
    assert 1500 < pillar.sum() < 3300
    assert pillar[320, 320]
