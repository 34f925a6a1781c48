"""Multi-robot ParallelEnv -> Stable-Baselines3 VecEnv, one parameter-shared sub-env per robot.

Built on SuperSuit: its ``MarkovVectorEnv`` (what :func:`supersuit.pettingzoo_env_to_vec_env_v1` builds)
turns each copy of the simulator into a vector env with one slot per robot, and its ``ConcatVecEnv`` (the
engine of ``concat_vec_envs_v1``) concatenates ``n_copies`` of them, optionally in ``num_cpus`` processes.
Both are subclassed only to stack observations and split actions with plain numpy (the same arrays, tested
against SuperSuit's generic path, at a fraction of its cost).
:class:`MultiRobotVecEnv` then fixes what SB3 needs and SuperSuit 3.11 gets wrong:

* ``seed()`` exists (``RecurrentPPO(..., seed=s)`` works) and every copy gets its own random stream,
  also with ``num_cpus > 1`` (SuperSuit's ``seed + i`` offsets overlap across processes, and its copies are
  clones with identical RNG state);
* a time-limit truncation is reported as ``done`` with ``info["TimeLimit.truncated"] = True`` and a
  ``terminal_observation``, so SB3 bootstraps instead of treating it as a terminal state;
* in ``respawn`` mode a robot that finishes ends *its* sub-env episode (``done`` for that slot only,
  ``terminal_observation`` from the simulator), so recurrent states reset exactly then;
* ``reset_infos`` has one dict per sub-env; ``render_mode`` and ``render()`` work.

In one process the copies are stepped by default by :class:`~multicrowdnav.batched.BatchedMultiCrowdNav`,
which runs each simulator kernel once for all copies and returns exactly what the SuperSuit stack above returns
for the same seed (``backend="supersuit"`` selects that stack; ``num_cpus > 1`` needs it).

Only ``mode="respawn"`` can be vectorised: in ``episode`` mode robots leave the agent list, which a fixed
set of sub-envs cannot express (evaluate those on the ParallelEnv directly).
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn
from supersuit.vector import ConcatVecEnv, MarkovVectorEnv
from supersuit.vector.constructors import call_wrap
from supersuit.vector.multiproc_vec import ProcConcatVec

from multicrowdnav import MultiCrowdNavConfig, MultiCrowdNavEnv, make_config
from multicrowdnav.batched import BatchedMultiCrowdNav
from multicrowdnav.distribution import SceneMixtureEngine
from multicrowdnav.obstacles import ObstacleMap
from multicrowdnav.schema import check_seed, suggest_unknown

from .baselines.shield import ShieldedController, check_responsibility, check_shield

#: seeds sent through SuperSuit are multiplied by this, so that its small per-copy offsets can be removed
SEED_STRIDE = 2**20

#: how the copies are stepped (see :class:`MultiRobotVecEnv`)
BACKENDS = ("batched", "supersuit")


def copy_seed(seed: int, copy_index: int) -> int:
    """The seed of copy ``copy_index`` of a vec env seeded with ``seed``: from ``SeedSequence([seed, copy])``."""
    entropy = np.random.SeedSequence([int(seed), int(copy_index)])
    return int(entropy.generate_state(1, dtype=np.uint64)[0])


class _SeededCopy(MultiCrowdNavEnv):
    """One copy of the simulator that turns a seed from SuperSuit into a stream unique to the copy.

    SuperSuit adds small offsets to the seed it forwards (``seed + i``, or ``seed + process + i``); the
    base seed is ``seed // SEED_STRIDE`` and the copy's stream is ``SeedSequence([base, copy_index])``.
    """

    def __init__(self, config: MultiCrowdNavConfig, copy_index: int, render_mode: str | None) -> None:
        super().__init__(config, render_mode=render_mode)
        self.copy_index = copy_index

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            seed = copy_seed(int(seed) // SEED_STRIDE, self.copy_index)
        return super().reset(seed=seed, options=options)


class _RobotsVecEnv(MarkovVectorEnv):
    """SuperSuit's vector env over the robots of one copy (what ``pettingzoo_env_to_vec_env_v1`` builds).

    The robots' observations are taken as the simulator batched them
    (:attr:`~multicrowdnav.MultiCrowdNavEnv.observation_batch`, of which the per-robot dicts are views).
    SuperSuit restacks the per-robot dicts through gymnasium's generic ``concatenate`` (a dispatch per key
    and robot), about a third of the cost of a step of this simulator; the arrays are the same.
    """

    def concat_obs(self, obs_dict: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        agents = self.par_env.possible_agents
        names, batch = self.par_env.observation_batch
        if names != agents or len(obs_dict) != len(agents):
            return super().concat_obs(obs_dict)  # raises SuperSuit's error about agent death
        return {key: batch[key] for key in self.observation_space.spaces}


class _CopiesVecEnv(ConcatVecEnv):
    """SuperSuit's concatenation of the copies (the engine of ``concat_vec_envs_v1`` in one process).

    With a Dict of Boxes and a Box action space, joining the copies' observations is one ``np.concatenate``
    per key and a copy's actions are a stack of its rows; SuperSuit's generic path splits every batch into
    per-sub-env items and stacks them again.
    """

    def concat_obs(self, observations: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {key: np.concatenate([obs[key] for obs in observations]) for key in self.observation_space.spaces}

    def concatenate_actions(self, actions: list[np.ndarray], n_actions: int) -> np.ndarray:
        return np.stack(actions).astype(self.action_space.dtype, copy=False)


def _copy_fn(config: MultiCrowdNavConfig, copy_index: int, render_mode: str | None) -> Callable[[], Any]:
    def make() -> Any:
        return _RobotsVecEnv(_SeededCopy(config, copy_index, render_mode))

    return make


class MultiRobotVecEnv(VecEnv):
    """SB3 VecEnv over ``n_copies`` simulators with one sub-env per robot (``num_envs = copies x robots``).

    Sub-env ``c * n_robots + j`` is robot ``j`` of copy ``c``. Two backends step the copies, with the same
    episodes for the same seed (tested bit for bit, infos included):

    * ``"supersuit"``: each copy is a :class:`~multicrowdnav.MultiCrowdNavEnv` turned into a vector env by
      SuperSuit's ``MarkovVectorEnv``; the copies are concatenated by its ``ConcatVecEnv``, or stepped in
      ``num_cpus`` worker processes by its ``ProcConcatVec``;
    * ``"batched"`` (the default in one process): :class:`~multicrowdnav.batched.BatchedMultiCrowdNav` steps
      every copy with one call of each simulator kernel, about 4x faster at R5H20 x 16 copies, since a copy's
      step is mostly Python around its kernels.

    :param config: simulator config (``mode`` must be ``"respawn"``)
    :param n_copies: number of simulator copies
    :param num_cpus: 0 or 1 to step every copy in this process, more to use that many worker processes
        (``"supersuit"`` backend)
    :param render_mode: None or ``"rgb_array"`` (renders copy 0)
    :param backend: ``"batched"``, ``"supersuit"``, or None for ``"batched"`` unless ``num_cpus > 1``
    :param stagger_time_limits: after each :meth:`reset`, start copy ``c``'s clock at step
        ``c * max_steps // n_copies``, so that the copies reach their time limits (and reset their crowds) at
        evenly spread steps instead of all on the same step. Without it every rollout sees the crowds in one
        phase (``n_steps`` often divides ``max_steps``). Only the first episode of each copy is shortened; the
        offsets depend on nothing random, so seeded runs stay deterministic. Not with ``num_cpus > 1``. With a
        scene distribution the groups of copies that share a scene are staggered instead.

    A config with a scene distribution (``scenes=...``) is stepped by a
    :class:`~multicrowdnav.distribution.SceneMixtureEngine` (batched backend only): its copies may have different
    robot counts (``scenes.robots``), so ``num_envs`` is the sum of their robots.
    """

    def __init__(
        self,
        config: MultiCrowdNavConfig,
        n_copies: int = 1,
        num_cpus: int = 0,
        render_mode: str | None = None,
        backend: str | None = None,
        stagger_time_limits: bool = False,
    ) -> None:
        if config.mode != "respawn":
            raise ValueError(
                f"mode={config.mode!r} cannot be vectorised: robots that finish leave the agent list; "
                "allowed: 'respawn' (evaluate 'episode' mode on the ParallelEnv, as sb3-multisoc evaluate does)"
            )
        if isinstance(n_copies, bool) or not isinstance(n_copies, int) or n_copies < 1:
            raise ValueError(f"n_copies={n_copies!r} must be an integer >= 1")
        if isinstance(num_cpus, bool) or not isinstance(num_cpus, int) or num_cpus < 0:
            raise ValueError(f"num_cpus={num_cpus!r} must be an integer >= 0")
        n_workers = min(num_cpus, n_copies)
        if backend is None:
            backend = "supersuit" if n_workers > 1 else "batched"
        if backend not in BACKENDS:
            raise ValueError(f"backend={backend!r} is not allowed; choose one of {list(BACKENDS)}")
        if backend == "batched" and n_workers > 1:
            raise ValueError(
                f"backend='batched' steps every copy in this process; num_cpus={num_cpus} needs backend='supersuit'"
            )
        if not isinstance(stagger_time_limits, bool):
            raise ValueError(f"stagger_time_limits={stagger_time_limits!r} must be True or False")
        if stagger_time_limits and n_workers > 1:
            raise ValueError(
                f"stagger_time_limits=True sets the copies' clocks in this process; num_cpus={num_cpus} steps them "
                "in worker processes (allowed: num_cpus 0 or 1 with stagger_time_limits)"
            )
        if config.scenes is not None and backend != "batched":
            raise ValueError(f"a scene distribution (scenes=...) is stepped by the batched backend; backend={backend!r}"
                             f" (num_cpus={num_cpus}) is not allowed: use num_cpus 0 or 1")
        self.config = config
        self.n_copies = n_copies
        self.n_robots = config.n_robots
        self.backend = backend
        self.stagger_time_limits = stagger_time_limits
        fns = [_copy_fn(config, c, render_mode) for c in range(n_copies)] if backend == "supersuit" else []
        if config.scenes is not None:  # its engines give the spaces: no probe env of one drawn scene
            mixture = SceneMixtureEngine(config, n_copies, render_mode=render_mode)
            observation_space, action_space = mixture.observation_space, mixture.action_space
        else:
            probe = MultiCrowdNavEnv(config)
            observation_space = probe.observation_space(probe.possible_agents[0])
            action_space = probe.action_space(probe.possible_agents[0])
        if config.scenes is not None:
            self.venv = mixture
        elif backend == "batched":
            self.venv = BatchedMultiCrowdNav(config, n_copies, render_mode=render_mode)
        elif n_workers <= 1:
            self.venv = _CopiesVecEnv(fns, observation_space, action_space)
        else:
            # SuperSuit's worker processes (as MakeCPUAsyncConstructor lays them out: contiguous shares of the
            # copies), each concatenating its share with _CopiesVecEnv
            share = -(-n_copies // n_workers)
            workers = [call_wrap(_CopiesVecEnv, fns[i : i + share]) for i in range(0, n_copies, share)]
            metadata = MultiCrowdNavEnv.metadata
            self.venv = ProcConcatVec(workers, observation_space, action_space, n_copies * config.n_robots, metadata)
        # VecEnv.__init__ reads render_mode through get_attr, which needs num_envs
        self.render_mode = render_mode
        self.num_envs = self.venv.n_envs if config.scenes is not None else n_copies * config.n_robots
        super().__init__(self.num_envs, observation_space, action_space)
        self._base_seed: int | None = None
        self._actions: np.ndarray | None = None

    # -------------------------------------------------------------- VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        """Seed the next :meth:`reset`; copies draw distinct streams from ``SeedSequence([seed, copy])``.

        :param seed: an integer >= 0, or None for an unseeded reset
        :raises ValueError: for any other seed
        """
        self._base_seed = check_seed(seed)
        return [self._base_seed] * self.num_envs

    def reset(self) -> VecEnvObs:
        base_seed, self._base_seed = self._base_seed, None
        if self.backend == "batched":
            seeds = None if base_seed is None else [copy_seed(base_seed, c) for c in range(self.n_copies)]
            observations, infos = self.venv.reset(seeds=seeds)
        else:
            observations, infos = self.venv.reset(seed=None if base_seed is None else base_seed * SEED_STRIDE)
        if self.stagger_time_limits and isinstance(self.venv, SceneMixtureEngine):
            self.venv.stagger(self.config.max_steps)
        elif self.stagger_time_limits:
            for world, offset in zip(self.copy_worlds(), self.clock_offsets(), strict=True):
                world.step_count = offset
        self.reset_infos = self._fix_infos(infos)
        return observations

    def clock_offsets(self) -> list[int]:
        """Step count of each copy's clock right after a reset: ``c * max_steps // n_copies`` when staggered."""
        if not self.stagger_time_limits:
            return [0] * self.n_copies
        return [c * self.config.max_steps // self.n_copies for c in range(self.n_copies)]

    def copy_worlds(self) -> list[Any]:
        """The copies' :class:`~multicrowdnav.world.World` objects (in this process only)."""
        if isinstance(self.venv, SceneMixtureEngine):
            return self.venv.worlds
        if self.backend == "batched":
            return list(self.venv.batch.worlds)
        if isinstance(self.venv, _CopiesVecEnv):
            return [vec_env.par_env.world for vec_env in self.venv.vec_envs]
        raise RuntimeError("the copies are stepped in worker processes; their worlds are not reachable here")

    def scene_rows(self) -> list[tuple[slice, MultiCrowdNavConfig, ObstacleMap]]:
        """The sub-envs of each scene stepped now: ``(rows, config, static map)`` per engine (one for a single
        config; one per group of copies with a scene distribution, whose scenes change with their episodes).

        :raises RuntimeError: with the ``"supersuit"`` backend, whose copies' scenes are not reachable here
        """
        if isinstance(self.venv, SceneMixtureEngine):
            return [(rows, engine.config, engine.batch.obstacles)
                    for rows, engine in zip(self.venv.rows, self.venv.engines, strict=True)]
        if isinstance(self.venv, BatchedMultiCrowdNav):
            return [(slice(0, self.num_envs), self.config, self.venv.batch.obstacles)]
        raise RuntimeError(f"backend={self.backend!r}: the copies' scenes are not reachable here (use 'batched')")

    def observe(self) -> dict[str, np.ndarray]:
        """Every sub-env's observation of the current state, as the last reset or step returned it (the batched
        backend; after the state was replaced, e.g. by a resume)."""
        if isinstance(self.venv, (SceneMixtureEngine, BatchedMultiCrowdNav)):
            return self.venv.observe()[0]
        raise RuntimeError(f"backend={self.backend!r}: the copies' states are not reachable here (use 'batched')")

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        observations, rewards, terminations, truncations, infos = self.venv.step(self._actions)
        infos = self._fix_infos(infos)
        terminations = np.asarray(terminations, dtype=bool).copy()
        truncations = np.asarray(truncations, dtype=bool)
        for i, info in enumerate(infos):
            if info.get("robot_episode_done"):
                # the robot finished (goal or collision) and was respawned: a real terminal transition
                terminations[i] = True
        dones = terminations | truncations
        for i in np.flatnonzero(dones):
            infos[i]["TimeLimit.truncated"] = bool(truncations[i] and not terminations[i])
            if "terminal_observation" not in infos[i]:
                raise RuntimeError(f"sub-env {i} finished without a terminal_observation")
        return observations, np.asarray(rewards, dtype=np.float32), dones, infos

    def _fix_infos(self, infos: Any) -> list[dict[str, Any]]:
        """One dict per sub-env (SuperSuit's multi-process ``reset_infos`` come back nested)."""
        if isinstance(infos, (list, tuple)) and len(infos) == self.num_envs and all(
            isinstance(info, dict) for info in infos
        ):
            return [dict(info) for info in infos]
        flat: list[dict[str, Any]] = []
        for item in infos if isinstance(infos, (list, tuple)) else []:
            flat.extend(item if isinstance(item, (list, tuple)) else [item])
        if len(flat) == self.num_envs and all(isinstance(info, dict) for info in flat):
            return [dict(info) for info in flat]
        return [{} for _ in range(self.num_envs)]

    def close(self) -> None:
        self.venv.close()

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Frame of copy 0 (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        return self.venv.render()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.render()]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"set_attr({attr_name!r}) is not supported: sub-envs are robots of shared simulators")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list:
        raise AttributeError(f"env_method({method_name!r}) is not supported: sub-envs are robots of shared simulators")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def make_vec_env(
    env_id: str | MultiCrowdNavConfig = "R5H20",
    n_copies: int = 16,
    *,
    num_cpus: int = 0,
    seed: int | None = None,
    render_mode: str | None = None,
    monitor: bool = True,
    backend: str | None = None,
    stagger_time_limits: bool = False,
    shield: str | None = None,
    shield_responsibility: float = 1.0,
    **env_kwargs: Any,
) -> VecEnv:
    """Build the training VecEnv: ``n_copies`` simulators, one SB3 sub-env per robot.

    :param env_id: ``R<robots>H<humans>`` id or a config; ``mode`` defaults to ``"respawn"``
    :param n_copies: simulator copies (the paper's 16 rollout threads)
    :param num_cpus: worker processes (0: all copies in this process)
    :param seed: seed of the first reset (``RecurrentPPO(seed=...)`` reseeds it too)
    :param render_mode: None or ``"rgb_array"``
    :param monitor: wrap in :class:`~stable_baselines3.common.vec_env.VecMonitor` (per-robot episode stats)
    :param backend: ``"batched"`` or ``"supersuit"`` (see :class:`MultiRobotVecEnv`); None picks ``"batched"``
        in one process
    :param stagger_time_limits: spread the copies' time limits evenly over ``max_steps`` (see
        :class:`MultiRobotVecEnv`)
    :param shield: None, or ``"orca"`` to train with the ORCA safety shield between the policy and the simulators
        (:class:`ShieldedVecEnv`; the batched backend)
    :param shield_responsibility: the shield's share of the avoidance, in [0, 1] (only with a shield)
    :param env_kwargs: config overrides, e.g. ``human={"policy": "sf"}``
    """
    seed = check_seed(seed)
    _check_env_keywords(env_kwargs)
    shield, shield_responsibility = check_shield(shield, shield_responsibility)
    env_kwargs.setdefault("mode", "respawn")
    config = make_config(env_id, **env_kwargs)
    venv: VecEnv = MultiRobotVecEnv(
        config, n_copies=n_copies, num_cpus=num_cpus, render_mode=render_mode, backend=backend,
        stagger_time_limits=stagger_time_limits,
    )
    if seed is not None:
        venv.seed(seed)
    if shield is not None:
        venv = ShieldedVecEnv(venv, responsibility=shield_responsibility)
    if monitor:
        from stable_baselines3.common.vec_env import VecMonitor

        venv = VecMonitor(venv, info_keywords=("final_status",))
    return venv


