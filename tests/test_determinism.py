"""Seeding: same seed, same rollout; different seeds, different rollouts; reset(seed) restarts exactly."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from multicrowdnav import HUMAN_POLICIES, MultiCrowdNavEnv

STEPS = 100


def _actions(n_robots: int, steps: int, seed: int = 1234) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(steps, n_robots, 2))


def _rollout(env: MultiCrowdNavEnv, seed: int, actions: np.ndarray) -> list[Any]:
    """Everything the env returned, step by step, for fixed actions (by robot index)."""
    obs, infos = env.reset(seed=seed)
    record: list[Any] = [("reset", obs, infos)]
    for t in range(actions.shape[0]):
        if not env.agents:
            break
        act = {a: actions[t, env.possible_agents.index(a)] for a in env.agents}
        record.append(("step", *env.step(act)))
    return record


def _assert_same(a: Any, b: Any, path: str = "") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for k in a:
            _assert_same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, path
        np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert a == b or (a != a and b != b), f"{path}: {a!r} != {b!r}"


def _flat_obs(record: list[Any]) -> np.ndarray:
    parts = []
    for entry in record:
        for obs in entry[1].values():
            parts.extend(v.ravel() for v in obs.values())
    return np.concatenate(parts)


@pytest.mark.parametrize("policy", HUMAN_POLICIES)
@pytest.mark.parametrize("mode", ["episode", "respawn"])
def test_same_seed_same_rollout(policy, mode):
    kwargs = {"mode": mode, "human": {"policy": policy}}
    actions = _actions(3, STEPS)
    first = _rollout(MultiCrowdNavEnv("R3H10", **kwargs), 17, actions)
    second = _rollout(MultiCrowdNavEnv("R3H10", **kwargs), 17, actions)
    assert len(first) > 10
    _assert_same(first, second)


def test_respawn_rollout_is_long_and_includes_respawns():
    env = MultiCrowdNavEnv("R3H10", mode="respawn", max_steps=STEPS, robot_min_travel=1.0)
    record = _rollout(env, 17, _actions(3, STEPS))
    assert len(record) == STEPS + 1
    assert any(info.get("robot_episode_done") for entry in record[1:] for info in entry[5].values())
    # one more check of the replay with respawned robots in it
    again = _rollout(MultiCrowdNavEnv("R3H10", mode="respawn", max_steps=STEPS, robot_min_travel=1.0), 17,
                     _actions(3, STEPS))
    _assert_same(record, again)


@pytest.mark.parametrize("policy", HUMAN_POLICIES)
def test_different_seeds_differ(policy):
    actions = _actions(2, 20)
    a = _rollout(MultiCrowdNavEnv("R2H10", human={"policy": policy}), 1, actions)
    b = _rollout(MultiCrowdNavEnv("R2H10", human={"policy": policy}), 2, actions)
    # the starts already differ
    assert not np.array_equal(a[0][1]["robot_0"]["ego"], b[0][1]["robot_0"]["ego"])
    n = min(len(a), len(b))
    assert not np.array_equal(_flat_obs(a[:n])[:1000], _flat_obs(b[:n])[:1000])


@pytest.mark.parametrize("policy", HUMAN_POLICIES)
def test_reset_with_the_seed_reproduces_the_first_episode(policy):
    env = MultiCrowdNavEnv("R2H8", human={"policy": policy})
    actions = _actions(2, 40, seed=5)
    first = _rollout(env, 99, actions)
    # play on with other actions, then also an unseeded reset, to move every RNG along
    env.reset()
    for t in range(10):
        if not env.agents:
            break
        env.step({a: -actions[t, env.possible_agents.index(a)] for a in env.agents})
    replay = _rollout(env, 99, actions)
    _assert_same(first, replay)


def test_unseeded_resets_continue_the_stream():
    env = MultiCrowdNavEnv("R2H8")
    obs0, _ = env.reset(seed=3)
    obs1, _ = env.reset()
    assert not np.array_equal(obs0["robot_0"]["ego"], obs1["robot_0"]["ego"])
    # and the stream itself is reproducible
    other = MultiCrowdNavEnv("R2H8")
    other.reset(seed=3)
    obs1b, _ = other.reset()
    _assert_same(obs1, obs1b)


def test_envs_do_not_share_random_state():
    actions = _actions(2, 30)
    a = MultiCrowdNavEnv("R2H10", human={"policy": "orca+sf"})
    b = MultiCrowdNavEnv("R2H10", human={"policy": "orca+sf"})
    ref = _rollout(a, 8, actions)
    # interleave: stepping another env (and the global numpy RNG) must not change this one
    b.reset(seed=123)
    np.random.seed(0)  # noqa: NPY002 - the legacy global RNG must not matter
    np.random.rand(10)  # noqa: NPY002
    b_actions = {ag: np.zeros(2) for ag in b.agents}
    rec = [("reset", *a.reset(seed=8))]
    for t in range(actions.shape[0]):
        if not a.agents:
            break
        if b.agents:
            b.step({ag: b_actions[ag] for ag in b.agents})
        rec.append(("step", *a.step({ag: actions[t, a.possible_agents.index(ag)] for ag in a.agents})))
    _assert_same(ref, rec)


#: compared bit for bit (or against a committed fixture): rerun under other CPU kernels by .ci/run
pytestmark = pytest.mark.exact
