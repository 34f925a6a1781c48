"""Update worker processes (ParallelUpdateCallback): the serial computation, shared parameters, real learning."""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Iterator

import numpy as np
import pytest
import torch as th
from sb3_contrib import RecurrentPPO

import sb3_multisoc  # noqa: F401  (registers MultiSocPolicy)
from sb3_multisoc.policies.buffers import BatchedSequencesCallback
from sb3_multisoc.policies.parallel import (
    SEQUENCE_STEP_COST,
    ParallelUpdateCallback,
    UpdateWorkers,
    attached_workers,
    balanced_bounds,
    sequence_costs,
)
from sb3_multisoc.vec_env import make_vec_env

TINY = {"architecture": "compact", "node_size": 16, "node_hidden": 16, "gat_width": 16, "gat_hidden": 16,
        "ego_hidden": 16, "rnn_hidden": 16, "head_width": 16}


def tiny_model(seed: int = 0, policy: str = "MultiSocPolicy") -> RecurrentPPO:
    # respawn mode and a short time limit: episodes start inside sequences, so minibatches have many sequences
    env = make_vec_env("R3H4", n_copies=2, seed=seed, mode="respawn", max_steps=9)
    kwargs = TINY if policy == "MultiSocPolicy" else {"architecture": "compact"}
    return RecurrentPPO(policy, env, n_steps=24, batch_size=72, n_epochs=2, seed=seed, policy_kwargs=kwargs)


def minibatch(model: RecurrentPPO):
    model.learn(144, callback=BatchedSequencesCallback())
    return next(iter(model.rollout_buffer.get(model.batch_size)))


@contextlib.contextmanager
def attached(policy, n_workers: int = 1) -> Iterator[UpdateWorkers]:
    """Workers attached to ``policy`` within the block, stopped after it."""
    workers = UpdateWorkers(policy, n_workers)
    policy.update_workers = workers
    try:
        yield workers
    finally:
        policy.update_workers = None
        workers.close()


def loss_and_grads(policy, data, stochastic: bool = False) -> tuple[th.Tensor, th.Tensor, list[th.Tensor]]:
    """Values, log-probabilities and the gradient of a PPO-like loss that weights every output."""
    policy.optimizer.zero_grad()
    extractor = policy.features_extractor
    edges = extractor.deterministic_edges(not stochastic) if hasattr(extractor, "deterministic_edges") else (
        contextlib.nullcontext())
    with edges:
        values, log_prob, entropy = policy.evaluate_actions(
            data.observations, data.actions, data.lstm_states, data.episode_starts
        )
    loss = ((values.flatten() - data.returns) ** 2 * data.mask).mean() - (log_prob * data.advantages).mean()
    (loss - 0.01 * entropy.mean()).backward()
    return values.detach().clone(), log_prob.detach().clone(), [p.grad.clone() for p in policy.parameters()]


@pytest.mark.parametrize("n_workers", [1, 2])
@pytest.mark.parametrize("policy", ["MultiSocPolicy", "AttnGraphPolicy"])
def test_workers_compute_the_serial_values_and_gradients(n_workers: int, policy: str) -> None:
    model = tiny_model(policy=policy)
    data = minibatch(model)
    assert data.lstm_states.pi[0].shape[1] >= 2 * (n_workers + 1), "minibatch too small to be split"
    serial = loss_and_grads(model.policy, data)
    with attached(model.policy, n_workers):
        shared = loss_and_grads(model.policy, data)
    th.testing.assert_close(shared[0], serial[0], rtol=1e-5, atol=1e-6)
    th.testing.assert_close(shared[1], serial[1], rtol=1e-5, atol=1e-6)
    for (name, _), got, expected in zip(model.policy.named_parameters(), shared[2], serial[2], strict=True):
        # edge_logits.bias has an exact gradient of 0 (a per-head constant does not change a softmax over
        # nodes): compare it, like every gradient, on the scale of the largest one
        scale = max(1.0, float(expected.abs().max()))
        th.testing.assert_close(got, expected, rtol=1e-4, atol=1e-5 * scale, msg=name)


