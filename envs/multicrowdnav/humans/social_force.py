"""Social force model (Helbing and Molnar, 1995) in the CrowdNav++ form.

``dv_i = KI (v_pref e_goal - v_i) + sum_j A exp((r_i + r_j - d_ij) / B) n_ji``, then ``v_i += dv_i dt`` and
the speed is clipped to ``v_pref``. ``n_ji`` is the unit vector from neighbour ``j`` to ``i``.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _social_force(
    position: np.ndarray,
    velocity: np.ndarray,
    pref_velocity: np.ndarray,
    radius: np.ndarray,
    max_speed: np.ndarray,
    candidate: np.ndarray,
    update: np.ndarray,
    a: float,
    b: float,
    ki: float,
    time_step: float,
    out: np.ndarray,
) -> None:
    n = position.shape[0]
    for i in range(n):
        if not update[i]:
            out[i, 0] = velocity[i, 0]
            out[i, 1] = velocity[i, 1]
            continue
        fx = ki * (pref_velocity[i, 0] - velocity[i, 0])
        fy = ki * (pref_velocity[i, 1] - velocity[i, 1])
        for j in range(n):
            if j == i or not candidate[i, j]:
                continue
            dx = position[i, 0] - position[j, 0]
            dy = position[i, 1] - position[j, 1]
            dist = math.sqrt(dx * dx + dy * dy)
            if dist == 0.0:
                # coincident centres have no repulsion direction; skip rather than produce NaN
                continue
            # the exponent is capped so that deep overlaps with a small B stay finite
            magnitude = a * math.exp(min((radius[i] + radius[j] - dist) / b, 50.0))
            fx += magnitude * dx / dist
            fy += magnitude * dy / dist
        vx = velocity[i, 0] + fx * time_step
        vy = velocity[i, 1] + fy * time_step
        speed = math.hypot(vx, vy)
        if speed > max_speed[i]:
            vx *= max_speed[i] / speed
            vy *= max_speed[i] / speed
        out[i, 0] = vx
        out[i, 1] = vy


def social_force_velocities(
    position: np.ndarray,
    velocity: np.ndarray,
    pref_velocity: np.ndarray,
    radius: np.ndarray,
    max_speed: np.ndarray,
    candidate: np.ndarray,
    update: np.ndarray,
    *,
    a: float,
    b: float,
    ki: float,
    time_step: float,
) -> np.ndarray:
    """New velocities under the social force model.

    :param position: (n, 2) positions [m]
    :param velocity: (n, 2) current velocities [m/s]
    :param pref_velocity: (n, 2) preferred velocities ``v_pref e_goal`` [m/s]
    :param radius: (n,) radii [m]
    :param max_speed: (n,) speed limits [m/s]
    :param candidate: (n, n) bool, ``[i, j]`` True when ``j`` repels ``i``
    :param update: (n,) bool, rows to compute; other rows are copies of ``velocity``
    :param a: repulsion strength A [m/s^2]
    :param b: repulsion range B [m]
    :param ki: goal attraction gain KI [1/s]
    :param time_step: integration step dt [s]
    :return: (n, 2) new velocities [m/s]
    """
    out = np.empty_like(velocity)
    _social_force(
        position, velocity, pref_velocity, radius, max_speed, candidate, update,
        float(a), float(b), float(ki), float(time_step), out,
    )
    return out
