"""Shortest paths on a scene's static map, and the waypoints robots head for (``robot.waypoints``).

The planner works on the map inflated by the robot's radius plus a margin (the configuration space of a disc):

* every polygon is offset outwards by the clearance ``c``; a convex corner becomes a circumscribed arc of at most
  45 degrees a piece (within 8% of the exact rounded corner, never inside it), a reflex corner the meeting point
  of its two offset edges; every circle becomes a circumscribed octagon of radius ``r + c``;
* the nodes of the visibility graph are the corners of the shapes inflated by ``c +`` :data:`NODE_OFFSET` (so that a
  sight line along an inflated edge is not blocked, and a robot near a node sees past it), minus those inside
  an inflated shape;
* node-to-node sight lines are tested once; each goal gets its distances to every node (Dijkstra, dense, the
  graphs have tens of nodes) when it is drawn;
* each step, a robot's path distance is ``|p - g|`` when it sees its goal, else the smallest ``|p - n| + d(n)``
  over the nodes ``n`` it sees. Its waypoint is that node (or the goal). Candidates are tried in the order of
  that sum, so the first visible one is the answer and most steps test one or two sight lines.

A robot inside an inflated shape (closer to a wall than ``c``, which is allowed) plans from its *free point*
``q``: the nearest point outside every inflated shape whose segment from the robot crosses no real obstacle
(:func:`_free_point`); its path is ``p -> q -> ...`` and its path distance ``|p - q| +`` the rest. A goal inside an
inflated shape is reached through its own free point the same way (``... -> g' -> g``). The observed waypoint is
the first point of the path past the robot whose straight segment from the robot crosses no real obstacle: the goal
or node it plans for, else its free point, so that the waypoint never lies through a wall (a robot 0.05 m from a
thin wall with its goal straight behind it once observed the goal through the wall).

With a look-ahead distance ``L`` (``robot.waypoint_look_ahead``), the robot also gets the point at arc length
``L`` along that path (pure pursuit's look-ahead point; the goal when the path is shorter), pulled back along the
path to the farthest point in sight (its segment from the robot crosses no real obstacle, and its segment from the
robot's free point none of the shapes inflated by the *sight clearance*, in the engine the path's own clearance),
so that heading for it never cuts a corner closer than the path does.

Without obstacles the planner is never built: the waypoint is the goal and every episode is unchanged.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .obstacles import Circle, ObstacleMap, Polygon, closest_on_segment, inside_polygon
from .obstacles import crosses_edge as _crosses_edge  # the kernels below call them by these local names
from .obstacles import segment_blocked as _segment_blocked

#: sides of the octagon that stands for an inflated circle, and the widest arc piece of an inflated corner [rad]
_CIRCLE_SIDES = 8
_ARC_PIECE = math.pi / 4.0
#: how far the graph's nodes sit outside the inflated shapes [m]: a robot that comes within about this of a node
#: already sees past it (the next node, or its goal), so that it never has to hit a node exactly
NODE_OFFSET = 0.05
#: how far a free point (:func:`_free_point`) sits outside the inflated shape it leaves [m]
FREE_OFFSET = 1e-6
#: halvings of the arc length when a look-ahead point is pulled back into sight
_LOOK_AHEAD_HALVINGS = 24


def _outward_normals(vertices: np.ndarray) -> np.ndarray:
    """(n, 2) unit outward normal of each edge ``i -> i + 1`` of a counter-clockwise polygon."""
    edge = np.roll(vertices, -1, axis=0) - vertices
    normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1)
    return normal / np.maximum(np.hypot(normal[:, 0], normal[:, 1]), 1e-300)[:, None]


def inflate_polygon(vertices: np.ndarray, clearance: float) -> tuple[np.ndarray, np.ndarray]:
    """The polygon offset outwards by ``clearance`` (see the module docstring).

    :param vertices: (n, 2) counter-clockwise vertices [m]
    :param clearance: offset [m], >= 0
    :return: ``(vertices, convex)``: (m, 2) counter-clockwise vertices of the inflated polygon [m] and (m,) bool,
        whether each is a convex corner (a node of the visibility graph)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    normal = _outward_normals(vertices)
    out: list[np.ndarray] = []
    convex: list[bool] = []
    n = len(vertices)
    for i in range(n):
        n_in, n_out = normal[i - 1], normal[i]
        edge_in = vertices[i] - vertices[i - 1]
        edge_out = vertices[(i + 1) % n] - vertices[i]
        turn = edge_in[0] * edge_out[1] - edge_in[1] * edge_out[0]
        if turn > 1e-12 and clearance > 0.0:  # convex corner: a circumscribed arc from n_in to n_out
            start = math.atan2(n_in[1], n_in[0])
            sweep = math.atan2(n_in[0] * n_out[1] - n_in[1] * n_out[0], float(n_in @ n_out))
            pieces = max(1, math.ceil(sweep / _ARC_PIECE - 1e-9))
            reach = clearance / math.cos(sweep / (2 * pieces))
            for m in range(pieces):
                angle = start + (m + 0.5) * sweep / pieces
                out.append(vertices[i] + reach * np.array([math.cos(angle), math.sin(angle)]))
                convex.append(True)
        else:  # reflex or straight corner: where the two offset edges meet
            denominator = max(1.0 + float(n_in @ n_out), 1e-9)
            out.append(vertices[i] + clearance * (n_in + n_out) / denominator)
            convex.append(turn > 1e-12)
    return np.array(out), np.array(convex, dtype=bool)


