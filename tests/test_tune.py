"""``sb3-multisoc tune``: tiny real studies (in-process, two processes on one journal, a killed process), the
reports, and the errors for bad search spaces and options."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from .conftest import require_dev

optuna = require_dev("optuna")

from optuna.trial import TrialState  # noqa: E402

from sb3_multisoc.run.tune import (  # noqa: E402
    apply_params,
    default_search_file,
    load_search_space,
    make_storage,
    parse_search_space,
    tune,
)
from sb3_multisoc.run.zoo import load_hyperparams  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# batch_size stays the entry's 128 (half a rollout of 4 copies x 2 robots x 32 steps); "1e-4" without a dot is
# a string to YAML, and the search space reads it as a number
TINY_SPACE = """
R2H0-tiny:
  learning_rate: {type: float, low: 1e-4, high: 3.0e-3, log: true}
  n_epochs: {type: int, low: 1, high: 2}
  policy_kwargs.log_std_init: {type: float, low: -1.0, high: 0.0}
"""
#: one rollout, one evaluation: the cheapest trial
CHEAP = ["-n", "256", "--eval-freq", "256", "--eval-episodes", "2"]


@pytest.fixture(autouse=True)
def torch_threads() -> Iterator[None]:
    """In-process trials set torch's process-wide thread count (one thread each: on a shared machine, more
    threads spin against the other processes); the other tests get theirs back."""
    import torch as th

    threads = th.get_num_threads()
    yield
    th.set_num_threads(threads)


@pytest.fixture
def space(tmp_path: Path) -> Path:
    path = tmp_path / "space.yml"
    path.write_text(TINY_SPACE)
    return path


def tune_command(space: Path, storage: str, study: str, log_folder: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "sb3_multisoc", "tune", "--env", "R2H0-tiny", "--search-space", str(space),
            "--storage", storage, "--study-name", study, "-f", str(log_folder), "--sampler", "random",
            "--device", "cpu", "--num-threads", "1", *args]


def run_env() -> dict[str, str]:
    # the subprocesses import this checkout, wherever pytest runs
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def load(storage: str, study: str) -> optuna.Study:
    return optuna.load_study(study_name=study, storage=make_storage(storage))


def run_dir_of(trial: optuna.trial.FrozenTrial) -> Path:
    return Path(trial.user_attrs["run_dir"])


@pytest.mark.slow
def test_tiny_study_in_process_writes_best_entry_and_reports(tmp_path: Path, space: Path) -> None:
    started = time.perf_counter()
    result = tune("R2H0-tiny", search_space=space, n_trials=3, n_jobs=2, sampler="random", pruner="none",
                  n_timesteps=512, eval_freq=256, eval_episodes=2, seed=7, log_folder=tmp_path / "logs",
                  study_name="tiny", device="cpu")
    print(f"3 trials of 512 agent-steps (2 evaluations of 2 episodes), 2 threads: "
          f"{time.perf_counter() - started:.1f} s")
    study = result.study
    assert result.directory == tmp_path / "logs" / "tune" / "tiny"
    trials = sorted(study.trials, key=lambda t: t.number)
    assert [t.number for t in trials] == [0, 1, 2]
    assert all(t.state == TrialState.COMPLETE for t in trials)
    for t in trials:
        run_dir = run_dir_of(t)
        assert run_dir.parent.parent == result.directory / f"trial_{t.number}"
        with open(run_dir / "evaluations.csv") as handle:
            rows = list(csv.DictReader(handle))
        # every periodic evaluation was reported; the objective is the last one
        assert [int(r["timesteps"]) for r in rows] == [256, 512]
        assert [t.intermediate_values[k] for k in sorted(t.intermediate_values)] == [
            float(r["success_rate"]) for r in rows]
        assert t.value == float(rows[-1]["success_rate"])
        assert yaml.safe_load((run_dir / "args.yml").read_text())["seed"] == 7 + t.number
        config = yaml.safe_load((run_dir / "config.yml").read_text())
        assert config["learning_rate"] == t.params["learning_rate"]
        assert config["n_epochs"] == t.params["n_epochs"]
        # the dotted key set one field of the entry's policy_kwargs and kept the others
        assert config["policy_kwargs"]["log_std_init"] == t.params["policy_kwargs.log_std_init"]
        assert config["policy_kwargs"]["architecture"] == "compact"
        assert "sb3-multisoc train --algo recurrent_ppo --env R2H0-tiny -n 512" in (run_dir / "command.txt"
                                                                                     ).read_text()

    best = study.best_trial
    assert result.best_file == result.directory / "best.yml"
    env_id, params = load_hyperparams("recurrent_ppo", "tiny", result.best_file)
    assert env_id == "R2H0"
    assert params["learning_rate"] == best.params["learning_rate"]
    assert params["n_epochs"] == best.params["n_epochs"]
    assert params["policy_kwargs"] == {"architecture": "compact",
                                       "log_std_init": best.params["policy_kwargs.log_std_init"]}
    _, entry = load_hyperparams("recurrent_ppo", "R2H0-tiny")
    assert {k: v for k, v in params.items() if k not in ("learning_rate", "n_epochs", "policy_kwargs")} == {
        k: v for k, v in entry.items() if k not in ("learning_rate", "n_epochs", "policy_kwargs")}

    with open(result.directory / "trials.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["number"], r["state"]) for r in rows] == [("0", "COMPLETE"), ("1", "COMPLETE"), ("2", "COMPLETE")]
    assert float(rows[best.number]["params_learning_rate"]) == best.params["learning_rate"]
    summary = (result.directory / "summary.md").read_text()
    assert "| trial | state | value | learning_rate | n_epochs | policy_kwargs.log_std_init |" in summary
    assert "## Parameter importances" in summary and f"best: trial {best.number}" in summary
    assert (result.directory / "history.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(result.directory.rglob(".*tmp*")), "temporary files left behind"


@pytest.mark.slow
def test_a_pruned_trial_stops_training_at_its_evaluation(tmp_path: Path, space: Path) -> None:
    # a pruner that prunes every reported value (success rates are >= 0): the first evaluation stops the run
    pruner = optuna.pruners.ThresholdPruner(upper=-0.5)
    result = tune("R2H0-tiny", search_space=space, n_trials=1, pruner=pruner, n_timesteps=768, eval_freq=256,
                  eval_episodes=2, log_folder=tmp_path / "logs", num_threads=1, device="cpu")
    (trial,) = result.study.trials
    assert trial.state == TrialState.PRUNED
    assert list(trial.intermediate_values) == [0]
    with open(run_dir_of(trial) / "evaluations.csv") as handle:
        assert [int(r["timesteps"]) for r in csv.DictReader(handle)] == [256]  # not 512 and 768
    assert result.best_file is None and not (result.directory / "best.yml").exists()
    summary = (result.directory / "summary.md").read_text()
    assert "| 0 | PRUNED |" in summary and "no complete trial" in summary
    assert (result.directory / "history.png").is_file()


@pytest.mark.slow
def test_two_processes_share_one_journal_file(tmp_path: Path, space: Path) -> None:
    journal = str(tmp_path / "study.journal")
    logs = tmp_path / "logs"
    started = time.perf_counter()
    # different seeds: processes with one seed would sample the same first points
    procs = [subprocess.Popen(tune_command(space, journal, "shared", logs, *CHEAP, "--n-trials", "2", "--seed",
                                           str(seed)), env=run_env(), cwd=tmp_path, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for seed in (0, 100)]
    outputs = [p.communicate(timeout=600)[0] for p in procs]
    print(f"two processes of 2 trials of 256 agent-steps: {time.perf_counter() - started:.1f} s")
    assert [p.returncode for p in procs] == [0, 0], outputs
    trials = load(journal, "shared").trials
    numbers = [t.number for t in trials]
    assert sorted(numbers) == [0, 1, 2, 3], numbers  # the union of both processes' trials, each number once
    assert all(t.state == TrialState.COMPLETE for t in trials)
    workers = {t.user_attrs["worker"] for t in trials}
    assert len(workers) == 2 and all(sum(t.user_attrs["worker"] == w for t in trials) == 2 for w in workers)
    assert len({run_dir_of(t) for t in trials}) == 4
    assert (logs / "tune" / "shared" / "best.yml").is_file()


def _wait_for_running_trial(storage: str, study: str, proc: subprocess.Popen, timeout: float = 300
                            ) -> optuna.trial.FrozenTrial:
    """A RUNNING trial of ``study`` whose training has started (its run directory has config.yml)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the tune process ended before it could be killed mid-trial"
        try:
            trials = load(storage, study).trials
        except KeyError:  # the study is not created yet
            trials = []
        for trial in trials:
            trial_dir = trial.user_attrs.get("trial_dir")
            if trial.state == TrialState.RUNNING and trial_dir and list(Path(trial_dir).glob("*/*/config.yml")):
                return trial
        time.sleep(0.2)
    raise AssertionError(f"no running trial within {timeout} s")


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "sig", "expected"), [
    pytest.param("journal", signal.SIGKILL, TrialState.RUNNING, id="journal-SIGKILL"),
    pytest.param("sqlite-heartbeat", signal.SIGKILL, TrialState.FAIL, id="sqlite-heartbeat-SIGKILL"),
    pytest.param("journal", signal.SIGTERM, TrialState.FAIL, id="journal-SIGTERM"),
])
def test_a_killed_process_leaves_the_study_readable_and_the_next_continues_it(
    tmp_path: Path, space: Path, kind: str, sig: signal.Signals, expected: TrialState
) -> None:
    """A signal in the middle of a trial. After SIGKILL, Optuna leaves that trial RUNNING in a journal file (the
    journal has no heartbeat); with an RDB storage and --heartbeat-interval, the next process marks it FAIL.
    SIGTERM is handled like Ctrl-C: the trial is marked FAIL before the process exits."""
    storage = str(tmp_path / "study.journal") if kind == "journal" else f"sqlite:///{tmp_path / 'study.db'}"
    extra = ["--heartbeat-interval", "1"] if kind == "sqlite-heartbeat" else []
    logs = tmp_path / "logs"
    command = tune_command(space, storage, "killed", logs, "-n", "512", "--eval-freq", "256", "--eval-episodes",
                           "2", *extra)
    with open(tmp_path / "first.log", "w") as log:
        first = subprocess.Popen([*command, "--n-trials", "3"], env=run_env(), cwd=tmp_path, stdout=log,
                                 stderr=subprocess.STDOUT)
        try:
            killed = _wait_for_running_trial(storage, "killed", first)
        finally:
            first.send_signal(sig)
            first.wait(timeout=120)
    assert first.returncode == (-signal.SIGKILL if sig == signal.SIGKILL else 128 + signal.SIGTERM)

    before = {t.number: t.state for t in load(storage, "killed").trials}  # still readable
    assert before[killed.number] == (TrialState.RUNNING if sig == signal.SIGKILL else TrialState.FAIL)
    if extra:
        time.sleep(2.5)  # past the grace period (twice the heartbeat interval) after the last heartbeat
    started = time.perf_counter()
    second = subprocess.run([*command, "--n-trials", "1", "--seed", "50"], env=run_env(), cwd=tmp_path,
                            capture_output=True, text=True, timeout=600)
    print(f"the next process (1 trial of 512 agent-steps): {time.perf_counter() - started:.1f} s")
    assert second.returncode == 0, second.stdout + second.stderr

    after = {t.number: t for t in load(storage, "killed").trials}
    new = sorted(set(after) - set(before))
    assert len(new) == 1 and new[0] > max(before), (before, sorted(after))
    assert after[new[0]].state == TrialState.COMPLETE
    assert sum(t.state == TrialState.COMPLETE for t in after.values()) == sum(
        s == TrialState.COMPLETE for s in before.values()) + 1
    assert after[killed.number].state == expected
    summary = (logs / "tune" / "killed" / "summary.md").read_text()
    assert f"| {killed.number} | {expected.name} |" in summary


