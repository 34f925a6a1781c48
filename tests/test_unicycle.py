"""Unicycle robots (``robot.kinematics="unicycle"``): kinematics on constructed cases, the APIs, training and the
classical controllers on unicycle envs."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import multicrowdnav
from multicrowdnav import MultiCrowdNavEnv, RobotConfig, make_config
from multicrowdnav.kinematics import unicycle_command, unicycle_motion, wrap_angle
from multicrowdnav.observation import ObservationLayout

from .helpers import pettingzoo_tests

DT = 0.25
UNICYCLE = {"kinematics": "unicycle"}


def make_env(n_robots: int = 1, max_rotation: float = 0.1, v_pref: float = 1.0, **overrides) -> MultiCrowdNavEnv:
    """A human-free unicycle env, reset, with every robot placed by hand far from its goal (nothing ends)."""
    env = MultiCrowdNavEnv(f"R{n_robots}H0", robot={**UNICYCLE, "max_rotation": max_rotation, "v_pref": v_pref},
                           max_steps=10_000, **overrides)
    env.reset(seed=0)
    world = env.world
    for j in range(n_robots):
        world.position[j] = (10.0 * j, 0.0)
        world.prev_position[j] = world.position[j]
        world.goal[j] = (10.0 * j, 100.0)
        world.heading[j] = 0.0
    world.velocity[:] = 0.0
    return env


def place(env: MultiCrowdNavEnv, heading: float, j: int = 0) -> np.ndarray:
    env.world.heading[j] = heading
    return env.world.position[j].copy()


def step(env: MultiCrowdNavEnv, *commands) -> dict:
    obs, *_ = env.step({f"robot_{j}": np.asarray(c, dtype=np.float64) for j, c in enumerate(commands)})
    return obs


def chord(speed: float, heading: float, rotation: float) -> np.ndarray:
    """CrowdNav++'s differential-drive displacement (its ``compute_position``), straight when ``rotation`` is 0."""
    if rotation == 0.0:
        return speed * DT * np.array([math.cos(heading), math.sin(heading)])
    radius = speed / (rotation / DT)
    return radius * np.array([math.sin(heading + rotation) - math.sin(heading),
                              math.cos(heading) - math.cos(heading + rotation)])


# --------------------------------------------------------------------------------------------- config and spaces
def test_holonomic_stays_the_default() -> None:
    assert RobotConfig().kinematics == "holonomic"
    space = MultiCrowdNavEnv("R2H2").action_space("robot_0")
    assert space.shape == (2,) and space.low.tolist() == [-1.0, -1.0] and space.high.tolist() == [1.0, 1.0]


def test_action_space_bounds_speed_and_rotation() -> None:
    env = MultiCrowdNavEnv("R2H2", robot={**UNICYCLE, "v_pref": 1.5, "max_rotation": 0.3})
    space = env.action_space("robot_1")
    assert space.dtype == np.float32 and space.shape == (2,)
    np.testing.assert_array_equal(space.low, np.array([-1.5, -0.3], dtype=np.float32))
    np.testing.assert_array_equal(space.high, np.array([1.5, 0.3], dtype=np.float32))
    assert RobotConfig(kinematics="unicycle").max_rotation == 0.1  # CrowdNav++'s clip


@pytest.mark.parametrize("value", [0, 0.0, -0.1, 3.2, math.nan, math.inf, True, "0.1", None])
def test_invalid_max_rotation_raises_naming_the_parameter(value) -> None:
    with pytest.raises(ValueError, match=r"robot\.max_rotation"):
        RobotConfig(kinematics="unicycle", max_rotation=value)
    with pytest.raises(ValueError, match=r"robot\.max_rotation"):
        make_config("R1H0", **{"robot.kinematics": "unicycle", "robot.max_rotation": value})


def test_invalid_kinematics_raises_naming_the_parameter_and_the_choices() -> None:
    with pytest.raises(ValueError, match=r"robot\.kinematics='bicycle'.*'holonomic', 'unicycle'"):
        RobotConfig(kinematics="bicycle")
    with pytest.raises(ValueError, match="Did you mean 'unicycle'"):
        make_config("R1H0", robot={"kinematics": "unicycl"})


