"""Files that cannot run code, and bad input that ends in one error line: a run directory's dotted paths, its
``config.yml``/``args.yml``, zoo entries, grids, output folders and sizes (issue 44)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import yaml

from sb3_multisoc.run import spec
from sb3_multisoc.run.cli import main
from sb3_multisoc.run.zoo import load_hyperparams

GUMBEL = "sb3_multisoc.run.callbacks.GumbelTemperatureCallback"


def fails(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """Run the CLI in-process; it must exit 2 with one error line (no traceback), which is returned."""
    with pytest.raises(SystemExit) as exited:
        main(list(argv))
    assert exited.value.code == 2
    err = "\n".join(line for line in capsys.readouterr().err.splitlines() if not line.startswith("note: "))
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny run stopped half-way, with its resumable state (``train -i`` continues it)."""
    logs = tmp_path_factory.mktemp("logs")
    assert main(["train", "--env", "R2H0-tiny", "--seed", "0", "--verbose", "0", "-n", "512", "--stop-at", "256",
                 "-f", str(logs)]) == 0
    return logs / "recurrent_ppo" / "R2H0-tiny_1"


def _copy(run: Path, tmp_path: Path, config: dict | str | None = None, args: dict | str | None = None) -> Path:
    """A copy of ``run`` whose ``config.yml``/``args.yml`` are changed (a dict: merged in; a str: the text)."""
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    for name, change in (("config.yml", config), ("args.yml", args)):
        if isinstance(change, dict):
            content = {**yaml.safe_load((copy / name).read_text()), **change}
            (copy / name).write_text(yaml.safe_dump({k: v for k, v in content.items() if v is not None}))
        elif isinstance(change, str):
            (copy / name).write_text(change)
    return copy


POPEN = {"subprocess.Popen": {"args": ["touch", "PWNED"]}}


@pytest.mark.parametrize(
    ("change", "key", "path"),
    [
        ({"callback": [POPEN, GUMBEL]}, "callback", "subprocess.Popen"),
        # a module of ours, then an attribute that is another module: refused, never walked
        ({"callback": ["sb3_multisoc.run.spec.importlib", GUMBEL]}, "callback", "sb3_multisoc.run.spec.importlib"),
        # one of our classes, but not a callback
        ({"callback": ["sb3_multisoc.run.spec.EntrySpec", GUMBEL]}, "callback", "sb3_multisoc.run.spec.EntrySpec"),
        ({"policy_kwargs": {"architecture": "compact", "activation_fn": "subprocess.Popen"}},
         "policy_kwargs.activation_fn", "subprocess.Popen"),
        ({"policy_kwargs": {"architecture": "compact", "optimizer_class": GUMBEL}},
         "policy_kwargs.optimizer_class", GUMBEL),
        ({"policy_kwargs": {"architecture": "compact", "features_extractor_class": "torch.nn.ReLU"}},
         "policy_kwargs.features_extractor_class", "torch.nn.ReLU"),
    ],
)
def test_a_run_directory_names_only_classes_of_our_packages(stopped_run, tmp_path, capsys, monkeypatch, change, key,
                                                            path) -> None:
    monkeypatch.chdir(tmp_path)
    run = _copy(stopped_run, tmp_path, config=change)
    command = (run / "command.txt").read_text()
    err = fails(capsys, "train", "-i", str(run), "--verbose", "0")
    assert f"{key}={path!r} is refused" in err and str(run / "config.yml") in err and "--trust-run" in err
    assert not (tmp_path / "PWNED").exists()
    assert (run / "command.txt").read_text() == command, "nothing is written before the checks pass"