def test_workers_see_optimizer_steps_through_shared_memory() -> None:
    model = tiny_model()
    data = minibatch(model)
    with attached(model.policy, 1) as workers:
        loss_and_grads(model.policy, data)
        model.policy.optimizer.step()  # in place: the worker computes with the new parameters
        with th.no_grad():
            for param in model.policy.parameters():
                param.add_(0.01 * th.randn_like(param))
        after = loss_and_grads(model.policy, data)
        assert workers.serves(model.policy)
    serial = loss_and_grads(model.policy, data)
    th.testing.assert_close(after[0], serial[0], rtol=1e-5, atol=1e-6)
    for got, expected in zip(after[2], serial[2], strict=True):
        th.testing.assert_close(got, expected, rtol=1e-4, atol=1e-5 * max(1.0, float(expected.abs().max())))


@pytest.mark.slow
def test_gumbel_noise_is_seeded_from_the_trainer() -> None:
    model = tiny_model()
    data = minibatch(model)
    with attached(model.policy, 1):
        th.manual_seed(5)
        first = loss_and_grads(model.policy, data, stochastic=True)
        th.manual_seed(5)
        second = loss_and_grads(model.policy, data, stochastic=True)
        th.manual_seed(6)
        other = loss_and_grads(model.policy, data, stochastic=True)
    assert th.equal(first[1], second[1])
    assert all(th.equal(a, b) for a, b in zip(first[2], second[2], strict=True))
    assert not all(th.equal(a, b) for a, b in zip(first[2], other[2], strict=True))


def learn_with_workers(seed: int) -> tuple[RecurrentPPO, list[UpdateWorkers]]:
    model = tiny_model(seed)
    seen: list[UpdateWorkers] = []

    class Spy(ParallelUpdateCallback):
        def _on_rollout_end(self) -> None:
            seen.append(attached_workers(self.model.policy))

    callbacks = [BatchedSequencesCallback(), Spy(1)]
    model.learn(144, callback=callbacks)
    model.learn(144, callback=[BatchedSequencesCallback(), Spy(1)], reset_num_timesteps=False)
    return model, seen


def test_learn_with_workers_is_reproducible_and_reuses_them() -> None:
    model, seen = learn_with_workers(0)
    again, _ = learn_with_workers(0)
    untrained = tiny_model(0)
    # attached during every update, the same processes for the second learn, detached afterwards
    assert len(seen) == 2 and all(w is seen[0] for w in seen) and seen[0] is not None
    assert attached_workers(model.policy) is None
    for (name, p), q in zip(model.policy.named_parameters(), again.policy.parameters(), strict=True):
        assert th.equal(p, q), name
    assert any(not th.equal(p, r) for p, r in zip(model.policy.parameters(), untrained.policy.parameters(),
                                                  strict=True))
    seen[0].close()


def test_only_the_latest_call_can_be_backpropagated() -> None:
    model = tiny_model()
    data = minibatch(model)
    with attached(model.policy, 1):
        args = (data.observations, data.actions, data.lstm_states, data.episode_starts)
        first = model.policy.evaluate_actions(*args)[1].sum()
        second = model.policy.evaluate_actions(*args)[1].sum()
        with pytest.raises(RuntimeError, match="latest evaluate_actions"):
            first.backward()
        second.backward()


