"""Fused CPU kernels (numba) for the MultiSoc extractor, with their autograd backward passes.

The Edge-Selector's ego path attends from a few query rows per sample over at most a few dozen nodes of
that sample. In plain PyTorch that is a chain of tiny batched matrix products, masks, a softmax and layout
copies, each a separate pass over memory; on a CPU the chain costs several times its arithmetic. Here the
whole attention of one sample runs in one loop body, in parallel over samples. :func:`attention_pool` falls
back to the same computation in PyTorch (:func:`attention_pool_reference`) where the kernel does not apply
(CUDA tensors, dtypes other than float32/float64, ``SB3_MULTISOC_KERNELS=0``).

Kernels use as many threads as torch (``th.get_num_threads()``): one thread runs a serial build, so that
nothing else competes for the cores (e.g. while :class:`~sb3_multisoc.TorchThreadsCallback` collects on one
thread), and more use numba's pool. Starting that pool leaves torch's own thread count as it was.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import numba
import numpy as np
import torch as th

#: finite stand-in for -inf in masked logits (keeps fully masked padded rows NaN-free); shared by the layers
MASKED_LOGIT = -1e9

#: reassociation lets LLVM vectorise the dot products; no assumptions about NaN or infinity. Only attention_pool
#: keeps it (without it the pool's forward and backward took about 1.7x as long); its cached build is tested to
#: compute what the compiling process computed
_FASTMATH = {"reassoc", "contract", "nsz", "arcp"}


def kernels_enabled() -> bool:
    """Whether the fused CPU kernels are used (environment variable ``SB3_MULTISOC_KERNELS``, default on)."""
    value = os.environ.get("SB3_MULTISOC_KERNELS", "1").strip().lower()
    if value not in ("0", "1", "false", "true", "off", "on"):
        raise ValueError(f"SB3_MULTISOC_KERNELS={value!r} is not allowed; use 1/true/on or 0/false/off")
    return value in ("1", "true", "on")


@numba.njit(cache=True, fastmath=_FASTMATH)
def _sees_any(visible, b, r):  # pragma: no cover - compiled
    for j in range(visible.shape[2]):
        if visible[b, r, j]:
            return True
    return False


@numba.njit(cache=True, fastmath=_FASTMATH)
def _attention_pool_forward_sample(b, nodes, queries, visible, pooled, alpha):  # pragma: no cover - compiled
    # Plain element indexing throughout: array views inside the loops (e.g. ``nodes[b, j]``) cost a reference
    # count each and stop LLVM from vectorising the loops over ``c``.
    # A node the row does not see gets an exact zero weight (exp of a masked score): it is skipped. A row that
    # sees nothing is skipped whole: its output is zero.
    n_nodes, size = nodes.shape[1], nodes.shape[2]
    n_heads, n_rows = queries.shape[0], queries.shape[1]
    zero = nodes.dtype.type(0.0)
    for r in range(n_rows):
        sees = _sees_any(visible, b, r)
        for h in range(n_heads):
            for c in range(size):
                pooled[h, r, b, c] = zero
            if not sees:
                for j in range(n_nodes):
                    alpha[b, r, h, j] = zero
                continue
            best = nodes.dtype.type(MASKED_LOGIT) + nodes.dtype.type(MASKED_LOGIT)
            for j in range(n_nodes):
                if not visible[b, r, j]:
                    alpha[b, r, h, j] = zero
                    continue
                score = zero
                for c in range(size):
                    score += queries[h, r, b, c] * nodes[b, j, c]
                alpha[b, r, h, j] = score
                best = max(best, score)
            total = zero
            for j in range(n_nodes):
                if visible[b, r, j]:
                    weight = np.exp(alpha[b, r, h, j] - best)
                    alpha[b, r, h, j] = weight
                    total += weight
            for j in range(n_nodes):
                if not visible[b, r, j]:
                    continue
                weight = alpha[b, r, h, j] / total
                alpha[b, r, h, j] = weight
                for c in range(size):
                    pooled[h, r, b, c] += weight * nodes[b, j, c]


@numba.njit(cache=True, fastmath=_FASTMATH)
def _attention_pool_backward_sample(
    b, nodes, queries, visible, alpha, grad_pooled, grad_nodes, grad_queries, grad_alpha
):  # pragma: no cover - compiled
    n_nodes, size = nodes.shape[1], nodes.shape[2]
    n_heads, n_rows = queries.shape[0], queries.shape[1]
    zero = nodes.dtype.type(0.0)
    for j in range(n_nodes):
        for c in range(size):
            grad_nodes[b, j, c] = zero
    for r in range(n_rows):
        for h in range(n_heads):
            for c in range(size):
                grad_queries[h, r, b, c] = zero
        if not _sees_any(visible, b, r):
            continue  # a zero output: no gradient
        for h in range(n_heads):
            # as in the forward: unseen nodes have weight 0 and a constant score, so they get no gradient
            mean = zero
            for j in range(n_nodes):
                if not visible[b, r, j]:
                    continue
                g = zero
                for c in range(size):
                    g += grad_pooled[h, r, b, c] * nodes[b, j, c]
                grad_alpha[j] = g
                mean += alpha[b, r, h, j] * g
            for j in range(n_nodes):
                if not visible[b, r, j]:
                    continue
                weight = alpha[b, r, h, j]
                grad_score = weight * (grad_alpha[j] - mean)
                for c in range(size):
                    grad_nodes[b, j, c] += weight * grad_pooled[h, r, b, c] + grad_score * queries[h, r, b, c]
                    grad_queries[h, r, b, c] += grad_score * nodes[b, j, c]


# One driver per threading mode: numba's cache does not tell a parallel from a serial build of one function.
@numba.njit(parallel=True, cache=True)
def _attention_pool_forward_parallel(nodes, queries, visible, pooled, alpha):  # pragma: no cover - compiled
    for b in numba.prange(nodes.shape[0]):
        _attention_pool_forward_sample(b, nodes, queries, visible, pooled, alpha)


@numba.njit(cache=True)
def _attention_pool_forward_serial(nodes, queries, visible, pooled, alpha):  # pragma: no cover - compiled
    for b in range(nodes.shape[0]):
        _attention_pool_forward_sample(b, nodes, queries, visible, pooled, alpha)


@numba.njit(parallel=True, cache=True)
def _attention_pool_backward_parallel(
    nodes, queries, visible, alpha, grad_pooled, grad_nodes, grad_queries
):  # pragma: no cover - compiled
    for b in numba.prange(nodes.shape[0]):
        grad_alpha = np.empty(nodes.shape[1], dtype=nodes.dtype)
        _attention_pool_backward_sample(b, nodes, queries, visible, alpha, grad_pooled, grad_nodes, grad_queries,
                                        grad_alpha)


@numba.njit(cache=True)
def _attention_pool_backward_serial(
    nodes, queries, visible, alpha, grad_pooled, grad_nodes, grad_queries
):  # pragma: no cover - compiled
    grad_alpha = np.empty(nodes.shape[1], dtype=nodes.dtype)
    for b in range(nodes.shape[0]):
        _attention_pool_backward_sample(b, nodes, queries, visible, alpha, grad_pooled, grad_nodes, grad_queries,
                                        grad_alpha)


#: depth of :func:`serial_kernels` blocks in progress (> 0: every kernel runs its serial build)
_serial_depth = 0


@contextlib.contextmanager
def serial_kernels() -> Iterator[None]:
    """Within the block, the kernels run their serial build whatever torch's thread count: one build, so that a
    sample's result does not depend on the thread count (the batch-invariant evaluation,
    :mod:`sb3_multisoc.policies.invariant`). The parallel and serial builds are compiled apart, and with
    fast-math reassociation they may round differently."""
    global _serial_depth
    _serial_depth += 1
    try:
        yield
    finally:
        _serial_depth -= 1


def _run(parallel_kernel, serial_kernel, *arrays: np.ndarray) -> None:
    """Run a kernel on as many threads as torch uses: the serial build on one, else numba's thread pool."""
    threads = th.get_num_threads()
    if threads == 1 or _serial_depth > 0:
        serial_kernel(*arrays)
        return
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    # numba's OpenMP layer can share torch's OpenMP runtime, and starting its pool then resets torch's count
    if th.get_num_threads() != threads:
        th.set_num_threads(threads)
    parallel_kernel(*arrays)


