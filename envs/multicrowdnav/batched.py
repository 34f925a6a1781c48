"""The MultiCrowdNav engine: ``n_copies`` worlds stepped together, in both modes.

:class:`BatchedMultiCrowdNav` keeps ``n_copies`` worlds in one :class:`~multicrowdnav.world.WorldBatch`
(arrays with a leading copy axis) and runs each kernel (human policy, integration, sensing, prediction,
reward, observations) once over all copies. Per-copy Python runs only on events: a robot reaching its goal
or colliding, a human reaching its goal (new goal), a copy hitting the time limit.

It is the only step path. :class:`~multicrowdnav.MultiCrowdNavEnv` is a PettingZoo adapter over an engine of
one copy, and the training vector env steps an engine of many. Every copy keeps its own
``np.random.Generator`` and draws in a fixed order, so copy ``c`` reseeded with ``s`` runs the episodes of a
``MultiCrowdNavEnv`` reset with seed ``s``, bit for bit.

Modes (``config.mode``):

* ``"respawn"``: a robot that reaches its goal or collides is respawned in the same step. With
  ``auto_reset=True`` (the vector env's use) a copy at ``max_steps`` is also reset in that step.
* ``"episode"``: a robot that finishes keeps its status, leaves the live set and moves as
  ``finished_robot_motion`` says; it gets no more reward. At ``max_steps`` the robots still active time out.
  Copies are not reset on their own (``auto_reset=False``): the caller resets them.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from .config import MultiCrowdNavConfig
from .humans import make_human_policy
from .humans.policies import MixedPolicy
from .kinematics import clip_unicycle, unicycle_command, unicycle_motion
from .observation import ObservationLayout, build_batch_observations
from .planning import WaypointPlanner
from .scenarios import RewardTerms, make_scenario
from .sensing import ObstacleNodes, sensor_parameters, visibility_matrices, wall_rays
from .world import ACTIVE, COLLIDED, REACHED_GOAL, STATUS_NAMES, TIMED_OUT, WorldBatch, clip_speed, goal_velocity

RENDER_MODES = ("rgb_array",)


def _look_ahead(config: MultiCrowdNavConfig) -> float:
    """``robot.waypoint_look_ahead`` [m] (0 for configs pickled before it existed)."""
    return getattr(config.robot, "waypoint_look_ahead", 0.0)


def _wall_rays(config: MultiCrowdNavConfig) -> int:
    """``robot.wall_rays`` (0 for configs pickled before it existed)."""
    return getattr(config.robot, "wall_rays", 0)


class Advance(NamedTuple):
    """What one :meth:`BatchedMultiCrowdNav.advance` returns; per-robot arrays are (n_copies, n_robots).

    :param observations: float32 arrays with a leading (n_copies * n_robots,) axis, every robot's (finished
        ones included), after respawns and resets
    :param rewards: float64 rewards (0 for robots that were not active)
    :param live: the robots that were live (in the episode) at the start of the step
    :param finished: robots that reached their goal or collided in this step
    :param truncated: (n_copies,) bool, copies that reached ``max_steps`` in this step
    :param infos: one info dict per robot, rows ``c * n_robots + j`` (those of robots that were not live hold
        nothing useful)
    """

    observations: dict[str, np.ndarray]
    rewards: np.ndarray
    live: np.ndarray
    finished: np.ndarray
    truncated: np.ndarray
    infos: list[dict[str, Any]]


class BatchedMultiCrowdNav:
    """``n_copies`` MultiCrowdNav simulators stepped together (see the module docstring for the modes).

    Row ``c * n_robots + j`` of every returned array (and item of every info list) is robot ``j`` of copy
    ``c``. In ``respawn`` mode with ``auto_reset``, :meth:`step` does what
    ``MarkovVectorEnv(MultiCrowdNavEnv(config))`` does for each copy:

    * a robot that reaches its goal or collides gets ``robot_episode_done``, ``final_status``,
      ``episode_return`` and ``terminal_observation`` in its info and is respawned (its row already holds the
      new episode's observation);
    * at ``max_steps`` every robot of the copy is truncated, gets the step's observation as
      ``terminal_observation`` (and ``final_status="timed_out"`` unless it finished in that step), and the copy
      is reset from its own random stream; the returned row and the reset's info keys are the new episode's.

    Terminations are always False there (a respawned robot is not a PettingZoo termination); an SB3 adapter
    marks ``robot_episode_done`` as terminal.

    :param config: simulator config
    :param n_copies: number of simulators
    :param render_mode: None or ``"rgb_array"`` (renders copy 0)
    :param auto_reset: reset a copy at its time limit inside :meth:`step`; default True in ``respawn`` mode.
        ``episode`` mode needs False.
    :param obstacle_layout: observations in the layout of a scene with obstacles (the ``is_obstacle`` label) even
        when this scene has none, as every scene of a distribution has; None: only in a scene with obstacles
    """

    def __init__(
        self,
        config: MultiCrowdNavConfig,
        n_copies: int,
        render_mode: str | None = None,
        auto_reset: bool | None = None,
        obstacle_layout: bool | None = None,
    ) -> None:
        if isinstance(n_copies, bool) or not isinstance(n_copies, int) or n_copies < 1:
            raise ValueError(f"n_copies={n_copies!r} must be an integer >= 1")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode={render_mode!r} is not supported; allowed: None, {list(RENDER_MODES)}")
        if auto_reset is None:
            auto_reset = config.mode == "respawn"
        if auto_reset and config.mode != "respawn":
            raise ValueError(
                f"auto_reset=True is not allowed with mode={config.mode!r}: an episode-mode copy ends when all its "
                "robots finished, and the caller resets it; allowed: auto_reset=False, or mode='respawn'"
            )
        look_ahead = config.robot.waypoint_look_ahead
        if look_ahead > 0.0 and not config.robot.waypoints:
            raise ValueError(f"robot.waypoint_look_ahead={look_ahead!r} needs robot.waypoints=True (the point is taken "
                             "along the planned path); allowed: robot.waypoints=True, or waypoint_look_ahead=0")
        self.config = config
        self.n_copies = n_copies
        self.n_robots = config.n_robots
        self.n_envs = n_copies * config.n_robots
        self.render_mode = render_mode
        self.auto_reset = bool(auto_reset)
        v = np.float32(config.robot.v_pref)
        if config.robot.kinematics == "unicycle":  # (speed [m/s], rotation [rad]), CrowdNav++'s ActionRot
            high = np.array([v, config.robot.max_rotation], dtype=np.float32)
            self.action_space = spaces.Box(-high, high, dtype=np.float32)
        else:  # velocity (vx, vy) [m/s]
            self.action_space = spaces.Box(-v, v, shape=(2,), dtype=np.float32)
        self.scenario = make_scenario(config)
        self.human_policy = make_human_policy(config.human, n_copies)
        self.batch = WorldBatch(n_copies, config.n_robots, config.n_humans, config.time_step, self.scenario.obstacles,
                                robot_heading_is_state=config.robot.kinematics == "unicycle")
        # the layout with obstacle nodes only in a scene with obstacles (after the scenario, which builds them)
        if obstacle_layout is None:
            obstacle_layout = not self.batch.obstacles.empty
        elif not obstacle_layout and not self.batch.obstacles.empty:
            raise ValueError("obstacle_layout=False is not allowed in a scene with obstacles")
        #: the observations have the ``is_obstacle`` label (always in a scene with obstacles)
        self.obstacle_layout = bool(obstacle_layout)
        self.observation_space = self.layout.space()
        self._sensor_range, self._fov, self.human_targets = sensor_parameters(config)
        self._rngs = [np.random.default_rng() for _ in range(n_copies)]
        n = config.n_entities
        self._sees = np.zeros((n_copies, n, n), dtype=bool)
        self._predictions = np.zeros((n_copies, n, config.n_predictions, 2))
        self._robot_return = np.zeros((n_copies, config.n_robots))
        self._trail: deque[np.ndarray] = deque(maxlen=20)  # copy 0's positions, for render()
        self._has_reset = False
        #: :meth:`render` draws a legend (robots, fields of view, goals, humans seen and unseen, finished robots)
        self.legend = True
        #: the map planner of ``robot.waypoints`` (None: no waypoints, or a scene without obstacles)
        self.planner: WaypointPlanner | None = None
        if config.robot.waypoints and not self.batch.obstacles.empty:
            # the look-ahead point keeps the path's clearance: with the radius alone, heading for it cut corners
            self.planner = WaypointPlanner(self.batch.obstacles, config.robot.radius + config.robot.waypoint_margin)
            shape = (n_copies, config.n_robots)
            #: (n_copies, n_robots, n_nodes) distance from each graph node to each robot's goal [m]
            self.node_distance = np.zeros(shape + (self.planner.n_nodes,))
            #: (n_copies, n_robots, 2) each robot's next waypoint [m]
            self.waypoint = np.zeros(shape + (2,))
            #: (n_copies, n_robots) length of each robot's shortest path to its goal [m]
            self.path_distance = np.zeros(shape)
            #: (n_copies, n_robots) straight distance to the goal, as the planner measured it [m]
            self.straight_distance = np.zeros(shape)
            if look_ahead > 0.0:
                #: (n_copies, n_robots, 2) each robot's look-ahead point (robot.waypoint_look_ahead) [m]
                self.look_ahead_point = np.zeros(shape + (2,))

    def __setstate__(self, state: dict) -> None:
        # resumable training states pickled before the engine ran both modes: one human policy per copy
        if "human_policies" in state:
            policies = state.pop("human_policies")
            policy = make_human_policy(state["config"].human, state["n_copies"])
            if isinstance(policy, MixedPolicy):
                policy.uses_orca = np.stack([p.uses_orca for p in policies])
            state["human_policy"] = policy
            state["auto_reset"] = True
            state["human_targets"] = state.pop("_human_targets")
        self.__dict__.update(state)
        if not hasattr(self.scenario, "obstacles"):  # pickled before obstacles existed
            self.scenario.obstacles = self.batch.obstacles
        planner = state.get("planner")
        if planner is not None and not hasattr(planner, "real"):  # pickled before free points: the same graph, rebuilt
            self.planner = WaypointPlanner(self.batch.obstacles, planner.clearance)

    @property
    def layout(self) -> ObservationLayout:
        """The layout of the observations, declared by the config and :attr:`obstacle_layout` (the obstacle label
        in a scene with obstacles, or when asked for)."""
        # a state pickled before obstacle_layout existed has the obstacle label exactly when it has obstacles
        obstacles = getattr(self, "obstacle_layout", False) or not self.batch.obstacles.empty
        return ObservationLayout.for_scene(1 + self.config.max_observed, self.config.n_predictions, obstacles,
                                           _wall_rays(self.config))

    @property
    def rngs(self) -> list[np.random.Generator]:
        """One random stream per copy (``rngs[c]`` draws copy ``c``'s scenes): reseeded by :meth:`reset` with a
        seed, and carried on when an unseeded reset continues the episode stream (a new scene's engine can take
        the old engine's list). Stored as ``_rngs``, the attribute pickled and snapshotted states hold."""
        return self._rngs

    @rngs.setter
    def rngs(self, value: list[np.random.Generator]) -> None:
        self._rngs = value

    @property
    def has_reset(self) -> bool:
        """Whether :meth:`reset` has been called (stepping needs it). Stored as ``_has_reset``, the attribute
        pickled states hold."""
        return self._has_reset

    # ------------------------------------------------------------------ API
    def reset(self, seeds: Sequence[int | None] | None = None) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
        """Reset every copy; copy ``c`` is reseeded with ``seeds[c]`` unless that is None.

        :param seeds: None, or one seed (or None) per copy
        :return: ``(observations, infos)``: float32 arrays with a leading (n_copies * n_robots,) axis and one
            info dict per robot
        """
        if seeds is not None and len(seeds) != self.n_copies:
            raise ValueError(f"seeds has {len(seeds)} entries; expected one per copy ({self.n_copies}) or None")
        for c in range(self.n_copies):
            if seeds is not None and seeds[c] is not None:
                self._rngs[c] = np.random.default_rng(seeds[c])
            self._reset_world(c)
        self._has_reset = True
        self.sense()
        obs, n_unobserved = self.observe()
        return obs, [self._reset_info(int(k)) for k in n_unobserved]

    def step(
        self, actions: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Advance every copy by one step (the vector env's call; every robot is live in ``respawn`` mode).

        :param actions: (n_copies * n_robots, 2) velocities (vx, vy) [m/s], clipped to v_pref (unicycle robots:
            ``(speed [m/s], rotation [rad])``, clipped to the action space); taken as float32, as SuperSuit's
            concatenation hands them over
        :return: ``(observations, rewards, terminations, truncations, infos)``: observation arrays as in
            :meth:`reset`; (n_copies * n_robots,) float32 rewards and bool flags; one info dict per robot
        """
        result = self._advance(self._check_actions(actions))
        rewards = result.rewards.astype(np.float32).reshape(self.n_envs)
        terminations = np.zeros(self.n_envs, dtype=bool)
        truncations = np.repeat(result.truncated, self.n_robots)
        return result.observations, rewards, terminations, truncations, result.infos

    def advance(self, velocity: np.ndarray, copy: bool = True) -> Advance:
        """Advance every copy by one step with the robots' commanded velocities.

        :param velocity: (n_copies, n_robots, 2) float64 finite velocities [m/s], clipped here to v_pref (unicycle
            robots: ``(speed [m/s], rotation [rad])`` commands, clipped to the action space); the rows of robots
            that are not active are ignored (they move as ``finished_robot_motion`` says)
        :param copy: work on a float64 copy, leaving the caller's array alone; False: ``velocity`` must be a
            (n_copies, n_robots, 2) float64 array of the caller's that the engine may clip in place (saves the
            copy of a fresh array)
        :return: the step's :class:`Advance`
        """
        return self._advance(np.array(velocity, dtype=np.float64) if copy else velocity)

    def _advance(self, velocity: np.ndarray) -> Advance:
        """:meth:`advance` with a (n_copies, n_robots, 2) float64 array of its own, clipped in place."""
        if not self._has_reset:
            raise RuntimeError("step() called before reset()")
        cfg = self.config
        batch = self.batch
        n_robots = self.n_robots
        active = batch.robot_status == ACTIVE
        # always all active in respawn mode: the masks below are then no-ops, skipped (count_nonzero: the cheap test)
        all_active = np.count_nonzero(active) == active.size
        velocity = self._robot_velocities(velocity, active, all_active)
        to_goal = batch.goal[:, :n_robots] - batch.position[:, :n_robots]
        prev_goal_distance = np.sqrt(np.einsum("cij,cij->ci", to_goal, to_goal))
        planner = getattr(self, "planner", None)
        if planner is not None:
            prev_detour = self.path_distance - self.straight_distance  # path minus straight distance [m]

        # humans decide from the state at the start of the step (visibility of the previous step)
        if batch.n_humans:
            candidate = self._sees & self.human_targets
            batch.velocity[:, n_robots:] = self.human_policy.velocities(batch, candidate)
        batch.velocity[:, :n_robots] = velocity
        batch.integrate(active)
        if batch.n_humans:
            arrivals = self.scenario.copies_with_arrivals(batch)
            if np.count_nonzero(arrivals):
                for c in np.flatnonzero(arrivals):
                    self.scenario.update_human_goals(batch.worlds[c], self._rngs[c])
        self.sense()

        terms = self.scenario.reward_batch(batch, prev_goal_distance, self._predictions, self._sees)
        if planner is not None:
            # progress along the path instead of the straight line: the detour the planner adds, as it shrinks
            detour = prev_detour - (self.path_distance - self.straight_distance)
            terms.reward[:] = np.where(terms.collided, terms.reward,
                                       terms.reward + cfg.reward.potential_factor * detour)
        rewards = terms.reward if all_active else np.where(active, terms.reward, 0.0)
        self._robot_return += rewards
        status = self.scenario.new_status(terms)
        finished = status != ACTIVE
        if not all_active:
            finished &= active
        any_finished = np.count_nonzero(finished) > 0
        if any_finished:
            batch.robot_status[finished] = status[finished]
        truncated = batch.step_counts >= cfg.max_steps
        any_truncated = np.count_nonzero(truncated) > 0
        if cfg.mode == "episode" and any_truncated:
            batch.robot_status[truncated[:, None] & active & ~finished] = TIMED_OUT
        infos = self._step_infos(terms)

        if cfg.mode == "respawn" and any_finished:
            for c in np.flatnonzero(finished.any(axis=1)):
                self._finish_robots(int(c), np.flatnonzero(finished[c]), bool(truncated[c]), infos)
        obs, n_unobserved = self.observe()
        for info, count in zip(infos, n_unobserved.tolist(), strict=True):
            info["n_unobserved"] = count
        if self.render_mode is not None:
            self._trail.append(batch.position[0].copy())
        if cfg.mode == "respawn" and any_truncated:
            for c in np.flatnonzero(truncated):
                self._end_copy(int(c), finished[c], obs, infos)
        return Advance(obs, rewards, active, finished, truncated, infos)

    def sense(self, copies: slice = slice(None)) -> None:
        """Recompute visibility, predictions and waypoints from the current state (after editing the state by hand).

        :param copies: the copies to sense (all by default)
        """
        batch = self.batch
        # with obstacles, walls block lines of sight (an empty map runs the plain kernel)
        visibility_matrices(batch.position[copies], batch.heading[copies], batch.radius[copies], self._sensor_range,
                            self._fov, self._sees[copies], obstacles=batch.obstacles)
        if not batch.obstacles.empty:
            if getattr(self, "_obstacle_nodes", None) is None:  # made on first use (engines pickled before it)
                self._obstacle_nodes = ObstacleNodes(batch.obstacles, self.n_copies, self.n_robots)
            self._obstacle_nodes.sense(batch.position[copies], batch.heading[copies], batch.radius[copies],
                                       self._sensor_range, self._fov, copies)
        batch.predict(self.config.n_predictions, out=self._predictions, copies=copies)
        if getattr(self, "planner", None) is not None:
            self._update_waypoints(copies)

    def reset_copy(self, c: int, seed: int | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Reset copy ``c`` alone, as :meth:`reset` resets each copy: a new scene from its random stream, then
        sensing; the other copies are left as they are.

        :param c: the copy, in ``[0, n_copies)``
        :param seed: reseed the copy's stream with it first; None: continue the stream
        :return: ``(obs, n_unobserved)`` of the copy's robots, as :meth:`observe` returns them
        """
        if seed is not None:
            self._rngs[c] = np.random.default_rng(seed)
        self._reset_world(c)
        self.sense(slice(c, c + 1))
        return self.observe(slice(c, c + 1))

    def observe(self, copies: slice = slice(None)) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Observations of every robot of ``copies`` from the current state and sensing.

        :return: ``(obs, n_unobserved)`` as :func:`~multicrowdnav.observation.build_batch_observations` returns
        """
        batch = self.batch
        points = count = None
        if not batch.obstacles.empty:  # the obstacle nodes sense() found
            points, count = self._obstacle_nodes.points[copies], self._obstacle_nodes.count[copies]
        elif getattr(self, "obstacle_layout", False):  # the layout with obstacles, without any obstacle node
            n_copies = batch.position[copies].shape[0]
            points = np.zeros((n_copies, self.n_robots, 0, 2))
            count = np.zeros((n_copies, self.n_robots), dtype=np.int64)
        goal = batch.goal[copies]
        look_ahead = _look_ahead(self.config)
        if getattr(self, "planner", None) is not None:  # robots observe their waypoints as their goals
            goal = goal.copy()
            goal[:, : self.n_robots] = self.look_ahead_point[copies] if look_ahead > 0.0 else self.waypoint[copies]
        elif look_ahead > 0.0:  # no obstacles: the path is the straight line, its look-ahead point on it
            goal = goal.copy()
            to_goal = goal[:, : self.n_robots] - batch.position[copies, : self.n_robots]
            distance = np.sqrt(np.einsum("cij,cij->ci", to_goal, to_goal))
            scale = np.minimum(1.0, look_ahead / np.maximum(distance, 1e-12))
            goal[:, : self.n_robots] = batch.position[copies, : self.n_robots] + to_goal * scale[..., None]
        rays = None
        n_rays = _wall_rays(self.config)
        if n_rays:  # the range profile of the static obstacles, over each robot's reach
            robots = slice(0, self.n_robots)
            reach = batch.radius[copies, robots] + self._sensor_range[robots]
            rays = wall_rays(batch.position[copies, robots], reach, n_rays, batch.obstacles)
        return build_batch_observations(
            batch.position[copies], batch.velocity[copies], goal, batch.heading[copies],
            batch.radius[copies], batch.v_pref[copies], self._predictions[copies], batch.kind == 0,
            self._sees[copies], self.n_robots, self.config.max_observed, points, count, rays,
        )

    def render(self) -> np.ndarray | None:
        """An RGB frame of copy 0 (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None:
            return None
        from .rendering import render_state

        trail = np.stack(self._trail) if self._trail else None
        paths = None
        if getattr(self, "planner", None) is not None:  # each robot's planned path, from where it is
            paths = []
            for j in range(self.n_robots):
                try:
                    paths.append(self.planner.path(self.batch.position[0, j], self.batch.goal[0, j]))
                except ValueError:  # a passage narrower than the margin: the straight line
                    paths.append(None)
        return render_state(self.batch.worlds[0], self.config, self._sees[0], self._predictions[0], trail, paths,
                            legend=getattr(self, "legend", True))

    def close(self) -> None:
        pass

    @property
    def visibility(self) -> np.ndarray:
        """(n_copies, n, n) bool: ``[c, i, k]`` True when entity ``i`` of copy ``c`` sees ``k``."""
        return self._sees

    @property
    def predictions(self) -> np.ndarray:
        """(n_copies, n, n_predictions, 2) constant-velocity predictions from the current state [m]."""
        return self._predictions

    # ------------------------------------------------------------------ steps
    def _check_actions(self, actions: np.ndarray) -> np.ndarray:
        """Validate flat actions and return them as (n_copies, n_robots, 2) float64 actions: velocities (vx, vy)
        [m/s], or (speed [m/s], rotation [rad]) for unicycle robots."""
        unicycle = self.config.robot.kinematics == "unicycle"
        what = "command (speed [m/s], rotation [rad])" if unicycle else "velocity (vx, vy) [m/s]"
        try:
            # as SuperSuit's concatenation hands them over: float32, then float64 in the simulator
            velocity = np.asarray(actions, dtype=np.float32).astype(np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"actions must be a numeric ({self.n_envs}, 2) array, one {what} per robot: "
                             f"{error}") from None
        if velocity.shape != (self.n_envs, 2):
            raise ValueError(
                f"actions have shape {velocity.shape}; expected ({self.n_envs}, 2): one {what} "
                f"per robot of each of the {self.n_copies} copies"
            )
        bad = np.flatnonzero(~np.isfinite(velocity).all(axis=1))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"action {i} (copy {i // self.n_robots}, robot {i % self.n_robots}) is {velocity[i].tolist()}; "
                "it must be finite (no NaN/inf)"
            )
        return velocity.reshape(self.n_copies, self.n_robots, 2)

    def _robot_velocities(self, velocity: np.ndarray, active: np.ndarray, all_active: bool) -> np.ndarray:
        """Commanded velocities clipped to v_pref, and the finished robots' own motion: (n_copies, n_robots, 2).

        Unicycle robots: ``velocity`` holds their ``(speed, rotation)`` commands; this clips them, sets the
        robots' new headings and returns the step's velocities (see :meth:`_unicycle_velocities`).
        """
        if self.config.robot.kinematics == "unicycle":
            return self._unicycle_velocities(velocity, active, all_active)
        batch = self.batch
        clip_speed(velocity.reshape(self.n_envs, 2), batch.v_pref[:, : self.n_robots].reshape(self.n_envs))
        if not all_active:
            finished = ~active
            motion = self.config.finished_robot_motion
            if motion == "stop":
                velocity[finished] = 0.0
            elif motion == "constant_velocity":
                velocity[finished] = batch.velocity[:, : self.n_robots][finished]
            else:  # goal_seeking
                to_goal = batch.goal[:, : self.n_robots][finished] - batch.position[:, : self.n_robots][finished]
                velocity[finished] = goal_velocity(to_goal, batch.v_pref[:, : self.n_robots][finished], batch.time_step)
        return velocity

    def _unicycle_velocities(self, command: np.ndarray, active: np.ndarray, all_active: bool) -> np.ndarray:
        """Unicycle step of the robots (:mod:`multicrowdnav.kinematics`): clip the (n_copies, n_robots, 2)
        ``(speed [m/s], rotation [rad])`` commands, give finished robots their own, turn the headings (state,
        written here: nothing reads them before the integration) and return the (n_copies, n_robots, 2) mean
        velocities [m/s] that end each robot's arc."""
        batch = self.batch
        robots = slice(0, self.n_robots)
        command = np.ascontiguousarray(command)  # so that ``flat`` is a view of it
        flat = command.reshape(self.n_envs, 2)
        max_rotation = self.config.robot.max_rotation
        clip_unicycle(flat, batch.v_pref[:, robots].reshape(self.n_envs), max_rotation)
        heading = batch.heading[:, robots]
        if not all_active:
            finished = ~active
            motion = self.config.finished_robot_motion
            if motion == "stop":
                command[finished] = 0.0
            elif motion == "constant_velocity":  # straight on at the signed speed along the heading
                theta = heading[finished]
                previous = batch.velocity[:, robots][finished]
                command[finished, 0] = previous[:, 0] * np.cos(theta) + previous[:, 1] * np.sin(theta)
                command[finished, 1] = 0.0
            else:  # goal_seeking: the straight-to-goal velocity, driven through the unicycle
                to_goal = batch.goal[:, robots][finished] - batch.position[:, robots][finished]
                desired = goal_velocity(to_goal, batch.v_pref[:, robots][finished], batch.time_step)
                command[finished] = unicycle_command(desired, heading[finished], max_rotation)
        velocity, new_heading = unicycle_motion(heading.reshape(self.n_envs), flat, batch.time_step)
        batch.heading[:, robots] = new_heading.reshape(self.n_copies, self.n_robots)
        return velocity.reshape(self.n_copies, self.n_robots, 2)

    def _plan_goals(self, c: int, robots: Sequence[int]) -> None:
        """Distances from every graph node to the new goals of ``robots`` of copy ``c`` (after a reset or respawn).

        :raises ValueError: when a robot's goal cannot be reached from its start, even on the free-space grid
        """
        assert self.planner is not None
        for j in robots:
            self.node_distance[c, j] = self.planner.goal_distances(self.batch.goal[c, j])
        _, length, _ = self.planner.waypoints(self.batch.position[c, list(robots)], self.batch.goal[c, list(robots)],
                                              self.node_distance[c, list(robots)])
        for j, value in zip(robots, length.tolist(), strict=True):
            if not np.isfinite(value):
                self._check_reachable(c, j)

    def _check_reachable(self, c: int, j: int) -> None:
        """A goal the inflated map cannot reach: an error when the free-space grid cannot either, else the robot
        heads straight for it (the margin is too wide for the passage it must take)."""
        from .obstacles import FreeSpace

        start, goal = self.batch.position[c, j], self.batch.goal[c, j]
        x0, y0, x1, y1 = self.batch.obstacles.bounds()
        bounds = (min(x0, start[0], goal[0]) - 1.0, min(y0, start[1], goal[1]) - 1.0,
                  max(x1, start[0], goal[0]) + 1.0, max(y1, start[1], goal[1]) + 1.0)
        grid = FreeSpace(self.batch.obstacles, float(self.batch.radius[c, j]), bounds, cell=0.1)
        if not grid.connected(start, goal):
            raise ValueError(
                f"robot {j} of copy {c}: its goal {goal.round(3).tolist()} cannot be reached from its start "
                f"{start.round(3).tolist()} around the scene's obstacles (robot.waypoints needs a path)"
            )

    def _update_waypoints(self, copies: slice) -> None:
        """Each robot's waypoint and path distance from the current positions (robot.waypoints)."""
        assert self.planner is not None
        n = self.n_robots
        position = self.batch.position[copies, :n]
        shape = position.shape
        look_ahead = _look_ahead(self.config)
        waypoint, path, straight, ahead = self.planner.plan(
            position.reshape(-1, 2), self.batch.goal[copies, :n].reshape(-1, 2),
            self.node_distance[copies].reshape(-1, self.planner.n_nodes), look_ahead,
        )
        if look_ahead > 0.0:
            self.look_ahead_point[copies] = ahead.reshape(shape)
        unplanned = ~np.isfinite(path)
        path[unplanned] = straight[unplanned]  # a passage narrower than the margin: straight for the goal
        self.waypoint[copies] = waypoint.reshape(shape)
        self.path_distance[copies] = path.reshape(shape[:2])
        self.straight_distance[copies] = straight.reshape(shape[:2])

    def _step_infos(self, terms: RewardTerms) -> list[dict[str, Any]]:
        """The per-robot infos of a step, rows ``c * n_robots + j``, from the robots' status after the step."""
        batch = self.batch
        status = batch.robot_status
        status_names = [STATUS_NAMES[s] for s in status.ravel().tolist()]
        path_length = batch.robot_path_length.ravel().tolist()
        travel_time = (batch.robot_steps * batch.time_step).ravel().tolist()
        intrusion = terms.intrusion.ravel().tolist()
        if batch.n_humans:
            min_human_distance = terms.min_human_distance.ravel().tolist()
        else:
            min_human_distance = [None] * self.n_envs
        collision: list[str | None] = [None] * self.n_envs
        collided = (status == COLLIDED) & terms.collided
        if np.count_nonzero(collided):
            for i in np.flatnonzero(collided):
                if terms.collided_with_obstacle.flat[i]:
                    collision[i] = "obstacle"
                else:
                    collision[i] = "human" if terms.collided_with_human.flat[i] else "robot"
        reached = (status == REACHED_GOAL).ravel().tolist()
        return [
            {
                "status": status_names[i],
                "path_length": path_length[i],
                "travel_time": travel_time[i],
                "intrusion": intrusion[i],
                "min_human_distance": min_human_distance[i],
                "collision": collision[i],
                "reached_goal": reached[i],
            }
            for i in range(self.n_envs)
        ]

    def _finish_robots(self, c: int, robots: np.ndarray, truncate: bool, infos: list[dict[str, Any]]) -> None:
        """Record the end of the episodes of ``robots`` of copy ``c`` and respawn them (unless truncated)."""
        world = self.batch.worlds[c]
        terminal, _ = self.observe(slice(c, c + 1))
        for j in robots.tolist():
            info = infos[c * self.n_robots + j]
            info["robot_episode_done"] = True
            info["final_status"] = info["status"]
            info["episode_return"] = float(self._robot_return[c, j])
            info["terminal_observation"] = {key: value[j] for key, value in terminal.items()}
            if not truncate:  # at the time limit every robot ends here: nothing to respawn into
                self.scenario.respawn_robot(world, j, self._rngs[c])
                if getattr(self, "planner", None) is not None:
                    self._plan_goals(c, [j])
                self._robot_return[c, j] = 0.0
                info["status"] = STATUS_NAMES[ACTIVE]
        if not truncate:
            self.sense(slice(c, c + 1))

    def _end_copy(self, c: int, finished: np.ndarray, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> None:
        """Time limit of copy ``c`` (respawn mode): close its robots' episodes; with ``auto_reset``, also reset it
        and put the new episode in ``obs``."""
        rows = slice(c * self.n_robots, (c + 1) * self.n_robots)
        for j, info in enumerate(infos[rows]):
            if not finished[j]:
                info["final_status"] = STATUS_NAMES[TIMED_OUT]
            if self.auto_reset:
                info["terminal_observation"] = {key: value[rows.start + j].copy() for key, value in obs.items()}
        if not self.auto_reset:
            return
        new_obs, n_unobserved = self.reset_copy(c)
        for key, value in new_obs.items():
            obs[key][rows] = value
        for info, count in zip(infos[rows], n_unobserved.tolist(), strict=True):
            info.update(self._reset_info(count))

    def _reset_world(self, c: int) -> None:
        world = self.batch.worlds[c]
        self.scenario.reset_world(world, self._rngs[c])
        self.human_policy.reset(world, c, self._rngs[c])
        if getattr(self, "planner", None) is not None:
            self._plan_goals(c, range(self.n_robots))
        self._robot_return[c] = 0.0
        if c == 0 and self.render_mode is not None:
            self._trail.clear()
            self._trail.append(world.position.copy())

    @staticmethod
    def _reset_info(n_unobserved: int) -> dict[str, Any]:
        return {"status": STATUS_NAMES[ACTIVE], "path_length": 0.0, "travel_time": 0.0, "n_unobserved": n_unobserved}
