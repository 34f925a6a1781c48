"""Behaviour cloning and DAgger from a classical robot (sb3_multisoc.run.imitation, ``sb3-multisoc pretrain``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml

from sb3_multisoc.evaluation.controllers import load_model
from sb3_multisoc.run.imitation import (
    CriticWarmupCallback,
    Demonstrations,
    ExpertLabeler,
    ImitationTermCallback,
    PretrainSettings,
    action_error,
    collect,
    continue_pretrain,
    discounted_returns,
    fit,
    make_student,
    pretrain,
    read_entry,
)
from sb3_multisoc.run.training import train

#: a single robot without humans on a small area (the expert heads straight for its goal, avoiding nobody), with
#: a network small enough for a test on a loaded CPU
TINY_ENTRY = {
    "policy": "MultiSocPolicy",
    "callback": ["sb3_multisoc.run.callbacks.GumbelTemperatureCallback"],
    "env": "R1H0",
    "n_timesteps": 64,
    "n_envs": 4,
    "n_steps": 16,
    "batch_size": 64,
    "n_epochs": 1,
    "learning_rate": 1e-3,
    "gamma": 0.95,
    "normalize": {"norm_reward": True},
    "policy_kwargs": {"architecture": "compact", "node_hidden": 16, "node_size": 16, "n_head": 2, "gat_hidden": 16,
                      "gat_width": 16, "gat_heads": 2, "ego_hidden": 16, "embed_size": 16, "rnn_hidden": 16,
                      "head_width": 32, "edge_sampling": "argmax"},
    "env_kwargs": {"mode": "respawn", "robot_area": 4.0, "robot_min_travel": 3.0, "max_steps": 40},
}


@pytest.fixture
def conf(tmp_path: Path) -> str:
    path = tmp_path / "tiny.yml"
    path.write_text(yaml.safe_dump({"tiny": TINY_ENTRY, "not-recurrent": {**TINY_ENTRY, "policy": "MlpLstmPolicy",
                                                                          "policy_kwargs": {}, "callback": None}}))
    return str(path)


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    # the losses and parameters compared below are then the same whatever the machine's core count
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def _student(conf: str, seed: int = 0):
    env_id, params = read_entry("recurrent_ppo", "tiny", conf)
    return make_student("recurrent_ppo", env_id, params, seed=seed)


def test_behaviour_cloning_matches_the_expert_on_held_out_states(conf: str) -> None:
    venv, model = _student(conf)
    rng = np.random.default_rng(0)
    data = Demonstrations(collect(model, venv, ExpertLabeler("orca-full"), 640, rng=rng))
    venv.training = False  # held-out states: later episodes of the same env, its statistics frozen
    held_out = Demonstrations(collect(model, venv, ExpertLabeler("orca-full"), 256, rng=rng))
    before = action_error(model, held_out, venv)
    history = fit(model, data, epochs=12, batch_size=64, learning_rate=3e-3, normalizer=venv, gamma=0.95, rng=rng,
                  log_std_min=0.0)
    after = action_error(model, held_out, venv)
    venv.close()
    assert history[-1]["nll"] < history[0]["nll"]
    assert history[-1]["value_loss"] < history[0]["value_loss"]
    # the expert's actions are unit velocities towards the goal, each component in [-1, 1]: a mean absolute error of
    # 0.15 per component is a heading within about 10 degrees
    assert after < 0.15, (before, after)
    assert after < 0.5 * before
    assert history[-1]["log_std"] == 0.0  # held at the floor (the initial log-std) that pretrain sets by default


def test_expert_labels_clip_into_the_action_space(conf: str) -> None:
    venv, _ = _student(conf)
    obs = venv.reset()
    base = venv.unwrapped
    actions = ExpertLabeler("orca-full").label(base, venv.get_original_obs(), np.ones(venv.num_envs, bool))
    venv.close()
    assert actions.shape == (venv.num_envs, 2) and actions.dtype == np.float32
    assert np.all(np.abs(actions) <= 1.0)
    assert set(obs) == {"ego", "nodes", "node_mask", "visibility"}


def test_dagger_labels_the_states_the_student_visits(conf: str) -> None:
    venv, model = _student(conf)
    rng = np.random.default_rng(1)
    labeler = ExpertLabeler("orca-full")
    data = Demonstrations(collect(model, venv, labeler, 128, rng=rng))
    expert_only = data.chunks[0].observations["ego"].copy()
    data.chunks.extend(collect(model, venv, labeler, 128, beta=0.0, rng=rng, round_index=1))
    assert data.agent_steps == 256 and [len(r) for r in data.rounds()] == [2, 2]
    student = [c for c in data.chunks if c.round == 1]
    assert not any(c.expert_driven.any() for c in student)
    assert all(c.expert_driven.all() for c in data.chunks if c.round == 0)
    # every visited state is labelled with what the expert does there (a fresh expert, from the raw observation)
    fresh = ExpertLabeler("orca-full")
    for chunk in student:
        for t in range(chunk.n_steps):
            obs = {k: v[t] for k, v in chunk.observations.items()}
            assert np.array_equal(fresh.label(venv.unwrapped, obs, chunk.episode_starts[t]), chunk.actions[t])
    # the untrained student drives elsewhere than the expert did
    assert not np.allclose(student[0].observations["ego"], expert_only)
    mixed = collect(model, venv, labeler, 640, beta=0.5, rng=rng, round_index=2)
    share = np.mean([c.expert_driven.mean() for c in mixed])
    assert 0.4 < share < 0.6
    episode = collect(model, venv, labeler, 320, beta=0.5, mixing="episode", rng=rng, round_index=3)
    for chunk in episode:  # one coin per robot-episode: it changes only at episode starts
        changed = chunk.expert_driven[1:] != chunk.expert_driven[:-1]
        assert not np.any(changed & ~chunk.episode_starts[1:])
    venv.close()


def test_value_targets_are_discounted_returns_cut_at_time_limits() -> None:
    from sb3_multisoc.run.imitation import Chunk

    t, e = 6, 2
    rewards = np.ones((t, e), dtype=np.float32)
    dones = np.zeros((t, e), dtype=bool)
    truncated = np.zeros((t, e), dtype=bool)
    dones[2, 0] = True  # robot 0: terminated at step 2
    dones[2, 1] = truncated[2, 1] = True  # robot 1: time limit at step 2
    chunk = Chunk({"ego": np.zeros((t, e, 1), np.float32)}, np.zeros((t, e, 2), np.float32), rewards,
                  np.zeros((t, e), bool), dones, truncated, np.ones((t, e), bool), 0)
    returns, valid = discounted_returns([chunk], 0.5, lambda r: r)
    np.testing.assert_allclose(returns[0][:3, 0], [1.75, 1.5, 1.0])
    np.testing.assert_allclose(returns[0][:3, 1], [1.75, 1.5, 1.0])
    # log(0.1) / log(0.5) = 3.3 steps: a return cut off fewer steps before its cut misses more than a tenth
    assert valid[0][:3, 0].all() and not valid[0][:3, 1].any()
    assert not valid[0][3:].any()  # the data end cuts the last episodes (3 steps < 3.3)


@pytest.mark.exact
def test_pretrain_is_deterministic_and_train_continues_it(conf: str, tmp_path: Path) -> None:
    settings = PretrainSettings(demo_steps=128, epochs=2, dagger_rounds=1, dagger_steps=64, batch_size=64)
    runs = [pretrain("recurrent_ppo", "tiny", config_file=conf, settings=settings, seed=3, eval_episodes=2,
                     log_folder=str(tmp_path / f"logs{i}"), verbose=0) for i in range(2)]
    records = [yaml.safe_load((run / "pretrain.yml").read_text()) for run in runs]
    for record in records:
        record.pop("wall_clock_s")
        for entry in record["rounds"]:
            for key in ("collect_s", "fit_s", "eval_s"):
                entry.pop(key)
    assert records[0] == records[1]
    models = [load_model(run / "R1H0.zip") for run in runs]
    for a, b in zip(models[0].policy.state_dict().values(), models[1].policy.state_dict().values(), strict=True):
        assert th.equal(a, b)
    record = records[0]
    assert record["expert"] == "orca-full" and record["demonstration_agent_steps"] == 128 + 64
    assert [r["data_set_agent_steps"] for r in record["rounds"]] == [128, 192]
    assert record["rounds"][1]["student_share"] > 0.0 and len(record["rounds"][0]["epochs"]) == 2
    run = runs[0]
    for name in ("config.yml", "args.yml", "command.txt", "versions.yml", "evaluations.csv", "R1H0.zip",
                 "vecnormalize.pkl", "best_model.zip", "best_vecnormalize.pkl", "checkpoints/model_128_steps.zip",
                 "checkpoints/model_128_steps_vecnormalize.pkl"):
        assert (run / name).is_file(), name
    assert len((run / "evaluations.csv").read_text().splitlines()) == 3  # header and a row per round
    # PPO continues from the cloned policy and its statistics (one rollout)
    continued = train("recurrent_ppo", "tiny", config_file=conf, n_timesteps=64, seed=0,
                      trained_agent=str(run / "R1H0.zip"), log_folder=str(tmp_path / "ppo"), verbose=0)
    assert (continued / "R1H0.zip").is_file()
    ppo = load_model(continued / "R1H0.zip")
    assert ppo.num_timesteps == 64
    assert any(not th.equal(a, b) for a, b in zip(models[0].policy.state_dict().values(),
                                                  ppo.policy.state_dict().values(), strict=True))


def _record(run: Path) -> dict:
    """A run's pretrain.yml without what depends on the clock or on how many processes ran it."""
    record = yaml.safe_load((run / "pretrain.yml").read_text())
    for key in ("wall_clock_s", "continued", "command"):
        record.pop(key, None)
    for entry in record["rounds"]:
        for key in ("collect_s", "fit_s", "eval_s"):
            entry.pop(key)
    return record


