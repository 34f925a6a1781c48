"""Ship a trained model: copy it into ``sb3_multisoc/pretrained/<name>/`` with its model card.

The folder gets ``<name>.zip`` and its ``vecnormalize.pkl``, the run's ``config.yml`` and ``evaluations.csv``,
a learning-curve PNG, ``metrics.json`` and a ``README.md`` (the model card): the zoo entry and the commands,
the seed, the budget in agent-steps and wall-clock, the machine, and a table of the paper's protocol (1000
episodes, seed 1000, ORCA humans, deterministic actions) beside the paper's row and ``orca-full`` on the same
episodes, plus the same on episodes no checkpoint selection saw (``--unseen-seed``).

Usage, from the repository root::

    python scripts/ship_model.py logs/recurrent_ppo/R1H20-cpu_3 multisoc_r1h20 --checkpoint best \\
        --tests R1H20 R5H20 --n-workers 2
"""

from __future__ import annotations

import argparse
import atexit
import csv
import json
import platform
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

import yaml

from multicrowdnav import parse_env_id
from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import PRETRAINED_DIR, make_controller_factory, normalization_path
from sb3_multisoc.evaluation.paper import paper_metrics
from sb3_multisoc.files import atomic_write, atomic_write_text
from sb3_multisoc.run.spec import apply_overrides
from sb3_multisoc.run.zoo import parse_pairs

COLUMNS = (("success_rate", "Success", "{:.1%}"), ("collision_rate", "Collision", "{:.1%}"),
           ("timeout_rate", "Timeout", "{:.1%}"), ("intrusion_ratio", "Intrusion", "{:.1%}"),
           ("travel_time", "Time [s]", "{:.2f}"), ("travel_length", "Length [m]", "{:.2f}"),
           ("reward", "Reward", "{:.2f}"))


def _row(label: str, test: str, metrics: dict[str, float]) -> str:
    cells = []
    for key, _, fmt in COLUMNS:
        value = metrics.get(key)
        cells.append("-" if value is None else fmt.format(value))
    return f"| {label} | {test} | " + " | ".join(cells) + " |"


def _portable(command: str) -> str:
    """A run's command as a reader runs it: paths under the repository relative to it, and no ``-f`` of this
    machine (the run's log folder)."""
    import shlex

    root = Path(__file__).resolve().parents[1]
    words, out = shlex.split(command), []
    skip = False
    for word in words:
        if skip:
            skip = False
            continue
        if word == "-f":
            skip = True
            continue
        path = Path(word)
        if path.is_absolute() and path.resolve().is_relative_to(root):
            word = str(path.resolve().relative_to(root))
        out.append(word)
    return shlex.join(out)


def sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


#: the packages of a card's "packages" row, as ``versions.yml`` names them
CARD_PACKAGES = ("torch", "stable_baselines3", "sb3_contrib", "numpy", "numba", "gymnasium", "pettingzoo", "SuperSuit")
#: SB3's system_info.txt names -> versions.yml names
_SYSTEM_INFO = {"Python": "python", "Stable-Baselines3": "stable_baselines3", "PyTorch": "torch", "Numpy": "numpy",
                "Gymnasium": "gymnasium"}


def packages_row(run: Path | None, model_zip: Path) -> str:
    """The card's row of package versions: the run's ``versions.yml`` (written by ``train``), else what SB3 recorded
    in the model's ``system_info.txt`` (which lacks sb3-contrib and numba)."""
    if run is not None and (run / "versions.yml").is_file():
        versions = yaml.safe_load((run / "versions.yml").read_text())
        source = "the run's `versions.yml`"
    else:
        with zipfile.ZipFile(model_zip) as archive:
            text = archive.read("system_info.txt").decode()
        versions = {}
        for line in text.splitlines():
            name, _, value = line.lstrip("- ").partition(":")
            if name.strip() in _SYSTEM_INFO:
                versions[_SYSTEM_INFO[name.strip()]] = value.strip()
        source = "the model's `system_info.txt`, which records no sb3-contrib or numba version"
    parts = [f"Python {versions['python']}"] if "python" in versions else []
    parts += [f"{name} {versions[name]}" for name in CARD_PACKAGES if name in versions]
    return f"| packages | {', '.join(parts)} (from {source}) |"


def hours_at(progress: Path, steps: float = float("inf")) -> float:
    """Training hours in ``progress.csv`` until the run reached ``steps`` agent-steps (default: all of it),
    summed over the segments of a run continued with ``-i`` (each starts its clock at 0)."""
    if not progress.is_file():
        return float("nan")
    with open(progress) as handle:
        rows = [r for r in csv.DictReader(handle) if r.get("time/time_elapsed") and r.get("time/total_timesteps")]
    total, last = 0.0, 0.0
    for row in rows:
        value = float(row["time/time_elapsed"])
        if value < last:
            total += last
        last = value
        if float(row["time/total_timesteps"]) >= steps:
            return (total + value) / 3600
    return (total + last) / 3600 if steps == float("inf") and rows else float("nan")


