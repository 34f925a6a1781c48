"""Training throughput of the zoo's CPU recipes, each on its own settings, through ``sb3-multisoc train``.

``benchmarks/train_throughput.py`` compares policies and thread settings on one fixed PPO configuration. This
script answers the other question: how fast does each recipe train as it is written in
``zoo_configs/recurrent_ppo.yml``? For each entry it runs :func:`sb3_multisoc.run.training.train` (what
``sb3-multisoc train --env ENTRY --seed 0`` runs: the entry's copies, rollout, minibatches, epochs,
normalisation, training rewards, vec-env options and callbacks), without evaluations or checkpoints, for
``--warmup-rollouts + --rollouts`` rollouts in a temporary folder, and reports the agent-steps/s of the timed
rollouts, collection and PPO updates together, as in a real run.

The times come from the run's ``progress.csv``. After every rollout (before its update) SB3 logs ``time/fps``,
the agent-steps since ``learn`` began over the seconds since then, so ``total_timesteps / fps`` is the elapsed
time at that row (to about 1/fps relatively). Between the rows of rollouts ``w`` and ``W`` lie ``W - w`` rollouts
and ``W - w`` updates. The warm-up rollouts (numba compilation, first allocations) are left out.

The default entries are those of the shipped models. Runs use ``--num-threads`` torch threads (default 1, as the
shipped models' runs, two of which shared the 2 cores), and the copies are stepped in the training process.
Other load on the machine slows every figure: the script prints the load average, and a 1-thread matrix-product
probe (``train_throughput.machine_probe_gflops``) before and after each entry.

Usage::

    python benchmarks/recipe_throughput.py [ENTRY ...] [--rollouts 10] [--warmup-rollouts 2] [--num-threads 1]
        [--json]
"""

from __future__ import annotations

import argparse
import csv
import difflib
import inspect
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from train_throughput import machine_probe_gflops  # noqa: E402

from multicrowdnav import parse_env_id  # noqa: E402
from sb3_multisoc.run.training import train  # noqa: E402
from sb3_multisoc.run.zoo import algo_class, list_entries, load_hyperparams  # noqa: E402

#: the zoo entries of the shipped models (their cards name them)
SHIPPED_ENTRIES = ("R1H20-cpu", "R1H20-attngraph-cpu", "R5H20-cpu", "R3H17-cpu", "R3H0-cpu", "R10H0-cpu",
                   "R5H15-nhead2-cpu", "R5H15-cpu", "R5H15-nhead8-cpu")