def test_bad_actions_raise_clear_errors() -> None:
    env = make_env(2)
    with pytest.raises(ValueError, match=r"robot_1.*shape.*speed"):
        env.step({"robot_0": np.zeros(2), "robot_1": np.zeros(3)})
    with pytest.raises(ValueError, match="robot_0.*finite"):
        env.step({"robot_0": np.array([0.0, np.nan]), "robot_1": np.zeros(2)})
    engine = multicrowdnav.BatchedMultiCrowdNav(make_config("R2H0", robot=UNICYCLE, mode="respawn"), 2)
    engine.reset(seeds=[0, 1])
    with pytest.raises(ValueError, match=r"expected \(4, 2\).*speed"):
        engine.step(np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"copy 1, robot 0"):
        engine.step(np.array([[0, 0], [0, 0], [np.inf, 0], [0, 0]]))


# --------------------------------------------------------------------------------------------- kinematics
def test_straight_drive() -> None:
    env = make_env()
    start = place(env, 0.3)
    obs = step(env, (0.8, 0.0))
    world = env.world
    np.testing.assert_allclose(world.position[0] - start, 0.8 * DT * np.array([math.cos(0.3), math.sin(0.3)]),
                               rtol=0, atol=1e-15)
    assert world.heading[0] == 0.3
    np.testing.assert_allclose(world.velocity[0], 0.8 * np.array([math.cos(0.3), math.sin(0.3)]), atol=1e-15)
    ego = obs["robot_0"]["ego"]
    assert ego[multicrowdnav.ObservationLayout.EGO_HEADING] == np.float32(0.3)
    np.testing.assert_allclose(ego[2:4], world.velocity[0], atol=1e-7)
    assert env.world.robot_path_length[0] == pytest.approx(0.8 * DT)


def test_pure_rotation_at_zero_speed_turns_the_heading_in_place() -> None:
    env = make_env()
    start = place(env, 0.3)
    for _ in range(3):
        obs = step(env, (0.0, 0.07))
    world = env.world
    np.testing.assert_array_equal(world.position[0], start)
    np.testing.assert_array_equal(world.velocity[0], 0.0)
    assert world.heading[0] == pytest.approx(0.3 + 3 * 0.07, abs=1e-15)
    assert obs["robot_0"]["ego"][6] == pytest.approx(0.51, abs=1e-7)
    assert world.robot_path_length[0] == 0.0


@pytest.mark.parametrize(("command", "applied"), [
    ((5.0, 2.0), (1.0, 0.1)),
    ((-5.0, -2.0), (-1.0, -0.1)),  # backwards, as CrowdNav++ allows
    ((1e300, -1e300), (1.0, -0.1)),
    ((0.4, 0.5), (0.4, 0.1)),
    ((-3.0, 0.02), (-1.0, 0.02)),
])
def test_both_components_are_clipped_to_their_bounds(command, applied) -> None:
    env = make_env(max_rotation=0.1, v_pref=1.0)
    start = place(env, 1.0)
    step(env, command)
    speed, rotation = applied
    world = env.world
    assert world.heading[0] == pytest.approx(1.0 + rotation, abs=1e-15)
    np.testing.assert_allclose(world.position[0] - start, chord(speed, 1.0, rotation), rtol=1e-12, atol=1e-15)
    assert env.action_space("robot_0").contains(np.array(applied, dtype=np.float32))


def test_clipping_uses_each_robots_v_pref() -> None:
    env = make_env(2)
    env.world.v_pref[1] = 0.5  # what a per-robot speed limit looks like to the engine
    starts = [place(env, 0.0, 0), place(env, 0.0, 1)]
    step(env, (2.0, 0.0), (2.0, 0.0))
    np.testing.assert_allclose(env.world.position[0] - starts[0], (1.0 * DT, 0.0))
    np.testing.assert_allclose(env.world.position[1] - starts[1], (0.5 * DT, 0.0))


