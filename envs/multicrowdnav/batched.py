"""Many copies of MultiCrowdNav stepped together: the engine of the training vector env.

A :class:`~multicrowdnav.MultiCrowdNavEnv` steps one world per Python call, and most of a step's time is
the Python around its kernels (about 0.3 ms per copy and step at R5H20). :class:`BatchedMultiCrowdNav`
keeps ``n_copies`` worlds in one :class:`~multicrowdnav.world.WorldBatch` (arrays with a leading copy
axis) and runs each kernel (human policy, integration, sensing, prediction, reward, observations) once over
all copies. Per-copy Python runs only on events: a robot reaching its goal or colliding (respawn), a human
reaching its goal (new goal), a copy hitting the time limit (reset).

Every copy keeps its own ``np.random.Generator``, scenario and human-policy state and draws in the same
order as a :class:`~multicrowdnav.MultiCrowdNavEnv` does, so its episodes are those of that env with the
same seed, bit for bit. The step returns what SuperSuit's ``MarkovVectorEnv`` over each copy returns,
concatenated (``test_vec_env.py`` checks the two against each other).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from .config import MultiCrowdNavConfig
from .env import sensor_parameters
from .humans import make_human_policy
from .observation import build_batch_observations, build_observations, observation_space
from .scenarios import make_scenario
from .sensing import visibility_matrices, visibility_matrix
from .world import ACTIVE, COLLIDED, REACHED_GOAL, STATUS_NAMES, TIMED_OUT, WorldBatch, clip_speed

RENDER_MODES = ("rgb_array",)


class BatchedMultiCrowdNav:
    """``n_copies`` MultiCrowdNav simulators in ``respawn`` mode, stepped together.

    Row ``c * n_robots + j`` of every returned array (and item of every info list) is robot ``j`` of copy
    ``c``. A step does what ``MarkovVectorEnv(MultiCrowdNavEnv(config))`` does for each copy:

    * a robot that reaches its goal or collides gets ``robot_episode_done``, ``final_status``,
      ``episode_return`` and ``terminal_observation`` in its info and is respawned (its row already holds the
      new episode's observation);
    * at ``max_steps`` every robot of the copy is truncated, gets the step's observation as
      ``terminal_observation`` (and ``final_status="timed_out"`` unless it finished in that step), and the copy
      is reset from its own random stream; the returned row and the reset's info keys are the new episode's.

    Terminations are always False here (a respawned robot is not a PettingZoo termination); an SB3 adapter
    marks ``robot_episode_done`` as terminal.

    :param config: simulator config with ``mode="respawn"``
    :param n_copies: number of simulators
    :param render_mode: None or ``"rgb_array"`` (renders copy 0)
    """

    def __init__(self, config: MultiCrowdNavConfig, n_copies: int, render_mode: str | None = None) -> None:
        if config.mode != "respawn":
            raise ValueError(f"mode={config.mode!r} cannot be batched; allowed: 'respawn'")
        if isinstance(n_copies, bool) or not isinstance(n_copies, int) or n_copies < 1:
            raise ValueError(f"n_copies={n_copies!r} must be an integer >= 1")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode={render_mode!r} is not supported; allowed: None, {list(RENDER_MODES)}")
        self.config = config
        self.n_copies = n_copies
        self.n_robots = config.n_robots
        self.n_envs = n_copies * config.n_robots
        self.render_mode = render_mode
        self.observation_space = observation_space(config.max_observed, config.n_predictions)
        v = np.float32(config.robot.v_pref)
        self.action_space = spaces.Box(-v, v, shape=(2,), dtype=np.float32)
        self.scenario = make_scenario(config)
        self.human_policies = [make_human_policy(config.human) for _ in range(n_copies)]
        self.batch = WorldBatch(n_copies, config.n_robots, config.n_humans, config.time_step)
        self._sensor_range, self._fov, self._human_targets = sensor_parameters(config)
        self._rngs = [np.random.default_rng() for _ in range(n_copies)]
        n = config.n_entities
        self._sees = np.zeros((n_copies, n, n), dtype=bool)
        self._predictions = np.zeros((n_copies, n, config.n_predictions, 2))
        self._robot_return = np.zeros((n_copies, config.n_robots))
        self._trail: deque[np.ndarray] = deque(maxlen=20)  # copy 0's positions, for render()
        self._has_reset = False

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
        self._sense()
        obs, n_unobserved = self._observe()
        return obs, [self._reset_info(int(k)) for k in n_unobserved]

    def step(
        self, actions: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Advance every copy by one step.

        :param actions: (n_copies * n_robots, 2) velocities (vx, vy) [m/s], clipped to v_pref
        :return: ``(observations, rewards, terminations, truncations, infos)``: observation arrays as in
            :meth:`reset`; (n_copies * n_robots,) float32 rewards and bool flags; one info dict per robot
        """
        if not self._has_reset:
            raise RuntimeError("step() called before reset()")
        cfg = self.config
        batch = self.batch
        n_robots = self.n_robots
        robot_velocity = self._robot_velocities(actions)
        to_goal = batch.goal[:, :n_robots] - batch.position[:, :n_robots]
        prev_goal_distance = np.sqrt(np.einsum("cij,cij->ci", to_goal, to_goal))

        # humans decide from the state at the start of the step (visibility of the previous step)
        if batch.n_humans:
            candidate = self._sees & self._human_targets
            policy_class = type(self.human_policies[0])
            batch.velocity[:, n_robots:] = policy_class.batch_velocities(self.human_policies, batch, candidate)
        batch.velocity[:, :n_robots] = robot_velocity
        batch.integrate()
        if batch.n_humans:
            for c in np.flatnonzero(self.scenario.copies_with_arrivals(batch)):
                self.scenario.update_human_goals(batch.worlds[c], self._rngs[c])
        self._sense()

        terms = self.scenario.reward_batch(batch, prev_goal_distance, self._predictions, self._sees)
        self._robot_return += terms.reward
        status = self.scenario.new_status(terms)
        batch.robot_status[:] = status  # every robot was active: respawns keep them so
        truncate = batch.step_counts >= cfg.max_steps
        infos = self._step_infos(terms, status)

        finished = status != ACTIVE
        for c in np.flatnonzero(finished.any(axis=1)):
            self._finish_robots(int(c), np.flatnonzero(finished[c]), bool(truncate[c]), infos)
        obs, n_unobserved = self._observe()
        for i, count in enumerate(n_unobserved.tolist()):
            infos[i]["n_unobserved"] = count
        if self.render_mode is not None:
            self._trail.append(batch.position[0].copy())
        for c in np.flatnonzero(truncate):
            self._end_copy(int(c), finished[c], obs, infos)

        rewards = terms.reward.astype(np.float32).reshape(self.n_envs)
        terminations = np.zeros(self.n_envs, dtype=bool)
        truncations = np.repeat(truncate, n_robots)
        return obs, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        """An RGB frame of copy 0 (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None:
            return None
        from .rendering import render_state

        trail = np.stack(self._trail) if self._trail else None
        return render_state(self.batch.worlds[0], self.config, self._sees[0], self._predictions[0], trail)

    def close(self) -> None:
        pass

    @property
    def visibility(self) -> np.ndarray:
        """(n_copies, n, n) bool: ``[c, i, k]`` True when entity ``i`` of copy ``c`` sees ``k``."""
        return self._sees

    # ------------------------------------------------------------------ steps
    def _robot_velocities(self, actions: np.ndarray) -> np.ndarray:
        """Validate the actions and return (n_copies, n_robots, 2) velocities clipped to v_pref [m/s]."""
        try:
            # as SuperSuit's concatenation hands them over: float32, then float64 in the simulator
            velocity = np.asarray(actions, dtype=np.float32).astype(np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"actions must be a numeric ({self.n_envs}, 2) array of velocities: {error}") from None
        if velocity.shape != (self.n_envs, 2):
            raise ValueError(
                f"actions have shape {velocity.shape}; expected ({self.n_envs}, 2): one velocity (vx, vy) [m/s] "
                f"per robot of each of the {self.n_copies} copies"
            )
        bad = np.flatnonzero(~np.isfinite(velocity).all(axis=1))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"action {i} (copy {i // self.n_robots}, robot {i % self.n_robots}) is {velocity[i].tolist()}; "
                "it must be finite (no NaN/inf)"
            )
        clip_speed(velocity, self.batch.v_pref[:, : self.n_robots].reshape(self.n_envs))
        return velocity.reshape(self.n_copies, self.n_robots, 2)

    def _sense(self) -> None:
        batch = self.batch
        visibility_matrices(batch.position, batch.heading, batch.radius, self._sensor_range, self._fov, self._sees)
        batch.predict(self.config.n_predictions, out=self._predictions)

    def _sense_copy(self, c: int) -> None:
        world = self.batch.worlds[c]
        self._sees[c] = visibility_matrix(world.position, world.heading, world.radius, self._sensor_range, self._fov)
        self._predictions[c] = world.predict(self.config.n_predictions)

    def _observe(self, copies: slice = slice(None)) -> tuple[dict[str, np.ndarray], np.ndarray]:
        batch = self.batch
        return build_batch_observations(
            batch.position[copies], batch.velocity[copies], batch.goal[copies], batch.heading[copies],
            batch.radius[copies], batch.v_pref[copies], self._predictions[copies], batch.kind == 0,
            self._sees[copies], self.n_robots, self.config.max_observed,
        )

    def _step_infos(self, terms: Any, status: np.ndarray) -> list[dict[str, Any]]:
        """The per-robot infos of a step (``MultiCrowdNavEnv``'s keys), rows ``c * n_robots + j``."""
        batch = self.batch
        status_names = [STATUS_NAMES[s] for s in status.ravel().tolist()]
        path_length = batch.robot_path_length.ravel().tolist()
        travel_time = (batch.robot_steps * batch.time_step).ravel().tolist()
        intrusion = terms.intrusion.ravel().tolist()
        if batch.n_humans:
            min_human_distance = terms.min_human_distance.ravel().tolist()
        else:
            min_human_distance = [None] * self.n_envs
        collision: list[str | None] = [None] * self.n_envs
        for i in np.flatnonzero((status == COLLIDED) & terms.collided):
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
        terminal, _, _ = build_observations(
            robots.astype(np.int64), world.position, world.velocity, world.goal, world.heading, world.radius,
            world.v_pref, self._predictions[c], world.kind == 0, self._sees[c], self.config.max_observed,
        )
        for r, j in enumerate(robots.tolist()):
            info = infos[c * self.n_robots + j]
            info["robot_episode_done"] = True
            info["final_status"] = info["status"]
            info["episode_return"] = float(self._robot_return[c, j])
            info["terminal_observation"] = {key: value[r] for key, value in terminal.items()}
            if not truncate:  # at the time limit the copy is reset instead
                self.scenario.respawn_robot(world, j, self._rngs[c])
                self._robot_return[c, j] = 0.0
                info["status"] = STATUS_NAMES[ACTIVE]
        if not truncate:
            self._sense_copy(c)

    def _end_copy(self, c: int, finished: np.ndarray, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> None:
        """Time limit of copy ``c``: close its robots' episodes, reset it and put the new episode in ``obs``."""
        rows = slice(c * self.n_robots, (c + 1) * self.n_robots)
        for j, info in enumerate(infos[rows]):
            if not finished[j]:
                info["final_status"] = STATUS_NAMES[TIMED_OUT]
            info["terminal_observation"] = {key: value[rows.start + j].copy() for key, value in obs.items()}
        self._reset_world(c)
        self._sense_copy(c)
        new_obs, n_unobserved = self._observe(slice(c, c + 1))
        for key, value in new_obs.items():
            obs[key][rows] = value
        for info, count in zip(infos[rows], n_unobserved.tolist(), strict=True):
            info.update(self._reset_info(count))

    def _reset_world(self, c: int) -> None:
        world = self.batch.worlds[c]
        self.scenario.reset_world(world, self._rngs[c])
        self.human_policies[c].reset(world, self._rngs[c])
        self._robot_return[c] = 0.0
        if c == 0 and self.render_mode is not None:
            self._trail.clear()
            self._trail.append(world.position.copy())

    @staticmethod
    def _reset_info(n_unobserved: int) -> dict[str, Any]:
        return {"status": STATUS_NAMES[ACTIVE], "path_length": 0.0, "travel_time": 0.0, "n_unobserved": n_unobserved}
