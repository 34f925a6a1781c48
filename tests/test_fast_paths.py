"""Every fast path of the policies against its plain-PyTorch reference, with one harness
(:data:`sb3_multisoc.policies.fast_paths.FAST_PATHS`): values and gradients in float32 and float64 on cases with
their edge cases, ``gradcheck``, and that the fast path is the one that runs where it applies."""

from __future__ import annotations

import inspect
from collections.abc import Callable

import pytest
import torch as th
from torch import nn

from sb3_multisoc.policies import kernels, rnn
from sb3_multisoc.policies.fast_paths import FAST_PATHS, FastPath

#: (arguments of the function, the tensors whose gradients are compared, names of the compared values)
Case = tuple[tuple, list[th.Tensor], list[str]]


def attention_pool_case(dtype: th.dtype, batch: int = 23, n_nodes: int = 7, size: int = 12, n_heads: int = 3,
                        n_rows: int = 4, smooth: bool = False) -> Case:
    generator = th.Generator().manual_seed(0)
    nodes = th.randn(batch, n_nodes, size, generator=generator, dtype=dtype, requires_grad=True)
    queries = th.randn(n_heads, n_rows, batch, size, generator=generator, dtype=dtype, requires_grad=True)
    visible = th.rand(batch, n_rows, n_nodes, generator=generator) > 0.4
    visible[:3] = False  # rows that see nothing: zeros
    visible[3:6] = True
    visible[6, :, 1:] = False  # rows that see one node only
    return (nodes, queries, visible), [nodes, queries], ["pooled", "grad nodes", "grad queries"]


def neighbour_attention_case(dtype: th.dtype, batch: int = 29, n_candidates: int = 4, n_heads: int = 3,
                             head_size: int = 5, smooth: bool = False) -> Case:
    generator = th.Generator().manual_seed(1)
    queries = th.randn(batch, n_heads, head_size, generator=generator, dtype=dtype, requires_grad=True)
    keys_values = th.randn(batch, n_candidates, 2, n_heads, head_size, generator=generator, dtype=dtype,
                           requires_grad=True)
    # straight-through edge weights are exactly 0 or 1 forward; also test other positive weights
    weights = (th.rand(batch, n_candidates, generator=generator) > 0.4).to(dtype)
    weights[:3] = 0.0  # no neighbour at all: zeros out, the clamped denominator
    weights[3:6] = 1.0
    weights[6] = th.tensor([0.5, 2.0, 0.0, 1.5][:n_candidates], dtype=dtype)
    weights[7, 0] = -1.0  # a negative weight is masked as a zero one is
    if smooth:  # away from the kinks, where finite differences do not apply (the comparison covers them)
        weights = weights.abs() + 0.3
    weights.requires_grad_()
    return ((queries, keys_values, weights), [queries, keys_values, weights],
            ["out", "grad queries", "grad keys/values", "grad weights"])


def gru_sequence_case(dtype: th.dtype, n_steps: int = 7, batch: int = 5, smooth: bool = False) -> Case:
    th.manual_seed(0)
    gru = nn.GRU(6, 4).to(dtype)
    x = th.randn(n_steps, batch, 6, dtype=dtype, requires_grad=True)
    h0 = th.randn(1, batch, 4, dtype=dtype, requires_grad=True)
    return ((gru, x, h0), [x, h0, *gru.parameters()],
            ["outputs", "last", "grad x", "grad h0", *(f"grad {n}" for n, _ in gru.named_parameters())])


#: per fast path: its cases (keyword arguments of its case function), the first the default
CASES: dict[str, tuple[Callable[..., Case], list[dict]]] = {
    "attention_pool": (attention_pool_case, [{}, {"batch": 8, "n_nodes": 1, "n_rows": 1}]),
    "neighbour_attention": (neighbour_attention_case, [{}, {"batch": 9, "n_candidates": 1}]),
    "gru_sequence": (gru_sequence_case, [{}, {"n_steps": 1, "batch": 3}, {"n_steps": 50, "batch": 2}]),
}
#: the small cases of gradcheck
GRADCHECK = {
    "attention_pool": {"batch": 8, "n_nodes": 4, "size": 3, "n_heads": 2, "n_rows": 2},
    "neighbour_attention": {"batch": 9, "n_candidates": 3, "n_heads": 2, "head_size": 3, "smooth": True},
    "gru_sequence": {"n_steps": 4, "batch": 2},
}
PATHS = {path.name: path for path in FAST_PATHS}


def _outputs(result: object) -> tuple[th.Tensor, ...]:
    return result if isinstance(result, tuple) else (result,)


