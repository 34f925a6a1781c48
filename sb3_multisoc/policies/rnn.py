"""A one-layer GRU over whole sequences with a hand-written backward (backpropagation through time).

``nn.GRU`` on the CPU records every time step's gate operations in the autograd graph: a PPO minibatch of
50-step sequences becomes hundreds of small autograd nodes, and its backward costs about twice its forward.
:func:`gru_sequence` computes the same function with the same parameters as one autograd node. The forward
projects the inputs of all steps in one matrix product, then runs one ``addmm`` and four in-place
elementwise operations per step, keeping the gates. The backward walks the steps in reverse. Each step is
one numba loop over the saved gates (no transcendental functions left to compute) and one ``addmm``. The
weight gradients are then one matrix product each over all steps. Values and gradients equal ``nn.GRU``'s
to float rounding (tested). The PPO update uses it (:meth:`RecurrentGraphPolicy._run_rnn
<sb3_multisoc.policies.RecurrentGraphPolicy._run_rnn>`); rollouts, one step at a time without gradients,
keep ``nn.GRU``.

Gates, as PyTorch defines them (order ``r, z, n`` in ``weight_ih_l0`` / ``weight_hh_l0``)::

    r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
    z = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
    h' = (1 - z) * n + z * h
"""

from __future__ import annotations

from typing import Any

import numba
import torch as th
from torch import nn

from .kernels import kernels_enabled

__all__ = ["gru_sequence", "gru_sequence_applies"]


# no fastmath: a cached fastmath build can round differently from the one its compiling process ran (see
# kernels.py), and here it gained nothing (7.1-7.5 ms either way for T=50, B=32, hidden 64, forward + backward)
@numba.njit(cache=True)
def _backward_step(t, grad_h, grad_outputs, h0, gates_h, reset_update, candidates, outputs, grad_gates_x,
                   grad_gates_h, carried):  # pragma: no cover - compiled
    """Gate gradients of step ``t`` from ``grad_h`` (dL/dh_t from later steps) plus ``grad_outputs[t]``.

    Writes ``grad_gates_x[t]``, ``grad_gates_h[t]`` and ``carried = dL/dh_t * z`` (the direct path to
    ``h_{t-1}``; the caller adds ``grad_gates_h[t] @ W_hh``).
    """
    batch, hidden = outputs.shape[1], outputs.shape[2]
    one = outputs.dtype.type(1.0)
    for b in range(batch):
        for j in range(hidden):
            g = grad_h[b, j] + grad_outputs[t, b, j]
            r = reset_update[t, b, j]
            z = reset_update[t, b, hidden + j]
            n = candidates[t, b, j]
            h_prev = h0[b, j] if t == 0 else outputs[t - 1, b, j]
            grad_n = g * (one - z) * (one - n * n)  # through tanh, at the pre-activation
            grad_z = g * (h_prev - n) * z * (one - z)
            grad_r = grad_n * gates_h[t, b, 2 * hidden + j] * r * (one - r)
            grad_gates_x[t, b, j] = grad_r
            grad_gates_x[t, b, hidden + j] = grad_z
            grad_gates_x[t, b, 2 * hidden + j] = grad_n
            grad_gates_h[t, b, j] = grad_r
            grad_gates_h[t, b, hidden + j] = grad_z
            grad_gates_h[t, b, 2 * hidden + j] = grad_n * r
            carried[b, j] = g * z


