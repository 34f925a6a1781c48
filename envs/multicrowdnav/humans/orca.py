"""ORCA (optimal reciprocal collision avoidance) for a batch of disc agents, as a numba kernel.

This is an independent implementation of ORCA as described by van den Berg, Guy, Lin and Manocha,
"Reciprocal n-body collision avoidance" (ISRR 2009 / STAR 2011). It is written to reproduce, step for step,
what the reference library RVO2 2.0.x computes for agents, and for agents among static polygon obstacles
(see *Obstacles* below). Without obstacles:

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

**Obstacles.** RVO2's obstacles are counter-clockwise polygons; the kernel adds, before the agent lines:

* *Preprocessing* (:func:`orca_obstacles`, in Python, once per :class:`~multicrowdnav.obstacles.ObstacleMap`):
  RVO2's ``processObstacles`` builds a k-d tree of the edges, splitting along one edge's line at a time and
  cutting every edge that crosses that line at a new convex vertex. The cuts change the edges ORCA sees
  (an extra vertex, with its own legs), so they are reproduced, tree included, with the same choice of
  splitting edge and the same numbering of the new vertices. The new vertices are computed in float64 and
  lie on their edge; RVO2's float32 intersection can put them up to ~3e-5 m off when the cut edge is nearly
  parallel to the cutting line.
* *Obstacle neighbours*: the edges whose segment is strictly nearer than ``time_horizon_obst * max_speed +
  radius`` and whose line has the agent strictly on its outer side, nearest first. The kernel walks the same
  tree as RVO2 (any walk finds the same set; the walk fixes the order of edges at equal distance, such as the
  two edges of a corner).
* *Obstacle lines* in that order, each one the boundary of the edge's velocity obstacle truncated at
  ``time_horizon_obst``, nearest to the current velocity, with full responsibility; RVO2's cases are kept:
  contact with a vertex or the segment (a line through the origin), legs at convex and non-convex vertices,
  "foreign" legs replaced by the neighbouring edge (and then no line), the cut-off circles and segment, and
  the skip of edges already excluded by earlier lines. (A contact with a vertex the agent's centre sits on
  exactly has no direction; RVO2 would build a NaN line, this kernel builds none.)
* *Linear program*: the obstacle lines take part in the 2-D LP like the others but are hard constraints of
  the fallback: it relaxes only the agent lines (RVO2's ``numObstLines``).

One deliberate difference: when the obstacle lines alone have no common point in the speed disc, RVO2
keeps the last velocity of its failed 2-D LP, which can walk the agent into the wall at full speed; this
kernel stops the agent instead (velocity zero), which never takes it closer to a static obstacle. In exact
arithmetic the zero velocity satisfies almost every obstacle line (legs and contact lines pass through the
origin, cut-off lines face it), so this happens only through rounding, when their common region has shrunk
to about the zero velocity (an agent in a pocket that every direction leads into), or in a few near-contact
configurations where RVO2's case analysis builds a line that excludes standing still (a projection on a
cut-off circle behind a foreign leg). Then, and in the fallback LP's ill-conditioned cases described above,
the two can differ; everywhere else velocities agree with RVO2 to float32 precision as without obstacles.

**Circles** have no counterpart in RVO2. Each is replaced by the regular polygon circumscribing it
(:func:`circle_polygon`: every edge tangent to the circle, corners at most :data:`CIRCLE_MAX_EXCESS` = 1 cm
outside it for radii up to about 8 m) and goes through the same obstacle path. This keeps circles hard
constraints of the LP like walls, which a static agent-like disc neighbour would not be (its line would be
relaxed by the fallback LP).

**Coincident agents.** If the relative velocity ``w`` that defines an overlapping pair's line is exactly
zero (typically two agents at the same position with the same velocity) the line has no direction. RVO2
then produces a NaN line that its comparisons happen to ignore; this kernel skips such a neighbour
explicitly, which gives the same velocity and never produces NaN.
"""

from __future__ import annotations

import math
import weakref
from typing import NamedTuple

import numba
import numpy as np

from ..obstacles import ObstacleMap, check_obstacle_map
from .agents import AgentArrays

__all__ = ["OrcaObstacles", "circle_polygon", "orca_obstacles", "orca_velocities"]

#: Threshold below which two line directions count as parallel (RVO2's ``RVO_EPSILON``).
_EPSILON = 1e-5


@numba.njit(cache=True, inline="always", error_model="numpy")
def _det(ax: float, ay: float, bx: float, by: float) -> float:
    """Determinant (2-D cross product) of the column vectors ``a`` and ``b``."""
    return ax * by - ay * bx


