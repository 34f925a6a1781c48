"""A batch-invariant forward pass for evaluation: a row's actions never depend on the rows beside it.

PyTorch's CPU matrix products pick their kernel by shape (a single row goes through a matrix-vector product, a
few rows through another kernel than many), and its vectorised transcendental functions compute the tail of an
array with scalar code. Both round differently by an ulp, so the same observation gives slightly different actions
in a batch of 1, 7 or 256 rows, and once in a while a robot that reached its goal in a serial evaluation times
out in a batched one. :class:`BatchInvariantMode` reroutes, for the duration of a forward pass, every PyTorch
operation whose rounding can depend on the batch to a numba kernel that computes each output row on its own, in
a fixed order (float64 accumulation, no fast-math reassociation), so that a row's result is a function of that
row alone: the same whatever the batch size, the row's position in it, the other rows, or the thread count.

The operations that stay with PyTorch round exactly (IEEE addition, multiplication, division, comparisons,
copies and indexing) and so cannot depend on the batch. Any other operation that could round differently and has
no kernel here (``einsum``, convolutions, layer norms, ...) is refused with a ``NotImplementedError`` naming it,
so that a new layer cannot silently break the guarantee (add a kernel for it here).

Scope: inference on CPU tensors (no autograd); a CUDA model is evaluated with PyTorch's own kernels. The results
are the same on any machine only as far as the C library's ``tanh``/``exp`` agree; across CPUs, figures agree
within sampling noise, not bit for bit. Used by :class:`~sb3_multisoc.evaluation.ModelController`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numba
import numpy as np
import torch as th
import torch.nn.functional as F
from torch.overrides import TorchFunctionMode

from . import kernels
from .layers import own_size_buckets

__all__ = ["BatchInvariantMode", "batch_invariant"]


# ----------------------------------------------------------------------------------------------- numba kernels
# No fastmath anywhere: reassociation (or fused multiply-adds) would let LLVM reorder or round the sums by the
# vector width. Products accumulate in the tensors' dtype, in order over the inner dimension. Each iteration of
# the outer loop is one output row, computed by the same code whatever the batch. Serial builds: one build for any
# thread count, and no OpenMP runtime in a process that later forks its evaluation workers (GNU OpenMP forbids it).
@numba.njit(cache=True, inline="always")
def _accumulate_rows(x, m0, n_block, wt, acc):  # pragma: no cover - compiled
    # acc[i] = sum over k, in order, of x[m0 + i, k] * wt[k] (accumulated in acc's dtype); rows are blocked only
    # to share the loads of wt[k]: every row's own sums are the same whatever the blocking
    n_in, n_out = wt.shape
    acc[:n_block] = 0.0
    if n_block == 4:
        for k in range(n_in):
            x0, x1, x2, x3 = x[m0, k], x[m0 + 1, k], x[m0 + 2, k], x[m0 + 3, k]
            for n in range(n_out):
                w = wt[k, n]
                acc[0, n] += x0 * w
                acc[1, n] += x1 * w
                acc[2, n] += x2 * w
                acc[3, n] += x3 * w
    else:
        for i in range(n_block):
            for k in range(n_in):
                xk = x[m0 + i, k]
                for n in range(n_out):
                    acc[i, n] += xk * wt[k, n]


@numba.njit(cache=True)
def _rows_times_matrix(x, wt, bias, out):  # pragma: no cover - compiled
    # out[m] = x[m] @ wt (+ bias): x (M, K), wt (K, N), bias (N,) or (0,), out (M, N)
    n_rows = x.shape[0]
    n_out = wt.shape[1]
    has_bias = bias.shape[0] == n_out
    acc = np.empty((4, n_out), dtype=out.dtype)
    for m0 in range(0, n_rows, 4):
        n_block = min(4, n_rows - m0)
        _accumulate_rows(x, m0, n_block, wt, acc)
        for i in range(n_block):
            for n in range(n_out):
                out[m0 + i, n] = acc[i, n] + bias[n] if has_bias else acc[i, n]


@numba.njit(cache=True)
def _batched_matmul(a, b, out):  # pragma: no cover - compiled
    # out[i, m] = a[i, m] @ b[i]: a (I, M, K), b (I, K, N), out (I, M, N)
    n_batch, n_rows = a.shape[0], a.shape[1]
    acc = np.empty((4, b.shape[2]), dtype=out.dtype)
    for i in range(n_batch):
        for m0 in range(0, n_rows, 4):
            n_block = min(4, n_rows - m0)
            _accumulate_rows(a[i], m0, n_block, b[i], acc)
            out[i, m0:m0 + n_block] = acc[:n_block]


@numba.njit(cache=True)
def _softmax_rows(x, out):  # pragma: no cover - compiled
    n_rows, length = x.shape
    for r in range(n_rows):
        best = -np.inf
        for j in range(length):
            best = max(best, np.float64(x[r, j]))
        total = 0.0
        for j in range(length):
            total += np.exp(np.float64(x[r, j]) - best)
        for j in range(length):
            out[r, j] = np.exp(np.float64(x[r, j]) - best) / total


@numba.njit(cache=True)
def _sum_rows(x, out):  # pragma: no cover - compiled
    n_rows, length = x.shape
    for r in range(n_rows):
        total = 0.0
        for j in range(length):
            total += np.float64(x[r, j])
        out[r] = total


@numba.njit(cache=True)
def _elementwise(x, out, which):  # pragma: no cover - compiled
    # which: 0 tanh, 1 sigmoid, 2 exp; computed in float64, rounded once
    for i in range(x.shape[0]):
        value = np.float64(x[i])
        if which == 0:
            out[i] = np.tanh(value)
        elif which == 1:
            out[i] = 1.0 / (1.0 + np.exp(-value))
        else:
            out[i] = np.exp(value)


_TANH, _SIGMOID, _EXP = 0, 1, 2


# ------------------------------------------------------------------------------------------ tensor wrappers
def _array(tensor: th.Tensor) -> np.ndarray:
    if tensor.device.type != "cpu":
        raise NotImplementedError(f"the batch-invariant forward runs on CPU tensors, not {tensor.device}")
    if tensor.dtype not in (th.float32, th.float64):
        raise NotImplementedError(f"the batch-invariant forward computes float32/float64 tensors, not {tensor.dtype}")
    return np.ascontiguousarray(tensor.detach().numpy())


def _rows_product(x: th.Tensor, wt: np.ndarray, bias: th.Tensor | None) -> th.Tensor:
    """``x @ wt (+ bias)`` for x (..., K) and wt (K, N), row by row."""
    rows = _array(x.reshape(-1, x.shape[-1]))
    out = np.empty((rows.shape[0], wt.shape[1]), dtype=rows.dtype)
    bias_array = np.zeros(0, dtype=rows.dtype) if bias is None else _array(bias).astype(rows.dtype, copy=False)
    _rows_times_matrix(rows, wt.astype(rows.dtype, copy=False), bias_array, out)
    return th.from_numpy(out).reshape(*x.shape[:-1], wt.shape[1])


def _matmul(a: th.Tensor, b: th.Tensor) -> th.Tensor:
    """``torch.matmul``'s semantics (1-D operands, broadcast batch dimensions), row by row."""
    if a.dim() == 0 or b.dim() == 0:
        raise ValueError("matmul of a 0-d tensor")
    squeeze_first, squeeze_last = a.dim() == 1, b.dim() == 1
    if squeeze_first:
        a = a.unsqueeze(0)
    if squeeze_last:
        b = b.unsqueeze(-1)
    dtype = th.promote_types(a.dtype, b.dtype)
    a, b = a.to(dtype), b.to(dtype)
    if b.dim() == 2:  # one right operand for every row of a
        out = _rows_product(a, _array(b), None)
    else:
        batch = th.broadcast_shapes(a.shape[:-2], b.shape[:-2])
        left = _array(a.expand(*batch, *a.shape[-2:]).reshape(-1, *a.shape[-2:]))
        right = _array(b.expand(*batch, *b.shape[-2:]).reshape(-1, *b.shape[-2:]))
        result = np.empty((left.shape[0], left.shape[1], right.shape[2]), dtype=left.dtype)
        _batched_matmul(left, right, result)
        out = th.from_numpy(result).reshape(*batch, a.shape[-2], b.shape[-1])
    if squeeze_first:
        out = out.squeeze(-2)
    if squeeze_last:
        out = out.squeeze(-1)
    return out


