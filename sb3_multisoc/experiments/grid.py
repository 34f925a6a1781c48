"""Grids of conditions x models laid out like the paper's tables (``sb3-multisoc grid``), and the embedded demo.

The experiments layer: a grid trains and evaluates, so it sits above both (:mod:`sb3_multisoc.run.training`,
:mod:`sb3_multisoc.evaluation`) and above the backends that run its cells (:mod:`sb3_multisoc.run.distributed`).
:func:`run_grid` reads the grid file, checks every setting, builds the cells and runs them.
"""

from __future__ import annotations

import math
import sys
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from multicrowdnav import make_config

from ..evaluation.protocol import evaluate, start_episode
from ..evaluation.tables import TABLE_COLUMNS, format_row, table_header
from ..files import atomic_write_text
from ..run.distributed import Cell, CellOutcome, check_backend, connect_ray, import_ray, run_cells
from ..run.spec import apply_overrides, check_memory, check_output_file, did_you_mean, read_data_file
from ..run.spec import short_repr as _short

__all__ = ["DEMO_MODELS", "ENV_ENTRY_KEYS", "FAILED", "GRID_KEYS", "MODEL_ENTRY_KEYS", "PENDING", "PRETRAINED_DIR",
           "GridFailed", "demo", "run_grid"]

#: the shipped demo model (trained by ``benchmarks/train_demo_model.py``), if present
PRETRAINED_DIR = Path(__file__).resolve().parents[1] / "pretrained"


GRID_KEYS = {
    "title", "description", "episodes", "seed", "max_steps", "models", "trained_on", "conditions", "train", "paper",
    "paper_rows",
}
#: what a cell of a partial table shows until it is done, and once it failed twice
PENDING, FAILED = "…", "failed"
#: keys of a ``train`` entry that are paths: resolved on this machine, since a Ray task runs elsewhere
_TRAIN_PATH_KEYS = ("log_folder", "config_file", "trained_agent")


class GridFailed(RuntimeError):
    """Cells of a grid failed twice (or could not run because a model they need failed to train). The other
    cells were done; the table, also written to ``out``, marks the failed ones ``failed``.

    :param table: the markdown table, as :func:`run_grid` would have returned it
    :param failures: the error of every failed cell, by cell name
    :param n_cells: cells of the grid
    """

    def __init__(self, table: str, failures: Mapping[str, str], n_cells: int) -> None:
        self.table = table
        self.failures = dict(failures)
        lines = [f"{len(self.failures)} of {n_cells} grid cells failed (a failing cell is retried once); the table "
                 f"marks them {FAILED!r}:"]
        lines += [f"  {name}: {error}" for name, error in self.failures.items()]
        super().__init__("\n".join(lines))


@dataclass(frozen=True)
class _Condition:
    """A column block of the grid: its label, env id, human policy and env overrides."""

    name: str
    env_id: str
    human_policy: str
    overrides: dict[str, Any]


def _grid_int(where: str, key: str, value: Any, low: int, high: int) -> int:
    """An integer setting of a grid file (``1000.0`` too), or one error naming where, the key, the value and the
    allowed range."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{where}{key}={_short(value)} is not allowed; expected an integer in [{low}, {high}]")
    return value


def _mapping(where: str, value: Any, what: str) -> dict[Any, Any]:
    """A grid file's mapping (None: empty), or one error naming where, the value and what it must map."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}={_short(value)} must be a mapping of {what}")
    return dict(value)


