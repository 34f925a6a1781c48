"""The clairvoyant reference planner ``oracle``: the env's future-revealing hook, constructed episodes where it must
wait or dodge, agreement with a brute-force search, determinism, refusal, and a run through ``evaluate``."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from multicrowdnav import MultiCrowdNavEnv
from sb3_multisoc.baselines.oracle import OracleController, move_set, plan_robot, rollout
from sb3_multisoc.evaluation.controllers import BUILTIN_CONTROLLERS, GoalSeekingController, make_controller_factory
from sb3_multisoc.evaluation.protocol import evaluate, run_episode, start_episode, supports_batch


@pytest.mark.parametrize("scenario", ["circle_crossing", "doorway"])
def test_human_future_is_the_episode_bit_for_bit(scenario: str) -> None:
    # the copy's robots stand still, the real ones drive straight to their goals: the humans move the same
    env = MultiCrowdNavEnv("R3H10", mode="episode", scenario=scenario)
    for seed in (1000, 1003):
        obs, _ = env.reset(seed=seed)
        controller = GoalSeekingController()
        start_episode(controller, env)
        before = env.world.position.copy()
        position, prev_position = env.human_future(40)
        assert np.array_equal(env.world.position, before)  # the env itself is left alone
        assert position.shape == prev_position.shape == (41, 10, 2)
        humans = env.world.humans
        for k in range(41):
            assert np.array_equal(position[k], env.world.position[humans]), (seed, k)
            assert np.array_equal(prev_position[k], env.world.prev_position[humans]), (seed, k)
            if not env.agents:
                break
            obs, *_ = env.step(controller.act({a: obs[a] for a in env.agents}))


def test_refused_when_humans_see_robots() -> None:
    env = MultiCrowdNavEnv("R1H5", mode="episode", human={"see_robots": True})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="see_robots"):
        env.human_future(3)
    with pytest.raises(ValueError, match="see_robots"):
        start_episode(OracleController(), env)
    with pytest.raises(ValueError, match="see_robots"):
        evaluate(make_controller_factory("oracle"), "R1H5", n_episodes=1, human={"see_robots": True})


def test_refused_without_the_env_and_on_unicycle_robots() -> None:
    env = MultiCrowdNavEnv("R1H5", mode="episode")
    obs, _ = env.reset(seed=0)
    oracle = OracleController()
    oracle.configure(env.config)
    oracle.reset(env.possible_agents)
    with pytest.raises(RuntimeError, match="attach"):
        oracle.act(obs)
    unicycle = MultiCrowdNavEnv("R1H5", mode="episode", robot={"kinematics": "unicycle"})
    unicycle.reset(seed=0)
    with pytest.raises(ValueError, match="kinematics"):
        start_episode(OracleController(), unicycle)
    with pytest.raises(ValueError, match="directions"):
        OracleController(directions=2)


def _constructed_episode(controller, env: MultiCrowdNavEnv, robot, human) -> dict:
    """Run one episode of ``env`` from a hand-placed robot ``(start, goal)`` and human ``(start, goal, v_pref)``."""
    obs, _ = env.reset(seed=0)
    world = env.world
    world.position[0], world.goal[0] = robot
    world.prev_position[0] = world.position[0]
    world.face_goals(slice(0, 1))
    h = world.n_robots
    world.position[h], world.goal[h], world.v_pref[h] = human
    world.prev_position[h] = world.position[h]
    world.velocity[:] = 0.0
    env.engine.sense()
    obs = env._split(env.engine.observe()[0], [0])
    start_episode(controller, env)
    gaps, path = [], [world.position[0].copy()]
    info: dict = {}
    while env.agents:
        obs, _, _, _, infos = env.step(controller.act({a: obs[a] for a in env.agents}))
        info = infos["robot_0"]
        path.append(world.position[0].copy())
        gaps.append(np.linalg.norm(world.position[0] - world.position[h]) - world.radius[0] - world.radius[h])
    return {"status": info["status"], "collision": info["collision"], "gaps": np.array(gaps), "path": np.array(path)}


def test_head_on_in_a_corridor_the_oracle_dodges() -> None:
    env = MultiCrowdNavEnv("R1H1", mode="episode", scenario="corridor")
    robot = ((-4.0, 0.0), (4.0, 0.0))
    human = ((4.0, 0.0), (-7.5, 0.0), 1.0)  # straight at the robot, ignoring it
    blind = _constructed_episode(GoalSeekingController(), env, robot, human)
    assert blind["status"] == "collided" and blind["collision"] == "human"
    run = _constructed_episode(OracleController(), env, robot, human)
    assert run["status"] == "reached_goal"
    assert run["gaps"].min() >= 0.0
    assert np.abs(run["path"][:, 1]).max() > 0.5  # it stepped aside


def test_a_door_blocked_for_a_few_seconds_the_oracle_waits() -> None:
    env = MultiCrowdNavEnv("R1H1", mode="episode", scenario="doorway")
    robot = ((-1.5, 0.0), (2.5, 0.0))
    # a slow human coming through the 1.2 m door towards the robot: the door is taken for about 8 s
    human = ((1.2, 0.0), (-5.0, 0.0), 0.3)
    blind = _constructed_episode(GoalSeekingController(), env, robot, human)
    assert blind["status"] == "collided"
    run = _constructed_episode(OracleController(), env, robot, human)
    assert run["status"] == "reached_goal"
    assert run["gaps"].min() >= 0.0
    straight = 4.0 / env.config.robot.v_pref
    assert len(run["gaps"]) * env.config.time_step > straight + 2.0  # it let the human through first


def _brute_force(start, goal, radius, moves, dt, movers, mover_radius, depth):
    """Every sequence of ``depth`` moves, level by level: the earliest step at which a collision-free sequence (end
    of step and along it, as the oracle checks) reaches the goal, or None."""
    positions = np.asarray(start, dtype=np.float64)[None]
    for t in range(depth):
        previous = np.repeat(positions, len(moves), axis=0)
        positions = (positions[:, None, :] + moves[None] * dt).reshape(-1, 2)
        ok = np.ones(len(positions), dtype=bool)
        for k in range(movers.shape[1]):
            a = movers[t, k] - previous
            b = movers[t + 1, k] - positions
            d = b - a
            s = np.clip(-np.einsum("ij,ij->i", a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
            closest = np.linalg.norm(a + s[:, None] * d, axis=1)
            ok &= (np.linalg.norm(b, axis=1) - mover_radius[k] - radius >= 0.0) & (closest >= mover_radius[k] + radius)
        positions = positions[ok]
        reached = np.linalg.norm(positions - goal, axis=1) < radius
        if reached.any():
            return t + 1
    return None


@pytest.mark.parametrize("crossing", [(1.0, -0.6, 0.3), (0.75, -0.6, 0.3), (1.0, 0.9, -0.25), (0.75, -0.9, 0.3),
                                      (0.75, 0.9, 0.3)])
def test_agrees_with_a_brute_force_search_on_a_tiny_grid(crossing: tuple[float, float, float]) -> None:
    # 4 headings and standing still at 1 m/s, 0.25 s steps: a lattice of 0.25 m, exact in floating point; a human
    # crossing the straight line at x0 from y0, vy per step; 9 steps at most (5^9 sequences for the brute force)
    moves = move_set(1.0, directions=4, speeds=(1.0,))
    start, goal, radius, dt, n_steps = np.array([0.0, 0.0]), np.array([1.75, 0.0]), 0.3, 0.25, 9
    x0, y0, vy = crossing
    t = np.arange(n_steps + 1, dtype=float)[:, None]
    movers = np.concatenate([np.full_like(t, x0), y0 + vy * t], axis=1)[:, None]
    radii = np.array([0.3])
    expected = _brute_force(start, goal, radius, moves, dt, movers, radii, n_steps)
    for cell in (0.1, 0.01):
        plan, reached, _ = plan_robot(start, goal, radius, moves, dt, movers, radii, 1, cell=cell)
        assert reached == (expected is not None), cell
        if reached:
            assert len(plan) == expected, cell
            path = rollout(start, moves, plan, dt)
            for k in range(1, len(path)):
                assert np.all(np.linalg.norm(movers[k] - path[k], axis=1) - radii - radius >= 0.0)


def test_no_path_the_plan_that_lasts_longest() -> None:
    moves = move_set(1.0, directions=4, speeds=(1.0,))
    # a human parked on the goal: never reachable, the robot survives to the horizon without touching it
    movers = np.tile(np.array([[1.0, 0.0]]), (9, 1, 1))
    plan, reached, _ = plan_robot(np.zeros(2), np.array([1.0, 0.0]), 0.3, moves, 0.25, movers, np.array([0.3]), 1)
    assert not reached and len(plan) == 8


def test_deterministic_and_on_the_per_episode_path() -> None:
    oracle = BUILTIN_CONTROLLERS["oracle"]()
    assert isinstance(oracle, OracleController) and not supports_batch(oracle)
    env = MultiCrowdNavEnv("R2H5", mode="episode")
    first = [run_episode(oracle, env, 1000 + k, k) for k in range(3)]
    again = [run_episode(OracleController(), MultiCrowdNavEnv("R2H5", mode="episode"), 1000 + k, k) for k in range(3)]
    assert first == again
    assert oracle.replans == 0
    assert all(o.status == "reached_goal" for o in itertools.chain(*first))


def test_evaluate_from_the_command_line(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "sb3_multisoc", "evaluate", "oracle", "--robots", "1", "--humans", "5",
                          "--episodes", "3", "--no-save", "--format", "json"], cwd=tmp_path, capture_output=True,
                         text=True, check=True, timeout=600)
    metrics = json.loads(out.stdout.strip().splitlines()[-1])
    assert metrics["success_rate"] == 1.0 and metrics["collision_rate"] == 0.0