def inflate_circle(center: tuple[float, float], radius: float) -> np.ndarray:
    """(8, 2) counter-clockwise vertices of the octagon circumscribed about a circle [m]."""
    reach = radius / math.cos(math.pi / _CIRCLE_SIDES)
    angles = (np.arange(_CIRCLE_SIDES) + 0.5) * 2.0 * math.pi / _CIRCLE_SIDES
    return np.asarray(center, dtype=np.float64) + reach * np.stack([np.cos(angles), np.sin(angles)], axis=1)


@numba.njit(cache=True)
def _inside_mask(px: float, py: float, vertex: np.ndarray, polygon_start: np.ndarray, out: np.ndarray) -> None:
    """``out[k]``: whether ``p`` lies inside inflated polygon ``k``."""
    for k in range(polygon_start.shape[0] - 1):
        out[k] = inside_polygon(px, py, vertex, polygon_start[k], polygon_start[k + 1])


@numba.njit(cache=True)
def _sight_blocked(
    ax: float, ay: float, bx: float, by: float, vertex: np.ndarray, next_vertex: np.ndarray,
    edge_polygon: np.ndarray, skip_a: np.ndarray, skip_b: np.ndarray,
) -> bool:
    """Whether the segment ``a``-``b`` properly crosses an edge of an inflated polygon that contains neither end
    (``skip_a``/``skip_b``: (n_polygons,) bool, the polygons containing ``a``/``b``)."""
    for e in range(vertex.shape[0]):
        k = edge_polygon[e]
        if not (skip_a[k] or skip_b[k]) and _crosses_edge(ax, ay, bx, by, vertex, next_vertex, e):
            return True
    return False


@numba.njit(cache=True)
def _inside_any(px: float, py: float, vertex: np.ndarray, polygon_start: np.ndarray) -> bool:
    """Whether ``p`` lies inside an inflated polygon."""
    for k in range(polygon_start.shape[0] - 1):
        if inside_polygon(px, py, vertex, polygon_start[k], polygon_start[k + 1]):
            return True
    return False


@numba.njit(cache=True, inline="always")
def _edge_normal(vertex: np.ndarray, next_vertex: np.ndarray, e: int) -> tuple[float, float]:
    """Unit outward normal of edge ``e`` of a counter-clockwise polygon."""
    n = next_vertex[e]
    ex = vertex[n, 0] - vertex[e, 0]
    ey = vertex[n, 1] - vertex[e, 1]
    length = max(math.sqrt(ex * ex + ey * ey), 1e-300)
    return ey / length, -ex / length