class _AttentionPool(th.autograd.Function):
    @staticmethod
    def forward(ctx, nodes: th.Tensor, queries: th.Tensor, visible: th.Tensor) -> th.Tensor:
        nodes, queries = nodes.detach().contiguous(), queries.detach().contiguous()
        visible = visible.to(th.uint8).contiguous()
        n_heads, n_rows, batch, size = queries.shape
        pooled = nodes.new_empty((n_heads, n_rows, batch, size))
        alpha = nodes.new_empty((batch, n_rows, n_heads, nodes.shape[1]))
        _run(_attention_pool_forward_parallel, _attention_pool_forward_serial,
             nodes.numpy(), queries.numpy(), visible.numpy(), pooled.numpy(), alpha.numpy())
        ctx.save_for_backward(nodes, queries, visible, alpha)
        return pooled

    @staticmethod
    def backward(ctx, grad_pooled: th.Tensor) -> tuple[th.Tensor, th.Tensor, None]:
        nodes, queries, visible, alpha = ctx.saved_tensors
        grad_pooled = grad_pooled.contiguous()
        grad_nodes = th.empty_like(nodes)
        grad_queries = th.empty_like(queries)
        _run(
            _attention_pool_backward_parallel, _attention_pool_backward_serial,
            nodes.numpy(), queries.numpy(), visible.numpy(), alpha.numpy(), grad_pooled.numpy(),
            grad_nodes.numpy(), grad_queries.numpy(),
        )
        return grad_nodes, grad_queries, None


