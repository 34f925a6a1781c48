"""Do a shipped model's episodes depend on how the evaluation splits them? Counts, per model, the episodes whose
robots' outcomes (status, step of the end) differ between batch sizes and worker counts, and the cost of the
batch-invariant forward against PyTorch's own.

For each shipped model, on its first reported cell (the first key of its ``metrics.json``), the same episodes
(seed ``--seed`` on) are evaluated with the batch-invariant forward (the default of
:class:`~sb3_multisoc.evaluation.ModelController`) as ``batch_size x n_workers`` = 256 x 1, 7 x 1, 256 x 2 and
256 x 3 (``--with-per-episode`` adds 1 x 1, the per-episode path: slow), and once with PyTorch's own forward
(``batch_invariant=False``, 256 x 1). It prints per model: the episodes that differ from 256 x 1 for each
setting (the goal: 0), the episodes where PyTorch's forward ends otherwise than the invariant one (rounding
effects on the model's figures), both success rates, and the seconds of the two 256 x 1 runs (their ratio is the
cost of invariance; compare on an idle machine, as CPU time is shared by the worker runs).

    python benchmarks/batch_invariance.py [--models multisoc_r1h20 ...] [--episodes 1000] [--seed 1000]
                                          [--with-per-episode] [--json out.json]
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path
from typing import Any

from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import ModelController, shipped_models


def model_controller(path: str, batch_invariant: bool) -> ModelController:
    """A shipped model's controller with the forward asked for (module-level: picklable for the workers)."""
    controller = ModelController.from_path(path)
    controller.batch_invariant = batch_invariant
    return controller


def cell_of(model_path: Path) -> str:
    """The env id of the first cell the model's ``metrics.json`` reports (``R1H20/paper`` -> ``R1H20``)."""
    metrics = model_path.parent / "metrics.json"
    if not metrics.is_file():
        return "R3H10"
    return next(iter(json.loads(metrics.read_text()))).split("/")[0]


def ends(result: Any) -> list[tuple[int, str, int]]:
    """(episode, status, steps) of every robot, the quantities that decide every metric's sample."""
    return [(row["episode"], row["status"], row["steps"]) for row in result.outcome_rows()]


def differing_episodes(a: Any, b: Any) -> int:
    return len({x[0] for x, y in zip(ends(a), ends(b), strict=True) if x != y})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--models", nargs="+", default=None, help="shipped model names (default: all)")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--with-per-episode", action="store_true", help="also batch size 1 (the per-episode path)")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    shipped = shipped_models()
    names = args.models or sorted(shipped)
    settings = [(256, 1), (7, 1), (256, 2), (256, 3)] + ([(1, 1)] if args.with_per_episode else [])
    rows = []
    for name in names:
        path = str(shipped[name])
        cell = cell_of(shipped[name])
        runs, seconds = {}, {}
        for batch_size, n_workers in settings:
            start = time.perf_counter()
            runs[batch_size, n_workers] = evaluate(functools.partial(model_controller, path, True), cell,
                                                   n_episodes=args.episodes, seed=args.seed, batch_size=batch_size,
                                                   n_workers=n_workers)
            seconds[batch_size, n_workers] = time.perf_counter() - start
        start = time.perf_counter()
        plain = evaluate(functools.partial(model_controller, path, False), cell, n_episodes=args.episodes,
                         seed=args.seed, batch_size=256)
        plain_seconds = time.perf_counter() - start
        reference = runs[256, 1]
        row = {
            "model": name, "cell": cell, "episodes": args.episodes,
            "differing": {f"{b}x{w}": differing_episodes(reference, run) for (b, w), run in runs.items()
                          if (b, w) != (256, 1)},
            "plain_vs_invariant": differing_episodes(reference, plain),
            "success_invariant": reference.metrics["success_rate"], "success_plain": plain.metrics["success_rate"],
            "seconds_invariant": round(seconds[256, 1], 1), "seconds_plain": round(plain_seconds, 1),
        }
        rows.append(row)
        print(f"{name:24s} {cell:6s} differing episodes vs 256x1: "
              + ", ".join(f"{k} {v}" for k, v in row["differing"].items())
              + f" | plain forward: {row['plain_vs_invariant']} episodes differ, success {row['success_plain']:.4f}"
              f" vs {row['success_invariant']:.4f} | 256x1 {row['seconds_invariant']} s invariant, "
              f"{row['seconds_plain']} s plain", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
