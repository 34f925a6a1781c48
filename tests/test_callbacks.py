"""sb3-multisoc's own callbacks with the real RecurrentPPO and PPO on the real vec env."""

from __future__ import annotations

from contextlib import nullcontext

import numpy as np
import pytest
import torch as th
from sb3_contrib import RecurrentPPO
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

import sb3_multisoc  # noqa: F401  (registers MultiSocPolicy)
from sb3_multisoc import TimeLimitBootstrapCallback, make_vec_env, terminal_values

#: a 5-step time limit: every rollout of 8 steps has a truncation of every sub-env
SHORT = {"max_steps": 5}


@pytest.mark.parametrize("policy", ["MultiSocPolicy", "MultiInputLstmPolicy"])
def test_terminal_values_equal_the_per_sub_env_bootstrap(policy: str) -> None:
    """The batched values are those of RecurrentPPO's one-sub-env-at-a-time loop (deterministic edges)."""
    venv = make_vec_env("R3H4", n_copies=2, seed=1, monitor=False, **SHORT)
    kwargs = {"architecture": "compact"} if policy == "MultiSocPolicy" else {}
    model = RecurrentPPO(policy, venv, n_steps=8, batch_size=48, seed=1, policy_kwargs=kwargs)
    venv.reset()
    shape = model._last_lstm_states.vf[0].shape  # (n_layers, num_envs, hidden)
    generator = th.Generator().manual_seed(0)
    vf = (th.randn(shape, generator=generator), th.randn(shape, generator=generator))
    for _ in range(5):
            _, _, dones, infos = venv.step(np.zeros((venv.num_envs, 2), dtype=np.float32))
    assert dones.all()
    index = [0, 2, 3, 5]
    observations = [infos[i]["terminal_observation"] for i in index]
    extractor = model.policy.features_extractor
    context = extractor.deterministic_edges() if hasattr(extractor, "deterministic_edges") else nullcontext()
    with context:
        batched = terminal_values(model.policy, observations, vf, index)
        expected = []
        for i in index:  # what sb3-contrib's collect_rollouts does for sub-env i
            terminal_obs = model.policy.obs_to_tensor(infos[i]["terminal_observation"])[0]
            with th.no_grad():
                state = (vf[0][:, i : i + 1, :].contiguous(), vf[1][:, i : i + 1, :].contiguous())
                starts = th.tensor([False], dtype=th.float32)
                expected.append(float(model.policy.predict_values(terminal_obs, state, starts)[0]))
    np.testing.assert_allclose(batched, expected, rtol=1e-5, atol=1e-6)
    assert len(set(np.round(expected, 6))) > 1  # the states and observations differ: a real comparison


class _RecordRewards(BaseCallback):
    """Raw rewards of every step, recorded before the bootstrap callback adds to them."""

    def __init__(self) -> None:
        super().__init__()
        self.raw: list[np.ndarray] = []

    def _on_step(self) -> bool:
        self.raw.append(self.locals["rewards"].copy())
        return True


@pytest.mark.parametrize("algo", ["RecurrentPPO", "PPO"])
def test_bootstrap_callback_adds_gamma_times_the_terminal_value(algo: str) -> None:
    venv = make_vec_env("R2H3", n_copies=2, seed=2, **SHORT)
    if algo == "RecurrentPPO":
        model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=32, n_epochs=1, seed=2, gamma=0.9,
                             policy_kwargs={"architecture": "compact"})
    else:
        model = PPO("MultiInputPolicy", venv, n_steps=8, batch_size=32, n_epochs=1, seed=2, gamma=0.9)
    model.train = lambda: None  # keep the rollout buffer of the one rollout
    calls: list[int] = []
    predict_values = model.policy.predict_values

    def counting_predict_values(obs, *args):
        calls.append(next(iter(obs.values())).shape[0])
        return predict_values(obs, *args)

    model.policy.predict_values = counting_predict_values
    record = _RecordRewards()
    truncated_infos: list[list[dict]] = []

    class Last(BaseCallback):
        def _on_step(self) -> bool:
            if any(info.get("TimeLimit.truncated") for info in self.locals["infos"]):
                truncated_infos.append(self.locals["infos"])
            return True

    model.learn(8 * venv.num_envs, callback=CallbackList([record, TimeLimitBootstrapCallback(), Last()]))
    # the time-limit step and the rollout's last value: one call each on all sub-envs, none on one
    assert calls == [venv.num_envs, venv.num_envs], calls
    buffered = model.rollout_buffer.rewards  # (n_steps, n_envs)
    truncated_step = SHORT["max_steps"] - 1
    (infos,) = truncated_infos
    expected = record.raw[truncated_step] + np.float32(0.9) * np.array([info["terminal_value"] for info in infos],
                                                                      dtype=np.float32)
    np.testing.assert_allclose(buffered[truncated_step], expected, rtol=1e-6, atol=1e-6)
    assert np.all(buffered[truncated_step] != record.raw[truncated_step])
    others = [t for t in range(8) if t != truncated_step]
    np.testing.assert_array_equal(buffered[others], np.stack([record.raw[t] for t in others]))


def test_bootstrap_callback_records_the_value_and_keeps_the_observation() -> None:
    venv = make_vec_env("R2H3", n_copies=1, seed=3, **SHORT)
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=3, gamma=0.5,
                         policy_kwargs={"architecture": "compact"})
    seen: list[dict] = []

    class Last(BaseCallback):
        def _on_step(self) -> bool:
            seen.extend(info for info in self.locals["infos"] if info.get("TimeLimit.truncated"))
            return True

    model.learn(8 * venv.num_envs, callback=CallbackList([TimeLimitBootstrapCallback(), Last()]))
    assert len(seen) == venv.num_envs
    for info in seen:
        assert "terminal_observation" not in info
        assert venv.observation_space.contains(info["bootstrapped_terminal_observation"])
        assert np.isfinite(info["terminal_value"])
