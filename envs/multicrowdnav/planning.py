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

A sight line from a point inside an inflated shape (a robot closer to a wall than ``c``, which is allowed) ignores
the shapes that contain the point, so that the robot can still plan its way out; the same holds for a goal.

Without obstacles the planner is never built: the waypoint is the goal and every episode is unchanged.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .obstacles import Circle, ObstacleMap, Polygon, _crosses_edge, inside_polygon

#: sides of the octagon that stands for an inflated circle, and the widest arc piece of an inflated corner [rad]
_CIRCLE_SIDES = 8
_ARC_PIECE = math.pi / 4.0
#: how far the graph's nodes sit outside the inflated shapes [m]: a robot that comes within about this of a node
#: already sees past it (the next node, or its goal), so that it never has to hit a node exactly
NODE_OFFSET = 0.05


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
def _goal_distances(
    gx: float, gy: float, node: np.ndarray, adjacency: np.ndarray, vertex: np.ndarray,
    next_vertex: np.ndarray, edge_polygon: np.ndarray, polygon_start: np.ndarray, out: np.ndarray,
) -> None:
    """Shortest distance from every node to the goal ``g`` over the visibility graph (inf: unreachable)."""
    n_nodes = node.shape[0]
    n_polygons = polygon_start.shape[0] - 1
    skip_goal = np.zeros(n_polygons, dtype=np.bool_)
    _inside_mask(gx, gy, vertex, polygon_start, skip_goal)
    skip_node = np.zeros(n_polygons, dtype=np.bool_)
    done = np.zeros(n_nodes, dtype=np.bool_)
    for i in range(n_nodes):
        if _sight_blocked(node[i, 0], node[i, 1], gx, gy, vertex, next_vertex, edge_polygon, skip_node, skip_goal):
            out[i] = np.inf
        else:
            out[i] = math.sqrt((node[i, 0] - gx) ** 2 + (node[i, 1] - gy) ** 2)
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
def _waypoints(
    position: np.ndarray, goal: np.ndarray, node_distance: np.ndarray, node: np.ndarray, vertex: np.ndarray,
    next_vertex: np.ndarray, edge_polygon: np.ndarray, polygon_start: np.ndarray, waypoint: np.ndarray,
    path_distance: np.ndarray, goal_distance: np.ndarray,
) -> None:
    """Waypoint, path distance and straight distance to the goal of every row (see the module docstring)."""
    n_polygons = polygon_start.shape[0] - 1
    skip_robot = np.zeros(n_polygons, dtype=np.bool_)
    skip_goal = np.zeros(n_polygons, dtype=np.bool_)
    none = np.zeros(n_polygons, dtype=np.bool_)
    n_nodes = node.shape[0]
    total = np.empty(n_nodes)
    for m in range(position.shape[0]):
        px, py = position[m, 0], position[m, 1]
        gx, gy = goal[m, 0], goal[m, 1]
        straight = math.sqrt((gx - px) ** 2 + (gy - py) ** 2)
        goal_distance[m] = straight
        _inside_mask(px, py, vertex, polygon_start, skip_robot)
        _inside_mask(gx, gy, vertex, polygon_start, skip_goal)
        if not _sight_blocked(px, py, gx, gy, vertex, next_vertex, edge_polygon, skip_robot, skip_goal):
            waypoint[m, 0] = gx
            waypoint[m, 1] = gy
            path_distance[m] = straight
            continue
        for i in range(n_nodes):
            total[i] = math.sqrt((node[i, 0] - px) ** 2 + (node[i, 1] - py) ** 2) + node_distance[m, i]
        order = np.argsort(total)
        found = False
        for i in order:
            if total[i] == np.inf:
                break
            if not _sight_blocked(px, py, node[i, 0], node[i, 1], vertex, next_vertex, edge_polygon, skip_robot,
                                  none):
                waypoint[m, 0] = node[i, 0]
                waypoint[m, 1] = node[i, 1]
                path_distance[m] = total[i]
                found = True
                break
        if not found:  # no path on the inflated map: head for the goal (the caller decides what that means)
            waypoint[m, 0] = gx
            waypoint[m, 1] = gy
            path_distance[m] = np.inf


class WaypointPlanner:
    """The visibility graph of a static map inflated by ``clearance`` (see the module docstring).

    :param obstacles: the scene's static obstacles
    :param clearance: the robot's radius plus a margin [m]
    """

    def __init__(self, obstacles: ObstacleMap, clearance: float) -> None:
        if not (isinstance(clearance, (int, float)) and math.isfinite(clearance) and clearance >= 0.0):
            raise ValueError(f"clearance={clearance!r} must be a finite number >= 0 [m]")
        self.clearance = float(clearance)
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
        _goal_distances(float(goal[0]), float(goal[1]), self.node, self.adjacency, self.vertex,
                        self.next_vertex, self.edge_polygon, self.polygon_start, out)
        return out

    def waypoints(self, position: np.ndarray, goal: np.ndarray,
                  node_distance: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The next waypoint of each robot.

        :param position: (m, 2) positions [m]
        :param goal: (m, 2) goals [m]
        :param node_distance: (m, n_nodes) each goal's :meth:`goal_distances`
        :return: ``(waypoint, path_distance, goal_distance)``: (m, 2) [m], (m,) the length of the shortest path
            (inf: none found on the inflated map) and (m,) the straight distance to the goal [m]
        """
        position = np.ascontiguousarray(position, dtype=np.float64)
        waypoint = np.empty_like(position)
        path_distance = np.empty(len(position))
        goal_distance = np.empty(len(position))
        _waypoints(position, np.ascontiguousarray(goal, dtype=np.float64),
                   np.ascontiguousarray(node_distance, dtype=np.float64), self.node, self.vertex, self.next_vertex,
                   self.edge_polygon, self.polygon_start, waypoint, path_distance, goal_distance)
        return waypoint, path_distance, goal_distance

    def path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The shortest path from ``start`` to ``goal`` as a polyline (k, 2) [m], both ends included.

        :raises ValueError: when the inflated map has no path between them
        """
        goal = np.asarray(goal, dtype=np.float64)
        distances = self.goal_distances(goal)
        waypoint, length, _ = self.waypoints(np.asarray(start, dtype=np.float64)[None], goal[None], distances[None])
        if not math.isfinite(length[0]):
            raise ValueError(f"no path from {list(start)} to {goal.tolist()} on the map inflated by "
                             f"{self.clearance:g} m")
        points = [np.asarray(start, dtype=np.float64), waypoint[0]]
        while not np.array_equal(points[-1], goal):
            i = int(np.flatnonzero((self.node == points[-1]).all(axis=1))[0])
            if abs(distances[i] - float(np.hypot(*(self.node[i] - goal)))) <= 1e-9:  # it sees the goal
                points.append(goal)
                continue
            through = self.adjacency[i] + distances
            through[i] = np.inf
            points.append(self.node[int(np.argmin(through))])
        return np.array(points)