@pytest.mark.parametrize(("heading", "rotation", "expected"), [
    (math.pi - 0.04, 0.1, -math.pi + 0.06),
    (-math.pi + 0.04, -0.1, math.pi - 0.06),
    (math.pi - 0.1, 0.1, math.pi),  # pi itself is in (-pi, pi]
])
def test_heading_wraps_around(heading: float, rotation: float, expected: float) -> None:
    env = make_env()
    start = place(env, heading)
    obs = step(env, (1.0, rotation))
    assert env.world.heading[0] == pytest.approx(expected, abs=1e-12)
    assert -math.pi < env.world.heading[0] <= math.pi
    assert obs["robot_0"]["ego"][6] == pytest.approx(expected, abs=1e-6)
    # the motion does not see the wrap: the same arc as without it
    np.testing.assert_allclose(env.world.position[0] - start, chord(1.0, heading, rotation), atol=1e-12)


def test_many_turns_keep_the_heading_in_range() -> None:
    env = make_env(max_rotation=math.pi)
    place(env, 0.0)
    total = 0.0
    for k in range(40):
        rotation = (-1) ** (k // 10) * 2.9
        total += rotation
        step(env, (0.0, rotation))
        heading = env.world.heading[0]
        assert -math.pi < heading <= math.pi
        assert math.cos(heading) == pytest.approx(math.cos(total), abs=1e-9)
        assert math.sin(heading) == pytest.approx(math.sin(total), abs=1e-9)


def test_turn_then_drive_reaches_the_expected_position() -> None:
    env = make_env(max_rotation=math.pi / 4)
    start = place(env, 0.0)
    step(env, (0.0, math.pi / 4))
    step(env, (0.0, 1.0))  # clipped to pi / 4: a quarter turn in all
    assert env.world.heading[0] == pytest.approx(math.pi / 2, abs=1e-15)
    np.testing.assert_array_equal(env.world.position[0], start)
    for _ in range(4):
        step(env, (1.0, 0.0))
    np.testing.assert_allclose(env.world.position[0] - start, (0.0, 4 * DT), atol=1e-12)
    assert env.world.robot_path_length[0] == pytest.approx(4 * DT)


def test_driving_while_turning_follows_crowdnavs_arc() -> None:
    env = make_env(max_rotation=0.5)
    start = place(env, 1.0)
    step(env, (0.6, 0.4))
    np.testing.assert_allclose(env.world.position[0] - start, chord(0.6, 1.0, 0.4), rtol=1e-12)
    # a full circle of constant commands comes back to the start
    env = make_env(max_rotation=0.5)
    start = place(env, 0.0)
    n = 16
    for _ in range(n):
        step(env, (0.7, 2 * math.pi / n))
    np.testing.assert_allclose(env.world.position[0], start, atol=1e-12)
    assert env.world.heading[0] == pytest.approx(0.0, abs=1e-12)
    # it stays on the circle of radius v / omega
    radius = 0.7 / (2 * math.pi / n / DT)
    np.testing.assert_allclose(np.linalg.norm(env.world.position[0] - start - (0.0, radius)), radius, rtol=1e-12)


def test_unicycle_motion_is_smooth_through_zero_rotation() -> None:
    heading = np.full(5, 0.7)
    command = np.array([[1.0, r] for r in (-1e-9, -1e-12, 0.0, 1e-12, 1e-9)])
    velocity, new_heading = unicycle_motion(heading, command, DT)
    np.testing.assert_allclose(velocity, np.tile([math.cos(0.7), math.sin(0.7)], (5, 1)), atol=1e-9)
    np.testing.assert_allclose(new_heading, 0.7 + command[:, 1], atol=1e-15)


def test_wrap_angle_range() -> None:
    angles = np.array([0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 7.0, -7.0, -1e-20, 2 * math.pi])
    wrapped = wrap_angle(angles)
    assert np.all(wrapped > -math.pi) and np.all(wrapped <= math.pi)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(angles), atol=1e-12)
    assert wrapped[1] == wrapped[2] == math.pi


def facing(error: float) -> float:
    """The speed fraction of :func:`unicycle_command` at a heading error left after the turn (45-degree ramp)."""
    limit = math.cos(math.pi / 4)
    return min(max((math.cos(error) - limit) / (1.0 - limit), 0.0), 1.0)