@pytest.mark.exact
@pytest.mark.parametrize("stops", [(3,), (2, 4)], ids=["mid-round", "between-rounds-then-mid-round"])
def test_a_stopped_run_continues_to_the_same_model(conf: str, tmp_path: Path, stops: tuple[int, ...]) -> None:
    """Stopped and continued (``pretrain -i``), a run ends with the same parameters, bit for bit, as the run that
    was not interrupted, and with the same record and evaluations.

    Round 0 fits 2 epochs and round 1 (DAgger) 2: a stop after 3 epochs falls inside round 1's fit (the state holds
    the data set, Adam's moments, the generator and the epochs so far); a stop after 2 falls between the rounds,
    before round 1's collection (the simulators are restored, so that its reset draws the same episodes as the
    uninterrupted run's). The stops are ``stop_after_epochs``, which does not depend on the clock, as train's
    ``stop_at``."""
    settings = PretrainSettings(demo_steps=128, epochs=2, dagger_rounds=2, dagger_steps=64, dagger_epochs=2,
                                batch_size=64, beta=0.5, demo_noise=0.2)
    kwargs = {"config_file": conf, "settings": settings, "seed": 5, "eval_episodes": 1, "verbose": 0}
    whole = pretrain("recurrent_ppo", "tiny", log_folder=str(tmp_path / "whole"), **kwargs)
    split = pretrain("recurrent_ppo", "tiny", log_folder=str(tmp_path / "split"), stop_after_epochs=stops[0],
                     **kwargs)
    stopped = yaml.safe_load((split / "pretrain.yml").read_text())
    assert stopped["stopped"] == f"stop_after_epochs={stops[0]}"
    assert stopped["resume"]["continue_with"] == f"sb3-multisoc pretrain -i {split}"
    assert (split / "resume" / "demonstrations.npz").is_file() and (split / "R1H0.zip").is_file()
    for stop in stops[1:]:
        continue_pretrain(split, stop_after_epochs=stop, verbose=0)
        assert (split / "resume").is_dir()
    continue_pretrain(split, verbose=0)
    assert not (split / "resume").exists()  # finished: the resumable state is spent
    models = [load_model(run / "R1H0.zip") for run in (whole, split)]
    for a, b in zip(models[0].policy.state_dict().values(), models[1].policy.state_dict().values(), strict=True):
        assert th.equal(a, b)
    assert _record(split) == _record(whole)
    assert _record(split)["stopped"] is None
    assert (split / "evaluations.csv").read_text() == (whole / "evaluations.csv").read_text()
    assert len(yaml.safe_load((split / "pretrain.yml").read_text())["continued"]) == len(stops)


