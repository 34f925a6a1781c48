"""Simple robot controllers that act from a robot's observation only (no privileged state)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .config import RobotConfig
from .kinematics import unicycle_command
from .observation import ObservationLayout
from .world import goal_velocity


def robot_action(velocity: np.ndarray, observation: Mapping[str, np.ndarray], robot: RobotConfig | None) -> np.ndarray:
    """The action that drives a robot at a desired (holonomic) velocity, in the robot's action convention.

    Holonomic robots (and ``robot=None``) take the velocity itself. Unicycle robots get
    :func:`~multicrowdnav.kinematics.unicycle_command` from the heading in the observation's ``ego``: turn
    towards the desired direction by at most ``robot.max_rotation``, and drive forwards at the desired speed
    scaled down by the heading error left after the turn (none beyond 45 degrees: turn on the spot).

    :param velocity: (2,) desired velocity [m/s]
    :param observation: that robot's observation (its ``ego`` holds the heading)
    :param robot: the env's robot config (``config.robot``), or None for a holonomic velocity
    :return: (2,) float32 action: ``(vx, vy)`` [m/s], or ``(speed [m/s], rotation [rad])``
    """
    if robot is None or robot.kinematics == "holonomic":
        return np.asarray(velocity, dtype=np.float32)
    heading = np.asarray(observation["ego"], dtype=np.float64)[ObservationLayout.EGO_HEADING]
    command = unicycle_command(np.asarray(velocity, dtype=np.float64)[None], np.array([heading]), robot.max_rotation)
    return command[0].astype(np.float32)


def goal_seeking_action(
    observation: Mapping[str, np.ndarray], time_step: float, robot: RobotConfig | None = None
) -> np.ndarray:
    """Straight to the goal at v_pref, slowing down so as not to overshoot it within one step.

    :param observation: one robot's observation (see :mod:`multicrowdnav.observation`)
    :param time_step: the env's step dt [s] (``config.time_step``)
    :param robot: the env's robot config, to drive unicycle robots (:func:`robot_action`); None: a velocity
    :return: (2,) float32 action: velocity [m/s], or a unicycle ``(speed, rotation)`` command
    """
    ego = np.asarray(observation["ego"])[None]
    layout = ObservationLayout
    velocity = goal_velocity(ego[:, layout.EGO_GOAL], ego[:, layout.EGO_V_PREF], time_step)[0]
    return robot_action(velocity, observation, robot)