def _conditions(spec: Mapping[str, Any]) -> list[_Condition]:
    conditions = []
    import dataclasses

    from multicrowdnav import MultiCrowdNavConfig
    from multicrowdnav.config import HumanConfig

    known = ["robots", "humans", "human_policy"] + [f.name for f in dataclasses.fields(MultiCrowdNavConfig)]
    max_steps = _grid_int("", "max_steps", spec.get("max_steps", 150), 1, 10**9)
    for name, setting in _mapping("conditions", spec.get("conditions"),
                                  "condition labels to settings ({robots: 1, humans: 20})").items():
        setting = _mapping(f"condition {name!r}", setting, "settings (robots, humans, human_policy and the env "
                           "config's fields)")
        for key in setting:
            # the grid's own keys first: 'humnas' means 'humans', not the config's 'human'
            if str(key).split(".")[0] not in known:
                raise ValueError(f"condition {name!r}: unknown key {key!r}.{did_you_mean(key, known)} Allowed: "
                                 "robots, humans, human_policy and the env config's fields")
        robots = _grid_int(f"condition {name!r}: ", "robots", setting.pop("robots", 1), 1, 1000)
        humans = _grid_int(f"condition {name!r}: ", "humans", setting.pop("humans", 20), 0, 5000)
        human_policy = setting.pop("human_policy", None)
        overrides = apply_overrides({"max_steps": max_steps}, setting,
                                    where=f"condition {name!r}")
        if human_policy is not None:  # the grid's shorthand wins over human.policy, as --human-policy does
            overrides = apply_overrides(overrides, {"human.policy": human_policy})
        human_policy = (overrides.get("human") or {}).get("policy", HumanConfig().policy)
        conditions.append(_Condition(str(name), f"R{robots}H{humans}", str(human_policy), overrides))
    return conditions


def _paper_rows(spec: Any, conditions: list[_Condition], trained_on: Mapping[str, str]) -> dict[str, dict[str, Any]]:
    """The ``paper`` rows that a grid's ``paper_rows`` looks up in :mod:`sb3_multisoc.evaluation.paper`.

    ``paper_rows`` maps a row label to the keys of the paper's row (``model``, ``table``, ``n_head``; the training
    setting is the label's ``trained_on`` entry unless given); each condition gets the rows the paper has for its
    env id and human policy.
    """
    from ..evaluation.paper import LOOKUP_KEYS, paper_metrics

    out: dict[str, dict[str, Any]] = {}
    for label, keys in _mapping("paper_rows", spec, "row labels to lookups ({model: ..., table: ...})").items():
        keys = _mapping(f"paper_rows entry {label!r}", keys, "lookup keys")
        allowed = set(LOOKUP_KEYS) - {"test", "human_policy"}  # the conditions give those
        unknown = set(keys) - allowed
        if unknown:
            raise ValueError(f"paper_rows entry {label!r} has the keys {sorted(unknown)}; allowed: {sorted(allowed)}")
        if "trained_on" not in keys:
            if str(label) not in trained_on:
                raise ValueError(f"paper_rows entry {label!r} needs a trained_on key or a trained_on entry")
            keys["trained_on"] = trained_on[str(label)]
        found = False
        for condition in conditions:
            metrics = paper_metrics(test=condition.env_id, human_policy=condition.human_policy, **keys)
            if metrics is not None:
                out.setdefault(condition.name, {})[str(label)] = metrics
                found = True
        if not found:
            raise ValueError(f"paper_rows entry {label!r} ({keys}) matches no row of the paper on these conditions")
    return out


def _paper_entry(condition: str, rows: Any) -> dict[str, dict[str, float]]:
    """A grid's ``paper`` entry: row labels to metrics quoted from a paper (the table's columns, as numbers)."""
    names = [key for key, _ in TABLE_COLUMNS]
    out = {}
    for label, metrics in _mapping(f"paper entry {condition!r}", rows, "row labels to metrics").items():
        metrics = _mapping(f"paper entry {condition!r}: row {label!r}", metrics, f"metrics (of {names})")
        for key, value in metrics.items():
            if key not in names:
                raise ValueError(f"paper entry {condition!r}: row {label!r} has the metric {key!r}; allowed: {names}")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isinf(value):
                raise ValueError(f"paper entry {condition!r}: row {label!r}: {key}={_short(value)} must be a number")
        out[str(label)] = metrics
    return out


