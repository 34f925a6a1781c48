"""The policies' fast paths, each beside the plain-PyTorch reference that specifies it.

A fast path computes what its reference computes (values and gradients, up to floating-point rounding) and is
what runs where it applies; the reference is the specification, readable and used everywhere else (GPUs,
``SB3_MULTISOC_KERNELS=0``). ``tests/test_fast_paths.py`` checks every entry of :data:`FAST_PATHS` against its
reference with one parametrised harness (float32 and float64 values and gradients, and ``gradcheck``).

The Edge-Selector's ego-row path (:meth:`~sb3_multisoc.policies.layers.EdgeSelector.forward_ego`, whose reference
is :meth:`~sb3_multisoc.policies.layers.EdgeSelector.forward` followed by the GAT at the ego row) is a fast path of
a whole layer rather than of a function; ``tests/test_policy.py`` checks it on the extractor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch as th
from torch import nn

from .kernels import attention_pool, attention_pool_reference, neighbour_attention, neighbour_attention_reference
from .rnn import gru_sequence

__all__ = ["FAST_PATHS", "FastPath", "gru_reference"]


def gru_reference(gru: nn.GRU, x: th.Tensor, h0: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """``nn.GRU``'s own forward: the reference of :func:`~sb3_multisoc.policies.rnn.gru_sequence`.

    :param gru: a one-layer, unidirectional, batch-second ``nn.GRU`` with biases
    :param x: (T, B, input_size) inputs
    :param h0: (1, B, hidden) initial state
    :return: (T, B, hidden) outputs and the (1, B, hidden) final state
    """
    return gru(x, h0)


@dataclass(frozen=True)
class FastPath:
    """A fast path and its reference, which take the same arguments and return the same values.

    :param name: the function's name
    :param reference: the plain-PyTorch specification
    :param fast: the fast path
    :param runs: where the fast path is the one that runs
    """

    name: str
    reference: Callable[..., object]
    fast: Callable[..., object]
    runs: str


FAST_PATHS: tuple[FastPath, ...] = (
    FastPath("attention_pool", attention_pool_reference, attention_pool,
             "every forward on the CPU (numba kernel, SB3_MULTISOC_KERNELS not 0): the Edge-Selector's ego-row "
             "pooling"),
    FastPath("neighbour_attention", neighbour_attention_reference, neighbour_attention,
             "every forward on the CPU (numba kernel): the GAT at the ego row over the selected neighbours"),
    FastPath("gru_sequence", gru_reference, gru_sequence,
             "PPO updates on the CPU (float32/float64, kernels on): the whole sequence as one autograd node"),
)