class _GRUSequence(th.autograd.Function):
    @staticmethod
    def forward(ctx: Any, x: th.Tensor, h0: th.Tensor, weight_ih: th.Tensor, weight_hh: th.Tensor,
                bias_ih: th.Tensor, bias_hh: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        n_steps, batch, _ = x.shape
        hidden = weight_hh.shape[1]
        h0 = h0.contiguous()
        # (T, B, 3H) input projections of every step at once
        gates_x = th.addmm(bias_ih, x.reshape(n_steps * batch, -1), weight_ih.t()).view(n_steps, batch, 3 * hidden)
        gates_h = x.new_empty((n_steps, batch, 3 * hidden))  # W_h h_{t-1} + b_h of every step
        reset_update = x.new_empty((n_steps, batch, 2 * hidden))  # r and z of every step
        candidates = x.new_empty((n_steps, batch, hidden))  # n
        outputs = x.new_empty((n_steps, batch, hidden))
        weight_hh_t = weight_hh.t()
        # per-step views made in one call each (indexing inside the loop costs more than the step's arithmetic)
        steps = zip(gates_x[..., : 2 * hidden].unbind(0), gates_x[..., 2 * hidden :].unbind(0), gates_h.unbind(0),
                    gates_h[..., : 2 * hidden].unbind(0), gates_h[..., 2 * hidden :].unbind(0),
                    reset_update[..., :hidden].unbind(0), reset_update[..., hidden:].unbind(0),
                    reset_update.unbind(0), candidates.unbind(0), outputs.unbind(0), strict=True)
        h = h0
        for gx_rz, gx_n, gh, gh_rz, gh_n, r, z, rz, n, out in steps:
            th.addmm(bias_hh, h, weight_hh_t, out=gh)
            th.add(gx_rz, gh_rz, out=rz).sigmoid_()
            th.addcmul(gx_n, r, gh_n, out=n).tanh_()
            h = th.lerp(n, h, z, out=out)  # n + z (h - n)
        ctx.save_for_backward(x, h0, weight_ih, weight_hh, gates_h, reset_update, candidates, outputs)
        return outputs, outputs[-1].clone()

    @staticmethod
    def backward(ctx: Any, grad_outputs: th.Tensor, grad_last: th.Tensor) -> tuple[th.Tensor | None, ...]:
        x, h0, weight_ih, weight_hh, gates_h, reset_update, candidates, outputs = ctx.saved_tensors
        n_steps, batch, _ = x.shape
        hidden = weight_hh.shape[1]
        grad_outputs = grad_outputs.contiguous()
        grad_gates_x = x.new_empty((n_steps, batch, 3 * hidden))
        grad_gates_h = x.new_empty((n_steps, batch, 3 * hidden))
        grad_h = grad_last.contiguous().clone()
        carried = th.empty_like(grad_h)
        arrays = [a.numpy() for a in (grad_outputs, h0, gates_h, reset_update, candidates, outputs, grad_gates_x,
                                      grad_gates_h, carried)]
        grad_h_array = grad_h.numpy()
        for t, step_grad_gates_h in zip(range(n_steps - 1, -1, -1), reversed(grad_gates_h.unbind(0)), strict=True):
            _backward_step(t, grad_h_array, *arrays)
            th.addmm(carried, step_grad_gates_h, weight_hh, out=grad_h)  # dL/dh_{t-1}
        flat_gx = grad_gates_x.view(n_steps * batch, -1)
        flat_gh = grad_gates_h.view(n_steps * batch, -1)
        h_prev = th.cat([h0.unsqueeze(0), outputs[:-1]]).view(n_steps * batch, hidden)
        grad_x = (flat_gx @ weight_ih).view_as(x) if ctx.needs_input_grad[0] else None
        grad_h0 = grad_h if ctx.needs_input_grad[1] else None
        return (grad_x, grad_h0, flat_gx.t() @ x.reshape(n_steps * batch, -1), flat_gh.t() @ h_prev,
                flat_gx.sum(0), flat_gh.sum(0))


def gru_sequence_applies(x: th.Tensor) -> bool:
    """Whether :func:`gru_sequence` runs on ``x``: CPU float32/float64 tensors, kernels enabled
    (``SB3_MULTISOC_KERNELS``, see :func:`~sb3_multisoc.policies.kernels.kernels_enabled`)."""
    return x.device.type == "cpu" and x.dtype in (th.float32, th.float64) and kernels_enabled()


def gru_sequence(gru: nn.GRU, x: th.Tensor, h0: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """``gru(x, h0)`` for a one-layer, unidirectional, batch-second GRU with biases, as one autograd node.

    :param gru: the ``nn.GRU`` whose parameters are used
    :param x: (T, B, input_size) inputs
    :param h0: (1, B, hidden) initial state
    :return: (T, B, hidden) outputs and the (1, B, hidden) final state, as ``nn.GRU`` returns them
    """
    if gru.num_layers != 1 or gru.bidirectional or gru.batch_first or not gru.bias:
        raise ValueError("gru_sequence supports one-layer, unidirectional, batch-second GRUs with biases")
    outputs, last = _GRUSequence.apply(
        x, h0[0], gru.weight_ih_l0, gru.weight_hh_l0, gru.bias_ih_l0, gru.bias_hh_l0
    )
    return outputs, last.unsqueeze(0)