def test_trust_run_lets_a_run_directory_name_any_class(stopped_run, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    # collections.OrderedDict resolves and is made (the zoo's convention), and then it is not a callback
    run = _copy(stopped_run, tmp_path, config={"callback": ["collections.OrderedDict", GUMBEL]})
    err = fails(capsys, "train", "-i", str(run), "--verbose", "0", "--trust-run")
    assert "made a OrderedDict, not a callback" in err
    # torch's activations are allowed without the flag: the run continues to its budget
    run = _copy(stopped_run, tmp_path / "b", config={
        "policy_kwargs": {"architecture": "compact", "activation_fn": "torch.nn.ReLU"}})
    assert main(["train", "-i", str(run), "--verbose", "0", "--num-threads", "1"]) == 0
    assert (run / "R2H0.zip").is_file() and (run / "resume" / "model.zip").is_file()  # its state at the end


def test_a_conf_file_keeps_the_zoos_convention(tmp_path, capsys) -> None:
    config = _tiny(tmp_path, callback=["collections.OrderedDict", GUMBEL])
    err = fails(capsys, "train", "--env", "tiny", "-conf", str(config), "-f", str(tmp_path / "logs"), "--verbose", "0")
    assert "made a OrderedDict, not a callback" in err
    assert not list((tmp_path / "logs").glob("*/*")), "a run that never started leaves no directory"


def test_resolve_takes_one_attribute_of_a_module() -> None:
    with pytest.raises(ValueError, match="cannot import 'sb3_multisoc.run.zoo.importlib'"):
        spec.resolve("sb3_multisoc.run.zoo.importlib.import_module")
    assert spec.resolve("sb3_multisoc.run.spec.importlib").__name__ == "importlib"  # a -conf file's convention
    with spec.untrusted("run/config.yml"):
        with pytest.raises(ValueError, match="is refused: run/config.yml is in a run directory"):
            spec.resolve("sb3_multisoc.run.spec.importlib", kind="callback", key="callback")
        with pytest.raises(ValueError, match="'os.system' is refused"):
            spec.resolve("os.system")
        # SB3's class, imported by a module of ours: it is the class itself, defined in SB3
        assert spec.resolve("sb3_multisoc.run.training.BaseCallback", kind="callback").__name__ == "BaseCallback"
        assert spec.resolve("torch.nn.Tanh", kind="activation_fn").__name__ == "Tanh"
        assert spec.resolve("torch.optim.Adam", kind="optimizer_class").__name__ == "Adam"


@pytest.mark.parametrize(
    ("config", "args", "message"),
    [
        ("callback: !!python/object/apply:os.system ['touch PWNED']\n", None,
         "config.yml', line 1, column 11: could not determine a constructor for the tag"),
        (None, "algo: !!python/object/apply:os.system ['touch PWNED']\n", "could not determine a constructor"),
        (None, {"env_id": None}, "the run's arguments have no 'env_id'"),
        (None, {"algo": None}, "the run's arguments have no 'algo'"),
        (None, {"algo": "dqn"}, "algo='dqn' is not one of"),
        (None, {"env_id": 5}, "env_id=5 is not an env id"),
        (None, {"eval_freq": "often"}, "eval_freq='often' must be an integer"),
        (None, {"seed": -1}, "seed=-1 is out of range"),
        (None, "- 1\n", "the run's arguments must be a mapping, not list"),
        ("- 1\n", None, "the run's hyperparameters must be a mapping, not list"),
        ({"n_envs": "many"}, None, "n_envs='many' must be an integer"),
        ({"learning_rate": "lin_nan"}, None, "learning_rate='lin_nan' is not a schedule"),
        ({"n_envs": 10**9}, None, "n_envs=1000000000 is out of range; allowed: integers in [1, 4096]"),
        ("callback: " + "[" * 100_000 + "]" * 100_000 + "\n", None, "nests lists or mappings more than 32 levels"),
    ],
)
def test_a_run_directorys_files_are_checked_data(stopped_run, tmp_path, capsys, monkeypatch, config, args,
                                                 message) -> None:
    monkeypatch.chdir(tmp_path)
    run = _copy(stopped_run, tmp_path, config=config, args=args)
    command = (run / "command.txt").read_text()
    err = fails(capsys, "train", "-i", str(run), "--verbose", "0")
    assert message in err and str(run) in err
    assert not (tmp_path / "PWNED").exists()
    assert (run / "command.txt").read_text() == command


def _tiny(tmp_path: Path, **changes) -> Path:
    _, entry = load_hyperparams("recurrent_ppo", "R2H0-tiny")
    entry = {"env": "R2H0", **entry, "n_timesteps": 64, **changes}
    config = tmp_path / "tiny.yml"
    config.write_text(yaml.safe_dump({"tiny": {k: v for k, v in entry.items() if v is not None}}))
    return config


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"seed": 3}, "tiny.yml:tiny: seed=3 is not a key of an entry: train's --seed sets it"),
        ({"device": "cuda"}, "device='cuda' is not a key of an entry: train's --device sets it"),
        ({"normalize": {"bogus": 1}}, "normalize has the key 'bogus', not a keyword of VecNormalize; allowed:"),
        ({"normalize": {"gamma": 2}}, "normalize.gamma=2 is out of range"),
        ({"normalize": "yes"}, "normalize='yes' must be a bool or a mapping"),
        ({"learning_rate": "lin_nan"}, "learning_rate='lin_nan' is not a schedule"),
        ({"learning_rate": "lin_-1"}, "learning_rate='lin_-1' is not a schedule"),
        ({"clip_range": "lin_inf"}, "clip_range='lin_inf' is not a schedule"),
        ({"learning_rate": "fast"}, "learning_rate='fast' must be a real number"),
        ({"n_envs": 10**9}, "n_envs=1000000000 is out of range; allowed: integers in [1, 4096]"),
        ({"n_steps": 10**9}, "n_steps=1000000000 is out of range; allowed: integers in [1, 100000]"),
        ({"n_timesteps": 1e13}, "n_timesteps=10000000000000.0 is out of range; allowed: [0, 1e+12]"),
        ({"env_kwargs": {"max_steps": 99999999999999999999999}}, "max_steps=99999999999999999999999 is out of range"),
        ({"env_kwargs": {"max_observed": 10000}}, "max_observed=10000 is out of range; allowed: integers in [0, 1000]"),
        # each within its range, together far beyond any machine: refused up front, with the numbers
        ({"n_envs": 4096, "n_steps": 100_000, "batch_size": 128},
         "needs about 9.0e+03 GB of memory, more than this machine's"),
        ({"policy_kwargs": {"architecture": "compact", "activation_fn": "torch.nn.NoSuchThing"}},
         "'torch.nn' has no attribute 'NoSuchThing'"),
    ],
)
def test_bad_entries_fail_before_anything_is_written(tmp_path, capsys, changes, message) -> None:
    config = _tiny(tmp_path, **changes)
    err = fails(capsys, "train", "--env", "tiny", "-conf", str(config), "-f", str(tmp_path / "logs"), "--verbose", "0")
    if "memory" in message:
        assert "more than this machine's" in err and "rollout buffer 4096 copies x 2 robots x n_steps=100000" in err
        assert "lower n_envs, n_steps, max_observed or the robots" in err
    else:
        assert message in err
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("T: 5\n", "T.yml:T: an entry must be a mapping of hyperparameters, not 5"),
        ("T: " + "[" * 100_000 + "]" * 100_000 + "\n", "nests lists or mappings more than 32 levels deep"),
        ("T: [\n", "T.yml', line 2, column 1"),
    ],
)
def test_bad_config_files(tmp_path, capsys, text, message) -> None:
    config = tmp_path / "T.yml"
    config.write_text(text)
    err = fails(capsys, "train", "--env", "T", "-conf", str(config), "-f", str(tmp_path / "logs"))
    assert message in err
    assert not (tmp_path / "logs").exists()


