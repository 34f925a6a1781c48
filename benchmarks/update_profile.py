"""Where a compact MultiSoc PPO update spends its time: fixed and per-sample costs, worker waits, top operations.

Builds the benchmark's RecurrentPPO (``train_throughput.py``'s settings and callbacks, ``--env`` x ``--n-copies``,
compact preset, one torch thread), collects two rollouts, then on the last rollout:

1. **Fixed and per-sample cost.** Times ``model.train()`` (5 epochs over the 4,000-step rollout) at several
   minibatch sizes (``--batch-sizes``; best of ``--reps``) and fits ``time = fixed x minibatches + variable``
   by least squares: ``fixed`` is what every minibatch pays whatever its size (Python, operation dispatch, the
   GRU's 50 sequential steps, one pass per node-count bucket, the optimizer step), ``variable`` what grows with
   the samples.
2. **Update worker.** With one update worker (``--update-workers 1``), the update's time and how long the trainer
   waited for the worker's forward and backward parts (a large wait would mean unbalanced parts).
3. **Operations.** ``torch.profiler`` over one serial update at the benchmark's batch size: the
   ``--top`` operations by self CPU time, and the matrix products grouped by shape pattern (``B``: a dimension
   above 200, the batch-like one).

Usage::

    python benchmarks/update_profile.py [--env R5H20] [--n-copies 16] [--batch-sizes 4000 2000 1000 500]
        [--reps 2] [--top 15]
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
from sb3_contrib import RecurrentPPO
from torch.profiler import ProfilerActivity, profile

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train_throughput  # noqa: E402  (the benchmark's PPO settings and callbacks)

from sb3_multisoc.policies import parallel  # noqa: E402


def _best_train_s(model: RecurrentPPO, reps: int) -> float:
    best = float("inf")
    for _ in range(reps):
        start = time.perf_counter()
        model.train()
        best = min(best, time.perf_counter() - start)
    return best


def fixed_and_variable(model: RecurrentPPO, batch_sizes: list[int], reps: int) -> None:
    rollout = model.n_steps * model.env.num_envs
    rows = []
    for batch_size in batch_sizes:
        model.batch_size = batch_size
        minibatches = model.n_epochs * -(-rollout // batch_size)
        rows.append((batch_size, minibatches, _best_train_s(model, reps)))
    model.batch_size = train_throughput.PPO_SETTINGS["batch_size"]
    counts = np.array([[m, 1.0] for _, m, _ in rows])
    fixed, variable = np.linalg.lstsq(counts, np.array([t for *_, t in rows]), rcond=None)[0]
    print("1. update time by minibatch size (serial, 1 thread, best of", reps, "runs)")
    for batch_size, minibatches, seconds in rows:
        print(f"   batch {batch_size:5d}: {minibatches:3d} minibatches, {seconds:.3f} s")
    samples = model.n_epochs * rollout
    print(f"   fit: {1e3 * fixed:.1f} ms fixed per minibatch, {variable:.3f} s variable per update "
          f"({1e6 * variable / samples:.1f} us per sample forward and backward, {samples} sample passes)")


def worker_waits(model: RecurrentPPO, reps: int) -> None:
    waits = {"forward": 0.0, "backward": 0.0}
    phase = ["forward"]
    receive, finish = parallel.UpdateWorkers._receive, parallel.UpdateWorkers._finish_backward

    def timed_receive(self, connection):
        start = time.perf_counter()
        try:
            return receive(self, connection)
        finally:
            waits[phase[0]] += time.perf_counter() - start

    def timed_finish(self):
        phase[0] = "backward"
        try:
            finish(self)
        finally:
            phase[0] = "forward"

    parallel.UpdateWorkers._receive, parallel.UpdateWorkers._finish_backward = timed_receive, timed_finish
    try:
        print("2. with one update worker")
        for _ in range(reps):
            waits.update(forward=0.0, backward=0.0)
            start = time.perf_counter()
            model.train()
            total = time.perf_counter() - start
            print(f"   update {total:.3f} s; the trainer waited {1e3 * waits['forward']:.0f} ms for the worker's "
                  f"forward parts and {1e3 * waits['backward']:.0f} ms for its backward parts "
                  f"({100 * sum(waits.values()) / total:.0f}%)")
    finally:
        parallel.UpdateWorkers._receive, parallel.UpdateWorkers._finish_backward = receive, finish


def operations(model: RecurrentPPO, top: int) -> None:
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        model.train()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    print(f"3. operations of one serial update ({total / 1e6:.3f} s of self CPU time), top {top}")
    for e in sorted(events, key=lambda e: -e.self_cpu_time_total)[:top]:
        print(f"   {100 * e.self_cpu_time_total / total:5.1f}%  {e.count:6d} calls  {e.key}")
    groups: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0])
    for e in prof.key_averages(group_by_input_shape=True):
        if e.key in ("aten::mm", "aten::bmm", "aten::addmm"):
            shapes = [d for d in e.input_shapes if isinstance(d, list) and d][:3]
            pattern = ",".join("x".join("B" if v > 200 else str(v) for v in d) for d in shapes)
            groups[f"{e.key} {pattern}"][0] += e.self_cpu_time_total
            groups[f"{e.key} {pattern}"][1] += e.count
    print("   matrix products by shape pattern")
    for key, (cpu, count) in sorted(groups.items(), key=lambda kv: -kv[1][0])[:top]:
        print(f"   {100 * cpu / total:5.1f}%  {int(count):6d} calls  {key}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="R5H20")
    parser.add_argument("--n-copies", type=int, default=16)
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[4000, 2000, 1000, 500])
    parser.add_argument("--reps", type=int, default=2)
    parser.add_argument("--top", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    print(f"torch {th.__version__}; {args.env} x {args.n_copies} copies, compact preset, 1 thread")
    model = train_throughput.trained_compact_model(args.env, args.n_copies, args.seed, rollouts=2)
    fixed_and_variable(model, args.batch_sizes, args.reps)
    operations(model, args.top)
    model.env.close()
    worker_model = train_throughput.trained_compact_model(args.env, args.n_copies, args.seed, rollouts=2,
                                                          workers=1)
    worker_waits(worker_model, args.reps)
    worker_model.policy.update_workers.close()
    worker_model.env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