# --- validation: no training ------------------------------------------------------------------------------------

@pytest.mark.parametrize(("space", "match"), [
    ({"learning_rate": {"type": "floaty", "low": 1e-5, "high": 1e-3}}, r"learning_rate: type='floaty' is not one"),
    ({"learning_rate": {"type": "float", "low": 1e-3, "high": 1e-5}}, r"learning_rate: low=0.001 > high=1e-05"),
    ({"lerning_rate": {"type": "float", "low": 1e-5, "high": 1e-3}}, r"unknown hyperparameter 'lerning_rate'.*"
                                                                     r"Did you mean 'learning_rate'"),
    ({"n_epochs": {"type": "int", "low": 1, "hi": 3}}, r"n_epochs: unknown key 'hi' for type 'int'"),
    ({"n_epochs": {"type": "int", "low": 1.5, "high": 3}}, r"n_epochs: low=1.5 must be an integer"),
    ({"ent_coef": {"type": "float", "low": 0.0, "high": 0.1, "log": True}}, r"ent_coef: log=true needs low > 0"),
    ({"batch_size": {"type": "categorical", "choices": []}}, r"batch_size: choices=\[\] must be a non-empty"),
    ({"batch_size": {"type": "categorical", "choices": [[64, 64]]}}, r"choice \[64, 64\] must be a number"),
    ({"n_timesteps": {"type": "int", "low": 1, "high": 3}}, r"'n_timesteps' cannot be searched"),
    ({"n_steps.x": {"type": "int", "low": 1, "high": 3}}, r"'n_steps.x' sets a field of 'n_steps'.*not a mapping"),
    ({"policy_kwargs": {"type": "categorical", "choices": ["a"]},
      "policy_kwargs.n_head": {"type": "int", "low": 1, "high": 3}}, r"keep one of them"),
    ({"learning_rate": 0.001}, r"learning_rate: 0.001 must be a mapping with a 'type'"),
    ({}, r"must be a non-empty mapping"),
])
def test_bad_search_spaces_are_rejected(space: dict, match: str) -> None:
    _, base = load_hyperparams("recurrent_ppo", "R2H0-tiny")
    with pytest.raises(ValueError, match=match):
        parse_search_space(space, "recurrent_ppo", where="test.yml:R2H0-tiny", base=base)


