"""The MultiCrowdNav PettingZoo ParallelEnv: the API adapter over world, scenario, humans and sensing."""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .config import MultiCrowdNavConfig, make_config
from .humans import human_fov_deg, make_human_policy
from .observation import build_observations, observation_space
from .scenarios import make_scenario
from .sensing import visibility_matrix
from .world import ACTIVE, COLLIDED, REACHED_GOAL, STATUS_NAMES, TIMED_OUT, World, clip_speed

RENDER_MODES = ("rgb_array",)


def sensor_parameters(config: MultiCrowdNavConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-entity sensing of a config (robots first, then humans).

    :return: ``(sensor_range, fov, human_targets)``: (n,) sensor ranges [m], (n,) field-of-view angles [rad]
        and the (n, n) bool matrix of the entities each human may react to (other humans, and robots if
        ``human.see_robots``; rows of robots are False)
    """
    n_robots, n = config.n_robots, config.n_entities
    sensor_range = np.empty(n)
    sensor_range[:n_robots] = config.robot.sensor_range
    sensor_range[n_robots:] = config.human.sensor_range
    fov = np.empty(n)
    fov[:n_robots] = math.radians(config.robot.fov_deg)
    fov[n_robots:] = math.radians(human_fov_deg(config.human))
    human_targets = np.zeros((n, n), dtype=bool)
    human_targets[n_robots:, n_robots:] = True
    if config.human.see_robots:
        human_targets[n_robots:, :n_robots] = True
    np.fill_diagonal(human_targets, False)
    return sensor_range, fov, human_targets


class MultiCrowdNavEnv(ParallelEnv):
    """Several holonomic robots navigating to their goals among humans.

    Each robot ``robot_<j>`` acts with a velocity ``(vx, vy)`` [m/s] whose norm is clipped to its v_pref,
    and observes what its field of view shows (see :mod:`multicrowdnav.observation`). Humans follow the
    configured policy and, by default, ignore robots.

    Modes (``config.mode``):

    * ``"episode"``, the paper's test protocol: a robot that reaches its goal or collides is *terminated*
      and leaves :attr:`agents`, but keeps moving in the world as an obstacle (``finished_robot_motion``)
      and gets no more reward. The episode ends when every robot finished; at ``max_steps`` the remaining
      robots are *truncated* with status ``timed_out``.
    * ``"respawn"``, for training: a robot that finishes gets a new start and goal in the same step and
      stays in :attr:`agents`. Its info then holds ``robot_episode_done=True``, the ``final_status``, the
      finished episode's ``path_length``/``travel_time`` and the ``terminal_observation`` (the returned
      observation is already the new episode's). Every robot is truncated at ``max_steps``.

    The info of each robot holds ``status``, ``path_length`` [m], ``travel_time`` [s], ``intrusion``
    (this step), ``min_human_distance`` [m] (surface distance; None without humans), ``n_unobserved``
    and ``collision`` (``"human"``, ``"robot"`` or None).

    :param config: environment id (``"R5H20"``), a :class:`MultiCrowdNavConfig`, or None for the default
    :param render_mode: None or ``"rgb_array"``
    :param overrides: keyword overrides of the config (``mode="respawn"``, ``human={"policy": "sf"}``)
    """

    metadata = {
        "name": "multicrowdnav_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        config: str | MultiCrowdNavConfig | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode={render_mode!r} is not supported; allowed: None, {list(RENDER_MODES)}")
        self.config = make_config(config, **overrides)
        self.render_mode = render_mode
        cfg = self.config
        self.possible_agents = [f"robot_{j}" for j in range(cfg.n_robots)]
        self.agents: list[str] = []
        self._agent_index = {name: j for j, name in enumerate(self.possible_agents)}
        self._observation_space = observation_space(cfg.max_observed, cfg.n_predictions)
        v = np.float32(cfg.robot.v_pref)
        self._action_space = spaces.Box(-v, v, shape=(2,), dtype=np.float32)
        self.scenario = make_scenario(cfg)
        self.human_policy = make_human_policy(cfg.human)
        self.world = World(n_robots=cfg.n_robots, n_humans=cfg.n_humans, time_step=cfg.time_step)
        self._sensor_range, self._fov, self._human_targets = sensor_parameters(cfg)
        n = cfg.n_entities
        self._rng = np.random.default_rng()
        self._sees = np.zeros((n, n), dtype=bool)
        self._predictions = np.zeros((n, cfg.n_predictions, 2))
        self._trail: deque[np.ndarray] = deque(maxlen=20)
        self._robot_return = np.zeros(cfg.n_robots)

    # ------------------------------------------------------------------ spaces
    # the same space objects every call (no functools.lru_cache: on a method it would keep every env alive)
    def observation_space(self, agent: str) -> spaces.Dict:
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._action_space

    def robot_index(self, agent: str) -> int:
        """Entity index of a robot agent (``"robot_3"`` -> 3)."""
        return self._check_agent(agent)

    def _check_agent(self, agent: str) -> int:
        if agent not in self._agent_index:
            raise KeyError(f"agent={agent!r} is not an agent of this env; allowed: {self.possible_agents}")
        return self._agent_index[agent]

    # ------------------------------------------------------------------ API
    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, Any]]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        world = self.world
        self.scenario.reset_world(world, self._rng)
        self.human_policy.reset(world, self._rng)
        self.agents = list(self.possible_agents)
        self._robot_return[:] = 0.0
        self._sense()
        self._trail.clear()
        if self.render_mode is not None:
            self._trail.append(world.position.copy())
        obs, _, n_unobserved = self._observe(np.arange(world.n_robots))
        infos = {
            name: {
                "status": STATUS_NAMES[ACTIVE],
                "path_length": 0.0,
                "travel_time": 0.0,
                "n_unobserved": int(n_unobserved[j]),
            }
            for j, name in enumerate(self.agents)
        }
        return self._split(obs, range(world.n_robots)), infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        cfg = self.config
        world = self.world
        robot_velocity = self._robot_velocities(actions)
        active = world.robot_status == ACTIVE
        prev_goal = world.goal[world.robots] - world.position[world.robots]
        prev_goal_distance = np.sqrt(np.einsum("ij,ij->i", prev_goal, prev_goal))

        # humans decide from the state at the start of the step (visibility of the previous step)
        if world.n_humans:
            candidate = self._sees & self._human_targets
            world.velocity[world.humans] = self.human_policy.compute_velocities(world, candidate)
        world.velocity[world.robots] = robot_velocity
        world.integrate(active)
        if world.n_humans:
            self.scenario.update_human_goals(world, self._rng)
        self._sense()

        terms = self.scenario.reward(world, prev_goal_distance, self._predictions, self._sees)
        rewards_all = np.where(active, terms.reward, 0.0)
        self._robot_return += rewards_all
        status = self.scenario.new_status(terms)
        finished_now = active & (status != ACTIVE)
        world.robot_status[finished_now] = status[finished_now]
        truncate = world.step_count >= cfg.max_steps

        live = [self._agent_index[a] for a in self.agents]
        infos: dict[str, dict[str, Any]] = {}
        for j in live:
            infos[self.possible_agents[j]] = self._info(j, terms)
        terminations = {self.possible_agents[j]: False for j in live}
        truncations = {self.possible_agents[j]: bool(truncate) for j in live}
        rewards = {self.possible_agents[j]: float(rewards_all[j]) for j in live}

        if cfg.mode == "episode":
            for j in live:
                name = self.possible_agents[j]
                if finished_now[j]:
                    terminations[name] = True
                    truncations[name] = False  # one end flag: it finished, whatever the clock says
                elif truncate:
                    world.robot_status[j] = TIMED_OUT
                    infos[name]["status"] = STATUS_NAMES[TIMED_OUT]
            obs_robots = np.array(live, dtype=np.int64)
            obs, _, n_unobserved = self._observe(obs_robots)
            observations = self._split(obs, live)
            for r, j in enumerate(live):
                infos[self.possible_agents[j]]["n_unobserved"] = int(n_unobserved[r])
            self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        else:
            finished = np.flatnonzero(finished_now)
            if finished.size:
                terminal, _, _ = self._observe(finished)
                for r, j in enumerate(finished):
                    info = infos[self.possible_agents[j]]
                    info["robot_episode_done"] = True
                    info["final_status"] = info["status"]
                    info["episode_return"] = float(self._robot_return[j])
                    info["terminal_observation"] = {k: v[r] for k, v in terminal.items()}
                    if not truncate:  # at the time limit every robot ends here: nothing to respawn into
                        self.scenario.respawn_robot(world, int(j), self._rng)
                        self._robot_return[j] = 0.0
                        info["status"] = STATUS_NAMES[ACTIVE]
                if not truncate:
                    self._sense()
            if truncate:
                for j in live:
                    if not finished_now[j]:
                        infos[self.possible_agents[j]]["final_status"] = STATUS_NAMES[TIMED_OUT]
            obs, _, n_unobserved = self._observe(np.array(live, dtype=np.int64))
            observations = self._split(obs, live)
            for r, j in enumerate(live):
                infos[self.possible_agents[j]]["n_unobserved"] = int(n_unobserved[r])
            if truncate:
                self.agents = []
        if self.render_mode is not None:
            self._trail.append(world.position.copy())
        return observations, rewards, terminations, truncations, infos

    # ------------------------------------------------------------------ helpers
    def _robot_velocities(self, actions: dict[str, Any]) -> np.ndarray:
        """Validate the actions and return (n_robots, 2) robot velocities (finished robots included)."""
        world = self.world
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict agent -> (2,) velocity, got {type(actions).__name__}")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise KeyError(f"actions for agents {sorted(unknown)} that are not live; live agents: {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"actions missing for live agents {missing}")
        try:
            stacked = np.array([actions[name] for name in self.agents], dtype=np.float64)
        except (ValueError, TypeError):
            stacked = None  # ragged or non-numeric: the loop below names the culprit
        if stacked is None or stacked.shape != (len(self.agents), 2) or not np.isfinite(stacked).all():
            for name in self.agents:
                a = np.asarray(actions[name])
                if a.shape != (2,):
                    raise ValueError(f"action of {name} has shape {a.shape}; expected (2,) velocity (vx, vy) [m/s]")
                if not np.issubdtype(a.dtype, np.number) or not np.all(np.isfinite(a)):
                    raise ValueError(f"action of {name} is {a.tolist()}; it must be finite (no NaN/inf)")
        if self.agents == self.possible_agents:  # every robot live (always in respawn mode)
            velocity = stacked
        else:
            velocity = np.zeros((world.n_robots, 2))
            velocity[[self._agent_index[name] for name in self.agents]] = stacked
        clip_speed(velocity, world.v_pref[: world.n_robots])
        finished = world.robot_status != ACTIVE
        if finished.any():
            velocity[finished] = self._finished_robot_velocity(finished)
        return velocity

    def _finished_robot_velocity(self, finished: np.ndarray) -> np.ndarray:
        world = self.world
        motion = self.config.finished_robot_motion
        index = np.flatnonzero(finished)
        if motion == "stop":
            return np.zeros((index.size, 2))
        if motion == "constant_velocity":
            return world.velocity[index]
        # goal_seeking: straight to the goal, without overshooting it within one step
        delta = world.goal[index] - world.position[index]
        dist = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        speed = np.minimum(world.v_pref[index], dist / world.time_step)
        return delta * (speed / np.maximum(dist, 1e-12))[:, None]

    def _sense(self) -> None:
        world = self.world
        self._sees = visibility_matrix(world.position, world.heading, world.radius, self._sensor_range, self._fov)
        self._predictions = world.predict(self.config.n_predictions)

    def _observe(self, robots: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        world = self.world
        return build_observations(
            robots.astype(np.int64),
            world.position,
            world.velocity,
            world.goal,
            world.heading,
            world.radius,
            world.v_pref,
            self._predictions,
            world.kind == 0,
            self._sees,
            self.config.max_observed,
        )

    def _split(self, obs: dict[str, np.ndarray], robots) -> dict[str, dict[str, np.ndarray]]:
        names = [self.possible_agents[j] for j in robots]
        self._observation_batch = (names, obs)
        return {name: {k: v[r] for k, v in obs.items()} for r, name in enumerate(names)}

    @property
    def observation_batch(self) -> tuple[list[str], dict[str, np.ndarray]]:
        """The observations of the latest ``reset``/``step`` as arrays with a leading agent axis.

        :return: ``(agents, arrays)``: the agents in row order (those of the returned observation dict) and
            a dict of float32 arrays, e.g. ``nodes`` (n_agents, N, node features); the per-agent observations
            are views of these rows. A vectorised wrapper can take them as they are instead of restacking.
        """
        if not hasattr(self, "_observation_batch"):
            raise RuntimeError("no observations yet; call reset() first")
        return self._observation_batch

    def _info(self, j: int, terms) -> dict[str, Any]:
        world = self.world
        status = int(world.robot_status[j])
        collision = None
        if status == COLLIDED and terms.collided[j]:
            collision = "human" if terms.collided_with_human[j] else "robot"
        return {
            "status": STATUS_NAMES[status],
            "path_length": float(world.robot_path_length[j]),
            "travel_time": float(world.robot_steps[j] * world.time_step),
            "intrusion": bool(terms.intrusion[j]),
            "min_human_distance": float(terms.min_human_distance[j]) if world.n_humans else None,
            "collision": collision,
            "reached_goal": status == REACHED_GOAL,
        }

    # ------------------------------------------------------------------ rendering
    @property
    def visibility(self) -> np.ndarray:
        """(n, n) bool: ``[i, k]`` True when entity ``i`` sees ``k`` in the current state."""
        return self._sees

    def render(self) -> np.ndarray | None:
        """An RGB frame of the scene (``render_mode="rgb_array"``), else None with a warning."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        from .rendering import render_state

        trail = np.stack(self._trail) if self._trail else None
        return render_state(self.world, self.config, self._sees, self._predictions, trail)

    def close(self) -> None:
        pass


def parallel_env(config: str | MultiCrowdNavConfig | None = None, **kwargs: Any) -> MultiCrowdNavEnv:
    """PettingZoo-style constructor: ``multicrowdnav.parallel_env("R5H20", render_mode="rgb_array")``."""
    return MultiCrowdNavEnv(config, **kwargs)
