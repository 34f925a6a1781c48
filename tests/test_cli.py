"""End-to-end command-line runs on tiny budgets, zoo configs, and errors for bad input."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

from multicrowdnav import make_config
from sb3_multisoc.policies import MultiSocPolicy
from sb3_multisoc.run.zoo import ALGOS, CONFIG_DIR, algo_class, load_hyperparams, model_kwargs, parse_schedule
from sb3_multisoc.vec_env import make_vec_env

TINY = ["--env", "R2H0-tiny", "--seed", "0", "--verbose", "0"]


def cli(*args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sb3_multisoc", *args], cwd=cwd, capture_output=True,
                          text=True, check=check, timeout=600)


@pytest.mark.slow
def test_train_checkpoint_resume_evaluate_render_plot(tmp_path: Path) -> None:
    cli("train", *TINY, "-n", "1024", "--save-freq", "512", "--eval-freq", "1024", "--eval-episodes", "3", "-tb",
        cwd=tmp_path)
    run = tmp_path / "logs" / "recurrent_ppo" / "R2H0-tiny_1"
    for name in ("config.yml", "args.yml", "command.txt", "versions.yml", "progress.csv", "evaluations.csv",
                 "R2H0.zip", "best_model.zip"):
        assert (run / name).is_file(), name
    assert sorted(p.name for p in (run / "checkpoints").glob("*.zip")) == ["model_1024_steps.zip",
                                                                          "model_512_steps.zip"]
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["n_timesteps"] == 1024
    # the whole run: the callbacks train added, in the order they ran (the bootstrap one last)
    assert config["run_callbacks"] == [
        "sb3_multisoc.run.callbacks.GumbelTemperatureCallback",
        "sb3_multisoc.policies.buffers.BatchedSequencesCallback",
        {"sb3_multisoc.run.training.CheckpointCallback": {"save_freq": 512, "save_dir": "checkpoints"}},
        {"sb3_multisoc.run.training.PaperEvalCallback": {"eval_freq": 1024, "env_id": "R2H0", "n_episodes": 3,
                                                     "seed": 1_000_000}},
        "sb3_multisoc.run.callbacks.TimeLimitBootstrapCallback",
    ]
    # the model records its sizes, not only the preset's name: it loads the same whatever the presets become
    with zipfile.ZipFile(run / "R2H0.zip") as archive:
        saved_kwargs = json.loads(archive.read("data"))["policy_kwargs"]
    assert saved_kwargs == MultiSocPolicy.explicit_sizes({"architecture": "compact"})
    assert "train" in (run / "command.txt").read_text()
    assert list(run.glob("events.out.tfevents.*")), "no TensorBoard events"
    # resume from a checkpoint into a new run directory
    cli("train", *TINY, "-n", "256", "-i", str(run / "checkpoints" / "model_512_steps.zip"), "--num-threads", "1",
        "--rollout-threads", "1", "--update-workers", "1", "-params", "n_epochs:3", cwd=tmp_path)
    resumed = tmp_path / "logs" / "recurrent_ppo" / "R2H0-tiny_2"
    resumed_args = yaml.safe_load((resumed / "args.yml").read_text())
    assert resumed_args["num_threads"] == 1 and resumed_args["rollout_threads"] == 1
    assert resumed_args["update_workers"] == 1
    from sb3_contrib import RecurrentPPO

    resumed_model = RecurrentPPO.load(resumed / "R2H0.zip")
    assert resumed_model.num_timesteps >= 512 + 256
    assert resumed_model.n_epochs == 3, "a model loaded with -i trains with the entry's hyperparameters"
    # evaluate with other robot/human counts than trained on
    out = cli("evaluate", str(run / "R2H0.zip"), "--robots", "3", "--humans", "6", "--episodes", "3",
              "--format", "json", cwd=tmp_path)
    metrics = json.loads(out.stdout)
    for key in ("success_rate", "collision_rate", "timeout_rate", "intrusion_ratio", "travel_time",
                "travel_length", "reward"):
        assert key in metrics
    # 3 episodes of 3 robots, whose outcomes the CSV beside the model holds: the rates count them
    assert metrics["n_episodes"] == 3 and metrics["n_robots"] == 3
    with open(run / "eval_R2H0_R3H6_orca_seed1000.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert sorted((int(r["episode"]), int(r["robot"])) for r in rows) == [(k, j) for k in range(3) for j in range(3)]
    for status, key in (("reached_goal", "success_rate"), ("collided", "collision_rate"),
                        ("timed_out", "timeout_rate")):
        assert metrics[key] == pytest.approx(sum(r["status"] == status for r in rows) / 9), key
    assert metrics["reward"] == pytest.approx(sum(float(r["episode_return"]) for r in rows) / 9)
    assert (run / "eval_R2H0_R3H6_orca_seed1000.json").is_file()
    out = cli("render", str(run / "R2H0.zip"), "--robots", "2", "--humans", "3", "--max-steps", "12", "--out",
              str(tmp_path / "ep.gif"), cwd=tmp_path)
    assert (tmp_path / "ep.gif").stat().st_size > 1000
    cli("plot", str(run), cwd=tmp_path)
    assert (run / "learning_curves.png").stat().st_size > 1000


@pytest.mark.slow
def test_evaluate_builtin_formats(tmp_path: Path) -> None:
    table = cli("evaluate", "goal", "--robots", "2", "--humans", "4", "--episodes", "2", "--no-save", cwd=tmp_path)
    assert "Success" in table.stdout and "%" in table.stdout
    csv = cli("evaluate", "goal", "--robots", "2", "--humans", "4", "--episodes", "2", "--format", "csv",
              "--human-policy", "orca+sf", "--out-dir", str(tmp_path / "ev"), cwd=tmp_path)
    assert csv.stdout.splitlines()[0].startswith("success_rate,")
    assert (tmp_path / "ev" / "eval_goal_R2H4_orca-sf_seed1000.json").is_file()


def test_grid_writes_a_markdown_table(tmp_path: Path) -> None:
    grid = tmp_path / "grid.yml"
    grid.write_text(yaml.safe_dump({
        "title": "Tiny grid", "description": "Two conditions.", "episodes": 2, "seed": 1000,
        "models": {"goal": "goal", "orca": "orca"}, "trained_on": {"orca": "nothing", "paper: X": "R1H20"},
        "conditions": {"R1H4": {"robots": 1, "humans": 4}, "R2H0": {"robots": 2, "humans": 0}},
        "paper": {"R2H0": {"paper: X": {"success_rate": 0.96, "intrusion_ratio": 0.0433}}},
    }))
    out = cli("grid", str(grid), "--out", str(tmp_path / "table.md"), cwd=tmp_path)
    text = (tmp_path / "table.md").read_text()
    assert text.rstrip().endswith("| R2H0 (orca) | paper: X | R1H20 | 96.0% | - | - | 4.3% | - | - | - | - | - |")
    assert text.count("| R1H4 (orca) |") == 2 and "| R2H0 (orca) | goal | - |" in text
    assert "| R1H4 (orca) | orca | nothing |" in text and "| Test | Model | Trained on | Success |" in text
    assert "# Tiny grid" in text and "Two conditions." in text
    assert f"Produced by `sb3-multisoc grid {grid} --out {tmp_path / 'table.md'}`" in text
    assert "Success" in out.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["evaluate", "missing.zip", "--episodes", "1"], "does not exist"),
        (["evaluate", "rocket", "--episodes", "1"], "built-in"),
        (["evaluate", "goal", "--episodes", "0"], "must be >= 1"),
        (["evaluate", "goal", "--human-policy", "zombies"], "invalid choice"),
        (["evaluate", "goal", "--episodes", "1", "--env-kwargs", "max_stepz:3"], "max_steps"),
        (["train", "--env", "R2H0-tiny", "-params", "learning_rat:0.1"], "learning_rate"),
        (["train", "--algo", "ppp", "--env", "R2H0-tiny"], "ppo"),
        (["train", "--env", "R2H0-tiny", "--env-kwargs", "robot:{fov_deg: 500}"], "robot.fov_deg"),
        (["train", "--env", "R2H0-tiny", "-i", "nope.zip"], "no such model"),
        (["train", "--env", "R2H0-tiny", "--num-threads", "-2"], "--num-threads"),
        (["train", "--env", "R2H0-tiny", "--rollout-threads", "x"], "--rollout-threads"),
        (["train", "--env", "R2H0-tiny", "--update-workers", "-1"], "--update-workers"),
        (["train", "--env", "R2H0-tiny", "--device", "gpu7"], "device='gpu7'"),
        (["evaluate", "sb3_multisoc/pretrained/demo.zip", "--episodes", "1", "--device", "tpu"], "device='tpu'"),
        (["train", "--env", "R2H0-tiny", "--time-limit", "soon"], "time limit 'soon'"),
        (["train", "--env", "R2H0-tiny", "--stop-at", "-3"], "--stop-at"),
        # seeds are refused when the arguments are parsed, naming the flag and the value (not numpy's SeedSequence)
        (["evaluate", "orca", "--robots", "1", "--humans", "2", "--seed", "-1", "--no-save"],
         "argument --seed: -1 is not allowed; expected an integer >= 0"),
        (["render", "orca", "--robots", "1", "--humans", "2", "--seed", "1.5"], "argument --seed: '1.5' is not an"),
        (["demo", "--seed", "-3"], "argument --seed: -3 is not allowed"),
        # a value that is not YAML names its flag and its key
        (["evaluate", "orca", "--robots", "1", "--humans", "2", "--env-kwargs", "robot:{a", "--no-save"],
         "--env-kwargs key 'robot': cannot parse value '{a' as YAML"),
        (["train", "--env", "R2H0-tiny", "-params", "policy_kwargs.net_arch:[64"],
         "-params key 'policy_kwargs.net_arch': cannot parse value '[64' as YAML"),
        # --n-head checks a trained model; a built-in controller has no Edge Selector to check
        (["evaluate", "orca", "--robots", "2", "--humans", "3", "--episodes", "1", "--n-head", "4", "--no-save"],
         "--n-head 4 checks a trained model's Edge-Selector density; 'orca' is a built-in controller"),
        (["evaluate", "multisoc_r1h20", "--robots", "1", "--humans", "2", "--episodes", "1", "--n-head", "99",
          "--no-save"], "--n-head 99 does not match the model, trained with n_head=4"),
    ],
)
def test_bad_arguments_give_clear_errors(tmp_path: Path, args: list[str], message: str) -> None:
    result = cli(*args, cwd=tmp_path, check=False)
    assert result.returncode != 0
    assert message in result.stderr
    assert "Traceback" not in result.stderr


def test_bad_config_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yml"
    bad.write_text("R2H0:\n  n_step: 16\n")
    result = cli("train", "--env", "R2H0", "-conf", str(bad), cwd=tmp_path, check=False)
    assert result.returncode == 2 and "n_steps" in result.stderr


def _entries() -> list[tuple[str, str]]:
    out = []
    for path in sorted(CONFIG_DIR.glob("*.yml")):
        if path.stem not in ALGOS:  # e.g. recurrent_ppo_search.yml, the search spaces of `tune`
            continue
        for entry in yaml.safe_load(path.read_text()):
            out.append((path.stem, entry))
    return out


@pytest.mark.parametrize(("algo", "entry"), _entries())
def test_every_zoo_entry_builds_its_model(algo: str, entry: str) -> None:
    env_id, params = load_hyperparams(algo, entry)
    env_kwargs = dict(params.get("env_kwargs") or {})
    env_id = "R2H3" if entry == "default" else env_id
    # a scene distribution needs a copy per robot count (copy c runs scenes.robots[c % len(robots)])
    n_copies = len((env_kwargs.get("scenes") or {}).get("robots") or [1])
    venv = make_vec_env(env_id, n_copies=n_copies, **env_kwargs)
    model = algo_class(algo)(params["policy"], venv, **model_kwargs(params))
    assert type(model.policy) is model.policy_aliases.get(params["policy"], params["policy"])
    for key in ("n_steps", "batch_size", "n_epochs", "gamma", "ent_coef"):
        if key in params:
            assert getattr(model, key) == params[key], key
    venv.close()


#: the paper's entries and their robot counts: 16 copies x R robots x 50 steps a rollout, in 2 minibatches,
#: and 20M env steps (each moves every robot) = 2e7 x R agent-steps
PAPER_ENTRIES = {"default": 5, "R1H20": 1, "R5H20": 5, "R6H6": 6, "R3H0": 3, "R1H20-attngraph": 1,
                 "R5H20-attngraph": 5}


@pytest.mark.parametrize(("entry", "n_robots"), PAPER_ENTRIES.items())
def test_paper_entries_have_two_minibatches_and_20m_env_steps(entry: str, n_robots: int) -> None:
    env_id, params = load_hyperparams("recurrent_ppo", entry)
    if entry != "default":
        assert make_config(env_id).n_robots == n_robots
    rollout = params["n_envs"] * n_robots * params["n_steps"]
    assert (params["n_envs"], params["n_steps"], params["n_epochs"]) == (16, 50, 5)
    assert rollout / params["batch_size"] == 2, f"{entry}: {rollout / params['batch_size']} minibatches"
    assert float(params["n_timesteps"]) == 2e7 * n_robots


#: the CPU recipes: any number of copies, but 2 minibatches a rollout and the paper's budget of 20M env steps
CPU_ENTRIES = {"R1H20-cpu": 1, "R5H20-cpu": 5, "R3H0-cpu": 3, "R10H0-cpu": 10, "R1H20-attngraph-cpu": 1, "R3H17-cpu": 3,
               "R5H15-cpu": 5, "R5H15-nhead2-cpu": 5, "R5H15-nhead8-cpu": 5}


@pytest.mark.parametrize(("entry", "n_robots"), CPU_ENTRIES.items())
def test_cpu_entries_have_two_minibatches_and_the_papers_budget(entry: str, n_robots: int) -> None:
    env_id, params = load_hyperparams("recurrent_ppo", entry)
    assert make_config(env_id).n_robots == n_robots
    rollout = params["n_envs"] * n_robots * params["n_steps"]
    assert rollout / params["batch_size"] == 2, f"{entry}: {rollout / params['batch_size']} minibatches"
    assert float(params["n_timesteps"]) == 2e7 * n_robots


def test_schedules() -> None:
    schedule = parse_schedule("lin_3e-4")
    assert schedule(1.0) == pytest.approx(3e-4) and schedule(0.5) == pytest.approx(1.5e-4)
    assert parse_schedule(0.1) == 0.1
    with pytest.raises(ValueError, match="lin_"):
        parse_schedule("lin_fast")


@pytest.mark.slow
def test_version_and_configs_listing(tmp_path: Path) -> None:
    import importlib.metadata

    out = cli("--version", cwd=tmp_path)
    assert out.stdout.strip() == f"sb3-multisoc {importlib.metadata.version('sb3-multisoc')}"
    listing = cli("configs", cwd=tmp_path).stdout.splitlines()
    entries = list(yaml.safe_load((CONFIG_DIR / "recurrent_ppo.yml").read_text()))
    assert [line.split()[0] for line in listing] == entries
    assert any(line.startswith("R1H20-cpu ") and "env=R1H20" in line and "n_envs=64" in line for line in listing)


def test_zoo_configs_install_with_the_package() -> None:
    """setup.cfg installs zoo_configs/ as sb3_multisoc/zoo_configs/ (found from any directory once installed)."""
    import configparser

    config = configparser.ConfigParser()
    config.read(Path(__file__).parents[1] / "setup.cfg")
    package_dir = dict(line.split(" = ") for line in config["options"]["package_dir"].strip().splitlines()
                       if " = " in line)
    assert package_dir["sb3_multisoc.zoo_configs"] == "zoo_configs"
    assert "sb3_multisoc.zoo_configs" in config["options"]["packages"].split()
    assert config["options.package_data"]["sb3_multisoc.zoo_configs"].strip() == "*.yml"


@pytest.mark.slow
def test_evaluate_never_writes_into_the_package(tmp_path: Path) -> None:
    """A shipped model, named by path or by name, is evaluated into ./evaluations, not beside itself."""
    import sb3_multisoc

    package = Path(sb3_multisoc.__file__).parent
    before = {p for p in package.rglob("*") if p.is_file()}
    shipped = package / "pretrained" / "attngraph_r3h5" / "attngraph_r3h5.zip"
    for model in (str(shipped), "attngraph_r3h5"):
        cli("evaluate", model, "--robots", "1", "--humans", "2", "--episodes", "1", "--max-steps", "5", cwd=tmp_path)
    assert {p for p in package.rglob("*") if p.is_file() and "__pycache__" not in p.parts} == {
        p for p in before if "__pycache__" not in p.parts}
    assert sorted(p.name for p in (tmp_path / "evaluations").iterdir()) == [
        "eval_attngraph_r3h5_R1H2_orca_seed1000.csv", "eval_attngraph_r3h5_R1H2_orca_seed1000.json"]


def test_devices() -> None:
    import torch as th

    from sb3_multisoc.evaluation.controllers import load_model, resolve_device

    assert resolve_device("cpu") == "cpu"
    assert resolve_device("auto") == ("cuda" if th.cuda.is_available() else "cpu")
    for bad in ("gpu", "mps", "cuda:x"):
        with pytest.raises(ValueError, match="device="):
            resolve_device(bad)
    if not th.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA device"):
            resolve_device("cuda")
    model = load_model(Path(__file__).parents[1] / "sb3_multisoc" / "pretrained" / "demo.zip", device="cpu")
    assert next(model.policy.parameters()).device.type == "cpu"


@pytest.mark.slow
def test_demo_evaluates_a_shipped_model_and_writes_a_gif(tmp_path: Path) -> None:
    out = cli("demo", "--episodes", "2", "--out", "demo.gif", cwd=tmp_path).stdout
    assert "evaluating the shipped model" in out
    for label in ("| MultiSoc |", "| ORCA robot (full responsibility) |", "| straight to goal |"):
        assert label in out, out
    assert (tmp_path / "demo.gif").stat().st_size > 1000


def test_progress_on_a_terminal_stays_out_of_json_output(tmp_path: Path) -> None:
    """With stderr on a terminal the progress bar is drawn there; stdout still holds exactly the JSON."""
    import os
    import pty

    master, slave = pty.openpty()
    terminal = b""
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "sb3_multisoc", "evaluate", "goal", "--robots", "1", "--humans", "3",
             "--episodes", "3", "--format", "json", "--no-save"],
            cwd=tmp_path, stdout=subprocess.PIPE, stderr=slave, env={**os.environ, "TERM": "xterm"})
        os.close(slave)  # the child holds the terminal now: reading ends (EIO) when it exits
        slave = -1
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:
                break
            if not chunk:
                break
            terminal += chunk
        stdout, _ = process.communicate(timeout=300)
    finally:
        if slave >= 0:
            os.close(slave)
        os.close(master)
    assert process.returncode == 0, terminal.decode(errors="replace")[-2000:]
    metrics = json.loads(stdout)
    assert metrics["n_episodes"] == 3
    # the bar was drawn on the terminal: its label (the setting), its episode count and its success column
    shown = terminal.decode(errors="replace")
    assert "1 robots, 3 humans" in shown and "0/3" in shown and "episodes" in shown and "success" in shown, shown
    assert "{" not in shown, "JSON went to the terminal"


def test_checkpoints_find_their_own_normalization(tmp_path: Path) -> None:
    from sb3_multisoc.evaluation.controllers import normalization_path

    for name in ("best_model.zip", "model_512_steps.zip", "model_1024_steps.zip", "R2H0.zip"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "model_512_steps_vecnormalize.pkl").write_bytes(b"")
    assert normalization_path(tmp_path / "best_model.zip") == tmp_path / "best_vecnormalize.pkl"
    assert normalization_path(tmp_path / "model_512_steps.zip") == tmp_path / "model_512_steps_vecnormalize.pkl"
    # runs written before checkpoints had their own statistics: the latest ones, beside them
    assert normalization_path(tmp_path / "model_1024_steps.zip") == tmp_path / "vecnormalize.pkl"
    assert normalization_path(tmp_path / "R2H0.zip") == tmp_path / "vecnormalize.pkl"


def test_a_run_from_a_model_records_its_network_and_refuses_a_contradicting_policy_kwargs(tmp_path: Path) -> None:
    """``-i model.zip`` trains the model's network: a ``-params policy_kwargs`` value it contradicts would be
    ignored, so it is refused before anything is written; ``config.yml`` records the network that trains."""
    cli("train", "--env", "R1H0-quick", "-n", "512", "--seed", "0", "-params", "n_envs:4", "n_steps:32",
        "batch_size:128", "policy_kwargs.n_head:2", "-f", "first", cwd=tmp_path)
    model = tmp_path / "first" / "recurrent_ppo" / "R1H0-quick_1" / "R1H0.zip"
    common = ("train", "--env", "R1H0-quick", "-n", "128", "-i", str(model), "-params", "n_envs:4", "n_steps:32",
              "batch_size:128")
    refused = cli(*common, "policy_kwargs.n_head:4", "-f", "second", cwd=tmp_path, check=False)
    assert refused.returncode != 0 and "Traceback" not in refused.stderr
    assert "policy_kwargs.n_head=4 is not allowed with -i" in refused.stderr and "whose n_head is 2" in refused.stderr
    assert not (tmp_path / "second").exists()
    result = cli(*common, "policy_kwargs.n_head:2", "-f", "second", cwd=tmp_path)  # the model's own value
    assert "n_head" not in result.stderr  # consistent: no note
    config = yaml.safe_load((tmp_path / "second" / "recurrent_ppo" / "R1H0-quick_1" / "config.yml").read_text())
    assert config["policy_kwargs"]["n_head"] == 2
    conf = tmp_path / "other.yml"  # an entry whose network differs from the model's: said, not used
    conf.write_text(yaml.safe_dump({"R1H0-other": {**yaml.safe_load((CONFIG_DIR / "recurrent_ppo.yml").read_text())[
        "R1H0-quick"], "policy_kwargs": {"architecture": "compact", "log_std_init": -1.0}}}))
    noted = cli("train", "--env", "R1H0-other", "-conf", str(conf), *common[3:], "-f", "third", cwd=tmp_path)
    assert "the entry's policy_kwargs log_std_init=-1.0 differ from it and are not used" in noted.stderr
