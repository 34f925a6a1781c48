"""ORCA (optimal reciprocal collision avoidance) for a batch of disc agents, as a numba kernel.

This is an independent implementation of the agent-agent part of ORCA as described by van den Berg,
Guy, Lin and Manocha, "Reciprocal n-body collision avoidance" (ISRR 2009 / STAR 2011). It is written to
reproduce, step for step, what the reference library RVO2 2.0.x computes for agents without obstacles:

1. **Neighbours.** Agent ``i`` keeps up to ``max_neighbors`` agents ``k`` (``candidate[i, k]`` True,
   ``k != i``) whose centre distance squared is strictly below ``neighbor_dist**2``, sorted by distance,
   nearest first. Once the list is full, the search range shrinks to the distance of the farthest kept
   neighbour, so a later agent must be strictly nearer to enter. Agents are scanned in index order; of
   two agents at exactly the same distance the one with the lower index comes first.
2. **ORCA half-planes.** For every neighbour, the velocity obstacle truncated at ``time_horizon`` gives
   the smallest change ``u`` of the relative velocity that leaves it; if the discs already overlap, the
   obstacle truncated at ``time_step`` is used instead (resolve the overlap within one step). Each agent
   takes half of the responsibility: the permitted half-plane passes through ``v_i + u / 2`` and is
   bounded by a line whose direction keeps the permitted side on its left.
3. **Linear program.** The new velocity is the point of the max-speed disc inside all half-planes that is
   nearest to the preferred velocity (incremental 2-D LP, lines added in neighbour order). If the
   half-planes have no common point in the disc, a 3-D LP finds the velocity of the disc that minimises
   the largest violation of the half-planes.

All arithmetic is float64 (RVO2 uses float32). Neighbour lists and ORCA lines agree with RVO2 to float32
precision and velocities to about 1e-5 m/s. The exception is the fallback LP: it intersects nearly
parallel lines far from the origin, where float32 loses most digits, so in dense random scenes about one
in two hundred agents that need it gets a different velocity from RVO2 (then this kernel's velocity
respects the speed limit and is at least as good by the fallback's own criterion, while RVO2's may even
exceed the speed limit).

**Coincident agents.** If the relative velocity ``w`` that defines an overlapping pair's line is exactly
zero (typically two agents at the same position with the same velocity) the line has no direction. RVO2
then produces a NaN line that its comparisons happen to ignore; this kernel skips such a neighbour
explicitly, which gives the same velocity and never produces NaN.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["orca_velocities"]

#: Threshold below which two line directions count as parallel (RVO2's ``RVO_EPSILON``).
_EPSILON = 1e-5


@numba.njit(cache=True, inline="always", error_model="numpy")
def _det(ax: float, ay: float, bx: float, by: float) -> float:
    """Determinant (2-D cross product) of the column vectors ``a`` and ``b``."""
    return ax * by - ay * bx


@numba.njit(cache=True, error_model="numpy")
def _linear_program1(
    lines: np.ndarray,
    line_no: int,
    radius: float,
    opt_x: float,
    opt_y: float,
    direction_opt: bool,
) -> tuple[bool, float, float]:
    """Optimise on the boundary of line ``line_no`` subject to the disc and lines ``0 .. line_no - 1``.

    :param lines: (m, 4) lines as ``(point_x, point_y, direction_x, direction_y)``; the permitted side is
        to the left of the unit direction [m/s]
    :param line_no: index of the line whose boundary is searched
    :param radius: radius of the speed disc centred on the origin [m/s]
    :param opt_x: x of the optimisation target (a velocity, or a direction if ``direction_opt``) [m/s]
    :param opt_y: y of the optimisation target [m/s]
    :param direction_opt: if True, go as far as possible along ``opt``; otherwise get as close as
        possible to the point ``opt``
    :return: ``(feasible, x, y)``; ``x, y`` is only meaningful when ``feasible`` is True
    """
    px = lines[line_no, 0]
    py = lines[line_no, 1]
    dx = lines[line_no, 2]
    dy = lines[line_no, 3]
    # Points on the line: p + t d. Intersect with the disc |v| <= radius.
    dot = px * dx + py * dy
    discriminant = dot * dot + radius * radius - (px * px + py * py)
    if discriminant < 0.0:
        return False, 0.0, 0.0
    root = math.sqrt(discriminant)
    t_left = -dot - root
    t_right = -dot + root

    for j in range(line_no):
        qx = lines[j, 0]
        qy = lines[j, 1]
        ex = lines[j, 2]
        ey = lines[j, 3]
        denominator = _det(dx, dy, ex, ey)
        numerator = _det(ex, ey, px - qx, py - qy)
        if abs(denominator) <= _EPSILON:
            # (Nearly) parallel: either line j permits all of this line or none of it.
            if numerator < 0.0:
                return False, 0.0, 0.0
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False, 0.0, 0.0

    if direction_opt:
        t = t_right if opt_x * dx + opt_y * dy > 0.0 else t_left
    else:
        t = dx * (opt_x - px) + dy * (opt_y - py)
        if t < t_left:
            t = t_left
        elif t > t_right:
            t = t_right
    return True, px + t * dx, py + t * dy


@numba.njit(cache=True, error_model="numpy")
def _linear_program2(
    lines: np.ndarray,
    n_lines: int,
    radius: float,
    opt_x: float,
    opt_y: float,
    direction_opt: bool,
) -> tuple[int, float, float]:
    """Incremental 2-D LP: best point of the speed disc inside half-planes ``0 .. n_lines - 1``.

    :param lines: (m, 4) lines ``(point_x, point_y, direction_x, direction_y)`` [m/s], m >= n_lines
    :param n_lines: number of lines in use
    :param radius: radius of the speed disc [m/s]
    :param opt_x: x of the target velocity, or of a unit direction if ``direction_opt`` [m/s]
    :param opt_y: y of the target [m/s]
    :param direction_opt: optimise along a direction instead of towards a point
    :return: ``(fail, x, y)``: ``fail == n_lines`` on success; otherwise the index of the first line
        that could not be satisfied, and ``x, y`` the result before that line
    """
    if direction_opt:
        rx = opt_x * radius
        ry = opt_y * radius
    else:
        norm_sq = opt_x * opt_x + opt_y * opt_y
        if norm_sq > radius * radius:
            scale = radius / math.sqrt(norm_sq)
            rx = opt_x * scale
            ry = opt_y * scale
        else:
            rx = opt_x
            ry = opt_y

    for i in range(n_lines):
        if _det(lines[i, 2], lines[i, 3], lines[i, 0] - rx, lines[i, 1] - ry) > 0.0:
            # The current optimum violates line i: the new optimum lies on its boundary.
            ok, nx, ny = _linear_program1(lines, i, radius, opt_x, opt_y, direction_opt)
            if not ok:
                return i, rx, ry
            rx = nx
            ry = ny
    return n_lines, rx, ry


@numba.njit(cache=True, error_model="numpy")
def _linear_program3(
    lines: np.ndarray,
    n_lines: int,
    begin_line: int,
    radius: float,
    rx: float,
    ry: float,
    projected: np.ndarray,
) -> tuple[float, float]:
    """Fallback when the 2-D LP is infeasible: minimise the largest penetration of the half-planes.

    Lines ``begin_line .. n_lines - 1`` are processed in order; whenever the current result violates a
    line by more than the current worst distance, the LP is re-solved in the space of the earlier lines
    projected onto it (a 3-D LP reduced to 2-D), optimising perpendicular to the violated line.

    :param lines: (m, 4) lines ``(point_x, point_y, direction_x, direction_y)`` [m/s]
    :param n_lines: number of lines in use
    :param begin_line: index of the line at which the 2-D LP failed
    :param radius: radius of the speed disc [m/s]
    :param rx: x of the result of the failed 2-D LP [m/s]
    :param ry: y of that result [m/s]
    :param projected: (m, 4) scratch buffer for the projected lines
    :return: the velocity ``(x, y)`` [m/s]
    """
    distance = 0.0
    for i in range(begin_line, n_lines):
        pix = lines[i, 0]
        piy = lines[i, 1]
        dix = lines[i, 2]
        diy = lines[i, 3]
        if _det(dix, diy, pix - rx, piy - ry) <= distance:
            continue
        # The result violates line i more than any earlier line: project lines 0 .. i-1 onto it.
        n_proj = 0
        for j in range(i):
            pjx = lines[j, 0]
            pjy = lines[j, 1]
            djx = lines[j, 2]
            djy = lines[j, 3]
            determinant = _det(dix, diy, djx, djy)
            if abs(determinant) <= _EPSILON:
                if dix * djx + diy * djy > 0.0:
                    # Same direction: line j adds nothing once line i is enforced with equal slack.
                    continue
                # Opposite directions: the boundary of equal violation is the mid line.
                point_x = 0.5 * (pix + pjx)
                point_y = 0.5 * (piy + pjy)
            else:
                t = _det(djx, djy, pix - pjx, piy - pjy) / determinant
                point_x = pix + t * dix
                point_y = piy + t * diy
            ux = djx - dix
            uy = djy - diy
            norm = math.sqrt(ux * ux + uy * uy)
            projected[n_proj, 0] = point_x
            projected[n_proj, 1] = point_y
            projected[n_proj, 2] = ux / norm
            projected[n_proj, 3] = uy / norm
            n_proj += 1

        fail, nx, ny = _linear_program2(projected, n_proj, radius, -diy, dix, True)
        if fail == n_proj:
            # Otherwise keep the previous result; in exact arithmetic this cannot fail.
            rx = nx
            ry = ny
        distance = _det(dix, diy, pix - rx, piy - ry)
    return rx, ry


@numba.njit(cache=True, error_model="numpy")
def _select_neighbors(
    i: int,
    position: np.ndarray,
    candidate: np.ndarray,
    range_sq: float,
    nb_index: np.ndarray,
    nb_dist_sq: np.ndarray,
) -> int:
    """Fill ``nb_index``/``nb_dist_sq`` with the nearest candidate neighbours of agent ``i``.

    Agents are scanned in index order and inserted into a list sorted by squared distance (ascending;
    equal distances keep scan order). Once the list holds ``len(nb_index)`` agents, the range shrinks to
    the farthest kept one, so only strictly nearer agents enter afterwards, displacing the farthest.

    :param i: index of the agent
    :param position: (n, 2) positions [m]
    :param candidate: (n, n) bool candidate matrix; row ``i`` is used, the diagonal is ignored
    :param range_sq: squared neighbour distance [m^2]; an agent enters only if strictly nearer
    :param nb_index: (m,) int64 output, neighbour indices nearest first; ``m`` is the maximum count
    :param nb_dist_sq: (m,) float64 output, their squared centre distances [m^2]
    :return: number of neighbours found (<= m)
    """
    m = nb_index.shape[0]
    if m == 0:
        return 0
    n = position.shape[0]
    xi = position[i, 0]
    yi = position[i, 1]
    count = 0
    for k in range(n):
        if k == i or not candidate[i, k]:
            continue
        dx = position[k, 0] - xi
        dy = position[k, 1] - yi
        dist_sq = dx * dx + dy * dy
        if not dist_sq < range_sq:
            continue
        if count < m:
            count += 1
        slot = count - 1
        while slot > 0 and dist_sq < nb_dist_sq[slot - 1]:
            nb_dist_sq[slot] = nb_dist_sq[slot - 1]
            nb_index[slot] = nb_index[slot - 1]
            slot -= 1
        nb_dist_sq[slot] = dist_sq
        nb_index[slot] = k
        if count == m:
            range_sq = nb_dist_sq[m - 1]
    return count


@numba.njit(cache=True, error_model="numpy")
def _build_orca_lines(
    i: int,
    position: np.ndarray,
    velocity: np.ndarray,
    radius: np.ndarray,
    nb_index: np.ndarray,
    count: int,
    inv_time_horizon: float,
    inv_time_step: float,
    lines: np.ndarray,
    responsibility: float,
) -> int:
    """Write the ORCA half-plane of agent ``i`` for each of its neighbours, in neighbour order.

    A line is stored as ``(point_x, point_y, direction_x, direction_y)`` [m/s]: the permitted velocities
    lie to the left of the unit direction through the point ``v_i + u / 2``. A neighbour whose line is
    undefined (overlap with ``w = v_rel - p_rel / time_step`` exactly zero, e.g. coincident agents with
    equal velocities) gets no line.

    :param i: index of the agent
    :param position: (n, 2) positions [m]
    :param velocity: (n, 2) current velocities [m/s]
    :param radius: (n,) radii [m]
    :param nb_index: (m,) neighbour indices; the first ``count`` are used
    :param count: number of neighbours
    :param inv_time_horizon: ``1 / time_horizon`` [1/s]
    :param inv_time_step: ``1 / time_step`` [1/s]
    :param lines: (m, 4) output buffer
    :param responsibility: share of ``u`` agent ``i`` takes (ORCA: 0.5)
    :return: number of lines written (<= count)
    """
    xi = position[i, 0]
    yi = position[i, 1]
    vix = velocity[i, 0]
    viy = velocity[i, 1]
    ri = radius[i]
    n_lines = 0
    for s in range(count):
        k = nb_index[s]
        rel_px = position[k, 0] - xi
        rel_py = position[k, 1] - yi
        rel_vx = vix - velocity[k, 0]
        rel_vy = viy - velocity[k, 1]
        dist_sq = rel_px * rel_px + rel_py * rel_py
        combined = ri + radius[k]
        combined_sq = combined * combined

        if dist_sq > combined_sq:
            # No collision: velocity obstacle truncated at the time horizon. w is the relative velocity
            # seen from the centre of the cut-off circle.
            wx = rel_vx - inv_time_horizon * rel_px
            wy = rel_vy - inv_time_horizon * rel_py
            w_len_sq = wx * wx + wy * wy
            dot1 = wx * rel_px + wy * rel_py
            if dot1 < 0.0 and dot1 * dot1 > combined_sq * w_len_sq:
                # Nearest boundary point is on the cut-off circle.
                w_len = math.sqrt(w_len_sq)
                unit_x = wx / w_len
                unit_y = wy / w_len
                dir_x = unit_y
                dir_y = -unit_x
                scale = combined * inv_time_horizon - w_len
                ux = scale * unit_x
                uy = scale * unit_y
            else:
                # Nearest boundary point is on one of the two legs of the cone.
                leg = math.sqrt(dist_sq - combined_sq)
                if _det(rel_px, rel_py, wx, wy) > 0.0:
                    # Left leg: rel_p rotated by the half-opening angle, counter-clockwise.
                    dir_x = (rel_px * leg - rel_py * combined) / dist_sq
                    dir_y = (rel_px * combined + rel_py * leg) / dist_sq
                else:
                    # Right leg: rel_p rotated clockwise, then reversed.
                    dir_x = -(rel_px * leg + rel_py * combined) / dist_sq
                    dir_y = -(rel_py * leg - rel_px * combined) / dist_sq
                dot2 = rel_vx * dir_x + rel_vy * dir_y
                ux = dot2 * dir_x - rel_vx
                uy = dot2 * dir_y - rel_vy
        else:
            # Overlap: velocity obstacle truncated at the time step (resolve within one step).
            wx = rel_vx - inv_time_step * rel_px
            wy = rel_vy - inv_time_step * rel_py
            w_len_sq = wx * wx + wy * wy
            if w_len_sq == 0.0:
                # Undefined line direction (e.g. coincident agents with equal velocity): skip.
                continue
            w_len = math.sqrt(w_len_sq)
            unit_x = wx / w_len
            unit_y = wy / w_len
            dir_x = unit_y
            dir_y = -unit_x
            scale = combined * inv_time_step - w_len
            ux = scale * unit_x
            uy = scale * unit_y

        lines[n_lines, 0] = vix + responsibility * ux
        lines[n_lines, 1] = viy + responsibility * uy
        lines[n_lines, 2] = dir_x
        lines[n_lines, 3] = dir_y
        n_lines += 1
    return n_lines


@numba.njit(cache=True, error_model="numpy")
def _orca_kernel(
    position: np.ndarray,
    velocity: np.ndarray,
    pref_velocity: np.ndarray,
    radius: np.ndarray,
    max_speed: np.ndarray,
    candidate: np.ndarray,
    update: np.ndarray,
    neighbor_dist: float,
    max_neighbors: int,
    time_horizon: float,
    time_step: float,
    responsibility: float,
) -> np.ndarray:
    """Core of :func:`orca_velocities` on validated, C-contiguous arrays (same parameters and result)."""
    n = position.shape[0]
    out = velocity.copy()
    m = min(max_neighbors, max(n - 1, 0))
    nb_index = np.empty(m, dtype=np.int64)
    nb_dist_sq = np.empty(m, dtype=np.float64)
    lines = np.empty((m, 4), dtype=np.float64)
    projected = np.empty((m, 4), dtype=np.float64)
    inv_time_horizon = 1.0 / time_horizon
    inv_time_step = 1.0 / time_step
    range_sq = neighbor_dist * neighbor_dist

    for i in range(n):
        if not update[i]:
            continue
        count = _select_neighbors(i, position, candidate, range_sq, nb_index, nb_dist_sq)
        n_lines = _build_orca_lines(
            i, position, velocity, radius, nb_index, count, inv_time_horizon, inv_time_step, lines, responsibility
        )
        speed = max_speed[i]
        fail, vx, vy = _linear_program2(lines, n_lines, speed, pref_velocity[i, 0], pref_velocity[i, 1], False)
        if fail < n_lines:
            vx, vy = _linear_program3(lines, n_lines, fail, speed, vx, vy, projected)
        out[i, 0] = vx
        out[i, 1] = vy
    return out


def _shape_error(name: str, arr: np.ndarray, expected: str) -> ValueError:
    return ValueError(f"{name} has shape {arr.shape}; expected {expected}")


def orca_velocities(
    position: np.ndarray,
    velocity: np.ndarray,
    pref_velocity: np.ndarray,
    radius: np.ndarray,
    max_speed: np.ndarray,
    candidate: np.ndarray,
    update: np.ndarray,
    neighbor_dist: float,
    max_neighbors: int,
    time_horizon: float,
    time_step: float,
    *,
    responsibility: float = 0.5,
) -> np.ndarray:
    """New ORCA velocities of a batch of agents (RVO2 2.0.x semantics, agents only, no obstacles).

    Every agent flagged in ``update`` picks its neighbours, builds one ORCA half-plane per neighbour from
    the *current* velocities and solves the linear program; nothing is moved (RVO2's ``doStep`` would
    also advance ``position += new_velocity * time_step``). Neighbour pairs whose ORCA line is undefined
    (overlapping agents with relative velocity exactly ``(position_k - position_i) / time_step``, e.g.
    coincident agents with equal velocities) are skipped, so the output is always finite for finite
    input. Array contents are not checked for NaN/inf.

    :param position: (n, 2) positions [m]
    :param velocity: (n, 2) current velocities [m/s]
    :param pref_velocity: (n, 2) preferred velocities [m/s]
    :param radius: (n,) ORCA radii [m]; callers add any safety margin
    :param max_speed: (n,) maximum speeds [m/s]
    :param candidate: (n, n) bool; ``candidate[i, k]`` True if agent ``i`` may take ``k`` as a
        neighbour (the diagonal is ignored)
    :param update: (n,) bool; new velocities are computed only for these agents
    :param neighbor_dist: neighbour cut-off on the centre distance [m] (strict ``<``), >= 0
    :param max_neighbors: maximum number of neighbours per agent, >= 0
    :param time_horizon: ORCA time horizon [s], > 0
    :param time_step: simulation time step [s], > 0; used for overlapping pairs
    :param responsibility: share of each pair's avoidance an updated agent takes, in (0, 1]: 0.5 is ORCA
        (both agents react); 1 suits an agent whose neighbours do not react to it (a robot among humans
        that ignore robots)
    :return: (n, 2) float64 new velocities [m/s]; rows with ``update`` False are copies of ``velocity``
    """
    position = np.ascontiguousarray(position, dtype=np.float64)
    velocity = np.ascontiguousarray(velocity, dtype=np.float64)
    pref_velocity = np.ascontiguousarray(pref_velocity, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    max_speed = np.ascontiguousarray(max_speed, dtype=np.float64)
    candidate = np.ascontiguousarray(candidate, dtype=np.bool_)
    update = np.ascontiguousarray(update, dtype=np.bool_)

    if position.ndim != 2 or position.shape[1] != 2:
        raise _shape_error("position", position, "(n, 2)")
    n = position.shape[0]
    if velocity.shape != (n, 2):
        raise _shape_error("velocity", velocity, f"({n}, 2) like position")
    if pref_velocity.shape != (n, 2):
        raise _shape_error("pref_velocity", pref_velocity, f"({n}, 2) like position")
    if radius.shape != (n,):
        raise _shape_error("radius", radius, f"({n},)")
    if max_speed.shape != (n,):
        raise _shape_error("max_speed", max_speed, f"({n},)")
    if candidate.shape != (n, n):
        raise _shape_error("candidate", candidate, f"({n}, {n})")
    if update.shape != (n,):
        raise _shape_error("update", update, f"({n},)")
    if not neighbor_dist >= 0.0:
        raise ValueError(f"neighbor_dist={neighbor_dist!r} is not allowed; expected a number >= 0")
    if max_neighbors < 0 or int(max_neighbors) != max_neighbors:
        raise ValueError(f"max_neighbors={max_neighbors!r} is not allowed; expected an integer >= 0")
    if not time_horizon > 0.0:
        raise ValueError(f"time_horizon={time_horizon!r} is not allowed; expected a number > 0")
    if not time_step > 0.0:
        raise ValueError(f"time_step={time_step!r} is not allowed; expected a number > 0")
    if not 0.0 < responsibility <= 1.0:
        raise ValueError(f"responsibility={responsibility!r} is not allowed; expected a number in (0, 1]")

    return _orca_kernel(
        position,
        velocity,
        pref_velocity,
        radius,
        max_speed,
        candidate,
        update,
        float(neighbor_dist),
        int(max_neighbors),
        float(time_horizon),
        float(time_step),
        float(responsibility),
    )
