"""The ``random_obstacles`` scenario: a closed square room with random static obstacles.

As in CrowdNav_HEIGHT's random scenes (8-12 static obstacles among 5-9 humans, borders at +-4.5 m), the scene is a
room of inner side ``geometry.arena_size`` inside four walls, with ``geometry.n_obstacles`` boxes, round pillars and
wall segments in it. The layout is drawn from ``np.random.default_rng(geometry.layout_seed)`` when the scenario is
built, so it is a function of the config only: the engine, the classical robots' map
(``sb3_multisoc.baselines.classical.scene_obstacles``, which builds the scenario from the config) and the
renderer see the same map. A scene distribution draws a new ``layout_seed`` per episode.

Every layout keeps the room usable: an obstacle that overlaps another, cuts the free floor (the points that keep
a robot's ``radius + spawn_margin`` from every obstacle) into pieces, or leaves less than
``_MIN_FREE_FLOOR`` of the floor free is redrawn from the same generator. Robots and humans start and aim at uniform
points of the room, kept clear of the obstacles with a free-space path between them, by the machinery of
:mod:`multicrowdnav.scenarios` (:class:`~multicrowdnav.scenarios.zones.ZoneScenario` with one zone, the room).

This module was ``multicrowdnav.scenario_random``, a name that still imports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..obstacles import Circle, Obstacle, ObstacleMap, box, label_components, wall
from ..registry import register_scenario
from ..schema import int_field, pair_field, real_field
from ..world import ROBOT, World
from .base import FREE_CELL, SPAWN_BATCH, TRIES_WITH_OBSTACLES, SpawnArea, first_clear
from .zones import WallGeometry, Zone, ZoneScenario, walls_around

#: the kinds of obstacle a layout draws, each with probability 1/3
OBSTACLE_KINDS = ("box", "pillar", "wall")
#: draws of one obstacle before the layout is refused (a redraw is rare with the default sizes)
_LAYOUT_TRIES = 200
#: every layout leaves at least this fraction of the room's floor free for a robot's radius plus spawn_margin
_MIN_FREE_FLOOR = 0.3
#: the layout check's grid has at most this many cells along a side (larger rooms get coarser cells)
_LAYOUT_CELLS = 300


@dataclass(frozen=True, kw_only=True)
class RandomObstaclesGeometry(WallGeometry):
    """What ``random_obstacles`` reads of ``config.geometry`` [m].

    :param wall_thickness: thickness of the room's walls and of the random wall segments [m]
    :param arena_size: inner side of the closed square room [m]
    :param n_obstacles: number of random static obstacles (boxes, pillars, wall segments) in the room
    :param obstacle_size: (min, max) of each obstacle's size [m]: a box's sides, a pillar's diameter, a wall
        segment's length, each drawn uniformly in it
    :param layout_seed: seed of the obstacle layout; the layout is a deterministic function of the config, so the
        engine, the classical robots' map and the renderer see the same one
    """

    arena_size: float = real_field(10.0, 0.0, 1e3, low_inclusive=False)
    n_obstacles: int = int_field(8, 0, 50)
    obstacle_size: tuple[float, float] = pair_field((0.3, 1.5), 0.01, 1e3)
    layout_seed: int = int_field(0, 0)


def _label_count(free: np.ndarray) -> int:
    """Number of 4-connected components of the free cells of ``free`` (nx, ny)."""
    return int(label_components(free).max()) + 1


@register_scenario("random_obstacles")
class RandomObstacles(ZoneScenario):
    """A closed square room of inner side ``geometry.arena_size``, centred on the origin, with
    ``geometry.n_obstacles`` random obstacles: axis-aligned boxes (both sides), round pillars (the diameter) and wall
    segments of ``geometry.wall_thickness`` at a uniform angle (the length), each size uniform in
    ``geometry.obstacle_size``, each kind with probability 1/3, each fully inside the room.

    Robots and humans start and aim at uniform points of the room that keep ``radius + spawn_margin`` from the walls
    and obstacles, with a free-space path between start and goal, and the separation rules of the other scenarios;
    a robot's goal is at least :attr:`robot_travel` from its start. A human at its goal gets a new one anywhere in the
    room, a respawned robot a new start and goal.

    :param config: environment configuration
    :raises ValueError: naming the ``geometry`` field (or ``n_humans``, ``obstacles``) when the room cannot hold the
        obstacles or the entities
    """

    geometry_class = RandomObstaclesGeometry
    robot_routes = human_routes = (("room", "room"),)
    place_name = "room"

    def zones(self) -> dict[str, Zone]:
        h = 0.5 * self.config.geometry.arena_size
        return {"room": Zone((-h, -h), (h, h))}

    def next_zones(self, zone: str) -> tuple[str, ...]:
        return ("room",)

    # ------------------------------------------------------------------ checks
    @property
    def layout_clearance(self) -> float:
        """Clearance the layout keeps free [m]: a robot's ``radius + spawn_margin`` (the robots' spawn clearance).

        The layout depends on the geometry, the robots' radius and ``spawn_margin`` only, not on the counts or the
        humans, so ``R3H5`` and ``R3H10`` with any human policy share the map of a seed. Larger humans still get
        starts, goals and paths of their own size from the spawn checks."""
        return self.config.robot.radius + self.config.spawn_margin

    @property
    def robot_travel(self) -> float:
        """Shortest distance from a robot's start to its goal [m]: ``robot_min_travel``, at most half the room."""
        return min(self.config.robot_min_travel, 0.5 * self.config.geometry.arena_size)

    def floor_area(self) -> float:
        """The free floor a layout leaves on average [m^2]: the room's floor beyond :attr:`layout_clearance` of the
        walls, less what the obstacles block (:meth:`_mean_blocked_area`); at least ``_MIN_FREE_FLOOR`` of the room
        once :meth:`check_geometry` has passed. It depends on the config only, so the capacity check does too."""
        g = self.config.geometry
        c = self.layout_clearance
        return (g.arena_size - 2.0 * c) ** 2 - g.n_obstacles * self._mean_blocked_area(c)

    def check_geometry(self) -> None:
        """Refuse a room too small for a robot, obstacles larger than half the room, more obstacles than leave
        ``_MIN_FREE_FLOOR`` of the room free on average, and more entities than fill ``PACKING`` of the free floor
        (:meth:`floor_area`) with discs of ``radius + spawn_margin / 2`` (the largest radius), as the zone scenarios.

        :raises ValueError: naming ``geometry.arena_size``, ``geometry.obstacle_size``, ``geometry.n_obstacles`` or
            the count of robots or humans, and what is allowed
        """
        cfg, g = self.config, self.config.geometry
        c = self.layout_clearance
        # the empty room must leave _MIN_FREE_FLOOR free: (arena - 2 c)^2 >= _MIN_FREE_FLOOR * arena^2
        self._require("arena_size", g.arena_size, 2.0 * c / (1.0 - math.sqrt(_MIN_FREE_FLOOR)),
                      f"the floor beyond radius + spawn_margin = {c:g} m of the walls must be at least "
                      f"{_MIN_FREE_FLOOR:.0%} of the room")
        if g.obstacle_size[1] > 0.5 * g.arena_size:
            raise ValueError(f"geometry.obstacle_size={g.obstacle_size!r} is too large for scenario "
                             f"{cfg.scenario!r} in geometry.arena_size={g.arena_size!r}: an obstacle would cut the "
                             f"room; allowed: obstacle_size[1] <= arena_size / 2 = {0.5 * g.arena_size:.4g} m")
        spare = (g.arena_size - 2.0 * c) ** 2 - _MIN_FREE_FLOOR * g.arena_size ** 2
        blocked = self._mean_blocked_area(c)
        if g.n_obstacles * blocked > spare:
            most = int(spare // blocked)
            name, value = ("n_obstacles", g.n_obstacles) if most >= 1 else ("obstacle_size", g.obstacle_size)
            raise ValueError(
                f"geometry.{name}={value!r} is too much for scenario {cfg.scenario!r}: {g.n_obstacles} obstacles of "
                f"geometry.obstacle_size={g.obstacle_size!r} block about {g.n_obstacles * blocked:.3g} m^2 within "
                f"radius + spawn_margin = {c:g} m of them, and the room of geometry.arena_size={g.arena_size!r} has "
                f"{spare:.3g} m^2 to spare beyond {_MIN_FREE_FLOOR:.0%} free floor; allowed: n_obstacles <= "
                f"{max(most, 0)} with these sizes, smaller obstacles or a larger arena_size"
            )
        self._check_capacity(
            f"the {self.floor_area():.3g} m^2 of free floor that geometry.n_obstacles={g.n_obstacles} obstacles leave "
            f"on average in geometry.arena_size={g.arena_size!r}",
            "fewer obstacles or a larger arena_size",
        )

    def _mean_blocked_area(self, c: float) -> float:
        """Mean area [m^2] an obstacle of the layout takes from the free floor: its own, plus a band of ``c`` [m]
        around it (a box of sides ``a, b``: ``(a + 2c)(b + 2c) - (4 - pi) c^2``), over the three kinds and the
        uniform sizes of ``geometry.obstacle_size``."""
        g = self.config.geometry
        low, high = g.obstacle_size
        mean, mean_sq = 0.5 * (low + high), (low * low + low * high + high * high) / 3.0
        t = g.wall_thickness
        boxes = (mean + 2.0 * c) ** 2 - (4.0 - math.pi) * c * c
        pillars = math.pi * (0.25 * mean_sq + c * mean + c * c)
        walls = mean * (t + 2.0 * c) + math.pi * (c + 0.5 * t) ** 2
        return (boxes + pillars + walls) / 3.0

    def spawn_areas(self) -> tuple[SpawnArea, ...]:
        return tuple(SpawnArea(area.name, area.points, area.radius, "geometry.n_obstacles", area.reaches)
                     for area in super().spawn_areas())

    # ------------------------------------------------------------------ the layout
    def build_obstacles(self) -> tuple[Obstacle, ...]:
        """The four walls of the room, then the random obstacles (:attr:`layout`)."""
        g = self.config.geometry
        walls = walls_around(g.arena_size, g.arena_size, g.wall_thickness)
        #: the random obstacles, in the order drawn
        self.layout = self._draw_layout(walls)
        return walls + self.layout

    def _draw_layout(self, walls: tuple[Obstacle, ...]) -> tuple[Obstacle, ...]:
        """``geometry.n_obstacles`` obstacles drawn from ``default_rng(geometry.layout_seed)``, one after the other;
        a draw that overlaps a placed obstacle, cuts the free floor into pieces or leaves less than
        ``_MIN_FREE_FLOOR`` of it free is redrawn. Obstacle ``k`` depends only on the ones before it, so a layout with
        more obstacles extends the one with fewer.

        The checks run on a grid of the room (``FREE_CELL`` cells, at most ``_LAYOUT_CELLS`` a side): a cell is free
        when its centre keeps :attr:`layout_clearance` from every obstacle.

        :raises ValueError: naming ``obstacles`` when the extra shapes of ``config.obstacles`` already break those
            rules, or ``geometry.n_obstacles`` when an obstacle finds no place in ``_LAYOUT_TRIES`` draws
        """
        cfg, g = self.config, self.config.geometry
        h = 0.5 * g.arena_size
        cell = max(FREE_CELL, g.arena_size / _LAYOUT_CELLS)
        axis = -h + (np.arange(math.ceil(g.arena_size / cell)) + 0.5) * cell
        centres = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1)  # (n, n, 2) [m]
        need = self.layout_clearance
        min_free = _MIN_FREE_FLOOR * g.arena_size ** 2 / cell**2  # in cells
        # clearance of every cell from everything placed so far, and from the shapes a new one must not overlap
        clearance = ObstacleMap(walls + tuple(cfg.obstacles)).clearance(centres)
        solid = ObstacleMap(cfg.obstacles).clearance(centres)
        free = clearance >= need
        if cfg.obstacles and (np.count_nonzero(free) < min_free or _label_count(free) != 1):
            raise ValueError(
                f"obstacles={list(cfg.obstacles)!r} break the room of scenario {cfg.scenario!r}: they leave less than "
                f"{_MIN_FREE_FLOOR:.0%} of it free for radius + spawn_margin = {need:g} m, or cut it into pieces; "
                "allowed: extra obstacles that leave the room connected"
            )
        rng = np.random.default_rng(g.layout_seed)
        layout: list[Obstacle] = []
        for k in range(g.n_obstacles):
            for _ in range(_LAYOUT_TRIES):
                shape = self._draw_obstacle(rng)
                # only the cells within `need` of the shape can change: measure it on its bounding box and that band
                shape_map = ObstacleMap([shape])
                x0, y0, x1, y1 = shape_map.bounds()
                lo = np.clip(np.floor((np.array([x0, y0]) - need + h) / cell).astype(int), 0, len(axis))
                hi = np.clip(np.ceil((np.array([x1, y1]) + need + h) / cell).astype(int), 0, len(axis))
                window = (slice(lo[0], hi[0]), slice(lo[1], hi[1]))
                own = shape_map.clearance(centres[window])
                if np.any((own < 0.0) & (solid[window] < 0.0)):
                    continue  # overlaps a placed obstacle: two shapes would read as one
                merged = clearance.copy()
                merged[window] = np.minimum(merged[window], own)
                free = merged >= need
                if np.count_nonzero(free) >= min_free and _label_count(free) == 1:
                    layout.append(shape)
                    clearance = merged
                    solid[window] = np.minimum(solid[window], own)
                    break
            else:
                raise ValueError(
                    f"geometry.n_obstacles={g.n_obstacles} is too many for scenario {cfg.scenario!r} with "
                    f"geometry.layout_seed={g.layout_seed}: obstacle {k} found no place in {_LAYOUT_TRIES} draws that "
                    f"keeps the room connected with {_MIN_FREE_FLOOR:.0%} of it free for radius + spawn_margin = "
                    f"{need:g} m; allowed: fewer or smaller obstacles (geometry.obstacle_size), or a larger "
                    "geometry.arena_size"
                )
        return tuple(layout)

    def _draw_obstacle(self, rng: np.random.Generator) -> Obstacle:
        """One obstacle of a kind of :data:`OBSTACLE_KINDS`, its size uniform in ``geometry.obstacle_size``, at a
        uniform place that keeps it inside the room."""
        g = self.config.geometry
        low, high = g.obstacle_size
        h = 0.5 * g.arena_size
        kind = OBSTACLE_KINDS[int(rng.integers(len(OBSTACLE_KINDS)))]
        if kind == "box":
            size = rng.uniform(low, high, size=2)
            span = np.maximum(h - 0.5 * size, 0.0)
            return box(tuple(rng.uniform(-span, span)), tuple(size))
        if kind == "pillar":
            radius = 0.5 * float(rng.uniform(low, high))
            span = max(h - radius, 0.0)
            return Circle(center=tuple(rng.uniform(-span, span, size=2)), radius=radius)
        length = float(rng.uniform(low, high))
        angle = float(rng.uniform(0.0, math.pi))
        direction = np.array([math.cos(angle), math.sin(angle)])
        t = g.wall_thickness
        extent = 0.5 * (length * np.abs(direction) + t * np.abs(direction[::-1]))  # half the bounding box [m]
        centre = rng.uniform(-np.maximum(h - extent, 0.0), np.maximum(h - extent, 0.0))
        return wall(tuple(centre - 0.5 * length * direction), tuple(centre + 0.5 * length * direction), t)

    # ------------------------------------------------------------------ spawning
    def _place_robot(self, world: World, j: int, rng: np.random.Generator, placed: np.ndarray) -> None:
        """Robot ``j`` at a uniform start and goal of the room, :attr:`robot_travel` apart, the start clear of the
        placed starts and the goal of the placed robots' goals (as :meth:`ZoneScenario._place_on_route`, which the
        humans use).

        :raises RuntimeError: when ``TRIES_WITH_OBSTACLES`` candidates all fail (a scene too crowded)
        """
        cfg = self.config
        radius = float(world.radius[j])
        need = radius + cfg.spawn_margin
        low, high = self.zone["room"].bounds(need)
        space = self.free_space(radius)
        arrays = self.obstacles.kernel_arrays()
        placed_goals = placed & (world.kind == ROBOT)
        n_batches = TRIES_WITH_OBSTACLES // SPAWN_BATCH
        for _ in range(n_batches):
            u = rng.random((SPAWN_BATCH, 4))
            start = low + (high - low) * u[:, :2]
            goal = low + (high - low) * u[:, 2:]
            far = np.hypot(goal[:, 0] - start[:, 0], goal[:, 1] - start[:, 1]) >= self.robot_travel
            start, goal = start[far], goal[far]
            m = first_clear(
                start, goal, radius, need, cfg.spawn_margin, placed, world.position, placed_goals, world.goal,
                world.radius, True, *arrays, space.labels, float(space.origin[0]), float(space.origin[1]),
                float(space.cell), int(space._outside),
            )
            if m >= 0:
                world.position[j] = start[m]
                world.goal[j] = goal[m]
                return
        raise RuntimeError(
            f"could not place robot {j} of scenario {cfg.scenario!r} clear of the obstacles and of the others in "
            f"{n_batches * SPAWN_BATCH} draws: the scene is too crowded; use fewer robots or humans, a smaller "
            "spawn_margin, or more room (config.geometry)"
        )