@numba.njit(cache=True)
def _free_candidate(px: float, py: float, cx: float, cy: float, nx: float, ny: float, vertex: np.ndarray,
                    polygon_start: np.ndarray, real: tuple) -> tuple[int, float, float]:
    """``c`` pushed by :data:`FREE_OFFSET` along the unit direction ``n``, and how free it is: 2 outside every
    inflated polygon with its segment from ``p`` crossing no real obstacle, 1 outside them only, 0 inside one."""
    qx = cx + FREE_OFFSET * nx
    qy = cy + FREE_OFFSET * ny
    if _inside_any(qx, qy, vertex, polygon_start):
        return 0, qx, qy
    r_vertex, r_next, r_start, r_center, r_radius = real
    if _segment_blocked(px, py, qx, qy, r_vertex, r_next, r_start, r_center, r_radius):
        return 1, qx, qy
    return 2, qx, qy


@numba.njit(cache=True)
def _free_point(px: float, py: float, vertex: np.ndarray, next_vertex: np.ndarray, prev_vertex: np.ndarray,
                polygon_start: np.ndarray, real: tuple) -> tuple[float, float]:
    """The nearest point to ``p`` outside every inflated polygon whose segment from ``p`` crosses no real obstacle
    (``real``: the real map's :meth:`~multicrowdnav.obstacles.ObstacleMap.kernel_arrays`); ``p`` itself when it is
    outside them all. Where none is in sight of ``p`` (a point in a gap narrower than a robot, so in collision), the
    nearest point outside them; ``p`` itself when there is none at all.

    The boundary of the union of the inflated polygons is made of pieces of their edges, so the nearest free point
    is the foot of ``p`` on an edge, a vertex, or where two edges cross; each candidate is pushed just outside
    (:data:`FREE_OFFSET`) along its edge's normal (a vertex's or a crossing's: the sum of its two edges').
    """
    if not _inside_any(px, py, vertex, polygon_start):
        return px, py
    n_edges = vertex.shape[0]
    best = np.inf
    bx, by = px, py
    best_any = np.inf  # the nearest outside the inflated polygons, in sight or not
    ax_, ay_ = px, py
    edge_distance = np.empty(n_edges)
    for e in range(n_edges):
        n = next_vertex[e]
        fx, fy = closest_on_segment(px, py, vertex[e, 0], vertex[e, 1], vertex[n, 0], vertex[n, 1])
        d = math.sqrt((fx - px) ** 2 + (fy - py) ** 2)
        edge_distance[e] = d
        nx, ny = _edge_normal(vertex, next_vertex, e)
        if d < best:
            free, qx, qy = _free_candidate(px, py, fx, fy, nx, ny, vertex, polygon_start, real)
            if free == 2:
                best, bx, by = d, qx, qy
            if free >= 1 and d < best_any:
                best_any, ax_, ay_ = d, qx, qy
        # the edge's first vertex, pushed along the sum of the normals of its two edges
        d = math.sqrt((vertex[e, 0] - px) ** 2 + (vertex[e, 1] - py) ** 2)
        if d < best:
            mx, my = _edge_normal(vertex, next_vertex, prev_vertex[e])
            sx, sy = nx + mx, ny + my
            norm = math.sqrt(sx * sx + sy * sy)
            if norm > 1e-12:
                free, qx, qy = _free_candidate(px, py, vertex[e, 0], vertex[e, 1], sx / norm, sy / norm, vertex,
                                               polygon_start, real)
                if free == 2:
                    best, bx, by = d, qx, qy
                if free >= 1 and d < best_any:
                    best_any, ax_, ay_ = d, qx, qy
    # where two edges nearer than the best candidate cross (a reflex corner of the union of two shapes)
    for e in range(n_edges):
        if edge_distance[e] >= best:
            continue
        for f in range(e + 1, n_edges):
            if edge_distance[f] >= best or not _crosses_edge(vertex[e, 0], vertex[e, 1], vertex[next_vertex[e], 0],
                                                             vertex[next_vertex[e], 1], vertex, next_vertex, f):
                continue
            ax, ay = vertex[e, 0], vertex[e, 1]
            ux, uy = vertex[next_vertex[e], 0] - ax, vertex[next_vertex[e], 1] - ay
            cx, cy = vertex[f, 0], vertex[f, 1]
            wx, wy = vertex[next_vertex[f], 0] - cx, vertex[next_vertex[f], 1] - cy
            denominator = ux * wy - uy * wx
            if denominator == 0.0:
                continue
            t = ((cx - ax) * wy - (cy - ay) * wx) / denominator
            ix, iy = ax + t * ux, ay + t * uy
            d = math.sqrt((ix - px) ** 2 + (iy - py) ** 2)
            if d >= best:
                continue
            nx, ny = _edge_normal(vertex, next_vertex, e)
            mx, my = _edge_normal(vertex, next_vertex, f)
            sx, sy = nx + mx, ny + my
            norm = math.sqrt(sx * sx + sy * sy)
            if norm > 1e-12:
                free, qx, qy = _free_candidate(px, py, ix, iy, sx / norm, sy / norm, vertex, polygon_start, real)
                if free == 2:
                    best, bx, by = d, qx, qy
                if free >= 1 and d < best_any:
                    best_any, ax_, ay_ = d, qx, qy
    if best == np.inf:
        return ax_, ay_
    return bx, by


