"""The batch-invariant evaluation forward (sb3_multisoc.policies.invariant): a row's actions depend on that row
alone, and its kernels compute what PyTorch computes (to rounding)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
import torch.nn.functional as F

from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import ModelController, load_model, make_controller_factory, shipped_models
from sb3_multisoc.policies.invariant import BatchInvariantMode, batch_invariant

SHIPPED = sorted(shipped_models())


def _observations(model, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """``n`` observations of the model's space with realistic masks (the ego slot filled, others at random)."""
    space = model.observation_space
    obs = {key: rng.normal(size=(n, *space[key].shape)).astype(np.float32) for key in space.spaces}
    obs["node_mask"] = (rng.random(obs["node_mask"].shape) < 0.6).astype(np.float32)
    obs["node_mask"][:, 0] = 1.0
    obs["visibility"] = (rng.random(obs["visibility"].shape) < 0.7).astype(np.float32)
    return obs


@pytest.mark.parametrize("kernels", ["on", "off"])
@pytest.mark.parametrize("name", SHIPPED)
def test_a_rows_action_does_not_depend_on_the_batch(name, kernels, monkeypatch):
    """Every shipped model: the actions and recurrent states of a row are the same bit for bit in batches of 1,
    2, 7, 33 and 200 rows, at any position, beside any other rows, and with one or two threads; with the fused
    kernels and with their PyTorch formulation (``SB3_MULTISOC_KERNELS=0``, the CUDA one)."""
    monkeypatch.setenv("SB3_MULTISOC_KERNELS", "1" if kernels == "on" else "0")
    model = load_model(shipped_models()[name])
    controller = ModelController(model)
    rng = np.random.default_rng(7)
    n = 200
    obs = _observations(model, n, rng)
    n_layers, _, hidden = model.policy.lstm_hidden_state_shape
    hidden_states = rng.normal(size=(n_layers, n, hidden)).astype(np.float32)
    starts = rng.random(n) < 0.2

    def run(index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        batch = {key: value[index] for key, value in obs.items()}
        state = (hidden_states[:, index], hidden_states[:, index])
        actions, new_state = controller._predict(batch, state=state, episode_start=starts[index])
        return actions, new_state[0]

    reference_actions, reference_states = run(np.arange(n))
    threads = th.get_num_threads()
    try:
        for n_threads in (1, 2):
            th.set_num_threads(n_threads)
            for size in (1, 2, 7, 33, n):
                index = rng.permutation(n)[:size]
                actions, states = run(index)
                np.testing.assert_array_equal(actions, reference_actions[index], err_msg=f"{size} rows")
                np.testing.assert_array_equal(states, reference_states[:, index], err_msg=f"{size} rows")
    finally:
        th.set_num_threads(threads)


def test_the_invariant_forward_is_the_models_forward_to_rounding():
    name = "multisoc_r5h20"
    model = load_model(shipped_models()[name])
    rng = np.random.default_rng(3)
    obs = _observations(model, 64, rng)
    starts = np.ones(64, dtype=bool)
    plain, _ = model.predict(obs, state=None, episode_start=starts, deterministic=True)
    invariant, _ = ModelController(model)._predict(obs, state=None, episode_start=starts)
    np.testing.assert_allclose(invariant, plain, atol=1e-4)
    off, _ = ModelController(model, batch_invariant=False)._predict(obs, state=None, episode_start=starts)
    np.testing.assert_array_equal(off, plain)


def _close(actual: th.Tensor, expected: th.Tensor) -> None:
    assert actual.shape == expected.shape and actual.dtype == expected.dtype
    th.testing.assert_close(actual, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("dtype", [th.float32, th.float64])
def test_each_kernel_computes_what_pytorch_computes(dtype):
    gen = th.Generator().manual_seed(0)

    def randn(*shape: int) -> th.Tensor:
        return th.randn(*shape, generator=gen, dtype=dtype)

    x, w, b = randn(5, 3, 7), randn(4, 7), randn(4)
    cases = {
        "linear": lambda: F.linear(x, w, b),
        "linear without bias": lambda: F.linear(x, w),
        "matmul shared": lambda: x @ randn(7, 2),
        "matmul broadcast": lambda: th.matmul(randn(2, 1, 3, 4), randn(5, 4, 6)),
        "matmul vector": lambda: th.matmul(randn(3, 4), randn(4)),
        "vector matmul": lambda: th.matmul(randn(4), randn(2, 4, 3)),
        "bmm": lambda: th.bmm(randn(3, 2, 4), randn(3, 4, 5)),
        "softmax": lambda: th.softmax(x, dim=1),
        "functional softmax": lambda: F.softmax(x, dim=-1),
        "sum": lambda: x.sum(dim=(0, 2), keepdim=True),
        "sum all": lambda: th.sum(x),
        "mean": lambda: x.mean(dim=1),
        "tanh": lambda: th.tanh(x),
        "sigmoid": lambda: x.sigmoid(),
        "exp": lambda: x.exp(),
        "einsum contraction": lambda: th.einsum("hrbc,bjc->brhj", randn(2, 3, 4, 5), randn(4, 6, 5)),
        "einsum batched": lambda: th.einsum("brhj,bjc->hrbc", randn(4, 3, 2, 6), randn(4, 6, 5)),
        "einsum outer": lambda: th.einsum("i,j->ij", randn(3), randn(4)),
    }
    for name, case in cases.items():
        gen.manual_seed(1)
        expected = case()
        gen.manual_seed(1)
        with batch_invariant():
            actual = case()
        try:
            _close(actual, expected)
        except AssertionError as error:
            raise AssertionError(f"{name}: {error}") from None


@pytest.mark.parametrize("rnn", ["gru", "lstm"])
def test_the_recurrent_layers_compute_what_pytorch_computes(rnn):
    th.manual_seed(0)
    layer = (th.nn.GRU if rnn == "gru" else th.nn.LSTM)(6, 5)
    x = th.randn(3, 4, 6)
    h = th.randn(1, 4, 5)
    state = h if rnn == "gru" else (h, th.randn(1, 4, 5))
    with th.no_grad():
        expected = layer(x, state)
        with batch_invariant():
            actual = layer(x, state)
    _close(actual[0], expected[0])
    for got, want in zip(actual[1] if rnn == "lstm" else [actual[1]], expected[1] if rnn == "lstm" else [expected[1]],
                         strict=True):
        _close(got, want)


def test_an_operation_without_a_kernel_is_refused_by_name():
    with batch_invariant(), pytest.raises(NotImplementedError, match="baddbmm has no batch-invariant kernel"):
        th.baddbmm(th.ones(2, 2, 4), th.ones(2, 2, 3), th.ones(2, 3, 4))
    with batch_invariant(), pytest.raises(NotImplementedError, match="needs an explicit output"):
        th.einsum("ij,jk", th.ones(2, 3), th.ones(3, 4))
    with batch_invariant(), pytest.raises(NotImplementedError, match="layer_norm"):
        F.layer_norm(th.ones(2, 3), (3,))


def test_a_changed_weight_is_seen_by_a_reused_mode():
    layer = th.nn.Linear(3, 2)
    x = th.ones(1, 3)
    mode = BatchInvariantMode()
    with batch_invariant(mode):
        before = layer(x)
    with th.no_grad():
        layer.weight.add_(1.0)
    with batch_invariant(mode):
        after = layer(x)
    _close(after, layer(x).detach())
    assert not th.equal(before, after)


def test_a_shipped_models_episodes_are_the_same_for_any_batch_size_and_worker_count():
    """The evaluation's own paths: the per-episode one (batch size 1), batched engines of 3 and 8 copies, and two
    workers give the same outcome, length and metrics for every robot of every episode."""
    factory = make_controller_factory("multisoc_r5h20")
    runs = {
        "per-episode": evaluate(factory, "R5H20", n_episodes=6, seed=1000, batch_size=1),
        "batch 3": evaluate(factory, "R5H20", n_episodes=6, seed=1000, batch_size=3),
        "batch 8, 2 workers": evaluate(factory, "R5H20", n_episodes=6, seed=1000, batch_size=8, n_workers=2),
    }
    reference = runs.pop("per-episode")
    for name, result in runs.items():
        assert result.outcome_rows() == reference.outcome_rows(), name
        assert result.metrics == reference.metrics, name


#: compared bit for bit (or against a committed fixture): rerun under other CPU kernels by .ci/run
pytestmark = pytest.mark.exact
