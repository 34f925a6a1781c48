"""The ORCA safety shield (sb3_multisoc.evaluation.shield): one-step safety in constructed scenes, identity at
share 0 and with nothing near, fewer collisions in episodes, and its wiring (factory, command line, grid entries)."""

from __future__ import annotations

import functools
import json
import pickle
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from multicrowdnav import MultiCrowdNavEnv
from sb3_multisoc.baselines.classical import ORCARobotController
from sb3_multisoc.evaluation import evaluate, start_episode
from sb3_multisoc.evaluation.controllers import (
    GoalSeekingController,
    ModelController,
    make_controller_factory,
    shipped_models,
)
from sb3_multisoc.evaluation.reporting import run_grid
from sb3_multisoc.evaluation.shield import TIME_HORIZON, ShieldedController, shielded
from sb3_multisoc.run.cli import main

from .helpers import freeze

#: a shipped model, as an inner controller of the shield (its actions are not the ORCA robot's preferred velocity)
MODEL = shipped_models().get("multisoc_r5h20")
needs_model = pytest.mark.skipif(MODEL is None, reason="the shipped multisoc_r5h20 model is not there")


def _place_robot(env: MultiCrowdNavEnv, j: int, position: np.ndarray, goal: np.ndarray) -> None:
    world = env.world
    world.position[j] = position
    world.prev_position[j] = position
    world.goal[j] = goal
    world.velocity[j] = 0.0


def _settle(env: MultiCrowdNavEnv) -> dict[str, dict[str, np.ndarray]]:
    """One step with the robots standing still, so that the observations show the edited world."""
    observations, _, _, _, infos = env.step({agent: np.zeros(2) for agent in env.agents})
    assert all(info["status"] == "active" for info in infos.values()), infos
    return observations


def _one_step(env: MultiCrowdNavEnv, controller: Any, observations: dict) -> dict[str, dict[str, Any]]:
    """Configure ``controller`` for ``env``, act once on ``observations`` and step: the step's infos."""
    start_episode(controller, env)
    actions = controller.act({agent: observations[agent] for agent in env.agents})
    return env.step(actions)[4]


def _heading_to(env: MultiCrowdNavEnv, j: int) -> None:
    """Turn robot ``j`` to face its goal (unicycle robots drive along their heading)."""
    world = env.world
    to_goal = world.goal[j] - world.position[j]
    world.heading[j] = np.arctan2(to_goal[1], to_goal[0])


# --- (1) one-step safety in constructed scenes where the inner action collides --------------------------------------


def _static_human_scene(seed: int, gap: float, lateral: float, kinematics: str):
    """R1H1: a human standing ``gap`` [m] (surface to surface) ahead of the robot on its way to the goal, shifted
    ``lateral`` [m] across it."""
    env = MultiCrowdNavEnv("R1H1", robot={"kinematics": kinematics})
    env.reset(seed=seed)
    world = env.world
    ahead = (world.goal[0] - world.position[0]) / np.linalg.norm(world.goal[0] - world.position[0])
    across = np.array([-ahead[1], ahead[0]])
    freeze(env, 1, world.position[0] + (world.radius[0] + world.radius[1] + gap) * ahead + lateral * across)
    _heading_to(env, 0)
    return env, _settle(env)


def _walking_human_scene(seed: int, distance: float, lateral: float, kinematics: str):
    """R1H1: a human walking head-on at the robot (humans do not yield to robots), seen walking for two steps."""
    env = MultiCrowdNavEnv("R1H1", robot={"kinematics": kinematics})
    env.reset(seed=seed)
    world = env.world
    ahead = (world.goal[0] - world.position[0]) / np.linalg.norm(world.goal[0] - world.position[0])
    across = np.array([-ahead[1], ahead[0]])
    start = world.position[0] + distance * ahead + lateral * across
    world.position[1] = start
    world.prev_position[1] = start
    world.goal[1] = start - 8.0 * ahead
    world.velocity[1] = 0.0
    world.v_pref[1] = 1.0
    _heading_to(env, 0)
    _settle(env)
    return env, _settle(env)


