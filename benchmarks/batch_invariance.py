"""Do a shipped model's episodes depend on how the evaluation splits them? Counts, per model, the episodes whose
robots' outcomes (status, step of the end) differ between batch sizes and worker counts, and the cost of the
batch-invariant forward against PyTorch's own.

For each shipped model, on its first reported cell (the first key of its ``metrics.json``), the same episodes
(seed ``--seed`` on) are evaluated with the batch-invariant forward (the default of
:class:`~sb3_multisoc.evaluation.ModelController`) as ``batch_size x n_workers`` = 256 x 1, 7 x 1, 256 x 2 and
256 x 3 (``--with-per-episode`` adds 1 x 1, the per-episode path: slow), and once with PyTorch's own forward
(``batch_invariant=False``, 256 x 1). It prints per model: the episodes that differ from 256 x 1 for each
setting (the goal: 0), the episodes where PyTorch's forward ends otherwise than the invariant one (rounding
effects on the model's figures), both success rates, and the wall-clock and CPU seconds of the two 256 x 1 runs
(their ratio is the cost of invariance; the CPU time is the one to trust on a machine shared with other work).

``--other-kernels`` also runs the 256 x 1 evaluation in a child process under another CPU kernel selection (the
one of ``scripts/test_other_kernels.sh``: numba for a generic x86-64, PyTorch's default kernels, numpy without its
dispatched SIMD), as another machine would, and counts the episodes that end otherwise and the change of each
metric (the model's figures must stay within sampling noise).

    python benchmarks/batch_invariance.py [--models multisoc_r1h20 ...] [--episodes 1000] [--seed 1000]
                                          [--with-per-episode] [--other-kernels] [--json out.json]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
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


#: the kernel selection of scripts/test_other_kernels.sh (numpy's dispatched features are found at run time)
OTHER_KERNELS = {"NUMBA_CPU_NAME": "generic", "ATEN_CPU_CAPABILITY": "default", "DNNL_MAX_CPU_ISA": "SSE41",
                 "MKL_ENABLE_INSTRUCTIONS": "SSE4_2"}


def other_kernels_run(name: str, cell: str, episodes: int, seed: int) -> dict[str, Any]:
    """``{"ends": ..., "metrics": ...}`` of the 256 x 1 evaluation in a child process under :data:`OTHER_KERNELS`."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    env = {**os.environ, **OTHER_KERNELS,
           "NPY_DISABLE_CPU_FEATURES": " ".join(f for f in __cpu_dispatch__ if __cpu_features__.get(f))}
    out = subprocess.run([sys.executable, __file__, "--child", name, cell, str(episodes), str(seed)], env=env,
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def child(name: str, cell: str, episodes: int, seed: int) -> None:
    result = evaluate(functools.partial(model_controller, str(shipped_models()[name]), True), cell,
                      n_episodes=episodes, seed=seed, batch_size=256)
    print(json.dumps({"ends": ends(result), "metrics": result.metrics}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--models", nargs="+", default=None, help="shipped model names (default: all)")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--with-per-episode", action="store_true", help="also batch size 1 (the per-episode path)")
    parser.add_argument("--other-kernels", action="store_true", help="also under another CPU kernel selection")
    parser.add_argument("--json", default=None)
    if sys.argv[1:2] == ["--child"]:
        name, cell, episodes, seed = sys.argv[2:6]
        child(name, cell, int(episodes), int(seed))
        return
    args = parser.parse_args()
    shipped = shipped_models()
    names = args.models or sorted(shipped)
    settings = [(256, 1), (7, 1), (256, 2), (256, 3)] + ([(1, 1)] if args.with_per_episode else [])
    rows = []
    for name in names:
        path = str(shipped[name])
        cell = cell_of(shipped[name])
        runs, seconds = {}, {}
        cpu = {}
        for batch_size, n_workers in settings:
            start, start_cpu = time.perf_counter(), time.process_time()
            runs[batch_size, n_workers] = evaluate(functools.partial(model_controller, path, True), cell,
                                                   n_episodes=args.episodes, seed=args.seed, batch_size=batch_size,
                                                   n_workers=n_workers)
            seconds[batch_size, n_workers] = time.perf_counter() - start
            cpu[batch_size, n_workers] = time.process_time() - start_cpu
        start, start_cpu = time.perf_counter(), time.process_time()
        plain = evaluate(functools.partial(model_controller, path, False), cell, n_episodes=args.episodes,
                         seed=args.seed, batch_size=256)
        plain_seconds, plain_cpu = time.perf_counter() - start, time.process_time() - start_cpu
        reference = runs[256, 1]
        row = {
            "model": name, "cell": cell, "episodes": args.episodes,
            "differing": {f"{b}x{w}": differing_episodes(reference, run) for (b, w), run in runs.items()
                          if (b, w) != (256, 1)},
            "plain_vs_invariant": differing_episodes(reference, plain),
            "success_invariant": reference.metrics["success_rate"], "success_plain": plain.metrics["success_rate"],
            "seconds_invariant": round(seconds[256, 1], 1), "seconds_plain": round(plain_seconds, 1),
            "cpu_seconds_invariant": round(cpu[256, 1], 1), "cpu_seconds_plain": round(plain_cpu, 1),
        }
        if args.other_kernels:
            other = other_kernels_run(name, cell, args.episodes, args.seed)
            row["other_kernels_differing"] = len({x[0] for x, y in zip(ends(reference), other["ends"], strict=True)
                                                  if tuple(x) != tuple(y)})
            row["other_kernels_metrics"] = {k: other["metrics"][k] - reference.metrics[k] for k in
                                            ("success_rate", "collision_rate", "timeout_rate", "intrusion_ratio")}
            print(f"{name:24s} other kernels: {row['other_kernels_differing']} episodes differ; metric changes "
                  + ", ".join(f"{k} {v:+.4f}" for k, v in row["other_kernels_metrics"].items()), flush=True)
        rows.append(row)
        print(f"{name:24s} {cell:6s} differing episodes vs 256x1: "
              + ", ".join(f"{k} {v}" for k, v in row["differing"].items())
              + f" | plain forward: {row['plain_vs_invariant']} episodes differ, success {row['success_plain']:.4f}"
              f" vs {row['success_invariant']:.4f} | 256x1 {row['seconds_invariant']} s invariant, "
              f"{row['seconds_plain']} s plain (CPU {row['cpu_seconds_invariant']} / {row['cpu_seconds_plain']} s)",
              flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