@numba.njit(cache=True)
def _goal_distances(
    gx: float, gy: float, node: np.ndarray, adjacency: np.ndarray, vertex: np.ndarray,
    next_vertex: np.ndarray, prev_vertex: np.ndarray, edge_polygon: np.ndarray, polygon_start: np.ndarray,
    real: tuple, out: np.ndarray,
) -> None:
    """Shortest distance from every node to the goal ``g`` over the visibility graph (inf: unreachable); a goal
    inside an inflated shape is reached through its free point."""
    n_nodes = node.shape[0]
    n_polygons = polygon_start.shape[0] - 1
    none = np.zeros(n_polygons, dtype=np.bool_)
    fx, fy = _free_point(gx, gy, vertex, next_vertex, prev_vertex, polygon_start, real)
    tail = 0.0 if (fx == gx and fy == gy) else math.sqrt((fx - gx) ** 2 + (fy - gy) ** 2)
    done = np.zeros(n_nodes, dtype=np.bool_)
    for i in range(n_nodes):
        if _sight_blocked(node[i, 0], node[i, 1], fx, fy, vertex, next_vertex, edge_polygon, none, none):
            out[i] = np.inf
        else:
            out[i] = math.sqrt((node[i, 0] - fx) ** 2 + (node[i, 1] - fy) ** 2) + tail
    for _ in range(n_nodes):  # dense Dijkstra
        best = -1
        for i in range(n_nodes):
            if not done[i] and out[i] < np.inf and (best < 0 or out[i] < out[best]):
                best = i
        if best < 0:
            break
        done[best] = True
        for i in range(n_nodes):
            if not done[i] and out[best] + adjacency[best, i] < out[i]:
                out[i] = out[best] + adjacency[best, i]


@numba.njit(cache=True)
def _next_hop(i: int, distance: np.ndarray, node: np.ndarray, adjacency: np.ndarray, fx: float, fy: float,
              tail: float) -> int:
    """The node after node ``i`` on its shortest path to the goal (free point ``f``, ``tail`` from it to the goal),
    -1 when it heads for the goal: Dijkstra wrote ``distance[i]`` as one of these sums, exactly."""
    if distance[i] == math.sqrt((node[i, 0] - fx) ** 2 + (node[i, 1] - fy) ** 2) + tail:
        return -1
    for k in range(node.shape[0]):
        if k != i and distance[k] < distance[i] and adjacency[i, k] + distance[k] == distance[i]:
            return k
    return -1


@numba.njit(cache=True)
def _point_along(points: np.ndarray, n_points: int, s: float) -> tuple[float, float]:
    """The point at arc length ``s`` along the polyline ``points[:n_points]`` (its end beyond its length)."""
    for k in range(n_points - 1):
        ax, ay = points[k, 0], points[k, 1]
        bx, by = points[k + 1, 0], points[k + 1, 1]
        length = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
        if s <= length and length > 0.0:
            return ax + (bx - ax) * (s / length), ay + (by - ay) * (s / length)
        s -= length
    return points[n_points - 1, 0], points[n_points - 1, 1]


