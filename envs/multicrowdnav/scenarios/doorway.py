"""The ``doorway`` scenario: a closed room cut in two by a wall with one door, traffic both ways."""

from __future__ import annotations

from dataclasses import dataclass

from ..obstacles import Obstacle, box
from ..registry import register_scenario
from ..schema import real_field
from .base import FREE_CELL, ScenarioGeometry
from .zones import Zone, ZoneGeometry, _EndToEnd, walls_around


@dataclass(frozen=True, kw_only=True)
class _DoorwaySizes(ScenarioGeometry):
    """The room's and the door's own sizes [m] (see :class:`DoorwayGeometry`; apart from the walls' for the order
    of :class:`~multicrowdnav.config.GeometryConfig`'s fields, as ``corridor``'s)."""

    room_length: float = real_field(12.0, 0.0, 1e3, low_inclusive=False)
    room_width: float = real_field(8.0, 0.0, 1e3, low_inclusive=False)
    door_width: float = real_field(1.2, 0.0, 1e3, low_inclusive=False)


@dataclass(frozen=True, kw_only=True)
class DoorwayGeometry(ZoneGeometry, _DoorwaySizes):
    """What the ``doorway`` reads of ``config.geometry`` [m].

    :param room_length: inner length of the room across the wall with the door (along x) [m]
    :param room_width: inner width of the room along that wall (along y) [m]
    :param door_width: width of the door, in the middle of the wall [m]
    :param wall_thickness: thickness of every wall, the one with the door included [m]
    :param zone_depth: depth of the zone at the far side of either half of the room [m]
    """


@register_scenario("doorway")
class Doorway(_EndToEnd):
    """A wall with one door, traffic both ways: a closed room of ``geometry.room_length`` (along x) by
    ``geometry.room_width`` inside its walls, centred on the origin and cut in two halves by a wall across x = 0
    with a door of ``geometry.door_width`` in its middle.

    Robots and humans start in the zone at the far side of one half (``geometry.zone_depth`` deep, either half at
    random) and aim at the zone at the far side of the other half, so every route goes through the door; a human
    at its goal heads back to the other side, a respawned robot draws a new side.

    :param config: environment configuration
    """

    geometry_class = DoorwayGeometry
    place_name = "room"

    def zones(self) -> dict[str, Zone]:
        g = self.config.geometry
        x = 0.5 * g.room_length
        return self._end_zones(x, 0.5 * g.room_width, x - 0.5 * g.wall_thickness - g.zone_depth)  # to the middle wall

    def build_obstacles(self) -> tuple[Obstacle, ...]:
        g = self.config.geometry
        t, y, door = g.wall_thickness, 0.5 * g.room_width, 0.5 * g.door_width
        side = y - door  # length of the wall on either side of the door
        return walls_around(g.room_length, g.room_width, t) + (
            box((0.0, -0.5 * (y + door)), (t, side)),
            box((0.0, 0.5 * (y + door)), (t, side)),
        )

    def floor_area(self) -> float:
        g = self.config.geometry
        return (g.room_length - g.wall_thickness) * g.room_width

    def check_geometry(self) -> None:
        g = self.config.geometry
        need = 2.0 * (self._largest_radius + self.config.spawn_margin)
        self._require("room_width", g.room_width, need, "an entity and its spawn_margin must fit across")
        self._require("zone_depth", g.zone_depth, need, "an entity and its spawn_margin must fit in a zone")
        self._require_fit("room_length", "(room_length - wall_thickness) / 2", 0.5 * (g.room_length - g.wall_thickness),
                          "a zone must fit in each half of the room, beside the middle wall")
        # more than one free-space cell (0.1 m) beside the largest entity: a row of free cells runs through the door
        self._require("door_width", g.door_width, 2.0 * self._largest_radius + FREE_CELL,
                      "the largest entity must fit through the door")
        if g.door_width >= g.room_width:
            raise ValueError(f"geometry.door_width={g.door_width!r} is too large for scenario 'doorway': the door "
                             f"must be narrower than the room; allowed: < room_width={g.room_width!r}")
        self._check_capacity()
