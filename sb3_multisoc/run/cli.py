"""The ``sb3-multisoc`` command line: train, evaluate, render, plot, grid and demo.

    sb3-multisoc train --algo recurrent_ppo --env R5H20 [-conf FILE] [-n N] [--seed S] [-params k:v ...]
                       [--env-kwargs k:v ...] [--scenario S] [-i model.zip] [--eval-freq N] [--save-freq N] [-tb]
    sb3-multisoc evaluate MODEL --robots R --humans H --human-policy orca --episodes 1000 --seed 1000 [--scenario S]
                          [--shield orca [--shield-responsibility X]]
    sb3-multisoc render MODEL --robots R --humans H --out episode.gif [--scenario S] [--shield orca]
    sb3-multisoc plot logs/recurrent_ppo/R5H20_1
    sb3-multisoc grid grid.yml [--out table.md] [--n-workers N] [--backend local|ray] [--address HOST:PORT]
    sb3-multisoc tune --env R1H20-cpu -n 2e6 --n-trials 20 [--storage study.journal|sqlite:///study.db]
    sb3-multisoc demo

MODEL is a ``.zip`` saved by training or the name of a built-in controller (``goal``, ``orca``, ``sf``).
``--scenario`` picks the scene (``corridor``, ``doorway``, ``intersection``, ``square_crossing``...; see
docs/scenarios.md), as ``--env-kwargs scenario:NAME`` or ``env_kwargs: {scenario: NAME}`` in YAML do.
``--shield orca`` passes every action of MODEL through one ORCA step of its robot
(:mod:`sb3_multisoc.evaluation.shield`).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from multicrowdnav import HUMAN_POLICIES, SCENARIOS

from ..evaluation.shield import SHIELDS
from ..evaluation.tables import TABLE_COLUMNS, format_row, table_header

FORMATS = ("table", "json", "csv")


def _parse(text: str, parse: Callable[[str], Any], what: str) -> Any:
    """``parse(text)``, with its ValueError turned into argparse's one-line error (``'x' is not an integer``)."""
    try:
        return parse(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from error


def _positive_int(text: str) -> int:
    value = _parse(text, int, "an integer")
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def _duration(text: str) -> float:
    from .resume import parse_duration

    try:
        return parse_duration(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from error


def _non_negative_int(text: str) -> int:
    value = _parse(text, lambda t: int(float(t)), "a number")  # 1e6 is accepted
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} must be >= 0")
    return value


def _seed(text: str) -> int:
    """A ``--seed``: an integer >= 0 (argparse prefixes the flag: ``argument --seed: -1 is not allowed; ...``).

    Strict, unlike :func:`_non_negative_int`: ``1.5`` or ``1e3`` is refused, not truncated to another seed.
    """
    value = _parse(text, int, "an integer")
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is not allowed; expected an integer >= 0")
    return value


def _share(text: str) -> float:
    value = _parse(text, float, "a number")
    if not 0.0 <= value <= 1.0:  # NaN fails too
        raise argparse.ArgumentTypeError(f"{value} is not allowed; expected a number in [0, 1] (0: no shield, 1: the "
                                         "shield takes all of the avoidance)")
    return value


def resolve_model(model: str, load_best: bool = False, load_checkpoint: int | None = None) -> str:
    """MODEL as ``evaluate`` and ``render`` take it: a run directory becomes its final model (``<env_id>.zip``),
    ``best_model.zip`` with ``load_best`` or ``checkpoints/model_<N>_steps.zip`` with ``load_checkpoint``, as
    rl-baselines3-zoo's ``enjoy`` does; anything else is returned as it is."""
    run = Path(model)
    if not run.is_dir():
        if load_best or load_checkpoint is not None:
            raise ValueError(f"--load-best and --load-checkpoint need a run directory as MODEL; got {model!r}")
        return model
    if load_best:
        path = run / "best_model.zip"
    elif load_checkpoint is not None:
        path = run / "checkpoints" / f"model_{load_checkpoint}_steps.zip"
    else:
        import yaml

        args_file = run / "args.yml"
        env_id = yaml.safe_load(args_file.read_text()).get("env_id") if args_file.is_file() else None
        path = run / f"{env_id}.zip"
        if env_id is None or not path.is_file():
            finals = sorted(p.name for p in run.glob("*.zip"))
            raise ValueError(f"run directory {model!r} has no final model ({path.name if env_id else '<env_id>.zip'});"
                             f" it has {finals or 'no .zip'}: use --load-best, --load-checkpoint N or a .zip path")
    if not path.is_file():
        checkpoints = sorted(p.name for p in (run / "checkpoints").glob("model_*_steps.zip"))
        raise ValueError(f"{path} does not exist" + (f"; checkpoints: {checkpoints}" if checkpoints else ""))
    return str(path)


def _controller_factory(args: argparse.Namespace) -> Any:
    """The controller factory of ``evaluate`` and ``render``: MODEL with its labelling and its shield."""
    from ..evaluation.controllers import make_controller_factory

    args.model = resolve_model(args.model, args.load_best, args.load_checkpoint)
    if args.shield is None and args.shield_responsibility is not None:
        raise ValueError("--shield-responsibility needs --shield orca")
    share = 1.0 if args.shield_responsibility is None else args.shield_responsibility
    return make_controller_factory(args.model, args.device, robots_as_humans=args.robots_as_humans,
                                   shield=args.shield, shield_responsibility=share)


def _shield_suffix(args: argparse.Namespace) -> str:
    """``_shield-orca`` (``_shield-orca-r0.5`` with a share other than 1) in result file names; empty without."""
    if args.shield is None:
        return ""
    share = 1.0 if args.shield_responsibility is None else args.shield_responsibility
    return f"_shield-{args.shield}" + ("" if share == 1.0 else f"-r{share:g}")


def _env_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """``--env-kwargs`` and the env flags the user gave, applied in that order (the flag wins), nested."""
    from .spec import apply_overrides
    from .zoo import parse_pairs

    # a flag the user did not give overwrites nothing: --env-kwargs "human: {policy: sf}" stands without
    # --human-policy
    overrides: dict[str, Any] = parse_pairs(getattr(args, "env_kwargs", None), "--env-kwargs")
    if args.max_steps is not None:
        overrides["max_steps"] = args.max_steps
    if args.human_policy is not None:
        overrides["human.policy"] = args.human_policy
    if getattr(args, "scenario", None):
        overrides["scenario"] = args.scenario
    if getattr(args, "waypoints", False):
        overrides["robot.waypoints"] = True
    return apply_overrides({}, overrides, where="--env-kwargs")


def _human_policy(args: argparse.Namespace) -> str:
    """The humans' policy of ``evaluate``/``render``: the flag, else ``--env-kwargs``'s, else the default."""
    from multicrowdnav.config import HumanConfig

    human = _env_overrides(args).get("human") or {}
    return str(human.get("policy", HumanConfig().policy)) if isinstance(human, dict) else str(human.policy)


def _env_id(args: argparse.Namespace) -> str:
    return f"R{args.robots}H{args.humans}"


def _check_n_head(model: str, n_head: int | None) -> None:
    """``--n-head``: the model (a ``.zip`` or a shipped model's name) was trained with this Edge-Selector density.

    :raises ValueError: for another density, or for a built-in controller, which has none (the flag would be
        ignored)
    """
    if n_head is None:
        return
    from ..evaluation.controllers import load_model, shipped_models

    path = shipped_models().get(model, model)
    if not str(path).endswith(".zip"):
        raise ValueError(f"--n-head {n_head} checks a trained model's Edge-Selector density; {model!r} is a built-in "
                         "controller, which has none (allowed: --n-head with a .zip model or a shipped model's name)")
    policy = load_model(path).policy
    trained = getattr(policy, "sizes", {}).get("n_head")
    if trained is not None and trained != n_head:
        raise ValueError(f"--n-head {n_head} does not match the model, trained with n_head={trained}")


def results_dir(model: str, out_dir: str | None) -> Path:
    """Where ``evaluate`` writes: ``out_dir`` if given; else beside a model file of the user's (a run
    directory); else ``./evaluations`` (built-in controllers, shipped models, and any model inside an installed
    package: nothing is written into the package or site-packages)."""
    if out_dir is not None:
        return Path(out_dir)
    if model.endswith(".zip"):
        parent = Path(model).resolve().parent
        package = Path(__file__).resolve().parents[1]  # sb3_multisoc/
        installed = {"site-packages", "dist-packages"} & set(parent.parts)
        if not installed and parent != package and package not in parent.parents:
            return parent
    return Path("evaluations")


def _progress(args: argparse.Namespace) -> bool:
    """Progress bars go to stderr, and only to a terminal, unless ``--no-progress``."""
    return sys.stderr.isatty() and not getattr(args, "no_progress", False)


def _check_env_size(args: argparse.Namespace, n_copies: int = 1) -> None:
    """The env of ``evaluate``/``render`` is valid and fits in memory, before any episode runs."""
    from multicrowdnav import make_config

    from .spec import check_memory

    try:
        config = make_config(_env_id(args), **_env_overrides(args))
    except TypeError as error:
        raise ValueError(f"--env-kwargs: {error}") from None
    check_memory(config, n_copies=n_copies, what=f"{args.command} on {_env_id(args)}")


def cmd_evaluate(args: argparse.Namespace) -> int:
    from ..evaluation.protocol import evaluate
    from .spec import check_output_dir

    factory = _controller_factory(args)
    _check_n_head(args.model, args.n_head)
    out_dir = results_dir(args.model, args.out_dir)
    if not args.no_save:  # before the episodes: a folder that cannot be written would lose their results
        check_output_dir(out_dir, "--out-dir")
    _check_env_size(args, n_copies=args.n_workers)
    result = evaluate(factory, _env_id(args), n_episodes=args.episodes, seed=args.seed, n_workers=args.n_workers,
                      progress=_progress(args),
                      **_env_overrides(args))
    metrics = result.metrics
    # results of other scenarios and labellings do not overwrite each other
    scene = ((f"_{args.scenario}" if args.scenario else "") + ("_robots-as-humans" if args.robots_as_humans else "")
             + ("_waypoints" if args.waypoints else "") + _shield_suffix(args))
    stem = (f"eval_{Path(args.model).stem}_{_env_id(args)}{scene}_{_human_policy(args).replace('+', '-')}"
            f"_seed{args.seed}")
    _print_metrics(args, metrics)  # first: the results stand even if writing the files fails
    if not args.no_save:
        from ..files import atomic_write, atomic_write_text

        rows = result.outcome_rows()

        def write_csv(tmp: Path) -> None:
            with open(tmp, "w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)

        try:
            atomic_write_text(out_dir / f"{stem}.json", result.to_json() + "\n")
            atomic_write(out_dir / f"{stem}.csv", write_csv)
        except OSError as error:
            raise ValueError(f"--out-dir {str(out_dir)!r}: the results above could not be written: {error}") from None
    return 0


def _print_metrics(args: argparse.Namespace, metrics: dict[str, Any]) -> None:
    """``evaluate``'s results on stdout, in ``--format``."""
    if args.format == "json":
        clean = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in metrics.items()}
        print(json.dumps(clean))
    elif args.format == "csv":
        keys = [k for k, _ in TABLE_COLUMNS]
        print(",".join(keys))
        print(",".join(f"{metrics[k]:.6g}" for k in keys))
    else:
        scene = (f", {args.scenario}" if args.scenario else "") + (f", shield {args.shield}" if args.shield else "")
        print(f"{args.model} on {_env_id(args)} ({_human_policy(args)}{scene}), {args.episodes} episodes, "
              f"seed {args.seed}")
        print(table_header())
        print(format_row(metrics))


def cmd_render(args: argparse.Namespace) -> int:
    from multicrowdnav import MultiCrowdNavEnv
    from multicrowdnav.rendering import write_video

    from ..evaluation.protocol import start_episode
    from .spec import check_output_file

    # before the episode is simulated, not after: a file in the way, an unwritable or a missing folder
    check_output_file(args.out, "--out")
    folder = Path(args.out).parent
    if not folder.is_dir():
        raise ValueError(f"--out {args.out!r}: the folder {str(folder)!r} does not exist")
    _check_env_size(args)
    controller = _controller_factory(args)()
    env = MultiCrowdNavEnv(_env_id(args), render_mode="rgb_array", **{**_env_overrides(args), "mode": "episode"})
    observations, _ = env.reset(seed=args.seed)
    env.engine.legend = not args.no_legend  # after the reset, which may build a scene's engine
    start_episode(controller, env)
    frames = [env.render()]
    final: dict[str, str] = {}
    with contextlib.ExitStack() as stack:
        bar = None
        if _progress(args):
            from rich.console import Console
            from rich.progress import Progress

            bar = stack.enter_context(Progress(console=Console(stderr=True), transient=True))
            task = bar.add_task("rendering steps", total=env.config.max_steps)
        while env.agents:
            actions = controller.act({a: observations[a] for a in env.agents})
            observations, _, terminations, truncations, infos = env.step(actions)
            for agent, info in infos.items():
                if terminations[agent] or truncations[agent]:
                    final[agent] = info["status"]
            frames.append(env.render())
            if bar is not None:
                bar.update(task, advance=1)
    path = write_video(frames, args.out, fps=args.fps)
    print(", ".join(f"{a}: {s}" for a, s in sorted(final.items())))
    print(f"wrote {path} ({len(frames)} frames)")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from .training import train
    from .zoo import parse_pairs

    if args.optimize:
        raise ValueError(f"the hyperparameter search is its own command here: sb3-multisoc tune --env {args.env} "
                         "--n-trials N -n BUDGET (docs/tuning.md)")
    env_kwargs = parse_pairs(args.env_kwargs, "--env-kwargs")
    if args.scenario:
        if args.trained_agent and Path(args.trained_agent).is_dir():
            raise ValueError(f"--scenario cannot change a run that -i {args.trained_agent!r} continues: its settings "
                             "are in its config.yml")
        env_kwargs["scenario"] = args.scenario
    if args.waypoints:
        if args.trained_agent and Path(args.trained_agent).is_dir():
            raise ValueError(f"--waypoints cannot change a run that -i {args.trained_agent!r} continues: its settings "
                             "are in its config.yml")
        env_kwargs["robot.waypoints"] = True
    track = None
    wandb_options = {"project": args.wandb_project_name, "entity": args.wandb_entity, "tags": args.wandb_tags}
    if args.track:
        track = {key: value for key, value in wandb_options.items() if value is not None}
    else:
        flags = {"project": "--wandb-project-name", "entity": "--wandb-entity", "tags": "-tags"}
        given = [flags[key] for key, value in wandb_options.items() if value is not None]
        if given:
            raise ValueError(f"{', '.join(given)} only apply with --track (log to Weights & Biases)")
    train(
        algo=args.algo,
        env=args.env,
        config_file=args.conf,
        n_timesteps=args.n_timesteps,
        seed=args.seed,
        hyperparams=parse_pairs(args.params, "-params"),
        env_kwargs=env_kwargs,
        trained_agent=args.trained_agent,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        eval_seed=args.eval_seed,
        save_freq=args.save_freq,
        log_folder=args.log_folder,
        tensorboard=args.tensorboard,
        progress=args.progress,
        num_cpus=args.num_cpus,
        num_threads=args.num_threads,
        rollout_threads=args.rollout_threads,
        update_workers=args.update_workers,
        time_limit=args.time_limit,
        stop_at=args.stop_at,
        trust_run=args.trust_run,
        track=track,
        device=args.device,
        verbose=args.verbose,
        argv=list(args.argv),
    )
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from .tune import tune

    result = tune(
        algo=args.algo,
        env=args.env,
        config_file=args.conf,
        search_space=args.search_space,
        n_trials=args.n_trials,
        n_jobs=args.n_jobs,
        sampler=args.sampler,
        pruner=args.pruner,
        n_startup_trials=args.n_startup_trials,
        n_warmup_evals=args.n_warmup_evals,
        storage=args.storage,
        study_name=args.study_name,
        n_timesteps=args.n_timesteps,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        seed=args.seed,
        log_folder=args.log_folder,
        heartbeat_interval=args.heartbeat_interval,
        num_threads=args.num_threads,
        device=args.device,
        verbose=args.verbose,
    )
    print(f"reports in {result.directory} (summary.md, trials.csv, history.png)")
    if result.best_file is None:
        print("no trial of the study completed", file=sys.stderr)
        return 1
    best = result.study.best_trial
    print(f"best: trial {best.number}, success rate {best.value:.3f}, {best.params}")
    print(f"train it: sb3-multisoc train --env {result.study.study_name} -conf {result.best_file}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from ..evaluation.reporting import plot_run
    from .spec import check_output_file

    check_output_file(args.out or Path(args.run) / "learning_curves.png", "--out")
    path = plot_run(Path(args.run), Path(args.out) if args.out else None)
    print(f"wrote {path}")
    return 0


def cmd_grid(args: argparse.Namespace) -> int:
    from ..experiments.grid import GridFailed, run_grid

    try:
        table = run_grid(Path(args.grid), out=Path(args.out) if args.out else None, n_workers=args.n_workers,
                         progress=_progress(args), backend=args.backend, address=args.address)
    except GridFailed as failed:  # the other cells were done: print their table, then what failed
        print(failed.table)
        print(f"sb3-multisoc grid: {failed}", file=sys.stderr)
        return 1
    print(table)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from ..experiments.grid import demo

    demo(out=Path(args.out), seed=args.seed, episodes=args.episodes, progress=_progress(args))
    return 0


def _version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("sb3-multisoc")
    except importlib.metadata.PackageNotFoundError:  # a source tree that is not installed
        return "unknown (not installed)"


def cmd_verify(args: argparse.Namespace) -> int:
    from ..evaluation.controllers import PRETRAINED_DIR, shipped_models
    from .integrity import verify_folder

    if args.target is None:
        folders = [path.parent for path in shipped_models().values()]
    elif args.target in shipped_models():
        folders = [shipped_models()[args.target].parent]
    elif Path(args.target).is_dir():
        folders = [Path(args.target)]
    else:
        raise ValueError(f"verify {args.target!r}: neither a shipped model ({sorted(shipped_models())}) nor a folder")
    failed = 0
    for folder in folders:
        problems = verify_folder(folder)
        name = folder.name if folder.parent == PRETRAINED_DIR else str(folder)
        print(f"{name}: " + ("ok" if not problems else "FAILED"))
        for problem in problems:
            print(f"  {problem}")
        failed += bool(problems)
    return 1 if failed else 0


def cmd_migrate(args: argparse.Namespace) -> int:
    """Convert a run's pickled version-1 resumable state to data: only with --trust-pickle (unpickling runs code)."""
    from .resume import migrate_resume_state, resume_dir

    folder = resume_dir(args.run)
    if folder is None:
        raise ValueError(f"migrate {args.run!r}: no resumable state in it (resume/model.zip and resume/state.pkl)")
    converted = migrate_resume_state(folder, trust_pickle=args.trust_pickle)
    print(f"{folder}: " + ("converted to state.json and state.npz" if converted else "already data; nothing to do"))
    return 0


def cmd_configs(args: argparse.Namespace) -> int:
    from .zoo import list_entries

    for name, env_id, params in list_entries(args.algo, args.conf):
        budget = params.get("n_timesteps")
        policy_kwargs = params.get("policy_kwargs") or {}
        env_id = "any" if name == "default" else env_id
        print(f"{name:<18} env={env_id:<7} policy={params.get('policy', '-')}"
              f" architecture={policy_kwargs.get('architecture', '-')}"
              f" n_timesteps={'-' if budget is None else f'{float(budget):.3g}'} n_envs={params.get('n_envs', '-')}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-multisoc", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    ve = sub.add_parser("verify", help="check shipped model folders (or one folder) against their cards' SHA-256s")
    ve.set_defaults(func=cmd_verify)
    ve.add_argument("target", nargs="?", default=None, help="a shipped model's name or a model folder (default: all)")
    mi = sub.add_parser("migrate", help="convert a run's pickled (version-1) resumable state to data; it unpickles, "
                        "so only with --trust-pickle")
    mi.set_defaults(func=cmd_migrate)
    mi.add_argument("run", help="the run directory (or its resume/ folder)")
    mi.add_argument("--trust-pickle", action="store_true",
                    help="load the pickles (this runs whatever code they name: only for a state you trust)")
    co = sub.add_parser("configs", help="list the entries of the zoo YAML file, one line each")
    co.set_defaults(func=cmd_configs)
    co.add_argument("--algo", default="recurrent_ppo")
    co.add_argument("-conf", "--conf-file", dest="conf", default=None, help="a YAML file of your own")

    def scene(p: argparse.ArgumentParser, episodes: bool) -> None:
        p.add_argument("model", help="a .zip model, a shipped model's name (e.g. multisoc_r1h20) or a built-in "
                       "controller (goal, orca, orca-full, sf, oracle: privileged, it reads the humans' future)")
        p.add_argument("--robots", type=_positive_int, default=5)
        p.add_argument("--humans", type=_non_negative_int, default=20)
        p.add_argument("--human-policy", default=None, choices=HUMAN_POLICIES,
                       help="the humans' policy (default: --env-kwargs' human.policy, else orca)")
        p.add_argument("--seed", type=_seed, default=1000)
        p.add_argument("--max-steps", type=_positive_int, default=None,
                       help="time limit in steps (default: --env-kwargs' max_steps, else the paper's 150)")
        p.add_argument("--env-kwargs", nargs="*", default=None, metavar="K:V", help="other env config overrides")
        p.add_argument("--scenario", default=None, choices=tuple(SCENARIOS),
                       help="scene (default: circle_crossing, multi_robot without humans); see docs/scenarios.md")
        p.add_argument("--device", default="cpu", help="device of a .zip model: cpu (default), cuda[:N] or auto")
        p.add_argument("--robots-as-humans", action="store_true",
                       help="a model sees the other robots labelled as humans (e.g. one trained with a single robot)")
        p.add_argument("--load-best", action="store_true",
                       help="MODEL is a run directory: take its best_model.zip (default: its final model)")
        p.add_argument("--load-checkpoint", type=_positive_int, default=None, metavar="N",
                       help="MODEL is a run directory: take its checkpoints/model_N_steps.zip")
        p.add_argument("--waypoints", action="store_true",
                       help="robots plan around the walls on the scene's map and head for their next waypoint "
                            "(robot.waypoints; changes nothing without walls)")
        p.add_argument("--shield", default=None, choices=SHIELDS,
                       help="pass every action through one ORCA step against what the robot perceives and the walls")
        p.add_argument("--shield-responsibility", type=_share, default=None, metavar="X",
                       help="the shield's share of the avoidance, in [0, 1] (default 1: all of it; 0: no shield)")
        if episodes:
            p.add_argument("--episodes", type=_positive_int, default=1000)
            p.add_argument("--n-workers", type=_positive_int, default=1, help="processes (same results)")
            p.add_argument("--n-head", type=_positive_int, default=None,
                           help="check that the model was trained with this Edge-Selector density")
            p.add_argument("--format", choices=FORMATS, default="table", help="what goes to stdout")
            p.add_argument("--out-dir", default=None,
                           help="where the CSV and JSON go (default: beside a model file of yours, else ./evaluations)")
            p.add_argument("--no-save", action="store_true", help="do not write the CSV/JSON files")
            p.add_argument("--no-progress", action="store_true", help="no progress bar (off anyway off a terminal)")

    ev = sub.add_parser("evaluate", help="the paper's test protocol; prints the row of its tables")
    ev.set_defaults(func=cmd_evaluate)
    scene(ev, episodes=True)

    rd = sub.add_parser("render", help="render one episode to .gif or .mp4")
    rd.set_defaults(func=cmd_render)
    scene(rd, episodes=False)
    rd.add_argument("--out", default="episode.gif")
    rd.add_argument("--fps", type=float, default=8.0)
    rd.add_argument("--no-legend", action="store_true", help="no legend in the frames")
    rd.add_argument("--no-progress", action="store_true", help="no progress bar (off anyway off a terminal)")

    tr = sub.add_parser("train", help="train with a zoo-style YAML config")
    tr.set_defaults(func=cmd_train)
    tr.add_argument("--algo", default="recurrent_ppo")
    tr.add_argument("--env", default="R5H20", help="env id or entry of the YAML file")
    tr.add_argument("-conf", "--conf-file", dest="conf", default=None,
                    help="YAML file (default zoo_configs/<algo>.yml)")
    tr.add_argument("-n", "--n-timesteps", type=_non_negative_int, default=None, help="agent-steps budget")
    tr.add_argument("--seed", type=int, default=None)
    tr.add_argument("-params", "--hyperparams", dest="params", nargs="*", default=None, metavar="K:V")
    tr.add_argument("--env-kwargs", nargs="*", default=None, metavar="K:V")
    tr.add_argument("--scenario", default=None, choices=tuple(SCENARIOS),
                    help="scene of the env (over the YAML entry's env_kwargs); see docs/scenarios.md")
    tr.add_argument("--waypoints", action="store_true",
                    help="robots plan around the walls and observe their next waypoint (robot.waypoints)")
    tr.add_argument("-i", "--trained-agent", default=None,
                    help="a .zip to start a new run from, or a run directory to continue where it stopped")
    tr.add_argument("--trust-run", action="store_true",
                    help="-i RUN_DIR: you trust who wrote the run directory, so the dotted paths of its config.yml "
                         "may name any class (default: only SB3's, sb3-contrib's and this project's)")
    tr.add_argument("--time-limit", type=_duration, default=None, metavar="DURATION",
                    help="e.g. 2h30m: before it, save the resumable state (<run>/resume/) and exit 0")
    tr.add_argument("--stop-at", type=_non_negative_int, default=None, metavar="STEPS",
                    help="save the resumable state and exit 0 at the first rollout boundary at this agent-step")
    tr.add_argument("--eval-freq", type=_non_negative_int, default=0, help="agent-steps between evaluations")
    tr.add_argument("--eval-episodes", type=_positive_int, default=20)
    tr.add_argument("--eval-seed", type=_non_negative_int, default=1_000_000,
                    help="seed of the periodic evaluations' first episode (default 1,000,000: disjoint from the "
                         "docs' test seeds, so that the best checkpoint is chosen on validation episodes)")
    tr.add_argument("--save-freq", type=_non_negative_int, default=0, help="agent-steps between checkpoints")
    tr.add_argument("-f", "--log-folder", default="logs")
    tr.add_argument("-tb", "--tensorboard", nargs="?", const=True, default=False, metavar="DIR",
                    help="also log to TensorBoard: in the run directory, or in DIR/<run> (rl-baselines3-zoo's -tb DIR)")
    tr.add_argument("-P", "--progress", action="store_true", help="show a progress bar")
    tr.add_argument("--track", action="store_true",
                    help="log to Weights & Biases (pip install 'sb3-multisoc[track]'; WANDB_MODE=offline: local)")
    tr.add_argument("--wandb-project-name", default=None, metavar="NAME", help="W&B project (default sb3-multisoc)")
    tr.add_argument("--wandb-entity", default=None, metavar="NAME", help="W&B user or team (default: W&B's)")
    tr.add_argument("-tags", "--wandb-tags", nargs="*", default=None, metavar="TAG", help="W&B tags of the run")
    tr.add_argument("-optimize", "--optimize", "--optimize-hyperparameters", dest="optimize", action="store_true",
                    help="rl-baselines3-zoo's hyperparameter search: here it is its own command, sb3-multisoc tune")
    tr.add_argument("--num-cpus", type=_non_negative_int, default=0, help="worker processes for the copies")
    tr.add_argument("--num-threads", type=_non_negative_int, default=0,
                    help="torch intra-op threads (0: torch's default)")
    tr.add_argument("--rollout-threads", type=_non_negative_int, default=0,
                    help="torch threads while collecting rollouts, --num-threads during updates (0: the same)")
    tr.add_argument("--update-workers", type=_non_negative_int, default=0,
                    help="worker processes sharing each PPO minibatch (graph policies; 0: none). On 2 cores: "
                    "--update-workers 1 --num-threads 1")
    tr.add_argument("--device", default="auto", help="auto (cuda when available), cpu or cuda[:N]")
    tr.add_argument("--verbose", type=int, default=1)

    from .imitation import add_pretrain_parser  # behaviour cloning / DAgger (issue 41)

    add_pretrain_parser(sub)

    tu = sub.add_parser("tune", help="search hyperparameters with Optuna (docs/tuning.md)")
    tu.set_defaults(func=cmd_tune)
    tu.add_argument("--algo", default="recurrent_ppo")
    tu.add_argument("--env", required=True, help="entry of the YAML file whose hyperparameters are tuned")
    tu.add_argument("-conf", "--conf-file", dest="conf", default=None,
                    help="YAML file (default zoo_configs/<algo>.yml)")
    tu.add_argument("--search-space", default=None, metavar="FILE",
                    help="search spaces by entry (default zoo_configs/<algo>_search.yml)")
    tu.add_argument("-n", "--n-timesteps", type=_non_negative_int, default=None,
                    help="agent-steps budget of each trial (default: the entry's)")
    tu.add_argument("--n-trials", type=int, default=10, help="trials this process runs")
    tu.add_argument("--n-jobs", type=int, default=1,
                    help="trials at once in threads (they share the GIL: run several processes on one --storage "
                    "to use more cores)")
    tu.add_argument("--sampler", choices=("tpe", "random"), default="tpe")
    tu.add_argument("--pruner", choices=("median", "none"), default="median")
    tu.add_argument("--n-startup-trials", type=int, default=5,
                    help="random trials before TPE, finished trials before the median pruner prunes")
    tu.add_argument("--n-warmup-evals", type=int, default=1,
                    help="evaluations (from the first) at which the median pruner never prunes")
    tu.add_argument("--storage", default=None,
                    help="shared study: an RDB URL (sqlite:///study.db, postgresql://...) or a journal file path")
    tu.add_argument("--study-name", default=None, help="default: the entry (--env)")
    tu.add_argument("--eval-freq", type=_non_negative_int, default=None,
                    help="agent-steps between evaluations (default: a quarter of the budget)")
    tu.add_argument("--eval-episodes", type=int, default=20)
    tu.add_argument("--seed", type=int, default=0, help="sampler seed; trial n trains with seed S + n")
    tu.add_argument("--heartbeat-interval", type=int, default=None, metavar="SECONDS",
                    help="RDB storages: heartbeats of running trials, so that a killed trial is marked FAIL")
    tu.add_argument("-f", "--log-folder", default="logs", help="outputs go to <log-folder>/tune/<study-name>/")
    tu.add_argument("--num-threads", type=_non_negative_int, default=0,
                    help="torch threads of each trial (0: torch's default; 1 with --n-jobs > 1)")
    tu.add_argument("--device", default="auto", help="auto (cuda when available), cpu or cuda[:N]")
    tu.add_argument("--verbose", type=int, default=0, help="verbosity of each trial's training")

    pl = sub.add_parser("plot", help="learning curves of a run as a PNG")
    pl.set_defaults(func=cmd_plot)
    pl.add_argument("run", help="run directory (logs/<algo>/<env>_<id>)")
    pl.add_argument("--out", default=None, help="PNG path (default <run>/learning_curves.png)")

    gr = sub.add_parser("grid", help="evaluate (and optionally train) a grid of conditions; markdown table")
    gr.set_defaults(func=cmd_grid)
    gr.add_argument("grid", help="grid YAML file")
    gr.add_argument("--out", default=None, help="markdown file to write")
    gr.add_argument("--n-workers", type=_positive_int, default=1,
                    help="processes of each evaluation (the CPUs each evaluate cell reserves on Ray)")
    gr.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="local: cells one after the other here; ray: each cell a Ray task (docs/distributed.md)")
    gr.add_argument("--address", default=None, metavar="HOST:PORT",
                    help="the Ray cluster of --backend ray (default: $RAY_ADDRESS, else a Ray instance here)")
    gr.add_argument("--no-progress", action="store_true", help="no progress bars (off anyway off a terminal)")

    de = sub.add_parser("demo", help="the built-in default: evaluate (or quickly train) a model, table and GIF")
    de.set_defaults(func=cmd_demo)
    de.add_argument("--out", default="demo_episode.gif")
    de.add_argument("--seed", type=_seed, default=1000)
    de.add_argument("--episodes", type=_positive_int, default=50)
    de.add_argument("--no-progress", action="store_true", help="no progress bars (off anyway off a terminal)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv  # train records its command line
    try:
        return args.func(args)
    except ValueError as error:
        parser.exit(2, f"sb3-multisoc {args.command}: error: {error}\n")
    except KeyboardInterrupt as interrupt:
        from .training import TrainingTerminated

        return 128 + (signal.SIGTERM if isinstance(interrupt, TrainingTerminated) else signal.SIGINT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