def _wall_scene(seed: int, gap: float, x: float, angle: float, kinematics: str):
    """R1H0 with a 3 m wall (0.2 m thick) along y = 0: the robot ``gap`` [m] below it, its goal beyond it,
    ``angle`` [rad] off the wall's normal."""
    env = MultiCrowdNavEnv("R1H0", obstacles=[{"start": [-1.5, 0.0], "end": [1.5, 0.0]}],
                           robot={"kinematics": kinematics})
    env.reset(seed=seed)
    position = np.array([x, -(0.1 + env.world.radius[0] + gap)])
    _place_robot(env, 0, position, position + 4.0 * np.array([np.sin(angle), np.cos(angle)]))
    _heading_to(env, 0)
    return env, _settle(env)


def _robots_head_on_scene(seed: int, distance: float, lateral: float, kinematics: str):
    """R2H0: two robots ``distance`` [m] apart (centres), each with its goal behind the other."""
    env = MultiCrowdNavEnv("R2H0", robot={"kinematics": kinematics})
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    angle = rng.uniform(-np.pi, np.pi)
    ahead = np.array([np.cos(angle), np.sin(angle)])
    across = np.array([-ahead[1], ahead[0]])
    a, b = -0.5 * distance * ahead, 0.5 * distance * ahead + lateral * across
    _place_robot(env, 0, a, a + 6.0 * ahead)
    _place_robot(env, 1, b, b - 6.0 * ahead)
    _heading_to(env, 0)
    _heading_to(env, 1)
    return env, _settle(env)


SCENES = {
    "static human": (_static_human_scene, [(0.02, 0.0), (0.1, 0.2), (0.15, -0.25), (0.2, 0.0)]),
    "walking human": (_walking_human_scene, [(1.4, 0.0), (1.5, 0.15), (1.5, -0.3)]),
    "wall": (_wall_scene, [(0.02, 0.0, 0.0), (0.1, 0.5, 0.4), (0.1, 1.3, 0.0), (0.2, -1.0, -0.6)]),
    "robots head on": (_robots_head_on_scene, [(1.0, 0.0), (1.05, 0.1)]),
}


def _gaps(env: MultiCrowdNavEnv) -> np.ndarray:
    """The robots' surface distances to every other disc (humans and robots) after the step [m]."""
    world = env.world
    n = env.config.n_robots
    gaps = []
    for j in range(n):
        centre = np.linalg.norm(world.position - world.position[j], axis=1) - world.radius - world.radius[j]
        gaps.append(np.delete(centre, j))
    return np.concatenate(gaps) if gaps else np.zeros(0)


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
@pytest.mark.parametrize("scene", list(SCENES))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_shielded_step_does_not_collide_where_the_inner_one_does(scene: str, seed: int, kinematics: str) -> None:
    make_scene, cases = SCENES[scene]
    for case in cases:
        # the construction is a real one: straight to the goal collides on the next step
        env, observations = make_scene(seed, *case, kinematics)
        infos = _one_step(env, GoalSeekingController(), observations)
        assert any(info["status"] == "collided" for info in infos.values()), (scene, case, infos)
        # the same scene, shielded: nobody collides, checked on the simulator's state after the step
        env, observations = make_scene(seed, *case, kinematics)
        infos = _one_step(env, ShieldedController(GoalSeekingController()), observations)
        assert all(info["status"] == "active" and info["collision"] is None for info in infos.values()), (
            scene, case, infos)
        assert np.all(_gaps(env) > 0.0), (scene, case, _gaps(env))
        if scene == "wall":  # the robot's centre stays more than its radius off the wall (0.1 m half-thickness)
            assert env.world.position[0, 1] < -0.1 - env.world.radius[0], (case, env.world.position[0])


def test_a_shielded_episode_passes_a_human_straight_ahead() -> None:
    """Over a whole episode too: the shielded straight-to-goal robot goes round a human on its line."""
    for seed in (0, 1):
        env, observations = _static_human_scene(seed, 2.0, 0.0, "holonomic")
        controller = ShieldedController(GoalSeekingController())
        start_episode(controller, env)
        while env.agents:
            observations, _, _, _, infos = env.step(controller.act({a: observations[a] for a in env.agents}))
        assert infos["robot_0"]["status"] == "reached_goal"


# --- (2) share 0 is the identity; (3) with nothing near, the inner action goes through ---------------------------


