"""Static obstacles: polygons (walls, boxes) and circles (pillars), and the geometry on them.

Shapes are frozen, validated dataclasses that configs hold (``MultiCrowdNavConfig.obstacles``):

* :class:`Polygon`: a simple polygon given by its vertices, stored counter-clockwise (the interior on the left
  of every edge, RVO2's convention for obstacles that agents stay outside of). A wall is a thin polygon:
  :func:`wall` builds one from its centre line and thickness, :func:`box` an axis-aligned rectangle.
* :class:`Circle`: a disc (a pillar).

The engine turns the shapes of a scene into an :class:`ObstacleMap`, named arrays shared by every copy of a
batch (the obstacles are static), on which the numba kernels below measure clearances, nearest points and lines
of sight. :class:`FreeSpace` is a coarse occupancy grid of the map with its connected components, used to spawn
entities only where a path to their goal exists.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

#: smallest polygon area and circle radius accepted [m^2], [m]
_MIN_AREA = 1e-6
_MIN_RADIUS = 1e-3
#: largest coordinate accepted [m]
_MAX_COORDINATE = 1e4


def _finite_point(name: str, value: Any) -> tuple[float, float]:
    if not isinstance(value, (tuple, list, np.ndarray)) or len(value) != 2:
        raise ValueError(f"{name}={value!r} must be a point (x, y) [m]")
    out = []
    for axis, v in zip("xy", value, strict=True):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
            raise ValueError(f"{name}={value!r} must be a point (x, y) of real numbers [m]")
        if not math.isfinite(float(v)) or abs(float(v)) > _MAX_COORDINATE:
            raise ValueError(
                f"{name}={value!r} is out of range ({axis}); allowed: finite coordinates in [-{_MAX_COORDINATE:g}, "
                f"{_MAX_COORDINATE:g}] m"
            )
        out.append(float(v))
    return out[0], out[1]


def _signed_area(vertices: Sequence[tuple[float, float]]) -> float:
    x = np.array([v[0] for v in vertices])
    y = np.array([v[1] for v in vertices])
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _segments_intersect(a: tuple, b: tuple, c: tuple, d: tuple) -> bool:
    """Closed segments ``ab`` and ``cd`` share a point (collinear overlaps included)."""
    d1, d2, d3, d4 = _cross(c, d, a), _cross(c, d, b), _cross(a, b, c), _cross(a, b, d)
    if ((d1 > 0) != (d2 > 0)) and d1 != 0 and d2 != 0 and ((d3 > 0) != (d4 > 0)) and d3 != 0 and d4 != 0:
        return True

    def on(p: tuple, q: tuple, r: tuple) -> bool:  # r on segment pq, given collinear
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(p[1], q[1])

    return (d1 == 0 and on(c, d, a)) or (d2 == 0 and on(c, d, b)) or (d3 == 0 and on(a, b, c)) or (
        d4 == 0 and on(a, b, d)
    )


@dataclass(frozen=True, kw_only=True)
class Polygon:
    """A simple polygon obstacle.

    :param vertices: at least 3 points (x, y) [m], in either orientation; stored counter-clockwise. The polygon
        must have an area of at least 1e-6 m^2, and no edge may touch another except its neighbours at their
        shared vertex (no self-intersection, no repeated vertex).
    """

    vertices: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        value = self.vertices
        if not isinstance(value, (tuple, list)) or len(value) < 3:
            raise ValueError(f"vertices={value!r} must be a sequence of at least 3 points (x, y) [m]")
        points = [_finite_point(f"vertices[{i}]", v) for i, v in enumerate(value)]
        area = _signed_area(points)
        if abs(area) < _MIN_AREA:
            raise ValueError(f"vertices={value!r} span an area of {abs(area):.3g} m^2; allowed: at least {_MIN_AREA:g}")
        n = len(points)
        for i in range(n):
            for k in range(i + 1, n):
                if points[i] == points[k]:
                    raise ValueError(f"vertices={value!r} repeat the point {points[i]} (vertices {i} and {k})")
        for i in range(n):
            for k in range(i + 1, n):
                if k == i + 1 or (i == 0 and k == n - 1):
                    continue
                if _segments_intersect(points[i], points[(i + 1) % n], points[k], points[(k + 1) % n]):
                    raise ValueError(
                        f"vertices={value!r} are not a simple polygon: edge {i} crosses edge {k}; allowed: a polygon "
                        "whose edges meet only at shared vertices"
                    )
        if area < 0:
            points.reverse()
        object.__setattr__(self, "vertices", tuple(points))

    @property
    def area(self) -> float:
        """Area [m^2]."""
        return _signed_area(self.vertices)


@dataclass(frozen=True, kw_only=True)
class Circle:
    """A disc obstacle (a pillar).

    :param center: centre (x, y) [m]
    :param radius: radius [m], at least 1e-3
    """

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _finite_point("center", self.center))
        r = self.radius
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r) or not (
            _MIN_RADIUS <= r <= _MAX_COORDINATE
        ):
            raise ValueError(f"radius={r!r} is out of range; allowed: real numbers in [{_MIN_RADIUS:g}, "
                             f"{_MAX_COORDINATE:g}] m")
        object.__setattr__(self, "radius", float(r))


Obstacle = Polygon | Circle


def wall(start: Sequence[float], end: Sequence[float], thickness: float = 0.2) -> Polygon:
    """A straight wall: the rectangle of width ``thickness`` [m] around the segment ``start``-``end`` [m]."""
    a = np.array(_finite_point("start", start))
    b = np.array(_finite_point("end", end))
    if isinstance(thickness, bool) or not isinstance(thickness, (int, float)) or not (
        math.isfinite(thickness) and thickness > 0
    ):
        raise ValueError(f"thickness={thickness!r} is out of range; allowed: real numbers > 0 [m]")
    length = float(np.hypot(*(b - a)))
    if length <= 0:
        raise ValueError(f"start={tuple(a)} and end={tuple(b)} must differ: a wall needs a length")
    normal = np.array([-(b - a)[1], (b - a)[0]]) / length * (0.5 * thickness)
    return Polygon(vertices=tuple(map(tuple, (a - normal, b - normal, b + normal, a + normal))))


def box(center: Sequence[float], size: Sequence[float]) -> Polygon:
    """An axis-aligned rectangle of ``size`` (width, height) [m] centred on ``center`` [m]."""
    cx, cy = _finite_point("center", center)
    w, h = _finite_point("size", size)
    if w <= 0 or h <= 0:
        raise ValueError(f"size={tuple(size)!r} must be positive (width, height) [m]")
    return Polygon(vertices=((cx - w / 2, cy - h / 2), (cx + w / 2, cy - h / 2), (cx + w / 2, cy + h / 2),
                             (cx - w / 2, cy + h / 2)))


#: the keys of each obstacle mapping accepted in configs (YAML)
OBSTACLE_KEYS = {"polygon": ("vertices",), "circle": ("center", "radius"), "wall": ("start", "end", "thickness")}


def obstacle_from_value(value: Any, name: str = "obstacle") -> Obstacle:
    """An obstacle from a :class:`Polygon`, a :class:`Circle` or a mapping: ``{vertices: [[x, y], ...]}``,
    ``{center: [x, y], radius: r}`` or ``{start: [x, y], end: [x, y], thickness: t}`` (a :func:`wall`).

    :raises ValueError: naming ``name`` and what is allowed
    """
    if isinstance(value, (Polygon, Circle)):
        return value
    if not isinstance(value, Mapping):
        raise ValueError(f"{name}={value!r} must be a Polygon, a Circle or a mapping with the keys of one of "
                         f"{OBSTACLE_KEYS}")
    keys = set(value)
    try:
        if keys == {"vertices"}:
            return Polygon(vertices=value["vertices"])
        if keys == {"center", "radius"}:
            return Circle(center=value["center"], radius=value["radius"])
        if keys in ({"start", "end"}, {"start", "end", "thickness"}):
            return wall(value["start"], value["end"], value.get("thickness", 0.2))
    except ValueError as error:
        raise ValueError(f"{name}: {error}") from None
    raise ValueError(f"{name}={dict(value)!r} has the keys {sorted(keys)}; allowed: the keys of one of {OBSTACLE_KEYS}")


def obstacles_from_value(value: Any, name: str = "obstacles") -> tuple[Obstacle, ...]:
    """A tuple of obstacles from a sequence of obstacles or mappings (see :func:`obstacle_from_value`)."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (tuple, list)):
        raise ValueError(f"{name}={value!r} must be a list of obstacles (polygons, circles or walls)")
    return tuple(obstacle_from_value(v, f"{name}[{i}]") for i, v in enumerate(value))