def values_and_gradients(fn: Callable[..., object], case: Case) -> list[th.Tensor]:
    """``fn``'s outputs and the gradients of a fixed weighting of them for the case's tensors."""
    args, inputs, _ = case
    outputs = _outputs(fn(*args))
    loss = sum((out * th.cos(th.arange(out.numel(), dtype=out.dtype)).view_as(out)).sum() for out in outputs)
    return [out.detach() for out in outputs] + list(th.autograd.grad(loss, inputs))


def test_every_fast_path_has_its_cases_and_its_reference_beside_it() -> None:
    assert set(PATHS) == set(CASES) == set(GRADCHECK)
    for path in FAST_PATHS:
        assert inspect.signature(path.fast).parameters.keys() == inspect.signature(path.reference).parameters.keys()
    # a public function of the kernels' modules is a fast path, a reference, or a switch
    for module in (kernels, rnn):
        public = {n for n, f in vars(module).items() if inspect.isfunction(f) and not n.startswith("_")
                  and f.__module__ == module.__name__}
        covered = {p.name for p in FAST_PATHS} | {p.reference.__name__ for p in FAST_PATHS}
        assert public - covered <= {"kernels_enabled", "serial_kernels", "gru_sequence_applies"}, public - covered


@pytest.mark.parametrize("dtype", [th.float32, th.float64])
@pytest.mark.parametrize(("name", "index"), [(n, i) for n, (_, cases) in CASES.items() for i in range(len(cases))])
def test_fast_path_equals_its_reference(name: str, index: int, dtype: th.dtype) -> None:
    path: FastPath = PATHS[name]
    make, cases = CASES[name]
    case = make(dtype, **cases[index])
    got = values_and_gradients(path.fast, case)
    expected = values_and_gradients(path.reference, make(dtype, **cases[index]))
    tolerance = {"rtol": 2e-5, "atol": 2e-5} if dtype == th.float32 else {"rtol": 1e-10, "atol": 1e-10}
    for label, a, b in zip(case[2], got, expected, strict=True):
        th.testing.assert_close(a, b, **tolerance, msg=f"{name}: {label}")
    if name == "attention_pool" and index == 0:
        assert got[0][:, :, :3].abs().max() == 0.0, "a row that sees nothing pools zeros"
    if name == "neighbour_attention" and index == 0:
        assert got[0][:3].abs().max() == 0.0, "no neighbour: zero output"


@pytest.mark.parametrize("name", list(GRADCHECK))
def test_fast_path_passes_gradcheck(name: str) -> None:
    make, _ = CASES[name]
    args, inputs, _ = make(th.float64, **GRADCHECK[name])
    tensors = [a for a in args if isinstance(a, th.Tensor) and a.requires_grad]
    others = {i: a for i, a in enumerate(args) if not (isinstance(a, th.Tensor) and a.requires_grad)}

    def call(*grad_args: th.Tensor) -> tuple[th.Tensor, ...]:
        values = iter(grad_args)
        return _outputs(PATHS[name].fast(*(others[i] if i in others else next(values) for i in range(len(args)))))

    assert th.autograd.gradcheck(call, tuple(tensors))


def test_a_gru_output_left_out_of_the_loss_gets_no_gradient_it_should_not() -> None:
    gru, x, h0 = gru_sequence_case(th.float64, n_steps=4, batch=2)[0]
    out, _ = rnn.gru_sequence(gru, x, h0)
    assert th.autograd.grad(out.sum(), x)[0].abs().sum() > 0
    _, last = rnn.gru_sequence(gru, x, h0)
    th.testing.assert_close(th.autograd.grad(last.sum(), x)[0], th.autograd.grad(gru(x, h0)[1].sum(), x)[0])


@pytest.mark.parametrize(("name", "autograd_function"), [("attention_pool", kernels._AttentionPool),
                                                         ("neighbour_attention", kernels._NeighbourAttention)])
def test_the_kernel_is_the_one_used_on_cpu(name: str, autograd_function: type, monkeypatch) -> None:
    calls = []
    original = autograd_function.apply
    monkeypatch.setattr(autograd_function, "apply", lambda *a: calls.append(1) or original(*a))
    make, _ = CASES[name]
    PATHS[name].fast(*make(th.float32)[0])
    assert calls == [1]
    monkeypatch.setenv("SB3_MULTISOC_KERNELS", "0")
    PATHS[name].fast(*make(th.float32)[0])
    assert calls == [1], "SB3_MULTISOC_KERNELS=0 must take the PyTorch path"
