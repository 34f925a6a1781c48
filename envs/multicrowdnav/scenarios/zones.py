"""Scenarios whose starts and goals are drawn in named rectangles (zones) along routes, and what walled ones share.

:class:`ZoneScenario` draws a robot's or a human's route (a start zone and a goal zone), then a uniform point in
each zone, clear of the placed entities (and of the obstacles, with a path between them); ``corridor``,
``doorway``, ``intersection``, ``square_crossing`` and ``random_obstacles`` are zone scenarios. The walled ones
share :class:`WallGeometry` (``geometry.wall_thickness``), :class:`ZoneGeometry` (``geometry.zone_depth``),
:func:`walls_around` (a closed rectangle) and :class:`_EndToEnd` (a zone at either end of the scene).
"""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass

import numpy as np

from ..obstacles import Obstacle, ObstacleMap, box
from ..schema import real_field
from ..world import HUMAN, ROBOT, World
from .base import (
    PACKING,
    SPAWN_BATCH,
    TRIES_WITH_OBSTACLES,
    WIDENING_STEP,
    ScenarioConfig,
    ScenarioGeometry,
    SpawnArea,
    first_clear,
)
from .circle_crossing import CircleCrossing
from .reward import arrivals


@dataclass(frozen=True, kw_only=True)
class WallGeometry(ScenarioGeometry):
    """The geometry of a scenario with walls [m].

    :param wall_thickness: thickness of every wall [m]
    """

    wall_thickness: float = real_field(0.2, 0.0, 10.0, low_inclusive=False)


@dataclass(frozen=True, kw_only=True)
class ZoneGeometry(WallGeometry):
    """The geometry of a walled scenario with start and goal zones of one depth [m].

    :param zone_depth: depth of the start and goal zones [m]
    """

    zone_depth: float = real_field(3.0, 0.0, 1e3, low_inclusive=False)


