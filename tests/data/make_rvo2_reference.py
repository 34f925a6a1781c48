"""Regenerate ``rvo2_circle20.npz``: RVO2's run of 20 agents crossing a circle, the ORCA replay reference.

It runs the RVO2 library through the ``pyrvo`` wheel (``pip install --no-deps pyrvo==0.4.3``, RVO2 2.0.3),
which gives the same bits as the Python-RVO2 build the reference was first made with. The scenario (see
``rvo2_circle20.md``): agents ``i = 0..19`` start at ``6 (cos, sin)(2 pi i / 20)`` with goal ``-start``; each
step every agent gets the preferred velocity towards its goal at 1 m/s, slowed so as not to overshoot, read from
RVO2's own (float32) position, then ``doStep`` runs once.

Usage: ``python tests/data/make_rvo2_reference.py [OUT]`` (default: beside this script).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

PARAM_NAMES = ("timeStep", "neighborDist", "maxNeighbors", "timeHorizon", "timeHorizonObst", "radius", "maxSpeed",
               "v_pref")
PARAMS = (0.25, 10.0, 10, 5.0, 5.0, 0.3, 1.0, 1.0)
N_AGENTS = 20
N_STEPS = 100
CIRCLE_RADIUS = 6.0


def run() -> dict[str, np.ndarray]:
    """The reference arrays (float64; exact float32 numbers where they come from RVO2)."""
    import pyrvo

    dt, neighbor_dist, max_neighbors, horizon, horizon_obst, radius, max_speed, v_pref = PARAMS
    sim = pyrvo.RVOSimulator(dt, neighbor_dist, int(max_neighbors), horizon, horizon_obst, radius, max_speed)
    starts = np.array([(CIRCLE_RADIUS * math.cos(2 * math.pi * i / N_AGENTS),
                        CIRCLE_RADIUS * math.sin(2 * math.pi * i / N_AGENTS)) for i in range(N_AGENTS)])
    goals = -starts
    for start in starts:
        sim.add_agent((float(start[0]), float(start[1])))

    def state() -> tuple[np.ndarray, np.ndarray]:
        positions = np.array([sim.get_agent_position(i).to_tuple() for i in range(N_AGENTS)], dtype=np.float64)
        velocities = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(N_AGENTS)], dtype=np.float64)
        return positions, velocities

    positions, velocities = [], []
    pref_velocities = []
    p, v = state()
    positions.append(p)
    velocities.append(v)
    for _ in range(N_STEPS):
        prefs = np.zeros((N_AGENTS, 2))
        for i in range(N_AGENTS):
            p_i = np.array(sim.get_agent_position(i).to_tuple(), dtype=np.float64)
            d = goals[i] - p_i
            n = math.hypot(d[0], d[1])
            prefs[i] = (0.0, 0.0) if n == 0 else d * (min(v_pref, n / dt) / n)
            sim.set_agent_pref_velocity(i, (float(prefs[i, 0]), float(prefs[i, 1])))
        sim.do_step()
        pref_velocities.append(prefs)
        p, v = state()
        positions.append(p)
        velocities.append(v)
    return {
        "positions": np.stack(positions),
        "velocities": np.stack(velocities),
        "pref_velocities": np.stack(pref_velocities),
        "goals": goals,
        "init_positions_float64": starts,
        "time": dt * np.arange(N_STEPS + 1),
        "params": np.array(PARAMS, dtype=np.float64),
        "param_names": np.array(PARAM_NAMES),
    }


def main(argv: list[str]) -> int:
    out = Path(argv[1]) if len(argv) > 1 else Path(__file__).with_name("rvo2_circle20.npz")
    np.savez_compressed(out, **run())
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
