"""Evaluation throughput: the per-episode path against the batched path, side by side in one process.

Each case runs the same evaluation twice in this process: ``evaluate(..., batch_size=1)`` (the per-episode path,
one :class:`~multicrowdnav.MultiCrowdNavEnv` episode after the other, the code ``evaluate`` ran before batching)
and ``evaluate(..., batch_size=B)`` (the default, ``B`` episodes at a time on one batched engine with one
controller call per step). Both on one process (``n_workers=1``), as
``sb3-multisoc evaluate MODEL --robots R --humans H --episodes N --seed 1000 --n-workers 1`` runs them.

It prints, per case: the seconds of each path (wall clock and this process's CPU time; the CPU-time ratio is the
one to trust on a machine shared with other work), episodes per second, the speed-up, both metric sets and the
number of episodes whose robots' statuses differ between the two (0 for the built-in controllers, which are bit
for bit the same; none or a few for a model, whose batched matrix products round differently), with each metric's
difference beside its standard error over the robots (the sampling noise it must stay within).

    python benchmarks/eval_throughput.py [--cases r1h20 r5h20 doorway] [--episodes N] [--batch-size 64]
                                         [--json out.json]

Cases, 1000 episodes each (the paper's protocol; ``--episodes`` overrides the count): ``r1h20``
(``multisoc_r1h20`` on R1H20), ``r5h20`` (``multisoc_r5h20`` on R5H20), ``doorway`` (``orca-full`` on R3H10 in
the doorway scenario). The per-episode path takes about 2, 5 and 1.5 minutes of CPU for them.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import numpy as np

from sb3_multisoc.evaluation import DEFAULT_BATCH_SIZE, evaluate
from sb3_multisoc.evaluation.controllers import make_controller_factory

#: name -> (controller, env id, config overrides, default episodes)
CASES: dict[str, tuple[str, str, dict[str, Any], int]] = {
    "r1h20": ("multisoc_r1h20", "R1H20", {}, 1000),
    "r5h20": ("multisoc_r5h20", "R5H20", {}, 1000),
    "doorway": ("orca-full", "R3H10", {"scenario": "doorway"}, 1000),
}

SHOWN = ("success_rate", "collision_rate", "timeout_rate", "intrusion_ratio", "travel_time", "travel_length",
         "reward")


def standard_errors(outcomes: list[Any]) -> dict[str, float]:
    """The sampling noise of each shown metric: its standard error over the robots (the intrusion ratio: over the
    episodes), treating robots as independent."""
    n = len(outcomes)
    status = np.array([o.status for o in outcomes])
    out = {}
    for key, name in (("success_rate", "reached_goal"), ("collision_rate", "collided"), ("timeout_rate", "timed_out")):
        p = float(np.mean(status == name))
        out[key] = float(np.sqrt(p * (1.0 - p) / n))
    for key, field in (("travel_time", "travel_time"), ("travel_length", "path_length"), ("reward", "episode_return")):
        values = np.array([getattr(o, field) for o in outcomes])
        out[key] = float(values.std(ddof=1) / np.sqrt(n))
    by_episode: dict[int, list[Any]] = {}
    for o in outcomes:
        by_episode.setdefault(o.episode, []).append(o)
    groups = by_episode.values()
    ratios = np.array([sum(o.intrusion_steps for o in g) / max(1, sum(o.steps for o in g)) for g in groups])
    out["intrusion_ratio"] = float(ratios.std(ddof=1) / np.sqrt(len(ratios)))
    return out


def timed(factory: Any, env_id: str, overrides: dict[str, Any], episodes: int, batch_size: int) -> dict[str, Any]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = evaluate(factory, env_id, n_episodes=episodes, seed=1000, n_workers=1, batch_size=batch_size,
                      **overrides)
    return {"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu, "result": result}


def run_case(name: str, episodes: int | None, batch_size: int) -> dict[str, Any]:
    model, env_id, overrides, default = CASES[name]
    n = default if episodes is None else episodes
    factory = make_controller_factory(model)
    evaluate(factory, env_id, n_episodes=2, seed=0, batch_size=2, **overrides)  # warm-up: imports, kernels, loads
    old = timed(factory, env_id, overrides, n, 1)
    new = timed(factory, env_id, overrides, n, batch_size)
    statuses = {}
    for path, run in (("old", old), ("new", new)):
        by_episode: dict[int, list[str]] = {}
        for o in run["result"].outcomes:
            by_episode.setdefault(o.episode, []).append(o.status)
        statuses[path] = by_episode
    differ = sum(statuses["old"][k] != statuses["new"][k] for k in statuses["old"])
    identical = old["result"].outcomes == new["result"].outcomes
    return {
        "case": name, "controller": model, "env": env_id, "overrides": overrides, "episodes": n,
        "batch_size": batch_size,
        **{f"{path}_{k}": run[k] for path, run in (("old", old), ("new", new)) for k in ("wall_s", "cpu_s")},
        "old_episodes_per_s": n / old["wall_s"], "new_episodes_per_s": n / new["wall_s"],
        "ratio_wall": old["wall_s"] / new["wall_s"], "ratio_cpu": old["cpu_s"] / new["cpu_s"],
        "episodes_with_other_statuses": differ, "outcomes_identical": identical,
        "old_metrics": old["result"].metrics, "new_metrics": new["result"].metrics,
        "standard_errors": standard_errors(old["result"].outcomes),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--episodes", type=int, default=None, help="episodes of every case (default: the case's)")
    parser.add_argument("--batch-size", type=int, default=DEFAULT_BATCH_SIZE)
    parser.add_argument("--json", default=None, help="also write the rows to this file ('-': print them last, on "
                                                     "stdout, as benchmarks/compare.py reads them)")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()}")
    rows = []
    for name in args.cases:
        row = run_case(name, args.episodes, args.batch_size)
        rows.append(row)
        print(f"\n{name}: {row['controller']} on {row['env']} {row['overrides'] or ''}, {row['episodes']} episodes, "
              f"seed 1000, one process, batch {row['batch_size']}")
        print(f"  per-episode path: {row['old_wall_s']:8.1f} s wall {row['old_cpu_s']:8.1f} s cpu "
              f"{row['old_episodes_per_s']:8.2f} episodes/s")
        print(f"  batched path:     {row['new_wall_s']:8.1f} s wall {row['new_cpu_s']:8.1f} s cpu "
              f"{row['new_episodes_per_s']:8.2f} episodes/s")
        print(f"  speed-up: {row['ratio_wall']:.1f}x wall, {row['ratio_cpu']:.1f}x cpu; episodes with other statuses: "
              f"{row['episodes_with_other_statuses']}; outcomes identical: {row['outcomes_identical']}")
        print("  metric            per-episode      batched   difference  standard error")
        for key in SHOWN:
            old_value, new_value = row["old_metrics"][key], row["new_metrics"][key]
            print(f"  {key:16s} {old_value:12.5f} {new_value:12.5f} {new_value - old_value:12.2e} "
                  f"{row['standard_errors'][key]:12.2e}")
    print(f"\nload average after: {os.getloadavg()}")
    if args.json == "-":
        print(json.dumps(rows, indent=2))
    elif args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=2)


if __name__ == "__main__":
    main()
