"""Runs that stop at a time limit or a step count and continue with ``-i <run>``: the same run, exactly.

A run split in two at a rollout boundary must end with the parameters, the VecNormalize statistics and the
evaluations of the run that was not split (same seed), and keep one run directory with one ``progress.csv``.
"""

from __future__ import annotations

import copy
import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.vec_env import VecNormalize

from sb3_multisoc.run.resume import (
    RESUME_DIR,
    STATE_VERSION,
    StopCallback,
    migrate_resume_state,
    parse_duration,
    read_resume_state,
    resume_dir,
)
from sb3_multisoc.run.training import AppendingCSVOutputFormat, merge_env_kwargs, train

from .helpers import final_state

# 2 robots among 3 humans, 4 copies x 16 steps = 128 agent-steps a rollout; every part of the state that a
# rollout starts from is in play: VecNormalize (obs and reward), staggered clocks, a training-only reward,
# the Gumbel schedule, time limits within the budget (max_steps 20)
ENTRY = {
    "resume-test": {
        "policy": "MultiSocPolicy",
        "callback": ["sb3_multisoc.run.callbacks.GumbelTemperatureCallback"],
        "env": "R2H3",
        "n_timesteps": 640,
        "n_envs": 4,
        "n_steps": 16,
        "batch_size": 64,
        "n_epochs": 2,
        "learning_rate": "lin_1e-3",
        "normalize": {"norm_obs_keys": ["ego"]},
        "policy_kwargs": {"architecture": "compact"},
        "env_kwargs": {"mode": "respawn", "robot_area": 4.0, "robot_min_travel": 3.0, "max_steps": 20},
        "train_env_kwargs": {"reward": {"goal_reward": 10.0}},
        "vec_env_kwargs": {"stagger_time_limits": True},
    }
}
# the same without the staggered clocks, which keep the copies in this process: for simulator worker processes
ENTRY["resume-test-cpus"] = {**ENTRY["resume-test"], "vec_env_kwargs": {}}
# trained with the ORCA shield around a pillar: the shield acts on the restored robots' observations
ENTRY["resume-test-shield"] = {
    **ENTRY["resume-test"],
    "env_kwargs": {**ENTRY["resume-test"]["env_kwargs"], "obstacles": [{"center": [0.0, 0.0], "radius": 0.4}]},
    "vec_env_kwargs": {"stagger_time_limits": True, "shield": "orca"},
}
# PPO with a cloning term (its expert labels every rollout; the term fades over the run)
ENTRY["resume-test-imitation"] = {
    **ENTRY["resume-test"],
    "callback": ["sb3_multisoc.run.callbacks.GumbelTemperatureCallback",
                 {"sb3_multisoc.run.imitation.ImitationTermCallback": {"coef": 2.0, "anneal_updates": 8}}],
}
COMMON = {"seed": 3, "eval_freq": 256, "eval_episodes": 2, "verbose": 0, "num_threads": 1}


@pytest.fixture(scope="module")
def config_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("conf") / "resume.yml"
    path.write_text(yaml.safe_dump(ENTRY))
    return str(path)


@pytest.fixture(scope="module")
def whole_run(tmp_path_factory: pytest.TempPathFactory, config_file: str) -> Path:
    """The run that no stop interrupts (what every split run must end as)."""
    return train(env="resume-test", config_file=config_file, log_folder=str(tmp_path_factory.mktemp("whole")),
                 **COMMON)


def _final(run: Path) -> tuple[dict[str, th.Tensor], VecNormalize, list[dict[str, str]]]:
    model, normalize, rows = final_state(run)
    assert model.num_timesteps == 640
    return model.policy.state_dict(), normalize, rows


def assert_same_end(whole: Path, split: Path) -> None:
    """``split`` ended with the parameters, VecNormalize statistics and evaluations of ``whole``."""
    params_a, norm_a, evals_a = _final(whole)
    params_b, norm_b, evals_b = _final(split)
    assert params_a.keys() == params_b.keys()
    for key, value in params_a.items():
        assert th.equal(value, params_b[key]), key
    for key in ("mean", "var"):
        np.testing.assert_array_equal(getattr(norm_a.obs_rms["ego"], key), getattr(norm_b.obs_rms["ego"], key))
        np.testing.assert_array_equal(getattr(norm_a.ret_rms, key), getattr(norm_b.ret_rms, key))
    assert norm_a.obs_rms["ego"].count == norm_b.obs_rms["ego"].count and norm_a.ret_rms.count == norm_b.ret_rms.count
    assert evals_a == evals_b and [int(r["timesteps"]) for r in evals_a] == [256, 512]
    with open(split / "progress.csv") as handle:
        steps = [int(float(r["time/total_timesteps"])) for r in csv.DictReader(handle)]
    assert steps == [128, 256, 384, 512, 640]