def attention_pool_reference(nodes: th.Tensor, queries: th.Tensor, visible: th.Tensor) -> th.Tensor:
    """:func:`attention_pool` in plain PyTorch (the reference, and the path off the CPU)."""
    visible = visible.bool()
    scores = th.einsum("hrbc,bjc->brhj", queries, nodes)
    masked = scores.masked_fill(~visible.unsqueeze(2), MASKED_LOGIT)
    alpha = th.softmax(masked, dim=-1) * visible.any(dim=-1)[:, :, None, None]  # (B, R, H, N); blind rows 0
    return th.einsum("brhj,bjc->hrbc", alpha, nodes)


def attention_pool(nodes: th.Tensor, queries: th.Tensor, visible: th.Tensor) -> th.Tensor:
    """Masked single-key-value attention of query rows over a sample's nodes, keys and values both the nodes.

    ``pooled[h, r, b] = sum_j alpha_j nodes[b, j]`` with ``alpha = softmax_j(queries[h, r, b] . nodes[b, j])``
    over the nodes that row ``r`` of sample ``b`` sees. A row that sees nothing gets zeros and costs nothing
    (:meth:`~sb3_multisoc.policies.layers.EdgeSelector.forward_ego` blanks the rows whose output is not used).
    Differentiable in ``nodes`` and ``queries``.

    :param nodes: (B, N, C) node embeddings
    :param queries: (H, R, B, C) queries already in node space, heads then rows (any scale applied)
    :param visible: (B, R, N) bool or 0/1: row ``r`` of sample ``b`` sees node ``j``
    :return: (H, R, B, C) pooled node embeddings
    """
    if (
        nodes.device.type == "cpu"
        and nodes.dtype in (th.float32, th.float64)
        and queries.dtype == nodes.dtype
        and kernels_enabled()
    ):
        return _AttentionPool.apply(nodes, queries, visible)
    return attention_pool_reference(nodes, queries, visible)


# ---------------------------------------------------------------------------------------------------- GAT read
# The Crowd Coordinator read at the ego row: one query per head against at most n_head candidate neighbours,
# each weighted by its straight-through edge weight. In PyTorch these are a dozen elementwise passes over
# (B, K, H, d) tensors, and the backward of taking keys and values apart fills a zero tensor for each.

#: the GAT's softmax denominator is clamped at this (a row with no neighbour gets a zero output)
NEIGHBOUR_SUM_MIN = 1e-12

# No fastmath here: with it, the build that numba caches rounds differently (by an ulp) from the build that
# compiled it in the first process, so a model's actions would change between the first run and later ones
# (tested). Its loops are short (head_size), so the cost is small.