def test_unicycle_command_turns_towards_the_velocity_and_scales_the_speed() -> None:
    velocity = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, 0.0], [0.5, 0.5], [0.0, -0.8]])
    heading = np.array([0.0, 0.0, 0.0, 1.0, math.pi / 4, -1.0])
    command = unicycle_command(velocity, heading, 0.3)
    np.testing.assert_allclose(command[0], (1.0, 0.0))  # facing it: full speed, no turn
    np.testing.assert_allclose(command[1], (0.0, 0.3))  # far off: turn by the bound on the spot
    assert command[2, 0] == 0.0 and abs(command[2, 1]) == pytest.approx(0.3)  # behind: turn on the spot
    np.testing.assert_array_equal(command[3], (0.0, 0.0))  # no wish, no motion
    np.testing.assert_allclose(command[4], (math.sqrt(0.5), 0.0), atol=1e-12)
    error = math.pi / 2 - 1.0 - 0.3  # left after turning by the bound: slower
    np.testing.assert_allclose(command[5], (0.8 * facing(error), -0.3), rtol=1e-12)
    assert 0.0 < command[5, 0] < 0.8 * math.cos(error)  # never more than the component along the heading
    # within the bound it turns exactly onto the direction, at full speed
    np.testing.assert_allclose(unicycle_command(np.array([[0.0, 1.0]]), np.array([1.5]), 0.3),
                               [[1.0, math.pi / 2 - 1.5]], atol=1e-12)
    with pytest.raises(ValueError, match="drive_angle"):
        unicycle_command(velocity, heading, 0.3, drive_angle=2.0)


@pytest.mark.parametrize("max_rotation", [0.1, 0.5, math.pi])
def test_unicycle_command_brings_the_robot_onto_its_goal_without_circling_it(max_rotation: float) -> None:
    """Straight-to-goal velocities through :func:`unicycle_command` from random starts and headings converge."""
    from multicrowdnav.world import goal_velocity

    rng = np.random.default_rng(0)
    n = 64
    position = rng.uniform(-1.0, 1.0, (n, 2)) * rng.uniform(0.01, 4.0, (n, 1))
    heading = rng.uniform(-math.pi, math.pi, n)
    for _ in range(150):
        desired = goal_velocity(-position, np.ones(n), DT)
        velocity, heading = unicycle_motion(heading, unicycle_command(desired, heading, max_rotation), DT)
        position = position + velocity * DT
    assert np.linalg.norm(position, axis=1).max() < 1e-3


# --------------------------------------------------------------------------------------------- finished robots
def _finish_robot_0(motion: str, heading: float, offset: tuple[float, float]) -> MultiCrowdNavEnv:
    """Robot 0 next to its goal (it finishes in the first step), robot 1 far from its own (it stays live)."""
    env = make_env(2, max_rotation=0.5, finished_robot_motion=motion)
    world = env.world
    world.goal[0] = world.position[0] - np.asarray(offset)
    world.heading[0] = heading
    return env


@pytest.mark.parametrize("motion", ["stop", "constant_velocity", "goal_seeking"])
def test_finished_robots_move_through_the_unicycle_model(motion: str) -> None:
    env = _finish_robot_0(motion, heading=0.0, offset=(-0.1, 0.0))  # goal 0.1 m ahead
    start = env.world.position[0].copy()
    _, _, terminations, _, infos = env.step({"robot_0": np.array([1.0, 0.0]), "robot_1": np.zeros(2)})
    assert terminations["robot_0"] and infos["robot_0"]["status"] == "reached_goal"
    after_goal = env.world.position[0].copy()
    np.testing.assert_allclose(after_goal - start, (DT, 0.0))
    for _ in range(30):
        env.step({"robot_1": np.zeros(2)})
        assert -math.pi < env.world.heading[0] <= math.pi
    moved = env.world.position[0] - after_goal
    if motion == "stop":
        np.testing.assert_array_equal(moved, 0.0)
        assert env.world.heading[0] == 0.0
    elif motion == "constant_velocity":  # straight on along its heading
        np.testing.assert_allclose(moved, (30 * DT, 0.0), atol=1e-12)
        assert env.world.heading[0] == 0.0
    else:  # it overshot by 0.15 m: turns around (mostly on the spot) and drives back onto the goal
        assert np.linalg.norm(env.world.position[0] - env.world.goal[0]) < 1e-3
        assert math.cos(env.world.heading[0]) < -0.5
    assert env.world.robot_status[0] == multicrowdnav.REACHED_GOAL


