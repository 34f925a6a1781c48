"""Classical robot controllers (ORCA, social force) that act from each robot's own observation (and the map).

They are drop-in replacements for a trained model wherever a :class:`~sb3_multisoc.evaluation.Controller`
is accepted (``sb3-multisoc evaluate orca ...``, ``evaluate(ORCARobotController, "R5H20")``) and see
what a learned policy sees: the filled node slots of the observation (see :mod:`multicrowdnav.observation`),
nothing else of the other entities; in a scene with obstacles they also know its static map, as the humans do
(below). Each robot plans on its own, in its own frame:

* positions: columns ``0:2`` of the filled rows of ``nodes`` (slot 0 is the robot itself, at the origin);
* velocities: the robot's own from ``ego[2:4]``; every other entity's from its first constant-velocity
  prediction, ``(nodes[:, 2:4] - nodes[:, 0:2]) / time_step`` (zero when the observation has no
  predictions);
* radii: the robot's own from ``ego[7]``; the observation carries no radius for the others, so they all get
  ``other_radius``;
* obstacles (scenes with obstacles): by default (``obstacle_map=True``) the scene's static map, as the humans
  know it. :meth:`~_ObservationController.configure` builds it from the config with the scenario registry
  (:func:`multicrowdnav.scenarios.make_scenario`, the scenario's walls plus ``config.obstacles``; cached per
  config). The ORCA robot then avoids the polygons with RVO2's obstacle lines (hard constraints, the humans'
  ``human.time_horizon_obst``), the social-force robot gets the humans' wall term (``human.sf_wall_a``,
  ``sf_wall_b``), and the observed obstacle points are left out: the map replaces them, and they would take
  neighbour slots from the entities. The robot's world position (``ego[0:2]``) places its scene on the map.
  The map is prior knowledge the observation does not hold (walls out of sight included), as for the humans.
  Without the map (``obstacle_map=False``, or before any ``configure``), the obstacle nodes (the
  ``is_obstacle`` label) are static discs of radius ``obstacle_radius`` (default 0: the sensed point of a wall's
  or pillar's surface) with zero velocity, avoided like the entities. The robot senses the nearest point of
  every visible edge each step, so the points slide along a wall as it moves and keep it away from the surface.
  In a scene without obstacles the map is empty and nothing of this runs (the actions are those of a
  controller without the feature);
* preferred velocity: straight to the goal (``ego[4:6]``) at ``v_pref`` (``ego[8]``), slowing down within
  the last step so as not to overshoot it (:func:`multicrowdnav.world.goal_velocity`); ``velocity(observation,
  preferred=v)`` plans towards another one (the safety shield of :mod:`sb3_multisoc.evaluation.shield` gives another
  controller's velocity).

They plan holonomic velocities. On unicycle robots (``robot.kinematics="unicycle"``, learnt from
``configure(config)``) each planned velocity becomes the command of
:func:`multicrowdnav.controllers.robot_action`: turn towards it by at most ``robot.max_rotation`` and drive
forwards at its speed scaled down by the heading error left after the turn (turning on the spot beyond 45
degrees).

Both classes are their own picklable factories (``evaluate(..., n_workers=4)`` pickles the class); use
:func:`functools.partial` for other parameters.
"""

from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence

import numba
import numpy as np

from multicrowdnav.config import HumanConfig, MultiCrowdNavConfig, RobotConfig
from multicrowdnav.controllers import robot_action
from multicrowdnav.humans import orca_velocities, social_force_velocities
from multicrowdnav.humans.agents import AgentArrays
from multicrowdnav.humans.orca import orca_kernel, orca_obstacles
from multicrowdnav.observation import ObservationLayout
from multicrowdnav.obstacles import ObstacleMap
from multicrowdnav.scenarios import make_scenario
from multicrowdnav.world import goal_velocity

__all__ = ["ORCARobotController", "ObservedScene", "SocialForceRobotController", "observed_scene", "scene_obstacles",
           "split_rows"]