@numba.njit(cache=True, inline="always", error_model="numpy")
def _insert_sorted(dist_sq: np.ndarray, index: np.ndarray, slot: int, d: float, k: int) -> None:
    """Insert neighbour ``k`` at distance squared ``d`` into the lists ``dist_sq``/``index``, ascending in
    ``dist_sq``, whose entries ``0 .. slot - 1`` are filled: the larger ones move up one place (entry ``slot``,
    free or the farthest kept, is overwritten); a tie goes after the entries already there.

    :param dist_sq: (m,) distances squared of the kept neighbours, ascending
    :param index: (m,) int64 the neighbours
    :param slot: the entry to fill when ``d`` is the largest
    :param d: the new neighbour's distance squared
    :param k: the new neighbour
    """
    while slot > 0 and d < dist_sq[slot - 1]:
        dist_sq[slot] = dist_sq[slot - 1]
        index[slot] = index[slot - 1]
        slot -= 1
    dist_sq[slot] = d
    index[slot] = k


@numba.njit(cache=True, inline="always", error_model="numpy")
def _put_line(lines: np.ndarray, n_lines: int, px: float, py: float, dx: float, dy: float) -> int:
    """Write the line through ``p`` with unit direction ``d`` (permitted side on its left) as line ``n_lines``.

    :return: the number of lines now written, ``n_lines + 1``
    """
    lines[n_lines, 0] = px
    lines[n_lines, 1] = py
    lines[n_lines, 2] = dx
    lines[n_lines, 3] = dy
    return n_lines + 1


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
    n_hard: int,
    begin_line: int,
    radius: float,
    rx: float,
    ry: float,
    projected: np.ndarray,
) -> tuple[float, float]:
    """Fallback when the 2-D LP is infeasible: minimise the largest penetration of the soft half-planes.

    Lines ``0 .. n_hard - 1`` (the obstacle lines) are hard constraints and are never relaxed. Lines
    ``begin_line .. n_lines - 1`` are processed in order; whenever the current result violates a line by
    more than the current worst distance, the LP is re-solved in the space of the hard lines plus the earlier
    soft lines projected onto it (a 3-D LP reduced to 2-D), optimising perpendicular to the violated line.

    :param lines: (m, 4) lines ``(point_x, point_y, direction_x, direction_y)`` [m/s]
    :param n_lines: number of lines in use
    :param n_hard: number of leading hard lines (RVO2's ``numObstLines``; 0 without obstacles)
    :param begin_line: index of the line at which the 2-D LP failed
    :param radius: radius of the speed disc [m/s]
    :param rx: x of the result of the failed 2-D LP [m/s]
    :param ry: y of that result [m/s]
    :param projected: (m, 4) scratch buffer for the projected lines
    :return: the velocity ``(x, y)`` [m/s]
    """
    # The hard lines open every projected problem unchanged: copy them once.
    for j in range(n_hard):
        for k in range(4):
            projected[j, k] = lines[j, k]
    distance = 0.0
    for i in range(begin_line, n_lines):
        pix = lines[i, 0]
        piy = lines[i, 1]
        dix = lines[i, 2]
        diy = lines[i, 3]
        if _det(dix, diy, pix - rx, piy - ry) <= distance:
            continue
        # The result violates line i more than any earlier line: project soft lines n_hard .. i-1 onto it.
        n_proj = n_hard
        for j in range(n_hard, i):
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
        _insert_sorted(nb_dist_sq, nb_index, count - 1, dist_sq, k)
        if count == m:
            range_sq = nb_dist_sq[m - 1]
    return count


@numba.njit(cache=True, inline="always", error_model="numpy")
def _cutoff_circle_exit(
    wx: float, wy: float, w_len_sq: float, combined: float, inv_time: float
) -> tuple[float, float, float, float]:
    """Where the nearest way out of a velocity obstacle is through its cut-off circle: the line's direction and
    the smallest change ``u`` of the relative velocity that leaves the obstacle.

    :param wx: x of the relative velocity seen from the circle's centre, ``v_rel - p_rel * inv_time`` [m/s]
    :param wy: y of it [m/s]
    :param w_len_sq: its squared length [m^2/s^2], > 0
    :param combined: sum of the two radii [m]; the circle's radius is ``combined * inv_time``
    :param inv_time: ``1 / time_horizon``, or ``1 / time_step`` for an overlapping pair [1/s]
    :return: ``(dir_x, dir_y, ux, uy)`` [m/s]
    """
    w_len = math.sqrt(w_len_sq)
    unit_x = wx / w_len
    unit_y = wy / w_len
    scale = combined * inv_time - w_len
    return unit_y, -unit_x, scale * unit_x, scale * unit_y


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
                dir_x, dir_y, ux, uy = _cutoff_circle_exit(wx, wy, w_len_sq, combined, inv_time_horizon)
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
            dir_x, dir_y, ux, uy = _cutoff_circle_exit(wx, wy, w_len_sq, combined, inv_time_step)

        n_lines = _put_line(lines, n_lines, vix + responsibility * ux, viy + responsibility * uy, dir_x, dir_y)
    return n_lines