def _train_cell(args: dict[str, Any]) -> dict[str, Any]:
    """A grid's train cell (run by :func:`~sb3_multisoc.run.distributed.run_cells`): train, and return the saved
    model's path and the bytes of its files, so that evaluate cells on other machines can load it.

    :param args: ``{"train": keyword arguments of train()}``
    """
    from ..run.training import train

    run_dir = train(**{"verbose": 0, **args["train"]})
    saved = sorted(run_dir.glob("R*H*.zip"))
    if not saved:
        raise RuntimeError(f"training wrote no R*H*.zip model into {str(run_dir)!r}")
    files = {saved[0].name: saved[0].read_bytes()}
    stats = saved[0].parent / "vecnormalize.pkl"
    if stats.is_file():
        files[stats.name] = stats.read_bytes()
    return {"model": str(saved[0]), "files": files}


def _evaluate_cell(args: dict[str, Any], trained: dict[str, Any] | None = None) -> dict[str, float]:
    """A grid's evaluate cell: one model on one condition, the paper's protocol; returns the metrics.

    :param args: ``model``, ``env_id``, ``episodes``, ``seed``, ``n_workers``, ``overrides``, ``progress``
        (and ``condition``, ``label`` for the progress line)
    :param trained: the result of the model's train cell, if it was trained by the grid
    """
    from ..evaluation.controllers import make_controller_factory

    if args["progress"]:
        print(f"{args['condition']}: {args['label']}", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(prefix="sb3-multisoc-model-") as tmp:
        model = str(args["model"])
        if trained is not None:
            # the model comes from the train task's result, not its path: the training may have run on
            # another machine (the files keep their names: the loader finds vecnormalize.pkl beside the .zip)
            for name, content in trained["files"].items():
                (Path(tmp) / name).write_bytes(content)
            model = str(Path(tmp) / Path(trained["model"]).name)
        factory = make_controller_factory(model, robots_as_humans=args.get("robots_as_humans", False),
                                          shield=args.get("shield"),
                                          shield_responsibility=args.get("shield_responsibility", 1.0))
        result = evaluate(factory, args["env_id"], progress=args["progress"],
                          n_episodes=args["episodes"], seed=args["seed"], n_workers=args["n_workers"],
                          **args["overrides"])
    return result.metrics


#: the keys of a grid's model entry written as a mapping (``{model: multisoc_r1h20, robots_as_humans: true}``,
#: ``{model: multisoc_r5h20, shield: orca, shield_responsibility: 0.5}``)
MODEL_ENTRY_KEYS = ("model", "robots_as_humans", "shield", "shield_responsibility", "waypoints", "env_kwargs")
#: the keys of a model entry that set the env of its cells, not the controller (``waypoints: true``: the robots plan on
#: the scene's map, ``robot.waypoints``; ``env_kwargs: {robot.wall_rays: 72}``: dotted overrides of the cells'
#: config for what the model observes, as ``--env-kwargs``)
ENV_ENTRY_KEYS = ("waypoints", "env_kwargs")


def _model_entry(label: str, entry: Any) -> tuple[str, dict[str, Any]]:
    """A grid's ``models`` entry as (model, controller options): a model name or path, or a mapping with
    ``model`` and the options of :func:`~sb3_multisoc.evaluation.controllers.make_controller_factory`."""
    if not isinstance(entry, Mapping):
        return str(entry), {}
    unknown = set(entry) - set(MODEL_ENTRY_KEYS)
    if unknown or "model" not in entry:
        raise ValueError(f"models entry {label!r} = {dict(entry)!r}: a mapping needs the key 'model' and may have "
                         f"{list(MODEL_ENTRY_KEYS[1:])}" + (f" (unknown: {sorted(unknown)})" if unknown else ""))
    options = {key: value for key, value in entry.items() if key != "model"}
    for key in ("robots_as_humans", "waypoints"):
        if not isinstance(options.get(key, False), bool):
            raise ValueError(f"models entry {label!r}: {key}={options[key]!r} must be true or false")
    env_kwargs = options.get("env_kwargs", {})
    if not isinstance(env_kwargs, Mapping) or not all(isinstance(key, str) for key in env_kwargs):
        raise ValueError(f"models entry {label!r}: env_kwargs={env_kwargs!r} must be a mapping of config keys "
                         f"(dotted, e.g. robot.wall_rays) to values")
    from ..evaluation.shield import check_shield

    try:
        check_shield(options.get("shield"), options.get("shield_responsibility", 1.0))
    except ValueError as error:
        raise ValueError(f"models entry {label!r}: {error}") from error
    return str(entry["model"]), options


def _cell_name(label: str, condition: str | None = None) -> str:
    return f"train {label!r}" if condition is None else f"evaluate {label!r} on {condition!r}"


def _status_row(text: str) -> str:
    """A row of a cell that is not done (``…``) or failed: no numbers."""
    cells = [text] + ([PENDING] if text == PENDING else ["-"]) * (len(TABLE_COLUMNS) - 1)
    return "| " + " | ".join(cells) + " |"


def _table_lines(conditions: list[_Condition], models: Mapping[str, Any], trained_on: Mapping[str, str],
                 paper: Mapping[str, Any], outcomes: Mapping[str, CellOutcome]) -> list[str]:
    """The markdown table, with the cells done so far; pending ones show ``…``, failed ones ``failed``."""
    extra = ["Trained on"] if trained_on else []
    header = "| Test | Model | " + " | ".join([*extra, *(h for _, h in TABLE_COLUMNS)]) + " |"
    lines = [header, "|" + "---|" * (len(TABLE_COLUMNS) + 2 + len(extra))]

    def prefix(condition: _Condition, label: str) -> str:
        cells = f"| {condition.name} ({condition.human_policy}) | {label} "
        return cells + (f"| {trained_on.get(label, '-')} " if trained_on else "")

    for condition in conditions:
        for label in models:
            outcome = outcomes.get(_cell_name(label, condition.name))
            if outcome is None:
                row = _status_row(PENDING)
            elif not outcome.ok:
                row = _status_row(FAILED)
            else:
                row = format_row(outcome.result)
            lines.append(prefix(condition, label) + row)
        for label, quoted in (paper.get(condition.name) or {}).items():
            lines.append(prefix(condition, label) + format_row({k: float(v) for k, v in dict(quoted).items()}))
    return lines


def run_grid(grid_file: Path, out: Path | None = None, n_workers: int = 1, progress: bool = False, *,
             backend: str = "local", address: str | None = None,
             report: Callable[[str], None] | None = None) -> str:
    """Evaluate every model on every test condition of a grid file and return a markdown table.

    Grid file::

        episodes: 1000
        seed: 1000
        models:                      # row label -> .zip path, shipped model or built-in controller
          goal: goal
          MultiSoc: logs/recurrent_ppo/R5H20_1/R5H20.zip
          MultiSoc, robots as humans: {model: multisoc_r1h20, robots_as_humans: true}
          MultiSoc, ORCA shield: {model: multisoc_r5h20, shield: orca}   # shield_responsibility: 0.5 for a share
          ORCA, waypoints: {model: orca-full, waypoints: true}   # its robots plan on the map (robot.waypoints)
        conditions:                  # column block label -> test setting
          R1H20: {robots: 1, humans: 20, human_policy: orca}
          R5H20: {robots: 5, humans: 20}

    ``train`` (optional) maps a model label to ``{env, n_timesteps, seed, ...}`` arguments of
    :func:`~sb3_multisoc.run.training.train`; such a model is trained first when its path does not exist (``cpus``,
    which is not passed on, sets the CPU cores its Ray task reserves; default the most that ``num_cpus``,
    ``num_threads`` and ``update_workers + 1`` use, at least 1).
    ``trained_on`` (optional) maps a model label to its training condition, shown in a "Trained on" column
    (as in the paper's Table I). ``paper`` (optional) maps a condition to ``{row label: metrics}`` rows
    quoted from a paper (rates and the intrusion ratio as fractions; missing metrics print as ``-``), shown
    after that condition's evaluated rows. ``paper_rows`` (optional) maps a row label to a lookup in the MultiSoc
    paper's results (:func:`sb3_multisoc.evaluation.paper.paper_metrics` keys ``model``, ``table``, ``n_head``, and
    ``trained_on``, by default the label's ``trained_on`` entry): every condition the paper has gets that row.
    ``title`` and ``description`` (markdown) go above the table in ``out``,
    followed by the command that produced it.

    Every training and every evaluation of one model on one condition is a *cell*
    (:mod:`sb3_multisoc.run.distributed`). ``out`` is rewritten (atomically) each time a cell is done, with ``…``
    for the cells still to come, so a stopped grid leaves a partial table. A failing cell is reported and
    retried once; a cell that fails twice shows as ``failed``, the other cells go on, and :class:`GridFailed`
    is raised at the end. The numbers do not depend on the backend, nor on ``n_workers``.

    :param grid_file: the grid YAML file
    :param out: markdown file to write (title, description, producing command and the table)
    :param n_workers: processes of each evaluation (the CPU cores each evaluate cell reserves on Ray)
    :param progress: progress lines and bars on stderr
    :param backend: ``"local"`` (the cells one after the other in this process) or ``"ray"`` (each cell a Ray
        task, as many at once as the cluster has CPUs for)
    :param address: the Ray cluster (``HOST:PORT``); only with ``backend="ray"``. None: ``RAY_ADDRESS``, else a
        Ray instance on this machine
    :param report: where failure reports go (default: stderr)
    :return: the table (without the title and description)
    :raises GridFailed: after the other cells are done, when cells failed twice
    """
    check_backend(backend, address)
    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
        raise ValueError(f"n_workers={n_workers!r} must be an integer >= 1")
    if out is not None:  # before any work: a table that cannot be written would lose the grid's results
        check_output_file(out, "--out")
    spec = _read_grid(grid_file)
    grid = _check_grid(spec, grid_file, n_workers)
    cells = _grid_cells(grid, spec, n_workers=n_workers, progress=progress, backend=backend)
    return _run_grid_cells(grid, cells, preamble=_preamble(spec, grid_file, out), out=out, progress=progress,
                           backend=backend, address=address, report=report)


@dataclass(frozen=True, kw_only=True)
class _Grid:
    """A grid file, checked: what its cells evaluate and what its table shows."""

    #: the column blocks, in file order
    conditions: list[_Condition]
    #: row label -> the file's model entry (for the table's rows)
    models: dict[Any, Any]
    #: row label -> (model, controller and env options)
    entries: dict[str, tuple[str, dict[str, Any]]]
    #: row label -> its training setting (the "Trained on" column)
    trained_on: dict[str, str]
    #: condition -> {row label: quoted metrics}
    paper: dict[str, dict[str, Any]]
    episodes: int
    seed: int


def _read_grid(grid_file: Path) -> Mapping[str, Any]:
    """Step 1 of :func:`run_grid`: the grid file, a mapping of :data:`GRID_KEYS` (safe YAML)."""
    spec = read_data_file(grid_file, "grid file") or {}
    if not isinstance(spec, Mapping):
        raise ValueError(f"grid file {str(grid_file)!r} must be a mapping")
    unknown = set(spec) - GRID_KEYS
    if unknown:
        raise ValueError(f"unknown keys {sorted(unknown)} in grid file; allowed: {sorted(GRID_KEYS)}")
    return spec


def _check_grid(spec: Mapping[str, Any], grid_file: Path, n_workers: int) -> _Grid:
    """Step 2: every setting of the grid checked, before any cell runs (conditions build their env config and fit
    in memory with ``n_workers`` copies)."""
    models = _mapping("models", spec.get("models"), "row labels to models (a name, a .zip path or {model: ...})")
    conditions = _conditions(spec)
    if not models or not conditions:
        raise ValueError("a grid needs at least one entry under 'models' and one under 'conditions'")
    trained_on = {str(k): str(v) for k, v in _mapping("trained_on", spec.get("trained_on"),
                                                      "model labels to their training setting").items()}
    paper = {str(k): _paper_entry(str(k), v)
             for k, v in _mapping("paper", spec.get("paper"), "condition labels to quoted rows").items()}
    unknown_conditions = set(paper) - {c.name for c in conditions}
    if unknown_conditions:
        raise ValueError(f"paper entries {sorted(unknown_conditions)} are not conditions; conditions: "
                         f"{sorted(c.name for c in conditions)}")
    for condition, rows in _paper_rows(spec.get("paper_rows"), conditions, trained_on).items():
        paper.setdefault(condition, {}).update(rows)
    quoted_labels = {str(label) for rows in paper.values() for label in dict(rows or {})}
    unknown_labels = set(trained_on) - set(models) - quoted_labels
    if unknown_labels:
        raise ValueError(f"trained_on entries {sorted(unknown_labels)} are not models; models: {sorted(models)}")
    episodes = spec.get("episodes", 1000)
    if isinstance(episodes, float) and episodes.is_integer():  # e.g. 1e3 written as 1000.0
        episodes = int(episodes)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} in grid file {str(grid_file)!r} must be an integer >= 1")
    seed = _grid_int("", "seed", spec.get("seed", 1000), 0, 2**32 - 1)
    for condition in conditions:  # a bad setting fails here, before any cell runs
        try:
            config = make_config(condition.env_id, **{**condition.overrides, "mode": "episode"})
        except (TypeError, ValueError) as error:
            raise ValueError(f"condition {condition.name!r}: {error}") from error
        check_memory(config, n_copies=n_workers, what=f"condition {condition.name!r}")
    entries = {str(label): _model_entry(str(label), model) for label, model in models.items()}
    for label, (_, options) in entries.items():  # and a model entry's own env settings, on every condition
        if options.get("env_kwargs"):
            for condition in conditions:
                try:
                    make_config(condition.env_id, **apply_overrides({**condition.overrides, "mode": "episode"},
                                                                    dict(options["env_kwargs"])))
                except (TypeError, ValueError) as error:
                    raise ValueError(f"models entry {label!r} on condition {condition.name!r}: {error}") from error
    return _Grid(conditions=conditions, models=models, entries=entries, trained_on=trained_on, paper=paper,
                 episodes=episodes, seed=seed)