def test_search_space_files(tmp_path: Path, space: Path) -> None:
    distributions = load_search_space("recurrent_ppo", "R2H0-tiny", space)
    assert distributions["learning_rate"].low == 1e-4 and distributions["learning_rate"].log
    assert apply_params({"policy_kwargs": {"architecture": "compact"}}, {"policy_kwargs.log_std_init": -0.5}) == {
        "policy_kwargs": {"architecture": "compact", "log_std_init": -0.5}}
    with pytest.raises(ValueError, match=r"no search space 'R2H0-tin' \(and no 'default'\).*Did you mean 'R2H0-tiny'"):
        load_search_space("recurrent_ppo", "R2H0-tin", space)
    with pytest.raises(ValueError, match="does not exist"):
        load_search_space("recurrent_ppo", "R2H0-tiny", tmp_path / "missing.yml")
    # the shipped file: each entry fits its entry of recurrent_ppo.yml (`default` the paper's default)
    table = yaml.safe_load(default_search_file("recurrent_ppo").read_text())
    assert "default" in table and "R2H0-tiny" in table
    for entry in table:
        _, base = load_hyperparams("recurrent_ppo", entry)
        assert load_search_space("recurrent_ppo", entry, base=base)
    # an entry without a space of its own gets `default`
    assert set(load_search_space("recurrent_ppo", "R1H20")) == set(table["default"])


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"n_trials": 0}, r"n_trials=0: must be an integer >= 1"),
    ({"n_jobs": 0}, r"n_jobs=0: must be an integer >= 1"),
    ({"n_timesteps": 0}, r"n_timesteps=0: must be an agent-step budget >= 1"),
    ({"eval_episodes": 0}, r"eval_episodes=0: must be an integer >= 1"),
    ({"n_timesteps": 256, "eval_freq": 512}, r"eval_freq=512: must be an integer in \[1, n_timesteps=256\]"),
    ({"eval_freq": 0}, r"eval_freq=0"),
    ({"sampler": "grid"}, r"--sampler 'grid': must be one of \['tpe', 'random'\]"),
    ({"pruner": "hyperband"}, r"--pruner 'hyperband': must be one of \['median', 'none'\]"),
    ({"study_name": "a/b"}, r"--study-name 'a/b'"),
    ({"seed": -1}, r"seed=-1: must be an integer >= 0"),
    ({"storage": "x.journal", "heartbeat_interval": 1}, r"--heartbeat-interval 1 needs an RDB --storage URL"),
    ({"config_file": "missing.yml"}, r"config file 'missing.yml' does not exist"),
    ({"storage": "study.db"}, r"--storage 'study.db' looks like an SQLite database: give it as the URL "
                              r"sqlite:///study.db"),
])
def test_bad_options_fail_before_any_trial(tmp_path: Path, space: Path, kwargs: dict, match: str,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    options = {"search_space": space, "n_timesteps": 256, "log_folder": tmp_path / "logs", "device": "cpu", **kwargs}
    with pytest.raises(ValueError, match=match):
        tune("R2H0-tiny", **options)
    assert not (tmp_path / "logs").exists() and not (tmp_path / "x.journal").exists()


def test_a_shared_study_must_keep_its_settings(tmp_path: Path, space: Path) -> None:
    journal = str(tmp_path / "study.journal")
    study = optuna.create_study(storage=make_storage(journal), study_name="s", direction="maximize")
    study.set_user_attr("sb3_multisoc", {"algo": "recurrent_ppo", "entry": "R2H0-tiny", "env_id": "R2H0",
                                         "n_timesteps": 512})
    with pytest.raises(ValueError, match=r"was run with n_timesteps=512; this command has n_timesteps=256"):
        tune("R2H0-tiny", search_space=space, storage=journal, study_name="s", n_timesteps=256,
             log_folder=tmp_path / "logs", device="cpu")
    assert not study.trials


@pytest.mark.slow  # a subprocess
def test_cli_reports_bad_input(tmp_path: Path, space: Path) -> None:
    bad = tmp_path / "bad.yml"
    bad.write_text("R2H0-tiny:\n  learning_rate: {type: float, low: 1.0e-3, high: 1.0e-5}\n")
    result = subprocess.run([sys.executable, "-m", "sb3_multisoc", "tune", "--env", "R2H0-tiny",
                             "--search-space", str(bad), "-n", "256"], env=run_env(), cwd=tmp_path,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 2
    assert "sb3-multisoc tune: error: bad.yml:R2H0-tiny: learning_rate: low=0.001 > high=1e-05" in result.stderr
    assert not (tmp_path / "logs").exists()
