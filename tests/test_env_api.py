"""PettingZoo API conformance of MultiCrowdNav for several presets."""

from __future__ import annotations

import numpy as np
import pytest

import multicrowdnav

from .helpers import pettingzoo_tests

PRESETS = [
    ("R1H20", {}),
    ("R5H20", {}),
    ("R3H0", {}),
    ("R2H10", {"human": {"policy": "orca+sf"}}),
    ("R2H10", {"human": {"policy": "orca+fov"}}),
    ("R2H10", {"human": {"policy": "sf", "see_robots": True}}),
    ("R3H8", {"mode": "respawn", "max_steps": 40}),
    ("R2H6", {"robot": {"fov_deg": 90.0}, "max_observed": 3}),
]


test_parallel_api, test_parallel_seed = pettingzoo_tests(PRESETS)


def test_observation_space_independent_of_counts() -> None:
    small = multicrowdnav.parallel_env("R1H5")
    large = multicrowdnav.parallel_env("R10H50")
    assert small.observation_space("robot_0") == large.observation_space("robot_9")


@pytest.mark.parametrize(("n_robots", "n_humans"), [(50, 100), (1, 0), (30, 0)])
def test_large_and_edge_counts_step(n_robots: int, n_humans: int) -> None:
    env = multicrowdnav.parallel_env(f"R{n_robots}H{n_humans}", max_steps=10)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    while env.agents:
        actions = {a: rng.uniform(-1, 1, size=2).astype(np.float32) for a in env.agents}
        obs, rewards, _, _, _ = env.step(actions)
        for agent, o in obs.items():
            assert env.observation_space(agent).contains(o)
            assert np.isfinite(rewards[agent])


def test_bad_actions_raise_clear_errors() -> None:
    env = multicrowdnav.parallel_env("R2H3")
    env.reset(seed=0)
    good = {"robot_0": np.zeros(2), "robot_1": np.zeros(2)}
    with pytest.raises(ValueError, match="robot_0.*shape"):
        env.step({**good, "robot_0": np.zeros(3)})
    with pytest.raises(ValueError, match="finite"):
        env.step({**good, "robot_1": np.array([np.nan, 0.0])})
    with pytest.raises(ValueError, match="finite"):
        env.step({**good, "robot_1": np.array([np.inf, 0.0])})
    with pytest.raises(KeyError, match="missing"):
        env.step({"robot_0": np.zeros(2)})
    with pytest.raises(KeyError, match="robot_7"):
        env.step({**good, "robot_7": np.zeros(2)})
    with pytest.raises(TypeError):
        env.step([np.zeros(2), np.zeros(2)])
    # a rejected step leaves the env usable
    env.step(good)


def test_bad_reset_seeds_raise_clear_errors() -> None:
    env = multicrowdnav.MultiCrowdNavEnv("R1H2")
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match=rf"seed={bad!r} is not allowed; allowed: integers >= 0 \(or None\)"):
            env.reset(seed=bad)
    # numpy integers are seeds, the same as the Python int
    first, _ = env.reset(seed=np.int64(4))
    again, _ = env.reset(seed=4)
    np.testing.assert_array_equal(first["robot_0"]["ego"], again["robot_0"]["ego"])


def test_actions_are_clipped_to_v_pref() -> None:
    env = multicrowdnav.parallel_env("R1H0", robot={"v_pref": 0.7})
    env.reset(seed=0)
    env.step({"robot_0": np.array([100.0, 0.0])})
    assert np.linalg.norm(env.world.velocity[0]) == pytest.approx(0.7)


def test_render_requires_mode_and_bad_mode_rejected() -> None:
    with pytest.raises(ValueError, match="render_mode"):
        multicrowdnav.parallel_env("R1H1", render_mode="human_window")
    env = multicrowdnav.parallel_env("R1H1")
    env.reset(seed=0)
    assert env.render() is None


@pytest.mark.parametrize("mode", ["episode", "respawn"])
def test_observation_batch_holds_the_returned_observations(mode: str) -> None:
    env = multicrowdnav.parallel_env("R3H4", mode=mode, max_steps=40, robot_area=3.0, robot_min_travel=1.0)
    with pytest.raises(RuntimeError, match="reset"):
        _ = env.observation_batch
    observations, _ = env.reset(seed=3)
    for _ in range(60):
        names, batch = env.observation_batch
        assert names == list(observations)
        for row, name in enumerate(names):
            for key, value in observations[name].items():
                np.testing.assert_array_equal(batch[key][row], value)
        if not env.agents:
            break
        to_goal = {a: observations[a]["ego"][4:6] for a in env.agents}
        observations, *_ = env.step({a: np.clip(v, -1, 1) for a, v in to_goal.items()})
    assert mode == "respawn" or not env.agents, "the episode did not end: rows of finished robots are untested"