def _grid_cells(grid: _Grid, spec: Mapping[str, Any], *, n_workers: int, progress: bool, backend: str) -> list[Cell]:
    """Step 3: the cells, each model's training first (when its file does not exist), then every model on every
    condition; an unknown controller name or a bad option fails here, before any cell runs."""
    from ..evaluation.controllers import make_controller_factory

    cells = []
    for label, train_spec in _mapping("train", spec.get("train"), "model labels to train() arguments").items():
        if label not in grid.models:
            raise ValueError(f"train entry {label!r} is not one of the models {sorted(grid.models)}")
        train_spec = _mapping(f"train entry {label!r}", train_spec, "train() arguments ({env: ..., n_timesteps: ...})")
        if not Path(grid.entries[str(label)][0]).exists():
            cells.append(_train_cell_spec(str(label), train_spec, backend))
    trains = {cell.args["label"]: cell.name for cell in cells}
    for label, (model, options) in grid.entries.items():
        if label not in trains:
            make_controller_factory(model, **{k: v for k, v in options.items() if k not in ENV_ENTRY_KEYS})
    for condition in grid.conditions:
        for label, (model, options) in grid.entries.items():
            overrides = condition.overrides
            if options.get("waypoints"):
                overrides = apply_overrides(overrides, {"robot.waypoints": True})
            if options.get("env_kwargs"):
                overrides = apply_overrides(overrides, dict(options["env_kwargs"]))
            controller_options = {k: v for k, v in options.items() if k not in ENV_ENTRY_KEYS}
            args = {"condition": condition.name, "label": label, "model": model, **controller_options,
                    "env_id": condition.env_id, "episodes": grid.episodes, "seed": grid.seed,
                    "n_workers": n_workers, "overrides": overrides,
                    # bars drawn by Ray workers would reach this terminal as garbled log lines
                    "progress": progress and backend == "local"}
            cells.append(Cell(_cell_name(label, condition.name), _evaluate_cell, args, num_cpus=n_workers,
                              after=(trains[str(label)],) if str(label) in trains else ()))
    return cells