GRID = "episodes: 1\nmodels: {goal: goal}\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("conditions: {A: {robots: abc}}\n", "condition 'A': robots='abc' is not allowed; expected an integer in "
         "[1, 1000]"),
        ("seed: abc\nconditions: {A: {robots: 1}}\n", "seed='abc' is not allowed; expected an integer in [0, "),
        ("conditions: {A: {humans: .nan}}\n", "condition 'A': humans=nan is not allowed; expected an integer in "
         "[0, 5000]"),
        ("conditions: {A: {humans: 2.5}}\n", "humans=2.5 is not allowed"),
        ("max_steps: 1e99\nconditions: {A: {robots: 1}}\n", "max_steps='1e99' is not allowed"),
        ("conditions: [A, B]\n", "conditions=['A', 'B'] must be a mapping of condition labels to settings"),
        ("conditions: 5\n", "conditions=5 must be a mapping of condition labels to settings"),
        ("conditions: {A: 5}\n", "condition 'A'=5 must be a mapping of settings"),
        ("conditions: {C: {robots: 1}}\npaper: {C: 5}\n", "paper entry 'C'=5 must be a mapping of row labels"),
        ("conditions: {C: {robots: 1}}\npaper: {C: {X: {success: 1}}}\n",
         "paper entry 'C': row 'X' has the metric 'success'; allowed: ['success_rate'"),
        ("conditions: {C: {robots: 1}}\npaper: {C: {X: {success_rate: high}}}\n",
         "paper entry 'C': row 'X': success_rate='high' must be a number"),
        ("conditions: {C: {robots: 1}}\ntrain: [1]\n", "train=[1] must be a mapping of model labels to train()"),
        ("conditions: {C: {robots: 1}}\ntrain: {goal: 3}\n", "train entry 'goal'=3 must be a mapping"),
        ("conditions: {C: {robots: 1}}\ntrained_on: [x]\n", "trained_on=['x'] must be a mapping"),
        ("conditions: {C: {robots: 1}}\npaper_rows: 7\n", "paper_rows=7 must be a mapping"),
        ("conditions: {C: " + "[" * 100_000 + "]" * 100_000 + "}\n", "nests lists or mappings more than 32 levels"),
        ("conditions: {C: {robots: 1, max_observed: 10000}}\n", "condition 'C': max_observed=10000 is out of range"),
    ],
)
def test_bad_grids_give_one_line(tmp_path, capsys, text, message) -> None:
    grid = tmp_path / "grid.yml"
    grid.write_text(("models: [goal]\n" if "models" in text else GRID) + text)
    err = fails(capsys, "grid", str(grid), "--out", str(tmp_path / "table.md"))
    assert message in err
    assert not (tmp_path / "table.md").exists()


