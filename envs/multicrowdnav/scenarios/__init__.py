"""Scenarios: how a MultiCrowdNav world is spawned, rewarded and terminated, one module per scenario.

A scenario is a :class:`~multicrowdnav.scenarios.base.Scenario` subclass registered under the name configs use
(``scenario=...``) with :func:`~multicrowdnav.registry.register_scenario`, as MPE's and VMAS's ``BaseScenario``.
As in VMAS's ``scenarios/`` and PettingZoo MPE, each scenario is a module of this package, which holds its class
and the fields of ``config.geometry`` it reads (a frozen dataclass, its ``geometry_class``):

======================  =====================================================================================
module                  what
======================  =====================================================================================
``base``                :class:`Scenario`, :class:`ScenarioGeometry`, :class:`SpawnArea`, free space and spawning
``reward``              :class:`RewardTerms` and the reward and arrival kernels
``zones``               :class:`ZoneScenario`, :class:`Zone`, and what the walled scenarios share (walls, end zones)
``circle_crossing``     :class:`CircleCrossing` (the paper's) and :class:`MultiRobot` (the same with robots only)
``corridor``            :class:`Corridor`: two groups crossing in a hallway
``doorway``             :class:`Doorway`: a wall with one door, traffic both ways
``intersection``        :class:`Intersection`: a cross of two corridors
``square_crossing``     :class:`SquareCrossing`: CrowdNav's square crossing, no walls
``random_obstacles``    :class:`RandomObstacles`: a closed room with random static obstacles
======================  =====================================================================================

Importing the package imports every scenario module, which registers it. Adding a scenario is a new module here
(its ``Scenario`` subclass, registered, and its geometry dataclass if it has sizes of its own), its import below,
and, for new geometry fields, its geometry class among the bases of :class:`~multicrowdnav.config.GeometryConfig`
(``docs/scenarios.md``, "Adding a scenario").
"""

from __future__ import annotations

# isort: off
# the scenario modules in the order they register, which is the order of multicrowdnav.SCENARIOS (and of the names
# that error messages and the CLI list)
from .base import Scenario, ScenarioConfig, ScenarioGeometry, SpawnArea
from .reward import RewardTerms
from .circle_crossing import CircleCrossing, MultiRobot
from .zones import WallGeometry, Zone, ZoneGeometry, ZoneScenario
from .corridor import Corridor, CorridorGeometry
from .doorway import Doorway, DoorwayGeometry
from .intersection import Intersection, IntersectionGeometry
from .square_crossing import SquareCrossing, SquareCrossingGeometry
from .random_obstacles import RandomObstacles, RandomObstaclesGeometry
# isort: on

from ..registry import SCENARIO_CLASSES

# the private names that modules imported from the single-module ``multicrowdnav.scenarios``, kept under those names
from .base import FREE_CELL, PACKING, SPAWN_BATCH, TRIES_WITH_OBSTACLES, first_clear
from .zones import walls_around

_BATCH = SPAWN_BATCH
_FREE_CELL = FREE_CELL
_PACKING = PACKING
_TRIES_WITH_OBSTACLES = TRIES_WITH_OBSTACLES
_first_clear = first_clear
_walls_around = walls_around

__all__ = [
    "CircleCrossing",
    "Corridor",
    "CorridorGeometry",
    "Doorway",
    "DoorwayGeometry",
    "Intersection",
    "IntersectionGeometry",
    "MultiRobot",
    "RandomObstacles",
    "RandomObstaclesGeometry",
    "RewardTerms",
    "Scenario",
    "ScenarioConfig",
    "ScenarioGeometry",
    "SpawnArea",
    "SquareCrossing",
    "SquareCrossingGeometry",
    "WallGeometry",
    "Zone",
    "ZoneGeometry",
    "ZoneScenario",
    "make_scenario",
]


def make_scenario(config: ScenarioConfig) -> Scenario:
    """The scenario named by ``config.scenario``.

    :param config: a :class:`~multicrowdnav.config.MultiCrowdNavConfig`
    """
    return SCENARIO_CLASSES[config.scenario](config)
