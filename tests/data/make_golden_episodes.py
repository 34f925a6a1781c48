"""Regenerate ``golden_episodes.npz``: recorded episodes that keep refactors of the simulator bit-exact.

Each case runs one configuration of MultiCrowdNav for a fixed number of steps from a fixed seed, with seeded
actions that head for the goal with noise (so robots reach goals, collide and time out). A case records, per
step, the positions of every entity and a SHA-256 digest of everything the API returned: observations,
rewards, terminations, truncations and infos (terminal observations included). The PettingZoo env
(``MultiCrowdNavEnv``) runs in both modes; the batched engine (``BatchedMultiCrowdNav``) runs several copies
in respawn mode.

``tests/test_golden.py`` replays every case and compares, so a change of the engine that moves one bit of an
episode fails. Remake the file (``python tests/data/make_golden_episodes.py``) only for a change that is meant to
change episodes, and say so in the commit.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path
from typing import Any

import numpy as np

#: name -> (env id, config overrides, steps, seed); the batched cases run 3 copies
CASES: dict[str, tuple[str, dict[str, Any], int, int]] = {
    "episode_orca": ("R3H6", {}, 120, 11),
    "episode_sf_stop": ("R2H5", {"human": {"policy": "sf"}, "finished_robot_motion": "stop"}, 120, 12),
    "episode_mixed_constant": ("R3H5", {"human": {"policy": "orca+sf"},
                                        "finished_robot_motion": "constant_velocity"}, 120, 13),
    "episode_fov_see_robots": ("R2H6", {"human": {"policy": "orca+fov", "see_robots": True}}, 120, 14),
    "episode_robots_only": ("R4H0", {}, 120, 15),
    "episode_short_limit": ("R2H4", {"max_steps": 30, "max_observed": 3}, 90, 16),
    "respawn_orca": ("R3H6", {"mode": "respawn"}, 200, 21),
    "respawn_mixed_goal_reward": ("R2H5", {"mode": "respawn", "human": {"policy": "orca+sf"},
                                           "reward": {"goal_reward": 10.0}}, 200, 22),
    "respawn_robots_only": ("R3H0", {"mode": "respawn", "max_steps": 50}, 160, 23),
    "batched_orca": ("R2H5", {"mode": "respawn", "max_steps": 40}, 150, 31),
    "batched_sf": ("R3H4", {"mode": "respawn", "human": {"policy": "sf"}, "max_steps": 60}, 150, 32),
    "batched_mixed": ("R1H6", {"mode": "respawn", "human": {"policy": "orca+sf"}, "max_steps": 45}, 150, 33),
}
N_BATCHED_COPIES = 3


class Digest:
    """A SHA-256 over arrays, numbers, strings, dicts and lists, in order (dicts by sorted key)."""

    def __init__(self) -> None:
        self._hash = hashlib.sha256()

    def add(self, value: Any) -> None:
        h = self._hash
        if isinstance(value, dict):
            h.update(b"{")
            for key in sorted(value):
                h.update(str(key).encode())
                self.add(value[key])
            h.update(b"}")
        elif isinstance(value, list | tuple):
            h.update(b"[")
            for item in value:
                self.add(item)
            h.update(b"]")
        elif isinstance(value, np.ndarray):
            h.update(f"{value.dtype}{value.shape}".encode())
            h.update(np.ascontiguousarray(value).tobytes())
        else:
            h.update(repr(value).encode())

    def digest(self) -> bytes:
        return self._hash.digest()


def _actions(rng: np.random.Generator, ego: np.ndarray) -> np.ndarray:
    """(m, 2) velocities towards each robot's goal with noise, unclipped [m/s]."""
    from multicrowdnav import ObservationLayout

    to_goal = ego[:, ObservationLayout.EGO_GOAL].astype(np.float64)
    norm = np.maximum(np.linalg.norm(to_goal, axis=1, keepdims=True), 1e-9)
    return to_goal / norm * rng.uniform(0.3, 1.4, size=(len(ego), 1)) + rng.normal(0.0, 0.5, size=(len(ego), 2))


def run_case(name: str) -> dict[str, np.ndarray]:
    """``positions`` (n_steps + 1, n_copies, n, 2) [m] and ``digests`` (n_steps + 1, 32) uint8 of one case."""
    import multicrowdnav
    from multicrowdnav.batched import BatchedMultiCrowdNav

    env_id, overrides, n_steps, seed = CASES[name]
    rng = np.random.default_rng(seed + 1000)
    positions, digests = [], []
    if name.startswith("batched"):
        engine = BatchedMultiCrowdNav(multicrowdnav.make_config(env_id, **overrides), N_BATCHED_COPIES)
        worlds = engine.batch.worlds
        obs, infos = engine.reset(seeds=[seed + c for c in range(N_BATCHED_COPIES)])
        returned: Any = (obs, infos)
        for _ in range(n_steps + 1):
            positions.append(np.stack([w.position.copy() for w in worlds]))
            digest = Digest()
            digest.add(returned)
            digests.append(np.frombuffer(digest.digest(), dtype=np.uint8))
            if len(positions) > n_steps:
                break
            returned = engine.step(_actions(rng, obs["ego"]))
            obs = returned[0]
    else:
        env = multicrowdnav.MultiCrowdNavEnv(env_id, **overrides)
        obs, infos = env.reset(seed=seed)
        returned = (obs, infos)
        for _ in range(n_steps + 1):
            positions.append(env.world.position.copy()[None])
            digest = Digest()
            digest.add(returned)
            digests.append(np.frombuffer(digest.digest(), dtype=np.uint8))
            if len(positions) > n_steps:
                break
            if not env.agents:
                obs, infos = env.reset()
                returned = (obs, infos)
                continue
            ego = np.stack([obs[a]["ego"] for a in env.agents])
            velocity = _actions(rng, ego)
            returned = env.step({a: velocity[r] for r, a in enumerate(env.agents)})
            obs = returned[0]
    return {"positions": np.stack(positions), "digests": np.stack(digests)}


def main(out: Path) -> None:
    arrays = {}
    for name in CASES:
        for key, value in run_case(name).items():
            arrays[f"{name}/{key}"] = value
    tmp = out.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB, {len(CASES)} cases)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("golden_episodes.npz"))
