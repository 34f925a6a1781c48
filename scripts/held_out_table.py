"""The held-out crowd table (issue 43, docs/HELD_OUT_CROWDS.md): run cells of docs/held_out_crowds_grid.yml, one
JSON file per cell, and build the doc's tables from those files.

    python scripts/held_out_table.py run [--grid docs/held_out_crowds_grid.yml] [--results /tmp/jps]
        [--plan reduced|full] [--episodes N] [--crowds orca collision_free_speed social_force ...]
        [--models LABEL ...] [--cells CELL ...] [--dry-run]
    python scripts/held_out_table.py table [--results /tmp/jps] [--doc docs/HELD_OUT_CROWDS.md]

``run`` evaluates each cell exactly as ``sb3-multisoc grid`` does (the grid's own condition parser and cell
function, ``sb3_multisoc.experiments.grid``: the same overrides, seed and controller options), one cell after
the other in this process, and writes ``<results>/<cell>.json`` after each (metrics, episodes, seed, seconds).
A cell whose file exists with the same episodes and seed is skipped, so a stopped run resumes, and a run with more
episodes writes new files beside the old ones (the table takes the most episodes of a cell).

A grid condition's label is ``"<cell> / <crowd>"`` (``"R1H20 / social_force"``). The plans:

* ``full``: every model on every condition of the grid with one of ``--crowds`` (what ``sb3-multisoc grid`` runs
  with all crowds).
* ``reduced``: a model with a ``trained_on`` entry (the shipped models) on its own training cell only: the grid's
  cell of that name, or, where the grid has none (R3H17, R5H15, R3H5), the circle crossing of that size among the
  same crowds; models trained without humans (``...H0``) are left out, a crowd cannot matter to them. A model
  without a ``trained_on`` entry (the generalist, the classical robots) on every cell of the grid.

``table`` writes one markdown table per cell (rows: models; columns: crowds; each entry success / collision /
timeout / intrusion in %) between the markers ``<!-- held-out-table:begin -->`` and ``<!-- held-out-table:end -->``
of ``--doc`` (stdout without ``--doc``), and ``<results>/held_out.csv`` with every cell.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import sys
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
GRID = ROOT / "docs" / "held_out_crowds_grid.yml"
RESULTS = Path("/tmp/jps")
#: the crowds of the reduced table, in the order of its columns (the first is the reference, ORCA)
DEFAULT_CROWDS = ("orca", "collision_free_speed", "social_force")
#: the doc's markers round the generated tables
BEGIN, END = "<!-- held-out-table:begin -->", "<!-- held-out-table:end -->"
#: the shown metrics: (key of the evaluation's metrics, heading)
SHOWN = (("success_rate", "S"), ("collision_rate", "C"), ("timeout_rate", "T"), ("intrusion_ratio", "I"))
ENV_ID = re.compile(r"^R(\d+)H(\d+)$")


def split_label(label: str) -> tuple[str, str]:
    """``"R1H20 / social_force"`` -> ``("R1H20", "social_force")``."""
    cell, sep, crowd = str(label).rpartition(" / ")
    if not sep or not cell or not crowd:
        raise ValueError(f"condition {label!r}: a held-out grid's condition label is '<cell> / <crowd>'")
    return cell, crowd


def crowd_settings(conditions: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Each crowd's settings (``human_policy``, ``human.*``) as the grid's conditions give them, by crowd name;
    one crowd must have the same settings in every cell."""
    out: dict[str, dict[str, Any]] = {}
    for label, setting in conditions.items():
        _, crowd = split_label(label)
        own = {k: v for k, v in dict(setting).items()
               if str(k) in ("human_policy", "human") or str(k).startswith("human.")}
        if out.setdefault(crowd, own) != own:
            raise ValueError(f"crowd {crowd!r} has the settings {own} in {label!r} but {out[crowd]} elsewhere")
    return out