def _einsum(equation: str, *operands: Any) -> th.Tensor:
    """``torch.einsum`` without ellipses: the operands broadcast to one product (exact, one rounding per factor
    pair), summed row by row over the contracted letters in a fixed order."""
    if len(operands) == 1 and isinstance(operands[0], (list, tuple)):
        operands = tuple(operands[0])
    equation = equation.replace(" ", "")
    if "..." in equation or "->" not in equation:
        raise NotImplementedError(f"einsum {equation!r}: the batch-invariant einsum needs an explicit output and no "
                                  "ellipsis")
    inputs, output = equation.split("->")
    terms = inputs.split(",")
    if len(terms) != len(operands) or any(len(t) != o.dim() or len(set(t)) != len(t) for t, o in
                                          zip(terms, operands, strict=False)):
        raise NotImplementedError(f"einsum {equation!r}: repeated letters or operands of other ranks")
    contracted = sorted(set("".join(terms)) - set(output))
    order = list(output) + contracted
    product = None
    for term, operand in zip(terms, operands, strict=True):
        aligned = operand.permute(*[term.index(c) for c in order if c in term])
        shape = [operand.shape[term.index(c)] if c in term else 1 for c in order]
        aligned = aligned.reshape(shape)
        product = aligned if product is None else product * aligned
    assert product is not None
    sizes = {c: max(operand.shape[t.index(c)] for t, operand in zip(terms, operands, strict=True) if c in t)
             for c in order}
    product = product.expand(*[sizes[c] for c in order])
    if not contracted:
        return product.clone()
    flat = product.reshape(*[sizes[c] for c in output], -1)
    return _reduce_sum(flat, dim=-1)


