"""Time :func:`multicrowdnav.humans.orca.orca_velocities` against RVO2's ``doStep`` (the ``pyrvo`` wheel).

Scenario: ``n`` agents on an antipodal circle (radius 0.3 m, max speed 1 m/s, preferred speed 1 m/s
towards the opposite point, neighbour distance 10 m, 10 neighbours, time horizon 5 s, step 0.25 s), the
same as the RVO2 reference fixture for n = 20. The circle radius grows with ``n`` to leave about 1 m per
agent on the circumference.

RVO2 runs the scenario; before every step the preferred velocities are set from Python (not timed) and
then ``do_step`` is timed alone. The states RVO2 went through (positions, velocities, preferred
velocities) are recorded and :func:`orca_velocities` is timed on exactly those states, one call per step,
with the same untimed Python work in between so that both see the same cache conditions. Each figure is
the mean per step over the run, median over ``--repeats`` repeats. ``doStep`` also moves the agents and
rebuilds its k-d tree; ``orca_velocities`` returns velocities only (moving the agents costs well under a
microsecond in numpy).

Usage: ``python benchmarks/orca_vs_rvo2.py [--steps 100] [--repeats 5] [--sizes 10 20 50 100]``
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from multicrowdnav.humans.orca import orca_velocities

DT = 0.25
NEIGHBOR_DIST = 10.0
MAX_NEIGHBORS = 10
TIME_HORIZON = 5.0
RADIUS = 0.3
MAX_SPEED = 1.0


def circle_start(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Start positions and goals (n, 2) [m] of the antipodal circle."""
    circle_radius = max(6.0, n * 1.0 / (2.0 * math.pi))
    angle = 2.0 * math.pi * np.arange(n) / n
    start = circle_radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return start, -start


def pref_velocity(goal: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Unit-speed preferred velocity towards the goal, slowed down so as not to overshoot [m/s]."""
    d = goal - position
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    scale = np.minimum(1.0, dist / DT) / np.maximum(dist, 1e-12)
    return d * scale


def run_rvo2(n: int, steps: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Run the scenario in RVO2.

    :return: mean ``do_step`` time [us] and the visited states: positions and velocities (steps, n, 2),
        preferred velocities (steps, n, 2), all as the inputs of each step
    """
    import pyrvo

    start, goal = circle_start(n)
    sim = pyrvo.RVOSimulator(DT, NEIGHBOR_DIST, MAX_NEIGHBORS, TIME_HORIZON, TIME_HORIZON, RADIUS, MAX_SPEED)
    for i in range(n):
        sim.add_agent((float(start[i, 0]), float(start[i, 1])))
    positions = np.empty((steps, n, 2))
    velocities = np.empty((steps, n, 2))
    prefs = np.empty((steps, n, 2))
    elapsed = 0
    for k in range(steps):
        for i in range(n):
            positions[k, i] = sim.get_agent_position(i).to_tuple()
            velocities[k, i] = sim.get_agent_velocity(i).to_tuple()
        prefs[k] = pref_velocity(goal, positions[k]).astype(np.float32)
        for i in range(n):
            sim.set_agent_pref_velocity(i, (float(prefs[k, i, 0]), float(prefs[k, i, 1])))
        t0 = time.perf_counter_ns()
        sim.do_step()
        elapsed += time.perf_counter_ns() - t0
    return elapsed / steps / 1e3, positions, velocities, prefs


def run_ours(positions: np.ndarray, velocities: np.ndarray, prefs: np.ndarray) -> float:
    """Mean time [us] of one :func:`orca_velocities` call on each recorded state."""
    steps, n, _ = positions.shape
    radius = np.full(n, RADIUS)
    max_speed = np.full(n, MAX_SPEED)
    candidate = np.ones((n, n), dtype=bool)
    update = np.ones(n, dtype=bool)
    _, goal = circle_start(n)
    elapsed = 0
    for k in range(steps):
        pos, vel, pref = positions[k].copy(), velocities[k].copy(), prefs[k].copy()
        pref_velocity(goal, pos)  # the same untimed Python work as in the RVO2 loop
        t0 = time.perf_counter_ns()
        orca_velocities(
            pos, vel, pref, radius, max_speed, candidate, update,
            NEIGHBOR_DIST, MAX_NEIGHBORS, TIME_HORIZON, DT,
        )  # fmt: skip
        elapsed += time.perf_counter_ns() - t0
    return elapsed / steps / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 50, 100])
    args = parser.parse_args()

    # Compile (or load the cached compilation) before timing.
    _, pos, vel, pref = run_rvo2(4, 2)
    run_ours(pos, vel, pref)

    print(f"antipodal circle, {args.steps} steps, mean per step, median of {args.repeats} repeats")
    print(f"{'n':>5} {'orca_velocities [us]':>21} {'pyrvo doStep [us]':>18} {'ratio':>7}")
    for n in args.sizes:
        ours, theirs = [], []
        for _ in range(args.repeats):
            t_rvo2, pos, vel, pref = run_rvo2(n, args.steps)
            theirs.append(t_rvo2)
            ours.append(run_ours(pos, vel, pref))
        t_ours, t_rvo2 = float(np.median(ours)), float(np.median(theirs))
        print(f"{n:>5} {t_ours:>21.2f} {t_rvo2:>18.2f} {t_ours / t_rvo2:>7.2f}")


if __name__ == "__main__":
    main()