@pytest.mark.exact
def test_sigterm_and_the_time_limit_stop_with_the_resumable_state(conf: str, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """SIGTERM during a collection stops the run before the first epoch that follows (as train stops at its next
    rollout), with the resumable state, and the continued run ends as the uninterrupted one; a time limit that has
    passed stops it before its first round."""
    import os
    import signal

    from sb3_multisoc.run import imitation

    settings = PretrainSettings(demo_steps=64, epochs=2, dagger_rounds=1, dagger_steps=64, batch_size=64)
    kwargs = {"config_file": conf, "settings": settings, "seed": 2, "eval_episodes": 0, "verbose": 0}
    handler = signal.getsignal(signal.SIGTERM)
    whole = pretrain("recurrent_ppo", "tiny", log_folder=str(tmp_path / "whole"), **kwargs)
    collect_now = imitation.collect

    def terminated(*args, **kw):
        chunks = collect_now(*args, **kw)
        if kw["round_index"] == 1:
            os.kill(os.getpid(), signal.SIGTERM)  # lands in the handler pretrain installs: no exit
        return chunks

    monkeypatch.setattr(imitation, "collect", terminated)
    split = pretrain("recurrent_ppo", "tiny", log_folder=str(tmp_path / "split"), **kwargs)
    monkeypatch.undo()
    record = yaml.safe_load((split / "pretrain.yml").read_text())
    assert record["stopped"] == "SIGTERM" and record["resume"]["round"] == 1 and record["resume"]["epochs_done"] == 0
    assert signal.getsignal(signal.SIGTERM) is handler  # restored
    continue_pretrain(split, verbose=0)
    models = [load_model(run / "R1H0.zip") for run in (whole, split)]
    for a, b in zip(models[0].policy.state_dict().values(), models[1].policy.state_dict().values(), strict=True):
        assert th.equal(a, b)
    assert _record(split) == _record(whole)
    late = pretrain("recurrent_ppo", "tiny", log_folder=str(tmp_path / "late"), time_limit=1e-9, **kwargs)
    record = yaml.safe_load((late / "pretrain.yml").read_text())
    assert record["stopped"] == "time limit" and record["rounds"] == [] and (late / "resume" / "model.zip").is_file()


def test_continuing_refuses_what_is_not_a_stopped_pretraining_run(conf: str, tmp_path: Path) -> None:
    settings = PretrainSettings(demo_steps=64, epochs=1, batch_size=64)
    with pytest.raises(ValueError, match=r"^-i '.*nowhere': no such directory"):
        continue_pretrain(tmp_path / "nowhere")
    (tmp_path / "model.zip").write_bytes(b"")
    with pytest.raises(ValueError, match=r"^-i '.*model.zip': a file; pretrain -i continues a pretraining run"):
        continue_pretrain(tmp_path / "model.zip")
    with pytest.raises(ValueError, match=r"^-i '.*': not a pretraining run directory \(it has no args.yml\)$"):
        continue_pretrain(tmp_path)
    trained = train("recurrent_ppo", "tiny", config_file=conf, n_timesteps=64, seed=0, log_folder=str(tmp_path / "ppo"),
                    verbose=0, stop_at=0)
    with pytest.raises(ValueError, match=r"not a pretraining run directory \(its args.yml has no 'expert'; "
                                         r"sb3-multisoc train -i continues a train run\)$"):
        continue_pretrain(trained)
    finished = pretrain("recurrent_ppo", "tiny", config_file=conf, settings=settings, eval_episodes=0,
                        log_folder=str(tmp_path / "done"), verbose=0)
    with pytest.raises(ValueError, match=r"no resumable state in it .*a finished run has none\)$"):
        continue_pretrain(finished)
    stopped = pretrain("recurrent_ppo", "tiny", config_file=conf, settings=settings, eval_episodes=0,
                       log_folder=str(tmp_path / "stopped"), verbose=0, stop_after_epochs=0)
    (stopped / "resume" / "demonstrations.npz").unlink()
    with pytest.raises(ValueError, match=r"the resumable state in .* is incomplete \(no demonstrations.npz\)$"):
        continue_pretrain(stopped)
    # a state that is not this run's: a data set of another shape, a tree that is not a pretraining state
    stopped = pretrain("recurrent_ppo", "tiny", config_file=conf, settings=PretrainSettings(
        demo_steps=64, epochs=2, batch_size=64), eval_episodes=0, log_folder=str(tmp_path / "tampered"), verbose=0,
                       stop_after_epochs=1)
    demonstrations = stopped / "resume" / "demonstrations.npz"
    arrays = dict(np.load(demonstrations))
    arrays["c0.actions"] = arrays["c0.actions"][:, :2]
    with open(demonstrations, "wb") as handle:
        np.savez(handle, **arrays)
    with pytest.raises(ValueError, match=r"demonstrations.npz: c0.actions: member 'c0.actions' has shape \(16, 2, 2\)"):
        continue_pretrain(stopped)
    state = stopped / "resume" / "pretrain.json"
    state.write_text(state.read_text().replace('"round"', '"rounds"', 1))
    with pytest.raises(ValueError, match=r"pretrain.json: the state is not a dict of"):
        continue_pretrain(stopped)


def test_critic_warmup_freezes_everything_but_the_critic(conf: str) -> None:
    venv, model = _student(conf)
    actor = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model.learn(64 * 2, callback=CriticWarmupCallback(n_updates=2))
    after = model.policy.state_dict()
    critic = [k for k in after if k.startswith(("value_net.", "mlp_extractor.value_net."))]
    assert any(not th.equal(actor[k], after[k]) for k in critic)
    assert all(th.equal(actor[k], after[k]) for k in after if k not in critic)
    assert all(p.requires_grad for p in model.policy.parameters())  # thawed at the end
    venv.close()
    # beside the cloning term, in either order: the frozen actor stays frozen
    for callbacks in ([CriticWarmupCallback(n_updates=2), ImitationTermCallback()],
                      [ImitationTermCallback(), CriticWarmupCallback(n_updates=2)]):
        venv, model = _student(conf)
        model.learn(64 * 2, callback=callbacks)
        after = model.policy.state_dict()
        assert all(th.equal(actor[k], after[k]) for k in after if k not in critic)
        venv.close()


class _Recording(ImitationTermCallback):
    """Records the rollout buffer's actions around the cloning pass, and the labels of each rollout."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.around: list[tuple[np.ndarray, np.ndarray]] = []
        self.labels: list[np.ndarray] = []

    def _on_rollout_end(self) -> None:
        before = self.model.rollout_buffer.actions.copy()
        if self._active:
            self.labels.append(self._labels.copy())
        super()._on_rollout_end()
        self.around.append((before, self.model.rollout_buffer.actions.copy()))


def test_imitation_term_labels_the_rollout_and_leaves_ppo_the_executed_actions(conf: str) -> None:
    venv, model = _student(conf)
    callback = _Recording(coef=2.0, anneal_updates=2)
    model.learn(64 * 3, callback=callback)
    # on for 2 updates (weights 2 and 1), then off: the expert no longer runs
    assert [h["weight"] for h in callback.history] == [2.0, 1.0] and len(callback.labels) == 2
    for before, after in callback.around[:2]:
        # PPO's update reads the executed actions (in get()'s flat layout), not the expert's
        assert np.array_equal(after, model.rollout_buffer.swap_and_flatten(before))
    assert np.array_equal(callback.around[2][0], callback.around[2][1])  # off: untouched, not flattened
    venv.close()
    # the labels are the expert's at the states of the rollout: relabel the first rollout's states afresh
    venv, model = _student(conf)
    states = []

    class _States(_Recording):
        def _on_rollout_start(self) -> None:
            super()._on_rollout_start()
            states.append(self._raw_obs())

        def _on_step(self) -> bool:
            out = super()._on_step()
            if self._t < 16:
                states.append(self._raw_obs())
            return out

    callback = _States(coef=1.0, anneal_updates=1)
    model.learn(64, callback=callback)
    fresh = ExpertLabeler("orca-full")
    expected = np.stack([fresh.label(venv.unwrapped, obs, np.zeros(4, bool)) for obs in states[:16]])
    assert np.array_equal(callback.labels[0], expected)
    venv.close()


def test_imitation_term_pulls_ppo_toward_the_expert(conf: str) -> None:
    """Same seed, same PPO: with the term, the policy's mean actions are nearer the expert's on held-out states."""
    venv, _ = _student(conf, seed=7)
    held_out = Demonstrations(collect(_student(conf, seed=7)[1], venv, ExpertLabeler("orca-full"), 256,
                                      rng=np.random.default_rng(7)))
    venv.close()
    errors = []
    for callback in (None, ImitationTermCallback(coef=5.0, anneal_updates=None, n_epochs=4)):
        venv, model = _student(conf)
        model.learn(64 * 6, callback=callback)
        errors.append(action_error(model, held_out, venv))
        venv.close()
    assert errors[1] < 0.8 * errors[0], errors


@pytest.mark.exact
def test_imitation_term_is_deterministic(conf: str) -> None:
    models = []
    for _ in range(2):
        venv, model = _student(conf)
        model.learn(64 * 2, callback=ImitationTermCallback(coef=1.0, anneal_updates=4))
        models.append(model)
        venv.close()
    for a, b in zip(models[0].policy.state_dict().values(), models[1].policy.state_dict().values(), strict=True):
        assert th.equal(a, b)


def test_imitation_term_refuses_bad_settings(conf: str) -> None:
    for kwargs, message in (({"coef": 0.0}, r"coef=0.0 is not allowed; expected a finite number > 0.0"),
                            ({"anneal_updates": 0}, r"anneal_updates=0 is not allowed; expected an integer >= 1"),
                            ({"n_epochs": 1.5}, r"n_epochs=1.5 is not allowed"),
                            ({"expert": "oracle"}, r"expert='oracle' reads the simulator"),
                            ({"expert": "nope"}, r"expert='nope' is not a built-in controller")):
        with pytest.raises(ValueError, match=message):
            ImitationTermCallback(**kwargs)


def test_noisy_demonstrations_keep_clean_labels_and_leave_the_expert_path(conf: str) -> None:
    """DART: the executed action is the expert's plus noise, the label the expert's clean action at every state."""
    venv, model = _student(conf)
    clean = collect(model, venv, ExpertLabeler("orca-full"), 128, rng=np.random.default_rng(2))
    venv.close()
    venv, model = _student(conf)
    noisy = collect(model, venv, ExpertLabeler("orca-full"), 128, rng=np.random.default_rng(2), noise=0.5)
    fresh = ExpertLabeler("orca-full")
    for chunk in noisy:
        for t in range(chunk.n_steps):
            obs = {k: v[t] for k, v in chunk.observations.items()}
            assert np.array_equal(fresh.label(venv.unwrapped, obs, chunk.episode_starts[t]), chunk.actions[t])
        # the robot's velocity is what it executed, no longer the label it was given one step before
        velocity = chunk.observations["ego"][1:, :, 2:4]
        assert np.abs(velocity - chunk.actions[:-1]).max() > 0.1
    venv.close()
    assert not np.allclose(noisy[0].observations["ego"], clean[0].observations["ego"])
    for chunk in clean:  # without noise the expert's velocity is its last label (holonomic, unit speed limit)
        velocity = chunk.observations["ego"][1:, :, 2:4]
        same = ~chunk.episode_starts[1:]
        assert np.allclose(velocity[same], chunk.actions[:-1][same], atol=1e-5)


def test_bad_input_fails_early_naming_the_option(conf: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"expert='nope' is not a built-in controller; allowed: .*orca-full"):
        PretrainSettings(expert="nope")
    with pytest.raises(ValueError, match="expert='oracle' reads the simulator"):
        PretrainSettings(expert="oracle")
    for field, value in (("demo_steps", 0), ("epochs", -1), ("beta", 1.5), ("beta_decay", -0.1),
                         ("learning_rate", 0.0), ("batch_size", 0), ("mixing", "sometimes"), ("demo_noise", -0.1)):
        with pytest.raises(ValueError, match=f"^{field}="):
            PretrainSettings(**{field: value})
    with pytest.raises(ValueError, match="policy='MlpLstmPolicy' of entry 'not-recurrent' is not a recurrent graph"):
        pretrain("recurrent_ppo", "not-recurrent", config_file=conf, log_folder=str(tmp_path / "logs"))
    with pytest.raises(ValueError, match="algo='ppo' is not allowed"):
        pretrain("ppo", "tiny", config_file=conf, log_folder=str(tmp_path / "logs"))
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").rglob("*.yml"))


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sb3_multisoc", "pretrain", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


def test_cli_errors_name_the_flag(conf: str, tmp_path: Path) -> None:
    result = _cli("--env", "tiny", "-conf", conf, "--demo-steps", "0", cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == ("sb3-multisoc pretrain: error: --demo-steps=0 is not allowed; "
                                                      "expected an integer >= 1")
    result = _cli("--env", "tiny", "-conf", conf, "--expert", "robot", cwd=tmp_path)
    assert result.returncode == 2 and "--expert='robot' is not a built-in controller" in result.stderr


def test_cli_continues_a_run_and_refuses_other_settings(conf: str, tmp_path: Path) -> None:
    settings = PretrainSettings(demo_steps=64, epochs=2, batch_size=64)
    run = pretrain("recurrent_ppo", "tiny", config_file=conf, settings=settings, eval_episodes=0,
                   log_folder=str(tmp_path / "logs"), verbose=0, stop_after_epochs=1)
    result = _cli("-i", str(run), "--epochs", "3", cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == (
        f"sb3-multisoc pretrain: error: --epochs 3 cannot change the run that -i {str(run)!r} continues: it has "
        f"epochs=2 ({run / 'args.yml'})")
    result = _cli("-i", str(run), "--waypoints", cwd=tmp_path)
    assert result.returncode == 2 and "error: --waypoints cannot change the run that -i" in result.stderr
    result = _cli("-i", str(tmp_path / "missing"), cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.strip().splitlines()[-1].endswith(
        "no such directory (pretrain -i continues a pretraining run directory, logs/<algo>/<entry>_pretrain_<id>)")
    # the run's own settings may be repeated; this process's options (--time-limit, --verbose) are its own
    result = _cli("-i", str(run), "--epochs", "2", "--env", "tiny", "--verbose", "1", "--time-limit", "1h",
                  cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert f"continuing {run} at round 0, after 1 epochs" in result.stdout
    record = yaml.safe_load((run / "pretrain.yml").read_text())
    assert record["stopped"] is None and len(record["rounds"][0]["epochs"]) == 2
    assert record["continued"] == [f"sb3-multisoc pretrain -i {run} --epochs 2 --env tiny --verbose 1 "
                                   "--time-limit 1h"]
    assert (run / "command.txt").read_text().count("\n") == 2


@pytest.mark.slow
def test_cli_end_to_end(conf: str, tmp_path: Path) -> None:
    result = _cli("--env", "tiny", "-conf", conf, "--demo-steps", "64", "--epochs", "1", "--dagger-rounds", "1",
                  "--dagger-steps", "64", "--eval-episodes", "2", "--waypoints", "--seed", "1", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    run = tmp_path / "logs" / "recurrent_ppo" / "tiny_pretrain_1"
    record = yaml.safe_load((run / "pretrain.yml").read_text())
    assert record["command"].startswith("sb3-multisoc pretrain --env tiny")
    assert yaml.safe_load((run / "config.yml").read_text())["env_kwargs"]["robot"]["waypoints"] is True
    assert "train --env tiny -i" in result.stdout and (run / "R1H0.zip").is_file()
