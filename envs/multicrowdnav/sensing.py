"""Sensing: fields of view, the visibility matrix, lines of sight, obstacle nodes and surface distances.

Entity ``i`` *sees* entity ``k`` when the surface-to-surface distance ``|p_i - p_k| - r_i - r_k`` is at
most ``i``'s sensor range, the direction from ``i`` to ``k``'s centre lies within ``i``'s field of
view, an angle centred on ``i``'s heading, and (in a scene with obstacles) no obstacle blocks the line of
sight: the segment between the two centres crosses no polygon edge and passes through no circle
(:func:`~multicrowdnav.obstacles.segment_blocked`; touching or grazing does not block). Lines of sight are
symmetric, so a wall hides ``i`` and ``k`` from each other. Every entity sees itself. For robot ``j`` the
paper's visibility matrix is ``M^j[i, k] = sees[i, k] and sees[j, i]``.

Robots also sense the obstacles (:class:`ObstacleNodes`): each polygon edge and each circle contributes its
point nearest to the robot's centre when the robot sees that point: within its sensor range measured from the
robot's surface (``|q - p_j| - r_j``), within its field of view, and in line of sight (no obstacle blocks the
segment to the point, the point's own edge or circle aside, so the nearest point of an edge's back side is
hidden by the front). Coincident points (the corner two edges share) count once. An edge whose nearest point
is out of view or hidden adds no node, even when other parts of it are in view (with a limited field of
view, a wall alongside the robot is sensed once its nearest point is in front). Without obstacles none of
this runs: the visibility kernel is the plain one.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from .config import MultiCrowdNavConfig
from .humans import human_fov_deg
from .obstacles import ObstacleArrays, ObstacleMap, closest_on_segment, inside_polygon, orient, segment_blocked

#: :func:`~multicrowdnav.obstacles.segment_blocked` compiled to be inlined in the sensing loops: as a call, its
#: array arguments cost several times the test itself
_blocked = numba.njit(cache=True, inline="always")(segment_blocked.py_func)

#: a sight line to an obstacle point stops this short of it [m], so that the point's own edge (or circle),
#: which the point lies on up to rounding, cannot block it
SIGHT_CLEARANCE = 1e-6
#: obstacle points within this of each other in both coordinates are one node [m] (a corner shared by two edges)
MERGE_DISTANCE = 1e-6


class SensorArrays(NamedTuple):
    """The observers' arrays that the batched sensing kernels read, as one argument.

    From Python the kernels get a plain tuple in this order and name it inside (numba types a plain tuple faster
    than a NamedTuple), as they do the obstacles' :meth:`~multicrowdnav.obstacles.ObstacleMap.kernel_arrays`
    (:class:`~multicrowdnav.obstacles.ObstacleArrays`).

    :param position: (n_copies, n, 2) positions [m]
    :param heading: (n_copies, n) headings [rad]
    :param radius: (n_copies, n) radii [m]
    :param sensor_range: (n,) sensing ranges, surface to surface, the same in every copy [m]
    :param half_fov: (n,) half field-of-view angles, the same in every copy [rad]
    """

    position: np.ndarray
    heading: np.ndarray
    radius: np.ndarray
    sensor_range: np.ndarray
    half_fov: np.ndarray


@numba.njit(cache=True)
def _visibility_matrix(
    position: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    sensor_range: np.ndarray,
    half_fov: np.ndarray,
    out: np.ndarray,
) -> None:
    n = position.shape[0]
    for i in range(n):
        full_circle = half_fov[i] >= math.pi - 1e-12
        cos_half = math.cos(half_fov[i])
        hx = math.cos(heading[i])
        hy = math.sin(heading[i])
        out[i, i] = True
        for k in range(n):
            if k == i:
                continue
            dx = position[k, 0] - position[i, 0]
            dy = position[k, 1] - position[i, 1]
            dist = math.sqrt(dx * dx + dy * dy)
            if dist - radius[i] - radius[k] > sensor_range[i]:
                out[i, k] = False
            elif full_circle or dist == 0.0:
                out[i, k] = True
            else:
                out[i, k] = (hx * dx + hy * dy) >= cos_half * dist


@numba.njit(cache=True)
def _block_lines_of_sight(
    position: np.ndarray,
    vertex: np.ndarray,
    next_vertex: np.ndarray,
    circle_center: np.ndarray,
    circle_radius: np.ndarray,
    side: np.ndarray,
    out: np.ndarray,
) -> None:
    """Clear ``out[i, k]`` and ``out[k, i]`` where an obstacle blocks the segment between the centres.

    The test is :func:`~multicrowdnav.obstacles.segment_blocked`'s, term for term, with the side of every edge's
    line each entity is on computed once per entity (into the (n, n_vertices) scratch ``side``), not per pair.
    """
    n = position.shape[0]
    n_edges = vertex.shape[0]
    for i in range(n):
        for e in range(n_edges):
            m = next_vertex[e]
            side[i, e] = orient(vertex[e, 0], vertex[e, 1], vertex[m, 0], vertex[m, 1], position[i, 0], position[i, 1])
    for i in range(n):
        ax = position[i, 0]
        ay = position[i, 1]
        for k in range(i + 1, n):
            # a sight line is symmetric: one test per pair, and only for pairs range and FoV let through
            if not (out[i, k] or out[k, i]):
                continue
            bx = position[k, 0]
            by = position[k, 1]
            blocked = False
            for e in range(n_edges):
                if side[i, e] * side[k, e] >= 0.0:  # both on one side of the edge's line
                    continue
                m = next_vertex[e]
                d3 = orient(ax, ay, bx, by, vertex[e, 0], vertex[e, 1])
                d4 = orient(ax, ay, bx, by, vertex[m, 0], vertex[m, 1])
                if d3 * d4 < 0.0:
                    blocked = True
                    break
            if not blocked:
                for c in range(circle_radius.shape[0]):
                    qx, qy = closest_on_segment(circle_center[c, 0], circle_center[c, 1], ax, ay, bx, by)
                    gap_sq = (qx - circle_center[c, 0]) ** 2 + (qy - circle_center[c, 1]) ** 2
                    if gap_sq < circle_radius[c] * circle_radius[c] * (1.0 - 1e-9):
                        blocked = True
                        break
            if blocked:
                out[i, k] = False
                out[k, i] = False


def visibility_matrix(
    position: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    sensor_range: np.ndarray,
    fov: np.ndarray,
    obstacles: ObstacleMap | None = None,
) -> np.ndarray:
    """Who sees whom.

    :param position: (n, 2) positions [m]
    :param heading: (n,) headings [rad]
    :param radius: (n,) radii [m]
    :param sensor_range: (n,) sensing range of each observer, surface to surface [m]
    :param fov: (n,) field-of-view angle of each observer [rad], in (0, 2 pi]
    :param obstacles: static obstacles that block lines of sight (None or empty: none)
    :return: (n, n) bool, ``[i, k]`` True when ``i`` sees ``k`` (diagonal True)
    """
    return visibility_matrices(position[None], heading[None], radius[None], sensor_range, fov,
                               obstacles=obstacles)[0]


def visibility_matrices(
    position: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    sensor_range: np.ndarray,
    fov: np.ndarray,
    out: np.ndarray | None = None,
    obstacles: ObstacleMap | None = None,
) -> np.ndarray:
    """:func:`visibility_matrix` of many copies at once.

    :param position: (n_copies, n, 2) positions [m]
    :param heading: (n_copies, n) headings [rad]
    :param radius: (n_copies, n) radii [m]
    :param sensor_range: (n,) sensing ranges, the same in every copy [m]
    :param fov: (n,) field-of-view angles, the same in every copy [rad]
    :param out: optional (n_copies, n, n) bool array to fill (C-contiguous)
    :param obstacles: static obstacles that block lines of sight, the same in every copy; None or an empty map
        runs the plain kernel (no line-of-sight work)
    :return: (n_copies, n, n) bool, ``[c, i, k]`` True when ``i`` sees ``k`` in copy ``c``
    """
    n_copies, n = position.shape[:2]
    if out is None:
        out = np.empty((n_copies, n, n), dtype=np.bool_)
    sensors = (position, heading, radius, sensor_range, 0.5 * fov)  # SensorArrays' order
    _visibility_batch(sensors, None if obstacles is None or obstacles.empty else obstacles.kernel_arrays(), out)
    return out


@numba.njit(cache=True)
def _visibility_batch(sensors: SensorArrays, walls: ObstacleArrays | None, out: np.ndarray) -> None:
    """The visibility matrix of every copy into ``out`` (n_copies, n, n), then, with ``walls``, the obstacles'
    lines of sight (None: numba compiles the plain kernel, the ``walls is None`` tests resolved at compile time).

    :param sensors: the observers, a plain tuple in :class:`SensorArrays`' order
    :param walls: the obstacles, :meth:`~multicrowdnav.obstacles.ObstacleMap.kernel_arrays`, or None
    :param out: (n_copies, n, n) bool output
    """
    position, heading, radius, sensor_range, half_fov = sensors
    if walls is not None:
        obstacles = ObstacleArrays(*walls)
        side = np.empty((position.shape[1], obstacles.vertex.shape[0]))
    for c in range(position.shape[0]):
        _visibility_matrix(position[c], heading[c], radius[c], sensor_range, half_fov, out[c])
        if walls is not None:
            _block_lines_of_sight(position[c], obstacles.vertex, obstacles.next_vertex, obstacles.circle_center,
                                  obstacles.circle_radius, side, out[c])


# ------------------------------------------------------------------------------------------------ obstacle nodes
class ObstacleNodes:
    """The obstacle points each robot of a batch senses, kept from sensing to the observation.

    For robot ``j`` of copy ``c``, ``points[c, j, :count[c, j]]`` are the sensed points (see the module
    docstring), in obstacle order: polygon edges (``ObstacleMap`` edge order), then circles; the rest of the
    rows are stale. :meth:`sense` refills the copies it is given.

    :param obstacles: the scene's obstacles (not empty)
    :param n_copies: copies of the batch
    :param n_robots: robots per copy (entities ``0 .. n_robots - 1``)
    """

    def __init__(self, obstacles: ObstacleMap, n_copies: int, n_robots: int) -> None:
        self.obstacles = obstacles
        #: the most points a robot can sense: one per edge and per circle [-]
        self.max_points = obstacles.n_vertices + obstacles.n_circles
        #: (n_copies, n_robots, max_points, 2) sensed points, absolute [m]
        self.points = np.zeros((n_copies, n_robots, self.max_points, 2))
        #: (n_copies, n_robots) int64, number of sensed points of each robot
        self.count = np.zeros((n_copies, n_robots), dtype=np.int64)

    def sense(
        self,
        position: np.ndarray,
        heading: np.ndarray,
        radius: np.ndarray,
        sensor_range: np.ndarray,
        fov: np.ndarray,
        copies: slice = slice(None),
    ) -> None:
        """Sense the obstacles from the robots of ``copies``.

        :param position: (n_copies', n, 2) positions of those copies [m] (robots first)
        :param heading: (n_copies', n) headings [rad]
        :param radius: (n_copies', n) radii [m]
        :param sensor_range: (n,) sensing ranges [m]; those of the robots are used
        :param fov: (n,) field-of-view angles [rad]
        :param copies: which copies of :attr:`points` the arrays are (a slice, so that the rows are views)
        """
        n_robots = self.points.shape[1]
        sensors = (position[:, :n_robots], heading[:, :n_robots], radius[:, :n_robots], sensor_range[:n_robots],
                   0.5 * fov[:n_robots])  # SensorArrays' order
        _obstacle_nodes_batch(sensors, self.obstacles.kernel_arrays(), self.points[copies], self.count[copies])


def obstacle_nodes(
    position: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    sensor_range: np.ndarray,
    fov: np.ndarray,
    obstacles: ObstacleMap,
) -> tuple[np.ndarray, np.ndarray]:
    """The obstacle points that observers (robots) sense, in one world.

    :param position: (m, 2) positions of the observers [m]
    :param heading: (m,) headings [rad]
    :param radius: (m,) radii [m]
    :param sensor_range: (m,) sensing ranges, from the observer's surface [m]
    :param fov: (m,) field-of-view angles [rad], in (0, 2 pi]
    :param obstacles: the scene's obstacles
    :return: ``(points, count)``: (m, P, 2) points [m] with ``P`` one per edge and per circle, of which the first
        ``count[j]`` are observer ``j``'s (the module docstring says which)
    """
    nodes = ObstacleNodes(obstacles, 1, position.shape[0])
    nodes.sense(np.asarray(position, dtype=np.float64)[None], np.asarray(heading, dtype=np.float64)[None],
                np.asarray(radius, dtype=np.float64)[None], np.asarray(sensor_range, dtype=np.float64),
                np.asarray(fov, dtype=np.float64))
    return nodes.points[0], nodes.count[0]


@numba.njit(cache=True, inline="always")
def _nearest_on_edge(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> tuple[float, float]:
    """The point of the segment ``a``-``b`` nearest to ``p``, exactly ``a`` or ``b`` at the ends [m] (so that the
    corner two edges share is the same point from both)."""
    ex = bx - ax
    ey = by - ay
    length_sq = ex * ex + ey * ey
    t = 0.0 if length_sq == 0.0 else ((px - ax) * ex + (py - ay) * ey) / length_sq
    if t <= 0.0:
        return ax, ay
    if t >= 1.0:
        return bx, by
    return ax + t * ex, ay + t * ey


@numba.njit(cache=True, inline="always")  # inlined: as a call it was about 6 times slower (arrays passed)
def _add_obstacle_point(
    px: float,
    py: float,
    qx: float,
    qy: float,
    radius: float,
    sensor_range: float,
    full_circle: bool,
    cos_half: float,
    hx: float,
    hy: float,
    walls: ObstacleArrays,
    points: np.ndarray,
    count: int,
) -> int:
    """Append ``q`` to ``points[:count]`` when the observer at ``p`` senses it and it is new; the new count."""
    dx = qx - px
    dy = qy - py
    dist = math.sqrt(dx * dx + dy * dy)
    if dist - radius > sensor_range:
        return count
    if not full_circle and dist > 0.0 and hx * dx + hy * dy < cos_half * dist:
        return count
    for m in range(count):  # a corner shared by two edges (or a point two obstacles share) is one node
        if abs(points[m, 0] - qx) <= MERGE_DISTANCE and abs(points[m, 1] - qy) <= MERGE_DISTANCE:
            return count
    if dist > SIGHT_CLEARANCE:
        # stop just short of q: the obstacle q lies on must not hide it, the ones in front of it do
        sx = qx - dx * (SIGHT_CLEARANCE / dist)
        sy = qy - dy * (SIGHT_CLEARANCE / dist)
        vertex, next_vertex, polygon_start, circle_center, circle_radius = walls  # an inlined call takes no *walls
        if _blocked(px, py, sx, sy, vertex, next_vertex, polygon_start, circle_center, circle_radius):
            return count
    points[count, 0] = qx
    points[count, 1] = qy
    return count + 1


@numba.njit(cache=True)
def _obstacle_nodes_batch(sensors: SensorArrays, walls: ObstacleArrays, points: np.ndarray, count: np.ndarray) -> None:
    """Fill ``points[c, j]`` and ``count[c, j]`` for the observers ``j`` (the robots) of every copy ``c``.

    :param sensors: the observers, a plain tuple in :class:`SensorArrays`' order
    :param walls: the obstacles, :meth:`~multicrowdnav.obstacles.ObstacleMap.kernel_arrays`
    :param points: (n_copies, n_robots, max_points, 2) output [m]
    :param count: (n_copies, n_robots) int64 output
    """
    position, heading, radius, sensor_range, half_fov = sensors
    vertex, next_vertex, _, circle_center, circle_radius = walls
    for c in range(position.shape[0]):
        for j in range(position.shape[1]):
            px = position[c, j, 0]
            py = position[c, j, 1]
            full_circle = half_fov[j] >= math.pi - 1e-12
            cos_half = math.cos(half_fov[j])
            hx = math.cos(heading[c, j])
            hy = math.sin(heading[c, j])
            r = radius[c, j]
            found = 0
            for e in range(vertex.shape[0]):
                n = next_vertex[e]
                qx, qy = _nearest_on_edge(px, py, vertex[e, 0], vertex[e, 1], vertex[n, 0], vertex[n, 1])
                found = _add_obstacle_point(px, py, qx, qy, r, sensor_range[j], full_circle, cos_half, hx, hy, walls,
                                            points[c, j], found)
            for k in range(circle_radius.shape[0]):
                cx = circle_center[k, 0]
                cy = circle_center[k, 1]
                dx = px - cx
                dy = py - cy
                d = math.sqrt(dx * dx + dy * dy)
                if d == 0.0:  # the centre on the circle's: any direction is the nearest; take the heading's
                    dx, dy, d = hx, hy, 1.0
                qx = cx + circle_radius[k] * dx / d
                qy = cy + circle_radius[k] * dy / d
                found = _add_obstacle_point(px, py, qx, qy, r, sensor_range[j], full_circle, cos_half, hx, hy, walls,
                                            points[c, j], found)
            count[c, j] = found


def surface_distances(position: np.ndarray, radius: np.ndarray, rows: slice | np.ndarray) -> np.ndarray:
    """Surface-to-surface distances from some entities to all of them.

    :param position: (n, 2) positions [m]
    :param radius: (n,) radii [m]
    :param rows: the ``m`` entities to measure from
    :return: (m, n) distances ``|p_i - p_k| - r_i - r_k`` [m]; negative means overlap. The entries of an
        entity with itself are ``+inf``.
    """
    index = np.arange(position.shape[0])[rows]
    delta = position[index, None, :] - position[None, :, :]
    dist = np.sqrt(np.einsum("mnk,mnk->mn", delta, delta)) - radius[index, None] - radius[None, :]
    dist[np.arange(index.size), index] = np.inf
    return dist


def sensor_parameters(config: MultiCrowdNavConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-entity sensing of a config (robots first, then humans).

    :return: ``(sensor_range, fov, human_targets)``: (n,) sensor ranges [m], (n,) field-of-view angles [rad]
        and the (n, n) bool matrix of the entities each human may react to (other humans, and robots if
        ``human.see_robots``; rows of robots are False)
    """
    n_robots, n = config.n_robots, config.n_entities
    sensor_range = np.empty(n)
    sensor_range[:n_robots] = config.robot.sensor_range
    sensor_range[n_robots:] = config.human.sensor_range
    fov = np.empty(n)
    fov[:n_robots] = math.radians(config.robot.fov_deg)
    fov[n_robots:] = math.radians(human_fov_deg(config.human))
    human_targets = np.zeros((n, n), dtype=bool)
    human_targets[n_robots:, n_robots:] = True
    if config.human.see_robots:
        human_targets[n_robots:, :n_robots] = True
    np.fill_diagonal(human_targets, False)
    return sensor_range, fov, human_targets


# ------------------------------------------------------------------------------------------------ wall rays
def ray_directions(n_rays: int) -> np.ndarray:
    """(n_rays, 2) unit directions of the wall rays: ray ``k`` at ``2 pi k / n_rays`` from the x axis."""
    if isinstance(n_rays, bool) or not isinstance(n_rays, (int, np.integer)) or n_rays < 1:
        raise ValueError(f"n_rays={n_rays!r} is not allowed; allowed: integers >= 1")
    angle = 2.0 * math.pi * np.arange(n_rays) / n_rays
    return np.ascontiguousarray(np.stack([np.cos(angle), np.sin(angle)], axis=1))


def wall_rays(position: np.ndarray, reach: np.ndarray, n_rays: int, obstacles: ObstacleMap,
              out: np.ndarray | None = None) -> np.ndarray:
    """The range profile of the static obstacles from each observer: the ``wall_rays`` observation key.

    Ray ``k`` leaves the observer's centre at ``2 pi k / n_rays`` from the x axis (the world's axes, the frame of
    the ``nodes``); its value is the distance to the first polygon edge or circle it meets over the observer's
    ``reach``, clipped to 1 (nothing within reach). Humans and robots are not obstacles here. An observer whose
    centre is inside an obstacle reads 0 on every ray.

    :param position: (n_copies, m, 2) observer positions [m]
    :param reach: (n_copies, m) how far each observer's rays reach [m] (> 0): its radius plus its sensor range
    :param n_rays: rays per observer
    :param obstacles: the static obstacles (an empty map: every ray reads 1)
    :param out: optional (n_copies, m, n_rays) float32 array to fill
    :return: (n_copies, m, n_rays) float32 normalised ranges in [0, 1]
    """
    position = np.asarray(position, dtype=np.float64)
    if out is None:
        out = np.empty(position.shape[:2] + (n_rays,), dtype=np.float32)
    if obstacles.empty:
        out[:] = 1.0
        return out
    _wall_rays_batch(position, np.asarray(reach, dtype=np.float64), ray_directions(n_rays), obstacles.kernel_arrays(),
                     out)
    return out


@numba.njit(cache=True, inline="always")
def _ray_span(low: float, high: float, step: float) -> tuple[int, int]:
    """The rays (indices, not yet wrapped) whose angle lies in ``[low, high]`` [rad], widened by one ray each side."""
    return int(math.floor(low / step)) - 1, int(math.ceil(high / step)) + 1


@numba.njit(cache=True)
def _wall_rays_batch(position: np.ndarray, reach: np.ndarray, direction: np.ndarray, walls: ObstacleArrays,
                     out: np.ndarray) -> None:
    """:func:`wall_rays` into ``out`` (n_copies, m, n_rays): each edge and circle within an observer's reach is
    tested against the rays of the angle it spans only (widened by a ray each side), the exact ray-segment and
    ray-circle intersections then deciding."""
    vertex, next_vertex, polygon_start, circle_center, circle_radius = walls
    n_rays = direction.shape[0]
    step = 2.0 * math.pi / n_rays
    best = np.empty(n_rays)
    for c in range(position.shape[0]):
        for j in range(position.shape[1]):
            px = position[c, j, 0]
            py = position[c, j, 1]
            limit = reach[c, j]
            inside = False
            for p in range(polygon_start.shape[0] - 1):
                if inside_polygon(px, py, vertex, polygon_start[p], polygon_start[p + 1]):
                    inside = True
            for k in range(circle_radius.shape[0]):
                if (circle_center[k, 0] - px) ** 2 + (circle_center[k, 1] - py) ** 2 <= circle_radius[k] ** 2:
                    inside = True
            if inside:
                out[c, j, :] = 0.0
                continue
            best[:] = limit
            for e in range(vertex.shape[0]):
                n = next_vertex[e]
                qx, qy = closest_on_segment(px, py, vertex[e, 0], vertex[e, 1], vertex[n, 0], vertex[n, 1])
                if (qx - px) ** 2 + (qy - py) ** 2 >= limit * limit:
                    continue
                ax = vertex[e, 0] - px
                ay = vertex[e, 1] - py
                ex = vertex[n, 0] - vertex[e, 0]
                ey = vertex[n, 1] - vertex[e, 1]
                a1 = math.atan2(ay, ax)
                turn = math.atan2(ax * (ay + ey) - ay * (ax + ex), ax * (ax + ex) + ay * (ay + ey))
                first, last = _ray_span(min(a1, a1 + turn), max(a1, a1 + turn), step)
                for i in range(first, last + 1):
                    r = i % n_rays
                    dx = direction[r, 0]
                    dy = direction[r, 1]
                    denominator = dx * ey - dy * ex
                    if denominator == 0.0:  # parallel: the edges at its ends meet the ray, if it hits
                        continue
                    t = (ax * ey - ay * ex) / denominator
                    u = (ax * dy - ay * dx) / denominator
                    if 0.0 <= t < best[r] and 0.0 <= u <= 1.0:
                        best[r] = t
            for k in range(circle_radius.shape[0]):
                fx = px - circle_center[k, 0]
                fy = py - circle_center[k, 1]
                gap = math.sqrt(fx * fx + fy * fy)
                if gap - circle_radius[k] >= limit:
                    continue
                centre = math.atan2(-fy, -fx)
                half = math.asin(min(1.0, circle_radius[k] / gap))
                first, last = _ray_span(centre - half, centre + half, step)
                for i in range(first, last + 1):
                    r = i % n_rays
                    b = fx * direction[r, 0] + fy * direction[r, 1]
                    disc = b * b - (fx * fx + fy * fy - circle_radius[k] * circle_radius[k])
                    if disc < 0.0:
                        continue
                    t = -b - math.sqrt(disc)
                    if 0.0 <= t < best[r]:
                        best[r] = t
            for r in range(n_rays):
                out[c, j, r] = best[r] / limit