def plan(spec: Mapping[str, Any], plan_name: str, crowds: Iterable[str], models: Iterable[str] | None = None,
         cells_kept: Iterable[str] | None = None) -> list[tuple[str, str, dict[str, Any]]]:
    """The cells to run: (model label, condition label, condition settings), in the order of the grid's models,
    then its cells, then ``crowds``.

    :param spec: the grid file's content
    :param plan_name: ``"full"`` or ``"reduced"`` (see the module docstring)
    :param crowds: the crowd names to run (each must be one of the grid's)
    :param models: model labels to keep (None: all of the grid's)
    :param cells_kept: cell labels to keep (``"R1H20"``, ``"R3H17"``; None: all the plan has)
    """
    conditions = {str(k): dict(v) for k, v in (spec.get("conditions") or {}).items()}
    settings = crowd_settings(conditions)
    crowds = list(crowds)
    unknown = [c for c in crowds if c not in settings]
    if unknown:
        raise ValueError(f"crowds {unknown} are not in the grid; its crowds: {list(settings)}")
    labels = [str(m) for m in spec.get("models") or {}]
    if models is not None:
        models = list(models)
        missing = [m for m in models if m not in labels]
        if missing:
            raise ValueError(f"models {missing} are not in the grid; its models: {labels}")
        labels = [m for m in labels if m in models]
    if cells_kept is not None:
        cells_kept = set(cells_kept)
    if plan_name not in ("full", "reduced"):
        raise ValueError(f"plan={plan_name!r}; allowed: full, reduced")
    cells: list[str] = []
    for label in conditions:
        cell, _ = split_label(label)
        if cell not in cells:
            cells.append(cell)
    trained_on = {str(k): str(v) for k, v in (spec.get("trained_on") or {}).items()}
    out = []
    for model in labels:
        if plan_name == "full" or model not in trained_on:
            wanted = cells
        else:
            own = trained_on[model]
            match = ENV_ID.match(own)
            if own not in cells and (match is None or int(match.group(2)) == 0):
                continue  # trained without humans (or on a scene distribution): no cell of its own here
            wanted = [own]
        for cell in wanted:
            if cells_kept is not None and cell not in cells_kept:
                continue
            for crowd in crowds:
                label = f"{cell} / {crowd}"
                if label in conditions:
                    out.append((model, label, conditions[label]))
                elif cell not in cells:  # a training cell the grid lacks: that circle crossing, the same crowd
                    match = ENV_ID.match(cell)
                    assert match is not None
                    out.append((model, label, {"robots": int(match.group(1)), "humans": int(match.group(2)),
                                               **settings[crowd]}))
    return out


def result_path(results: Path, model: str, condition: str, episodes: int, seed: int) -> Path:
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{model}__{condition}").strip("_")
    return results / f"{slug}__e{episodes}_s{seed}.json"


def run(args: argparse.Namespace) -> int:
    from sb3_multisoc.experiments.grid import ENV_ENTRY_KEYS, _conditions, _evaluate_cell, _model_entry
    from sb3_multisoc.run.spec import apply_overrides

    spec = yaml.safe_load(Path(args.grid).read_text())
    episodes = int(args.episodes if args.episodes is not None else spec.get("episodes", 1000))
    seed = int(spec.get("seed", 1000))
    max_steps = int(spec.get("max_steps", 150))
    cells = plan(spec, args.plan, args.crowds, args.models, args.cells)
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)
    print(f"{len(cells)} cells, {episodes} episodes each, seed {seed}; results in {results}", flush=True)
    for i, (model_label, condition_label, setting) in enumerate(cells, 1):
        out = result_path(results, model_label, condition_label, episodes, seed)
        if out.exists():
            print(f"[{i}/{len(cells)}] {model_label} on {condition_label}: done before ({out.name})", flush=True)
            continue
        if args.dry_run:
            print(f"[{i}/{len(cells)}] {model_label} on {condition_label}", flush=True)
            continue
        # the grid's own parser and cell: the same env overrides and controller options as `sb3-multisoc grid`
        (condition,) = _conditions({"max_steps": max_steps, "conditions": {condition_label: dict(setting)}})
        model, options = _model_entry(model_label, spec["models"][model_label])
        overrides = condition.overrides
        if options.get("waypoints"):
            overrides = apply_overrides(overrides, {"robot.waypoints": True})
        cell_args = {"condition": condition_label, "label": model_label, "model": model,
                     **{k: v for k, v in options.items() if k not in ENV_ENTRY_KEYS},
                     "env_id": condition.env_id, "episodes": episodes, "seed": seed, "n_workers": 1,
                     "overrides": overrides, "progress": False}
        wall, cpu = time.perf_counter(), time.process_time()
        metrics = _evaluate_cell(cell_args)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        cell, crowd = split_label(condition_label)
        record = {"model": model_label, "condition": condition_label, "cell": cell, "crowd": crowd,
                  "env_id": condition.env_id, "overrides": overrides, "episodes": episodes, "seed": seed,
                  "wall_s": wall, "cpu_s": cpu, "metrics": metrics}
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(record, indent=1, default=str))
        os.replace(tmp, out)
        shown = " ".join(f"{h}={100 * metrics[k]:.1f}" for k, h in SHOWN)
        print(f"[{i}/{len(cells)}] {model_label} on {condition_label}: {shown} ({wall:.0f} s wall, {cpu:.0f} s cpu)",
              flush=True)
    return 0


def load(results: Path) -> list[dict[str, Any]]:
    """The records of ``results``, the one with the most episodes of each (model, condition)."""
    best: dict[tuple[str, str], dict[str, Any]] = {}
    for path in sorted(Path(results).glob("*__e*_s*.json")):  # the files result_path names
        record = json.loads(path.read_text())
        key = (record["model"], record["condition"])
        if key not in best or record["episodes"] > best[key]["episodes"]:
            best[key] = record
    return list(best.values())


