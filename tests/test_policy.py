"""MultiSocPolicy: edge selection, invariances, exact shortcuts, recurrent core, save/load and seeding."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

import sb3_multisoc
from multicrowdnav import MultiCrowdNavEnv
from sb3_multisoc.policies import MultiSocExtractor, MultiSocPolicy, count_parameters
from sb3_multisoc.policies.layers import forward_in_size_buckets
from sb3_multisoc.run.callbacks import GumbelTemperatureCallback, TorchThreadsCallback, gumbel_temperature
from sb3_multisoc.vec_env import make_vec_env


def collect_observations(env_id: str = "R4H12", n_steps: int = 12, seed: int = 0, **kwargs) -> dict[str, th.Tensor]:
    """A batch of real observations of every robot over a short random rollout."""
    env = MultiCrowdNavEnv(env_id, mode="respawn", **kwargs)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    batch = {key: [] for key in obs["robot_0"]}
    for _ in range(n_steps):
        for agent in env.agents:
            for key, value in obs[agent].items():
                batch[key].append(value)
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    return {key: th.as_tensor(np.stack(values)) for key, values in batch.items()}


def pad_slots(obs: dict[str, th.Tensor], extra: int) -> dict[str, th.Tensor]:
    """``obs`` with ``extra`` more node slots at the end, all padding: zero rows, mask and visibility."""
    return {
        "ego": obs["ego"],
        "nodes": th.nn.functional.pad(obs["nodes"], (0, 0, 0, extra)),
        "node_mask": th.nn.functional.pad(obs["node_mask"], (0, extra)),
        "visibility": th.nn.functional.pad(obs["visibility"], (0, extra, 0, extra)),
    }


def permute_slots(obs: dict[str, th.Tensor], order: th.Tensor) -> dict[str, th.Tensor]:
    """``obs`` with its node slots in ``order`` (a permutation of the slots), rows and columns of ``visibility``
    alike."""
    return {"ego": obs["ego"], "nodes": obs["nodes"][:, order], "node_mask": obs["node_mask"][:, order],
            "visibility": obs["visibility"][:, order][:, :, order]}


def make_extractor(space, **kwargs) -> MultiSocExtractor:
    th.manual_seed(0)
    sizes = {"node_hidden": 32, "node_size": 32, "n_head": 4, "gat_hidden": 32, "gat_width": 32, "gat_heads": 4,
             "ego_hidden": 32, "embed_size": 16}
    return MultiSocExtractor(space, **{**sizes, **kwargs}).eval()


@pytest.fixture(scope="module")
def env_space():
    return MultiCrowdNavEnv("R4H12").observation_space("robot_0")


@pytest.fixture(scope="module")
def observations():
    return collect_observations()


def test_alias_registered() -> None:
    assert RecurrentPPO.policy_aliases["MultiSocPolicy"] is MultiSocPolicy
    assert sb3_multisoc.MultiSocPolicy is MultiSocPolicy


@pytest.mark.parametrize("n_head", [1, 2, 4])
def test_at_most_n_head_edges_among_visible(env_space, observations, n_head: int) -> None:
    extractor = make_extractor(env_space, n_head=n_head, node_size=24)
    edges = extractor.selected_edges(observations, rows=slice(None))
    visible = observations["visibility"] * observations["node_mask"][:, None, :] * observations["node_mask"][:, :, None]
    assert set(th.unique(edges).tolist()) <= {0.0, 1.0}
    assert (edges <= visible).all(), "an edge to an entity that is not visible"
    filled = observations["node_mask"] > 0
    per_node = edges.sum(-1)
    assert (per_node[filled] >= 1).all() and (per_node[filled] <= n_head).all()
    # with enough visible neighbours, several heads do pick distinct edges somewhere
    if n_head > 1:
        assert (per_node[filled] > 1).any()


def test_gradient_reaches_the_selector(env_space, observations) -> None:
    extractor = make_extractor(env_space).train()
    out = extractor(observations)
    out.pow(2).sum().backward()
    for name in ("edge_logits", "qkv"):
        grad = getattr(extractor.edge_selector, name).weight.grad
        assert grad is not None and grad.abs().sum() > 0, f"no gradient on edge_selector.{name}"


def test_ego_row_shortcut_and_trimming_are_exact(env_space, observations) -> None:
    extractor = make_extractor(env_space)
    with th.no_grad(), extractor.deterministic_edges():
        full = extractor.forward_rows(observations, slice(None), trim=False)[:, 0]
        ego_only = extractor.forward_rows(observations, slice(0, 1), trim=False)[:, 0]
        trimmed = extractor(observations)
    assert (observations["node_mask"].sum(1) < observations["node_mask"].shape[1]).any(), "no padding to trim"
    th.testing.assert_close(ego_only, full, rtol=0, atol=1e-6)
    th.testing.assert_close(trimmed, full, rtol=0, atol=1e-6)



def _value_and_grads(extractor, compute) -> tuple[th.Tensor, dict[str, th.Tensor]]:
    """Output of ``compute()`` and the extractor's parameter gradients of a fixed loss on it."""
    extractor.zero_grad()
    out = compute()
    (out * th.linspace(-1, 1, out.shape[-1])).pow(2).sum().backward()
    grads = {name: p.grad.clone() for name, p in extractor.named_parameters() if p.grad is not None}
    return out.detach(), grads


