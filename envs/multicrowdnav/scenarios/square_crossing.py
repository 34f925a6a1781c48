"""The ``square_crossing`` scenario: CrowdNav's square crossing, no walls."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..registry import register_scenario
from ..schema import real_field
from .base import ScenarioGeometry, SpawnArea
from .zones import Zone, ZoneScenario


@dataclass(frozen=True, kw_only=True)
class SquareCrossingGeometry(ScenarioGeometry):
    """What the ``square_crossing`` reads of ``config.geometry`` [m].

    :param square_width: side of the square [m] (CrowdNav's 10 m)
    """

    square_width: float = real_field(10.0, 0.0, 1e3, low_inclusive=False)


@register_scenario("square_crossing")
class SquareCrossing(ZoneScenario):
    """CrowdNav's square crossing, no walls: a square of side ``geometry.square_width`` centred on the origin.

    As in CrowdNav, a human starts at a uniform point of the west or the east half of the square (either at
    random) and aims at a uniform point of the other half; at its goal it heads back to the other half. Robots
    cross the humans' flow: from a uniform point of the south or the north half to one of the other half (CrowdNav's
    robot goes from (0, -4) to (0, 4)). A crowded half grows outwards.

    :param config: environment configuration
    """

    geometry_class = SquareCrossingGeometry
    inset_zones = False
    robot_routes = (("south", "north"), ("north", "south"))
    human_routes = (("west", "east"), ("east", "west"))
    place_name = "square"

    def zones(self) -> dict[str, Zone]:
        h = 0.5 * self.config.geometry.square_width
        return {
            "west": Zone((-h, -h), (0.0, h), (-1.0, 0.0), math.inf),
            "east": Zone((0.0, -h), (h, h), (1.0, 0.0), math.inf),
            "south": Zone((-h, -h), (h, 0.0), (0.0, -1.0), math.inf),
            "north": Zone((-h, 0.0), (h, h), (0.0, 1.0), math.inf),
        }

    def next_zones(self, zone: str) -> tuple[str, ...]:
        return ("east",) if zone == "west" else ("west",)

    def spawn_areas(self) -> tuple[SpawnArea, ...]:
        return tuple(SpawnArea(area.name, area.points, area.radius, "geometry.square_width", area.reaches)
                     for area in super().spawn_areas())