def _check_env_keywords(env_kwargs: dict[str, Any]) -> None:
    """Refuse a keyword of :func:`make_vec_env` that is no config key, with make_vec_env's own parameters among
    the suggestions: a typo of ``seed`` or ``n_copies`` lands in ``env_kwargs``, where the config's names alone
    would suggest an unrelated key.

    :param env_kwargs: the keywords :func:`make_vec_env` passes on to :func:`~multicrowdnav.make_config`
    :raises ValueError: for an unknown top-level key (of a dotted key: its first part), with a suggestion
    """
    config_keys = [f.name for f in dataclasses.fields(MultiCrowdNavConfig)]
    unknown = {key.split(".", 1)[0] for key in env_kwargs} - set(config_keys)
    if not unknown:
        return
    own = [name for name in inspect.signature(make_vec_env).parameters if name not in ("env_id", "env_kwargs")]
    key = sorted(unknown)[0]
    hint = difflib.get_close_matches(key, own + config_keys, n=1)
    if hint and hint[0] in config_keys:  # a config key is the closest name: the config's own message
        suggest_unknown(MultiCrowdNavConfig, unknown, "")
    extra = f" Did you mean {hint[0]!r}?" if hint else ""
    raise ValueError(f"unknown keyword {key!r} for make_vec_env: neither one of its parameters nor a key of "
                     f"MultiCrowdNavConfig.{extra} make_vec_env's parameters: {own}; config keys: {config_keys}")