def test_engine_copies_run_the_envs_episodes_with_unicycle_robots() -> None:
    """Copy ``c`` of an episode-mode engine runs what a MultiCrowdNavEnv with the same seed runs, bit for bit."""
    config = make_config("R3H4", max_steps=40, robot=UNICYCLE)
    seeds = [5, 6]
    engine = multicrowdnav.BatchedMultiCrowdNav(config, len(seeds))
    engine.reset(seeds=seeds)
    envs = [MultiCrowdNavEnv(config) for _ in seeds]
    for env, seed in zip(envs, seeds, strict=True):
        env.reset(seed=seed)
    rng = np.random.default_rng(0)
    for _ in range(config.max_steps):
        commands = rng.uniform(-1.0, 1.0, size=(len(seeds), config.n_robots, 2))
        commands[..., 0] += 0.5
        result = engine.advance(commands)
        for c, env in enumerate(envs):
            if env.agents:
                obs, *_ = env.step({a: commands[c, env.robot_index(a)] for a in env.agents})
                np.testing.assert_array_equal(engine.batch.position[c], env.world.position)
                np.testing.assert_array_equal(engine.batch.heading[c], env.world.heading)
                for agent, ob in obs.items():
                    row = c * config.n_robots + env.robot_index(agent)
                    np.testing.assert_array_equal(result.observations["ego"][row], ob["ego"])


# --------------------------------------------------------------------------------------------- APIs
PRESETS = [
    ("R3H5", {"robot": UNICYCLE}),
    ("R2H4", {"robot": {**UNICYCLE, "max_rotation": 0.5}, "mode": "respawn", "max_steps": 40}),
    ("R2H6", {"robot": {**UNICYCLE, "fov_deg": 90.0}, "max_observed": 3, "finished_robot_motion": "stop"}),
    # unicycle robots among walls: the two features together
    ("R3H6", {"robot": UNICYCLE, "scenario": "doorway"}),
    ("R2H4", {"robot": UNICYCLE, "scenario": "corridor", "mode": "respawn", "max_steps": 40}),
]


test_parallel_api, test_parallel_seed = pettingzoo_tests(PRESETS)


def test_vec_env_takes_the_unicycle_action_space_and_both_backends_agree() -> None:
    from sb3_multisoc.vec_env import make_vec_env

    kwargs = {"robot_area": 3.0, "robot_min_travel": 1.0, "max_steps": 10, "robot": {**UNICYCLE, "max_rotation": 0.4}}
    batched = make_vec_env("R2H3", n_copies=2, seed=3, monitor=False, backend="batched", **kwargs)
    reference = make_vec_env("R2H3", n_copies=2, seed=3, monitor=False, backend="supersuit", **kwargs)
    space = batched.action_space
    assert space == reference.action_space == MultiCrowdNavEnv("R2H3", **kwargs).action_space("robot_0")
    np.testing.assert_array_equal(space.high, np.array([1.0, 0.4], dtype=np.float32))
    obs, ref_obs = batched.reset(), reference.reset()
    rng = np.random.default_rng(2)
    n_done = 0
    for step_index in range(30):
        actions = rng.uniform(-1.5, 1.5, (batched.num_envs, 2)).astype(np.float32)
        actions[:, 0] = np.abs(actions[:, 0])
        obs, rewards, dones, infos = batched.step(actions)
        ref_obs, ref_rewards, ref_dones, ref_infos = reference.step(actions)
        for key in obs:
            np.testing.assert_array_equal(obs[key], ref_obs[key], err_msg=f"{key} at step {step_index}")
        np.testing.assert_array_equal(rewards, ref_rewards)
        np.testing.assert_array_equal(dones, ref_dones)
        n_done += int(dones.sum())
        assert np.all(np.abs(obs["ego"][:, 6]) <= np.pi)
    assert n_done > 0
    batched.close()
    reference.close()