def milestones(evaluations: Path, progress: Path, threshold: float = 0.9) -> list[str]:
    """Card lines: agent-steps and hours to the first periodic evaluation at ``threshold`` and to the best."""
    if not evaluations.is_file():
        return []
    with open(evaluations) as handle:
        rows = [(int(r["timesteps"]), float(r["success_rate"])) for r in csv.DictReader(handle)]
    if not rows:
        return []
    out = []
    first = next(((t, v) for t, v in rows if v >= threshold), None)
    if first is None:
        out.append(f"| first periodic evaluation >= {threshold:.0%} | not reached |")
    else:
        out.append(f"| first periodic evaluation >= {threshold:.0%} | {first[0]:,} agent-steps, "
                   f"{hours_at(progress, first[0]):.2f} h ({first[1]:.1%}) |")
    best = max(rows, key=lambda item: item[1])
    # one decimal: a best of 89.8% must not read as the threshold's 90%
    out.append(f"| best periodic evaluation | {best[1]:.1%} at {best[0]:,} agent-steps, "
               f"{hours_at(progress, best[0]):.2f} h |")
    return out


def learning_curve(evaluations: Path, out: Path, title: str, references: dict[str, float],
                   start_steps: int = 0) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(evaluations) as handle:
        rows = list(csv.DictReader(handle))
    steps = [(int(r["timesteps"]) - start_steps) / 1e6 for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    for key, style in (("success_rate", "o-"), ("collision_rate", "s--"), ("timeout_rate", "^:")):
        ax.plot(steps, [100 * float(r[key]) for r in rows], style, markersize=3, label=key.split("_")[0])
    for (label, value), color in zip(references.items(), ("k", "grey", "tab:red"), strict=False):
        ax.axhline(100 * value, color=color, linewidth=0.8, linestyle="-.", label=label)
    ax.set_xlabel("agent-steps trained in this run [M]" if start_steps else "agent-steps [M]")
    ax.set_ylabel("% of robots (periodic evaluations)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    try:
        atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    finally:
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="run directory (logs/<algo>/<env>_<id>)")
    parser.add_argument("name", help="shipped name, e.g. multisoc_r1h20")
    parser.add_argument("--checkpoint", default="best", help="best, final, resume, or a .zip path in the run")
    parser.add_argument("--tests", nargs="+", default=None, help="env ids to test on (default: the training env)")
    parser.add_argument("--human-policy", default="orca")
    parser.add_argument("--env-kwargs", nargs="+", default=None, metavar="KEY:VALUE",
                        help="env overrides of every test, for both controllers (e.g. robot.waypoints:true for a "
                             "model trained with waypoints), applied as train's --env-kwargs are")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--unseen-seed", type=int, default=100000,
                        help="seed of a second evaluation on episodes no checkpoint selection saw")
    parser.add_argument("--n-workers", type=int, default=2)
    parser.add_argument("--status", default="", help="a line on the model's state (e.g. 'training continues')")
    parser.add_argument("--notes", default="", help="markdown appended to the card")
    parser.add_argument("--start-model", type=Path, default=None,
                        help="where the model the run started from (-i) is now, if it moved since the run")
    parser.add_argument("--reuse-metrics", action="store_true",
                        help="rewrite the card from the folder's metrics.json instead of evaluating again "
                             "(same --tests, --episodes and seeds)")
    args = parser.parse_args(argv)

    run = args.run
    run_args = yaml.safe_load((run / "args.yml").read_text())
    env_id = run_args["env_id"]
    sources = {
        "best": (run / "best_model.zip", run / "best_vecnormalize.pkl"),
        "final": (run / f"{env_id}.zip", run / "vecnormalize.pkl"),
        "resume": (run / "resume" / "model.zip", run / "resume" / "vecnormalize.pkl"),
    }
    checkpoint = run / args.checkpoint
    model_src, norm_src = sources.get(args.checkpoint, (checkpoint, normalization_path(checkpoint)))
    if not model_src.is_file():
        raise SystemExit(f"{model_src} does not exist")
    folder = PRETRAINED_DIR / args.name
    start_model = args.start_model or run_args.get("trained_agent")
    if start_model and Path(start_model).resolve() == (folder / f"{args.name}.zip").resolve():
        raise SystemExit(f"the run started from {start_model}, which shipping as {args.name!r} would overwrite: "
                         "move it (and its vecnormalize.pkl) first and give its new path with --start-model")
    tests = args.tests or [env_id]
    eval_seed = int(run_args.get("eval_seed", 1000))  # runs started before --eval-seed evaluated on seed 1000
    eval_episodes = int(run_args.get("eval_episodes", 100))
    # the checkpoint selection saw the training env's episodes eval_seed...: where they are among the test's
    # episodes, the card repeats the test on unseen seeds
    selection_overlaps = eval_seed < args.seed + args.episodes and args.seed < eval_seed + eval_episodes
    test_overrides = apply_overrides({"human": {"policy": args.human_policy}},
                                     parse_pairs(args.env_kwargs, "--env-kwargs"), where="--env-kwargs")
    if args.reuse_metrics:  # checked before anything is copied
        metrics_file = folder / "metrics.json"
        saved = set(json.loads(metrics_file.read_text())) if metrics_file.is_file() else set()
        if not {f"{test}/paper" for test in tests} <= saved:
            raise SystemExit(f"--reuse-metrics: {metrics_file} has {sorted(saved)}, not every test of {tests}")
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(model_src, folder / f"{args.name}.zip")
    if norm_src.is_file():
        shutil.copyfile(norm_src, folder / "vecnormalize.pkl")
    for name in ("config.yml", "evaluations.csv"):
        if (run / name).is_file():
            shutil.copyfile(run / name, folder / name)

    from sb3_multisoc.evaluation.controllers import load_model

    # loaded and evaluated from a copy outside the package: inside it, a model loads only once its card lists its
    # digests, and the card is written last
    stage = Path(tempfile.mkdtemp(prefix=f"ship_{args.name}_"))
    atexit.register(shutil.rmtree, stage, True)
    for name in (f"{args.name}.zip", "vecnormalize.pkl", "config.yml"):
        if (folder / name).is_file():
            shutil.copyfile(folder / name, stage / name)
    model = load_model(stage / f"{args.name}.zip")
    n_params = sum(p.numel() for p in model.policy.parameters())
    steps = int(model.num_timesteps)
    start_steps = int(load_model(start_model).num_timesteps) if start_model and str(start_model).endswith(".zip") else 0
    results: dict[str, dict[str, dict[str, float]]] = {}
    if args.reuse_metrics:
        results = json.loads((folder / "metrics.json").read_text())
    else:
        for test in tests:
            overrides = test_overrides
            # the checkpoint selection saw only training-env episodes: elsewhere seed 1000's are unseen already
            labels = ((("paper", args.seed), ("unseen", args.unseen_seed)) if test == env_id and selection_overlaps
                      else (("paper", args.seed),))
            for label, seed in labels:
                for controller in (args.name, "orca-full"):
                    # the staged copy: by name or in the package, loading checks the card's digests, written last
                    source = str(stage / f"{args.name}.zip") if controller == args.name else controller
                    result = evaluate(make_controller_factory(source), test, n_episodes=args.episodes,
                                      seed=seed, n_workers=args.n_workers, **overrides)
                    results.setdefault(f"{test}/{label}", {})[controller] = result.metrics
                    print(f"{controller} {test} seed {seed}: success {result.metrics['success_rate']:.3f}",
                          flush=True)
        atomic_write_text(folder / "metrics.json", json.dumps(results, indent=1) + "\n")

    paper_model = "AttnGraph" if type(model.policy).__name__ == "AttnGraphPolicy" else "MultiSoc"
    # the paper's rows differ by N_head only in Table II's density block (4 elsewhere)
    paper_keys = {"n_head": int(model.policy_kwargs.get("n_head", 4))} if paper_model == "MultiSoc" else {}
    paper_main = paper_metrics(trained_on=env_id, test=env_id, model=paper_model, **paper_keys) or {}
    references = {"orca-full (seed 1000)": results[f"{tests[0]}/paper"]["orca-full"]["success_rate"]}
    if paper_main:
        references[f"paper {paper_model}"] = paper_main["success_rate"]
    if (folder / "evaluations.csv").is_file():
        learning_curve(folder / "evaluations.csv", folder / "learning_curve.png",
                       f"{args.name}: periodic evaluations on {env_id} (seeds {eval_seed}+)",
                       references, start_steps)
    hours = hours_at(run / "progress.csv")
    n_robots, n_humans = parse_env_id(env_id)
    if start_model and Path(start_model).resolve().parent.parent == PRETRAINED_DIR.resolve():
        start_name = f"the shipped `{Path(start_model).stem}`"  # not this machine's absolute path
    else:
        start_name = f"`{start_model}`"
    commands = [_portable(line) for line in (run / "command.txt").read_text().strip().splitlines()]
    run_config = yaml.safe_load((run / "config.yml").read_text()) if (run / "config.yml").is_file() else {}
    if (run_config.get("env_kwargs") or {}).get("scenes"):  # a scene distribution: each episode draws its scene
        trained_on = (f"over the scene distribution of its zoo entry (`env_kwargs.scenes` in `config.yml`: "
                      f"scenarios, humans and their policies, geometry drawn per episode; {env_id}'s robots in the "
                      "evaluations).")
    else:
        trained_on = (f"on {env_id} (" + (f"{args.human_policy.upper()} humans that ignore the robots)." if n_humans
                                          else "robots only, no humans)."))
    lines = [
        f"# {args.name}",
        "",
        f"{type(model.policy).__name__} ({n_params:,} parameters, `{model.policy.architecture}` sizes) trained "
        f"with RecurrentPPO {trained_on}",
        "",
    ]
    if args.status:
        lines += [f"**Status:** {args.status}", ""]
    lines += [
        "| | |",
        "|---|---|",
        f"| zoo entry | `{run_args['env']}` (`zoo_configs/recurrent_ppo.yml`; its settings are in `config.yml`) |",
        f"| seed | {run_args['seed']} |",
        f"| budget | {steps:,} agent-steps"
        + (f", of which {start_steps:,} in the model it started from ({start_name})" if start_steps else "") + " |",
        f"| wall-clock | {hours:.2f} h of training in this run"
        + (" (plus the starting model's own)" if start_steps else "") + " |",
        f"| machine | {platform.machine()}, {platform.system()}, CPU only, Python {platform.python_version()} |",
        packages_row(run, folder / f"{args.name}.zip"),
        *milestones(folder / "evaluations.csv", run / "progress.csv"),
        f"| checkpoint | `{args.checkpoint}`: "
        + (f"the best of the periodic evaluations ({eval_episodes} episodes, seeds {eval_seed}-"
           f"{eval_seed + eval_episodes - 1})" if args.checkpoint == "best" else "as named") + " |",
        "",
        "Commands of the run, in order (a run continued with `-i <run dir>` appends its command):",
        "",
        "```bash",
        *commands,
        "```",
        "",
        "## Evaluation",
        "",
        f"Paper protocol: {args.episodes} episodes, seed {args.seed} (episode `k` uses seed `{args.seed} + k`), "
        "episode mode, deterministic actions, at most 150 steps. `orca-full` is the built-in ORCA robot taking all "
        "of the avoidance, on the same episodes"
        + (f". \"unseen\" repeats it with seed {args.unseen_seed} on {env_id}: "
           + (f"the best-checkpoint selection saw {env_id} episodes {eval_seed}-{eval_seed + eval_episodes - 1}, "
              "which the paper's test set contains." if args.checkpoint == "best"
              else "episodes that no periodic evaluation used.") if selection_overlaps
           else f"; no checkpoint selection saw them (the periodic evaluations used seeds {eval_seed} and on)."),
        "",
        "| Model | Test | " + " | ".join(title for _, title, _ in COLUMNS) + " |",
        "|---|---|" + "---|" * len(COLUMNS),
    ]
    for test in tests:
        for label in ("paper", "unseen"):
            seed = args.seed if label == "paper" else args.unseen_seed
            for controller, metrics in results.get(f"{test}/{label}", {}).items():
                lines.append(_row(f"{controller} (seed {seed})", test, metrics))
        paper = paper_metrics(trained_on=env_id, test=test, model=paper_model, **paper_keys)
        if paper is not None:
            suffix = f" (N_head {paper_keys['n_head']})" if paper_keys.get("n_head", 4) != 4 else ""
            lines.append(_row(f"paper: {paper_model}{suffix}", test, paper))
    lines += ["", "## Learning curve", "", "![learning curve](learning_curve.png)", ""]
    if args.notes:
        lines += [args.notes.strip(), ""]
    lines += [
        "## Use",
        "",
        "```bash",
        f"sb3-multisoc evaluate {args.name} --robots {n_robots} --humans {n_humans} --episodes 1000 --seed 1000"
        + "".join(f" --env-kwargs {pair!r}" for pair in args.env_kwargs or ()),
        "```",
        "",
        "## Files",
        "",
        "Model files are read as data (`sb3_multisoc.run.safe_load`: the `.zip`'s pickled items and "
        "`vecnormalize.pkl` go through an unpickler that builds only numpy arrays, gymnasium spaces and SB3's "
        "statistics and schedules, and names only policy classes), so loading them runs no code. These are the "
        "SHA-256 digests of the files as shipped: loading the model by name, or by a path inside the installed "
        "package, checks them, and refuses a model or pickle in this folder that is not listed here "
        "(`sb3-multisoc verify` checks a folder; `tests/test_pretrained.py` checks them).",
        "",
        "| file | SHA-256 |",
        "|---|---|",
        *(f"| `{path.name}` | `{sha256(path)}` |" for path in sorted(folder.iterdir())
          if path.is_file() and path.name != "README.md"),
        "",
    ]
    atomic_write_text(folder / "README.md", "\n".join(lines))
    print(f"shipped {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