def test_grid_models_must_be_a_mapping(tmp_path, capsys) -> None:
    grid = tmp_path / "grid.yml"
    grid.write_text("models: [goal]\nconditions: {C: {robots: 1}}\n")
    assert "models=['goal'] must be a mapping of row labels to models" in fails(capsys, "grid", str(grid))


@pytest.fixture
def plain_file(tmp_path: Path) -> Path:
    """A regular file: a path under it cannot be a folder (also as root, unlike a read-only folder)."""
    path = tmp_path / "plain"
    path.write_text("not a folder")
    return path


def test_outputs_under_a_plain_file_fail_before_the_work(tmp_path, capsys, plain_file, stopped_run) -> None:
    below = plain_file / "out"
    grid = tmp_path / "grid.yml"
    grid.write_text(GRID + "conditions: {C: {robots: 1, humans: 1}}\n")
    env = ["--robots", "1", "--humans", "1"]
    for argv, flag in (
        (["train", "--env", "R2H0-tiny", "-f", str(below), "--verbose", "0"], "-f/--log-folder"),
        (["train", "--env", "R2H0-tiny", "-f", str(tmp_path / "logs"), "-tb", str(below), "--verbose", "0"], "-tb"),
        (["evaluate", "goal", *env, "--episodes", "1", "--out-dir", str(below)], "--out-dir"),
        (["render", "goal", *env, "--out", str(below / "x.gif")], "--out"),
        (["grid", str(grid), "--out", str(below / "table.md")], "--out"),
        (["plot", str(stopped_run), "--out", str(below / "curves.png")], "--out"),
    ):
        err = fails(capsys, *argv)
        assert f"{flag} '{below}" in err and f"'{plain_file}' is a file, not a folder" in err, err
    assert not (tmp_path / "logs").exists()


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes into read-only folders")
def test_outputs_in_a_read_only_folder_fail_before_the_work(tmp_path, capsys) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        err = fails(capsys, "evaluate", "goal", "--robots", "1", "--humans", "1", "--episodes", "1", "--out-dir",
                    str(folder / "ev"))
        assert f"the folder '{folder}' is not writable" in err
    finally:
        folder.chmod(0o700)


def test_evaluate_prints_its_results_before_it_writes_them(tmp_path, capsys) -> None:
    out = tmp_path / "ev"
    assert main(["evaluate", "goal", "--robots", "1", "--humans", "1", "--episodes", "1", "--out-dir", str(out),
                 "--format", "json"]) == 0
    assert '"success_rate"' in capsys.readouterr().out and len(list(out.glob("eval_*"))) == 2


def test_the_memory_estimate_gives_its_numbers() -> None:
    from multicrowdnav import make_config

    config = make_config("R5H20", max_observed=1000)
    estimate = spec.memory_estimate(config, n_copies=16, n_steps=50)
    assert estimate["observation"] > 4_000_000  # the visibility matrix alone: 1001^2 floats
    assert estimate["buffer"] == 16 * 5 * 50 * estimate["observation"] * spec.BUFFER_OBSERVATION_COPIES
    small = spec.memory_estimate(make_config("R5H20"), n_copies=64, n_steps=50)
    assert small["total"] < 2**30  # the zoo's largest CPU entries fit anywhere
    physical = spec.physical_memory()
    if physical is not None and physical < estimate["total"]:
        with pytest.raises(ValueError, match=r"n_steps=50 x 3.93 MB x 3 = 46 GB"):
            spec.check_memory(config, n_copies=16, n_steps=50)