def _inner_controllers() -> list[Callable[[], Any]]:
    inner: list[Callable[[], Any]] = [GoalSeekingController, ORCARobotController]
    if MODEL is not None:
        inner.append(functools.partial(ModelController.from_path, MODEL))
    return inner


def _record(controller: Any, env_id: str, seed: int, **overrides: Any) -> list[dict[str, np.ndarray]]:
    """The actions ``controller`` takes over one episode."""
    env = MultiCrowdNavEnv(env_id, **{**overrides, "mode": "episode"})
    observations, _ = env.reset(seed=seed)
    start_episode(controller, env)
    actions = []
    while env.agents:
        acted = controller.act({a: observations[a] for a in env.agents})
        actions.append(acted)
        observations, *_ = env.step(acted)
    return actions


@pytest.mark.filterwarnings("ignore:the model was trained without obstacles")
@pytest.mark.parametrize("make_inner", _inner_controllers())
def test_zero_responsibility_is_the_identity(make_inner: Callable[[], Any]) -> None:
    for env_id, overrides in (("R3H10", {"max_steps": 60}), ("R3H10", {"scenario": "doorway", "max_steps": 60}),
                              ("R2H5", {"robot": {"kinematics": "unicycle"}, "max_steps": 60})):
        if overrides.get("robot") and make_inner not in (GoalSeekingController, ORCARobotController):
            continue  # the shipped model is holonomic
        plain = _record(make_inner(), env_id, 7, **overrides)
        zero = _record(ShieldedController(make_inner(), responsibility=0.0), env_id, 7, **overrides)
        assert len(plain) == len(zero) > 1
        for a, b in zip(plain, zero, strict=True):
            assert list(a) == list(b)
            for agent in a:
                assert a[agent].dtype == b[agent].dtype
                np.testing.assert_array_equal(a[agent], b[agent])
    # through evaluate, the same outcomes bit for bit
    factory = functools.partial(shielded, make_inner, responsibility=0.0)
    assert evaluate(factory, "R3H10", n_episodes=2, seed=3).outcomes == evaluate(
        make_inner, "R3H10", n_episodes=2, seed=3).outcomes


@pytest.mark.parametrize(("make_inner", "kinematics"), [
    (make_inner, kinematics) for make_inner in _inner_controllers() for kinematics in ("holonomic", "unicycle")
    if kinematics == "holonomic" or make_inner in (GoalSeekingController, ORCARobotController)  # the model: holonomic
])
def test_with_nothing_near_the_inner_action_goes_through(make_inner: Callable[[], Any], kinematics: str) -> None:
    # one robot alone, and one robot that sees two humans standing behind it, out of its way
    env = MultiCrowdNavEnv("R1H2", robot={"kinematics": kinematics}, mode="episode")
    env.reset(seed=4)
    world = env.world
    ahead = (world.goal[0] - world.position[0]) / np.linalg.norm(world.goal[0] - world.position[0])
    freeze(env, 1, world.position[0] - 2.5 * ahead)
    freeze(env, 2, world.position[0] - 3.5 * ahead + np.array([-ahead[1], ahead[0]]))
    _heading_to(env, 0)
    far = _settle(env)
    assert far["robot_0"]["node_mask"].sum() == 3  # the robot and both humans
    alone, _ = MultiCrowdNavEnv("R1H0", robot={"kinematics": kinematics}).reset(seed=4)
    for observations in (alone, far):
        inner, shield = make_inner(), ShieldedController(make_inner())
        for controller in (inner, shield):
            start_episode(controller, env)
        expected, got = inner.act(observations)["robot_0"], shield.act(observations)["robot_0"]
        np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-6)  # float32 rounding at most
        np.testing.assert_array_equal(got, expected)  # in fact the inner action itself
    # and over a whole episode of a lone robot
    plain = _record(make_inner(), "R1H0", 5, robot={"kinematics": kinematics})
    guarded = _record(ShieldedController(make_inner()), "R1H0", 5, robot={"kinematics": kinematics})
    assert len(plain) == len(guarded)
    for a, b in zip(plain, guarded, strict=True):
        np.testing.assert_array_equal(a["robot_0"], b["robot_0"])