@numba.njit(cache=True)
def _neighbour_attention_forward_sample(
    b, queries, keys_values, weights, out, exponentials, totals
):  # pragma: no cover - compiled
    # keeps exp(score - max) per candidate and the unclamped sum of the weighted exponentials for the backward
    n_candidates, n_heads, head_size = keys_values.shape[1], keys_values.shape[3], keys_values.shape[4]
    zero = queries.dtype.type(0.0)
    masked = queries.dtype.type(MASKED_LOGIT)
    for h in range(n_heads):
        best = masked + masked
        for k in range(n_candidates):
            score = masked
            if weights[b, k] > zero:
                score = zero
                for c in range(head_size):
                    score += queries[b, h, c] * keys_values[b, k, 0, h, c]
            exponentials[b, h, k] = score
            best = max(best, score)
        total = zero
        for k in range(n_candidates):
            exponential = np.exp(exponentials[b, h, k] - best)
            exponentials[b, h, k] = exponential
            total += weights[b, k] * exponential  # the weight multiplies exp(score)
        totals[b, h] = total
        total = max(total, queries.dtype.type(NEIGHBOUR_SUM_MIN))
        for c in range(head_size):
            out[b, h, c] = zero
        for k in range(n_candidates):
            alpha = weights[b, k] * exponentials[b, h, k] / total
            for c in range(head_size):
                out[b, h, c] += alpha * keys_values[b, k, 1, h, c]


@numba.njit(cache=True)
def _neighbour_attention_backward_sample(
    b, queries, keys_values, weights, exponentials, totals, grad_out, grad_queries, grad_keys_values, grad_weights,
    grad_alpha,
):  # pragma: no cover - compiled
    n_candidates, n_heads, head_size = keys_values.shape[1], keys_values.shape[3], keys_values.shape[4]
    zero = queries.dtype.type(0.0)
    minimum = queries.dtype.type(NEIGHBOUR_SUM_MIN)
    for k in range(n_candidates):
        grad_weights[b, k] = zero
    for h in range(n_heads):
        total = max(totals[b, h], minimum)
        mean = zero  # sum_k alpha_k dL/dalpha_k: the gradient through the denominator
        for k in range(n_candidates):
            g = zero
            for c in range(head_size):
                g += grad_out[b, h, c] * keys_values[b, k, 1, h, c]
            grad_alpha[k] = g
            mean += weights[b, k] * exponentials[b, h, k] / total * g
        if totals[b, h] < minimum:
            mean = zero  # the clamp stops the gradient through the sum
        for c in range(head_size):
            grad_queries[b, h, c] = zero
        for k in range(n_candidates):
            exponential = exponentials[b, h, k]
            grad_unnormalised = (grad_alpha[k] - mean) / total  # dL/d(w_k exp(s_k))
            grad_weights[b, k] += grad_unnormalised * exponential
            # a masked score is a constant: no gradient flows through it
            grad_score = grad_unnormalised * weights[b, k] * exponential if weights[b, k] > zero else zero
            alpha = weights[b, k] * exponential / total
            for c in range(head_size):
                grad_keys_values[b, k, 0, h, c] = grad_score * queries[b, h, c]
                grad_keys_values[b, k, 1, h, c] = alpha * grad_out[b, h, c]
                grad_queries[b, h, c] += grad_score * keys_values[b, k, 0, h, c]


@numba.njit(parallel=True, cache=True)
def _neighbour_attention_forward_parallel(queries, keys_values, weights, out, exponentials, totals):  # pragma: no cover
    for b in numba.prange(queries.shape[0]):
        _neighbour_attention_forward_sample(b, queries, keys_values, weights, out, exponentials, totals)


@numba.njit(cache=True)
def _neighbour_attention_forward_serial(queries, keys_values, weights, out, exponentials, totals):  # pragma: no cover
    for b in range(queries.shape[0]):
        _neighbour_attention_forward_sample(b, queries, keys_values, weights, out, exponentials, totals)


@numba.njit(parallel=True, cache=True)
def _neighbour_attention_backward_parallel(
    queries, keys_values, weights, exponentials, totals, grad_out, grad_queries, grad_keys_values, grad_weights
):  # pragma: no cover - compiled
    for b in numba.prange(queries.shape[0]):
        grad_alpha = np.empty(keys_values.shape[1], dtype=queries.dtype)
        _neighbour_attention_backward_sample(b, queries, keys_values, weights, exponentials, totals, grad_out,
                                             grad_queries, grad_keys_values, grad_weights, grad_alpha)


