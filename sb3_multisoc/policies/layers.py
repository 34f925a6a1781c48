"""Torch building blocks of MultiSoc: the Edge-Selector and the Crowd Coordinator (one GAT layer).

Shapes: ``B`` batch, ``N`` node slots, ``R`` rows whose output is needed (only the ego row, slot 0, in the
policy), ``H`` heads. A ``visibility`` entry ``[b, i, j] = 1`` means node ``i`` sees node ``j``.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from typing import Any

import torch as th
import torch.nn.functional as F
from torch import nn

from .kernels import MASKED_LOGIT, NEIGHBOUR_SUM_MIN, attention_pool, neighbour_attention

__all__ = ["MASKED_LOGIT", "CrowdCoordinator", "EdgeSelector", "RayEncoder", "forward_in_size_buckets",
           "hard_gumbel_softmax", "mlp", "own_size_buckets"]

#: depth of :func:`own_size_buckets` blocks in progress
_own_size_depth = 0


@contextlib.contextmanager
def own_size_buckets() -> Iterator[None]:
    """Within the block, :func:`forward_in_size_buckets` cuts every sample to the power of two at or above its own
    last filled slot, whatever the batch (no cut to the batch's largest sample, no merging of small groups): the
    loops over a sample's nodes then have a length that the sample alone decides (the batch-invariant evaluation,
    :mod:`sb3_multisoc.policies.invariant`; a length that the other samples decide would change how the fused
    kernels' vectorised sums split)."""
    global _own_size_depth
    _own_size_depth += 1
    try:
        yield
    finally:
        _own_size_depth -= 1


def hard_gumbel_softmax(
    logits: th.Tensor, temperature: float | th.Tensor, stochastic: bool, dim: int = -1
) -> tuple[th.Tensor, th.Tensor]:
    """Straight-through Gumbel-softmax: one-hot samples forward, the soft sample's gradient backward.

    :param logits: unnormalised log-probabilities
    :param temperature: tau > 0; it shapes only the gradient, the hard forward sample is
        ``one_hot(argmax(logits + g))`` whatever tau is
    :param stochastic: add Gumbel noise ``g``; without it the sample is the argmax (evaluation)
    :param dim: axis of the categorical
    :return: ``(sample, hard)``: the straight-through sample (forward value one-hot) and the detached
        one-hot
    """
    if stochastic:
        # drawn with ``dim`` last whatever the layout, so the noise of an element does not depend on it
        shape = logits.movedim(dim, -1).shape
        uniform = th.rand(shape, dtype=logits.dtype, device=logits.device).movedim(-1, dim)
        uniform = uniform.clamp(1e-10, 1.0 - 1e-7)
        logits = logits - th.log(-th.log(uniform))
    soft = th.softmax(logits / temperature, dim=dim)
    index = logits.max(dim=dim, keepdim=True).indices  # = argmax (first on ties), several times faster on CPU
    hard = th.zeros_like(logits).scatter_(dim, index, 1.0)
    return hard - soft.detach() + soft, hard


#: size groups with fewer samples are cut at the next larger size: below about this many samples a group's
#: fixed cost (every layer's operations once, forward and backward) exceeds that of its padded slots
#: (measured on compact PPO updates: 4-7% faster updates than with no merging)
MIN_GROUP = 200


def forward_in_size_buckets(
    observations: dict[str, th.Tensor],
    fn: Callable[[dict[str, th.Tensor]], Any],
    min_batch: int = 256,
    min_group: int | None = None,
    finish: Callable[..., th.Tensor] | None = None,
) -> th.Tensor:
    """Apply ``fn`` to groups of samples with similar numbers of filled node slots, each cut to its size.

    Observations fill their node slots nearest first, so a sample with ``k`` filled slots only needs the
    first ``k``; most samples fill few of them. Samples are grouped by the power of two at or above their
    last filled slot and each group is cut to that many slots, which is exact when ``fn`` is invariant to
    trailing padding (tested) and saves most of the work on padding. Samples with no filled slot at all
    (real observations always fill slot 0, the ego; these are RecurrentPPO's sequence padding, whose
    outputs are masked out of the loss) get zeros. Batches smaller than ``min_batch`` are one group cut to
    their largest sample: there the cost of a call outweighs the padding saved.

    :param observations: batched MultiCrowdNav observations (``node_mask`` (B, N))
    :param fn: per-sample computation on a batch of observations, returning (B', ...)
    :param min_batch: smallest batch that is split into groups
    :param min_group: groups with fewer samples join the next larger size (default :data:`MIN_GROUP`;
        0: never)
    :param finish: optional per-sample second stage: ``fn`` then returns a tuple of (B', ...) tensors whose
        trailing shapes do not depend on the group, and ``finish`` runs once on their concatenation over all
        groups (a stage that does not need the node slots then pays its fixed cost once, not once per group)
    :return: ``fn``'s outputs (or ``finish``'s) in the original sample order
    """

    def run(group: dict[str, th.Tensor]) -> Any:
        return fn(group) if finish is None else finish(*fn(group))

    mask = observations["node_mask"] > 0
    n_slots = mask.shape[1]
    positions = th.arange(1, n_slots + 1, device=mask.device)
    needed = (mask * positions).amax(dim=1)  # last filled slot + 1; 0 for an all-padding sample
    own_size = _own_size_depth > 0
    if mask.shape[0] < min_batch and not own_size:
        # small batches (rollout steps) are dominated by per-call overhead: one call, cut to the largest sample
        out = run(_cut(observations, slice(None), max(1, int(needed.max()))))
        return out * (needed > 0).view(-1, *([1] * (out.dim() - 1))).to(out.dtype)
    size = th.clamp(2 ** th.ceil(th.log2(needed.clamp_min(1).to(th.float32))).to(th.long), max=n_slots)
    # all-padding samples (RecurrentPPO pads its sequences with zero observations) get zeros, not compute
    size = th.where(needed > 0, size, th.zeros_like(size))
    sizes = [k for k in th.unique(size).tolist() if k > 0]
    min_group = 0 if own_size else MIN_GROUP if min_group is None else min_group
    if min_group > 0 and len(sizes) > 1:
        # a group's fixed cost (one pass of every layer) outweighs the padding of a few samples cut larger
        counts = {k: int((size == k).sum()) for k in sizes}
        kept = []
        for k, larger in zip(sizes[:-1], sizes[1:], strict=True):
            if counts[k] < min_group:
                size = th.where(size == k, th.full_like(size, larger), size)
                counts[larger] += counts[k]
            else:
                kept.append(k)
        sizes = [*kept, sizes[-1]]
    if not sizes:
        return run(_cut(observations, slice(None), 1))
    if len(sizes) == 1 and bool((size > 0).all()):
        return run(_cut(observations, slice(None), sizes[0]))
    order, parts = [], []
    for k in sizes:
        index = (size == k).nonzero(as_tuple=True)[0]
        order.append(index)
        parts.append(fn(_cut(observations, index, k)))
    if finish is not None:
        parts = [finish(*(th.cat(pieces) for pieces in zip(*parts, strict=True)))]
    empty = (size == 0).nonzero(as_tuple=True)[0]
    if empty.numel():
        order.append(empty)
        parts.append(parts[0].new_zeros((empty.numel(), *parts[0].shape[1:])))
    # index_select, not fancy indexing: its backward is an index_add, not a sorting accumulate of index_put
    return th.cat(parts).index_select(0, th.argsort(th.cat(order)))


def _cut(observations: dict[str, th.Tensor], index: slice | th.Tensor, n_keep: int) -> dict[str, th.Tensor]:
    """Samples ``index`` of a batch, keeping the first ``n_keep`` node slots (keys without node slots, such as
    ``wall_rays``, keep every entry of the samples)."""
    cut = {key: value[index] for key, value in observations.items()}
    cut["nodes"] = observations["nodes"][index, :n_keep]
    cut["node_mask"] = observations["node_mask"][index, :n_keep]
    cut["visibility"] = observations["visibility"][index, :n_keep, :n_keep]
    return cut


#: the window of :class:`RayEncoder`'s convolution [rays]: a profile needs at least this many rays
RAY_KERNEL = 5


class RayEncoder(nn.Module):
    """A range profile (rays over 360 degrees) -> features: a circular 1-D convolution, then a linear layer.

    The convolution is written as a linear layer over circular windows of the profile (the same computation as
    ``nn.Conv1d`` with circular padding), so that the batch-invariant evaluation computes it with its row-wise
    linear kernel.

    :param n_rays: rays of the profile
    :param channels: channels of the convolution
    :param kernel: window of the convolution [rays] (odd)
    :param stride: step between windows [rays]
    :param out_size: width of the output features
    """

    def __init__(self, n_rays: int, channels: int = 8, kernel: int = RAY_KERNEL, stride: int = 2,
                 out_size: int = 32) -> None:
        super().__init__()
        if kernel < 1 or kernel % 2 == 0 or kernel > n_rays:
            raise ValueError(f"kernel={kernel!r} must be an odd number of rays in [1, n_rays={n_rays}]")
        self.kernel, self.stride = kernel, stride
        self.conv = nn.Linear(kernel, channels)
        n_windows = (n_rays + stride - 1) // stride
        self.out = nn.Sequential(nn.Linear(n_windows * channels, out_size), nn.ReLU())

    def forward(self, rays: th.Tensor) -> th.Tensor:
        """(B, n_rays) -> (B, out_size)."""
        half = self.kernel // 2
        padded = th.cat([rays[:, rays.shape[1] - half:], rays, rays[:, :half]], dim=1) if half else rays
        windows = padded.unfold(1, self.kernel, self.stride)  # (B, n_windows, kernel)
        return self.out(F.relu(self.conv(windows)).flatten(1))


def mlp(sizes: list[int], activation: type[nn.Module] = nn.ReLU, last_activation: bool = True) -> nn.Sequential:
    """Linear layers between consecutive ``sizes`` with ``activation`` after each (and after the last one)."""
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(n_in, n_out))
        if last_activation or i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


