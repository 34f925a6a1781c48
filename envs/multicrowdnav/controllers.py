"""Simple robot controllers that act from a robot's observation only (no privileged state)."""

from __future__ import annotations

import numpy as np

from .observation import ObservationLayout
from .world import goal_velocity


def goal_seeking_action(observation: dict[str, np.ndarray], time_step: float) -> np.ndarray:
    """Straight to the goal at v_pref, slowing down so as not to overshoot it within one step.

    :param observation: one robot's observation (see :mod:`multicrowdnav.observation`)
    :param time_step: the env's step dt [s] (``config.time_step``)
    :return: (2,) float32 velocity [m/s]
    """
    ego = observation["ego"][None]
    layout = ObservationLayout
    return goal_velocity(ego[:, layout.EGO_GOAL], ego[:, layout.EGO_V_PREF], time_step)[0].astype(np.float32)