class OrcaParams(NamedTuple):
    """The solver's scalar parameters, as the ORCA kernel takes them (see :func:`orca_velocities`).

    :param neighbor_dist: neighbour cut-off on the centre distance [m] (strict ``<``)
    :param max_neighbors: maximum number of agent neighbours per agent
    :param time_horizon: time horizon for agents [s]
    :param time_step: simulation time step [s], the horizon for pairs that already overlap
    :param responsibility: share of each pair's avoidance an updated agent takes (ORCA: 0.5)
    :param time_horizon_obst: time horizon for obstacles [s]
    """

    neighbor_dist: float
    max_neighbors: int
    time_horizon: float
    time_step: float
    responsibility: float
    time_horizon_obst: float


# --------------------------------------------------------------------------------------------------
# Static obstacles
# --------------------------------------------------------------------------------------------------

#: Circles become regular polygons circumscribing them with as few sides in [8, 64] as keep the polygon's
#: corners within this distance of the circle [m].
CIRCLE_MAX_EXCESS = 0.01
_CIRCLE_MIN_SIDES = 8
_CIRCLE_MAX_SIDES = 64


class OrcaObstacles(NamedTuple):
    """The obstacle edges as RVO2 sees them once ``processObstacles`` has built its obstacle k-d tree.

    Vertex ``e`` starts edge ``e``, which runs to ``point[next[e]]``. The first vertices are the input
    polygons' (in :class:`~multicrowdnav.obstacles.ObstacleMap` order), then those of the circles' polygons,
    then the vertices the tree construction inserted where a splitting line cuts an edge (RVO2 numbers them
    the same way). Node ``k`` of the tree splits the plane along edge ``tree_edge[k]``; its children are
    ``tree_left[k]`` (the edge's interior side) and ``tree_right[k]``, ``-1`` for none; node 0 is the root.

    :param point: (m, 2) vertices [m]
    :param next: (m,) int64 next vertex of the same polygon (counter-clockwise)
    :param prev: (m,) int64 previous vertex
    :param direction: (m, 2) unit direction of each edge as given (a split edge keeps its direction)
    :param convex: (m,) bool, RVO2's ``isConvex`` (True at inserted vertices)
    :param tree_edge: (m,) int64 edge of each tree node
    :param tree_left: (m,) int64 left child of each node, or -1
    :param tree_right: (m,) int64 right child of each node, or -1
    :param n_input: number of vertices before splitting

    The ORCA kernel takes it as the plain tuple :meth:`kernel_arrays` and names it again inside (numba types a
    plain tuple faster than a NamedTuple).
    """

    point: np.ndarray
    next: np.ndarray
    prev: np.ndarray
    direction: np.ndarray
    convex: np.ndarray
    tree_edge: np.ndarray
    tree_left: np.ndarray
    tree_right: np.ndarray
    n_input: int

    @property
    def n_edges(self) -> int:
        return int(self.point.shape[0])

    def kernel_arrays(self) -> tuple:
        """What the ORCA kernel takes: these fields as a plain tuple, in their order."""
        return tuple(self)


def circle_polygon(center: np.ndarray, radius: float) -> np.ndarray:
    """Counter-clockwise vertices of the regular polygon that circumscribes a circle (ORCA's stand-in for it).

    Every edge touches the circle at its midpoint, so the polygon contains the disc and avoiding it avoids
    the disc; the corners stick out by ``radius * (1 / cos(pi / sides) - 1)``, at most
    :data:`CIRCLE_MAX_EXCESS` unless the 64-side cap is reached (radii above about 8 m).

    :param center: (2,) centre [m]
    :param radius: radius [m], > 0
    :return: (sides, 2) vertices [m]
    """
    ratio = radius / (radius + CIRCLE_MAX_EXCESS)
    sides = math.ceil(math.pi / math.acos(ratio)) if ratio < 1.0 else _CIRCLE_MAX_SIDES
    sides = min(max(sides, _CIRCLE_MIN_SIDES), _CIRCLE_MAX_SIDES)
    angle = 2.0 * math.pi * np.arange(sides) / sides
    reach = radius / math.cos(math.pi / sides)
    return np.asarray(center, dtype=np.float64) + reach * np.stack([np.cos(angle), np.sin(angle)], axis=1)


def _rings(obstacles: ObstacleMap) -> list[np.ndarray]:
    """Vertex rings (counter-clockwise) of the map's polygons, then of its circles' polygons."""
    rings = [obstacles.vertex[obstacles.polygon_start[p] : obstacles.polygon_start[p + 1]]
             for p in range(obstacles.n_polygons)]
    rings += [circle_polygon(obstacles.circle_center[c], float(obstacles.circle_radius[c]))
              for c in range(obstacles.n_circles)]
    return rings


