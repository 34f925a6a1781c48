"""The cost of JuPedSim humans (``human.policy: jupedsim``) against ORCA humans, in the evaluation's engine.

For each scene (circle crossing: no walls; the doorway: walls) and crowd size ``H`` the script runs the test
protocol's own path, :func:`~sb3_multisoc.evaluation.evaluate` (one process, the batched engine
:class:`~multicrowdnav.batched.BatchedMultiCrowdNav` in episode mode, ``--episodes`` episodes in one batch, seed
1000), with 3 robots of the built-in ``orca-full`` controller with waypoints (the ORCA robot heading for the next
waypoint of a path round the walls: its episodes last, and it costs the same among every crowd), once among ORCA
humans and once
among the humans of each JuPedSim model (``human.jupedsim_model``). It counts the engine's steps (each
``advance`` steps every copy of the batch, idle ones included: that is the work done) and times, on the same
clock, the whole evaluation and the humans' update alone (``HumanPolicy.velocities``).

It prints, per row: the evaluation's time per copy-step (one env step of one episode: humans, robots, sensing,
observations, rewards, resets and the controller) and per human-step (that over ``H``), the humans' update per
copy-step and per human-step, and the ratio of each to the ORCA row of the same scene and ``H`` (and batch). A
last ORCA row of each block runs ``--orca-episodes`` (64) episodes in one batch: ORCA's humans are one kernel call
for all copies, so their cost per copy falls with the batch; JuPedSim's are one simulation per copy, stepped in a
Python loop, so theirs does not (the evaluation's batch is 256). A warm-up
evaluation runs before each timed one: a whole episode among ORCA humans (every kernel compiled), three steps
among JuPedSim's (JuPedSim imported, the model built).

    python benchmarks/jupedsim_cost.py [--humans 5 20 50] [--scenes circle_crossing doorway]
                                       [--models collision_free_speed ...] [--episodes 4] [--clock wall|cpu]
                                       [--json]

``--clock cpu`` (this process's CPU time) for a machine shared with other work. The defaults take about 2 minutes
of CPU (WarpDriver at H = 50 the most); ``--episodes 8`` halves the noise in about 4. JuPedSim iterates 25 times a step
(its 0.01 s in our 0.25 s; ``human.jupedsim_dt``), one simulation per copy, from Python.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from multicrowdnav.batched import BatchedMultiCrowdNav
from multicrowdnav.config import JUPEDSIM_MODELS
from multicrowdnav.humans import jupedsim_policy, policies
from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import make_controller_factory

CLOCK = time.perf_counter
N_ROBOTS = 3
SEED = 1000
#: the robots: the built-in ORCA robot with waypoints (its episodes last; the same cost among every crowd)
CONTROLLER = "orca-full"


class _Meter:
    """Counts the engine's steps and times the humans' update, by wrapping the two methods for a ``with`` block."""

    def __init__(self, policy_classes: tuple[type, ...]) -> None:
        self.classes = policy_classes
        self.advances = 0
        self.copy_steps = 0
        self.human_s = 0.0

    def __enter__(self) -> _Meter:
        meter = self
        self._saved = [(BatchedMultiCrowdNav, "advance", BatchedMultiCrowdNav.advance)]
        advance = BatchedMultiCrowdNav.advance

        def counted(engine: Any, velocity: Any) -> Any:
            meter.advances += 1
            meter.copy_steps += engine.n_copies
            return advance(engine, velocity)

        BatchedMultiCrowdNav.advance = counted
        for cls in self.classes:
            original = cls.velocities
            self._saved.append((cls, "velocities", original))

            def timed(policy: Any, batch: Any, candidate: Any, _original: Any = original) -> Any:
                start = CLOCK()
                try:
                    return _original(policy, batch, candidate)
                finally:
                    meter.human_s += CLOCK() - start

            cls.velocities = timed
        return self

    def __exit__(self, *exc: object) -> None:
        for cls, name, method in reversed(self._saved):
            setattr(cls, name, method)


def _policy_classes() -> tuple[type, ...]:
    """The classes whose ``velocities`` the rows run: ORCA's and JuPedSim's."""
    return policies.ORCAPolicy, jupedsim_policy.JuPedSimPolicy


def overrides_of(scene: str, crowd: str) -> dict[str, Any]:
    """The env overrides of a row: the scene, waypoints, and the crowd (``orca`` or a JuPedSim model's name)."""
    human = {"policy": "orca"} if crowd == "orca" else {"policy": "jupedsim", "jupedsim_model": crowd}
    return {"scenario": scene, "human": human, "robot": {"waypoints": True}}


def measure(scene: str, n_humans: int, crowd: str, episodes: int) -> dict[str, Any]:
    factory = make_controller_factory(CONTROLLER)
    env_id = f"R{N_ROBOTS}H{n_humans}"
    overrides = overrides_of(scene, crowd)
    # warm-up: among ORCA humans a whole episode (every kernel of the scene compiled: arrivals, respawns, planning);
    # among JuPedSim's a few steps (JuPedSim imported, its model built)
    evaluate(factory, env_id, n_episodes=1, seed=0, n_workers=1, batch_size=1,
             **(overrides if crowd == "orca" else {**overrides, "max_steps": 3}))
    with _Meter(_policy_classes()) as meter:
        start = CLOCK()
        result = evaluate(factory, env_id, n_episodes=episodes, seed=SEED, n_workers=1, batch_size=episodes,
                          **overrides)
        total = CLOCK() - start
    steps = meter.copy_steps
    return {
        "scene": scene, "humans": n_humans, "crowd": crowd, "episodes": episodes, "copy_steps": steps,
        "eval_s": total, "human_s": meter.human_s,
        "step_us": total / steps * 1e6, "step_per_human_us": total / steps / n_humans * 1e6,
        "human_update_us": meter.human_s / steps * 1e6,
        "human_update_per_human_us": meter.human_s / steps / n_humans * 1e6,
        "success_rate": result.metrics["success_rate"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--humans", type=int, nargs="+", default=[5, 20, 50])
    parser.add_argument("--scenes", nargs="+", default=["circle_crossing", "doorway"])
    parser.add_argument("--models", nargs="+", default=list(JUPEDSIM_MODELS), choices=list(JUPEDSIM_MODELS),
                        help="JuPedSim models (human.jupedsim_model) beside ORCA")
    parser.add_argument("--episodes", type=int, default=4, help="episodes of each timed evaluation (one batch)")
    parser.add_argument("--orca-episodes", type=int, default=64,
                        help="episodes (= copies) of an extra ORCA row: ORCA's cost per copy falls with the batch, "
                             "JuPedSim's does not (0: no such row)")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="wall: elapsed time; cpu: this process's CPU time (for a machine busy with other work)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    rows = []
    for scene in args.scenes:
        for n_humans in args.humans:
            reference = None
            for crowd in ("orca", *args.models):
                row = measure(scene, n_humans, crowd, args.episodes)
                print(f"{scene} H={n_humans} {crowd}: {row['step_us']:,.0f} us a copy-step", file=sys.stderr,
                      flush=True)
                reference = reference or row
                row["step_ratio"] = row["step_us"] / reference["step_us"]
                row["human_ratio"] = row["human_update_us"] / reference["human_update_us"]
                rows.append(row)
            if args.orca_episodes:
                row = measure(scene, n_humans, "orca", args.orca_episodes)
                row["step_ratio"] = row["step_us"] / reference["step_us"]
                row["human_ratio"] = row["human_update_us"] / reference["human_update_us"]
                rows.append(row)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{N_ROBOTS} robots ({CONTROLLER}, waypoints), {args.episodes} episodes a row in one batch (the last ORCA "
          f"row of each block: {args.orca_episodes}), seed {SEED}, {args.clock} clock; us per copy-step (one env step "
          "of one episode) and per human-step; x ORCA: against the block's first ORCA row")
    print(f"{'scene':<16} {'H':>3} {'crowd':<30} {'batch':>5} {'copy-steps':>10} {'step [us]':>10} {'/human':>8} "
          f"{'x ORCA':>7} {'humans [us]':>12} {'/human':>8} {'x ORCA':>7}")
    for row in rows:
        print(f"{row['scene']:<16} {row['humans']:>3} {row['crowd']:<30} {row['episodes']:>5} {row['copy_steps']:>10,} "
              f"{row['step_us']:>10,.0f} {row['step_per_human_us']:>8.1f} {row['step_ratio']:>7.2f} "
              f"{row['human_update_us']:>12,.0f} {row['human_update_per_human_us']:>8.1f} {row['human_ratio']:>7.1f}")


if __name__ == "__main__":
    main()