def test_small_minibatches_and_no_grad_stay_in_the_trainer() -> None:
    model = tiny_model()
    data = minibatch(model)
    with attached(model.policy, 1) as workers:
        workers._processes[0].kill()  # a call that reached the worker would now fail (it ignores SIGTERM)
        workers._processes[0].join()
        states = (data.lstm_states.pi[0][:, :3], data.lstm_states.pi[1][:, :3])
        n = 3 * (data.actions.shape[0] // data.lstm_states.pi[0].shape[1])
        obs = {k: v[:n] for k, v in data.observations.items()}
        model.policy.evaluate_actions(obs, data.actions[:n], states, data.episode_starts[:n])  # 3 sequences
        with th.no_grad():
            model.policy.evaluate_actions(data.observations, data.actions, data.lstm_states, data.episode_starts)
        with pytest.raises(RuntimeError, match="update worker"):
            model.policy.evaluate_actions(data.observations, data.actions, data.lstm_states, data.episode_starts)
        assert not workers.serves(model.policy)


def test_sequence_costs_count_real_samples_and_padded_steps() -> None:
    # 3 sequences of 4 steps; padding has no filled node slot
    node_mask = th.zeros(12, 5)
    node_mask[0:4, 0] = 1  # full sequence
    node_mask[4:5, :3] = 1  # one real step, then padding
    node_mask[8:10, 0] = 1
    costs = sequence_costs(node_mask, 3)
    th.testing.assert_close(costs, th.tensor([4.0, 1.0, 2.0], dtype=th.float64) + 4 * SEQUENCE_STEP_COST)


@pytest.mark.parametrize("seed", range(20))
def test_balanced_bounds_give_parts_of_near_equal_cost(seed: int) -> None:
    generator = np.random.default_rng(seed)
    n_items, n_parts, minimum = int(generator.integers(6, 40)), int(generator.integers(2, 4)), 2
    costs = th.tensor(generator.uniform(0.5, 20.0, n_items))
    bounds = balanced_bounds(costs, n_parts, minimum)
    assert bounds[0] == 0 and bounds[-1] == n_items and len(bounds) == n_parts + 1
    assert all(b - a >= minimum for a, b in zip(bounds[:-1], bounds[1:], strict=True))
    # every inner cut is the best of its neighbours that keep the minimum: moving it by one item does not
    # bring the running cost closer to the part's share
    cumulative = np.concatenate([[0.0], np.cumsum(costs.numpy())])
    for part, cut in enumerate(bounds[1:-1], start=1):
        target = cumulative[-1] * part / n_parts
        error = abs(cumulative[cut] - target)
        for other in (cut - 1, cut + 1):
            if bounds[part - 1] + minimum <= other <= n_items - (n_parts - part) * minimum:
                assert error <= abs(cumulative[other] - target) + 1e-9


def test_balanced_bounds_against_equal_sequence_counts() -> None:
    # one long sequence then short ones: equal counts would give the first part most of the work
    costs = th.tensor([40.0, 5, 5, 5, 5, 5, 5, 5, 5, 5])
    assert balanced_bounds(costs, 2, 2) == [0, 2, 10]
    assert balanced_bounds(th.ones(8), 2, 2) == [0, 4, 8]
    assert balanced_bounds(th.tensor([1.0, 1, 1, 100]), 2, 2) == [0, 2, 4]  # the minimum wins over balance
    with pytest.raises(ValueError, match="n_parts=3"):
        balanced_bounds(th.ones(5), 3, 2)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="n_workers=0"):
        ParallelUpdateCallback(0)
    with pytest.raises(ValueError, match="n_workers=True"):
        ParallelUpdateCallback(True)
    env = make_vec_env("R2H0", n_copies=1, seed=0)
    lstm = RecurrentPPO("MultiInputLstmPolicy", env, n_steps=8, batch_size=8)
    with pytest.raises(ValueError, match="RecurrentGraphPolicy"):
        UpdateWorkers(lstm.policy, 1)
    with pytest.raises(ValueError, match="RecurrentGraphPolicy"):
        lstm.learn(8, callback=ParallelUpdateCallback(1))


@pytest.mark.slow
def test_a_ppo_update_with_workers_equals_the_serial_update() -> None:
    """RecurrentPPO's own train(): 2 epochs x 2 minibatches, with edges and temperature as in training."""
    model = tiny_model()
    model.learn(144, callback=BatchedSequencesCallback())
    policy = model.policy
    policy.features_extractor.temperature.fill_(0.3)  # a shared buffer: the workers must see the change
    start = copy.deepcopy(policy.state_dict()), copy.deepcopy(policy.optimizer.state_dict())
    results = []
    for with_workers in (False, True):
        policy.load_state_dict(start[0])
        policy.optimizer.load_state_dict(copy.deepcopy(start[1]))  # loading keeps (and steps) its tensors
        np.random.seed(0)  # noqa: NPY002  (SB3's rollout buffer shuffles with the global generator)
        with policy.features_extractor.deterministic_edges(), (
            attached(policy, 1) if with_workers else contextlib.nullcontext()
        ):
            model.train()
        results.append([p.detach().clone() for p in policy.parameters()])
    moved = 0.0
    names = [name for name, _ in policy.named_parameters()]
    for name, serial, shared in zip(names, *results, strict=True):
        start_value = start[0][name]
        th.testing.assert_close(shared, serial, rtol=1e-4, atol=1e-6, msg=name)
        moved = max(moved, float((serial - start_value).abs().max()))
    assert moved > 1e-5, "the update did not change the parameters"