def _run_grid_cells(grid: _Grid, cells: list[Cell], *, preamble: str, out: Path | None, progress: bool,
                    backend: str, address: str | None, report: Callable[[str], None] | None) -> str:
    """Step 4: run the cells on the backend, rewriting ``out`` after each; the table, or :class:`GridFailed`."""
    outcomes: dict[str, CellOutcome] = {}

    def write() -> str:
        table = "\n".join(_table_lines(grid.conditions, grid.models, grid.trained_on, grid.paper, outcomes))
        if out is not None:
            atomic_write_text(Path(out), preamble + table + "\n")
        return table

    def on_result(outcome: CellOutcome) -> None:
        outcomes[outcome.cell.name] = outcome
        if progress and backend != "local":
            state = "done" if outcome.ok else f"failed ({outcome.error})"
            print(f"[{len(outcomes)}/{len(cells)}] {outcome.cell.name}: {state}", file=sys.stderr, flush=True)
        write()  # after every cell: a long grid that is stopped keeps what it did

    # join the cluster before the first (placeholder) table is written: a failed connection leaves no table
    connected = connect_ray(address) if backend == "ray" else False
    try:
        write()
        run_cells(cells, backend=backend, address=address, on_result=on_result, report=report)
    finally:
        if connected:
            import_ray().shutdown()
    table = write()
    failures = {name: str(outcome.error) for name, outcome in outcomes.items() if not outcome.ok}
    if failures:
        raise GridFailed(table, failures, len(cells))
    return table


