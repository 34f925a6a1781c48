"""Classical robot controllers (ORCA, social force): protocol, CLI, behaviour and observation-only inputs."""

from __future__ import annotations

import pickle
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from multicrowdnav import MultiCrowdNavEnv
from sb3_multisoc.baselines.classical import ORCARobotController, SocialForceRobotController, observed_scene
from sb3_multisoc.evaluation import evaluate, run_episode
from sb3_multisoc.evaluation.controllers import BUILTIN_CONTROLLERS, GoalSeekingController, make_controller_factory

from .helpers import freeze

CLASSICAL = (ORCARobotController, SocialForceRobotController)


def _settle(env: MultiCrowdNavEnv) -> dict[str, dict[str, np.ndarray]]:
    """One step with the robots standing still, so that the observations show the edited world."""
    observations, *_ = env.step({agent: np.zeros(2) for agent in env.agents})
    return observations


@pytest.mark.parametrize("name", ["goal", "orca", "orca-full", "sf"])
def test_builtin_controllers_run_through_evaluate(name: str) -> None:
    factory = make_controller_factory(name)
    assert factory is BUILTIN_CONTROLLERS[name]
    result = evaluate(factory, "R2H5", n_episodes=3, seed=0)
    m = result.metrics
    assert len(result.outcomes) == 6
    # the same episodes as a fresh controller run through run_episode by hand, episode k with seed k
    env = MultiCrowdNavEnv("R2H5", mode="episode")
    controller = factory()
    by_hand = [o for k in range(3) for o in run_episode(controller, env, seed=k, episode=k)]
    assert result.outcomes == by_hand
    status = [o.status for o in result.outcomes]
    assert m["success_rate"] == status.count("reached_goal") / 6 >= 0.5
    assert m["collision_rate"] == status.count("collided") / 6
    assert m["timeout_rate"] == status.count("timed_out") / 6


@pytest.mark.parametrize("name", ["orca", "sf"])
def test_cli_evaluate_classical(name: str, tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "sb3_multisoc", "evaluate", name, "--robots", "2", "--humans", "4",
         "--episodes", "2", "--no-save"],
        cwd=tmp_path, capture_output=True, text=True, check=True, timeout=600,
    )
    assert out.stdout.startswith(f"{name} on R2H4 (orca), 2 episodes")
    assert "| Success |" in out.stdout
    assert not list(tmp_path.iterdir()), "--no-save wrote files"


@pytest.mark.parametrize("controller", CLASSICAL)
def test_reaches_goal_in_empty_scene(controller: Callable[[], Any]) -> None:
    result = evaluate(controller, "R1H0", n_episodes=8, seed=0)
    assert result.metrics["success_rate"] == 1.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_orca_avoids_a_static_human_on_the_straight_line(seed: int) -> None:
    def run(controller: Any) -> tuple[str, float]:
        env = MultiCrowdNavEnv("R1H1")
        env.reset(seed=seed)
        world = env.world
        middle = 0.5 * (world.position[0] + world.goal[0])
        freeze(env, 1, middle)
        observations = _settle(env)
        controller.reset(env.possible_agents)
        closest = np.inf
        while env.agents:
            observations, _, _, _, infos = env.step(controller.act({a: observations[a] for a in env.agents}))
            closest = min(closest, infos["robot_0"]["min_human_distance"])
            np.testing.assert_array_equal(world.position[1], middle)  # the human did not move
        return infos["robot_0"]["status"], closest

    status, closest = run(ORCARobotController())
    assert status == "reached_goal"
    assert closest > 0.0
    status, closest = run(GoalSeekingController())
    assert status == "collided"
    assert closest < 0.0


def _observation_with_unseen_human(offset: tuple[float, float]) -> dict[str, np.ndarray]:
    """R1H2 with a 60 deg robot FoV: human 1 ahead (seen), human 2 at ``offset`` (along, across the heading)."""
    env = MultiCrowdNavEnv("R1H2", robot={"fov_deg": 60.0})
    env.reset(seed=3)
    world = env.world
    ahead = np.array([np.cos(world.heading[0]), np.sin(world.heading[0])])
    left = np.array([-ahead[1], ahead[0]])
    robot = world.position[0].copy()
    freeze(env, 1, robot + 1.5 * ahead + 0.2 * left)
    freeze(env, 2, robot + offset[0] * ahead + offset[1] * left)
    return _settle(env)["robot_0"]


