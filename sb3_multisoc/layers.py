"""Torch building blocks of MultiSoc: the Edge-Selector and the Crowd Coordinator (one GAT layer).

Shapes: ``B`` batch, ``N`` node slots, ``R`` rows whose output is needed (only the ego row, slot 0, in the
policy), ``H`` heads. A ``visibility`` entry ``[b, i, j] = 1`` means node ``i`` sees node ``j``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch as th
from torch import nn

#: finite stand-in for -inf in masked logits (keeps fully masked padded rows NaN-free)
MASKED_LOGIT = -1e9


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
        uniform = th.rand_like(logits).clamp_(1e-10, 1.0 - 1e-7)
        logits = logits - th.log(-th.log(uniform))
    soft = th.softmax(logits / temperature, dim=dim)
    index = logits.argmax(dim=dim, keepdim=True)
    hard = th.zeros_like(logits).scatter_(dim, index, 1.0)
    return hard - soft.detach() + soft, hard


def forward_in_size_buckets(
    observations: dict[str, th.Tensor], fn: Callable[[dict[str, th.Tensor]], th.Tensor]
) -> th.Tensor:
    """Apply ``fn`` to groups of samples with similar numbers of filled node slots, each cut to its size.

    Observations fill their node slots nearest first, so a sample with ``k`` filled slots only needs the
    first ``k``; most samples fill few of them. Samples are grouped by the power of two at or above their
    last filled slot and each group is cut to that many slots, which is exact when ``fn`` is invariant to
    trailing padding (tested) and saves most of the work on padding. Samples with no filled slot at all
    (real observations always fill slot 0, the ego; these are RecurrentPPO's sequence padding, whose
    outputs are masked out of the loss) get zeros.

    :param observations: batched MultiCrowdNav observations (``node_mask`` (B, N))
    :param fn: per-sample computation on a batch of observations, returning (B', ...)
    :return: ``fn``'s outputs in the original sample order
    """
    mask = observations["node_mask"] > 0
    n_slots = mask.shape[1]
    positions = th.arange(1, n_slots + 1, device=mask.device)
    needed = (mask * positions).amax(dim=1)  # last filled slot + 1; 0 for an all-padding sample
    size = th.clamp(2 ** th.ceil(th.log2(needed.clamp_min(1).to(th.float32))).to(th.long), max=n_slots)
    # all-padding samples (RecurrentPPO pads its sequences with zero observations) get zeros, not compute
    size = th.where(needed > 0, size, th.zeros_like(size))
    sizes = [k for k in th.unique(size).tolist() if k > 0]
    if not sizes:
        return fn(_cut(observations, slice(None), 1))
    if len(sizes) == 1 and bool((size > 0).all()):
        return fn(_cut(observations, slice(None), sizes[0]))
    order, parts = [], []
    for k in sizes:
        index = (size == k).nonzero(as_tuple=True)[0]
        order.append(index)
        parts.append(fn(_cut(observations, index, k)))
    empty = (size == 0).nonzero(as_tuple=True)[0]
    if empty.numel():
        order.append(empty)
        parts.append(parts[0].new_zeros((empty.numel(), *parts[0].shape[1:])))
    return th.cat(parts)[th.argsort(th.cat(order))]


def _cut(observations: dict[str, th.Tensor], index: slice | th.Tensor, n_keep: int) -> dict[str, th.Tensor]:
    """Samples ``index`` of a batch, keeping the first ``n_keep`` node slots."""
    return {
        "ego": observations["ego"][index],
        "nodes": observations["nodes"][index, :n_keep],
        "node_mask": observations["node_mask"][index, :n_keep],
        "visibility": observations["visibility"][index, :n_keep, :n_keep],
    }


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
        scores = q @ k.transpose(-1, -2) / math.sqrt(self.head_size)  # (B, H, R, N)
        weight = adjacency.unsqueeze(1)
        scores = scores.masked_fill(weight.detach() <= 0, MASKED_LOGIT)
        scores = scores - scores.amax(dim=-1, keepdim=True).detach()
        unnormalised = weight * th.exp(scores)
        alpha = unnormalised / unnormalised.sum(dim=-1, keepdim=True).clamp_min(1e-12)
        return (alpha @ v).transpose(1, 2).reshape(batch, -1, self.n_heads * self.head_size)