@pytest.mark.slow
def test_run_split_at_a_boundary_ends_where_the_uninterrupted_run_ends(tmp_path: Path, config_file: str,
                                                                       whole_run: Path) -> None:
    split = train(env="resume-test", config_file=config_file, log_folder=str(tmp_path / "b"), stop_at=300,
                  **COMMON)
    assert not (split / "R2H3.zip").exists()
    assert resume_dir(split) == split / RESUME_DIR
    assert RecurrentPPO.load(split / RESUME_DIR / "model.zip").num_timesteps == 384  # the boundary after 300
    # the continued run takes its settings from the run directory, not from the command line
    continued = train(trained_agent=str(split), verbose=0, num_threads=1)
    assert continued == split
    assert RecurrentPPO.load(split / RESUME_DIR / "model.zip").num_timesteps == 640  # the state at its end
    assert_same_end(whole_run, split)
    assert len((split / "command.txt").read_text().splitlines()) == 2


@pytest.mark.slow
def test_a_finished_run_trained_further_ends_where_the_longer_run_ends(tmp_path: Path, config_file: str) -> None:
    """A run that reached its budget keeps its resumable state: ``-i RUN -n TOTAL`` goes on as a run to ``TOTAL``
    would have. With constant schedules: a schedule over the budget (``lin_`` rates, the Gumbel temperature) runs over
    the budget each part was given."""
    constant = {**COMMON, "hyperparams": {"learning_rate": 1e-3, "policy_kwargs.gumbel_schedule": {
        "start": 0.05, "base": 0.05, "min": 0.05}}}
    whole = train(env="resume-test", config_file=config_file, log_folder=str(tmp_path / "w"), **constant)
    short = train(env="resume-test", config_file=config_file, log_folder=str(tmp_path / "c"),
                  **{**constant, "n_timesteps": 384})
    assert (short / "R2H3.zip").exists() and RecurrentPPO.load(short / "R2H3.zip").num_timesteps == 384
    assert RecurrentPPO.load(short / RESUME_DIR / "model.zip").num_timesteps == 384
    again = train(trained_agent=str(short), verbose=0, num_threads=1)  # no -n: complete, nothing trained
    assert again == short and RecurrentPPO.load(short / "R2H3.zip").num_timesteps == 384
    assert train(trained_agent=str(short), n_timesteps=640, verbose=0, num_threads=1) == short
    assert_same_end(whole, short)


@pytest.mark.slow
def test_a_shielded_run_split_at_a_boundary_ends_where_the_uninterrupted_run_ends(tmp_path: Path,
                                                                                  config_file: str) -> None:
    whole = train(env="resume-test-shield", config_file=config_file, log_folder=str(tmp_path / "a"), **COMMON)
    split = train(env="resume-test-shield", config_file=config_file, log_folder=str(tmp_path / "b"), stop_at=300,
                  **COMMON)
    assert train(trained_agent=str(split), verbose=0, num_threads=1) == split
    assert_same_end(whole, split)
    # the periodic evaluations validate the policy as it acts: through the shield
    callbacks = yaml.safe_load((whole / "config.yml").read_text())["run_callbacks"]
    evaluation = next(c for c in callbacks if isinstance(c, dict) and "PaperEvalCallback" in next(iter(c)))
    assert next(iter(evaluation.values()))["shield"] == "orca"
    # and the shield changed the run: the same entry without it ends elsewhere
    unshielded = train(env="resume-test-shield", config_file=config_file, log_folder=str(tmp_path / "c"),
                       hyperparams={"vec_env_kwargs.shield": None}, **COMMON)
    params_a, params_c = _final(whole)[0], _final(unshielded)[0]
    assert any(not th.equal(params_a[key], params_c[key]) for key in params_a)


@pytest.mark.slow
def test_a_run_with_the_imitation_term_split_at_a_boundary_ends_where_the_uninterrupted_run_ends(
        tmp_path: Path, config_file: str, whole_run: Path) -> None:
    whole = train(env="resume-test-imitation", config_file=config_file, log_folder=str(tmp_path / "a"), **COMMON)
    split = train(env="resume-test-imitation", config_file=config_file, log_folder=str(tmp_path / "b"),
                  stop_at=300, **COMMON)
    assert train(trained_agent=str(split), verbose=0, num_threads=1) == split
    assert_same_end(whole, split)
    with open(split / "progress.csv") as handle:
        weights = [float(r["imitation/weight"]) for r in csv.DictReader(handle)]
    assert weights == [2.0 * (1 - k / 8) for k in range(5)]
    # and the term changed the run
    params_a, params_c = _final(whole)[0], _final(whole_run)[0]
    assert any(not th.equal(params_a[key], params_c[key]) for key in params_a)