def _assert_same_value_and_grads(ours, reference) -> None:
    (value, grads), (expected, expected_grads) = ours, reference
    th.testing.assert_close(value, expected, rtol=0, atol=1e-5)
    assert set(grads) == set(expected_grads)
    for name, grad in expected_grads.items():
        th.testing.assert_close(grads[name], grad, rtol=1e-4, atol=1e-5, msg=f"gradient of {name}")


@pytest.mark.parametrize("n_head", [1, 4])
@pytest.mark.parametrize("stochastic", [False, True])
def test_sparse_ego_path_equals_the_full_graph_in_value_and_gradient(
    env_space, observations, n_head: int, stochastic: bool
) -> None:
    """forward_ego (only the ego's selected neighbours past the keys/values) == the full graph at the ego row."""
    extractor = make_extractor(env_space, n_head=n_head).train()
    extractor.stochastic_edges = stochastic
    lonely = {k: v.clone() for k, v in observations.items()}
    lonely["node_mask"][:3, 1:] = 0.0  # robots that see nobody: no edges beyond the ego
    lonely["visibility"][:3, 0, 1:] = 0.0
    # Gumbel noise is drawn per computed row: with noise, compare with the full graph read at the ego row
    # (itself equal to the all-rows graph, see the test above); the same seed gives both paths the same noise
    rows = slice(0, 1) if stochastic else slice(None)
    th.manual_seed(123)
    full = _value_and_grads(extractor, lambda: extractor.forward_rows(lonely, rows, trim=False)[:, 0])
    th.manual_seed(123)
    sparse = _value_and_grads(extractor, lambda: extractor.forward_ego(lonely))
    _assert_same_value_and_grads(sparse, full)
    full_grads = full[1]
    if n_head > 1:  # with one edge per node the GAT's softmax is 1 whatever the weight: no selector gradient
        assert full_grads["edge_selector.edge_logits.weight"].abs().sum() > 0


def _bucketed(extractor, observations, min_batch: int, min_group: int, staged: bool) -> th.Tensor:
    """The extractor through forward_in_size_buckets: whole per group, or graph stage per group + one finish."""
    if staged:
        return forward_in_size_buckets(observations, extractor._graph_stage, min_batch, min_group,
                                       finish=extractor._sample_stage)
    return forward_in_size_buckets(observations, extractor.forward_ego, min_batch, min_group)


@pytest.mark.parametrize("staged", [False, True], ids=["whole", "staged"])
@pytest.mark.parametrize("min_batch,min_group", [(1, 0), (1, 3), (1, 10**6), (10**6, 0)],
                         ids=["buckets", "small-buckets-merged", "all-merged", "one-group"])
def test_size_buckets_are_exact_with_lonely_robots(
    env_space, observations, min_batch: int, min_group: int, staged: bool
) -> None:
    extractor = make_extractor(env_space)
    lonely = {k: v.clone() for k, v in observations.items()}
    lonely["node_mask"][:5, 1:] = 0.0  # five robots that see nobody: a bucket of one slot
    lonely["nodes"][:5, 1:] = 0.0
    lonely["visibility"][:5, 1:, :] = 0.0
    lonely["visibility"][:5, :, 1:] = 0.0
    with th.no_grad(), extractor.deterministic_edges():
        full = extractor.forward_rows(lonely, slice(None), trim=False)[:, 0]
        bucketed = _bucketed(extractor, lonely, min_batch, min_group, staged)
        assert extractor(lonely).shape == full.shape
    th.testing.assert_close(bucketed, full, rtol=0, atol=1e-6)


