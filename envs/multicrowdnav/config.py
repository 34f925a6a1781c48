"""Validated, frozen configuration of the MultiCrowdNav simulator.

Every default follows the MultiSoc paper, and CrowdNav++ where the paper is silent. Configs are frozen,
keyword-only dataclasses; each field is range-checked when the object is built and a bad value raises
:class:`ValueError` naming the parameter, the value and what is allowed. :func:`config_from_dict` builds a
(nested) config from plain mappings, e.g. a YAML file, and rejects unknown keys with a suggestion.

Environment ids of the form ``R<robots>H<humans>`` (``R1H20``, ``R5H20``, ``R3H0``...) name the paper's
setting with those counts: :func:`make_config` turns an id plus keyword overrides into a config.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .obstacles import Obstacle
from .registry import HUMAN_POLICIES, SCENARIO_CLASSES, SCENARIOS
from .scenarios import (
    CorridorGeometry,
    DoorwayGeometry,
    IntersectionGeometry,
    RandomObstaclesGeometry,
    SquareCrossingGeometry,
)
from .schema import CHECK_KINDS as CHECK_KINDS  # declared here before multicrowdnav.schema: still imports from here
from .schema import (
    Check,
    bool_field,
    check_int,
    checked_field,
    choice_field,
    config_schema,
    int_field,
    nested_field,
    obstacles_field,
    optional_real_field,
    pair_field,
    real_field,
    suggest_unknown,
    validate_fields,
)
from .schema import config_from_dict as config_from_dict  # (as CHECK_KINDS)

MODES = ("episode", "respawn")
FINISHED_ROBOT_MOTIONS = ("goal_seeking", "stop", "constant_velocity")
KINEMATICS = ("holonomic", "unicycle")
#: JuPedSim's operational models, the values of ``human.jupedsim_model`` (:mod:`multicrowdnav.humans.jupedsim_policy`)
JUPEDSIM_MODELS = ("collision_free_speed", "collision_free_speed_v2", "collision_free_speed_v3",
                   "anticipation_velocity", "generalized_centrifugal_force", "social_force", "warp_driver")


#: JuPedSim's own default iteration step [s], the longest that ``human.jupedsim_dt: null`` takes
JUPEDSIM_DEFAULT_DT = 0.01


def jupedsim_iterations(time_step: float, jupedsim_dt: float | None) -> int:
    """The number of JuPedSim iterations of ``jupedsim_dt`` [s] in one step of ``time_step`` [s]; None: of the
    longest iteration step of at most JuPedSim's default (0.01 s) that divides ``time_step``.

    :raises ValueError: when ``jupedsim_dt`` does not divide ``time_step`` into whole iterations
    """
    if jupedsim_dt is None:
        return max(1, math.ceil(time_step / JUPEDSIM_DEFAULT_DT - 1e-9))
    count = round(time_step / jupedsim_dt)
    if count < 1 or abs(count * jupedsim_dt - time_step) > 1e-9 * time_step:
        raise ValueError(f"human.jupedsim_dt={jupedsim_dt!r} does not divide time_step={time_step!r} into whole "
                         "JuPedSim iterations; allowed: time_step / jupedsim_dt a whole number (e.g. 0.01 or 0.05 for "
                         "0.25)")
    return int(count)

#: Radius of the circle humans spawn on [m], as in CrowdNav++: 6 * sqrt(2).
CIRCLE_RADIUS = 6.0 * math.sqrt(2.0)


@dataclass(frozen=True, kw_only=True)
class RobotConfig:
    """Robot attributes and sensor.

    :param radius: robot radius [m]
    :param v_pref: preferred (and maximum) speed [m/s]; actions are clipped to this norm
    :param fov_deg: field-of-view angle around the heading [deg], in (0, 360]
    :param sensor_range: sensing range measured surface to surface [m]
    :param kinematics: how an action moves a robot (see :mod:`multicrowdnav.kinematics`):

        * ``"holonomic"`` (default): the action is a velocity ``(vx, vy)`` [m/s], applied at once, its norm
          clipped to ``v_pref``; the heading follows the direction of motion.
        * ``"unicycle"`` (CrowdNav++'s ``ActionRot(v, r)``): the action is ``(speed, rotation)``, a signed
          speed along the heading [m/s] clipped to ``[-v_pref, v_pref]`` and a heading change over the step
          [rad] clipped to ``[-max_rotation, max_rotation]``. The heading is state: ``theta' = theta +
          rotation`` (wrapped to (-pi, pi]), also at zero speed, and the robot drives the arc of constant speed
          and turn rate from ``theta`` to ``theta'`` (CrowdNav++'s differential-drive update).
    :param max_rotation: largest heading change of a unicycle robot in one step [rad per step], in (0, pi];
        CrowdNav++ clips its rotation action to +-0.1 rad (0.4 rad/s at the default ``time_step`` of 0.25 s).
        Unused by holonomic robots.
    :param waypoints: plan on the scene's static map (:mod:`multicrowdnav.planning`): the goal in the robot's
        observation (what the classical robots head for too) is the next waypoint of its shortest path around the
        walls, and the reward's progress term counts progress along that path. Success is still reaching the final
        goal. Without obstacles the path is the straight line and nothing changes.
    :param waypoint_margin: the planner keeps the path ``radius + waypoint_margin`` from every obstacle [m]
    :param waypoint_look_ahead: with ``waypoints``, the goal in the robot's observation is the point this far along
        its planned path [m] (pure pursuit's look-ahead point: the goal when the path is shorter, pulled back to stay
        in sight round a corner), instead of the path's next corner; in a scene without obstacles, the point this
        far towards the goal. 0 (default): the next waypoint, as without the option. Needs ``waypoints``
    :param wall_rays: number of range rays of the ``wall_rays`` observation key, a range profile of the static
        obstacles only (humans and robots are not in it), evenly spaced over 360 degrees from the robot's centre,
        ray ``k`` at ``2 pi k / wall_rays`` from the world's x axis (the frame of the ``nodes``); each value is the
        distance to the first obstacle along the ray over the reach ``radius + sensor_range``, in [0, 1] (1:
        nothing within reach). 0 (default): no such key, the observation of today
    """

    radius: float = real_field(0.3, 0.0, 5.0, low_inclusive=False)
    v_pref: float = real_field(1.0, 0.0, 10.0, low_inclusive=False)
    fov_deg: float = real_field(360.0, 0.0, 360.0, low_inclusive=False)
    sensor_range: float = real_field(5.0, 0.0, 1e3)
    kinematics: str = choice_field("holonomic", KINEMATICS)
    max_rotation: float = real_field(0.1, 0.0, math.pi, low_inclusive=False)
    waypoints: bool = bool_field(False)
    waypoint_margin: float = real_field(0.15, 0.0, 5.0)
    waypoint_look_ahead: float = real_field(0.0, 0.0, 100.0)
    wall_rays: int = int_field(0, 0, 1440)

    def __post_init__(self) -> None:
        validate_fields(self, "robot.")


@dataclass(frozen=True, kw_only=True)
class HumanConfig:
    """Human attributes, sensing and motion models.

    :param policy: ``"orca"``, ``"sf"`` (social force), ``"orca+sf"`` (each human draws ORCA or SF with
        probability ``mix_orca_probability``) or ``"orca+fov"`` (ORCA whose neighbours are limited to the
        human's own field of view ``limited_fov_deg``), or ``"jupedsim"`` (the agents of a JuPedSim simulation, a
        crowd our policies never trained among; needs the optional ``jupedsim`` package and ``see_robots`` False; see
        ``docs/scenarios.md``)
    :param radius: human radius [m] (when ``randomize_attributes`` is False)
    :param v_pref: preferred speed [m/s] (when ``randomize_attributes`` is False)
    :param randomize_attributes: draw radius and v_pref per human from ``radius_range``/``v_pref_range``
    :param sensor_range: human-human sensing range, surface to surface [m]
    :param fov_deg: human field of view [deg] for the plain policies (360: all around)
    :param limited_fov_deg: field of view [deg] of ``"orca+fov"`` humans
    :param see_robots: if True robots are neighbours of humans; by default humans ignore robots
    :param mix_orca_probability: probability that a human of an ``"orca+sf"`` crowd runs ORCA
    :param neighbor_dist: ORCA neighbour search distance between centres [m]
    :param max_neighbors: ORCA maximum number of neighbours
    :param time_horizon: ORCA time horizon [s]
    :param time_horizon_obst: ORCA time horizon for static obstacles [s] (RVO2's ``timeHorizonObst``; CrowdNav
        uses 5): ORCA humans avoid the obstacle edges within ``time_horizon_obst * v_pref + radius``
    :param safety_space: extra radius used by ORCA on top of radius + 0.01 [m]
    :param sf_a: social-force repulsion strength A [m/s^2]
    :param sf_b: social-force repulsion range B [m]
    :param sf_ki: social-force goal-attraction gain KI [1/s]
    :param sf_wall_a: social-force obstacle repulsion strength A_w [m/s^2]: each obstacle pushes a human away from
        its nearest point with ``A_w exp((r_i - d_iw) / B_w)``. The defaults (10 m/s^2, 0.2 m) follow the border
        potential of Helbing and Molnar (1995), ``U0 = 10 m^2/s^2`` and ``R = 0.2 m``, whose force
        ``U0 / R exp(-d / R)`` is ``11 exp((0.3 - d) / 0.2)`` for a 0.3 m human
    :param sf_wall_b: social-force obstacle repulsion range B_w [m]
    :param goal_tolerance: a human whose centre is closer than this to its goal gets a new goal [m];
        ``None`` means its radius
    :param goal_noise: uniform noise half-width on each axis of a new goal [m]
    :param jupedsim_model: JuPedSim's operational model of ``"jupedsim"`` humans, one of :data:`JUPEDSIM_MODELS`
    :param jupedsim_dt: JuPedSim's iteration step [s]; it must divide ``time_step``. None (default): the longest
        step of at most JuPedSim's own default, 0.01 s, that does (0.01 s for the default ``time_step`` of 0.25 s)
    """

    policy: str = choice_field("orca", HUMAN_POLICIES)
    radius: float = real_field(0.3, 0.0, 5.0, low_inclusive=False)
    v_pref: float = real_field(1.0, 0.0, 10.0, low_inclusive=False)
    randomize_attributes: bool = bool_field(False)
    radius_range: tuple[float, float] = pair_field((0.3, 0.5), 1e-3, 5.0)
    v_pref_range: tuple[float, float] = pair_field((0.5, 1.5), 1e-3, 10.0)
    sensor_range: float = real_field(7.0, 0.0, 1e3)
    fov_deg: float = real_field(360.0, 0.0, 360.0, low_inclusive=False)
    limited_fov_deg: float = real_field(180.0, 0.0, 360.0, low_inclusive=False)
    see_robots: bool = bool_field(False)
    mix_orca_probability: float = real_field(0.5, 0.0, 1.0)
    neighbor_dist: float = real_field(10.0, 0.0, 1e3)
    max_neighbors: int = int_field(10, 0, 1000)
    time_horizon: float = real_field(5.0, 0.0, 1e3, low_inclusive=False)
    time_horizon_obst: float = real_field(5.0, 0.0, 1e3, low_inclusive=False)
    safety_space: float = real_field(0.15, 0.0, 5.0)
    sf_a: float = real_field(2.0, 0.0, 1e3)
    sf_b: float = real_field(1.0, 0.0, 1e3, low_inclusive=False)
    sf_ki: float = real_field(1.0, 0.0, 1e3)
    sf_wall_a: float = real_field(10.0, 0.0, 1e3)
    sf_wall_b: float = real_field(0.2, 0.0, 1e3, low_inclusive=False)
    goal_tolerance: float | None = optional_real_field(None, 0.0, 10.0, low_inclusive=False)
    goal_noise: float = real_field(1.0, 0.0, 10.0)
    jupedsim_model: str = choice_field("collision_free_speed", JUPEDSIM_MODELS)
    jupedsim_dt: float | None = optional_real_field(None, 0.0, 1.0, low_inclusive=False)

    def __post_init__(self) -> None:
        validate_fields(self, "human.")
        if self.policy == "jupedsim" and self.see_robots:
            raise ValueError("human.see_robots=True is not allowed with human.policy='jupedsim': JuPedSim's agents "
                             "react only to each other and to walls; allowed: see_robots=False, or another policy")


@dataclass(frozen=True, kw_only=True)
class RewardConfig:
    """Reward of the paper, computed on the state after the action.

    :param collision_penalty: r_c, given on collision with any entity (surface distance < 0)
    :param potential_factor: weight of the progress term ``d_goal(t-1) - d_goal(t)``
    :param discomfort_dist: surface distance below which the discomfort term applies [m]
    :param discomfort_factor: discomfort term is ``(d_min - discomfort_dist) * discomfort_factor``
    :param prediction_penalty: add ``min_{i,k} [hit k-th prediction of i] * r_c / 2**(k + 1)``
    :param goal_reward: reward for reaching the goal (0 in the paper's multi-robot setting; CrowdNav++ uses
        10 for a single robot)
    :param obstacle_discomfort_dist: distance from the robot's surface to the nearest static obstacle below which
        the wall term applies [m]; 0 (the paper's reward, which has no such term) turns it off
    :param obstacle_discomfort_factor: the wall term is ``(d_obstacle - obstacle_discomfort_dist) *
        obstacle_discomfort_factor``, added like the humans' discomfort term (not on a collision step)
    """

    collision_penalty: float = real_field(-20.0, -1e4, 0.0)
    potential_factor: float = real_field(2.0, 0.0, 1e4)
    discomfort_dist: float = real_field(0.25, 0.0, 10.0)
    discomfort_factor: float = real_field(2.5, 0.0, 1e4)
    prediction_penalty: bool = bool_field(True)
    goal_reward: float = real_field(0.0, -1e4, 1e4)
    obstacle_discomfort_dist: float = real_field(0.0, 0.0, 10.0)
    obstacle_discomfort_factor: float = real_field(2.5, 0.0, 1e4)

    def __post_init__(self) -> None:
        validate_fields(self, "reward.")


# The scenarios' geometry, the last scenario's first: a dataclass lists the fields of its last base first, so that
# the fields keep the order they had when they were declared here (``Known keys`` in messages, ``to_dict``).
@dataclass(frozen=True, kw_only=True)
class GeometryConfig(
    RandomObstaclesGeometry, SquareCrossingGeometry, DoorwayGeometry, IntersectionGeometry, CorridorGeometry
):
    """Geometry of the scenarios with walls and of the square crossing [m] (see ``docs/scenarios.md``).

    Each scenario reads only its own fields, and checks when it is built that they leave room for its robots and
    humans (a corridor wider than an entity plus ``spawn_margin``, a door an entity fits through...).

    :param corridor_length: inner length of the ``corridor`` hallway (along x), and of each of the two corridors of
        the ``intersection``, end to end [m]
    :param corridor_width: inner width of the ``corridor`` and of both corridors of the ``intersection`` [m]
    :param room_length: ``doorway``: inner length of the room across the wall with the door (along x) [m]
    :param room_width: ``doorway``: inner width of the room along that wall (along y) [m]
    :param door_width: ``doorway``: width of the door, in the middle of the wall [m]
    :param wall_thickness: thickness of every wall [m]
    :param zone_depth: depth of the start and goal zones: at either end of the ``corridor``, at the end of each
        ``intersection`` arm, at the far side of either half of the ``doorway`` room [m]
    :param square_width: ``square_crossing``: side of the square [m] (CrowdNav's 10 m)
    :param arena_size: ``random_obstacles``: inner side of the closed square room [m]
    :param n_obstacles: ``random_obstacles``: number of random static obstacles (boxes, pillars, wall segments)
        in the room
    :param obstacle_size: ``random_obstacles``: (min, max) of each obstacle's size [m]: a box's sides, a pillar's
        diameter, a wall segment's length, each drawn uniformly in it
    :param layout_seed: ``random_obstacles``: seed of the obstacle layout; the layout is a deterministic function
        of the config, so the engine, the classical robots' map and the renderer see the same one
    """

    # every field is declared, with its default and range, by the scenario that reads it (its ``geometry_class``,
    # in its module of multicrowdnav.scenarios); ScenarioGeometry.__post_init__ checks them all as ``geometry.*``


@dataclass(frozen=True, kw_only=True)
class SceneSpec:
    """One kind of scene of a :class:`SceneDistribution`: a scenario and the ranges its episodes are drawn from.

    :param scenario: the scenario (``circle_crossing``, ``doorway``, ``random_obstacles``...)
    :param weight: relative probability of this kind of scene (> 0)
    :param n_humans: (min, max) number of humans, both included; ``multi_robot`` needs (0, 0)
    :param human_policies: the humans' policies, one drawn uniformly per episode (``orca``, ``sf``, ``orca+sf``,
        ``orca+fov``); ``orca+sf`` mixes them per human
    :param geometry: ranges ``{field: [min, max]}`` of :class:`GeometryConfig` fields, each drawn uniformly per
        episode (``door_width: [1.0, 2.0]``; an integer field among its integers, both ends included); the other
        fields keep the config's values. A ``random_obstacles`` scene also draws a new ``layout_seed`` every
        episode: among all seeds, or within a ``layout_seed: [first, last]`` range, so that training and a held-out
        test can use disjoint sets of layouts
    """

    scenario: str = choice_field("circle_crossing", SCENARIOS)
    weight: float = real_field(1.0, 0.0, 1e6, low_inclusive=False)
    n_humans: tuple[int, int] = checked_field((0, 20), "int_pair", 0, 5000)
    human_policies: tuple[str, ...] = checked_field(("orca",), "choices", HUMAN_POLICIES)
    geometry: tuple[tuple[str, tuple[float, float]], ...] = checked_field((), "ranges", GeometryConfig)

    def __post_init__(self) -> None:
        validate_fields(self, "scene.")
        if self.scenario == "multi_robot" and self.n_humans != (0, 0):
            raise ValueError(f"scene.n_humans={list(self.n_humans)} is not allowed with scenario='multi_robot'; "
                             "use [0, 0]")
        # a range of a field the scenario never reads would have no effect
        read = {f.name for f in dataclasses.fields(SCENARIO_CLASSES[self.scenario].geometry_class)}
        unread = [name for name, _ in self.geometry if name not in read]
        if unread:
            raise ValueError(f"scene.geometry has {unread} for scenario={self.scenario!r}, which does not read "
                             f"them; allowed: {sorted(read) or 'none (it has no geometry of its own)'}")


@dataclass(frozen=True, kw_only=True)
class SceneDistribution:
    """A distribution of scenes: each episode draws its scene (scenario, humans, their policy, geometry) from it,
    deterministically from the episode's seed (:func:`multicrowdnav.distribution.draw_scene`). Everything else
    (robots, reward, sensing, ``max_observed``...) is the config's. The observation has the layout of a scene with
    obstacles in every draw, so one policy runs on every scene.

    :param scenes: the kinds of scene, with their weights
    :param robots: robot slots of the copies of a training vec env, cycled over the copies (``[1, 3, 5, 10]``:
        copy 0 has 1 robot, copy 1 three...); empty: ``n_robots`` in every copy. An env of one copy (the
        ParallelEnv, the evaluation) has ``n_robots``
    :param copies_per_engine: copies of a training vec env that share a scene (they are stepped as one batch);
        each group draws its next scene when its episode ends
    """

    scenes: tuple[SceneSpec, ...] = field(default_factory=lambda: (SceneSpec(),),
                                          metadata={"check": Check("specs", SceneSpec)})
    robots: tuple[int, ...] = checked_field((), "ints", 1, 1000)
    copies_per_engine: int = int_field(2, 1, 1000)

    def __post_init__(self) -> None:
        validate_fields(self, "scenes.")


@dataclass(frozen=True, kw_only=True)
class MultiCrowdNavConfig:
    """Complete configuration of one MultiCrowdNav environment.

    :param n_robots: number of robots R (>= 1)
    :param n_humans: number of humans H (>= 0)
    :param scenario: ``"circle_crossing"`` (humans cross a circle, robots random), ``"multi_robot"``
        (robots only; requires ``n_humans == 0``), ``"corridor"``, ``"doorway"``, ``"intersection"`` or
        ``"square_crossing"`` (see ``docs/scenarios.md``), or any name registered with
        :func:`~multicrowdnav.registry.register_scenario`
    :param mode: ``"episode"`` (paper test protocol: finished robots leave the agent list but keep moving
        as obstacles; the episode ends when all robots finished) or ``"respawn"`` (training: a finished
        robot immediately gets a new start and goal; see :class:`~multicrowdnav.env.MultiCrowdNavEnv`)
    :param time_step: simulation step dt [s]
    :param max_steps: time limit in steps, in [1, 1e9]; reaching it is a truncation
    :param max_observed: number of observation slots for other entities (nearest first), in [0, 1000]
    :param n_predictions: constant-velocity prediction horizon in steps
    :param circle_radius: radius of the human spawn circle [m]
    :param spawn_noise: uniform noise half-width on each axis of human spawn positions [m]
    :param spawn_margin: extra clearance between spawned starts (and goals) on top of the radii [m]
    :param robot_area: robots spawn in [-robot_area, robot_area]^2 [m]
    :param robot_min_travel: minimum start-goal distance of a robot [m]
    :param finished_robot_motion: how robots that finished move in ``episode`` mode: ``"goal_seeking"``
        (straight to their goal at v_pref, so they hover there), ``"stop"`` or ``"constant_velocity"``
    :param obstacles: static obstacles of the scene, on top of those the scenario builds:
        :class:`~multicrowdnav.obstacles.Polygon` and :class:`~multicrowdnav.obstacles.Circle` objects, or
        mappings ``{vertices: [[x, y], ...]}``, ``{center: [x, y], radius: r}`` or ``{start: [x, y], end: [x, y],
        thickness: t}`` (a wall) [m]
    :param robot: robot attributes
    :param human: human attributes and motion model
    :param reward: reward terms
    :param geometry: walls, rooms and zones of the ``corridor``, ``doorway``, ``intersection`` and
        ``square_crossing`` scenarios
    :param scenes: None (one scene, the fields above), or a :class:`SceneDistribution` from which each episode
        draws its scenario, humans and geometry (see ``docs/scenarios.md``)
    """

    n_robots: int = int_field(1, 1, 1000)
    n_humans: int = int_field(20, 0, 5000)
    scenario: str = choice_field("circle_crossing", SCENARIOS)
    mode: str = choice_field("episode", MODES)
    time_step: float = real_field(0.25, 0.0, 10.0, low_inclusive=False)
    max_steps: int = int_field(150, 1, 10**9)  # bounded: an int beyond C's reaches numpy and fails there
    max_observed: int = int_field(20, 0, 1000)  # each robot's visibility is (1 + max_observed)^2: 4 MB at 1000
    n_predictions: int = int_field(5, 0, 100)
    circle_radius: float = real_field(CIRCLE_RADIUS, 0.0, 1e3, low_inclusive=False)
    spawn_noise: float = real_field(1.0, 0.0, 1e2)
    spawn_margin: float = real_field(0.25, 0.0, 10.0)
    robot_area: float = real_field(CIRCLE_RADIUS, 0.0, 1e3, low_inclusive=False)
    robot_min_travel: float = real_field(6.0, 0.0, 1e3)
    finished_robot_motion: str = choice_field("goal_seeking", FINISHED_ROBOT_MOTIONS)
    obstacles: tuple[Obstacle, ...] = obstacles_field()
    robot: RobotConfig = nested_field(RobotConfig)
    human: HumanConfig = nested_field(HumanConfig)
    reward: RewardConfig = nested_field(RewardConfig)
    geometry: GeometryConfig = nested_field(GeometryConfig)
    scenes: SceneDistribution | None = checked_field(None, "optional_nested", SceneDistribution)

    def __post_init__(self) -> None:
        validate_fields(self)
        scene_policies = {p for spec in self.scenes.scenes for p in spec.human_policies} if self.scenes else set()
        if "jupedsim" in scene_policies | {self.human.policy}:
            jupedsim_iterations(self.time_step, self.human.jupedsim_dt)
        if self.scenario == "multi_robot" and self.n_humans != 0:
            raise ValueError(f"n_humans={self.n_humans} is not allowed with scenario='multi_robot'; use 0")
        if self.robot_min_travel > 2.0 * math.sqrt(2.0) * self.robot_area * 0.95:
            raise ValueError(
                f"robot_min_travel={self.robot_min_travel!r} cannot be met inside robot_area="
                f"{self.robot_area!r}; allowed: below {2.0 * math.sqrt(2.0) * self.robot_area * 0.95:.3g}"
            )

    @property
    def n_entities(self) -> int:
        """Total number of simulated entities (robots first, then humans)."""
        return self.n_robots + self.n_humans

    @property
    def n_nodes(self) -> int:
        """Number of node slots in a robot observation: the robot itself plus ``max_observed``."""
        return 1 + self.max_observed

    def replace(self, **overrides: Any) -> MultiCrowdNavConfig:
        """Return a copy with some fields replaced (nested configs accept mappings of overrides)."""
        return make_config(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict of every field (YAML/JSON friendly)."""
        return dataclasses.asdict(self)


_ENV_ID = re.compile(r"^R(\d+)H(\d+)$")


def parse_env_id(env_id: str) -> tuple[int, int]:
    """Parse ``"R<robots>H<humans>"`` into ``(n_robots, n_humans)``.

    :raises ValueError: if the id does not have that form
    """
    match = _ENV_ID.match(str(env_id))
    if match is None:
        raise ValueError(
            f"env_id={env_id!r} is not a MultiCrowdNav id; allowed: 'R<robots>H<humans>' such as 'R5H20'"
        )
    return int(match.group(1)), int(match.group(2))


def _refuse_what_the_scenes_draw(top: Mapping[str, Any], human_policy: Any) -> None:
    """ValueError for an explicit ``scenario`` or ``human.policy`` beside a scene distribution, which draws both
    for every episode (the explicit value would be ignored, and a run's labels would name it)."""
    given = {"scenario": top.get("scenario"), "human.policy": human_policy}
    for name, value in given.items():
        if value is not None:
            where = "scenes.scenes[i].scenario" if name == "scenario" else "scenes.scenes[i].human_policies"
            raise ValueError(f"{name}={value!r} is not allowed with scenes=...: a scene distribution draws the "
                             f"{name} of every episode ({where}); set it there, or drop scenes")


def make_config(base: str | MultiCrowdNavConfig | None = None, **overrides: Any) -> MultiCrowdNavConfig:
    """Build a config from an env id (or a config) and keyword overrides.

    Nested fields can be overridden with a mapping (``human={"policy": "sf"}``) or with a dotted key in a
    mapping passed by ``**`` (``**{"human.policy": "sf"}``).

    :param base: ``"R5H20"``-style id, an existing config, or None for the defaults
    :param overrides: top-level fields of :class:`MultiCrowdNavConfig`
    """
    if base is None:
        fields: dict[str, Any] = {}
    elif isinstance(base, MultiCrowdNavConfig):
        fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    else:
        n_robots, n_humans = parse_env_id(base)
        fields = {"n_robots": n_robots, "n_humans": n_humans}
        if n_humans == 0 and "scenario" not in overrides:  # an explicit scenario (R3H0 in a corridor) wins
            fields["scenario"] = "multi_robot"
    nested: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    for key, value in overrides.items():
        if "." in key:
            head, tail = key.split(".", 1)
            nested.setdefault(head, {})[tail] = value
        else:
            top[key] = value
    human_override = top.get("human")
    nested_policy = nested.get("human", {}).get("policy")
    if nested_policy is None and isinstance(human_override, Mapping):
        nested_policy = human_override.get("policy")
    unknown = (set(top) | set(nested)) - {f.name for f in dataclasses.fields(MultiCrowdNavConfig)}
    if unknown:
        suggest_unknown(MultiCrowdNavConfig, unknown, "")
    schema = dict(config_schema(MultiCrowdNavConfig))
    for head in nested:
        if head in schema and schema[head].kind not in ("nested", "optional_nested"):
            tail = next(iter(nested[head]))
            raise ValueError(f"config key {head + '.' + tail!r} is not allowed: {head} is a value, not a nested "
                             f"config; set {head}=... itself")
    if "scenes" in nested:  # scenes.robots: [1, 3] updates the distribution given (or the base's)
        current = top.pop("scenes", fields.get("scenes"))
        if current is None:
            start: dict[str, Any] = {}
        elif isinstance(current, Mapping):
            start = dict(current)
        else:
            start = {f.name: getattr(current, f.name) for f in dataclasses.fields(current)}
        top["scenes"] = {**start, **nested.pop("scenes")}
    nested_classes = [(name, check.low) for name, check in schema.items() if check.kind == "nested"]
    for name, cls in nested_classes:
        current = fields.get(name)
        update = dict(nested.pop(name, {}))
        if name in top:
            value = top.pop(name)
            if isinstance(value, Mapping):
                update = {**dict(value), **update}
            else:
                current = value
        if update:
            start = dataclasses.asdict(current) if isinstance(current, cls) else {}
            unknown_nested = set(update) - {f.name for f in dataclasses.fields(cls)}
            if unknown_nested:
                suggest_unknown(cls, unknown_nested, f"{name}.")
            fields[name] = cls(**{**start, **update})
        elif current is not None:
            fields[name] = current
    if nested:
        suggest_unknown(MultiCrowdNavConfig, set(nested), "")
    fields.update(top)
    if fields.get("scenes") is not None:
        _refuse_what_the_scenes_draw(top, nested_policy)
    if "n_humans" in top:
        check_int("n_humans", top["n_humans"], 0, 5000)
    if "n_humans" in top and top["n_humans"] > 0 and "scenario" not in top:
        if fields.get("scenario") == "multi_robot":
            fields["scenario"] = "circle_crossing"
    return MultiCrowdNavConfig(**fields)