def test_the_orca_robot_takes_a_preferred_velocity() -> None:
    """The hook the shield plans with: ``preferred=None`` is straight to the goal, the ORCA robot's own action."""
    from multicrowdnav.observation import ObservationLayout
    from multicrowdnav.world import goal_velocity

    env = MultiCrowdNavEnv("R3H10", scenario="doorway")
    observations, _ = env.reset(seed=2)
    orca = ORCARobotController(responsibility=1.0)
    start_episode(orca, env)
    for _ in range(5):
        for obs in observations.values():
            ego = np.asarray(obs["ego"], dtype=np.float64)
            goal = goal_velocity(ego[None, ObservationLayout.EGO_GOAL], ego[None, ObservationLayout.EGO_V_PREF],
                                 env.config.time_step)[0]
            own = orca.velocity(obs)
            assert own.dtype == np.float32
            np.testing.assert_array_equal(orca.velocity(obs, preferred=None), own)
            np.testing.assert_array_equal(orca.velocity(obs, preferred=goal), own)
            np.testing.assert_array_equal(orca.plan_velocity(obs).astype(np.float32), own)
        observations, *_ = env.step(orca.act({a: observations[a] for a in env.agents}))


# --- (4) fewer collisions in episodes -----------------------------------------------------------------------------


def test_the_shield_cuts_collisions_in_episodes() -> None:
    plain = evaluate(make_controller_factory("goal"), "R3H10", n_episodes=8, seed=1000).metrics
    guarded = evaluate(make_controller_factory("goal", shield="orca"), "R3H10", n_episodes=8, seed=1000).metrics
    assert plain["collision_rate"] >= 0.3
    assert guarded["collision_rate"] < 0.5 * plain["collision_rate"]
    assert guarded["success_rate"] > plain["success_rate"]
    # straight to the goal is the ORCA robot's preferred velocity: shielded with its time horizon, it is orca-full
    # (up to the float32 rounding of the goal action, which the outcomes do not see)
    like_full = functools.partial(shielded, GoalSeekingController, time_horizon=5.0)
    like_full = evaluate(like_full, "R3H10", n_episodes=8, seed=1000).metrics
    full = evaluate(make_controller_factory("orca-full"), "R3H10", n_episodes=8, seed=1000).metrics
    for key in ("success_rate", "collision_rate", "timeout_rate"):
        assert like_full[key] == full[key], key


def test_a_half_share_avoids_less_than_a_full_one() -> None:
    results = {share: evaluate(functools.partial(shielded, GoalSeekingController, responsibility=share), "R3H10",
                               n_episodes=8, seed=1000).metrics["collision_rate"] for share in (0.0, 0.5, 1.0)}
    assert results[1.0] <= results[0.5] < results[0.0]


@needs_model
def test_the_factory_shields_a_shipped_model_and_pickles() -> None:
    factory = make_controller_factory("multisoc_r5h20", shield="orca", shield_responsibility=0.5)
    copy = pickle.loads(pickle.dumps(factory))
    controller = copy()
    assert isinstance(controller, ShieldedController) and controller.responsibility == 0.5
    assert isinstance(controller.inner, ModelController)
    assert controller.orca.time_horizon == TIME_HORIZON == 1.0 and controller.orca.responsibility == 0.5
    assert ShieldedController(GoalSeekingController(), time_horizon=3.0, safety_space=0.2).orca.safety_space == 0.2
    serial = evaluate(factory, "R2H5", n_episodes=2, seed=0, n_workers=1)
    parallel = evaluate(factory, "R2H5", n_episodes=2, seed=0, n_workers=2)  # the factory pickled to the workers

    def ends(result: Any) -> list[tuple[int, int, str, int]]:
        return [(o.episode, o.robot, o.status, o.steps) for o in result.outcomes]

    assert ends(serial) == ends(parallel)
    # a .zip path works as the shipped name does
    by_path = make_controller_factory(str(MODEL), shield="orca", shield_responsibility=0.5)
    assert ends(evaluate(by_path, "R2H5", n_episodes=2, seed=0)) == ends(serial)
    # without a shield the factory is what it was
    assert make_controller_factory("goal") is GoalSeekingController


# --- (5) the command line ------------------------------------------------------------------------------------------