@pytest.mark.parametrize("staged", [False, True], ids=["whole", "staged"])
@pytest.mark.parametrize("min_batch,min_group", [(1, 0), (1, 3), (1, 10**6), (10**6, 0)],
                         ids=["buckets", "small-buckets-merged", "all-merged", "one-group"])
def test_sequence_padding_samples_are_skipped(
    env_space, observations, min_batch: int, min_group: int, staged: bool
) -> None:
    extractor = make_extractor(env_space)
    padded = {k: v.clone() for k, v in observations.items()}
    for value in padded.values():
        value[-3:] = 0.0  # RecurrentPPO's sequence padding: all-zero observations
    with th.no_grad(), extractor.deterministic_edges():
        full = extractor.forward_rows(observations, slice(None), trim=False)[:, 0]
        out = _bucketed(extractor, padded, min_batch, min_group, staged)
    assert (out[-3:] == 0).all()
    th.testing.assert_close(out[:-3], full[:-3], rtol=0, atol=1e-6)


@pytest.mark.parametrize("n_head", [1, 4, 8])
def test_staged_buckets_equal_one_pass_in_value_and_gradient(env_space, observations, n_head: int) -> None:
    """The extractor's forward (graph stage per size group, candidates zero-padded to n_head, then one
    per-sample stage) equals forward_ego on the whole batch, outputs and every parameter gradient."""
    extractor = make_extractor(env_space, n_head=n_head).train()
    lonely = {k: v.clone() for k, v in observations.items()}
    lonely["node_mask"][:5, 1:] = 0.0  # groups of 1 slot: fewer candidates than n_head, padded
    lonely["nodes"][:5, 1:] = 0.0
    lonely["visibility"][:5, 1:, :] = 0.0
    lonely["visibility"][:5, :, 1:] = 0.0
    lonely["node_mask"][5:9, 3:] = 0.0  # groups of 2 and 4 slots
    lonely["visibility"][5:9, 3:, :] = 0.0
    lonely["visibility"][5:9, :, 3:] = 0.0
    with extractor.deterministic_edges():
        whole = _value_and_grads(extractor, lambda: extractor.forward_ego(lonely))
        staged = _value_and_grads(extractor, lambda: forward_in_size_buckets(
            lonely, extractor._graph_stage, 1, 0, finish=extractor._sample_stage))
    _assert_same_value_and_grads(staged, whole)


def test_padding_invariance(env_space, observations) -> None:
    extractor = make_extractor(env_space)
    extra = 9
    padded = pad_slots(observations, extra)
    # garbage in padded node features must not matter either
    padded["nodes"][:, -extra:] = th.randn_like(padded["nodes"][:, -extra:]) * 100
    with th.no_grad(), extractor.deterministic_edges():
        base = extractor.forward_rows(observations, slice(0, 1), trim=False)
        more = extractor.forward_rows(padded, slice(0, 1), trim=False)
    th.testing.assert_close(more, base, rtol=0, atol=1e-5)


def test_permutation_invariance_of_the_action_distribution(env_space, observations) -> None:
    venv = make_vec_env("R4H12", n_copies=1, monitor=False)
    model = RecurrentPPO("MultiSocPolicy", venv, seed=0, policy_kwargs={"architecture": "compact"})
    policy = model.policy.eval()
    n_slots = observations["nodes"].shape[1]
    g = th.Generator().manual_seed(1)
    order = th.cat([th.zeros(1, dtype=th.long), 1 + th.randperm(n_slots - 1, generator=g)])
    permuted = permute_slots(observations, order)
    batch = observations["ego"].shape[0]
    states = (th.zeros(1, batch, policy.lstm_output_dim), th.zeros(1, batch, policy.lstm_output_dim))
    starts = th.ones(batch)
    with th.no_grad(), policy.extractor.deterministic_edges():
        dist_a, _ = policy.get_distribution(observations, states, starts)
        dist_b, _ = policy.get_distribution(permuted, states, starts)
    th.testing.assert_close(dist_b.distribution.mean, dist_a.distribution.mean, rtol=0, atol=1e-5)
    th.testing.assert_close(dist_b.distribution.stddev, dist_a.distribution.stddev)