class ObservedScene:
    """The scene one robot reconstructs from its observation, in its own frame (robot at the origin).

    :param position: (n, 2) positions relative to the robot [m]; row 0 is the robot
    :param velocity: (n, 2) velocities [m/s]; row 0 is the robot's own, the others are estimated
    :param is_human: (n,) bool, the ``is_human`` label of each row
    :param goal: (2,) the robot's goal relative to its position [m]
    :param radius: the robot's radius [m]
    :param v_pref: the robot's preferred (maximum) speed [m/s]
    :param is_obstacle: (n,) bool, the ``is_obstacle`` label of each row (obstacle points, static); None: no row
        is one (a scene without obstacles)
    """

    __slots__ = ("goal", "is_human", "is_obstacle", "position", "radius", "v_pref", "velocity")

    def __init__(
        self,
        position: np.ndarray,
        velocity: np.ndarray,
        is_human: np.ndarray,
        goal: np.ndarray,
        radius: float,
        v_pref: float,
        is_obstacle: np.ndarray | None = None,
    ) -> None:
        self.position = position
        self.velocity = velocity
        self.is_human = is_human
        self.goal = goal
        self.radius = radius
        self.v_pref = v_pref
        self.is_obstacle = np.zeros(position.shape[0], dtype=bool) if is_obstacle is None else is_obstacle

    @property
    def n(self) -> int:
        """Number of entities in the scene, the robot included."""
        return self.position.shape[0]

    def without_obstacle_points(self, origin: np.ndarray) -> ObservedScene:
        """The scene without its obstacle rows, moved by ``origin`` (the robot's world position, to plan on the
        world-frame obstacle map).

        :param origin: (2,) added to every position [m]
        :return: a new scene; the robot stays row 0
        """
        keep = ~self.is_obstacle
        return ObservedScene(
            position=self.position[keep] + origin,
            velocity=self.velocity[keep],
            is_human=self.is_human[keep],
            goal=self.goal,
            radius=self.radius,
            v_pref=self.v_pref,
        )


def observed_scene(observation: Mapping[str, np.ndarray], time_step: float) -> ObservedScene:
    """Reconstruct the robot-relative scene of one robot from its observation alone.

    Only the filled slots (``node_mask > 0``) are used; padding rows are ignored whatever they hold.

    :param observation: one robot's observation (``ego``, ``nodes``, ``node_mask``, ...)
    :param time_step: step between the current and the first predicted position [s]
    :return: the scene (see :class:`ObservedScene`)
    """
    ego = np.asarray(observation["ego"], dtype=np.float64)
    nodes = np.asarray(observation["nodes"], dtype=np.float64)
    filled = np.asarray(observation["node_mask"]) > 0.5
    filled[0] = True  # slot 0 is always the robot itself
    rows = nodes[filled]
    layout = ObservationLayout.from_observation(observation)
    position = rows[:, layout.node_position(0)].copy()
    if layout.n_predictions >= 1:
        velocity = (rows[:, layout.node_position(1)] - position) / time_step
    else:
        velocity = np.zeros_like(position)
    velocity[0] = ego[layout.EGO_VELOCITY]
    is_obstacle = rows[:, layout.label_obstacle] > 0.5 if layout.has_obstacles else None
    if is_obstacle is not None:
        velocity[is_obstacle] = 0.0  # static (their predictions are their position)
    return ObservedScene(
        position=position,
        velocity=velocity,
        is_human=rows[:, layout.label_human] > 0.5,
        goal=ego[layout.EGO_GOAL].copy(),
        radius=float(ego[layout.EGO_RADIUS]),
        v_pref=float(ego[layout.EGO_V_PREF]),
        is_obstacle=is_obstacle,
    )