def test_cli_evaluate_with_the_shield(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "sb3_multisoc", "evaluate", "goal", "--shield", "orca", "--robots", "2",
         "--humans", "4", "--episodes", "2", "--out-dir", str(tmp_path), "--format", "json"],
        cwd=tmp_path, capture_output=True, text=True, check=True, timeout=600,
    )
    metrics = json.loads(out.stdout)
    expected = evaluate(make_controller_factory("goal", shield="orca"), "R2H4", n_episodes=2, seed=1000).metrics
    assert metrics["collision_rate"] == pytest.approx(expected["collision_rate"])
    assert metrics["success_rate"] == pytest.approx(expected["success_rate"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval_goal_R2H4_shield-orca_orca_seed1000.csv",
                                                          "eval_goal_R2H4_shield-orca_orca_seed1000.json"]


def test_cli_share_suffix_table_and_render(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "goal", "--shield", "orca", "--shield-responsibility", "0.5", "--robots", "1",
                 "--humans", "3", "--episodes", "2", "--out-dir", str(tmp_path), "--no-progress"]) == 0
    assert capsys.readouterr().out.startswith("goal on R1H3 (orca, shield orca), 2 episodes")
    assert sorted(p.name for p in tmp_path.glob("*.json")) == ["eval_goal_R1H3_shield-orca-r0.5_orca_seed1000.json"]
    video = tmp_path / "episode.gif"
    assert main(["render", "goal", "--shield", "orca", "--robots", "1", "--humans", "3", "--max-steps", "6",
                 "--out", str(video), "--no-progress"]) == 0
    assert video.is_file() and "wrote" in capsys.readouterr().out


# --- (6) bad values ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"responsibility": 1.5}, ["responsibility=1.5", "[0, 1]"]),
        ({"responsibility": -0.1}, ["responsibility=-0.1", "[0, 1]"]),
        ({"responsibility": float("nan")}, ["responsibility=nan", "[0, 1]"]),
        ({"responsibility": True}, ["responsibility=True", "[0, 1]"]),
        ({"responsibility": "1"}, ["responsibility='1'", "[0, 1]"]),
        ({"time_horizon": -1.0}, ["time_horizon=-1.0", "> 0"]),
        ({"max_neighbors": 2.5}, ["max_neighbors=2.5", "integer"]),
    ],
)
def test_bad_shield_parameters_are_named(kwargs: dict[str, Any], words: list[str]) -> None:
    with pytest.raises(ValueError) as error:
        ShieldedController(GoalSeekingController(), **kwargs)
    assert all(word in str(error.value) for word in words), str(error.value)


def test_bad_inner_controllers_and_factory_options_are_named() -> None:
    with pytest.raises(ValueError, match="inner=.* is not a controller: it has no reset"):
        ShieldedController(object())
    with pytest.raises(ValueError, match=r"shield='cbf' is not allowed; expected one of \['orca'\]"):
        make_controller_factory("goal", shield="cbf")
    with pytest.raises(ValueError, match=r"shield_responsibility=2 is not allowed; expected a number in \[0, 1\]"):
        make_controller_factory("goal", shield="orca", shield_responsibility=2)
    with pytest.raises(ValueError, match="shield_responsibility=0.5 needs a shield"):
        make_controller_factory("goal", shield_responsibility=0.5)
    with pytest.raises(ValueError, match="built-in controller 'goal'"):  # the model options are still checked
        make_controller_factory("goal", robots_as_humans=True, shield="orca")


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--shield", "cbf"], ["--shield", "invalid choice: 'cbf'"]),
        (["--shield", "orca", "--shield-responsibility", "1.5"], ["--shield-responsibility", "1.5 is not allowed",
                                                                   "[0, 1]"]),
        (["--shield", "orca", "--shield-responsibility", "half"],
         ["--shield-responsibility", "'half' is not a number"]),
        (["--shield-responsibility", "0.5"], ["--shield-responsibility needs --shield orca"]),
    ],
)
def test_cli_rejects_bad_shield_values(argv: list[str], words: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["evaluate", "goal", "--robots", "1", "--humans", "1", "--episodes", "1", "--no-save", *argv])
    assert exit_.value.code == 2
    message = capsys.readouterr().err
    assert all(word in message for word in words), message