@pytest.mark.parametrize("rnn_type", ["gru", "lstm"])
def test_one_call_sequences_equal_the_step_loop(env_space, rnn_type: str) -> None:
    th.manual_seed(0)
    policy = MultiSocPolicy(env_space, MultiCrowdNavEnv("R1H1").action_space("robot_0"), lambda _: 1e-3,
                            architecture="compact", rnn_type=rnn_type)
    n_seq, length, width = 5, 7, policy.features_dim
    features = th.randn(n_seq * length, width)
    states = (th.randn(1, n_seq, policy.lstm_output_dim), th.randn(1, n_seq, policy.lstm_output_dim))
    starts = th.zeros(n_seq, length)
    starts[[0, 2, 3], 0] = 1.0  # RecurrentPPO sequences may only start an episode at t = 0
    fast, fast_states = policy._run_rnn(features, states, starts.flatten())
    # reference: the step-by-step loop, forced by a reset inside a sequence that then is undone
    loop_starts = starts.clone()
    loop_starts[4, 3] = 1.0
    slow, _ = policy._run_rnn(features, states, loop_starts.flatten())
    # sequences without the forced reset are identical; the loop is the reference semantics
    th.testing.assert_close(fast.view(n_seq, length, -1)[:4], slow.view(n_seq, length, -1)[:4], rtol=0, atol=1e-6)
    if rnn_type == "lstm":
        stock, stock_states = RecurrentActorCriticPolicy._process_sequence(
            features, states, starts.flatten(), policy.lstm_actor
        )
        th.testing.assert_close(fast, stock, rtol=0, atol=1e-6)
        th.testing.assert_close(fast_states[0], stock_states[0], rtol=0, atol=1e-6)
    assert isinstance(policy.lstm_actor, th.nn.GRU if rnn_type == "gru" else th.nn.LSTM)


def test_rnn_is_trained_and_sizes(env_space) -> None:
    action_space = MultiCrowdNavEnv("R1H1").action_space("robot_0")
    paper = MultiSocPolicy(env_space, action_space, lambda _: 1e-3, architecture="paper")
    compact = MultiSocPolicy(env_space, action_space, lambda _: 1e-3, architecture="compact")
    optimised = {id(p) for group in paper.optimizer.param_groups for p in group["params"]}
    assert all(id(p) in optimised for p in paper.lstm_actor.parameters())
    assert all(id(p) in optimised for p in paper.parameters())
    assert 1.5e6 < count_parameters(paper) < 2.5e6
    assert count_parameters(compact) * 8 < count_parameters(paper)
    custom = MultiSocPolicy(env_space, action_space, lambda _: 1e-3, architecture="compact", n_head=2, rnn_hidden=32)
    assert custom.extractor.edge_selector.n_heads == 2 and custom.lstm_actor.hidden_size == 32


def test_bad_policy_arguments(env_space) -> None:
    action_space = MultiCrowdNavEnv("R1H1").action_space("robot_0")
    with pytest.raises(ValueError, match="architecture"):
        MultiSocPolicy(env_space, action_space, lambda _: 1e-3, architecture="huge")
    with pytest.raises(ValueError, match="rnn_type"):
        MultiSocPolicy(env_space, action_space, lambda _: 1e-3, rnn_type="transformer")
    with pytest.raises(ValueError, match="n_head"):
        MultiSocPolicy(env_space, action_space, lambda _: 1e-3, n_head=0)
    with pytest.raises(ValueError, match="gumbel_schedule"):
        MultiSocPolicy(env_space, action_space, lambda _: 1e-3, gumbel_schedule={"start": 0.01, "base": 1.0})
    with pytest.raises(ValueError, match="observation_space"):
        MultiSocPolicy(action_space, action_space, lambda _: 1e-3)


@pytest.mark.slow
def test_temperature_schedule_and_callback() -> None:
    assert gumbel_temperature(0.0, 5.0, 0.05, 0.03) == pytest.approx(5.0)
    assert gumbel_temperature(0.1, 5.0, 0.05, 0.03) == pytest.approx(0.05)
    assert gumbel_temperature(1.0, 5.0, 0.05, 0.03) == pytest.approx(0.03)
    values = [gumbel_temperature(p, 5.0, 0.05, 0.03) for p in np.linspace(0, 1, 50)]
    assert all(a >= b for a, b in zip(values, values[1:], strict=False))
    venv = make_vec_env("R2H3", n_copies=1, max_steps=20)
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0,
                         policy_kwargs={"architecture": "compact", "gumbel_schedule": {"start": 2.0}})
    model.learn(64, callback=GumbelTemperatureCallback())
    tau = float(model.policy.extractor.temperature)
    assert 0.03 <= tau < 2.0
    assert model.policy.gumbel_schedule == {"start": 2.0, "base": 0.05, "min": 0.03}