def split_rows(batch: Mapping[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
    """One observation per row of a batch (``key -> (m, ...)`` arrays): views of the rows, as the env gives them.

    :param batch: observations stacked on a leading robot axis
    :return: ``m`` dicts ``key -> row``
    """
    keys = list(batch)
    arrays = [np.asarray(batch[key]) for key in keys]
    n = arrays[0].shape[0] if arrays else 0
    return [dict(zip(keys, (a[i] for a in arrays), strict=True)) for i in range(n)]


@numba.njit(cache=True)
def _orca_observed_batch(
    ego: np.ndarray,
    nodes: np.ndarray,
    node_mask: np.ndarray,
    preferred: np.ndarray,
    columns: tuple[int, int, int],
    radii: tuple[float, float, float],
    time_step: float,
    on_map: bool,
    params: tuple[float, int, float, float, float, float],
    obstacles: tuple | None,
) -> np.ndarray:
    """:meth:`ORCARobotController.plan_velocity` of ``m`` robots in one call: each robot's
    :func:`observed_scene` (without its obstacle points and moved to the world frame when ``on_map``), then one
    ORCA step of the robot alone, the same arithmetic in the same order.

    :param ego: (m, EGO_SIZE) the robots' ``ego`` rows
    :param nodes: (m, N, F) their ``nodes``
    :param node_mask: (m, N) their ``node_mask``
    :param preferred: (m, 2) float64 preferred velocities [m/s]
    :param columns: the ``nodes`` columns ``(x of the position, x of the first prediction or -1, is_obstacle or
        -1)``
    :param radii: ``(other_radius, obstacle_radius, margin)`` [m]
    :param time_step: step between the position and the first prediction [s]
    :param on_map: plan on the map's (world) frame without the obstacle points
    :param params: ORCA's parameters in :class:`~multicrowdnav.humans.orca.OrcaParams`' order
    :param obstacles: the map's ORCA edges (:meth:`OrcaObstacles.kernel_arrays`), or None
    :return: (m, 2) float64 planned velocities [m/s]
    """
    position_col, prediction_col, obstacle_col = columns
    other_radius, obstacle_radius, margin = radii
    m, n_slots = node_mask.shape
    out = np.empty((m, 2))
    rows = np.empty(n_slots, dtype=np.int64)
    for r in range(m):
        n = 0
        for slot in range(n_slots):
            if slot > 0 and not node_mask[r, slot] > 0.5:
                continue
            if on_map and obstacle_col >= 0 and nodes[r, slot, obstacle_col] > 0.5:
                continue
            rows[n] = slot
            n += 1
        position = np.empty((n, 2))
        velocity = np.zeros((n, 2))
        radius = np.empty(n)
        for k in range(n):
            row = nodes[r, rows[k]]
            px = np.float64(row[position_col])
            py = np.float64(row[position_col + 1])
            is_obstacle = obstacle_col >= 0 and row[obstacle_col] > 0.5
            if prediction_col >= 0 and not is_obstacle:
                velocity[k, 0] = (np.float64(row[prediction_col]) - px) / time_step
                velocity[k, 1] = (np.float64(row[prediction_col + 1]) - py) / time_step
            if on_map:
                px = px + np.float64(ego[r, 0])
                py = py + np.float64(ego[r, 1])
            position[k, 0] = px
            position[k, 1] = py
            radius[k] = (obstacle_radius if is_obstacle else other_radius) + margin
        velocity[0, 0] = ego[r, 2]
        velocity[0, 1] = ego[r, 3]
        radius[0] = np.float64(ego[r, 7]) + margin
        preferences = np.zeros((n, 2))
        preferences[0, 0] = preferred[r, 0]
        preferences[0, 1] = preferred[r, 1]
        max_speed = np.full(n, np.float64(ego[r, 8]))
        candidate = np.ones((n, n), dtype=np.bool_)
        update = np.zeros(n, dtype=np.bool_)
        update[0] = True
        planned = orca_kernel((position, velocity, preferences, radius, max_speed, candidate, update), params,
                               obstacles)
        out[r, 0] = planned[0, 0]
        out[r, 1] = planned[0, 1]
    return out


@functools.lru_cache(maxsize=32)
def scene_obstacles(config: MultiCrowdNavConfig) -> ObstacleMap | None:
    """The static obstacles of the scenes of ``config`` (its scenario's walls, then ``config.obstacles``), as the
    engine builds them; None in a scene without obstacles.

    Cached per config (configs are frozen and hashable): building a scenario can take a fraction of a second, and
    the same map object keeps RVO2's preprocessing of it (:func:`multicrowdnav.humans.orca.orca_obstacles`) cached.

    :param config: the env's config
    :return: the map, or None when it is empty
    """
    obstacles = make_scenario(config).obstacles
    return None if obstacles.empty else obstacles


def _check_positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0.0 and math.isfinite(value)):
        raise ValueError(f"{name}={value!r} is not allowed; expected a finite number > 0")
    return float(value)


def _check_non_negative(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and value >= 0.0 and math.isfinite(value)):
        raise ValueError(f"{name}={value!r} is not allowed; expected a finite number >= 0")
    return float(value)


class _ObservationController(ABC):
    """Base of the per-robot classical controllers: ``act`` maps every observation to one velocity.

    :param time_step: step between observations and between current and first predicted positions [s]
    :param other_radius: radius assumed for every observed entity [m]
    :param obstacle_radius: radius of the disc around each observed obstacle point [m] (without the map)
    :param obstacle_map: plan with the scene's static map from :meth:`configure` instead of the observed obstacle
        points (see the module docstring)
    """

    def __init__(
        self, time_step: float, other_radius: float, obstacle_radius: float = 0.0, obstacle_map: bool = True
    ) -> None:
        self.time_step = _check_positive("time_step", time_step)
        self.other_radius = _check_non_negative("other_radius", other_radius)
        self.obstacle_radius = _check_non_negative("obstacle_radius", obstacle_radius)
        if not isinstance(obstacle_map, bool):
            raise ValueError(f"obstacle_map={obstacle_map!r} is not allowed; expected True or False")
        self.obstacle_map = obstacle_map
        #: the env's robot config (from :meth:`configure`); None acts with holonomic velocities
        self.robot: RobotConfig | None = None
        #: the scene's static obstacles in the world frame (from :meth:`configure`, with ``obstacle_map``); None:
        #: none, or plan with the observed obstacle points
        self.obstacles: ObstacleMap | None = None
        #: the env's human config (from :meth:`configure`): the obstacle settings the robot shares with the humans
        self.human: HumanConfig | None = None

    def configure(self, config: MultiCrowdNavConfig, obstacles: ObstacleMap | None = None) -> None:
        """Take the env's time step, which spaces the observation's predictions, the robots' kinematics, and the
        scene's static obstacles with the humans' settings for them (called by the evaluation).

        :param config: the env's config
        :param obstacles: the scene's map where the caller holds it (a training engine's), so that it is not
            built again from ``config``; None builds it (:func:`scene_obstacles`)
        """
        self.time_step = _check_positive("time_step", config.time_step)
        self.robot = config.robot
        self.human = config.human
        if not self.obstacle_map:
            self.obstacles = None
        elif obstacles is not None:
            self.obstacles = None if obstacles.empty else obstacles
        else:
            self.obstacles = scene_obstacles(config)

    def reset(self, agents: Sequence[str]) -> None:  # noqa: B027 - the Controller protocol's hook
        """Stateless: nothing to reset."""

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """One action per live robot, each computed from that robot's observation only.

        :param observations: agent name -> observation
        :return: agent name -> (2,) float32 velocity [m/s], or unicycle ``(speed [m/s], rotation [rad])``
        """
        if self.robot is None or self.robot.kinematics == "holonomic":
            return {agent: self.velocity(obs) for agent, obs in observations.items()}
        return {agent: robot_action(self.velocity(obs), obs, self.robot) for agent, obs in observations.items()}

    def act_batch(self, observations: Mapping[str, np.ndarray], rows: np.ndarray,
                  episode_starts: np.ndarray) -> np.ndarray:
        """:meth:`act` for ``m`` robots of several episodes (the batched evaluation), row by row: the same actions.

        :param observations: key -> (m, ...) arrays, one row per live robot
        :param rows: (m,) ids of the robots' slots (unused: the controller is stateless)
        :param episode_starts: (m,) bool (unused)
        :return: (m, 2) float32 actions
        """
        split = split_rows(observations)
        if self.robot is None or self.robot.kinematics == "holonomic":
            return np.stack([self.velocity(obs) for obs in split])
        return np.stack([robot_action(self.velocity(obs), obs, self.robot) for obs in split])

    def velocity(self, observation: Mapping[str, np.ndarray], preferred: np.ndarray | None = None) -> np.ndarray:
        """The planned (holonomic) velocity of one robot, the action of a holonomic robot.

        :param observation: that robot's observation
        :param preferred: (2,) the robot's preferred velocity [m/s]; None: straight to the goal (the module
            docstring). The safety shield (:mod:`sb3_multisoc.evaluation.shield`) passes another controller's
            velocity here
        :return: (2,) float32 velocity [m/s]
        """
        return self.plan_velocity(observation, preferred).astype(np.float32)

    def plan_velocity(self, observation: Mapping[str, np.ndarray], preferred: np.ndarray | None = None) -> np.ndarray:
        """:meth:`velocity` in float64, before the rounding to the action's float32.

        :param observation: that robot's observation
        :param preferred: (2,) the robot's preferred velocity [m/s]; None: straight to the goal
        :return: (2,) float64 velocity [m/s]
        """
        scene = observed_scene(observation, self.time_step)
        if self.obstacles is not None:  # plan in the map's (world) frame, the map replacing the obstacle points
            origin = np.asarray(observation["ego"], dtype=np.float64)[ObservationLayout.EGO_POSITION]
            scene = scene.without_obstacle_points(origin)
        n = scene.n
        preferences = np.zeros((n, 2))  # the others' are unused: only the robot is planned
        if preferred is None:
            preferences[0] = goal_velocity(scene.goal[None], np.array([scene.v_pref]), self.time_step)[0]
        else:
            preferences[0] = np.asarray(preferred, dtype=np.float64).reshape(2)
        radius = np.where(scene.is_obstacle, self.obstacle_radius, self.other_radius) + self.radius_margin
        radius[0] = scene.radius + self.radius_margin
        update = np.zeros(n, dtype=bool)
        update[0] = True  # only the robot is planned; the others keep their observed velocities
        agents = AgentArrays(scene.position, scene.velocity, preferences, radius, np.full(n, scene.v_pref),
                             np.ones((n, n), bool), update)
        velocities = self._plan(agents)
        return np.array(velocities[0], dtype=np.float64)

    #: added to every radius [m] (a safety margin)
    radius_margin: float = 0.0

    def _shared(self, name: str, value: float | None) -> float:
        """An obstacle setting: ``value``, else the humans' field ``name`` (default config before ``configure``)."""
        if value is not None:
            return value
        return float(getattr(HumanConfig() if self.human is None else self.human, name))

    @abstractmethod
    def _plan(self, agents: AgentArrays) -> np.ndarray:
        """New velocities (n, 2) [m/s] of the reconstructed scene (row 0, the robot, is the action).

        :param agents: the scene's entities, the robot first: observed positions and velocities, preferred
            velocities (the robot's towards its goal, zero for the others), radii with the margin, speed limits
            (``v_pref``), everyone taking everyone into account, and only the robot to plan
        """


class ORCARobotController(_ObservationController):
    """Every robot runs ORCA towards its goal among the entities it observes.

    The robot is agent 0 of a small ORCA problem holding the filled observation slots; only it is updated
    (``multicrowdnav.humans.orca_velocities`` with RVO2 2.0 semantics). Radii are enlarged by
    ``safety_space``; the speed limit is the robot's ``v_pref``.

    Responsibility: ORCA is reciprocal, so by default (``responsibility=0.5``, RVO2) the robot takes half of the
    avoidance of every neighbour. Humans ignore robots by default, so a robot sharing half the effort with a
    human that does not reciprocate avoids it less than it should (it re-plans every step, which recovers
    part of it); ``responsibility=1`` (the built-in ``orca-full``) takes all of it.

    Obstacles: with the scene's map (``obstacle_map``, the default) the robot avoids its edges as the ORCA humans
    do, with RVO2's obstacle lines (full responsibility, hard in the fallback LP) within ``time_horizon_obst *
    v_pref + radius``, and ignores the observed obstacle points. Without the map the obstacle points are
    neighbours like the entities (static agents, under the same responsibility and neighbour limit).

    :param time_step: step of the env and of the first prediction [s] (the env's ``time_step``)
    :param other_radius: radius assumed for every observed entity [m]
    :param neighbor_dist: neighbour cut-off on the centre distance [m]
    :param max_neighbors: maximum number of neighbours (nearest first)
    :param time_horizon: ORCA time horizon [s]
    :param safety_space: margin added to every radius [m]
    :param responsibility: share of the avoidance of each neighbour the robot takes, in (0, 1]
    :param obstacle_radius: radius of the disc around each observed obstacle point [m] (without the map)
    :param obstacle_map: avoid the scene's static map (from ``configure``) with RVO2's obstacle lines instead of
        the observed obstacle points
    :param time_horizon_obst: ORCA time horizon for the map's obstacles [s]; None: the humans'
        (``config.human.time_horizon_obst``, 5 s by default)
    """

    def __init__(
        self,
        time_step: float = 0.25,
        other_radius: float = 0.3,
        neighbor_dist: float = 10.0,
        max_neighbors: int = 10,
        time_horizon: float = 5.0,
        safety_space: float = 0.1,
        responsibility: float = 0.5,
        obstacle_radius: float = 0.0,
        obstacle_map: bool = True,
        time_horizon_obst: float | None = None,
    ) -> None:
        super().__init__(time_step, other_radius, obstacle_radius, obstacle_map)
        self.time_horizon_obst = None if time_horizon_obst is None else _check_positive(
            "time_horizon_obst", time_horizon_obst
        )
        self.neighbor_dist = _check_non_negative("neighbor_dist", neighbor_dist)
        if isinstance(max_neighbors, bool) or not isinstance(max_neighbors, int) or max_neighbors < 0:
            raise ValueError(f"max_neighbors={max_neighbors!r} is not allowed; expected an integer >= 0")
        self.max_neighbors = max_neighbors
        self.time_horizon = _check_positive("time_horizon", time_horizon)
        self.safety_space = _check_non_negative("safety_space", safety_space)
        if isinstance(responsibility, bool) or not isinstance(responsibility, (int, float)) or not (
            0.0 < responsibility <= 1.0
        ):
            raise ValueError(f"responsibility={responsibility!r} is not allowed; expected a number in (0, 1]")
        self.responsibility = float(responsibility)

    @property
    def radius_margin(self) -> float:  # type: ignore[override]
        return self.safety_space

    def plan_velocities(self, observations: Mapping[str, np.ndarray],
                        preferred: np.ndarray | None = None) -> np.ndarray:
        """:meth:`plan_velocity` of ``m`` robots in one compiled call: the same velocities, bit for bit.

        :param observations: key -> (m, ...) arrays, one row per robot
        :param preferred: (m, 2) preferred velocities [m/s]; None: each straight to its goal
        :return: (m, 2) float64 velocities [m/s]
        """
        ego = np.ascontiguousarray(observations["ego"])
        nodes = np.ascontiguousarray(observations["nodes"])
        node_mask = np.ascontiguousarray(observations["node_mask"])
        if ego.shape[0] == 0:
            return np.zeros((0, 2))
        layout = ObservationLayout.from_width(nodes.shape[1], nodes.shape[2])
        if preferred is None:
            to_goal = np.asarray(ego[:, ObservationLayout.EGO_GOAL], dtype=np.float64)
            preferred = goal_velocity(to_goal, np.asarray(ego[:, ObservationLayout.EGO_V_PREF], dtype=np.float64),
                                      self.time_step)
        preferred = np.ascontiguousarray(preferred, dtype=np.float64).reshape(ego.shape[0], 2)
        columns = (layout.node_position(0).start,
                   layout.node_position(1).start if layout.n_predictions >= 1 else -1,
                   layout.columns.is_obstacle)
        on_map = self.obstacles is not None
        return _orca_observed_batch(
            ego, nodes, node_mask, preferred, columns,
            (self.other_radius, self.obstacle_radius, self.radius_margin), self.time_step, on_map,
            (float(self.neighbor_dist), int(self.max_neighbors), float(self.time_horizon), float(self.time_step),
             float(self.responsibility), float(self._shared("time_horizon_obst", self.time_horizon_obst))),
            orca_obstacles(self.obstacles).kernel_arrays() if on_map else None,
        )

    def act_batch(self, observations: Mapping[str, np.ndarray], rows: np.ndarray,
                  episode_starts: np.ndarray) -> np.ndarray:
        """:meth:`act` for ``m`` robots of several episodes, in one compiled call (:meth:`plan_velocities`): the
        same actions as row by row.

        :param observations: key -> (m, ...) arrays, one row per live robot
        :param rows: (m,) ids of the robots' slots (unused: the controller is stateless)
        :param episode_starts: (m,) bool (unused)
        :return: (m, 2) float32 actions
        """
        velocities = self.plan_velocities(observations).astype(np.float32)  # as velocity() rounds them
        if self.robot is None or self.robot.kinematics == "holonomic":
            return velocities
        return np.stack([robot_action(v, obs, self.robot) for v, obs in zip(velocities, split_rows(observations),
                                                                             strict=True)])

    def _plan(self, agents: AgentArrays) -> np.ndarray:
        return orca_velocities(
            *agents,
            self.neighbor_dist,
            self.max_neighbors,
            self.time_horizon,
            self.time_step,
            responsibility=self.responsibility,
            obstacles=self.obstacles,
            time_horizon_obst=self._shared("time_horizon_obst", self.time_horizon_obst),
        )


class SocialForceRobotController(_ObservationController):
    """Every robot follows the social force model towards its goal, repelled by the entities it observes.

    ``v <- clip(v + dt (KI (v_goal - v) + sum_k A exp((r + r_k - d_k) / B) n_k), v_pref)`` with the robot's
    current velocity ``v`` from ``ego``'s velocity (``multicrowdnav.humans.social_force_velocities``, the model
    the humans use). ``v_goal`` is the preferred velocity of the module docstring. With the scene's map
    (``obstacle_map``, the default) every obstacle adds the humans' wall term ``A_w exp((r - d_w) / B_w)`` from
    its nearest point, and the observed obstacle points are left out; without it they repel as entities do.

    :param time_step: integration step, the env's ``time_step`` [s]
    :param other_radius: radius assumed for every observed entity [m]
    :param a: repulsion strength A [m/s^2]
    :param b: repulsion range B [m]
    :param ki: goal attraction gain KI [1/s]
    :param obstacle_radius: radius of the disc around each observed obstacle point [m] (without the map)
    :param obstacle_map: take the wall term of the scene's static map (from ``configure``) instead of the observed
        obstacle points
    :param wall_a: obstacle repulsion strength A_w [m/s^2]; None: the humans' (``config.human.sf_wall_a``)
    :param wall_b: obstacle repulsion range B_w [m]; None: the humans' (``config.human.sf_wall_b``)
    """

    def __init__(
        self,
        time_step: float = 0.25,
        other_radius: float = 0.3,
        a: float = 2.0,
        b: float = 1.0,
        ki: float = 1.0,
        obstacle_radius: float = 0.0,
        obstacle_map: bool = True,
        wall_a: float | None = None,
        wall_b: float | None = None,
    ) -> None:
        super().__init__(time_step, other_radius, obstacle_radius, obstacle_map)
        self.a = _check_non_negative("a", a)
        self.b = _check_positive("b", b)
        self.ki = _check_non_negative("ki", ki)
        self.wall_a = None if wall_a is None else _check_non_negative("wall_a", wall_a)
        self.wall_b = None if wall_b is None else _check_positive("wall_b", wall_b)

    def _plan(self, agents: AgentArrays) -> np.ndarray:
        return social_force_velocities(
            *agents,
            a=self.a,
            b=self.b,
            ki=self.ki,
            time_step=self.time_step,
            obstacles=self.obstacles,
            wall_a=self._shared("sf_wall_a", self.wall_a),
            wall_b=self._shared("sf_wall_b", self.wall_b),
        )