def _build_orca_obstacles(obstacles: ObstacleMap) -> OrcaObstacles:
    """Vertices, links and the obstacle k-d tree, reproducing RVO2's ``addObstacle`` + ``processObstacles``."""
    rings = _rings(obstacles)
    n_input = sum(len(r) for r in rings)
    capacity = max(2 * n_input, 8)
    point = np.zeros((capacity, 2))
    nxt = np.zeros(capacity, dtype=np.int64)
    prv = np.zeros(capacity, dtype=np.int64)
    direction = np.zeros((capacity, 2))
    convex = np.zeros(capacity, dtype=np.bool_)
    start = 0
    for ring in rings:
        k = len(ring)
        index = start + np.arange(k)
        point[index] = ring
        nxt[index] = start + (np.arange(k) + 1) % k
        prv[index] = start + (np.arange(k) - 1) % k
        edge = ring[(np.arange(k) + 1) % k] - ring
        direction[index] = edge / np.hypot(edge[:, 0], edge[:, 1])[:, None]
        before = ring[(np.arange(k) - 1) % k]
        after = ring[(np.arange(k) + 1) % k]
        # interior angle of at most 180 degrees: the next vertex is not to the right of prev -> this
        convex[index] = (before[:, 0] - after[:, 0]) * (ring[:, 1] - before[:, 1]) - (
            before[:, 1] - after[:, 1]) * (ring[:, 0] - before[:, 0]) >= 0.0
        start += k
    count = n_input

    tree_edge: list[int] = []
    tree_left: list[int] = []
    tree_right: list[int] = []
    # Depth-first, left subtree first, as RVO2's recursion (the order fixes the ids of inserted vertices and
    # which links a later split sees). A task is (edges, parent node, True for the left child).
    tasks: list[tuple[list[int], int, bool]] = [(list(range(n_input)), -1, True)]
    while tasks:
        items, parent, is_left = tasks.pop()
        if not items:
            continue
        node = len(tree_edge)
        if parent >= 0:
            (tree_left if is_left else tree_right)[parent] = node
        a = point[items]
        b = point[nxt[items]]
        # side[i, j, 0/1]: RVO2's leftOf(a_i, b_i, a_j / b_j) (positive: left of edge i's line)
        ex = (b[:, 0] - a[:, 0])[:, None]
        ey = (b[:, 1] - a[:, 1])[:, None]
        side1 = (a[:, None, 0] - a[None, :, 0]) * ey - (a[:, None, 1] - a[None, :, 1]) * ex
        side2 = (a[:, None, 0] - b[None, :, 0]) * ey - (a[:, None, 1] - b[None, :, 1]) * ex
        goes_left = (side1 >= -_EPSILON) & (side2 >= -_EPSILON)
        goes_right = ~goes_left & (side1 <= _EPSILON) & (side2 <= _EPSILON)
        straddles = ~goes_left & ~goes_right
        off_diagonal = ~np.eye(len(items), dtype=bool)
        n_left = ((goes_left | straddles) & off_diagonal).sum(axis=1)
        n_right = ((goes_right | straddles) & off_diagonal).sum(axis=1)
        # RVO2 takes the first edge that minimises (larger side, smaller side); its early exit from the
        # counting loop only skips edges that cannot win, so full counts pick the same edge.
        key = np.maximum(n_left, n_right) * (len(items) + 1) + np.minimum(n_left, n_right)
        best = int(np.argmin(key))
        splitter = items[best]
        tree_edge.append(splitter)
        tree_left.append(-1)
        tree_right.append(-1)
        i1 = point[splitter]
        i2 = point[nxt[splitter]]
        left_items: list[int] = []
        right_items: list[int] = []
        for j, edge in enumerate(items):
            if j == best:
                continue
            if goes_left[best, j]:
                left_items.append(edge)
            elif goes_right[best, j]:
                right_items.append(edge)
            else:
                # Edge j crosses the splitting line: cut it there with a new (convex) vertex.
                j1 = point[edge]
                j2 = point[nxt[edge]]
                dx, dy = i2 - i1
                t = (dx * (j1[1] - i1[1]) - dy * (j1[0] - i1[0])) / (dx * (j1[1] - j2[1]) - dy * (j1[0] - j2[0]))
                if count == capacity:
                    capacity *= 2
                    point = np.resize(point, (capacity, 2))
                    nxt, prv = np.resize(nxt, capacity), np.resize(prv, capacity)
                    direction, convex = np.resize(direction, (capacity, 2)), np.resize(convex, capacity)
                new = count
                count += 1
                point[new] = j1 + t * (j2 - j1)
                successor = nxt[edge]
                prv[new] = edge
                nxt[new] = successor
                convex[new] = True
                direction[new] = direction[edge]
                nxt[edge] = new
                prv[successor] = new
                if side1[best, j] > 0.0:
                    left_items.append(edge)
                    right_items.append(new)
                else:
                    right_items.append(edge)
                    left_items.append(new)
        # LIFO: the left subtree is built completely before the right one.
        tasks.append((right_items, node, False))
        tasks.append((left_items, node, True))

    return OrcaObstacles(
        point=np.ascontiguousarray(point[:count]),
        next=np.ascontiguousarray(nxt[:count]),
        prev=np.ascontiguousarray(prv[:count]),
        direction=np.ascontiguousarray(direction[:count]),
        convex=np.ascontiguousarray(convex[:count]),
        tree_edge=np.array(tree_edge, dtype=np.int64),
        tree_left=np.array(tree_left, dtype=np.int64),
        tree_right=np.array(tree_right, dtype=np.int64),
        n_input=n_input,
    )