# --- (7) grid entries ----------------------------------------------------------------------------------------------


def test_grid_entries_take_the_shield(tmp_path: Path) -> None:
    grid = tmp_path / "grid.yml"
    grid.write_text(yaml.safe_dump({
        "episodes": 3, "seed": 1000,
        "models": {"goal": "goal", "goal, shielded": {"model": "goal", "shield": "orca"},
                   "goal, half shield": {"model": "goal", "shield": "orca", "shield_responsibility": 0.5},
                   "orca-full": "orca-full"},
        "conditions": {"R3H10": {"robots": 3, "humans": 10}}}, sort_keys=False))
    table = run_grid(grid, out=tmp_path / "table.md")
    rows = {line.split("|")[2].strip(): line.split("|")[3:] for line in table.splitlines()
            if line.startswith("| R3H10")}
    assert list(rows) == ["goal", "goal, shielded", "goal, half shield", "orca-full"]
    direct = evaluate(make_controller_factory("goal", shield="orca"), "R3H10", n_episodes=3, seed=1000).metrics
    def percent(cell: str) -> float:
        return float(cell.strip().rstrip("%"))

    success, collision = (percent(cell) for cell in rows["goal, shielded"][:2])
    assert success == pytest.approx(100 * direct["success_rate"], abs=0.051)
    assert collision == pytest.approx(100 * direct["collision_rate"], abs=0.051)
    assert collision < percent(rows["goal"][1])
    # a bad entry fails before any cell runs (the table file is written only once the grid is checked)
    for entry, words in (({"model": "goal", "shield": "cbf"}, ["'bad'", "shield='cbf'"]),
                         ({"model": "goal", "shield": "orca", "shield_responsibility": 2},
                          ["'bad'", "shield_responsibility=2", "[0, 1]"]),
                         ({"model": "goal", "shield_responsibility": 0.5}, ["'bad'", "needs a shield"]),
                         ({"model": "goal", "shields": "orca"}, ["'bad'", "shields"])):
        grid.write_text(yaml.safe_dump({"episodes": 1, "models": {"fine": "goal", "bad": entry},
                                        "conditions": {"R1H3": {"robots": 1, "humans": 3}}}))
        out = tmp_path / "bad.md"
        with pytest.raises(ValueError) as error:
            run_grid(grid, out=out)
        assert all(word in str(error.value) for word in words), str(error.value)
        assert not out.exists()


# ------------------------------------------------------------------------------------------------ the batched path
class _GivenActions:
    """A test controller whose batch actions are set by the test (random ones, some beyond v_pref)."""

    actions: np.ndarray

    def reset(self, agents) -> None:
        pass

    def act(self, observations):
        raise AssertionError("only act_batch is used")

    def act_batch(self, observations, rows, episode_starts):
        return self.actions


_BATCH_SCENES = [
    ("R3H10", {}),
    ("R3H10", {"scenario": "doorway"}),
    ("R3H10", {"scenario": "random_obstacles"}),
    ("R5H20", {"scenario": "corridor", "robot": {"waypoints": True}}),
    ("R2H5", {"robot": {"kinematics": "unicycle"}}),
]


@pytest.mark.parametrize(("env_id", "overrides"), _BATCH_SCENES)
@pytest.mark.parametrize("obstacle_map", [True, False])
def test_the_batched_shield_and_orca_robot_equal_the_row_by_row_ones(env_id, overrides, obstacle_map) -> None:
    env = MultiCrowdNavEnv(env_id, **{**overrides, "mode": "episode", "max_steps": 40})
    rng = np.random.default_rng(0)
    inner = _GivenActions()
    shield = ShieldedController(inner, obstacle_map=obstacle_map)
    orca = ORCARobotController(responsibility=1.0, obstacle_map=obstacle_map)
    n_changed = 0
    for seed in range(3):
        observations, _ = env.reset(seed=seed)
        for controller in (shield, orca):
            start_episode(controller, env)
        while env.agents:
            agents = list(env.agents)
            batch = {key: np.stack([observations[a][key] for a in agents]) for key in observations[agents[0]]}
            inner.actions = rng.uniform(-1.5, 1.5, size=(len(agents), 2)).astype(np.float32)
            rows, starts = np.arange(len(agents)), np.zeros(len(agents), dtype=bool)
            batched = shield.act_batch(batch, rows, starts)
            by_row = np.stack([shield.shield(observations[a], inner.actions[i]) for i, a in enumerate(agents)])
            assert batched.dtype == by_row.dtype == np.float32
            np.testing.assert_array_equal(batched, by_row)
            n_changed += int(np.count_nonzero(np.any(batched != inner.actions, axis=1)))
            planned = orca.act_batch(batch, rows, starts)
            np.testing.assert_array_equal(planned, np.stack([orca.act({a: observations[a]})[a] for a in agents]))
            observations, *_ = env.step({a: planned[i] for i, a in enumerate(agents)})
    assert n_changed > 0  # the shield stepped in, so the comparison covers its ORCA step