@numba.njit(cache=True)
def _neighbour_attention_backward_serial(
    queries, keys_values, weights, exponentials, totals, grad_out, grad_queries, grad_keys_values, grad_weights
):  # pragma: no cover - compiled
    grad_alpha = np.empty(keys_values.shape[1], dtype=queries.dtype)
    for b in range(queries.shape[0]):
        _neighbour_attention_backward_sample(b, queries, keys_values, weights, exponentials, totals, grad_out,
                                             grad_queries, grad_keys_values, grad_weights, grad_alpha)


class _NeighbourAttention(th.autograd.Function):
    @staticmethod
    def forward(ctx, queries: th.Tensor, keys_values: th.Tensor, weights: th.Tensor) -> th.Tensor:
        queries = queries.detach().contiguous()
        keys_values = keys_values.detach().contiguous()
        weights = weights.detach().contiguous()
        batch, n_heads, head_size = queries.shape
        out = queries.new_empty((batch, n_heads, head_size))
        exponentials = queries.new_empty((batch, n_heads, keys_values.shape[1]))
        totals = queries.new_empty((batch, n_heads))
        _run(_neighbour_attention_forward_parallel, _neighbour_attention_forward_serial,
             queries.numpy(), keys_values.numpy(), weights.numpy(), out.numpy(), exponentials.numpy(), totals.numpy())
        ctx.save_for_backward(queries, keys_values, weights, exponentials, totals)
        return out

    @staticmethod
    def backward(ctx, grad_out: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        queries, keys_values, weights, exponentials, totals = ctx.saved_tensors
        grad_out = grad_out.contiguous()
        grad_queries = th.empty_like(queries)
        grad_keys_values = th.empty_like(keys_values)
        grad_weights = th.empty_like(weights)
        _run(
            _neighbour_attention_backward_parallel, _neighbour_attention_backward_serial,
            queries.numpy(), keys_values.numpy(), weights.numpy(), exponentials.numpy(), totals.numpy(),
            grad_out.numpy(),
            grad_queries.numpy(), grad_keys_values.numpy(), grad_weights.numpy(),
        )
        return grad_queries, grad_keys_values, grad_weights


def neighbour_attention_reference(queries: th.Tensor, keys_values: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """:func:`neighbour_attention` in plain PyTorch (the reference, and the path off the CPU)."""
    keys, values = keys_values.unbind(2)  # (B, K, H, d) each
    scores = (keys * queries.unsqueeze(1)).sum(-1)  # (B, K, H)
    weight = weights.unsqueeze(-1)  # (B, K, 1)
    scores = scores.masked_fill(weight.detach() <= 0, MASKED_LOGIT)
    scores = scores - scores.amax(dim=1, keepdim=True).detach()
    unnormalised = weight * th.exp(scores)
    alpha = unnormalised / unnormalised.sum(dim=1, keepdim=True).clamp_min(NEIGHBOUR_SUM_MIN)
    return (alpha.unsqueeze(-1) * values).sum(1)


def neighbour_attention(queries: th.Tensor, keys_values: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """Attention of one query per head over weighted candidate neighbours (the GAT read at the ego row).

    ``out[b, h] = sum_k alpha_k values[b, k, h]`` with ``alpha_k = w_k exp(s_k) / sum_j w_j exp(s_j)`` and
    ``s_k = queries[b, h] . keys[b, k, h]``; candidates of weight ``w_k <= 0`` get a masked score
    (``MASKED_LOGIT``), so with 0/1 weights this is the softmax over the neighbours, and the weights' straight-
    through gradient reaches the edge selector. The denominator is clamped at :data:`NEIGHBOUR_SUM_MIN`: a
    query with no neighbour gets zeros. Differentiable in all three inputs.

    :param queries: (B, H, d) queries, already scaled
    :param keys_values: (B, K, 2, H, d) keys (``[:, :, 0]``) and values (``[:, :, 1]``) of the candidates
    :param weights: (B, K) edge weights of the candidates
    :return: (B, H, d)
    """
    if (
        queries.device.type == "cpu"
        and queries.dtype in (th.float32, th.float64)
        and keys_values.dtype == queries.dtype
        and weights.dtype == queries.dtype
        and kernels_enabled()
    ):
        return _NeighbourAttention.apply(queries, keys_values, weights)
    return neighbour_attention_reference(queries, keys_values, weights)