@numba.njit(cache=True)
def _waypoints(
    position: np.ndarray, goal: np.ndarray, node_distance: np.ndarray, node: np.ndarray, adjacency: np.ndarray,
    vertex: np.ndarray, next_vertex: np.ndarray, prev_vertex: np.ndarray, edge_polygon: np.ndarray,
    polygon_start: np.ndarray, real: tuple, sight: tuple, look_ahead: float, waypoint: np.ndarray,
    path_distance: np.ndarray,
    goal_distance: np.ndarray, ahead: np.ndarray,
) -> None:
    """Waypoint, path distance and straight distance to the goal of every row (see the module docstring), and with
    ``look_ahead > 0`` the look-ahead point (``ahead`` is left alone at 0)."""
    n_polygons = polygon_start.shape[0] - 1
    none = np.zeros(n_polygons, dtype=np.bool_)
    r_vertex, r_next, r_start, r_center, r_radius = real
    n_nodes = node.shape[0]
    total = np.empty(n_nodes)
    chain = np.empty((n_nodes + 4, 2))
    for m in range(position.shape[0]):
        px, py = position[m, 0], position[m, 1]
        gx, gy = goal[m, 0], goal[m, 1]
        straight = math.sqrt((gx - px) ** 2 + (gy - py) ** 2)
        goal_distance[m] = straight
        qx, qy = _free_point(px, py, vertex, next_vertex, prev_vertex, polygon_start, real)
        fx, fy = _free_point(gx, gy, vertex, next_vertex, prev_vertex, polygon_start, real)
        robot_free = qx == px and qy == py
        goal_free = fx == gx and fy == gy
        lead = 0.0 if robot_free else math.sqrt((qx - px) ** 2 + (qy - py) ** 2)
        tail = 0.0 if goal_free else math.sqrt((fx - gx) ** 2 + (fy - gy) ** 2)
        target = -2  # -1: the goal (its free point), -2: no path, else the node
        if not _sight_blocked(qx, qy, fx, fy, vertex, next_vertex, edge_polygon, none, none):
            target = -1
            if robot_free and goal_free:
                path_distance[m] = straight
            else:
                path_distance[m] = lead + math.sqrt((fx - qx) ** 2 + (fy - qy) ** 2) + tail
        else:
            for i in range(n_nodes):
                total[i] = math.sqrt((node[i, 0] - qx) ** 2 + (node[i, 1] - qy) ** 2) + node_distance[m, i]
            order = np.argsort(total)
            for i in order:
                if total[i] == np.inf:
                    break
                if not _sight_blocked(qx, qy, node[i, 0], node[i, 1], vertex, next_vertex, edge_polygon, none,
                                      none):
                    target = i
                    path_distance[m] = lead + total[i]
                    break
        if target == -2:  # no path on the inflated map: head for the goal (the caller decides what that means)
            waypoint[m, 0] = gx
            waypoint[m, 1] = gy
            path_distance[m] = np.inf
            if look_ahead > 0.0:
                ahead[m, 0] = gx
                ahead[m, 1] = gy
            continue
        # the observed waypoint: the goal, else the target, else the free point, the first whose segment from p
        # crosses no real obstacle (from a free p every segment the inflated map lets through is clear); the path
        # ahead runs from p through it: p -> waypoint [-> target] [-> the nodes after it -> the goal's free point]
        # [-> the goal]
        tx, ty = (fx, fy) if target == -1 else (node[target, 0], node[target, 1])
        chain[0, 0], chain[0, 1] = px, py
        n_chain = 2
        direct = target == -1 and ((robot_free and goal_free) or not _segment_blocked(
            px, py, gx, gy, r_vertex, r_next, r_start, r_center, r_radius))
        if direct:
            waypoint[m, 0], waypoint[m, 1] = gx, gy
        elif robot_free or not _segment_blocked(px, py, tx, ty, r_vertex, r_next, r_start, r_center, r_radius):
            waypoint[m, 0], waypoint[m, 1] = tx, ty
        else:
            waypoint[m, 0], waypoint[m, 1] = qx, qy
            chain[n_chain, 0], chain[n_chain, 1] = tx, ty
            n_chain += 1
        chain[1, 0], chain[1, 1] = waypoint[m, 0], waypoint[m, 1]
        if look_ahead <= 0.0:
            continue
        if not direct:
            i = target
            while i >= 0 and n_chain < chain.shape[0] - 2:
                i = _next_hop(i, node_distance[m], node, adjacency, fx, fy, tail)
                if i >= 0:
                    chain[n_chain, 0], chain[n_chain, 1] = node[i, 0], node[i, 1]
                    n_chain += 1
            if target >= 0:
                chain[n_chain, 0], chain[n_chain, 1] = fx, fy
                n_chain += 1
            if not goal_free:
                chain[n_chain, 0], chain[n_chain, 1] = gx, gy
                n_chain += 1
        # up to the observed waypoint the path is in sight; beyond it, pulled back until it is
        reach = math.sqrt((chain[1, 0] - px) ** 2 + (chain[1, 1] - py) ** 2)
        ax, ay = _point_along(chain, n_chain, look_ahead)
        if look_ahead > reach and _ahead_blocked(px, py, qx, qy, ax, ay, sight, none, real):
            low, high = reach, look_ahead
            ax, ay = chain[1, 0], chain[1, 1]
            for _ in range(_LOOK_AHEAD_HALVINGS):
                middle = 0.5 * (low + high)
                cx, cy = _point_along(chain, n_chain, middle)
                if _ahead_blocked(px, py, qx, qy, cx, cy, sight, none, real):
                    high = middle
                else:
                    low = middle
                    ax, ay = cx, cy
        ahead[m, 0] = ax
        ahead[m, 1] = ay