def recipe(entry: str) -> dict[str, Any]:
    """What a zoo entry trains with: its env, policy, copies, sub-envs and rollout (RecurrentPPO's defaults for
    what the entry leaves out).

    :raises ValueError: when ``entry`` is not an entry of the file (``train`` would fall back on ``default``)
    """
    names = [name for name, _, _ in list_entries("recurrent_ppo")]
    if entry not in names:
        hint = difflib.get_close_matches(entry, names, n=1)
        raise ValueError(f"entry {entry!r} is not in zoo_configs/recurrent_ppo.yml"
                         + (f"; did you mean {hint[0]!r}?" if hint else f"; it has {names}"))
    env_id, params = load_hyperparams("recurrent_ppo", entry)
    signature = inspect.signature(algo_class("recurrent_ppo").__init__)
    defaults = {name: parameter.default for name, parameter in signature.parameters.items()}
    n_steps, batch_size, n_epochs = (int(params.get(k, defaults[k])) for k in ("n_steps", "batch_size", "n_epochs"))
    n_copies = int(params.get("n_envs", 1))
    n_sub_envs = n_copies * parse_env_id(env_id)[0]
    return {"env_id": env_id, "policy": params.get("policy", "MultiSocPolicy"), "n_copies": n_copies,
            "n_sub_envs": n_sub_envs, "rollout_agent_steps": n_sub_envs * n_steps,
            "n_minibatches": n_sub_envs * n_steps // batch_size, "n_epochs": n_epochs}


def window_throughput(progress: Path, warmup_rollouts: int) -> tuple[float, int, float]:
    """Agent-steps/s between the row of the last warm-up rollout and the last row of ``progress.csv``.

    :return: ``(agent-steps/s, agent-steps, seconds)`` of the window
    :raises ValueError: when the file has too few rows for the window
    """
    with open(progress) as handle:
        rows = [(float(r["time/total_timesteps"]), float(r["time/fps"])) for r in csv.DictReader(handle)
                if r.get("time/total_timesteps") and r.get("time/fps")]
    if len(rows) <= warmup_rollouts or warmup_rollouts < 1:
        raise ValueError(f"{progress} has {len(rows)} rows; a window after {warmup_rollouts} warm-up rollouts "
                         "needs more, and at least one warm-up rollout")
    (steps_0, fps_0), (steps_1, fps_1) = rows[warmup_rollouts - 1], rows[-1]
    seconds = steps_1 / fps_1 - steps_0 / fps_0
    return (steps_1 - steps_0) / seconds, int(steps_1 - steps_0), seconds


def measure(entry: str, *, rollouts: int, warmup_rollouts: int, num_threads: int, seed: int) -> dict[str, Any]:
    """Train ``entry`` for ``warmup_rollouts + rollouts`` rollouts and return its figures."""
    summary = recipe(entry)
    size = summary["rollout_agent_steps"]
    probe_before = machine_probe_gflops()
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="recipe_throughput_") as folder:
        run_dir = train(env=entry, n_timesteps=(warmup_rollouts + rollouts) * size, seed=seed, eval_freq=0,
                        save_freq=0, log_folder=folder, num_threads=num_threads, verbose=0)
        rate, steps, seconds = window_throughput(run_dir / "progress.csv", warmup_rollouts)
    return {
        "entry": entry, **summary,
        "agent_steps_per_s": rate, "timed_agent_steps": steps, "timed_s": seconds,
        "total_s": time.perf_counter() - started, "probe_gflops": [probe_before, machine_probe_gflops()],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("entries", nargs="*", default=list(SHIPPED_ENTRIES),
                        help="zoo entries of zoo_configs/recurrent_ppo.yml (default: the shipped models')")
    parser.add_argument("--rollouts", type=int, default=10, help="timed rollouts (each with its update)")
    parser.add_argument("--warmup-rollouts", type=int, default=2, help="untimed rollouts first (at least 1)")
    parser.add_argument("--num-threads", type=int, default=1, help="torch intra-op threads (train --num-threads)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print the results as JSON instead of a table")
    args = parser.parse_args(argv)
    for name in ("rollouts", "warmup_rollouts", "num_threads"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} {getattr(args, name)} must be >= 1")
    for entry in args.entries:  # every name is checked before the first run
        recipe(entry)

    load_before = os.getloadavg()
    if not args.json:
        print(f"{'entry':<20}{'env':<8}{'policy':<17}{'copies':>7}{'sub-envs':>9}{'rollout':>9}{'mb':>4}{'ep':>4}"
              f"{'a-s/s':>10}{'timed s':>9}{'probe':>10}")
    results = []
    for entry in args.entries:
        results.append(measure(entry, rollouts=args.rollouts, warmup_rollouts=args.warmup_rollouts,
                               num_threads=args.num_threads, seed=args.seed))
        if not args.json:
            r = results[-1]
            print(f"{r['entry']:<20}{r['env_id']:<8}{r['policy']:<17}{r['n_copies']:>7}{r['n_sub_envs']:>9}"
                  f"{r['rollout_agent_steps']:>9}{r['n_minibatches']:>4}{r['n_epochs']:>4}"
                  f"{r['agent_steps_per_s']:>10,.0f}{r['timed_s']:>9.1f}"
                  f"{'/'.join(f'{x:.0f}' for x in r['probe_gflops']):>10}", flush=True)
    load_after = os.getloadavg()
    if args.json:
        print(json.dumps({"results": results, "num_threads": args.num_threads, "rollouts": args.rollouts,
                          "warmup_rollouts": args.warmup_rollouts, "loadavg": [load_before, load_after]}, indent=1))
    else:
        print("columns: entry, env, policy, copies, sub-envs, agent-steps per rollout, minibatches, epochs, "
              "agent-steps/s (rollouts + updates), timed seconds, probe GFLOP/s before/after")
        print(f"load average (1/5/15 min) before {'/'.join(f'{x:.2f}' for x in load_before)}, "
              f"after {'/'.join(f'{x:.2f}' for x in load_after)}; --num-threads {args.num_threads}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