@pytest.mark.slow
def test_recurrent_ppo_learns_on_unicycle_robots_and_its_actions_go_straight_through() -> None:
    from sb3_contrib import RecurrentPPO

    import sb3_multisoc  # noqa: F401  (registers MultiSocPolicy)
    from sb3_multisoc.evaluation import evaluate
    from sb3_multisoc.evaluation.controllers import ModelController
    from sb3_multisoc.vec_env import make_vec_env

    kwargs = {"robot_area": 3.0, "robot_min_travel": 1.0, "max_steps": 12, "robot": UNICYCLE}
    venv = make_vec_env("R2H3", n_copies=2, seed=4, **kwargs)
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=16, batch_size=32, n_epochs=2, seed=4,
                         policy_kwargs={"architecture": "compact"})
    model.learn(5 * 16 * venv.num_envs)
    assert model.num_timesteps >= 320
    assert model.action_space == venv.action_space

    result = evaluate(lambda: ModelController(model), "R2H3", n_episodes=2, seed=0, **kwargs)
    assert len(result.outcomes) == 4
    # the model's action reaches the robot unchanged: the first step's heading change is the action's rotation
    env = MultiCrowdNavEnv("R2H3", mode="episode", **kwargs)
    obs, _ = env.reset(seed=1)
    controller = ModelController(model)
    controller.reset(env.possible_agents)
    actions = controller.act(obs)
    before = env.world.heading[:2].copy()
    env.step(actions)
    rotation = np.clip([actions[a][1] for a in env.possible_agents], -0.1, 0.1)
    np.testing.assert_allclose(wrap_angle(env.world.heading[:2] - before), rotation, atol=1e-6)


# --------------------------------------------------------------------------------------------- controllers
@pytest.mark.parametrize("name", ["goal", "orca", "orca-full", "sf"])
def test_classical_controllers_reach_their_goals_in_an_empty_scene(name: str) -> None:
    from sb3_multisoc.evaluation import evaluate
    from sb3_multisoc.evaluation.controllers import make_controller_factory

    result = evaluate(make_controller_factory(name), "R1H0", n_episodes=4, seed=0, robot=UNICYCLE)
    assert result.metrics["success_rate"] == 1.0
    assert result.config["robot"]["kinematics"] == "unicycle"


def test_controllers_turn_holonomic_velocities_into_unicycle_commands() -> None:
    from sb3_multisoc.evaluation import start_episode
    from sb3_multisoc.evaluation.controllers import GoalSeekingController

    env = MultiCrowdNavEnv("R1H0", robot={**UNICYCLE, "max_rotation": 0.2})
    obs, _ = env.reset(seed=0)
    world = env.world
    world.goal[0] = world.position[0] + 5.0 * np.array([math.cos(0.5), math.sin(0.5)])  # 0.5 rad to the left
    world.heading[0] = 0.0
    env.engine.sense()
    obs = {"robot_0": {k: v[0] for k, v in env.engine.observe()[0].items()}}
    controller = GoalSeekingController()
    start_episode(controller, env)
    command = controller.act(obs)["robot_0"]
    np.testing.assert_allclose(command, (facing(0.3), 0.2), rtol=1e-6)
    assert env.action_space("robot_0").contains(command)


