"""The ``intersection`` scenario: a cross of two closed corridors, traffic along both."""

from __future__ import annotations

from dataclasses import dataclass

from ..obstacles import Obstacle, box
from ..registry import register_scenario
from .corridor import CorridorGeometry
from .zones import Zone, ZoneScenario


@dataclass(frozen=True, kw_only=True)
class IntersectionGeometry(CorridorGeometry):
    """What the ``intersection`` reads of ``config.geometry`` [m]: the ``corridor``'s fields, for both of its
    corridors.

    :param corridor_length: length of each corridor, end to end [m]
    :param corridor_width: inner width of both corridors [m]
    :param wall_thickness: thickness of every wall [m]
    :param zone_depth: depth of the zone at the end of each arm [m]
    """


@register_scenario("intersection")
class Intersection(ZoneScenario):
    """A cross of two corridors, traffic along both: corridors of ``geometry.corridor_length`` (end to end) by
    ``geometry.corridor_width``, one along x and one along y, crossing at the origin, with closed ends.

    Robots and humans start in the zone at the end of one arm (``geometry.zone_depth`` deep, ``east``, ``north``,
    ``west`` or ``south`` at random) and aim at the end of another arm (one of the three others at random: straight
    on, or turning); a human at its goal heads to one of the three other arms, a respawned robot draws a new route.

    :param config: environment configuration
    """

    geometry_class = IntersectionGeometry
    robot_routes = human_routes = tuple(
        (a, b) for a in ("east", "north", "west", "south") for b in ("east", "north", "west", "south") if a != b
    )
    place_name = "intersection"

    def zones(self) -> dict[str, Zone]:
        g = self.config.geometry
        x, y, d = 0.5 * g.corridor_length, 0.5 * g.corridor_width, g.zone_depth
        grow = x - y - d  # up to the square where the corridors cross
        return {
            "east": Zone((x - d, -y), (x, y), (-1.0, 0.0), grow),
            "north": Zone((-y, x - d), (y, x), (0.0, -1.0), grow),
            "west": Zone((-x, -y), (-x + d, y), (1.0, 0.0), grow),
            "south": Zone((-y, -x), (y, -x + d), (0.0, 1.0), grow),
        }

    def next_zones(self, zone: str) -> tuple[str, ...]:
        return tuple(name for name in ("east", "north", "west", "south") if name != zone)

    def build_obstacles(self) -> tuple[Obstacle, ...]:
        g = self.config.geometry
        t, x, y = g.wall_thickness, 0.5 * g.corridor_length, 0.5 * g.corridor_width
        block = x + t - y  # a solid corner block fills each quadrant outside the corridors, walls included
        centre = 0.5 * (x + t + y)
        corners = tuple(box((sx * centre, sy * centre), (block, block)) for sx in (1.0, -1.0) for sy in (1.0, -1.0))
        caps = (
            box((x + 0.5 * t, 0.0), (t, 2.0 * y)),
            box((-x - 0.5 * t, 0.0), (t, 2.0 * y)),
            box((0.0, x + 0.5 * t), (2.0 * y, t)),
            box((0.0, -x - 0.5 * t), (2.0 * y, t)),
        )
        return corners + caps

    def floor_area(self) -> float:
        g = self.config.geometry
        return 2.0 * g.corridor_length * g.corridor_width - g.corridor_width**2

    def check_geometry(self) -> None:
        g = self.config.geometry
        need = 2.0 * (self._largest_radius + self.config.spawn_margin)
        self._require("corridor_width", g.corridor_width, need, "an entity and its spawn_margin must fit across")
        self._require("zone_depth", g.zone_depth, need, "an entity and its spawn_margin must fit in an arm's zone")
        self._require_fit("corridor_length", "(corridor_length - corridor_width) / 2",
                          0.5 * (g.corridor_length - g.corridor_width),
                          "each arm must hold a zone beyond the square where the corridors cross")
        self._check_capacity()