#: a run of ENTRY["resume-test"] (COMMON's settings) stopped at 384 agent-steps by the code of version 1 of the
#: state (a pickle: ``state.pkl`` and ``vecnormalize.pkl``), as the states in ``training_state/`` were written
VERSION_1_RUN = Path(__file__).parent / "data" / "resume_v1_run"
TRAINING_STATES = sorted((Path(__file__).parents[1] / "training_state").glob(f"*/{RESUME_DIR}"))


def test_the_state_is_data_not_a_pickle(tmp_path: Path, config_file: str) -> None:
    run = train(env="resume-test", config_file=config_file, log_folder=str(tmp_path), stop_at=1,
                **{**COMMON, "eval_freq": 0})
    folder = run / RESUME_DIR
    assert sorted(p.name for p in folder.iterdir()) == ["model.zip", "state.json", "state.npz"]
    document = json.loads((folder / "state.json").read_text())
    assert document["version"] == STATE_VERSION == 2 and document["format"] == "sb3-multisoc resumable state"
    with np.load(folder / "state.npz", allow_pickle=False) as arrays:
        assert len(arrays.files) > 20
    state = read_resume_state(folder)
    assert state["num_timesteps"] == 128
    assert state["normalize"]["norm_obs_keys"] == ["ego"] and state["normalize"]["obs_rms"]["ego"].count > 1
    assert len(state["simulator"].batch.worlds) == 4
    # a state of another format or version is refused, naming both
    document["version"] = 99
    (folder / "state.json").write_text(json.dumps(document))
    with pytest.raises(ValueError, match="version 99.*reads 'sb3-multisoc resumable state' version 2"):
        read_resume_state(folder)


#: how far (relative to the distance its last two updates moved the parameters, from 384 to 640 agent-steps) the
#: continued version-1 fixture may end from the uninterrupted run computed here: the fixture's first half was computed
#: on another CPU, whose kernels round differently, and the last bits' differences grow through the rollouts (measured:
#: 2.5%, here and under ATEN_CPU_CAPABILITY=default; a state restored wrongly, another rollout or minibatch order,
#: moves them by the whole distance)
VERSION_1_TOLERANCE = 0.1


def assert_close_end(whole: Path, split: Path, start: Path) -> None:
    """``split`` ended where ``whole`` ended, up to the rounding of another CPU (:data:`VERSION_1_TOLERANCE`), from the
    parameters in ``start`` (a model .zip): the same evaluation steps and VecNormalize counts, statistics within
    rtol 1e-3 (measured: 1.5e-5)."""
    params_a, norm_a, evals_a = _final(whole)
    params_b, norm_b, evals_b = _final(split)
    first = RecurrentPPO.load(start, device="cpu").policy.state_dict()
    assert params_a.keys() == params_b.keys() == first.keys()
    distance = sum(float(((params_a[k] - params_b[k]).double() ** 2).sum()) for k in params_a) ** 0.5
    moved = sum(float(((params_a[k] - first[k]).double() ** 2).sum()) for k in params_a) ** 0.5
    assert distance <= VERSION_1_TOLERANCE * moved, (distance, moved)
    for key in ("mean", "var"):
        for a, b in ((norm_a.obs_rms["ego"], norm_b.obs_rms["ego"]), (norm_a.ret_rms, norm_b.ret_rms)):
            np.testing.assert_allclose(getattr(b, key), getattr(a, key), rtol=1e-3, atol=1e-8)
    assert norm_a.obs_rms["ego"].count == norm_b.obs_rms["ego"].count and norm_a.ret_rms.count == norm_b.ret_rms.count
    assert [r["timesteps"] for r in evals_a] == [r["timesteps"] for r in evals_b] == ["256", "512"]