_ORCA_OBSTACLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def orca_obstacles(obstacles: ObstacleMap) -> OrcaObstacles:
    """The ORCA view of an obstacle map (see :class:`OrcaObstacles`), built once per map and cached.

    :param obstacles: the scene's obstacles; treated as immutable
    :return: the edges after RVO2's splitting, and the obstacle tree
    """
    try:
        cached = _ORCA_OBSTACLES.get(obstacles)
    except TypeError:  # not weak-referenceable or unhashable: build every time
        return _build_orca_obstacles(obstacles)
    if cached is None:
        cached = _build_orca_obstacles(obstacles)
        _ORCA_OBSTACLES[obstacles] = cached
    return cached


@numba.njit(cache=True, error_model="numpy")
def _select_obstacle_neighbors(
    px: float,
    py: float,
    range_sq: float,
    obstacles: OrcaObstacles,
    stack: np.ndarray,
    nb_edge: np.ndarray,
    nb_dist_sq: np.ndarray,
) -> int:
    """Fill ``nb_edge``/``nb_dist_sq`` with the obstacle edges near ``p``, nearest first (RVO2's order).

    An edge qualifies when ``p`` is strictly on its outer (right) side and its distance to the segment is
    strictly below ``sqrt(range_sq)``. The tree is walked as RVO2 walks it (own side of a node first, then
    the node, then the far side only if its line is in range), so edges at equal distance, e.g. the two edges
    of a corner nearest to ``p``, come in RVO2's order.

    :param px: x of the agent [m]
    :param py: y of the agent [m]
    :param range_sq: squared search range [m^2]
    :param obstacles: the edges and their tree (``m`` edges)
    :param stack: (2 m + 2, 2) int64 scratch
    :param nb_edge: (m,) int64 output, edge indices nearest first
    :param nb_dist_sq: (m,) float64 output, squared distances to the segments [m^2]
    :return: number of edges found
    """
    point, nxt = obstacles.point, obstacles.next
    tree_edge, tree_left, tree_right = obstacles.tree_edge, obstacles.tree_left, obstacles.tree_right
    if tree_edge.shape[0] == 0:
        return 0
    count = 0
    top = 1
    stack[0, 0] = 0  # the root, not yet visited
    stack[0, 1] = 0
    while top > 0:
        top -= 1
        node = stack[top, 0]
        visited = stack[top, 1]
        e = tree_edge[node]
        ax = point[e, 0]
        ay = point[e, 1]
        bx = point[nxt[e], 0]
        by = point[nxt[e], 1]
        # RVO2's leftOf(a, b, p): positive when p is on the edge's interior (left) side
        side = (ax - px) * (by - ay) - (ay - py) * (bx - ax)
        if visited == 0:
            # back to this node once its near side is walked
            stack[top, 1] = 1
            top += 1
            child = tree_left[node] if side >= 0.0 else tree_right[node]
        else:
            ex = bx - ax
            ey = by - ay
            length_sq = ex * ex + ey * ey
            if not side * side / length_sq < range_sq:
                continue  # the far side is out of range too
            if side < 0.0:
                r = ((px - ax) * ex + (py - ay) * ey) / length_sq
                if r < 0.0:
                    dist_sq = (px - ax) ** 2 + (py - ay) ** 2
                elif r > 1.0:
                    dist_sq = (px - bx) ** 2 + (py - by) ** 2
                else:
                    dist_sq = (px - ax - r * ex) ** 2 + (py - ay - r * ey) ** 2
                if dist_sq < range_sq:
                    _insert_sorted(nb_dist_sq, nb_edge, count, dist_sq, e)
                    count += 1
            child = tree_right[node] if side >= 0.0 else tree_left[node]
        if child >= 0:  # push the near side (first visit) or the far side (second), not yet visited
            stack[top, 0] = child
            stack[top, 1] = 0
            top += 1
    return count


@numba.njit(cache=True, inline="always")
def _left_leg(rx: float, ry: float, dist_sq: float, radius: float) -> tuple[float, float]:
    """Unit direction of the tangent from the agent to the left of the disc of ``radius`` at ``r``."""
    leg = math.sqrt(dist_sq - radius * radius)
    return (rx * leg - ry * radius) / dist_sq, (rx * radius + ry * leg) / dist_sq


@numba.njit(cache=True, inline="always")
def _right_leg(rx: float, ry: float, dist_sq: float, radius: float) -> tuple[float, float]:
    """Unit direction of the tangent from the agent to the right of the disc of ``radius`` at ``r``."""
    leg = math.sqrt(dist_sq - radius * radius)
    return (rx * leg + ry * radius) / dist_sq, (-rx * radius + ry * leg) / dist_sq


