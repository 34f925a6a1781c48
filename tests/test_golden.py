"""Recorded episodes (tests/data/golden_episodes.npz) replay bit for bit: refactors of the engine keep episodes."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"
_spec = importlib.util.spec_from_file_location("make_golden_episodes", DATA / "make_golden_episodes.py")
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    with np.load(DATA / "golden_episodes.npz") as data:
        return dict(data)


def test_every_case_is_recorded(recorded: dict[str, np.ndarray]) -> None:
    assert {key.split("/")[0] for key in recorded} == set(golden.CASES)


#: how far [m] a replayed position may be from the recorded one where this CPU's floating-point kernels (numpy's
#: runtime-dispatched SIMD functions, numba's build for this CPU) round otherwise than the recording machine's
POSITION_TOLERANCE = 1e-6


@pytest.mark.parametrize("name", list(golden.CASES))
def test_case_replays_bit_for_bit(name: str, recorded: dict[str, np.ndarray]) -> None:
    """Bit for bit where this machine computes what the recording machine computed (the positions all equal):
    then every observation, reward, flag and info too (their digests). Elsewhere the positions agree within
    :data:`POSITION_TOLERANCE` at every step: a refactor that changes the dynamics moves them by far more."""
    replay = golden.run_case(name)
    positions, digests = recorded[f"{name}/positions"], recorded[f"{name}/digests"]
    assert replay["positions"].shape == positions.shape
    moved = np.flatnonzero((replay["positions"] != positions).any(axis=(1, 2, 3)))
    if moved.size:
        error = np.abs(replay["positions"] - positions).max(axis=(1, 2, 3))
        far = np.flatnonzero(error > POSITION_TOLERANCE)
        assert far.size == 0, (f"{name}: positions differ first at step {moved[0]}, by more than "
                               f"{POSITION_TOLERANCE} m first at step {far[0]} ({error[far[0]]:.3g} m)")
        pytest.skip(f"{name}: this CPU rounds otherwise than the recording's (positions within "
                    f"{error.max():.2g} m); the digests of the observations are compared only bit for bit")
    differ = np.flatnonzero((replay["digests"] != digests).any(axis=1))
    assert differ.size == 0, f"{name}: observations, rewards, flags or infos differ first at step {differ[0]}"


def test_cases_reach_every_ending(recorded: dict[str, np.ndarray]) -> None:
    """The recorded episodes exercise goals, collisions and time limits, so the replay checks those paths."""
    import multicrowdnav

    seen: set[str] = set()
    for name, (env_id, overrides, n_steps, seed) in golden.CASES.items():
        if name.startswith("batched"):
            continue
        env = multicrowdnav.MultiCrowdNavEnv(env_id, **overrides)
        rng = np.random.default_rng(seed + 1000)
        obs, _ = env.reset(seed=seed)
        for _ in range(n_steps):
            if not env.agents:
                obs, _ = env.reset()
                continue
            ego = np.stack([obs[a]["ego"] for a in env.agents])
            velocity = golden._actions(rng, ego)
            obs, _, _, _, infos = env.step({a: velocity[r] for r, a in enumerate(env.agents)})
            seen.update(info.get("final_status", info["status"]) for info in infos.values())
    assert {"reached_goal", "collided", "timed_out"} <= seen


#: compared bit for bit (or against a committed fixture): rerun under other CPU kernels by .ci/run
pytestmark = pytest.mark.exact
