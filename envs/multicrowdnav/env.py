"""The MultiCrowdNav PettingZoo ParallelEnv: the API adapter over an engine of one copy."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .batched import RENDER_MODES, BatchedMultiCrowdNav
from .config import MultiCrowdNavConfig, make_config
from .distribution import SCENE_STREAM, check_distribution, draw_scene
from .humans import HumanPolicy
from .observation import ObservationLayout
from .scenarios import Scenario
from .schema import check_seed
from .world import World


class MultiCrowdNavEnv(ParallelEnv):
    """Several robots navigating to their goals among humans.

    Each robot ``robot_<j>`` acts with a velocity ``(vx, vy)`` [m/s] whose norm is clipped to its v_pref
    (holonomic, the default), or with ``robot.kinematics="unicycle"`` with ``(speed [m/s], rotation [rad])``
    that drive and turn its heading (:mod:`multicrowdnav.kinematics`). It observes what its field of view shows
    (see :mod:`multicrowdnav.observation`). Humans follow the configured policy and, by default, ignore robots.

    Modes (``config.mode``):

    * ``"episode"``, the paper's test protocol: a robot that reaches its goal or collides is *terminated*
      and leaves :attr:`agents`, but keeps moving in the world as an obstacle (``finished_robot_motion``)
      and gets no more reward. The episode ends when every robot finished; at ``max_steps`` the remaining
      robots are *truncated* with status ``timed_out``.
    * ``"respawn"``, for training: a robot that finishes gets a new start and goal in the same step and
      stays in :attr:`agents`. Its info then holds ``robot_episode_done=True``, the ``final_status``, the
      finished episode's ``path_length``/``travel_time`` and the ``terminal_observation`` (the returned
      observation is already the new episode's). Every robot is truncated at ``max_steps``.

    With a scene distribution (``scenes=...``, :mod:`multicrowdnav.distribution`), each :meth:`reset` draws the
    episode's scene from its seed and :attr:`config` is that scene's plain config until the next reset;
    :attr:`scene_config` keeps the distribution. A reset without a seed draws from the stream of the last seeded
    one (``SeedSequence([seed, SCENE_STREAM, 1])``; unseeded before any). The spaces are the same for every scene.

    The info of each robot holds ``status``, ``path_length`` [m], ``travel_time`` [s], ``intrusion``
    (this step), ``min_human_distance`` [m] (surface distance; None without humans), ``n_unobserved``
    and ``collision`` (``"human"``, ``"robot"``, ``"obstacle"`` or None).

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
        #: the config as given: with a scene distribution, each reset draws :attr:`config` from it
        self.scene_config = make_config(config, **overrides)
        if self.scene_config.scenes is not None:
            check_distribution(self.scene_config)
        #: the config of the current episode's scene (the one given, without a scene distribution)
        self.config = draw_scene(self.scene_config, seed=0)
        cfg = self.config
        #: the engine that steps this env's one world (:class:`~multicrowdnav.batched.BatchedMultiCrowdNav`)
        self.engine = self._make_engine(cfg, render_mode)
        self.render_mode = render_mode
        self.possible_agents = [f"robot_{j}" for j in range(cfg.n_robots)]
        self.agents: list[str] = []
        self._agent_index = {name: j for j, name in enumerate(self.possible_agents)}
        self._observation_space = self.engine.observation_space
        self._action_space = self.engine.action_space
        #: the world's state: named arrays, views of the engine's copy 0 (write through them to edit a scene)
        self.world: World = self.engine.batch.worlds[0]
        self._scene_rng = np.random.default_rng()

    def _make_engine(self, config: MultiCrowdNavConfig, render_mode: str | None) -> BatchedMultiCrowdNav:
        layout = True if self.scene_config.scenes is not None else None
        return BatchedMultiCrowdNav(config, 1, render_mode=render_mode, auto_reset=False, obstacle_layout=layout)

    @property
    def scenario(self) -> Scenario:
        """The scenario that spawns, rewards and terminates (the engine's)."""
        return self.engine.scenario

    @property
    def human_policy(self) -> HumanPolicy:
        """The humans' policy (the engine's, over a batch of one)."""
        return self.engine.human_policy

    @property
    def observation_layout(self) -> ObservationLayout:
        """The layout of every agent's observation (:class:`~multicrowdnav.observation.ObservationLayout`), as
        the config declares it: the obstacle label in a scene with obstacles or with a scene distribution."""
        return self.engine.layout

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
        check_seed(seed)  # by name, not in numpy's SeedSequence
        if self.scene_config.scenes is not None:
            rng = self._scene_rng if seed is None else None
            config = draw_scene(self.scene_config, seed=seed, rng=rng)
            if seed is not None:  # the unseeded resets that follow draw their scenes from this seed too
                self._scene_rng = np.random.default_rng(np.random.SeedSequence([seed, SCENE_STREAM, 1]))
            if config != self.config:
                rngs = self.engine.rngs  # an unseeded reset continues the episode stream across scenes
                self.config = config
                self.engine = self._make_engine(config, self.render_mode)
                self.engine.rngs = rngs
                self.world = self.engine.batch.worlds[0]
        obs, infos = self.engine.reset(seeds=[seed])
        self.agents = list(self.possible_agents)
        return self._split(obs, list(range(self.config.n_robots))), dict(zip(self.agents, infos, strict=True))

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        live = [self._agent_index[a] for a in self.agents]
        result = self.engine.advance(self._robot_velocities(actions)[None], copy=False)  # a fresh array of ours
        names = [self.possible_agents[j] for j in live]
        infos = {name: result.infos[j] for name, j in zip(names, live, strict=True)}
        rewards = {name: float(result.rewards[0, j]) for name, j in zip(names, live, strict=True)}
        truncate = bool(result.truncated[0])
        if self.config.mode == "episode":
            # one end flag per robot: one that finished is terminated, whatever the clock says
            terminations = {name: bool(result.finished[0, j]) for name, j in zip(names, live, strict=True)}
            truncations = {name: truncate and not terminations[name] for name in names}
            self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        else:
            terminations = dict.fromkeys(names, False)
            truncations = dict.fromkeys(names, truncate)
            if truncate:
                self.agents = []
        return self._split(result.observations, live), rewards, terminations, truncations, infos

    # ------------------------------------------------------------------ helpers
    def _robot_velocities(self, actions: dict[str, Any]) -> np.ndarray:
        """Validate the actions and return (n_robots, 2) float64 velocities (zero for robots that are not live)."""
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
                    what = ("(speed [m/s], rotation [rad])" if self.config.robot.kinematics == "unicycle"
                            else "velocity (vx, vy) [m/s]")
                    raise ValueError(f"action of {name} has shape {a.shape}; expected (2,) {what}")
                if not np.issubdtype(a.dtype, np.number) or not np.all(np.isfinite(a)):
                    raise ValueError(f"action of {name} is {a.tolist()}; it must be finite (no NaN/inf)")
        if len(self.agents) == self.config.n_robots:  # every robot live (always in respawn mode)
            return stacked
        velocity = np.zeros((self.config.n_robots, 2))
        velocity[[self._agent_index[name] for name in self.agents]] = stacked
        return velocity

    def _split(self, obs: dict[str, np.ndarray], robots: list[int]) -> dict[str, dict[str, np.ndarray]]:
        if len(robots) != self.config.n_robots:
            obs = {key: value[robots] for key, value in obs.items()}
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

    # ------------------------------------------------------------------ privileged
    def human_future(self, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Privileged: the humans' states over the next ``n_steps`` steps of this episode, for a clairvoyant
        reference planner (:class:`~sb3_multisoc.baselines.oracle.OracleController`); never an input of a policy.

        A deep copy of the engine is stepped forward with the robots standing still; this env is left untouched.
        Humans that ignore robots (``human.see_robots=False``, the paper's protocol) move the same whatever the
        robots do, so the copy's humans are this episode's, bit for bit.

        :param n_steps: steps to look ahead, >= 0
        :return: ``(position, prev_position)``, each (n_steps + 1, n_humans, 2) [m]: row ``k`` is the humans'
            state ``k`` steps from now (row 0 the current one), ``prev_position`` as :attr:`World.prev_position`
        :raises ValueError: when humans see robots (their future then depends on the robots), or a bad ``n_steps``
        """
        import copy

        if self.config.human.see_robots:
            raise ValueError("human_future: human.see_robots=True, so the humans' future depends on the robots' "
                             "actions and cannot be read ahead; allowed: human.see_robots=False")
        if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 0:
            raise ValueError(f"n_steps={n_steps!r} must be an integer >= 0")
        if not self.engine.has_reset:
            raise RuntimeError("human_future() called before reset()")
        engine = copy.deepcopy(self.engine)
        engine.render_mode = None  # no frames or trail in the copy
        humans = engine.batch.worlds[0].humans
        position = np.empty((n_steps + 1, self.config.n_humans, 2))
        prev_position = np.empty_like(position)
        position[0] = engine.batch.position[0, humans]
        prev_position[0] = engine.batch.prev_position[0, humans]
        still = np.zeros((1, self.config.n_robots, 2))
        for k in range(1, n_steps + 1):
            engine.advance(still)  # copies it: still stays zero
            position[k] = engine.batch.position[0, humans]
            prev_position[k] = engine.batch.prev_position[0, humans]
        return position, prev_position

    # ------------------------------------------------------------------ rendering
    @property
    def visibility(self) -> np.ndarray:
        """(n, n) bool: ``[i, k]`` True when entity ``i`` sees ``k`` in the current state."""
        return self.engine.visibility[0]

    @property
    def predictions(self) -> np.ndarray:
        """(n, n_predictions, 2) constant-velocity predictions from the current state [m]."""
        return self.engine.predictions[0]

    def render(self) -> np.ndarray | None:
        """An RGB frame of the scene (``render_mode="rgb_array"``), else None with a warning."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        return self.engine.render()

    def close(self) -> None:
        self.engine.close()


def parallel_env(config: str | MultiCrowdNavConfig | None = None, **kwargs: Any) -> MultiCrowdNavEnv:
    """PettingZoo-style constructor: ``multicrowdnav.parallel_env("R5H20", render_mode="rgb_array")``."""
    return MultiCrowdNavEnv(config, **kwargs)