@numba.njit(cache=True, error_model="numpy")
def _build_obstacle_lines(
    px: float,
    py: float,
    vx: float,
    vy: float,
    radius: float,
    inv_time_horizon_obst: float,
    nb_edge: np.ndarray,
    count: int,
    obstacles: OrcaObstacles,
    lines: np.ndarray,
) -> int:
    """Write the ORCA half-planes of one agent for its obstacle edges, in neighbour order (RVO2's cases).

    The velocity obstacle of an edge is the set of velocities that hit it within ``time_horizon_obst``:
    bounded by two legs (tangents from the agent to the discs of ``radius`` around the end vertices, or an
    adjacent edge's direction at a non-convex vertex, or a neighbouring edge's direction where a tangent
    would cut into it, then called "foreign") and the cut-off segment between the discs scaled by
    ``1 / time_horizon_obst``. The line passes through the point of that boundary nearest to the current
    velocity (the obstacle takes no share: full responsibility). An edge is skipped when the lines built so
    far already exclude its whole cut-off segment ("already covered"), when the nearest boundary part is a
    foreign leg (a neighbour edge's line handles it), or at non-convex vertices RVO2 ignores. An agent that
    already touches the edge gets a line through the origin that forbids moving further in.

    :param px: x of the agent [m]
    :param py: y of the agent [m]
    :param vx: x of its current velocity [m/s]
    :param vy: y of its current velocity [m/s]
    :param radius: its ORCA radius [m]
    :param inv_time_horizon_obst: ``1 / time_horizon_obst`` [1/s]
    :param nb_edge: (m,) obstacle neighbours (edge indices), nearest first
    :param count: number of them
    :param obstacles: the edges (vertices, links, unit directions, convexity)
    :param lines: (k, 4) output buffer, k >= count
    :return: number of lines written
    """
    point, nxt, prv, direction, convex = (obstacles.point, obstacles.next, obstacles.prev, obstacles.direction,
                                          obstacles.convex)
    n_lines = 0
    radius_sq = radius * radius
    scaled_radius = radius * inv_time_horizon_obst
    for s_idx in range(count):
        o1 = nb_edge[s_idx]
        o2 = nxt[o1]
        r1x = point[o1, 0] - px
        r1y = point[o1, 1] - py
        r2x = point[o2, 0] - px
        r2y = point[o2, 1] - py

        covered = False
        for j in range(n_lines):
            qx = lines[j, 0]
            qy = lines[j, 1]
            dx = lines[j, 2]
            dy = lines[j, 3]
            if (_det(inv_time_horizon_obst * r1x - qx, inv_time_horizon_obst * r1y - qy, dx, dy) - scaled_radius
                    >= -_EPSILON
                    and _det(inv_time_horizon_obst * r2x - qx, inv_time_horizon_obst * r2y - qy, dx, dy)
                    - scaled_radius >= -_EPSILON):
                covered = True
                break
        if covered:
            continue

        dist_sq1 = r1x * r1x + r1y * r1y
        dist_sq2 = r2x * r2x + r2y * r2y
        ox = point[o2, 0] - point[o1, 0]
        oy = point[o2, 1] - point[o1, 1]
        s = (-r1x * ox - r1y * oy) / (ox * ox + oy * oy)
        dist_sq_line = (-r1x - s * ox) ** 2 + (-r1y - s * oy) ** 2

        # Already touching: forbid only moving further into the vertex or the segment.
        if s < 0.0 and dist_sq1 <= radius_sq:
            if convex[o1] and dist_sq1 > 0.0:
                norm = math.sqrt(dist_sq1)
                n_lines = _put_line(lines, n_lines, 0.0, 0.0, -r1y / norm, r1x / norm)
            continue
        if s > 1.0 and dist_sq2 <= radius_sq:
            # The right vertex is left to the next edge when the agent is on that edge's outer side.
            if convex[o2] and dist_sq2 > 0.0 and _det(r2x, r2y, direction[o2, 0], direction[o2, 1]) >= 0.0:
                norm = math.sqrt(dist_sq2)
                n_lines = _put_line(lines, n_lines, 0.0, 0.0, -r2y / norm, r2x / norm)
            continue
        if 0.0 <= s <= 1.0 and dist_sq_line <= radius_sq:
            n_lines = _put_line(lines, n_lines, 0.0, 0.0, -direction[o1, 0], -direction[o1, 1])
            continue

        # No contact: the legs. Seen obliquely, one vertex alone bounds the velocity obstacle.
        if s < 0.0 and dist_sq_line <= radius_sq:
            if not convex[o1]:
                continue
            o2 = o1
            left_x, left_y = _left_leg(r1x, r1y, dist_sq1, radius)
            right_x, right_y = _right_leg(r1x, r1y, dist_sq1, radius)
        elif s > 1.0 and dist_sq_line <= radius_sq:
            if not convex[o2]:
                continue
            o1 = o2
            left_x, left_y = _left_leg(r2x, r2y, dist_sq2, radius)
            right_x, right_y = _right_leg(r2x, r2y, dist_sq2, radius)
        else:
            if convex[o1]:
                left_x, left_y = _left_leg(r1x, r1y, dist_sq1, radius)
            else:
                # a non-convex vertex continues the cut-off line
                left_x = -direction[o1, 0]
                left_y = -direction[o1, 1]
            if convex[o2]:
                right_x, right_y = _right_leg(r2x, r2y, dist_sq2, radius)
            else:
                right_x = direction[o1, 0]
                right_y = direction[o1, 1]

        # A leg that would point into the neighbouring edge is replaced by that edge's direction (foreign).
        before = prv[o1]
        left_foreign = False
        right_foreign = False
        if convex[o1] and _det(left_x, left_y, -direction[before, 0], -direction[before, 1]) >= 0.0:
            left_x = -direction[before, 0]
            left_y = -direction[before, 1]
            left_foreign = True
        if convex[o2] and _det(right_x, right_y, direction[o2, 0], direction[o2, 1]) <= 0.0:
            right_x = direction[o2, 0]
            right_y = direction[o2, 1]
            right_foreign = True

        # Cut-off discs' centres (vertices seen after time_horizon_obst) and where v projects.
        lcx = inv_time_horizon_obst * (point[o1, 0] - px)
        lcy = inv_time_horizon_obst * (point[o1, 1] - py)
        rcx = inv_time_horizon_obst * (point[o2, 0] - px)
        rcy = inv_time_horizon_obst * (point[o2, 1] - py)
        cvx = rcx - lcx
        cvy = rcy - lcy
        single = o1 == o2
        t = 0.5 if single else ((vx - lcx) * cvx + (vy - lcy) * cvy) / (cvx * cvx + cvy * cvy)
        t_left = (vx - lcx) * left_x + (vy - lcy) * left_y
        t_right = (vx - rcx) * right_x + (vy - rcy) * right_y

        left_disc = (t < 0.0 and t_left < 0.0) or (single and t_left < 0.0 and t_right < 0.0)
        if left_disc or (t > 1.0 and t_right < 0.0):
            # v projects on a cut-off disc (the left one first): the line touches it at the point nearest to v
            cx = lcx if left_disc else rcx
            cy = lcy if left_disc else rcy
            wx = vx - cx
            wy = vy - cy
            w_len = math.sqrt(wx * wx + wy * wy)
            ux = wx / w_len
            uy = wy / w_len
            n_lines = _put_line(lines, n_lines, cx + scaled_radius * ux, cy + scaled_radius * uy, uy, -ux)
            continue

        # Otherwise the nearest of the cut-off segment and the two legs.
        inf = math.inf
        if t < 0.0 or t > 1.0 or single:
            d_cutoff = inf
        else:
            d_cutoff = (vx - lcx - t * cvx) ** 2 + (vy - lcy - t * cvy) ** 2
        d_left = inf if t_left < 0.0 else (vx - lcx - t_left * left_x) ** 2 + (vy - lcy - t_left * left_y) ** 2
        d_right = inf if t_right < 0.0 else (vx - rcx - t_right * right_x) ** 2 + (vy - rcy - t_right * right_y) ** 2

        if d_cutoff <= d_left and d_cutoff <= d_right:
            dir_x = -direction[o1, 0]
            dir_y = -direction[o1, 1]
            base_x = lcx
            base_y = lcy
        elif d_left <= d_right:
            if left_foreign:
                continue
            dir_x = left_x
            dir_y = left_y
            base_x = lcx
            base_y = lcy
        else:
            if right_foreign:
                continue
            dir_x = -right_x
            dir_y = -right_y
            base_x = rcx
            base_y = rcy
        # shift the boundary outwards by the agent's radius (to the left of the line's direction)
        n_lines = _put_line(lines, n_lines, base_x - scaled_radius * dir_y, base_y + scaled_radius * dir_x, dir_x,
                            dir_y)
    return n_lines