def entry(metrics: Mapping[str, float]) -> str:
    return " / ".join(f"{100 * metrics[k]:.1f}" for k, _ in SHOWN)


def _ordered(first: Iterable[str], values: Iterable[str]) -> list[str]:
    """The distinct ``values``: those of ``first`` in its order, then the others as they come."""
    values = list(dict.fromkeys(values))
    return [v for v in dict.fromkeys(first) if v in values] + [v for v in values if v not in set(first)]


def tables(records: list[dict[str, Any]], crowd_order: Iterable[str] = (), cell_order: Iterable[str] = (),
           model_order: Iterable[str] = ()) -> str:
    """One markdown table per cell (``cell_order`` first, then the others as the records name them): rows the
    models (``model_order`` first), columns the crowds (``crowd_order`` first), each entry success / collision /
    timeout / intrusion in %, and the episodes of the row's cells."""
    crowd_order, cell_order, model_order = list(crowd_order), list(cell_order), list(model_order)
    cells = _ordered(cell_order, (r["cell"] for r in records))
    crowds = _ordered(crowd_order, (r["crowd"] for r in records))
    by = {(r["cell"], r["model"], r["crowd"]): r for r in records}
    parts = []
    for cell in cells:
        models = _ordered(model_order, (r["model"] for r in records if r["cell"] == cell))
        shown = [c for c in crowds if any((cell, m, c) in by for m in models)]
        lines = [f"#### {cell}", "",
                 "| Model | Episodes | " + " | ".join(f"{c} (S / C / T / I)" for c in shown) + " |",
                 "|---|---|" + "---|" * len(shown)]
        for model in models:
            row = [by.get((cell, model, c)) for c in shown]
            counts = sorted({r["episodes"] for r in row if r is not None})
            lines.append(f"| {model} | {' / '.join(map(str, counts))} | "
                         + " | ".join("-" if r is None else entry(r["metrics"]) for r in row) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def write_csv(records: list[dict[str, Any]], path: Path) -> None:
    keys = sorted({k for r in records for k in r["metrics"]})
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["model", "cell", "crowd", "env_id", "episodes", "seed", "wall_s", "cpu_s", *keys])
        for r in records:
            writer.writerow([r["model"], r["cell"], r["crowd"], r["env_id"], r["episodes"], r["seed"],
                             f"{r['wall_s']:.1f}", f"{r['cpu_s']:.1f}", *(r["metrics"].get(k, "") for k in keys)])


def splice(doc: str, table: str) -> str:
    """``doc`` with ``table`` between its markers."""
    start, end = doc.find(BEGIN), doc.find(END)
    if start < 0 or end < start:
        raise ValueError(f"the doc has no {BEGIN} ... {END} markers")
    return doc[:start + len(BEGIN)] + "\n\n" + table + "\n" + doc[end:]


def table(args: argparse.Namespace) -> int:
    records = load(Path(args.results))
    if not records:
        print(f"no results in {args.results}", file=sys.stderr)
        return 1
    spec = yaml.safe_load(Path(args.grid).read_text())
    conditions = {str(k): v for k, v in (spec.get("conditions") or {}).items()}
    text = tables(records, crowd_settings(conditions), [split_label(label)[0] for label in conditions],
                  [str(m) for m in spec.get("models") or {}])
    write_csv(records, Path(args.results) / "held_out.csv")
    if args.doc:
        doc = Path(args.doc)
        doc.write_text(splice(doc.read_text(), text))
        print(f"wrote {len(records)} cells into {doc}")
    else:
        print(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="evaluate the plan's cells, one JSON file each")
    r.add_argument("--grid", default=str(GRID))
    r.add_argument("--results", default=str(RESULTS))
    r.add_argument("--plan", choices=("reduced", "full"), default="reduced")
    r.add_argument("--episodes", type=int, default=None, help="episodes a cell (default: the grid's)")
    r.add_argument("--crowds", nargs="+", default=list(DEFAULT_CROWDS))
    r.add_argument("--models", nargs="+", default=None, help="model labels of the grid (default: all)")
    r.add_argument("--cells", nargs="+", default=None, help="cell labels to keep (default: all the plan has)")
    r.add_argument("--dry-run", action="store_true", help="list the cells to run, run none")
    r.set_defaults(func=run)
    t = sub.add_parser("table", help="the doc's tables from the JSON files")
    t.add_argument("--grid", default=str(GRID))
    t.add_argument("--results", default=str(RESULTS))
    t.add_argument("--doc", default=None, help="write the tables between the markers of this file")
    t.set_defaults(func=table)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
