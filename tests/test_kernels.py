"""The numba kernels' build cache, switch and threads (their equivalence with the references:
``tests/test_fast_paths.py``)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from sb3_multisoc import kernels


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