def test_torch_threads_callback_switches_between_rollouts_and_updates() -> None:
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    with pytest.raises(ValueError, match="rollout_threads=0"):
        TorchThreadsCallback(rollout_threads=0)
    with pytest.raises(ValueError, match="update_threads"):
        TorchThreadsCallback(update_threads=1.5)

    class Record(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.during_rollouts: set[int] = set()

        def _on_step(self) -> bool:
            self.during_rollouts.add(th.get_num_threads())
            return True

    venv = make_vec_env("R2H3", n_copies=1, max_steps=20)
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0,
                         policy_kwargs={"architecture": "compact"})
    during_updates: set[int] = set()
    train = model.train

    def recorded_train() -> None:
        during_updates.add(th.get_num_threads())
        train()

    model.train = recorded_train  # type: ignore[method-assign]
    before = th.get_num_threads()
    record = Record()
    try:
        model.learn(48, callback=CallbackList([TorchThreadsCallback(1, 2), record]))
    finally:
        th.set_num_threads(before)
    assert record.during_rollouts == {1} and during_updates == {2}


def _train(seed: int, steps: int = 64) -> RecurrentPPO:
    venv = make_vec_env("R2H3", n_copies=2, max_steps=20)
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=16, n_epochs=2, seed=seed,
                         policy_kwargs={"architecture": "compact"})
    return model.learn(steps)


def test_same_seed_same_parameters() -> None:
    a, b, c = _train(3), _train(3), _train(4)
    for (name, pa), pb in zip(a.policy.state_dict().items(), b.policy.state_dict().values(), strict=True):
        assert th.equal(pa, pb), name
    assert any(not th.equal(pa, pc) for pa, pc in zip(a.policy.parameters(), c.policy.parameters(), strict=True))


def assert_same_actions_in_fresh_process(model: RecurrentPPO, path: Path) -> str:
    """Save ``model`` to ``path``, load it in a fresh Python process and check that it takes exactly the same
    deterministic actions there on a batch of real R2H3 observations (files beside ``path``).

    :return: what the fresh process printed: the policy's class and its recurrent layer's, ``"MultiSocPolicy GRU"``
    """
    model.save(path)
    obs = collect_observations("R2H3", n_steps=3)
    np.savez(path.parent / "obs.npz", **{k: v.numpy() for k, v in obs.items()})
    batch = obs["ego"].shape[0]
    expected, _ = model.predict({k: v.numpy() for k, v in obs.items()}, episode_start=np.ones(batch),
                                deterministic=True)
    script = textwrap.dedent(
        f"""
        import numpy as np
        import torch as th
        from sb3_contrib import RecurrentPPO
        import sb3_multisoc  # noqa: F401
        # the thread count of this test's process (earlier tests may have changed it): it sets the order of
        # the float sums, and the comparison below is exact
        th.set_num_threads({th.get_num_threads()})
        model = RecurrentPPO.load({str(path)!r})
        obs = dict(np.load({str(path.parent / "obs.npz")!r}))
        actions, _ = model.predict(obs, episode_start=np.ones({batch}), deterministic=True)
        np.save({str(path.parent / "actions.npy")!r}, actions)
        print(type(model.policy).__name__, type(model.policy.lstm_actor).__name__)
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    np.testing.assert_array_equal(np.load(path.parent / "actions.npy"), expected)
    return out.stdout


@pytest.mark.slow
def test_save_load_in_fresh_process_and_resume(tmp_path: Path) -> None:
    path = tmp_path / "multisoc.zip"
    assert "MultiSocPolicy GRU" in assert_same_actions_in_fresh_process(_train(0), path)
    # resume: load with an env and keep learning
    loaded = RecurrentPPO.load(path, env=make_vec_env("R2H3", n_copies=2, max_steps=20))
    before = loaded.num_timesteps
    loaded.learn(32, reset_num_timesteps=False)
    assert loaded.num_timesteps >= before + 32


def test_explicit_sizes_writes_out_the_preset_and_keeps_given_sizes() -> None:
    sizes = MultiSocPolicy.explicit_sizes({"architecture": "compact", "node_size": 16, "ortho_init": False})
    assert sizes == {**sb3_multisoc.ARCHITECTURES["compact"], "architecture": "compact", "node_size": 16,
                     "ortho_init": False}
    assert MultiSocPolicy.explicit_sizes(None) == {"architecture": "paper", **sb3_multisoc.ARCHITECTURES["paper"]}
    with pytest.raises(ValueError, match="architecture='tiny' is not allowed"):
        MultiSocPolicy.explicit_sizes({"architecture": "tiny"})


def test_loading_with_other_sizes_than_saved_says_which_and_how(tmp_path: Path) -> None:
    """A model saved with a preset's name only, whose sizes changed since, fails with a clear error."""
    venv = make_vec_env("R2H3", n_copies=1, max_steps=20)
    small = {"architecture": "compact", "node_size": 16, "node_hidden": 16, "gat_width": 16, "gat_hidden": 16}
    RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=16, policy_kwargs=small).save(tmp_path / "m.zip")
    with pytest.raises(ValueError, match=r"do not fit this MultiSocPolicy.*custom_objects"):
        RecurrentPPO.load(tmp_path / "m.zip", custom_objects={"policy_kwargs": {"architecture": "compact"}})
    loaded = RecurrentPPO.load(tmp_path / "m.zip")  # the saved sizes load
    assert loaded.policy.sizes["node_size"] == 16


