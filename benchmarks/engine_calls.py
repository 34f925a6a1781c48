"""Time the engine's main calls one by one: a step, a robot respawn, sensing and observations.

    python benchmarks/engine_calls.py [--setting R5H20] [--copies 16] [--repeats 5]

Each figure is the best of ``--repeats`` loops, in CPU time of this process (steadier than wall time on a shared
machine). Use it to compare two commits call by call: run it in both checkouts, alternating.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from multicrowdnav import BatchedMultiCrowdNav, make_config


def best_time_us(call: Callable[[], object], n_calls: int, repeats: int) -> float:
    """Best mean time of one call over ``repeats`` loops of ``n_calls`` [us]."""
    best = np.inf
    for _ in range(repeats):
        start = time.process_time()
        for _ in range(n_calls):
            call()
        best = min(best, (time.process_time() - start) / n_calls)
    return best * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--setting", default="R5H20", help="env id, or <env id>:<scenario>")
    parser.add_argument("--copies", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    env_id, _, scenario = args.setting.partition(":")
    config = make_config(env_id, mode="respawn", **({"scenario": scenario} if scenario else {}))
    engine = BatchedMultiCrowdNav(config, args.copies)
    engine.reset(seeds=list(range(args.copies)))
    actions = np.random.default_rng(0).uniform(-1, 1, size=(engine.n_envs, 2)).astype(np.float32)
    world, rng = engine.batch.worlds[0], np.random.default_rng(1)
    calls = {
        "step": (lambda: engine.step(actions), 200),
        "respawn_robot": (lambda: engine.scenario.respawn_robot(world, 0, rng), 300),
        "sense": (engine.sense, 300),
        "observe": (engine.observe, 300),
    }
    print(f"{args.setting}, {args.copies} copies: best of {args.repeats}, CPU time per call")
    for name, (call, n_calls) in calls.items():
        print(f"{name:>14}: {best_time_us(call, n_calls, args.repeats):9.1f} us")


if __name__ == "__main__":
    main()
