"""Social force model (Helbing and Molnar, 1995) in the CrowdNav++ form, with an obstacle (wall) term.

``dv_i = KI (v_pref e_goal - v_i) + sum_j A exp((r_i + r_j - d_ij) / B) n_ji + sum_w A_w exp((r_i - d_iw) / B_w)
n_wi``, then ``v_i += dv_i dt`` and the speed is clipped to ``v_pref``. ``n_ji`` is the unit vector from
neighbour ``j`` to ``i``; for each static obstacle ``w`` (a polygon or a circle), ``d_iw`` is the distance from
the centre of ``i`` to the obstacle's nearest point and ``n_wi`` the unit vector from that point to ``i``
(negative distance and reversed direction if the centre is inside, so the term always pushes outwards).
Without obstacles the wall sum is empty and the result is the CrowdNav++ model, bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from ..obstacles import ObstacleArrays, ObstacleMap, check_obstacle_map, closest_on_segment, inside_polygon
from .agents import AgentArrays

#: exponents are capped here so that deep overlaps with a small B stay finite
_MAX_EXPONENT = 50.0


class SocialForceParams(NamedTuple):
    """The model's constants, as the social force kernel takes them (see :func:`social_force_velocities`).

    :param a: repulsion strength A [m/s^2]
    :param b: repulsion range B [m]
    :param ki: goal attraction gain KI [1/s]
    :param time_step: integration step dt [s]
    :param wall_a: obstacle repulsion strength A_w [m/s^2]
    :param wall_b: obstacle repulsion range B_w [m]
    """

    a: float
    b: float
    ki: float
    time_step: float
    wall_a: float
    wall_b: float


@numba.njit(cache=True)
def _wall_force(px: float, py: float, radius: float, a: float, b: float, walls: ObstacleArrays) -> tuple[float, float]:
    """Sum over obstacles ``walls`` of ``a exp((radius - d) / b) n`` at ``p`` (see the module docstring) [m/s^2]."""
    vertex, next_vertex, polygon_start, circle_center, circle_radius = walls
    fx = 0.0
    fy = 0.0
    for poly in range(polygon_start.shape[0] - 1):
        best_sq = math.inf
        qx = 0.0
        qy = 0.0
        nearest = -1
        for e in range(polygon_start[poly], polygon_start[poly + 1]):
            n = next_vertex[e]
            cx, cy = closest_on_segment(px, py, vertex[e, 0], vertex[e, 1], vertex[n, 0], vertex[n, 1])
            d_sq = (px - cx) ** 2 + (py - cy) ** 2
            if d_sq < best_sq:
                best_sq = d_sq
                qx = cx
                qy = cy
                nearest = e
        dist = math.sqrt(best_sq)
        if dist > 0.0:
            nx = (px - qx) / dist
            ny = (py - qy) / dist
            if inside_polygon(px, py, vertex, polygon_start[poly], polygon_start[poly + 1]):
                dist = -dist
                nx = -nx
                ny = -ny
        else:
            # on the boundary: the outer normal of the nearest edge (the interior is on the left)
            n = next_vertex[nearest]
            ex = vertex[n, 0] - vertex[nearest, 0]
            ey = vertex[n, 1] - vertex[nearest, 1]
            length = math.sqrt(ex * ex + ey * ey)
            nx = ey / length
            ny = -ex / length
        magnitude = a * math.exp(min((radius - dist) / b, _MAX_EXPONENT))
        fx += magnitude * nx
        fy += magnitude * ny
    for c in range(circle_radius.shape[0]):
        dx = px - circle_center[c, 0]
        dy = py - circle_center[c, 1]
        centre_dist = math.sqrt(dx * dx + dy * dy)
        if centre_dist == 0.0:
            continue  # at the very centre every direction is as good: no push
        magnitude = a * math.exp(min((radius - (centre_dist - circle_radius[c])) / b, _MAX_EXPONENT))
        fx += magnitude * dx / centre_dist
        fy += magnitude * dy / centre_dist
    return fx, fy


@numba.njit(cache=True)
def social_force_kernel(agents: AgentArrays, params: SocialForceParams, walls: ObstacleArrays, out: np.ndarray) -> None:
    """Core of :func:`social_force_velocities` (same parameters and result), into ``out``.

    :param agents: the agents' arrays, (n, ...), in :class:`~.agents.AgentArrays`' order
    :param params: the model's constants, in :class:`SocialForceParams`' order
    :param walls: the obstacles' arrays, ``ObstacleMap.kernel_arrays()``
    :param out: (n, 2) new velocities [m/s]; rows not in ``update`` are copies of ``velocity``
    """
    # plain tuples from Python (see the agents module), named here
    position, velocity, pref_velocity, radius, max_speed, candidate, update = agents
    params = SocialForceParams(*params)
    walls = ObstacleArrays(*walls)
    a, b, ki, time_step = params.a, params.b, params.ki, params.time_step
    n = position.shape[0]
    # no wall term at all without obstacles: adding a zero push could flip the sign of a zero velocity
    has_walls = walls.polygon_start.shape[0] > 1 or walls.circle_radius.shape[0] > 0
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
            magnitude = a * math.exp(min((radius[i] + radius[j] - dist) / b, _MAX_EXPONENT))
            fx += magnitude * dx / dist
            fy += magnitude * dy / dist
        if has_walls:
            wx, wy = _wall_force(position[i, 0], position[i, 1], radius[i], params.wall_a, params.wall_b, walls)
            fx += wx
            fy += wy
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
    obstacles: ObstacleMap | None = None,
    wall_a: float = 10.0,
    wall_b: float = 0.2,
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
    :param obstacles: static obstacles that repel every updated agent, or None
    :param wall_a: obstacle repulsion strength A_w [m/s^2], >= 0
    :param wall_b: obstacle repulsion range B_w [m], > 0
    :return: (n, 2) new velocities [m/s]
    """
    obstacles = check_obstacle_map(obstacles)
    if not 0.0 <= wall_a < math.inf:
        raise ValueError(f"wall_a={wall_a!r} is not allowed; expected a finite number >= 0")
    if not 0.0 < wall_b < math.inf:
        raise ValueError(f"wall_b={wall_b!r} is not allowed; expected a finite number > 0")
    out = np.empty_like(velocity)
    social_force_kernel(
        (position, velocity, pref_velocity, radius, max_speed, candidate, update),
        (float(a), float(b), float(ki), float(time_step), float(wall_a), float(wall_b)),
        obstacles.kernel_arrays(),
        out,
    )
    return out


# the old private names, kept for code that still imports them
_social_force = social_force_kernel
