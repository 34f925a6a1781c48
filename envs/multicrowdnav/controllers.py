"""Simple robot controllers that act from a robot's observation only (no privileged state)."""

from __future__ import annotations

import numpy as np


def goal_seeking_action(observation: dict[str, np.ndarray]) -> np.ndarray:
    """Straight to the goal at v_pref, slowing down so as not to overshoot it in one 0.25 s step.

    :param observation: one robot's observation (see :mod:`multicrowdnav.observation`)
    :return: (2,) float32 velocity [m/s]
    """
    ego = observation["ego"]
    to_goal = ego[4:6].astype(np.float64)
    dist = float(np.hypot(*to_goal))
    if dist == 0.0:
        return np.zeros(2, dtype=np.float32)
    speed = min(float(ego[8]), dist / 0.25)
    return (to_goal * (speed / dist)).astype(np.float32)
