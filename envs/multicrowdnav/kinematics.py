"""Unicycle robots (``robot.kinematics="unicycle"``): CrowdNav++'s ``ActionRot(v, r)`` convention.

A unicycle robot's action is ``(speed, rotation)``:

* ``speed`` [m/s]: signed speed along the heading, clipped to ``[-v_pref, v_pref]`` (negative drives backwards,
  as CrowdNav++ allows);
* ``rotation`` [rad]: change of the heading over the step, clipped to ``[-max_rotation, max_rotation]``
  (``robot.max_rotation``, per step).

The heading ``theta`` is state. One step of ``dt`` turns it to ``theta' = theta + rotation`` (wrapped to
(-pi, pi]), also at zero speed, and moves the robot along the arc of constant speed and turn rate between
the two headings, CrowdNav++'s differential-drive update ``p' = p + R (sin theta' - sin theta, cos theta -
cos theta')`` with ``R = speed dt / rotation``. Written as the chord, ``p' = p + speed dt sinc(rotation / 2)
(cos m, sin m)`` with ``m = theta + rotation / 2``, it is exact and well defined for every rotation (a
straight line when it is 0; CrowdNav++'s code does not move the robot at all below 1e-4 rad, a bug not
reproduced here). The velocity the world records is that chord over ``dt`` (the mean velocity of the step),
so ``p' = p + v dt`` as for every other entity.

CrowdNav++'s policy outputs a speed *change* that its environment accumulates into the speed of ``ActionRot``;
here the action is that speed itself. Controllers that plan holonomic velocities drive unicycle robots
through :func:`unicycle_command`.
"""

from __future__ import annotations

import numpy as np

#: default heading error [rad] from which :func:`unicycle_command` turns on the spot instead of driving
DRIVE_ANGLE = np.pi / 4


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to (-pi, pi] [rad], the range of the observation's heading.

    :param angle: angles [rad], any shape
    :return: float64 array of the same shape
    """
    angle = np.asarray(angle, dtype=np.float64)
    wrapped = np.pi - np.mod(np.pi - angle, 2.0 * np.pi)
    # np.mod of a tiny negative number rounds to 2 pi: that is -pi here, which is pi
    wrapped = np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)
    # angles already in range stay exactly as they are (no rounding from the round trip)
    return np.where((angle > -np.pi) & (angle <= np.pi), angle, wrapped)


def clip_unicycle(command: np.ndarray, v_pref: np.ndarray, max_rotation: float) -> None:
    """Clip, in place, unicycle commands to their bounds.

    :param command: (m, 2) finite ``(speed [m/s], rotation [rad])`` rows
    :param v_pref: (m,) speed limits [m/s]
    :param max_rotation: largest heading change per step [rad]
    """
    np.clip(command[:, 0], -v_pref, v_pref, out=command[:, 0])
    np.clip(command[:, 1], -max_rotation, max_rotation, out=command[:, 1])


def unicycle_motion(heading: np.ndarray, command: np.ndarray, time_step: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of unicycle commands (already within their bounds): the step's mean velocity and new heading.

    :param heading: (m,) headings before the step [rad]
    :param command: (m, 2) ``(speed [m/s], rotation [rad])``
    :param time_step: step dt [s]
    :return: ``(velocity, new_heading)``: (m, 2) chord over dt [m/s], so that ``p' = p + velocity dt`` ends the
        arc, and (m,) headings after the step [rad] in (-pi, pi]
    """
    speed, rotation = command[:, 0], command[:, 1]
    mid = heading + 0.5 * rotation
    # chord / arc length = sin(r / 2) / (r / 2), which np.sinc(r / (2 pi)) computes without a 0/0 at r = 0
    along = speed * np.sinc(rotation / (2.0 * np.pi))
    velocity = np.stack((along * np.cos(mid), along * np.sin(mid)), axis=-1)
    return velocity, wrap_angle(heading + rotation)


def unicycle_command(
    velocity: np.ndarray, heading: np.ndarray, max_rotation: float | np.ndarray, drive_angle: float = DRIVE_ANGLE
) -> np.ndarray:
    """The unicycle command that follows a desired holonomic velocity: turn towards it, drive when facing it.

    The rotation turns the heading towards the desired direction as far as ``max_rotation`` allows. The speed
    is the desired speed scaled by how well the new heading faces the desired direction: with ``e`` the heading
    error left after the turn, ``speed = |v| clip((cos e - cos a) / (1 - cos a), 0, 1)`` for
    ``a = drive_angle``: full speed when facing it, slower as ``e`` grows, and a turn on the spot from ``e >= a``
    on (never backwards). The speed never exceeds the desired velocity's component along the new heading, so a
    robot that is close to its goal does not circle it: plain projection (``a = pi / 2``) drives it to the
    point of its heading line nearest to the goal, where the goal is abeam and the robot orbits it. A zero
    desired velocity gives ``(0, 0)``.

    :param velocity: (m, 2) desired velocities [m/s] (within the speed limit, as the controllers plan them)
    :param heading: (m,) current headings [rad]
    :param max_rotation: largest heading change per step [rad] (``robot.max_rotation``), scalar or (m,)
    :param drive_angle: heading error at and beyond which the robot only turns [rad], in (0, pi / 2]
    :return: (m, 2) float64 ``(speed [m/s], rotation [rad])``
    """
    if not 0.0 < drive_angle <= 0.5 * np.pi:
        raise ValueError(f"drive_angle={drive_angle!r} is out of range; allowed: (0, pi / 2]")
    velocity = np.asarray(velocity, dtype=np.float64)
    heading = np.asarray(heading, dtype=np.float64)
    vx, vy = velocity[:, 0], velocity[:, 1]
    speed_sq = vx * vx + vy * vy
    error = wrap_angle(np.arctan2(vy, vx) - heading)
    rotation = np.where(speed_sq > 1e-24, np.clip(error, -max_rotation, max_rotation), 0.0)
    cos_limit = np.cos(drive_angle)
    facing = np.clip((np.cos(error - rotation) - cos_limit) / (1.0 - cos_limit), 0.0, 1.0)
    return np.stack((np.sqrt(speed_sq) * facing, rotation), axis=-1)
