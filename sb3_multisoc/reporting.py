"""Learning curves, result grids laid out like the paper's tables, and the embedded demo."""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from .evaluation import evaluate
from .files import atomic_write, atomic_write_text
from .tables import TABLE_COLUMNS, format_row, table_header

#: the shipped demo model (trained by ``benchmarks/train_demo_model.py``), if present
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"


def _read_csv(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path) as handle:
        return list(csv.DictReader(handle))


def plot_run(run_dir: Path, out: Path | None = None) -> Path:
    """PNG of a run's learning curves: evaluation success rate and training return against agent-steps.

    :param run_dir: ``logs/<algo>/<env>_<id>`` with ``progress.csv`` and optionally ``evaluations.csv``
    :param out: PNG path (default ``<run_dir>/learning_curves.png``)
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    progress = _read_csv(run_dir / "progress.csv")
    evaluations = _read_csv(run_dir / "evaluations.csv")
    if not progress and not evaluations:
        raise ValueError(f"run={str(run_dir)!r} has neither progress.csv nor evaluations.csv")
    fig, (ax_success, ax_return) = plt.subplots(1, 2, figsize=(10, 4))
    if evaluations:
        steps = [float(r["timesteps"]) for r in evaluations]
        ax_success.plot(steps, [100 * float(r["success_rate"]) for r in evaluations], "o-", label="success")
        ax_success.plot(steps, [100 * float(r["collision_rate"]) for r in evaluations], "s--", label="collision")
        ax_success.legend()
    else:
        ax_success.text(0.5, 0.5, "no evaluations (train with --eval-freq)", ha="center", va="center")
    ax_success.set_xlabel("agent-steps")
    ax_success.set_ylabel("% of robots")
    ax_success.set_title("evaluation")
    rows = [r for r in progress if r.get("rollout/ep_rew_mean") not in (None, "")]
    if rows:
        steps = [float(r["time/total_timesteps"]) for r in rows]
        ax_return.plot(steps, [float(r["rollout/ep_rew_mean"]) for r in rows])
    else:
        ax_return.text(0.5, 0.5, "no finished training episodes yet", ha="center", va="center")
    ax_return.set_xlabel("agent-steps")
    ax_return.set_ylabel("mean robot-episode return")
    ax_return.set_title("training")
    fig.suptitle(run_dir.name)
    fig.tight_layout()
    out = Path(out) if out else run_dir / "learning_curves.png"
    try:
        atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    finally:
        plt.close(fig)
    return out


GRID_KEYS = {
    "title", "description", "episodes", "seed", "max_steps", "models", "trained_on", "conditions", "train", "paper",
}


def run_grid(grid_file: Path, out: Path | None = None, n_workers: int = 1, progress: bool = False) -> str:
    """Evaluate every model on every test condition of a grid file and return a markdown table.

    Grid file::

        episodes: 1000
        seed: 1000
        models:                      # row label -> .zip path or built-in controller
          goal: goal
          MultiSoc: logs/recurrent_ppo/R5H20_1/R5H20.zip
        conditions:                  # column block label -> test setting
          R1H20: {robots: 1, humans: 20, human_policy: orca}
          R5H20: {robots: 5, humans: 20}

    ``train`` (optional) maps a model label to ``{env, n_timesteps, seed, ...}`` arguments of
    :func:`~sb3_multisoc.training.train`; such a model is trained first when its path does not exist.
    ``trained_on`` (optional) maps a model label to its training condition, shown in a "Trained on" column
    (as in the paper's Table I). ``paper`` (optional) maps a condition to ``{row label: metrics}`` rows
    quoted from a paper (rates and the intrusion ratio as fractions; missing metrics print as ``-``), shown
    after that condition's evaluated rows. ``title`` and ``description`` (markdown) go above the table in ``out``,
    followed by the command that produced it.
    """
    spec = yaml.safe_load(Path(grid_file).read_text()) or {}
    if not isinstance(spec, Mapping):
        raise ValueError(f"grid file {str(grid_file)!r} must be a mapping")
    unknown = set(spec) - GRID_KEYS
    if unknown:
        raise ValueError(f"unknown keys {sorted(unknown)} in grid file; allowed: {sorted(GRID_KEYS)}")
    models = dict(spec.get("models") or {})
    conditions = dict(spec.get("conditions") or {})
    if not models or not conditions:
        raise ValueError("a grid needs at least one entry under 'models' and one under 'conditions'")
    for label, train_spec in (spec.get("train") or {}).items():
        if label not in models:
            raise ValueError(f"train entry {label!r} is not one of the models {sorted(models)}")
        if not Path(str(models[label])).exists():
            from .training import train

            run_dir = train(**{"verbose": 0, **dict(train_spec)})
            models[label] = str(next(run_dir.glob("R*H*.zip")))
    from .controllers import make_controller_factory

    trained_on = {str(k): str(v) for k, v in (spec.get("trained_on") or {}).items()}
    paper = dict(spec.get("paper") or {})
    unknown_conditions = set(paper) - set(conditions)
    if unknown_conditions:
        raise ValueError(f"paper entries {sorted(unknown_conditions)} are not conditions; conditions: "
                         f"{sorted(conditions)}")
    quoted_labels = {str(label) for rows in paper.values() for label in dict(rows or {})}
    unknown_labels = set(trained_on) - set(models) - quoted_labels
    if unknown_labels:
        raise ValueError(f"trained_on entries {sorted(unknown_labels)} are not models; models: {sorted(models)}")
    lines = []
    extra = ["Trained on"] if trained_on else []
    header = "| Test | Model | " + " | ".join([*extra, *(h for _, h in TABLE_COLUMNS)]) + " |"
    lines += [header, "|" + "---|" * (len(TABLE_COLUMNS) + 2 + len(extra))]
    preamble = _preamble(spec, grid_file, out)
    for condition, setting in conditions.items():
        setting = dict(setting or {})
        robots = int(setting.pop("robots", 1))
        humans = int(setting.pop("humans", 20))
        human_policy = setting.pop("human_policy", "orca")
        overrides: dict[str, Any] = {"max_steps": int(spec.get("max_steps", 150)), **setting}
        overrides["human"] = {**dict(overrides.get("human", {}) or {}), "policy": human_policy}
        for label, model in models.items():
            if progress:
                print(f"{condition}: {label}", file=sys.stderr, flush=True)
            result = evaluate(make_controller_factory(str(model)), f"R{robots}H{humans}", progress=progress,
                              n_episodes=int(spec.get("episodes", 1000)), seed=int(spec.get("seed", 1000)),
                              n_workers=n_workers, **overrides)
            cells = f"| {condition} ({human_policy}) | {label} "
            if trained_on:
                cells += f"| {trained_on.get(label, '-')} "
            lines.append(cells + format_row(result.metrics))
            if out is not None:  # rewrite after every row: a long grid that is stopped keeps what it did
                atomic_write_text(Path(out), preamble + "\n".join(lines) + "\n")
        for label, quoted in (paper.get(condition) or {}).items():
            cells = f"| {condition} ({human_policy}) | {label} "
            if trained_on:
                cells += f"| {trained_on.get(label, '-')} "
            lines.append(cells + format_row({k: float(v) for k, v in dict(quoted).items()}))
        if out is not None:
            atomic_write_text(Path(out), preamble + "\n".join(lines) + "\n")
    return "\n".join(lines)


def _preamble(spec: Mapping[str, Any], grid_file: Path, out: Path | None) -> str:
    """Title, description and the producing command of a grid's markdown file."""
    command = f"sb3-multisoc grid {grid_file}" + (f" --out {out}" if out is not None else "")
    text = f"<!-- generated by: {command} -->\n\n"
    if spec.get("title"):
        text += f"# {spec['title']}\n\n"
    if spec.get("description"):
        text += f"{str(spec['description']).strip()}\n\n"
    return text + f"Produced by `{command}`.\n\n"


#: shipped models that ``sb3-multisoc demo`` prefers, in order, with the setting each was trained for
DEMO_MODELS = (("multisoc_r5h20", "R5H20"), ("multisoc_r1h20", "R1H20"))


def demo(out: Path = Path("demo_episode.gif"), seed: int = 1000, episodes: int = 50,
         progress: bool = False) -> dict[str, float]:
    """The README's main command: evaluate the shipped model (or train a small one), print, render.

    :param out: GIF of one rendered episode
    :param seed: evaluation seed
    :param episodes: evaluation episodes
    :param progress: progress bars on stderr
    """
    from .controllers import BUILTIN_CONTROLLERS, GoalSeekingController, ModelController, shipped_models

    spec = yaml.safe_load((PRETRAINED_DIR / "demo.yml").read_text()) if (PRETRAINED_DIR / "demo.yml").is_file() else {}
    model_path = PRETRAINED_DIR / "demo.zip"
    env_id = spec.get("env", "R3H10")
    env_kwargs = dict(spec.get("env_kwargs", {}))
    shipped = shipped_models()
    # the models trained for the paper's settings first, on the setting each was trained for
    main_model = next(((name, env) for name, env in DEMO_MODELS if name in shipped), None)
    if main_model is not None:
        name, env_id = main_model
        model_path, env_kwargs = shipped[name], {}
        print(f"evaluating the shipped model {name} on {env_id} (its card: {model_path.parent / 'README.md'})")
        factory: Any = lambda: ModelController.from_path(model_path)  # noqa: E731
    elif model_path.is_file():
        print(f"evaluating the shipped model {model_path.name} ({spec.get('description', 'MultiSoc')})")
        factory = lambda: ModelController.from_path(model_path)  # noqa: E731
    else:
        from .training import train

        print("no shipped model: training a small MultiSoc on R1H0 (30k agent-steps, under a minute)")
        run_dir = train(env="R1H0-quick", seed=0, verbose=0, log_folder="logs/demo")
        model_path = run_dir / "R1H0.zip"
        env_id, env_kwargs = "R1H0", {"robot_area": 4.0, "robot_min_travel": 3.0, "max_steps": 40}
        factory = lambda: ModelController.from_path(model_path)  # noqa: E731
    rows = {}
    for label, make in (("MultiSoc", factory), ("ORCA robot (full responsibility)", BUILTIN_CONTROLLERS["orca-full"]),
                        ("straight to goal", GoalSeekingController)):
        result = evaluate(make, env_id, n_episodes=episodes, seed=seed, progress=progress, **env_kwargs)
        rows[label] = result.metrics
    print(f"{env_id}, {episodes} episodes, seed {seed}")
    print("| Model " + table_header().replace("\n|", "\n|---|", 1))
    for label, metrics in rows.items():
        print(f"| {label} " + format_row(metrics))
    from multicrowdnav import MultiCrowdNavEnv
    from multicrowdnav.rendering import write_video

    env = MultiCrowdNavEnv(env_id, render_mode="rgb_array", **{**env_kwargs, "mode": "episode"})
    controller = factory()
    observations, _ = env.reset(seed=seed)
    controller.reset(env.possible_agents)
    frames = [env.render()]
    while env.agents:
        observations, *_ = env.step(controller.act({a: observations[a] for a in env.agents}))
        frames.append(env.render())
    path = write_video(frames, out, fps=8.0)
    print(f"wrote {path} ({len(frames)} frames)")
    return {k: v for k, v in rows["MultiSoc"].items() if not (isinstance(v, float) and math.isnan(v))}