# ------------------------------------------------------------------------------------------------ in training
_MIXTURE = {
    "mode": "respawn", "robot": {"waypoints": True}, "max_steps": 20,
    "scenes": {"robots": [1, 3], "copies_per_engine": 1, "scenes": [
        {"scenario": "circle_crossing", "n_humans": [5, 10]},
        {"scenario": "doorway", "n_humans": [0, 5]},
        {"scenario": "random_obstacles", "n_humans": [0, 5]},
    ]},
}


@pytest.mark.parametrize("env_kwargs", [{"scenario": "doorway"}, _MIXTURE], ids=["doorway", "mixture"])
def test_training_with_the_shield_executes_the_shielded_actions(env_kwargs) -> None:
    from sb3_multisoc.vec_env import ShieldedVecEnv, make_vec_env

    venv = make_vec_env("R3H10", n_copies=4, seed=5, monitor=False, shield="orca", **env_kwargs)
    assert isinstance(venv, ShieldedVecEnv)
    sim = venv.venv
    rng = np.random.default_rng(1)
    observations = venv.reset()
    n_changed = 0
    scenes: list = []  # the configs themselves (ids of collected ones could be reused)
    for _ in range(60):
        actions = rng.uniform(-1.2, 1.2, size=(venv.num_envs, 2)).astype(np.float32)
        expected = np.array(actions, copy=True)
        for rows, config, _ in sim.scene_rows():  # an independent shield per scene, configured from its config
            if not any(config is seen for seen in scenes):
                scenes.append(config)
            shield = ShieldedController(GoalSeekingController())
            shield.configure(config)
            for i in range(rows.start, rows.stop):
                expected[i] = shield.shield({key: value[i] for key, value in observations.items()}, actions[i])
        venv.step_async(actions)
        np.testing.assert_array_equal(sim._actions, expected)  # what the simulators execute
        n_changed += int(np.count_nonzero(np.any(expected != actions, axis=1)))
        observations, *_ = venv.step_wait()
    assert n_changed > 0 and venv.n_shielded == n_changed and venv.n_actions == 60 * venv.num_envs
    if "scenes" in env_kwargs:
        assert len(scenes) > len(sim.scene_rows())  # groups drew new scenes, and the shield followed them
    # a switched-off shield executes the policy's actions
    off = make_vec_env("R3H10", n_copies=2, seed=5, monitor=False, shield="orca", shield_responsibility=0.0,
                       **env_kwargs)
    off.reset()
    actions = rng.uniform(-1.2, 1.2, size=(off.num_envs, 2)).astype(np.float32)
    off.step_async(actions)
    np.testing.assert_array_equal(off.venv._actions, actions)


def test_training_shield_options_are_checked() -> None:
    from sb3_multisoc.vec_env import ShieldedVecEnv, make_vec_env

    with pytest.raises(ValueError, match="shield='cbf'"):
        make_vec_env("R2H3", n_copies=1, shield="cbf")
    with pytest.raises(ValueError, match="shield_responsibility=2"):
        make_vec_env("R2H3", n_copies=1, shield="orca", shield_responsibility=2)
    with pytest.raises(RuntimeError, match="backend='supersuit'"):
        make_vec_env("R2H3", n_copies=1, shield="orca", backend="supersuit")
    with pytest.raises(ValueError, match="wraps a MultiRobotVecEnv"):
        ShieldedVecEnv(make_vec_env("R2H3", n_copies=1))
