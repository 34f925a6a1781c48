"""The ``corridor`` scenario: two groups crossing in a closed hallway along x."""

from __future__ import annotations

from dataclasses import dataclass

from ..obstacles import Obstacle
from ..registry import register_scenario
from ..schema import real_field
from .base import ScenarioGeometry
from .zones import Zone, ZoneGeometry, _EndToEnd, walls_around


@dataclass(frozen=True, kw_only=True)
class _CorridorSizes(ScenarioGeometry):
    """The corridor's own sizes [m] (see :class:`CorridorGeometry`). A class of their own, listed after
    :class:`~multicrowdnav.scenarios.zones.ZoneGeometry` among the bases there: a dataclass puts the fields of its last
    base first, so they come before the walls' in :class:`~multicrowdnav.config.GeometryConfig`, as they always did."""

    corridor_length: float = real_field(16.0, 0.0, 1e3, low_inclusive=False)
    corridor_width: float = real_field(4.0, 0.0, 1e3, low_inclusive=False)


@dataclass(frozen=True, kw_only=True)
class CorridorGeometry(ZoneGeometry, _CorridorSizes):
    """What the ``corridor`` reads of ``config.geometry`` [m].

    :param corridor_length: inner length of the hallway (along x) [m]
    :param corridor_width: inner width of the hallway [m]
    :param wall_thickness: thickness of its walls [m]
    :param zone_depth: depth of the zone at either end [m]
    """


@register_scenario("corridor")
class Corridor(_EndToEnd):
    """Two groups crossing in a hallway: a closed corridor along x, ``geometry.corridor_length`` by
    ``geometry.corridor_width`` inside its walls, centred on the origin.

    Robots and humans start in the zone at one end (``geometry.zone_depth`` deep, either end at random) and aim at
    the zone at the other end; a human at its goal heads back to the other end, a respawned robot draws a new end.

    :param config: environment configuration
    """

    geometry_class = CorridorGeometry
    place_name = "corridor"

    def zones(self) -> dict[str, Zone]:
        g = self.config.geometry
        # a crowded end may fill the whole corridor
        return self._end_zones(0.5 * g.corridor_length, 0.5 * g.corridor_width, g.corridor_length - g.zone_depth)

    def build_obstacles(self) -> tuple[Obstacle, ...]:
        g = self.config.geometry
        return walls_around(g.corridor_length, g.corridor_width, g.wall_thickness)

    def floor_area(self) -> float:
        g = self.config.geometry
        return g.corridor_length * g.corridor_width

    def check_geometry(self) -> None:
        g = self.config.geometry
        need = 2.0 * (self._largest_radius + self.config.spawn_margin)
        self._require("corridor_width", g.corridor_width, need, "an entity and its spawn_margin must fit across")
        self._require("zone_depth", g.zone_depth, need, "an entity and its spawn_margin must fit in an end zone")
        self._require_fit("corridor_length", "corridor_length / 2", 0.5 * g.corridor_length,
                          "the two end zones must fit along the corridor")
        self._check_capacity()
