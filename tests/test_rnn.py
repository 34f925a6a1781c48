"""gru_sequence: where it applies and the policy's use of it (its equivalence with nn.GRU:
``tests/test_fast_paths.py``)."""

from __future__ import annotations

import pytest
import torch as th
from torch import nn

from sb3_multisoc import rnn as rnn_module
from sb3_multisoc.policies.rnn import gru_sequence, gru_sequence_applies


def test_unsupported_grus_are_rejected() -> None:
    x, h0 = th.randn(3, 2, 4), th.zeros(1, 2, 5)
    for gru in (nn.GRU(4, 5, num_layers=2), nn.GRU(4, 5, bias=False), nn.GRU(4, 5, batch_first=True)):
        with pytest.raises(ValueError, match="one-layer"):
            gru_sequence(gru, x, h0)


def test_applies_only_where_the_kernels_do(monkeypatch: pytest.MonkeyPatch) -> None:
    assert gru_sequence_applies(th.zeros(2, 2, 2))
    assert not gru_sequence_applies(th.zeros(2, 2, 2, dtype=th.float16))
    monkeypatch.setenv("SB3_MULTISOC_KERNELS", "0")
    assert not gru_sequence_applies(th.zeros(2, 2, 2))


def test_policy_updates_use_it_and_rollouts_do_not(monkeypatch: pytest.MonkeyPatch) -> None:
    from sb3_contrib import RecurrentPPO

    import sb3_multisoc  # noqa: F401
    from sb3_multisoc.vec_env import make_vec_env

    calls: list[tuple[int, bool]] = []
    original = rnn_module.gru_sequence

    def spy(gru, x, h0):
        calls.append((x.shape[0], th.is_grad_enabled()))
        return original(gru, x, h0)

    monkeypatch.setattr("sb3_multisoc.policies.multisoc.gru_sequence", spy)
    env = make_vec_env("R2H0", n_copies=1, seed=0)
    model = RecurrentPPO("MultiSocPolicy", env, n_steps=16, batch_size=32, n_epochs=1, seed=0,
                         policy_kwargs={"architecture": "compact"})
    model.learn(32)
    assert calls and all(n_steps > 1 and grad for n_steps, grad in calls)