def _dims(x: th.Tensor, dim: int | Sequence[int] | None) -> list[int]:
    if dim is None:
        return list(range(x.dim()))
    dims = [dim] if isinstance(dim, int) else list(dim)
    return sorted({d % max(x.dim(), 1) for d in dims})


def _reduce_sum(x: th.Tensor, dim: Any = None, keepdim: bool = False, mean: bool = False) -> th.Tensor:
    dims = _dims(x, dim)
    kept = [d for d in range(x.dim()) if d not in dims]
    moved = x.permute(*kept, *dims) if x.dim() else x.reshape(1)
    kept_shape = [x.shape[d] for d in kept]
    length = int(np.prod([x.shape[d] for d in dims])) if x.dim() else 1
    rows = _array(moved.reshape(-1, length))
    out = np.empty(rows.shape[0], dtype=np.float64)
    _sum_rows(rows, out)
    if mean:
        out = out / length
    result = th.from_numpy(out.astype(rows.dtype)).reshape(kept_shape)
    if keepdim:
        for d in dims:
            result = result.unsqueeze(d)
    return result


def _softmax(x: th.Tensor, dim: int | None, dtype: th.dtype | None = None) -> th.Tensor:
    if dim is None:
        raise NotImplementedError("softmax without dim under the batch-invariant forward")
    if dtype is not None:
        x = x.to(dtype)
    moved = x.movedim(dim, -1)
    rows = _array(moved.reshape(-1, moved.shape[-1]))
    out = np.empty_like(rows)
    _softmax_rows(rows, out)
    return th.from_numpy(out).reshape(moved.shape).movedim(-1, dim)


def _pointwise(x: th.Tensor, which: int) -> th.Tensor:
    flat = _array(x.reshape(-1))
    out = np.empty_like(flat)
    _elementwise(flat, out, which)
    return th.from_numpy(out).reshape(x.shape)


def _rnn_weights(params: Sequence[th.Tensor], has_biases: bool, num_layers: int, bidirectional: bool,
                 name: str) -> tuple[th.Tensor, th.Tensor, th.Tensor | None, th.Tensor | None]:
    if num_layers != 1 or bidirectional:
        raise NotImplementedError(f"the batch-invariant {name} covers one unidirectional layer, not "
                                  f"num_layers={num_layers}, bidirectional={bidirectional}")
    if has_biases:
        w_ih, w_hh, b_ih, b_hh = params
        return w_ih, w_hh, b_ih, b_hh
    w_ih, w_hh = params
    return w_ih, w_hh, None, None