class EdgeSelector(nn.Module):
    """Multi-head attention between nodes, then hard Gumbel-softmax edge sampling (paper Sec. "Edge-Selector").

    For each head ``k`` the scaled dot-product scores ``a_ij^k = q_i^k . k_j^k / sqrt(d)`` between visible
    nodes pass through a linear layer (mixing the heads) and a hard Gumbel-softmax over ``j``: every head of
    every node picks one visible neighbour, so each node keeps at most ``n_heads`` edges
    (``m_ij = mean_k s_ij^k != 0``). The attended node features ``softmax(a) V`` are the output features.

    :param node_size: width of the input node embedding
    :param width: attention width (split across heads)
    :param n_heads: number of heads N_head, the density factor
    """

    def __init__(self, node_size: int, width: int, n_heads: int) -> None:
        super().__init__()
        if width % n_heads:
            raise ValueError(f"selector width={width} must be divisible by n_heads={n_heads}")
        self.n_heads = n_heads
        self.head_size = width // n_heads
        self.qkv = nn.Linear(node_size, 3 * width)
        self.out = nn.Linear(width, width)
        self.edge_logits = nn.Linear(n_heads, n_heads)

    def forward(
        self,
        nodes: th.Tensor,
        visibility: th.Tensor,
        rows: slice,
        temperature: float | th.Tensor,
        stochastic: bool,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        :param nodes: (B, N, node_size) node embeddings
        :param visibility: (B, N, N) 0/1
        :param rows: the rows whose edges are sampled (``slice(0, 1)`` for the ego row only)
        :param temperature: Gumbel temperature
        :param stochastic: sample (training) or take the argmax (evaluation)
        :return: ``(features, adjacency, hard)``: (B, N, width) attended features of every node; (B, R, N)
            straight-through adjacency of the rows (forward value exactly 0/1); (B, R, H, N) detached
            one-hot choices of every head
        """
        batch, n_nodes, _ = nodes.shape
        q, k, v = self.qkv(nodes).view(batch, n_nodes, 3, self.n_heads, self.head_size).permute(2, 0, 3, 1, 4)
        scores = q @ k.transpose(-1, -2) / math.sqrt(self.head_size)  # (B, H, N, N)
        visible = visibility.unsqueeze(1) > 0
        masked = scores.masked_fill(~visible, MASKED_LOGIT)
        features = self.out((th.softmax(masked, dim=-1) @ v).transpose(1, 2).reshape(batch, n_nodes, -1))
        # edge sampling only where the output needs it
        row_scores = scores[:, :, rows].permute(0, 2, 3, 1)  # (B, R, N, H)
        logits = self.edge_logits(row_scores).permute(0, 1, 3, 2)  # (B, R, H, N)
        logits = logits.masked_fill(~visible[:, :, rows].transpose(1, 2), MASKED_LOGIT)
        sample, hard = hard_gumbel_softmax(logits, temperature, stochastic)
        mean = sample.mean(dim=2)  # m_ij, (B, R, N)
        hard_mean = hard.mean(dim=2)
        adjacency = (hard_mean > 0).to(mean.dtype) + (mean - mean.detach())
        # a padded row (it sees nothing) has no edges
        adjacency = adjacency * (visibility[:, rows].amax(dim=-1, keepdim=True) > 0)
        return features, adjacency, hard

    def forward_ego(
        self, nodes: th.Tensor, visibility: th.Tensor, temperature: float | th.Tensor, stochastic: bool
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """The ego row's edges and the features of only the nodes a GAT read at the ego row needs.

        Same values and gradients as ``forward(nodes, visibility, slice(0, 1), ...)`` followed by a GAT at
        the ego row, at a fraction of the cost: attended features are needed only for the ego and the (at
        most ``n_heads``) nodes it selects. An unselected node enters the GAT with a zero weight on a masked
        score, so neither its value nor its gradient reaches the output (the full computation sums exact zeros
        for it). Draws the same Gumbel noise as ``forward`` on the ego row.

        Keys and values are never formed per node. With ``k_j = W_K e_j + b_K`` the score of head ``h``
        is ``q . k_j = (W_K,h^T q) . e_j + q . b_K,h``: each query row is moved into node space once, and
        ``q . b_K,h``, constant over ``j``, is dropped (the softmax over ``j``, the head-mixing edge logits and
        their argmax do not change with a per-row constant). With ``sum_j alpha_j = 1`` the attended value is
        ``W_V,h (sum_j alpha_j e_j) + b_V,h``. The products are then one matrix product per sample (scores,
        pooling) or per head (projections), and scores are laid out ``(B, N, rows)``: on CPUs a softmax over a
        short last axis costs several times one over a middle axis.

        :param nodes: (B, N, node_size) node embeddings
        :param visibility: (B, N, N) 0/1
        :param temperature: Gumbel temperature
        :param stochastic: sample (training) or take the argmax (evaluation)
        :return: ``(features, weights, index)``: (B, 1 + K, width) attended features of the ego then the
            ``K = min(n_heads, N)`` candidate neighbours; (B, K) their straight-through edge weights (exactly
            0 or 1 forward; 0 for a candidate that no head chose); (B, K) their node slots
        """
        batch, n_nodes, node_size = nodes.shape
        n_heads, head_size = self.n_heads, self.head_size
        width = n_heads * head_size
        weight, bias = self.qkv.weight, self.qkv.bias
        key_weight = weight[width : 2 * width].view(n_heads, head_size, node_size)  # (H, d, node_size)
        value_weight = weight[2 * width :].view(n_heads, head_size, node_size).transpose(1, 2)
        scale = 1.0 / math.sqrt(head_size)

        def node_space_queries(rows: th.Tensor) -> th.Tensor:
            """(B, R, node_size) rows -> (H, R, B, node_size) scaled queries moved into node space."""
            q = F.linear(rows, weight[:width], bias[:width]).view(batch, -1, n_heads, head_size) * scale
            moved = th.matmul(q.transpose(0, 2).reshape(n_heads, -1, head_size), key_weight)  # (H, R * B, size)
            return moved.view(n_heads, -1, batch, node_size)

        ego_queries = node_space_queries(nodes[:, :1]).view(n_heads, batch, node_size).permute(1, 2, 0)
        ego_scores = nodes @ ego_queries  # (B, N, H)
        ego_visible = visibility[:, 0] > 0  # (B, N)
        logits = self.edge_logits(ego_scores).masked_fill(~ego_visible.unsqueeze(-1), MASKED_LOGIT)  # (B, N, H)
        sample, hard = hard_gumbel_softmax(logits, temperature, stochastic, dim=1)
        mean = sample.mean(dim=-1)  # m_0j, (B, N)
        hard_mean = hard.mean(dim=-1)
        adjacency = (hard_mean > 0).to(mean.dtype) + (mean - mean.detach())
        adjacency = adjacency * ego_visible.any(dim=-1, keepdim=True)  # a padded row has no edges
        index = hard_mean.topk(min(n_heads, n_nodes), dim=-1).indices  # (B, K), the chosen nodes first
        rows = th.cat([th.zeros_like(index[:, :1]), index], dim=1)  # (B, 1 + K): the ego, then the candidates
        row_nodes = nodes.gather(1, rows.unsqueeze(-1).expand(-1, -1, node_size))
        # visible[b, r, j]: row r of sample b sees node j. A candidate no head chose enters the GAT with weight 0
        # and a masked score: its features are not used, so its row is blanked and the pooling skips it
        weights = adjacency.gather(1, index)  # (B, K), exactly 0 or 1 forward
        chosen = th.cat([th.ones_like(index[:, :1], dtype=th.bool), weights.detach() > 0], dim=1)
        visible = (visibility.gather(1, rows.unsqueeze(-1).expand(-1, -1, n_nodes)) > 0) & chosen.unsqueeze(-1)
        pooled = attention_pool(nodes, node_space_queries(row_nodes), visible)  # (H, 1 + K, B, node_size)
        values = th.matmul(pooled.reshape(n_heads, -1, node_size), value_weight)  # (H, (1 + K) B, d)
        values = values.view(n_heads, -1, batch, head_size).permute(2, 1, 0, 3).reshape(batch, -1, width)
        features = self.out(values + bias[2 * width :])
        return features, weights, index


class CrowdCoordinator(nn.Module):
    """One graph-attention layer over the sampled sparse graph (paper Sec. "Crowd Coordinator").

    ``c_i = concat_k sum_{j in N_i} alpha_ij^k h_j W_V^k`` with ``alpha^k`` a softmax over ``i``'s
    neighbours ``N_i`` only. The adjacency enters as a multiplicative weight on ``exp(d_ij)``, which equals
    the neighbour-only softmax when it is 0/1 and lets its straight-through gradient reach the selector.

    :param in_size: width of the node features from the selector
    :param hidden: hidden width of the node MLP before the attention
    :param width: output width (split across heads)
    :param n_heads: attention heads
    """

    def __init__(self, in_size: int, hidden: int, width: int, n_heads: int) -> None:
        super().__init__()
        if width % n_heads:
            raise ValueError(f"GAT width={width} must be divisible by n_heads={n_heads}")
        self.n_heads = n_heads
        self.head_size = width // n_heads
        self.node_mlp = mlp([in_size, hidden, width])
        self.query = nn.Linear(width, width, bias=False)
        self.key_value = nn.Linear(width, 2 * width, bias=False)

    def forward(self, features: th.Tensor, adjacency: th.Tensor, rows: slice) -> th.Tensor:
        """
        :param features: (B, N, in_size) node features
        :param adjacency: (B, R, N) adjacency of the output rows (straight-through 0/1)
        :param rows: the output rows
        :return: (B, R, width) coordinated features of the rows
        """
        batch, n_nodes, _ = features.shape
        h = self.node_mlp(features)
        q = self.query(h[:, rows]).view(batch, -1, self.n_heads, self.head_size).transpose(1, 2)  # (B,H,R,d)
        k, v = self.key_value(h).view(batch, n_nodes, 2, self.n_heads, self.head_size).permute(2, 0, 3, 1, 4)
        return self._attend(q, k, v, adjacency, batch)


    def forward_ego(self, features: th.Tensor, weights: th.Tensor) -> th.Tensor:
        """The ego row's output from the ego's and its candidate neighbours' features only.

        With one query and at most ``n_heads`` keys per sample, the attention is one fused kernel
        (:func:`~sb3_multisoc.policies.kernels.neighbour_attention`), not tiny batched matrix products.

        :param features: (B, 1 + K, in_size) features of the ego then of K candidate neighbours
        :param weights: (B, K) straight-through edge weights of the candidates (0: not a neighbour)
        :return: (B, 1, width), equal to :meth:`forward` at the ego row on the full graph
        """
        batch = features.shape[0]
        n_heads, head_size = self.n_heads, self.head_size
        h = self.node_mlp(features)
        q = self.query(h[:, 0]).view(batch, n_heads, head_size) / math.sqrt(head_size)
        keys_values = self.key_value(h[:, 1:]).view(batch, -1, 2, n_heads, head_size)
        # as _attend: the weight multiplies exp(score), so its straight-through gradient reaches the selector
        return neighbour_attention(q, keys_values, weights).reshape(batch, 1, n_heads * head_size)

    def _attend(self, q: th.Tensor, k: th.Tensor, v: th.Tensor, adjacency: th.Tensor, batch: int) -> th.Tensor:
        """Neighbour-only attention: q (B, H, R, d), k and v (B, H, N, d), adjacency (B, R, N) -> (B, R, width)."""
        scores = q @ k.transpose(-1, -2) / math.sqrt(self.head_size)  # (B, H, R, N)
        weight = adjacency.unsqueeze(1)
        scores = scores.masked_fill(weight.detach() <= 0, MASKED_LOGIT)
        scores = scores - scores.amax(dim=-1, keepdim=True).detach()
        unnormalised = weight * th.exp(scores)
        alpha = unnormalised / unnormalised.sum(dim=-1, keepdim=True).clamp_min(NEIGHBOUR_SUM_MIN)
        return (alpha @ v).transpose(1, 2).reshape(batch, -1, self.n_heads * self.head_size)