@pytest.mark.slow
def test_a_version_1_state_is_migrated_and_continues_where_the_uninterrupted_run_ends(tmp_path: Path,
                                                                                       whole_run: Path) -> None:
    """A version-1 state continues only once migrated on purpose (it is a pickle); then it ends where the
    uninterrupted run computed here ends, within the rounding of the CPU that computed the fixture's first half,
    and two continuations computed here end bit for bit the same."""
    run = tmp_path / "run"
    shutil.copytree(VERSION_1_RUN, run)
    assert (run / RESUME_DIR / "state.pkl").is_file()
    with pytest.raises(ValueError, match="pickled version-1 resumable state.*sb3-multisoc migrate .* --trust-pickle"):
        train(trained_agent=str(run), verbose=0, num_threads=1)
    assert migrate_resume_state(run, trust_pickle=True) is True
    again = Path(shutil.copytree(run, tmp_path / "again"))
    assert train(trained_agent=str(run), verbose=0, num_threads=1) == run
    assert train(trained_agent=str(again), verbose=0, num_threads=1) == again
    assert_same_end(run, again)
    assert_close_end(whole_run, run, VERSION_1_RUN / RESUME_DIR / "model.zip")


def test_migrating_a_version_1_state_writes_data_and_keeps_every_field(tmp_path: Path) -> None:
    folder = tmp_path / RESUME_DIR
    shutil.copytree(VERSION_1_RUN / RESUME_DIR, folder)
    with open(folder / "state.pkl", "rb") as handle:
        import pickle

        old = pickle.load(handle)
    with pytest.raises(ValueError, match="unpickling a file runs whatever code it names"):
        migrate_resume_state(tmp_path)  # without trust_pickle
    assert migrate_resume_state(tmp_path, trust_pickle=True) is True
    assert sorted(p.name for p in folder.iterdir()) == ["model.zip", "state.json", "state.npz"]
    assert migrate_resume_state(folder, trust_pickle=True) is False  # already data
    new = read_resume_state(folder)
    assert new["num_timesteps"] == old["num_timesteps"] == 384
    np.testing.assert_array_equal(new["normalize"]["returns"], old["normalize_returns"])
    for key in ("_last_obs", "_last_original_obs"):
        for name, value in old["model"][key].items():
            np.testing.assert_array_equal(new["model"][key][name], value)
    assert list(new["model"]["ep_info_buffer"]) == list(old["model"]["ep_info_buffer"])
    old_sim, new_sim = old["simulator"], new["simulator"]
    for a, b in zip(old_sim.batch.worlds, new_sim.batch.worlds, strict=True):
        np.testing.assert_array_equal(a.position, b.position)
        assert a.step_count == b.step_count
    # the worlds' arrays are views of the batch's again, as after unpickling
    assert np.shares_memory(new_sim.batch.worlds[1].position, new_sim.batch.position)
    assert [r.bit_generator.state for r in old_sim._rngs] == [r.bit_generator.state for r in new_sim._rngs]
    assert th.equal(new["rng"]["torch"], old["rng"]["torch"]) and new["rng"]["python"] == old["rng"]["python"]