@pytest.mark.slow
def test_cli_evaluates_a_classical_controller_on_unicycle_robots(tmp_path: Path) -> None:
    """``--env-kwargs robot.kinematics:unicycle`` reaches the evaluated env: the CLI's metrics are those of the
    same evaluation of unicycle robots in this process, not those of holonomic ones."""
    import json

    from sb3_multisoc.evaluation import evaluate
    from sb3_multisoc.evaluation.controllers import make_controller_factory

    out = subprocess.run(
        [sys.executable, "-m", "sb3_multisoc", "evaluate", "orca", "--robots", "2", "--humans", "3",
         "--episodes", "2", "--out-dir", str(tmp_path), "--format", "json", "--env-kwargs",
         "robot.kinematics:unicycle", "robot.max_rotation:0.5"],
        cwd=tmp_path, capture_output=True, text=True, check=True, timeout=600,
    )
    printed = json.loads(out.stdout)
    unicycle = evaluate(make_controller_factory("orca"), "R2H3", n_episodes=2, seed=1000,
                        robot={"kinematics": "unicycle", "max_rotation": 0.5})
    holonomic = evaluate(make_controller_factory("orca"), "R2H3", n_episodes=2, seed=1000)
    assert printed == pytest.approx(unicycle.metrics)
    assert printed != pytest.approx(holonomic.metrics)
    saved = json.loads((tmp_path / "eval_orca_R2H3_orca_seed1000.json").read_text())
    assert saved["config"]["robot"]["kinematics"] == "unicycle" and saved["config"]["robot"]["max_rotation"] == 0.5


# --------------------------------------------------------------------------------------------- models
def test_a_holonomic_model_drives_unicycle_robots_through_the_unicycle_command() -> None:
    """A shipped (holonomic) model on unicycle robots: each velocity it asks for becomes unicycle_command's
    command, with a warning; taken as they are, its velocities would be read as (speed, rotation) and fail."""
    from sb3_multisoc.evaluation import evaluate, start_episode
    from sb3_multisoc.evaluation.controllers import ModelController, make_controller_factory

    factory = make_controller_factory("multisoc_r1h20")
    robot = {**UNICYCLE, "max_rotation": 0.3}
    env = MultiCrowdNavEnv("R1H20", mode="episode", robot=robot)
    obs, _ = env.reset(seed=3)
    controller, raw = factory(), factory()
    with pytest.warns(UserWarning, match="trained on holonomic robots"):
        start_episode(controller, env)
    raw.reset(env.possible_agents)  # not configured: the model's own velocities
    velocity = raw.act(obs)["robot_0"]
    heading = obs["robot_0"]["ego"][ObservationLayout.EGO_HEADING]
    expected = unicycle_command(velocity[None].astype(np.float64), np.array([heading]), 0.3)[0].astype(np.float32)
    np.testing.assert_array_equal(controller.act(obs)["robot_0"], expected)
    batch = {key: value[None] for key, value in obs["robot_0"].items()}
    fresh = factory()
    with pytest.warns(UserWarning, match="trained on holonomic robots"):
        fresh.configure(env.config)
    np.testing.assert_allclose(fresh.act_batch(batch, np.array([0]), np.array([True]))[0], expected, atol=1e-6)

    class AsTheyAre(ModelController):
        def configure(self, config) -> None:  # the velocities go to the env as (speed, rotation)
            pass

    def as_they_are() -> ModelController:
        return AsTheyAre(factory().model, normalizer=factory().normalizer)

    with pytest.warns(UserWarning, match="trained on holonomic robots"):
        converted = evaluate(factory, "R1H20", n_episodes=20, seed=1000, robot=robot)
    unconverted = evaluate(as_they_are, "R1H20", n_episodes=20, seed=1000, robot=robot)
    assert converted.metrics["success_rate"] >= 0.5, converted.metrics
    assert unconverted.metrics["success_rate"] <= 0.1, unconverted.metrics


def test_a_unicycle_model_is_refused_on_holonomic_robots() -> None:
    from sb3_contrib import RecurrentPPO

    import sb3_multisoc  # noqa: F401  (registers MultiSocPolicy)
    from sb3_multisoc.evaluation.controllers import ModelController
    from sb3_multisoc.vec_env import make_vec_env

    model = RecurrentPPO("MultiSocPolicy", make_vec_env("R2H3", n_copies=1, robot=UNICYCLE), n_steps=8,
                         batch_size=8, policy_kwargs={"architecture": "compact"})
    controller = ModelController(model)
    controller.configure(make_config("R2H3", robot=UNICYCLE))  # its own robots: commands as they are
    assert controller.unicycle is None
    with pytest.raises(ValueError, match=r"unicycle commands.*robot\.kinematics='holonomic'.*kinematics:unicycle"):
        controller.configure(make_config("R2H3"))