class ObstacleArrays(NamedTuple):
    """The arrays of an :class:`ObstacleMap` that the numba kernels read, as one argument (named inside the
    kernels; from Python they get the plain tuple :meth:`ObstacleMap.kernel_arrays`).

    :param vertex: (n_vertices, 2) float64 polygon vertices [m], counter-clockwise, polygons concatenated
    :param next_vertex: (n_vertices,) int64 next vertex of the same polygon; edge ``e`` runs from ``vertex[e]``
        to ``vertex[next_vertex[e]]``
    :param polygon_start: (n_polygons + 1,) int64 first vertex of each polygon, then n_vertices
    :param circle_center: (n_circles, 2) float64 circle centres [m]
    :param circle_radius: (n_circles,) float64 circle radii [m]
    """

    vertex: np.ndarray
    next_vertex: np.ndarray
    polygon_start: np.ndarray
    circle_center: np.ndarray
    circle_radius: np.ndarray


class ObstacleMap:
    """The obstacles of a scene as named arrays (the same in every copy).

    Polygon vertices are stored counter-clockwise and concatenated; edge ``e`` runs from ``vertex[e]`` to
    ``vertex[next_vertex[e]]``, so there is one edge per vertex.

    :param shapes: the scene's polygons and circles
    """

    def __init__(self, shapes: Sequence[Obstacle] = ()) -> None:
        self.shapes = tuple(shapes)
        polygons = [s for s in self.shapes if isinstance(s, Polygon)]
        circles = [s for s in self.shapes if isinstance(s, Circle)]
        #: (n_vertices, 2) polygon vertices [m]
        self.vertex = np.zeros((0, 2))
        #: (n_vertices,) index of the next (counter-clockwise) vertex of the same polygon
        self.next_vertex = np.zeros(0, dtype=np.int64)
        #: (n_vertices,) index of the previous vertex of the same polygon
        self.prev_vertex = np.zeros(0, dtype=np.int64)
        #: (n_vertices,) polygon of each vertex (index among the polygons)
        self.polygon = np.zeros(0, dtype=np.int64)
        #: (n_polygons + 1,) first vertex of each polygon, then n_vertices
        self.polygon_start = np.zeros(1, dtype=np.int64)
        if polygons:
            counts = np.array([len(p.vertices) for p in polygons])
            self.vertex = np.array([v for p in polygons for v in p.vertices], dtype=np.float64)
            self.polygon_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            self.polygon = np.repeat(np.arange(len(polygons)), counts).astype(np.int64)
            local = np.arange(len(self.vertex)) - self.polygon_start[self.polygon]
            self.next_vertex = (self.polygon_start[self.polygon] + (local + 1) % counts[self.polygon]).astype(np.int64)
            self.prev_vertex = (self.polygon_start[self.polygon] + (local - 1) % counts[self.polygon]).astype(np.int64)
        edge = self.vertex[self.next_vertex] - self.vertex
        #: (n_vertices, 2) unit direction of each edge
        self.direction = edge / np.maximum(np.hypot(edge[:, 0], edge[:, 1]), 1e-300)[:, None]
        #: (n_vertices,) bool, the interior angle at the vertex is at most 180 degrees (RVO2's ``isConvex``)
        self.convex = _left_of(self.vertex[self.prev_vertex], self.vertex, self.vertex[self.next_vertex]) >= 0.0
        #: (n_circles, 2) circle centres [m]
        self.circle_center = np.array([c.center for c in circles], dtype=np.float64).reshape(-1, 2)
        #: (n_circles,) circle radii [m]
        self.circle_radius = np.array([c.radius for c in circles], dtype=np.float64)

    @property
    def n_vertices(self) -> int:
        """Polygon vertices (= edges) in the scene."""
        return len(self.vertex)

    @property
    def n_polygons(self) -> int:
        return len(self.polygon_start) - 1

    @property
    def n_circles(self) -> int:
        return len(self.circle_radius)

    @property
    def empty(self) -> bool:
        """No obstacle at all (the engine then skips every obstacle kernel)."""
        return self.n_vertices == 0 and self.n_circles == 0

    def __len__(self) -> int:
        return len(self.shapes)

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """``(vertex, next_vertex, polygon_start, circle_center, circle_radius)``, the arrays the kernels take, in
        the order of :class:`ObstacleArrays` (a plain tuple: numba types it faster)."""
        return self.vertex, self.next_vertex, self.polygon_start, self.circle_center, self.circle_radius

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance from points to the nearest obstacle surface [m]: negative inside an obstacle.

        :param points: (..., 2) points [m]
        :return: (...) distances [m]; +inf without obstacles
        """
        points = np.asarray(points, dtype=np.float64)
        flat = np.ascontiguousarray(points.reshape(-1, 2))
        out = np.empty(len(flat))
        _clearance(flat, *self.kernel_arrays(), out)
        return out.reshape(points.shape[:-1])

    def blocked(self, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """Whether the open segments ``start``-``end`` cross an obstacle (line of sight is blocked).

        :param start: (..., 2) points [m]
        :param end: (..., 2) points [m], broadcast against ``start``
        :return: (...) bool
        """
        start, end = np.broadcast_arrays(np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64))
        shape = start.shape[:-1]
        a = np.ascontiguousarray(start.reshape(-1, 2))
        b = np.ascontiguousarray(end.reshape(-1, 2))
        out = np.empty(len(a), dtype=np.bool_)
        for m in range(len(a)):
            out[m] = segment_blocked(a[m, 0], a[m, 1], b[m, 0], b[m, 1], *self.kernel_arrays())
        return out.reshape(shape)

    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of every obstacle [m] (zeros without obstacles)."""
        if self.empty:
            return 0.0, 0.0, 0.0, 0.0
        lows = [self.vertex.min(axis=0)] if self.n_vertices else []
        highs = [self.vertex.max(axis=0)] if self.n_vertices else []
        if self.n_circles:
            lows.append((self.circle_center - self.circle_radius[:, None]).min(axis=0))
            highs.append((self.circle_center + self.circle_radius[:, None]).max(axis=0))
        low = np.min(lows, axis=0)
        high = np.max(highs, axis=0)
        return float(low[0]), float(low[1]), float(high[0]), float(high[1])