@pytest.mark.skipif(not TRAINING_STATES, reason="no training_state/ in this checkout")
@pytest.mark.parametrize("folder", TRAINING_STATES, ids=lambda p: p.parent.name)
def test_committed_training_states_are_data(folder: Path) -> None:
    """Every state in ``training_state/`` is version 2 (migrated): it loads without unpickling anything."""
    assert not (folder / "state.pkl").exists() and not (folder / "vecnormalize.pkl").exists()
    state = read_resume_state(folder)
    assert state["num_timesteps"] > 0 and state["simulator"].n_envs > 0
    # and their simulators still step with this version's code (what -i checks on a copy before continuing)
    simulator = copy.deepcopy(state["simulator"])
    simulator.step(np.zeros((simulator.n_envs, 2), dtype=np.float32))


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sb3_multisoc", "train", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
def test_cli_time_limit_saves_resumable_state_and_the_continued_run_ends_where_the_uninterrupted_run_ends(
        tmp_path: Path, config_file: str, whole_run: Path) -> None:
    """``--time-limit`` stops at a rollout boundary (which one depends on the clock), saves the state and exits 0;
    ``-i <run>`` then ends with what the run that was not stopped ends with (``whole_run``: the same settings)."""
    settings = ["--env", "resume-test", "-conf", config_file, "--seed", "3", "--eval-freq", "256", "--eval-episodes",
                "2", "--num-threads", "1", "--verbose", "0"]
    # 0.3 s: past it once the first rollouts (a fraction of a second each, the slowest times 1.5) are done
    result = _cli(*settings, "--time-limit", "0.3s", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    run = tmp_path / "logs" / "recurrent_ppo" / "resume-test_1"
    assert "continue with: sb3-multisoc train -i" in result.stdout
    steps = RecurrentPPO.load(run / RESUME_DIR / "model.zip").num_timesteps
    assert steps < 640 and steps % 128 == 0
    assert not (run / "R2H3.zip").exists()
    # one more rollout, stopping by step count, then to the end
    result = _cli("-i", str(run), "--stop-at", str(steps + 1), "--num-threads", "1", "--verbose", "0", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    assert RecurrentPPO.load(run / RESUME_DIR / "model.zip").num_timesteps == steps + 128
    result = _cli("-i", str(run), "--num-threads", "1", "--verbose", "0", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    assert RecurrentPPO.load(run / RESUME_DIR / "model.zip").num_timesteps == 640  # kept at the end
    assert_same_end(whole_run, run)
    assert len((run / "command.txt").read_text().splitlines()) == 3


@pytest.mark.slow
def test_time_limit_with_simulator_worker_processes_is_refused_up_front(tmp_path: Path, config_file: str) -> None:
    """The simulators of ``--num-cpus 2`` live in worker processes, whose state the resumable state cannot hold:
    ``--time-limit`` (and ``--stop-at``) refuse it with a one-line error before training, not at the deadline."""
    for stop in (["--time-limit", "1h"], ["--stop-at", "128"]):
        result = _cli("--env", "resume-test-cpus", "-conf", config_file, "--seed", "3", "--num-cpus", "2",
                      "--num-threads", "1", "--verbose", "0", *stop, cwd=tmp_path)
        assert result.returncode == 2, (result.stdout[-1000:], result.stderr[-2000:])
        assert "Traceback" not in result.stderr, result.stderr[-2000:]
        assert "num_cpus 0 or 1" in result.stderr.strip().splitlines()[-1], result.stderr[-2000:]
    assert not list(tmp_path.glob(f"logs/recurrent_ppo/*/{RESUME_DIR}"))


def test_continuing_a_run_rejects_new_settings_and_missing_state(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no resumable state"):
        train(trained_agent=str(tmp_path))
    (tmp_path / RESUME_DIR).mkdir()
    (tmp_path / RESUME_DIR / "state.json").write_bytes(b"")
    (tmp_path / RESUME_DIR / "model.zip").write_bytes(b"")
    with pytest.raises(ValueError, match="-params cannot change a run"):
        train(trained_agent=str(tmp_path), hyperparams={"learning_rate": 1e-3})


@pytest.mark.parametrize(("text", "seconds"), [("2h30m", 9000.0), ("90m", 5400.0), ("45s", 45.0), ("1.5h", 5400.0),
                                               ("3600", 3600.0), (120, 120.0), ("1h0m30s", 3630.0)])
def test_parse_duration(text: str | int, seconds: float) -> None:
    assert parse_duration(text) == seconds


@pytest.mark.parametrize("text", ["", "soon", "2x", "-5", "0", "h"])
def test_parse_duration_rejects_bad_input(text: str) -> None:
    with pytest.raises(ValueError, match="time limit"):
        parse_duration(text)


def test_stop_callback_rejects_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="time_limit"):
        StopCallback(tmp_path, time_limit=0)
    with pytest.raises(ValueError, match="stop_at"):
        StopCallback(tmp_path, stop_at=-1)


def test_merge_env_kwargs_is_one_level_deep() -> None:
    base = {"mode": "respawn", "reward": {"collision_penalty": -10.0}}
    merged = merge_env_kwargs(base, {"reward": {"goal_reward": 10.0}, "max_steps": 99})
    assert merged == {"mode": "respawn", "reward": {"collision_penalty": -10.0, "goal_reward": 10.0}, "max_steps": 99}
    assert base == {"mode": "respawn", "reward": {"collision_penalty": -10.0}}
    with pytest.raises(ValueError, match="train_env_kwargs"):
        merge_env_kwargs(base, ["reward"])  # type: ignore[arg-type]


def test_appending_csv_keeps_rows_and_adds_columns(tmp_path: Path) -> None:
    """The SB3 internals AppendingCSVOutputFormat relies on: CSVOutputFormat's file/keys/separator/quotechar."""
    path = tmp_path / "progress.csv"
    first = AppendingCSVOutputFormat(str(path))
    first.write({"a": 1, "b": 2}, {"a": None, "b": None})
    first.close()
    second = AppendingCSVOutputFormat(str(path))
    second.write({"a": 3, "b": 4, "c": 5}, {"a": None, "b": None, "c": None})
    second.close()
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["a"], r["b"], r["c"]) for r in rows] == [("1", "2", ""), ("3", "4", "5")]