# -------------------------------------------------------------------------------------------------- the mode
class BatchInvariantMode(TorchFunctionMode):
    """Within the mode, every operation whose rounding could depend on the batch is computed row by row (see the
    module docstring). Inference only: the results carry no gradient.

    One instance may be entered many times (a controller keeps one): it caches the transposed weight matrices
    of its linear layers, keyed by the tensor and its version counter, so that a changed weight is seen.
    """

    #: operations refused for want of a batch-invariant kernel (their rounding may depend on the batch)
    REFUSED = frozenset(f for f in (
        getattr(th, "baddbmm", None), getattr(th, "addmm", None),
        getattr(th, "addbmm", None), getattr(th, "logsumexp", None), getattr(th, "log_softmax", None),
        getattr(th.Tensor, "log_softmax", None), F.log_softmax, getattr(th, "cumsum", None),
        getattr(th.Tensor, "cumsum", None), getattr(th, "prod", None), getattr(th.Tensor, "prod", None),
        getattr(th, "norm", None), getattr(th.Tensor, "norm", None), getattr(th, "var", None),
        getattr(th.Tensor, "var", None), getattr(th, "std", None), getattr(th.Tensor, "std", None),
        F.conv1d, F.conv2d, F.layer_norm, F.batch_norm, F.group_norm, F.gelu, F.silu, F.elu, F.softplus,
        F.scaled_dot_product_attention, F.multi_head_attention_forward, getattr(th, "log", None),
        getattr(th.Tensor, "log", None), getattr(th, "erf", None), getattr(th, "rnn_tanh", None),
        getattr(th, "rnn_relu", None), getattr(th, "tensordot", None), getattr(th, "dot", None),
        getattr(th.Tensor, "dot", None), getattr(th, "mv", None), getattr(th.Tensor, "mv", None),
    ) if f is not None)

    def __init__(self) -> None:
        super().__init__()
        self._transposed: dict[tuple[int, int, int], tuple[th.Tensor, np.ndarray]] = {}
        matmul = (th.matmul, th.Tensor.matmul, th.Tensor.__matmul__, th.mm, th.Tensor.mm, th.bmm, th.Tensor.bmm)
        self._handlers: dict[Any, Callable[..., Any]] = {
            F.linear: self._linear,
            **dict.fromkeys(matmul, _matmul),
            th.Tensor.__rmatmul__: lambda a, b: _matmul(b, a),
            **dict.fromkeys((th.softmax, th.Tensor.softmax), self._softmax),
            F.softmax: self._functional_softmax,
            **dict.fromkeys((th.sum, th.Tensor.sum), self._sum),
            **dict.fromkeys((th.mean, th.Tensor.mean), self._mean),
            **dict.fromkeys((th.tanh, th.Tensor.tanh, F.tanh), lambda x: self._pointwise(x, _TANH)),
            **dict.fromkeys((th.sigmoid, th.Tensor.sigmoid, F.sigmoid), lambda x: self._pointwise(x, _SIGMOID)),
            **dict.fromkeys((th.exp, th.Tensor.exp), lambda x: self._pointwise(x, _EXP)),
            th.einsum: _einsum,
            th.gru: self._gru,
            th.lstm: self._lstm,
        }

    def __torch_function__(self, func: Any, types: Any, args: Sequence[Any] = (),
                           kwargs: dict[str, Any] | None = None) -> Any:
        kwargs = kwargs or {}
        handler = self._handlers.get(func)
        if handler is not None:
            return handler(*args, **kwargs)
        if func in self.REFUSED:
            name = getattr(func, "__qualname__", getattr(func, "__name__", repr(func)))
            raise NotImplementedError(f"{name} has no batch-invariant kernel (sb3_multisoc.policies.invariant); "
                                      "add one there, or evaluate with batch_invariant=False")
        return func(*args, **kwargs)

    # ---------------------------------------------------------------------------------------- handlers
    def _weight_t(self, weight: th.Tensor) -> np.ndarray:
        key = (id(weight), weight._version, weight.data_ptr())
        cached = self._transposed.get(key)
        if cached is None:
            if len(self._transposed) > 512:
                self._transposed.clear()
            # the tensor is kept with its array so that its id is not reused while cached
            cached = (weight, np.ascontiguousarray(_array(weight).T))
            self._transposed[key] = cached
        return cached[1]

    def _linear(self, input: th.Tensor, weight: th.Tensor, bias: th.Tensor | None = None) -> th.Tensor:
        if not _floating(input):
            return F.linear(input, weight, bias)
        return _rows_product(input, self._weight_t(weight).astype(_numpy_dtype(input), copy=False), bias)

    @staticmethod
    def _softmax(input: th.Tensor, dim: int | None = None, dtype: th.dtype | None = None, **_: Any) -> th.Tensor:
        return _softmax(input, dim, dtype)

    @staticmethod
    def _functional_softmax(input: th.Tensor, dim: int | None = None, _stacklevel: int = 3,
                            dtype: th.dtype | None = None) -> th.Tensor:
        return _softmax(input, dim, dtype)

    @staticmethod
    def _sum(input: th.Tensor, dim: Any = None, keepdim: bool = False, *, dtype: th.dtype | None = None) -> Any:
        if not _floating(input) or dtype is not None:  # integer and boolean sums are exact
            return th.sum(input, dim=dim, keepdim=keepdim, dtype=dtype) if dim is not None else th.sum(input,
                                                                                                       dtype=dtype)
        return _reduce_sum(input, dim, keepdim)

    @staticmethod
    def _mean(input: th.Tensor, dim: Any = None, keepdim: bool = False, *, dtype: th.dtype | None = None) -> Any:
        if dtype is not None:
            input = input.to(dtype)
        return _reduce_sum(input, dim, keepdim, mean=True)

    @staticmethod
    def _pointwise(input: th.Tensor, which: int) -> th.Tensor:
        return _pointwise(input, which) if _floating(input) else (th.tanh, th.sigmoid, th.exp)[which](input)

    def _gru(self, input: th.Tensor, hx: th.Tensor, params: Sequence[th.Tensor], has_biases: bool, num_layers: int,
             dropout: float, train: bool, bidirectional: bool, batch_first: bool) -> tuple[th.Tensor, th.Tensor]:
        w_ih, w_hh, b_ih, b_hh = _rnn_weights(params, has_biases, num_layers, bidirectional, "GRU")
        sequence = input.transpose(0, 1) if batch_first else input
        h = hx[0]
        outputs = []
        for x in sequence:
            gi = self._linear(x, w_ih, b_ih)
            gh = self._linear(h, w_hh, b_hh)
            i_r, i_z, i_n = gi.chunk(3, dim=-1)
            h_r, h_z, h_n = gh.chunk(3, dim=-1)
            reset = _pointwise(i_r + h_r, _SIGMOID)
            update = _pointwise(i_z + h_z, _SIGMOID)
            new = _pointwise(i_n + reset * h_n, _TANH)
            h = (1.0 - update) * new + update * h
            outputs.append(h)
        output = th.stack(outputs)
        return (output.transpose(0, 1) if batch_first else output), h.unsqueeze(0)

    def _lstm(self, input: th.Tensor, hx: Sequence[th.Tensor], params: Sequence[th.Tensor], has_biases: bool,
              num_layers: int, dropout: float, train: bool, bidirectional: bool,
              batch_first: bool) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        w_ih, w_hh, b_ih, b_hh = _rnn_weights(params, has_biases, num_layers, bidirectional, "LSTM")
        if w_hh.shape[1] != w_ih.shape[0] // 4:
            raise NotImplementedError("the batch-invariant LSTM does not cover projections (proj_size)")
        sequence = input.transpose(0, 1) if batch_first else input
        h, c = hx[0][0], hx[1][0]
        outputs = []
        for x in sequence:
            gates = self._linear(x, w_ih, b_ih) + self._linear(h, w_hh, b_hh)
            i, f, g, o = gates.chunk(4, dim=-1)
            c = _pointwise(f, _SIGMOID) * c + _pointwise(i, _SIGMOID) * _pointwise(g, _TANH)
            h = _pointwise(o, _SIGMOID) * _pointwise(c, _TANH)
            outputs.append(h)
        output = th.stack(outputs)
        return (output.transpose(0, 1) if batch_first else output), h.unsqueeze(0), c.unsqueeze(0)


def _floating(tensor: Any) -> bool:
    return isinstance(tensor, th.Tensor) and tensor.dtype in (th.float32, th.float64)


def _numpy_dtype(tensor: th.Tensor) -> np.dtype:
    return np.dtype(np.float32) if tensor.dtype == th.float32 else np.dtype(np.float64)


@contextlib.contextmanager
def batch_invariant(mode: BatchInvariantMode | None = None) -> Iterator[BatchInvariantMode]:
    """Run the block's PyTorch operations batch-invariantly (:class:`BatchInvariantMode`), with the fused
    attention kernels in their serial build (one build for every thread count) and every sample cut to a number of
    node slots of its own (:func:`~sb3_multisoc.policies.layers.own_size_buckets`).

    :param mode: the mode to enter (one kept by the caller reuses its weight cache); default: a new one
    """
    mode = BatchInvariantMode() if mode is None else mode
    with kernels.serial_kernels(), own_size_buckets(), th.no_grad(), mode:
        yield mode