def _left_of(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``det(a - c, b - a)``: positive when ``c`` is left of the line ``a -> b`` (RVO2's ``leftOf``)."""
    return (a[..., 0] - c[..., 0]) * (b[..., 1] - a[..., 1]) - (a[..., 1] - c[..., 1]) * (b[..., 0] - a[..., 0])


#: the map of a scene without obstacles, for callers given None (shared: never modify it)
NO_OBSTACLES = ObstacleMap()


def check_obstacle_map(obstacles: ObstacleMap | None) -> ObstacleMap:
    """The ``obstacles`` argument of a public function, checked: the map itself, or :data:`NO_OBSTACLES` for None
    (the kernels take the arrays of either; an empty map's obstacle loops run zero times).

    :param obstacles: static obstacles, or None
    :return: a map, empty for None
    :raises ValueError: when ``obstacles`` is neither an :class:`ObstacleMap` nor None
    """
    if obstacles is None:
        return NO_OBSTACLES
    if not isinstance(obstacles, ObstacleMap):
        raise ValueError(f"obstacles={obstacles!r} is not allowed; expected an ObstacleMap or None")
    return obstacles


# ------------------------------------------------------------------------------------------------ kernels
@numba.njit(cache=True, inline="always")
def closest_on_segment(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> tuple[float, float]:
    """The point of the segment ``a``-``b`` nearest to ``p`` [m]."""
    ex = bx - ax
    ey = by - ay
    length_sq = ex * ex + ey * ey
    t = 0.0 if length_sq == 0.0 else ((px - ax) * ex + (py - ay) * ey) / length_sq
    t = min(max(t, 0.0), 1.0)
    return ax + t * ex, ay + t * ey


@numba.njit(cache=True)
def inside_polygon(px: float, py: float, vertex: np.ndarray, start: int, stop: int) -> bool:
    """Crossing-number test of ``p`` against the polygon of vertices ``start .. stop - 1``."""
    inside = False
    k = stop - 1
    for i in range(start, stop):
        xi, yi = vertex[i, 0], vertex[i, 1]
        xk, yk = vertex[k, 0], vertex[k, 1]
        if (yi > py) != (yk > py) and px < (xk - xi) * (py - yi) / (yk - yi) + xi:
            inside = not inside
        k = i
    return inside


@numba.njit(cache=True)
def point_clearance(
    px: float,
    py: float,
    vertex: np.ndarray,
    next_vertex: np.ndarray,
    polygon_start: np.ndarray,
    circle_center: np.ndarray,
    circle_radius: np.ndarray,
) -> float:
    """Signed distance from ``p`` to the nearest obstacle surface [m] (negative inside; +inf without any)."""
    best = np.inf
    for p in range(polygon_start.shape[0] - 1):
        near = np.inf
        for e in range(polygon_start[p], polygon_start[p + 1]):
            n = next_vertex[e]
            qx, qy = closest_on_segment(px, py, vertex[e, 0], vertex[e, 1], vertex[n, 0], vertex[n, 1])
            d = math.sqrt((px - qx) ** 2 + (py - qy) ** 2)
            near = min(near, d)
        if inside_polygon(px, py, vertex, polygon_start[p], polygon_start[p + 1]):
            near = -near
        best = min(best, near)
    for c in range(circle_radius.shape[0]):
        d = math.sqrt((px - circle_center[c, 0]) ** 2 + (py - circle_center[c, 1]) ** 2) - circle_radius[c]
        best = min(best, d)
    return best


@numba.njit(cache=True)
def _clearance(
    points: np.ndarray,
    vertex: np.ndarray,
    next_vertex: np.ndarray,
    polygon_start: np.ndarray,
    circle_center: np.ndarray,
    circle_radius: np.ndarray,
    out: np.ndarray,
) -> None:
    for m in range(points.shape[0]):
        out[m] = point_clearance(points[m, 0], points[m, 1], vertex, next_vertex, polygon_start, circle_center,
                                 circle_radius)


@numba.njit(cache=True, inline="always")
def orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@numba.njit(cache=True, inline="always")
def crosses_edge(ax: float, ay: float, bx: float, by: float, vertex: np.ndarray, next_vertex: np.ndarray,
                  e: int) -> bool:
    """True when the segment ``a``-``b`` properly crosses polygon edge ``e`` (from ``vertex[e]`` to
    ``vertex[next_vertex[e]]``): each segment's ends lie strictly on the two sides of the other's line, so touching
    at an end point or through a vertex does not count.

    Inlined (IR-level) in the loops over the edges: as a call, its array arguments would cost more than the test.
    """
    n = next_vertex[e]
    cx, cy, dx, dy = vertex[e, 0], vertex[e, 1], vertex[n, 0], vertex[n, 1]
    d1 = orient(cx, cy, dx, dy, ax, ay)
    d2 = orient(cx, cy, dx, dy, bx, by)
    if d1 * d2 >= 0.0:
        return False
    d3 = orient(ax, ay, bx, by, cx, cy)
    d4 = orient(ax, ay, bx, by, dx, dy)
    return d3 * d4 < 0.0


@numba.njit(cache=True)
def segment_blocked(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    vertex: np.ndarray,
    next_vertex: np.ndarray,
    polygon_start: np.ndarray,
    circle_center: np.ndarray,
    circle_radius: np.ndarray,
) -> bool:
    """True when the segment ``a``-``b`` properly crosses a polygon edge or passes through a circle.

    Touching an edge at an end point or grazing a vertex does not block, so a sight line ending on an obstacle's
    boundary (an obstacle node) is blocked only by the obstacles in front of it.
    """
    for e in range(vertex.shape[0]):
        if crosses_edge(ax, ay, bx, by, vertex, next_vertex, e):
            return True
    for c in range(circle_radius.shape[0]):
        qx, qy = closest_on_segment(circle_center[c, 0], circle_center[c, 1], ax, ay, bx, by)
        gap_sq = (qx - circle_center[c, 0]) ** 2 + (qy - circle_center[c, 1]) ** 2
        if gap_sq < circle_radius[c] * circle_radius[c] * (1.0 - 1e-9):
            return True
    return False


# ------------------------------------------------------------------------------------------------ free space
class FreeSpace:
    """A coarse occupancy grid of an :class:`ObstacleMap` for discs of one radius, with its connected components.

    A cell is free when its centre keeps ``clearance`` from every obstacle. Two points are :meth:`connected` when
    their cells are free and in the same 4-connected component, so a start and a goal drawn in different rooms of a
    closed wall are rejected, while any scene without obstacles is one component.

    :param obstacles: the scene's obstacles
    :param clearance: the disc radius plus any margin [m]
    :param bounds: ``(x_min, y_min, x_max, y_max)`` of the area to grid [m]; points outside it count as free and
        connected to the grid's border component
    :param cell: grid cell size [m]
    """

    def __init__(self, obstacles: ObstacleMap, clearance: float, bounds: tuple[float, float, float, float],
                 cell: float = 0.2) -> None:
        self.obstacles = obstacles
        self.clearance = float(clearance)
        self.cell = float(cell)
        x0, y0, x1, y1 = bounds
        self.origin = np.array([x0, y0], dtype=np.float64)
        self.shape = (max(1, int(math.ceil((x1 - x0) / cell))), max(1, int(math.ceil((y1 - y0) / cell))))
        ix, iy = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        centres = self.origin + (np.stack([ix, iy], axis=-1) + 0.5) * cell
        #: (nx, ny) bool, free cells
        self.free = obstacles.clearance(centres) >= self.clearance
        #: (nx, ny) int64 component label of each free cell (-1 on occupied cells)
        self.labels = label_components(self.free)
        border = np.concatenate([self.labels[0], self.labels[-1], self.labels[:, 0], self.labels[:, -1]])
        border = border[border >= 0]
        self._outside = int(np.bincount(border).argmax()) if border.size else -1

    def label(self, point: np.ndarray) -> int:
        """Component of ``point`` (-1: in an occupied cell; points outside the grid: the border component)."""
        index = np.floor((np.asarray(point, dtype=np.float64) - self.origin) / self.cell).astype(np.int64)
        if index[0] < 0 or index[1] < 0 or index[0] >= self.shape[0] or index[1] >= self.shape[1]:
            return self._outside
        return int(self.labels[index[0], index[1]])

    def connected(self, start: np.ndarray, goal: np.ndarray) -> bool:
        """Whether a disc can travel from ``start`` to ``goal`` on the grid (both free and in one component)."""
        a = self.label(start)
        return a >= 0 and a == self.label(goal)


@numba.njit(cache=True)
def label_components(free: np.ndarray) -> np.ndarray:
    nx, ny = free.shape
    labels = np.full((nx, ny), -1, dtype=np.int64)
    stack = np.empty((nx * ny, 2), dtype=np.int64)
    n_labels = 0
    for sx in range(nx):
        for sy in range(ny):
            if not free[sx, sy] or labels[sx, sy] >= 0:
                continue
            labels[sx, sy] = n_labels
            top = 0
            stack[0, 0] = sx
            stack[0, 1] = sy
            top = 1
            while top > 0:
                top -= 1
                x = stack[top, 0]
                y = stack[top, 1]
                for step in range(4):
                    u = x + (1 if step == 0 else -1 if step == 1 else 0)
                    v = y + (1 if step == 2 else -1 if step == 3 else 0)
                    if 0 <= u < nx and 0 <= v < ny and free[u, v] and labels[u, v] < 0:
                        labels[u, v] = n_labels
                        stack[top, 0] = u
                        stack[top, 1] = v
                        top += 1
            n_labels += 1
    return labels


# the old private names, kept for code that still imports them
_orient = orient
_crosses_edge = crosses_edge
_segment_blocked = segment_blocked
_label_components = label_components