@numba.njit(cache=True)
def _ahead_blocked(px: float, py: float, qx: float, qy: float, ax: float, ay: float, sight: tuple,
                   none: np.ndarray, real: tuple) -> bool:
    """Whether a look-ahead point ``a`` is out of the robot's sight: its segment from the robot ``p`` crosses a real
    obstacle, or (for an ``a`` outside the shapes inflated by the sight clearance, ``sight``) its segment from the
    robot's free point ``q`` crosses one of those."""
    r_vertex, r_next, r_start, r_center, r_radius = real
    if _segment_blocked(px, py, ax, ay, r_vertex, r_next, r_start, r_center, r_radius):
        return True
    s_vertex, s_next, s_edge_polygon, s_start = sight
    if not _inside_any(ax, ay, s_vertex, s_start):
        return _sight_blocked(qx, qy, ax, ay, s_vertex, s_next, s_edge_polygon, none, none)
    return False


def _inflated_arrays(obstacles: ObstacleMap, clearance: float) -> tuple[np.ndarray, ...]:
    """``(vertex, next_vertex, edge_polygon, polygon_start)`` of the map's shapes inflated by ``clearance``."""
    shapes = [inflate_polygon(np.array(s.vertices), clearance)[0] if isinstance(s, Polygon)
              else inflate_circle(s.center, s.radius + clearance) for s in obstacles.shapes]
    counts = np.array([len(s) for s in shapes], dtype=np.int64)
    vertex = np.ascontiguousarray(np.concatenate(shapes)) if shapes else np.zeros((0, 2))
    polygon_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    edge_polygon = np.repeat(np.arange(len(shapes)), counts).astype(np.int64)
    local = np.arange(len(vertex)) - polygon_start[edge_polygon]
    next_vertex = (polygon_start[edge_polygon] + (local + 1) % counts[edge_polygon]).astype(np.int64)
    return vertex, next_vertex, edge_polygon, polygon_start