def _train_cell_spec(label: str, train_spec: dict[str, Any], backend: str) -> Cell:
    """The train cell of a model: the arguments of train() and the CPU cores it keeps busy."""
    cpus = train_spec.pop("cpus", None)
    if cpus is None:
        cpus = max(1, *(int(train_spec.get(key, 0) or 0) for key in ("num_cpus", "num_threads")),
                   int(train_spec.get("update_workers", 0) or 0) + 1)
    if isinstance(cpus, bool) or not isinstance(cpus, int) or cpus < 1:
        raise ValueError(f"train entry {label!r}: cpus={cpus!r} must be an integer >= 1")
    if backend != "local":
        # a Ray worker runs in another directory (maybe on another machine): relative paths mean this one's
        train_spec["log_folder"] = train_spec.get("log_folder", "logs")
        for key in _TRAIN_PATH_KEYS:
            if train_spec.get(key) is not None:
                train_spec[key] = str(Path(str(train_spec[key])).resolve())
    return Cell(_cell_name(label), _train_cell, {"label": label, "train": train_spec}, num_cpus=cpus)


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
    from ..evaluation.controllers import BUILTIN_CONTROLLERS, GoalSeekingController, ModelController, shipped_models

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
        from ..run.training import train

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
    start_episode(controller, env)
    frames = [env.render()]
    while env.agents:
        observations, *_ = env.step(controller.act({a: observations[a] for a in env.agents}))
        frames.append(env.render())
    path = write_video(frames, out, fps=8.0)
    print(f"wrote {path} ({len(frames)} frames)")
    return {k: v for k, v in rows["MultiSoc"].items() if not (isinstance(v, float) and math.isnan(v))}