class ShieldedVecEnv(VecEnvWrapper):
    """Training with the ORCA safety shield: every action of the rollout passes through the shield
    (:class:`~sb3_multisoc.baselines.shield.ShieldedController`'s step) before the simulator executes it.

    The shield is part of the environment's dynamics: PPO learns from the policy's own actions (their
    log-probabilities and advantages), the simulator moves the robots by the shielded ones. Each action is shielded
    against what its robot perceives (its last observation, kept from the last reset or step) and the static map of
    its own scene (:meth:`MultiRobotVecEnv.scene_rows`: with a scene distribution, each group's current scene).
    Wrap the :class:`MultiRobotVecEnv` itself, below ``VecMonitor`` and ``VecNormalize`` (the shield reads raw
    observations); :func:`make_vec_env` does it with ``shield="orca"``.

    :param venv: the simulators (batched backend)
    :param responsibility: the shield's share of the avoidance, in [0, 1]; 0 executes the policy's actions as they
        are
    :param orca_options: the shield's other parameters (see :class:`~sb3_multisoc.baselines.shield.ShieldedController`)
    """

    def __init__(self, venv: MultiRobotVecEnv, responsibility: float = 1.0, **orca_options: Any) -> None:
        if not isinstance(venv, MultiRobotVecEnv):
            raise ValueError(f"venv={venv!r} is not allowed; ShieldedVecEnv wraps a MultiRobotVecEnv (make_vec_env) "
                             "directly, below VecMonitor and VecNormalize")
        venv.scene_rows()  # the supersuit backend fails now, not at the first step
        super().__init__(venv)
        self.responsibility = check_responsibility(responsibility)
        self.orca_options = dict(orca_options)
        self._make_shield()  # bad options fail now
        self._shields: list[Any] = []
        self._scenes: list[MultiCrowdNavConfig | None] = []
        self._observations: dict[str, np.ndarray] | None = None
        #: actions the shield changed, and actions it saw, since the wrapper was built
        self.n_shielded = 0
        self.n_actions = 0

    def _make_shield(self) -> Any:
        """A shield for one scene (configured when its scene is first stepped)."""
        return ShieldedController(_NoInner(), responsibility=self.responsibility, **self.orca_options)

    def reset(self) -> VecEnvObs:
        self._observations = self.venv.reset()
        return self._observations

    def refresh(self) -> None:
        """Read the observations again from the simulators (after their state was replaced: a resume)."""
        self._observations = self.venv.observe()

    def step_async(self, actions: np.ndarray) -> None:
        if self._observations is None:
            self.refresh()
        actions = np.asarray(actions)
        shielded = np.array(actions, copy=True)
        for g, (rows, config, obstacles) in enumerate(self.venv.scene_rows()):
            if g == len(self._shields):
                self._shields.append(self._make_shield())
                self._scenes.append(None)
            shield = self._shields[g]
            if self._scenes[g] is not config:  # a new scene: its time step, robots and map
                shield.orca.configure(config, obstacles)
                self._scenes[g] = config
            shielded[rows] = shield.shield_batch({key: value[rows] for key, value in self._observations.items()},
                                                 actions[rows])
        self.n_actions += len(actions)
        self.n_shielded += int(np.count_nonzero(np.any(shielded != actions, axis=1)))
        self.venv.step_async(shielded)

    def step_wait(self) -> VecEnvStepReturn:
        observations, rewards, dones, infos = self.venv.step_wait()
        self._observations = observations
        return observations, rewards, dones, infos


class _NoInner:
    """The inner controller of a :class:`ShieldedVecEnv`'s shield: the policy acts outside it."""

    def reset(self, agents: Any) -> None:
        pass

    def act(self, observations: Any) -> dict[str, np.ndarray]:
        raise RuntimeError("ShieldedVecEnv shields the policy's actions with shield_batch")


#: observation keys that VecNormalize may normalise (masks and the visibility matrix must stay 0/1)
NORMALIZE_OBS_KEYS = ("ego", "nodes")


def make_vec_normalize(venv: VecEnv, **kwargs: Any) -> VecEnv:
    """``VecNormalize`` that leaves ``node_mask`` and ``visibility`` untouched."""
    from stable_baselines3.common.vec_env import VecNormalize

    kwargs.setdefault("norm_obs_keys", list(NORMALIZE_OBS_KEYS))
    return VecNormalize(venv, **kwargs)