@pytest.mark.parametrize("controller", CLASSICAL)
def test_unseen_entities_do_not_change_the_action(controller: Callable[[], Any]) -> None:
    planner = controller()
    behind = [_observation_with_unseen_human(offset) for offset in ((-2.0, 0.0), (-3.0, 1.0), (-1.5, -0.8))]
    for obs in behind:
        assert obs["node_mask"].sum() == 2  # the robot and the human ahead
    actions = [planner.act({"robot_0": obs})["robot_0"] for obs in behind]
    for action in actions[1:]:
        np.testing.assert_array_equal(action, actions[0])
    assert np.linalg.norm(actions[0]) > 0.0
    # once the second human is in view, it matters
    in_view = _observation_with_unseen_human((1.0, -0.3))
    assert in_view["node_mask"].sum() == 3
    assert not np.allclose(planner.act({"robot_0": in_view})["robot_0"], actions[0])
    # and whatever the padding rows hold is ignored
    garbage = {key: value.copy() for key, value in behind[0].items()}
    garbage["nodes"][2:] = 0.7
    np.testing.assert_array_equal(planner.act({"robot_0": garbage})["robot_0"], actions[0])


def test_observed_scene_reconstruction() -> None:
    env = MultiCrowdNavEnv("R2H3", max_observed=3, n_predictions=2)
    observations, _ = env.reset(seed=5)
    for _ in range(3):
        observations, *_ = env.step({a: np.array([0.3, -0.2]) for a in env.agents})
    world = env.world
    obs = observations["robot_0"]
    scene = observed_scene(obs, time_step=env.config.time_step)
    assert scene.n == int(obs["node_mask"].sum())
    np.testing.assert_allclose(scene.position[0], 0.0)
    np.testing.assert_allclose(scene.velocity[0], world.velocity[0], atol=1e-6)
    np.testing.assert_allclose(scene.goal, world.goal[0] - world.position[0], atol=1e-5)
    assert scene.radius == pytest.approx(world.radius[0]) and scene.v_pref == pytest.approx(world.v_pref[0])
    # every other row is one entity, with its displacement over the last step as the velocity estimate
    for row in range(1, scene.n):
        k = int(np.argmin(np.linalg.norm(world.position - world.position[0] - scene.position[row], axis=1)))
        np.testing.assert_allclose(scene.position[row], world.position[k] - world.position[0], atol=1e-5)
        np.testing.assert_allclose(scene.velocity[row], world.estimated_velocity[k], atol=1e-4)
        assert scene.is_human[row] == (k >= world.n_robots)


def test_orca_collides_less_than_straight_to_goal() -> None:
    orca = evaluate(ORCARobotController, "R3H10", n_episodes=20, seed=1000).metrics
    goal = evaluate(GoalSeekingController, "R3H10", n_episodes=20, seed=1000).metrics
    assert orca["collision_rate"] < 0.5 * goal["collision_rate"]
    assert orca["success_rate"] > goal["success_rate"]


def test_picklable_and_parallel_evaluation_is_identical() -> None:
    planner = pickle.loads(pickle.dumps(ORCARobotController(time_horizon=3.0, safety_space=0.2)))
    assert (planner.time_horizon, planner.safety_space) == (3.0, 0.2)
    serial = evaluate(ORCARobotController, "R2H3", n_episodes=2, n_workers=1)
    parallel = evaluate(ORCARobotController, "R2H3", n_episodes=2, n_workers=2)
    assert parallel.outcomes == serial.outcomes
    assert parallel.metrics == serial.metrics


@pytest.mark.parametrize("controller", CLASSICAL)
def test_without_predictions_or_slots(controller: Callable[[], Any]) -> None:
    for overrides in ({"n_predictions": 0}, {"max_observed": 0}):
        result = evaluate(controller, "R2H3", n_episodes=1, seed=0, **overrides)
        assert len(result.outcomes) == 2


@pytest.mark.parametrize(
    ("controller", "kwargs", "message"),
    [
        (ORCARobotController, {"time_step": 0.0}, "time_step"),
        (ORCARobotController, {"other_radius": -0.1}, "other_radius"),
        (ORCARobotController, {"max_neighbors": 2.5}, "max_neighbors"),
        (ORCARobotController, {"time_horizon": -1.0}, "time_horizon"),
        (ORCARobotController, {"responsibility": 0.0}, "responsibility"),
        (ORCARobotController, {"responsibility": 1.5}, "responsibility"),
        (SocialForceRobotController, {"b": 0.0}, "b="),
        (SocialForceRobotController, {"ki": float("nan")}, "ki"),
    ],
)
def test_bad_parameters(controller: Callable[..., Any], kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        controller(**kwargs)


def test_builtin_controllers_take_the_envs_time_step() -> None:
    """The predictions of an observation are one env step apart: a controller reads them with the env's dt."""
    from multicrowdnav import MultiCrowdNavEnv
    from sb3_multisoc.evaluation import run_episode, start_episode
    from sb3_multisoc.evaluation.controllers import BUILTIN_CONTROLLERS

    env = MultiCrowdNavEnv("R2H3", time_step=0.1, max_steps=20)
    for name, make in BUILTIN_CONTROLLERS.items():
        controller = make()
        env.reset(seed=0)
        start_episode(controller, env)
        assert controller.time_step == 0.1, name
        assert len(run_episode(controller, env, seed=0)) == 2