def test_ego_position_false_makes_the_policy_translation_invariant_and_is_saved(tmp_path) -> None:
    import numpy as np
    from sb3_contrib import RecurrentPPO

    import sb3_multisoc

    venv = sb3_multisoc.make_vec_env("R2H3", n_copies=2, seed=0)
    obs = venv.reset()
    moved = {key: value.copy() for key, value in obs.items()}
    moved["ego"][:, :2] += 3.0  # the robots' absolute positions, nothing relative
    for ego_position in (True, False):
        model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=32, seed=0,
                             policy_kwargs={"architecture": "compact", "ego_position": ego_position})
        a, _ = model.predict(obs, deterministic=True)
        b, _ = model.predict(moved, deterministic=True)
        assert np.array_equal(a, b) != ego_position
        model.save(tmp_path / "m.zip")
        loaded = RecurrentPPO.load(tmp_path / "m.zip")
        assert loaded.policy.extractor.ego_position is ego_position
    with pytest.raises(ValueError, match="ego_position"):
        RecurrentPPO("MultiSocPolicy", venv, policy_kwargs={"architecture": "compact", "ego_position": 1})


def test_node_position_scale_divides_the_node_positions_only_and_is_saved(tmp_path) -> None:
    from envs.multicrowdnav.observation import ObservationLayout

    obs = collect_observations("R4H12", n_steps=6)
    space = MultiCrowdNavEnv("R4H12", mode="respawn").observation_space("robot_0")
    columns = ObservationLayout.from_space(space).columns
    plain, scaled = make_extractor(space), make_extractor(space, node_position_scale=4.0)
    assert plain.state_dict().keys() == scaled.state_dict().keys()  # no new parameter or buffer
    by_hand = dict(obs)
    factors = th.ones(obs["nodes"].shape[-1])
    factors[columns.trajectory_start:columns.trajectory_stop] = 1.0 / 4.0
    by_hand["nodes"] = obs["nodes"] * factors  # positions and predictions scaled, labels untouched
    with plain.deterministic_edges(), scaled.deterministic_edges():  # no Gumbel noise: one graph per input
        assert th.equal(scaled(obs), plain(by_hand))
        assert not th.allclose(scaled(obs), plain(obs))
        assert th.allclose(scaled.forward_rows(obs, slice(0, 1))[:, 0], scaled.forward_ego(obs), atol=1e-6)

    venv = sb3_multisoc.make_vec_env("R2H3", n_copies=2, seed=0)
    for value in (None, 5.0):
        kwargs = {"architecture": "compact"} if value is None else {"architecture": "compact",
                                                                    "node_position_scale": value}
        model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=32, seed=0, policy_kwargs=kwargs)
        model.save(tmp_path / "m.zip")
        loaded = RecurrentPPO.load(tmp_path / "m.zip")
        assert loaded.policy.extractor.node_position_scale == value
        # a model without the option saves no such key: it loads with code from before the option
        assert ("node_position_scale" in loaded.policy._get_constructor_parameters()) == (value is not None)
    for bad in (0.0, -1.0, float("inf"), float("nan"), True, "5"):
        with pytest.raises(ValueError, match=r"node_position_scale=.*allowed"):
            RecurrentPPO("MultiSocPolicy", venv, policy_kwargs={"architecture": "compact", "node_position_scale": bad})