class WaypointPlanner:
    """The visibility graph of a static map inflated by ``clearance`` (see the module docstring).

    :param obstacles: the scene's static obstacles
    :param clearance: the robot's radius plus a margin [m]
    :param sight_clearance: the clearance a look-ahead point's segment keeps from the obstacles (the robot's
        radius) [m], at most ``clearance``; None: ``clearance``
    """

    def __init__(self, obstacles: ObstacleMap, clearance: float, sight_clearance: float | None = None) -> None:
        if not (isinstance(clearance, (int, float)) and math.isfinite(clearance) and clearance >= 0.0):
            raise ValueError(f"clearance={clearance!r} must be a finite number >= 0 [m]")
        if sight_clearance is None:
            sight_clearance = clearance
        if not (isinstance(sight_clearance, (int, float)) and math.isfinite(sight_clearance)
                and 0.0 <= sight_clearance <= clearance):
            raise ValueError(f"sight_clearance={sight_clearance!r} must be a finite number in [0, {clearance:g}] [m]")
        self.clearance = float(clearance)
        self.sight_clearance = float(sight_clearance)
        shapes: list[np.ndarray] = []
        nodes: list[np.ndarray] = []
        for shape in obstacles.shapes:
            if isinstance(shape, Polygon):
                inflated, convex = inflate_polygon(np.array(shape.vertices), self.clearance)
                pushed, _ = inflate_polygon(np.array(shape.vertices), self.clearance + NODE_OFFSET)
                if len(pushed) == len(inflated):  # the same corners: the nodes are the pushed convex ones
                    nodes.append(pushed[convex])
            elif isinstance(shape, Circle):
                inflated = inflate_circle(shape.center, shape.radius + self.clearance)
                nodes.append(inflate_circle(shape.center, shape.radius + self.clearance + NODE_OFFSET))
            else:  # pragma: no cover - the config only builds these two
                raise TypeError(f"unknown obstacle {shape!r}")
            shapes.append(inflated)
        counts = np.array([len(s) for s in shapes], dtype=np.int64)
        #: (n_vertices, 2) vertices of the inflated polygons [m]
        self.vertex = np.concatenate(shapes) if shapes else np.zeros((0, 2))
        #: (n_polygons + 1,) first vertex of each inflated polygon, then n_vertices
        self.polygon_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        #: (n_vertices,) inflated polygon of each edge
        self.edge_polygon = np.repeat(np.arange(len(shapes)), counts).astype(np.int64)
        local = np.arange(len(self.vertex)) - self.polygon_start[self.edge_polygon]
        self.next_vertex = (self.polygon_start[self.edge_polygon] + (local + 1) % counts[self.edge_polygon]).astype(
            np.int64)
        #: (n_vertices,) the previous vertex of the same inflated polygon (the edge ending at each vertex)
        self.prev_vertex = (self.polygon_start[self.edge_polygon] + (local - 1) % counts[self.edge_polygon]).astype(
            np.int64)
        #: the real (not inflated) map's kernel arrays: the observed waypoint's segment must not cross them
        self.real = tuple(np.ascontiguousarray(a) for a in obstacles.kernel_arrays())
        #: the map inflated by the sight clearance, ``(vertex, next_vertex, edge_polygon, polygon_start)``: a
        #: look-ahead point's segment must not cross it
        self.sight = _inflated_arrays(obstacles, self.sight_clearance)
        candidates = np.concatenate(nodes) if nodes else np.zeros((0, 2))
        keep = np.ones(len(candidates), dtype=bool)
        inside = np.zeros(len(shapes), dtype=np.bool_)
        for i, point in enumerate(candidates):
            _inside_mask(point[0], point[1], self.vertex, self.polygon_start, inside)
            keep[i] = not inside.any()
        #: (n_nodes, 2) the visibility graph's nodes [m]
        self.node = np.ascontiguousarray(candidates[keep])
        n = len(self.node)
        none = np.zeros(len(shapes), dtype=np.bool_)
        #: (n_nodes, n_nodes) length of each sight line between nodes [m] (inf: blocked)
        self.adjacency = np.full((n, n), np.inf)
        for i in range(n):
            self.adjacency[i, i] = 0.0
            for k in range(i + 1, n):
                a, b = self.node[i], self.node[k]
                if not _sight_blocked(a[0], a[1], b[0], b[1], self.vertex, self.next_vertex, self.edge_polygon,
                                      none, none):
                    self.adjacency[i, k] = self.adjacency[k, i] = float(np.hypot(*(a - b)))

    @property
    def n_nodes(self) -> int:
        """Nodes of the visibility graph."""
        return len(self.node)

    def goal_distances(self, goal: np.ndarray) -> np.ndarray:
        """(n_nodes,) shortest distance from each node to ``goal`` (2,) [m]; inf where there is no path."""
        out = np.empty(self.n_nodes)
        _goal_distances(float(goal[0]), float(goal[1]), self.node, self.adjacency, self.vertex, self.next_vertex,
                        self.prev_vertex, self.edge_polygon, self.polygon_start, self.real, out)
        return out

    def free_point(self, point: np.ndarray) -> np.ndarray:
        """(2,) the point a robot (or goal) at ``point`` plans from: ``point`` itself outside the inflated shapes,
        else the nearest point outside them whose segment from ``point`` crosses no real obstacle [m]."""
        x, y = _free_point(float(point[0]), float(point[1]), self.vertex, self.next_vertex, self.prev_vertex,
                           self.polygon_start, self.real)
        return np.array([x, y])

    def plan(self, position: np.ndarray, goal: np.ndarray, node_distance: np.ndarray,
             look_ahead: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The next waypoint of each robot, and its look-ahead point.

        :param position: (m, 2) positions [m]
        :param goal: (m, 2) goals [m]
        :param node_distance: (m, n_nodes) each goal's :meth:`goal_distances`
        :param look_ahead: arc length along the path of the look-ahead point [m]; 0: none (zeros)
        :return: ``(waypoint, path_distance, goal_distance, ahead)``: (m, 2) [m], (m,) the length of the shortest
            path (inf: none found on the inflated map), (m,) the straight distance to the goal [m] and (m, 2) the
            look-ahead points [m] (see the module docstring)
        """
        position = np.ascontiguousarray(position, dtype=np.float64)
        waypoint = np.empty_like(position)
        ahead = np.zeros_like(position)
        path_distance = np.empty(len(position))
        goal_distance = np.empty(len(position))
        _waypoints(position, np.ascontiguousarray(goal, dtype=np.float64),
                   np.ascontiguousarray(node_distance, dtype=np.float64), self.node, self.adjacency, self.vertex,
                   self.next_vertex, self.prev_vertex, self.edge_polygon, self.polygon_start, self.real, self.sight,
                   float(look_ahead), waypoint, path_distance, goal_distance, ahead)
        return waypoint, path_distance, goal_distance, ahead

    def waypoints(self, position: np.ndarray, goal: np.ndarray,
                  node_distance: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The next waypoint of each robot (:meth:`plan` without the look-ahead point).

        :param position: (m, 2) positions [m]
        :param goal: (m, 2) goals [m]
        :param node_distance: (m, n_nodes) each goal's :meth:`goal_distances`
        :return: ``(waypoint, path_distance, goal_distance)``: (m, 2) [m], (m,) the length of the shortest path
            (inf: none found on the inflated map) and (m,) the straight distance to the goal [m]
        """
        waypoint, path_distance, goal_distance, _ = self.plan(position, goal, node_distance)
        return waypoint, path_distance, goal_distance

    def path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The shortest path from ``start`` to ``goal`` as a polyline (k, 2) [m], both ends included (through the
        free points of a start or goal inside an inflated shape).

        :raises ValueError: when the inflated map has no path between them
        """
        start = np.asarray(start, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64)
        distances = self.goal_distances(goal)
        _, length, _ = self.waypoints(start[None], goal[None], distances[None])
        if not math.isfinite(length[0]):
            raise ValueError(f"no path from {list(start)} to {goal.tolist()} on the map inflated by "
                             f"{self.clearance:g} m")
        q, f = self.free_point(start), self.free_point(goal)
        tail = 0.0 if np.array_equal(f, goal) else float(math.sqrt((f[0] - goal[0]) ** 2 + (f[1] - goal[1]) ** 2))
        points = [start] + ([] if np.array_equal(q, start) else [q])
        none = np.zeros(len(self.polygon_start) - 1, dtype=np.bool_)
        if _sight_blocked(q[0], q[1], f[0], f[1], self.vertex, self.next_vertex, self.edge_polygon, none, none):
            total = np.hypot(*(self.node - q).T) + distances
            i = next(int(i) for i in np.argsort(total)
                     if not _sight_blocked(q[0], q[1], *self.node[i], self.vertex, self.next_vertex,
                                           self.edge_polygon, none, none))
            while i >= 0:
                points.append(self.node[i])
                i = _next_hop(i, distances, self.node, self.adjacency, f[0], f[1], tail)
        points.append(f)
        if tail > 0.0:
            points.append(goal)
        return np.array(points)
