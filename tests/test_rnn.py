"""gru_sequence: nn.GRU's values and gradients as one autograd node, and the policy's use of it."""

from __future__ import annotations

import pytest
import torch as th
from torch import nn

from sb3_multisoc import rnn as rnn_module
from sb3_multisoc.policies.rnn import gru_sequence, gru_sequence_applies


@pytest.mark.parametrize("dtype,tol", [(th.float64, 1e-12), (th.float32, 2e-5)])
@pytest.mark.parametrize("n_steps,batch", [(1, 3), (7, 5), (50, 2)])
def test_values_and_gradients_equal_nn_gru(dtype: th.dtype, tol: float, n_steps: int, batch: int) -> None:
    th.manual_seed(0)
    gru = nn.GRU(6, 4).to(dtype)
    x = th.randn(n_steps, batch, 6, dtype=dtype, requires_grad=True)
    h0 = th.randn(1, batch, 4, dtype=dtype, requires_grad=True)
    weight_out, weight_last = th.randn(n_steps, batch, 4, dtype=dtype), th.randn(1, batch, 4, dtype=dtype)
    results = []
    for fn in (gru, lambda a, b: gru_sequence(gru, a, b)):
        out, last = fn(x, h0)
        loss = (out * weight_out).sum() + (last * weight_last).sum()
        results.append((out, last, th.autograd.grad(loss, [x, h0, *gru.parameters()])))
    (out, last, grads), (out_ref, last_ref, grads_ref) = results[1], results[0]
    th.testing.assert_close(out, out_ref, rtol=tol, atol=tol)
    th.testing.assert_close(last, last_ref, rtol=tol, atol=tol)
    for name, got, expected in zip(["x", "h0", *(n for n, _ in gru.named_parameters())], grads, grads_ref,
                                   strict=True):
        th.testing.assert_close(got, expected, rtol=tol, atol=tol, msg=name)


def test_gradcheck_and_unused_outputs() -> None:
    th.manual_seed(1)
    gru = nn.GRU(3, 2).double()
    x = th.randn(4, 2, 3, dtype=th.float64, requires_grad=True)
    h0 = th.randn(1, 2, 2, dtype=th.float64, requires_grad=True)
    assert th.autograd.gradcheck(lambda a, b, *p: gru_sequence(gru, a, b), (x, h0, *gru.parameters()))
    # only the outputs or only the final state enter the loss
    out, _ = gru_sequence(gru, x, h0)
    assert th.autograd.grad(out.sum(), x)[0].abs().sum() > 0
    _, last = gru_sequence(gru, x, h0)
    ref = th.autograd.grad(gru(x, h0)[1].sum(), x)[0]
    th.testing.assert_close(th.autograd.grad(last.sum(), x)[0], ref)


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