@dataclass(frozen=True)
class Zone:
    """An axis-aligned rectangle where a :class:`ZoneScenario` draws starts or goals.

    When a crowded scene needs room, the zone grows along ``grow`` by the spread of the rejection sampling (up to
    ``max_grow``), as the circle's spawn noise does in :class:`CircleCrossing`.

    :param low: (x, y) lower corner [m]
    :param high: (x, y) upper corner [m]
    :param grow: (dx, dy) unit direction it grows in (towards the inside of the scene)
    :param max_grow: how far it may grow [m] (inf: without bound)
    """

    low: tuple[float, float]
    high: tuple[float, float]
    grow: tuple[float, float] = (0.0, 0.0)
    max_grow: float = 0.0

    def bounds(self, inset: float = 0.0, spread: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Corners (low, high) [m] after growing by ``spread`` and moving every side in by ``inset`` [m] (a side
        with no room left collapses onto the middle)."""
        step = np.array(self.grow) * min(spread, self.max_grow)
        low = np.array(self.low) + np.minimum(step, 0.0) + inset
        high = np.array(self.high) + np.maximum(step, 0.0) - inset
        middle = 0.5 * (low + high)
        return np.minimum(low, middle), np.maximum(high, middle)

    def sample(self, rng: np.random.Generator, inset: float = 0.0, spread: float = 0.0) -> np.ndarray:
        """A uniform point of :meth:`bounds` [m], shape (2,) (plain floats: it runs once per draw)."""
        step = min(spread, self.max_grow)
        out = np.empty(2)
        u = rng.random(2)
        for k in range(2):
            low = self.low[k] + min(self.grow[k] * step, 0.0) + inset
            high = self.high[k] + max(self.grow[k] * step, 0.0) - inset
            if low > high:
                low = high = 0.5 * (low + high)
            out[k] = low + (high - low) * u[k]
        return out

    def grid(self, inset: float = 0.0, n: int = 24) -> np.ndarray:
        """(n * n, 2) cell centres of an ``n`` x ``n`` grid over :meth:`bounds` [m] (for the checks)."""
        low, high = self.bounds(inset)
        axes = [low[k] + (np.arange(n) + 0.5) / n * (high[k] - low[k]) for k in range(2)]
        return np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 2)

    def distance(self, point: np.ndarray) -> float:
        """Distance from ``point`` to the rectangle [m] (0 inside)."""
        gap = np.maximum(np.maximum(np.array(self.low) - point, point - np.array(self.high)), 0.0)
        return float(np.hypot(gap[0], gap[1]))


class ZoneScenario(CircleCrossing):
    """A scenario whose starts and goals are drawn in named zones, along routes.

    A robot or human draws one of its routes, a ``(start zone, goal zone)`` pair (uniformly), then a uniform point
    in each zone, clear of the placed entities (and of the obstacles, with a path between them). A human at its goal
    gets a new one in one of :meth:`next_zones` of the zone it is in; a robot respawns along a new route. Subclasses
    give :meth:`zones`, :attr:`robot_routes`, :attr:`human_routes`, :meth:`next_zones`, their walls
    (:meth:`~Scenario.build_obstacles`) and :meth:`check_geometry`. ``robot_area``, ``robot_min_travel``,
    ``circle_radius``, ``spawn_noise`` and ``human.goal_noise`` do not apply.

    :param config: environment configuration
    """

    #: draw starts and goals ``radius + spawn_margin`` inside the zone's sides (zones bounded by walls)
    inset_zones = True
    #: routes as (start zone, goal zone) names
    robot_routes: tuple[tuple[str, str], ...] = ()
    human_routes: tuple[tuple[str, str], ...] = ()
    #: what the scene is called in messages
    place_name = "scene"

    def __init__(self, config: ScenarioConfig) -> None:
        self.config = config
        self.check_geometry()
        #: the named zones (:meth:`zones`)
        self.zone = self.zones()
        # the zones as arrays, for the batched draws: corners, growth, and the routes as zone indices
        names = list(self.zone)
        self._zone_low = np.array([self.zone[n].low for n in names], dtype=np.float64)
        self._zone_high = np.array([self.zone[n].high for n in names], dtype=np.float64)
        self._zone_grow = np.array([self.zone[n].grow for n in names], dtype=np.float64)
        self._zone_max_grow = np.array([self.zone[n].max_grow for n in names], dtype=np.float64)
        self._routes = {
            kind: np.array([[names.index(a), names.index(b)] for a, b in routes], dtype=np.int64).reshape(-1, 2)
            for kind, routes in ((ROBOT, self.robot_routes), (HUMAN, self.human_routes))
        }
        super().__init__(config)

    @abstractmethod
    def zones(self) -> dict[str, Zone]:
        """The zones, by name."""

    @abstractmethod
    def next_zones(self, zone: str) -> tuple[str, ...]:
        """The zones a human arriving at a goal in ``zone`` heads to next (one drawn uniformly)."""

    def floor_area(self) -> float:
        """Area inside the walls [m^2], for the check that the entities fit (:meth:`_check_capacity`, which only
        scenarios with walls call); unbounded without walls."""
        return math.inf

    def check_geometry(self) -> None:
        """Raise ``ValueError`` naming the geometry parameter that leaves no room for the entities."""

    # ------------------------------------------------------------------ checks
    @property
    def _largest_radius(self) -> float:
        """The largest entity radius of the scene [m]."""
        radius = self.config.robot.radius
        return max(radius, self.largest_human_radius) if self.config.n_humans else radius

    def _require(self, name: str, value: float, low: float, why: str) -> None:
        """Raise ``ValueError`` unless ``geometry.<name> = value`` is above ``low`` [m]."""
        if value > low:
            return
        raise ValueError(f"geometry.{name}={value!r} is too small for scenario {self.config.scenario!r}: {why}; "
                         f"allowed: > {low:.4g} m")

    def _require_fit(self, name: str, limit_text: str, limit: float, why: str) -> None:
        """Raise ``ValueError`` unless ``geometry.zone_depth`` is at most ``limit`` [m] (``limit_text`` names it)."""
        depth = self.config.geometry.zone_depth
        if depth <= limit:
            return
        value = getattr(self.config.geometry, name)
        raise ValueError(f"geometry.zone_depth={depth!r} does not fit in geometry.{name}={value!r} of scenario "
                         f"{self.config.scenario!r}: {why}; allowed: zone_depth <= {limit_text} = {limit:.4g} m "
                         f"(or a larger {name})")

    def _check_capacity(self, floor: str | None = None, remedy: str = "a larger geometry") -> None:
        """Refuse more entities than fill ``PACKING`` of the floor (a scene that full would spawn forever).

        :param floor: the error's words for the floor of :meth:`floor_area` (None: "<area> m^2 inside the walls")
        :param remedy: the error's words for what else makes room
        :raises ValueError: naming the count of robots or humans and what is allowed
        """
        cfg = self.config
        disc = math.pi * (self._largest_radius + 0.5 * cfg.spawn_margin) ** 2
        capacity = int(PACKING * self.floor_area() / disc)
        if cfg.n_entities > capacity:
            name = "n_humans" if cfg.n_humans else "n_robots"
            floor = f"{self.floor_area():.3g} m^2 inside the walls" if floor is None else floor
            raise ValueError(
                f"{name}={getattr(cfg, name)} is too many for the {self.place_name} of scenario {cfg.scenario!r} "
                f"({cfg.n_robots} robots and {cfg.n_humans} humans on {floor}); allowed: n_robots + n_humans <= "
                f"{capacity} with radius {self._largest_radius:g} m and spawn_margin {cfg.spawn_margin:g} m, or "
                f"{remedy}"
            )

    def _inset(self, radius: float) -> float:
        return radius + self.config.spawn_margin if self.inset_zones else 0.0

    def spawn_areas(self) -> tuple[SpawnArea, ...]:
        """Each zone of a route, once for the robots and once for the humans (with the largest human radius)."""
        areas = []
        kinds = [("robots", self.robot_routes, self.config.robot.radius)]
        if self.config.n_humans:
            kinds.append(("humans", self.human_routes, self.largest_human_radius))
        for who, routes, radius in kinds:
            for name in dict.fromkeys(zone for route in routes for zone in route):
                reaches = tuple(dict.fromkeys(f"{b} zone ({who})" for a, b in routes if a == name))
                areas.append(SpawnArea(f"{name} zone ({who})", self.zone[name].grid(self._inset(radius)), radius,
                                       "geometry.zone_depth", reaches))
        return tuple(areas)

    # ------------------------------------------------------------------ spawning
    def _zone_bounds(self, zones: np.ndarray, inset: float, spread: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`Zone.bounds` of the zones of indices ``zones`` (m,): corners (m, 2), (m, 2) [m]."""
        step = self._zone_grow[zones] * np.minimum(spread, self._zone_max_grow[zones])[:, None]
        low = self._zone_low[zones] + np.minimum(step, 0.0) + inset
        high = self._zone_high[zones] + np.maximum(step, 0.0) - inset
        middle = 0.5 * (low + high)
        return np.minimum(low, middle), np.maximum(high, middle)

    def _route_bounds(self, kind: int, inset: float, spread: float) -> tuple[np.ndarray, ...]:
        """``(start low, start size, goal low, goal size)``, each (n_routes, 2) [m]: the zones of the routes of
        ``kind``, cached (the first batch at spread 0 mostly succeeds: the same few keys come back)."""
        cache = self.__dict__.setdefault("_route_bounds_cache", {})
        key = (kind, inset, spread)
        if key not in cache:
            if len(cache) > 256:  # random human radii: one key per human
                cache.clear()
            routes = self._routes[kind]
            start_low, start_high = self._zone_bounds(routes[:, 0], inset, spread)
            goal_low, goal_high = self._zone_bounds(routes[:, 1], inset, spread)
            cache[key] = (start_low, start_high - start_low, goal_low, goal_high - goal_low)
        return cache[key]

    def _place_on_route(self, world: World, i: int, rng: np.random.Generator, placed: np.ndarray) -> None:
        """Entity ``i`` along a random route of its kind: its start clear of every placed start, its goal of the
        placed goals of its own kind (as in :class:`CircleCrossing`: robots' goals of robots', humans' of humans').

        Candidates are drawn ``SPAWN_BATCH`` at a time and tested in one compiled call, the first that passes wins; the
        zones grow by ``WIDENING_STEP`` after each batch.

        :raises RuntimeError: when ``TRIES_WITH_OBSTACLES`` candidates all fail (a scene too crowded)
        """
        cfg = self.config
        radius = float(world.radius[i])
        inset = self._inset(radius)
        routes = self._routes[int(world.kind[i])]
        placed_goals = placed & (world.kind == world.kind[i])
        if self.obstacles.empty:
            arrays = ObstacleMap().kernel_arrays()
            labels, origin, cell, outside = np.zeros((1, 1), dtype=np.int64), (0.0, 0.0), 1.0, 0
        else:
            arrays = self.obstacles.kernel_arrays()
            space = self.free_space(self._grid_radius(world, i))
            labels, origin, cell, outside = space.labels, space.origin, space.cell, space._outside
        spread = 0.0
        n_batches = (10**6 if self.obstacles.empty else TRIES_WITH_OBSTACLES) // SPAWN_BATCH
        for _ in range(n_batches):
            k = rng.integers(len(routes), size=SPAWN_BATCH)
            u = rng.random((SPAWN_BATCH, 4))
            start_low, start_size, goal_low, goal_size = self._route_bounds(int(world.kind[i]), inset, spread)
            start = start_low[k] + start_size[k] * u[:, :2]
            goal = goal_low[k] + goal_size[k] * u[:, 2:]
            m = first_clear(
                start, goal, radius, radius + cfg.spawn_margin, cfg.spawn_margin, placed, world.position,
                placed_goals, world.goal, world.radius, not self.obstacles.empty, *arrays,
                labels, float(origin[0]), float(origin[1]), float(cell), int(outside),
            )
            if m >= 0:
                world.position[i] = start[m]
                world.goal[i] = goal[m]
                return
            spread += WIDENING_STEP
        raise self._placement_error(world, i, n_batches * SPAWN_BATCH)

    def _place_robot(self, world: World, j: int, rng: np.random.Generator, placed: np.ndarray) -> None:
        self._place_on_route(world, j, rng, placed)

    def _place_human(self, world: World, i: int, rng: np.random.Generator, placed: np.ndarray) -> None:
        self._place_on_route(world, i, rng, placed)

    def _zone_of(self, point: np.ndarray) -> str:
        """The humans' zone nearest to ``point`` (the one holding it, if any)."""
        names = dict.fromkeys(zone for route in self.human_routes for zone in route)
        return min(names, key=lambda name: self.zone[name].distance(point))

    def update_human_goals(self, world: World, rng: np.random.Generator) -> np.ndarray:
        """Humans at their goal get a new one in a zone :meth:`next_zones` names for the zone they reached.

        :return: indices of the humans (entity indices) that got a new goal
        """
        arrived = arrivals(world.position, world.goal, world.radius, world.n_robots, self._goal_tolerance)
        changed = []
        for i in arrived.tolist():
            options = self.next_zones(self._zone_of(world.goal[i]))
            inset = self._inset(float(world.radius[i]))

            def draw(options: tuple[str, ...] = options, inset: float = inset) -> np.ndarray:
                return self.zone[options[rng.integers(len(options))]].sample(rng, inset)

            changed.extend(self._new_goals(world, np.array([i]), draw).tolist())
        return np.array(changed, dtype=np.int64)


def walls_around(length: float, width: float, thickness: float) -> tuple[Obstacle, ...]:
    """Four walls of ``thickness`` [m] outside the rectangle ``[-length/2, length/2] x [-width/2, width/2]`` [m]: the
    long ones run past the corners, the end caps fit between them."""
    t = thickness
    return (
        box((0.0, -0.5 * (width + t)), (length + 2.0 * t, t)),
        box((0.0, 0.5 * (width + t)), (length + 2.0 * t, t)),
        box((-0.5 * (length + t), 0.0), (t, width)),
        box((0.5 * (length + t), 0.0), (t, width)),
    )


class _EndToEnd(ZoneScenario):
    """A :class:`ZoneScenario` along x with a zone at either end, ``geometry.zone_depth`` deep: every route runs from
    one end to the other, and a human at its goal heads back to the other end.

    :param config: environment configuration
    """

    geometry_class = ZoneGeometry
    robot_routes = human_routes = (("west", "east"), ("east", "west"))

    def _end_zones(self, x: float, y: float, grow: float) -> dict[str, Zone]:
        """The end zones of the place ``[-x, x] x [-y, y]`` [m], growing inwards by up to ``grow`` [m]."""
        d = self.config.geometry.zone_depth
        return {
            "west": Zone((-x, -y), (-x + d, y), (1.0, 0.0), grow),
            "east": Zone((x - d, -y), (x, y), (-1.0, 0.0), grow),
        }

    def next_zones(self, zone: str) -> tuple[str, ...]:
        return ("east",) if zone == "west" else ("west",)


# the old private names, kept for code that still imports them
_walls_around = walls_around
