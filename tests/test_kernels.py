"""The fused numba kernels against their plain-PyTorch references, in value and gradient."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch as th

from sb3_multisoc import kernels
from sb3_multisoc.policies.kernels import (
    attention_pool,
    attention_pool_reference,
    neighbour_attention,
    neighbour_attention_reference,
)


def random_case(dtype: th.dtype, batch: int = 23, n_nodes: int = 7, size: int = 12, n_heads: int = 3,
                n_rows: int = 4) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    generator = th.Generator().manual_seed(0)
    nodes = th.randn(batch, n_nodes, size, generator=generator, dtype=dtype)
    queries = th.randn(n_heads, n_rows, batch, size, generator=generator, dtype=dtype)
    visible = th.rand(batch, n_rows, n_nodes, generator=generator) > 0.4
    visible[:3] = False  # rows that see nothing: zeros
    visible[3:6] = True
    visible[6, :, 1:] = False  # rows that see one node only
    return nodes.requires_grad_(), queries.requires_grad_(), visible


def output_and_gradients(fn, inputs: tuple[th.Tensor, ...]) -> tuple[th.Tensor, ...]:
    """``fn(*inputs)`` and the gradients of a fixed weighting of it for the inputs that require them."""
    out = fn(*inputs)
    (out * th.cos(th.arange(out.numel(), dtype=out.dtype)).view_as(out)).sum().backward()
    return (out.detach(), *(x.grad for x in inputs if x.requires_grad))


def assert_kernel_equals_reference(kernel, reference, make_inputs, dtype: th.dtype,
                                   names: tuple[str, ...]) -> tuple[th.Tensor, ...]:
    """Compare output and gradients of the kernel and its reference on fresh copies of the same inputs."""
    got = output_and_gradients(kernel, make_inputs(dtype))
    expected = output_and_gradients(reference, make_inputs(dtype))
    tolerance = {"rtol": 1e-5, "atol": 1e-5} if dtype == th.float32 else {"rtol": 1e-10, "atol": 1e-10}
    for name, a, b in zip(names, got, expected, strict=True):
        th.testing.assert_close(a, b, **tolerance, msg=name)
    return got


@pytest.mark.parametrize("dtype", [th.float32, th.float64])
def test_attention_pool_kernel_equals_the_reference(dtype: th.dtype) -> None:
    assert_kernel_equals_reference(attention_pool, attention_pool_reference, random_case, dtype,
                                   ("pooled", "grad nodes", "grad queries"))


def test_attention_pool_kernel_passes_gradcheck() -> None:
    nodes, queries, visible = random_case(th.float64, batch=8, n_nodes=4, size=3, n_heads=2, n_rows=2)
    visible[0] = False
    assert th.autograd.gradcheck(lambda n, q: attention_pool(n, q, visible), (nodes, queries))


def test_attention_pool_kernel_is_the_one_used_on_cpu(monkeypatch) -> None:
    calls = []
    original = kernels._AttentionPool.apply
    monkeypatch.setattr(kernels._AttentionPool, "apply", lambda *a: calls.append(1) or original(*a))
    nodes, queries, visible = random_case(th.float32)
    attention_pool(nodes, queries, visible)
    assert calls == [1]
    monkeypatch.setenv("SB3_MULTISOC_KERNELS", "0")
    attention_pool(nodes, queries, visible)
    assert calls == [1], "SB3_MULTISOC_KERNELS=0 must take the PyTorch path"


def neighbour_case(dtype: th.dtype, batch: int = 29, n_candidates: int = 4, n_heads: int = 3,
                   head_size: int = 5) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    generator = th.Generator().manual_seed(1)
    queries = th.randn(batch, n_heads, head_size, generator=generator, dtype=dtype)
    keys_values = th.randn(batch, n_candidates, 2, n_heads, head_size, generator=generator, dtype=dtype)
    # straight-through edge weights are exactly 0 or 1 forward; also test other positive weights
    weights = (th.rand(batch, n_candidates, generator=generator) > 0.4).to(dtype)
    weights[:3] = 0.0  # no neighbour at all: zeros out, the clamped denominator
    weights[3:6] = 1.0
    weights[6] = th.tensor([0.5, 2.0, 0.0, 1.5][:n_candidates], dtype=dtype)
    weights[7, 0] = -1.0  # a negative weight is masked as a zero one is
    return queries.requires_grad_(), keys_values.requires_grad_(), weights.requires_grad_()


@pytest.mark.parametrize("dtype", [th.float32, th.float64])
def test_neighbour_attention_kernel_equals_the_reference(dtype: th.dtype) -> None:
    got = assert_kernel_equals_reference(neighbour_attention, neighbour_attention_reference, neighbour_case, dtype,
                                         ("out", "grad queries", "grad keys/values", "grad weights"))
    assert got[0][:3].abs().max() == 0.0, "no neighbour: zero output"


def test_neighbour_attention_kernel_passes_gradcheck() -> None:
    queries, keys_values, weights = neighbour_case(th.float64, batch=9, n_candidates=3, n_heads=2, head_size=3)
    # away from the kinks, where finite differences do not apply: a weight of 0 switches its mask, and a row of
    # zero weights sits on the clamp (the comparison with the reference covers both)
    weights = (weights.detach().abs() + 0.3).requires_grad_()
    assert th.autograd.gradcheck(neighbour_attention, (queries, keys_values, weights))


def test_neighbour_attention_kernel_is_the_one_used_on_cpu(monkeypatch) -> None:
    calls = []
    original = kernels._NeighbourAttention.apply
    monkeypatch.setattr(kernels._NeighbourAttention, "apply", lambda *a: calls.append(1) or original(*a))
    neighbour_attention(*neighbour_case(th.float32))
    assert calls == [1]
    monkeypatch.setenv("SB3_MULTISOC_KERNELS", "0")
    neighbour_attention(*neighbour_case(th.float32))
    assert calls == [1], "SB3_MULTISOC_KERNELS=0 must take the PyTorch path"


@pytest.mark.slow
def test_a_cached_build_computes_what_the_compiling_process_computed(tmp_path) -> None:
    """The first run compiles the kernels and writes numba's cache; a later run loads it: same bits."""
    script = textwrap.dedent(
        """
        import sys, numpy as np, torch as th
        from torch import nn
        from sb3_multisoc import kernels
        from sb3_multisoc.policies.rnn import gru_sequence
        g = th.Generator().manual_seed(0)
        q = th.randn(12, 4, 16, generator=g, requires_grad=True)
        kv = th.randn(12, 4, 2, 4, 16, generator=g, requires_grad=True)
        w = (th.rand(12, 4, generator=g) > 0.3).float().requires_grad_()
        nodes = th.randn(12, 8, 64, generator=g, requires_grad=True)
        queries = th.randn(4, 5, 12, 64, generator=g, requires_grad=True)
        visible = th.rand(12, 5, 8, generator=g) > 0.3
        th.manual_seed(0)
        gru, x = nn.GRU(8, 8), th.randn(5, 3, 8, generator=g, requires_grad=True)
        a = kernels.neighbour_attention(q, kv, w)
        a.sum().backward()
        b = kernels.attention_pool(nodes, queries, visible)
        b.sum().backward()
        o, _ = gru_sequence(gru, x, th.zeros(1, 3, 8))
        o.sum().backward()
        tensors = (a, q.grad, kv.grad, w.grad, b, nodes.grad, queries.grad, o, x.grad, gru.weight_hh_l0.grad)
        np.savez(sys.argv[1], *[t.detach().numpy() for t in tensors])
        """
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    for name in ("compiled", "cached"):
        subprocess.run([sys.executable, "-c", script, str(tmp_path / f"{name}.npz")], check=True, env=env)
    compiled, cached = np.load(tmp_path / "compiled.npz"), np.load(tmp_path / "cached.npz")
    assert any((tmp_path / "numba").rglob("*.nbi")), "the first run did not write numba's cache"
    for key in compiled.files:
        np.testing.assert_array_equal(cached[key], compiled[key], err_msg=key)


def test_kernel_switch_rejects_unknown_values(monkeypatch) -> None:
    monkeypatch.setenv("SB3_MULTISOC_KERNELS", "maybe")
    with pytest.raises(ValueError, match="SB3_MULTISOC_KERNELS='maybe'"):
        kernels.kernels_enabled()


@pytest.mark.slow
def test_kernels_keep_torchs_thread_count() -> None:
    """One torch thread runs the serial build; starting numba's pool must not change torch's count."""
    script = textwrap.dedent(
        """
        import time, torch as th
        th.set_num_threads(1)
        from sb3_multisoc import kernels
        nodes, queries = th.randn(400, 8, 16), th.randn(4, 5, 400, 16)
        visible = th.rand(400, 5, 8) > 0.3
        for threads in (1, 2, 1):
            th.set_num_threads(threads)
            # OpenMP's idle workers spin for a moment after a parallel round: let them settle before timing
            time.sleep(0.5)
            start, cpu = time.perf_counter(), time.process_time()
            for _ in range(200):
                kernels.attention_pool(nodes, queries, visible).sum()
            assert th.get_num_threads() == threads, (threads, th.get_num_threads())
        # the last round ran on one thread only: no second worker kept busy
        assert (time.process_time() - cpu) / (time.perf_counter() - start) < 1.5
        """
    )
    subprocess.run([sys.executable, "-c", script], check=True, timeout=120)