@numba.njit(cache=True, error_model="numpy")
def orca_kernel(agents: AgentArrays, params: OrcaParams, obstacles: OrcaObstacles | None) -> np.ndarray:
    """Core of :func:`orca_velocities` on validated, C-contiguous arrays (same parameters and result).

    Per agent: obstacle neighbours within ``time_horizon_obst * max_speed + radius``, their lines first, then
    the agent lines; the fallback LP keeps the obstacle lines as hard constraints. With ``obstacles`` None, numba
    compiles the agents-only kernel: the ``obstacles is None`` tests are resolved at compile time and the obstacle
    code is left out (with an empty map it would build no line, but its calls cost ~1.5 us per scene of 20).

    :param agents: the agents' arrays, (n, ...), in :class:`~.agents.AgentArrays`' order
    :param params: the solver's parameters, in :class:`OrcaParams`' order
    :param obstacles: the obstacle edges and their tree, :meth:`OrcaObstacles.kernel_arrays`, or None for none
    :return: (n, 2) new velocities [m/s]; rows not in ``update`` are copies of ``velocity``
    """
    # plain tuples from Python (see the agents module), named here
    position, velocity, pref_velocity, radius, max_speed, candidate, update = agents
    params = OrcaParams(*params)
    n = position.shape[0]
    out = velocity.copy()
    m = min(params.max_neighbors, max(n - 1, 0))
    n_edges = 0
    if obstacles is not None:
        edges = OrcaObstacles(*obstacles)
        n_edges = edges.point.shape[0]
        ob_edge = np.empty(n_edges, dtype=np.int64)
        ob_dist_sq = np.empty(n_edges, dtype=np.float64)
        stack = np.empty((2 * n_edges + 2, 2), dtype=np.int64)
        inv_time_horizon_obst = 1.0 / params.time_horizon_obst
    nb_index = np.empty(m, dtype=np.int64)
    nb_dist_sq = np.empty(m, dtype=np.float64)
    lines = np.empty((m + n_edges, 4), dtype=np.float64)
    projected = np.empty((m + n_edges, 4), dtype=np.float64)
    inv_time_horizon = 1.0 / params.time_horizon
    inv_time_step = 1.0 / params.time_step
    range_sq = params.neighbor_dist * params.neighbor_dist

    for i in range(n):
        if not update[i]:
            continue
        speed = max_speed[i]
        n_hard = 0
        if obstacles is not None:
            reach = params.time_horizon_obst * speed + radius[i]
            n_ob = _select_obstacle_neighbors(position[i, 0], position[i, 1], reach * reach, edges, stack, ob_edge,
                                              ob_dist_sq)
            n_hard = _build_obstacle_lines(position[i, 0], position[i, 1], velocity[i, 0], velocity[i, 1], radius[i],
                                           inv_time_horizon_obst, ob_edge, n_ob, edges, lines)
        count = _select_neighbors(i, position, candidate, range_sq, nb_index, nb_dist_sq)
        n_lines = n_hard + _build_orca_lines(
            i, position, velocity, radius, nb_index, count, inv_time_horizon, inv_time_step, lines[n_hard:],
            params.responsibility,
        )
        fail, vx, vy = _linear_program2(lines, n_lines, speed, pref_velocity[i, 0], pref_velocity[i, 1], False)
        if fail < n_hard:
            # The obstacle lines alone are infeasible (rounding, or a line excluding standing still): stop,
            # which never approaches a static obstacle (RVO2 keeps its failed LP's velocity, into the wall).
            vx = 0.0
            vy = 0.0
        elif fail < n_lines:
            vx, vy = _linear_program3(lines, n_lines, n_hard, fail, speed, vx, vy, projected)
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
    obstacles: ObstacleMap | None = None,
    time_horizon_obst: float = 5.0,
) -> np.ndarray:
    """New ORCA velocities of a batch of agents (RVO2 2.0.x semantics, with optional static obstacles).

    Every agent flagged in ``update`` picks its neighbours, builds one ORCA half-plane per neighbour from
    the *current* velocities and solves the linear program; nothing is moved (RVO2's ``doStep`` would
    also advance ``position += new_velocity * time_step``). Neighbour pairs whose ORCA line is undefined
    (overlapping agents with relative velocity exactly ``(position_k - position_i) / time_step``, e.g.
    coincident agents with equal velocities) are skipped, so the output is always finite for finite
    input. Array contents are not checked for NaN/inf.

    With ``obstacles`` (not empty) each agent also avoids the obstacle edges within
    ``time_horizon_obst * max_speed + radius`` of it, RVO2's way: their lines come first and stay hard in the
    fallback LP (see the module docstring). Without obstacles (None or an empty map) the computation is the
    agents-only one, bit for bit.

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
    :param obstacles: static obstacles the agents avoid (polygons as RVO2 obstacles, circles as the regular
        polygons of :func:`circle_polygon`), or None
    :param time_horizon_obst: ORCA time horizon for obstacles [s], > 0 (RVO2's ``timeHorizonObst``); only
        used with obstacles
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
    obstacles = check_obstacle_map(obstacles)
    if isinstance(time_horizon_obst, bool) or not isinstance(time_horizon_obst, (int, float, np.number)) or not (
        0.0 < time_horizon_obst < math.inf
    ):
        raise ValueError(f"time_horizon_obst={time_horizon_obst!r} is not allowed; expected a finite number > 0")

    return orca_kernel(
        (position, velocity, pref_velocity, radius, max_speed, candidate, update),
        (float(neighbor_dist), int(max_neighbors), float(time_horizon), float(time_step), float(responsibility),
         float(time_horizon_obst)),
        None if obstacles.empty else orca_obstacles(obstacles).kernel_arrays(),
    )


# the old private names, kept for code that still imports them
_orca_kernel = orca_kernel
