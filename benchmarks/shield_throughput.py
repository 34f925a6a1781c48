"""The ORCA shield and the ORCA robot: row by row against one compiled call per batch, side by side in one process.

The batched evaluation asks a controller for the actions of every live robot of ``B`` episodes at once
(``act_batch``). The shield (:class:`~sb3_multisoc.evaluation.shield.ShieldedController`) and the ORCA robot
(:class:`~sb3_multisoc.baselines.classical.ORCARobotController`) plan them in one numba call
(``ORCARobotController.plan_velocities``); before, they planned one robot after the other in Python
(``shield()``, ``act()``), which this script still calls for the comparison.

Per scene it records the observations of the ORCA robot's episodes, groups them in batches of ``--batch-rows``
robots (the rows are independent: any grouping gives the same actions), and times, on the same batches and with
the same random inner actions (some beyond ``v_pref``): the shield row by row and batched, the ORCA robot row by
row and batched. It checks that both paths give the same actions, bit for bit, and prints robot-steps per second
and the speed-ups (CPU time of this process).

    python benchmarks/shield_throughput.py [--scenes doorway r5h20 r20h0] [--episodes 10] [--batch-rows 192]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from multicrowdnav import MultiCrowdNavEnv
from sb3_multisoc.baselines.classical import ORCARobotController
from sb3_multisoc.evaluation import start_episode
from sb3_multisoc.evaluation.shield import ShieldedController

#: name -> (env id, config overrides)
SCENES: dict[str, tuple[str, dict[str, Any]]] = {
    "doorway": ("R3H10", {"scenario": "doorway", "robot": {"waypoints": True}}),
    "random": ("R3H10", {"scenario": "random_obstacles", "robot": {"waypoints": True}}),
    "r5h20": ("R5H20", {}),
    "r20h0": ("R20H0", {}),
}


class _GivenActions:
    """The shield's inner controller: the batch's actions are set before each call."""

    actions: np.ndarray

    def reset(self, agents: Any) -> None:
        pass

    def act(self, observations: Any) -> dict[str, np.ndarray]:
        return {}

    def act_batch(self, observations: Any, rows: Any, episode_starts: Any) -> np.ndarray:
        return self.actions


def record(env_id: str, overrides: dict[str, Any], n_episodes: int, batch_rows: int) -> tuple[Any, list]:
    """The config of the scene and its robots' observations over ``n_episodes`` ORCA episodes, in batches."""
    env = MultiCrowdNavEnv(env_id, **{**overrides, "mode": "episode"})
    orca = ORCARobotController(responsibility=1.0)
    rows: list[dict[str, np.ndarray]] = []
    for seed in range(n_episodes):
        observations, _ = env.reset(seed=1000 + seed)
        start_episode(orca, env)
        while env.agents:
            rows.extend(observations[a] for a in env.agents)
            observations, *_ = env.step(orca.act({a: observations[a] for a in env.agents}))
    batches = []
    for start in range(0, len(rows), batch_rows):
        chunk = rows[start:start + batch_rows]
        batches.append({key: np.stack([r[key] for r in chunk]) for key in chunk[0]})
    return env.config, batches


def _cpu(fn: Any) -> tuple[float, Any]:
    start = time.process_time()
    out = fn()
    return time.process_time() - start, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", nargs="+", choices=sorted(SCENES), default=["doorway", "r5h20", "r20h0"])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--batch-rows", type=int, default=192)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'scene':8} {'robot-steps':>11} {'shield rows/s':>14} {'batched':>10} {'x':>6} "
          f"{'orca rows/s':>12} {'batched':>10} {'x':>6}")
    for name in args.scenes:
        measure(name, args.episodes, args.batch_rows, rng)


def measure(name: str, n_episodes: int, batch_rows: int, rng: np.random.Generator) -> None:
    """Time both paths of the shield and of the ORCA robot on the recorded batches of one scene; print a row."""
    env_id, overrides = SCENES[name]
    config, batches = record(env_id, overrides, n_episodes, batch_rows)
    inner = _GivenActions()
    shield = ShieldedController(inner)
    orca = ORCARobotController(responsibility=1.0)
    shield.configure(config)
    orca.configure(config)
    actions = [rng.uniform(-1.5, 1.5, size=(len(b["ego"]), 2)).astype(np.float32) for b in batches]
    n_rows = sum(len(a) for a in actions)

    def shield_rows() -> list[np.ndarray]:
        return [np.stack([shield.shield({k: v[i] for k, v in b.items()}, a[i]) for i in range(len(a))])
                for b, a in zip(batches, actions, strict=True)]

    def shield_batched() -> list[np.ndarray]:
        out = []
        for b, a in zip(batches, actions, strict=True):
            inner.actions = a
            out.append(shield.act_batch(b, np.arange(len(a)), np.zeros(len(a), dtype=bool)))
        return out

    def orca_rows() -> list[np.ndarray]:
        return [np.stack([orca.velocity({k: v[i] for k, v in b.items()}) for i in range(len(b["ego"]))])
                for b in batches]

    def orca_batched() -> list[np.ndarray]:
        return [orca.act_batch(b, np.arange(len(b["ego"])), np.zeros(len(b["ego"]), dtype=bool)) for b in batches]

    shield_batched()  # compile
    orca_batched()
    t_shield, by_row = _cpu(shield_rows)
    t_shield_b, batched = _cpu(shield_batched)
    t_orca, orca_by_row = _cpu(orca_rows)
    t_orca_b, orca_b = _cpu(orca_batched)
    for x, y in zip(by_row + orca_by_row, batched + orca_b, strict=True):
        np.testing.assert_array_equal(x, y)
    print(f"{name:8} {n_rows:11d} {n_rows / t_shield:14,.0f} {n_rows / t_shield_b:10,.0f} "
          f"{t_shield / t_shield_b:6.1f} {n_rows / t_orca:12,.0f} {n_rows / t_orca_b:10,.0f} "
          f"{t_orca / t_orca_b:6.1f}")

if __name__ == "__main__":
    main()
