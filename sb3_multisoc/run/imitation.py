"""A head start from a classical robot: behaviour cloning and DAgger for the recurrent graph policies.

``sb3-multisoc pretrain ENTRY`` (:func:`pretrain`) lets a built-in controller (``orca-full`` by default, any of
:data:`~sb3_multisoc.evaluation.controllers.BUILTIN_CONTROLLERS`, optionally through the ORCA shield) drive the
entry's training env, records what it saw and did, and fits the entry's RecurrentPPO policy to it; DAgger rounds
(Ross, Gordon and Bagnell 2011) then let the student drive, the expert label every state the student reaches, and
fit again on the grown data set. The output is a run directory like ``train``'s, whose ``<env>.zip`` and
``vecnormalize.pkl`` ``sb3-multisoc train -i`` continues with PPO.

The ``imitation`` library (the SB3 ecosystem's) is not used: its releases (1.0.1) require
``stable-baselines3~=2.2.1`` and ``gymnasium~=0.29``, and this project runs gymnasium 1.x with SB3 2.9. What is
needed here is small and sits on SB3's policy API:

* **Demonstrations** (:class:`Demonstrations`): rollouts of ``n_steps`` (the entry's) by ``num_envs`` robots, as
  RecurrentPPO's rollout buffer holds them: raw observations, the expert's action, raw rewards, episode starts,
  dones and time-limit truncations. The expert plans from each robot's raw observation (before VecNormalize),
  configured with the scene of its rows (:meth:`~sb3_multisoc.vec_env.MultiRobotVecEnv.scene_rows`: with a scene
  distribution, each group's current scene and map). The expert's actions are clipped into the action space, as
  SB3 clips the policy's before the env sees them (ORCA's velocities are within ``v_pref``, so in practice
  nothing changes). The env is stepped through the entry's wrappers, so VecNormalize's statistics are gathered on
  the demonstrations as PPO would gather them.
* **Behaviour cloning** (:func:`fit`): maximise the log-likelihood of the expert's action under the policy's
  Gaussian, through ``policy.evaluate_actions(obs, actions, lstm_states, episode_starts)`` on padded sequences cut
  at episode starts, exactly as RecurrentPPO's update feeds it (sb3-contrib's ``create_sequencers``), the GRU state
  reset at every episode start. The log-std takes part but is held at or above ``log_std_min`` (default: the
  policy's initial log-std, the entry's ``log_std_init``): unbounded, the likelihood of a deterministic expert
  drives the std to the residual error, and PPO would start without exploration; at the floor the loss is the
  mean's squared error scaled by the variance. The value head is fitted to the demonstrations' discounted returns
  (normalised rewards where the entry normalises them, PPO's scale) so PPO does not start from a random critic.
  The recurrent state at the start of every stored sequence is recomputed with the current policy before each
  epoch (one forward pass over the data), not kept from the rollout, since the policy changes a lot over BC.
* **DAgger** (:func:`collect`): in round ``k >= 1`` each robot executes the expert's action with probability
  ``beta_k = beta * beta_decay ** (k - 1)`` (per step, or per robot-episode with ``mixing="episode"``), else the
  student's deterministic action; the expert labels every step either way, the data set grows, and the student
  is fitted again on all of it (round 0 is behaviour cloning: ``beta = 1``).
* **Stopping and continuing** (:func:`continue_pretrain`, ``pretrain -i RUN``): at ``--time-limit``, at SIGTERM
  or Ctrl-C (``train``'s handler), or at the test hook ``stop_after_epochs``, a run stops before its next round
  or epoch and writes ``<run>/resume/``: ``train``'s resumable state (:mod:`~sb3_multisoc.run.resume`: the model,
  the simulators, VecNormalize, the global generators) plus the data set, Adam's state, the generator of the coins
  and shuffles, the round and epoch reached and the record so far, all as data. Continued, the run ends with the
  same parameters, bit for bit, as a run that was not interrupted.

:class:`CriticWarmupCallback` and :class:`ImitationTermCallback` (entry callbacks) guard the head start during
PPO: with the first, only the critic learns during the first PPO updates, so that the cloned actor is not moved by
advantages of an unfitted critic; with the second, the expert labels the states of every rollout and a fading
cloning term pulls the policy toward its actions before each PPO update.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import math
import shlex
import shutil
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml
from sb3_contrib.common.recurrent.buffers import create_sequencers
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecNormalize, unwrap_vec_normalize

from multicrowdnav import make_config

from ..baselines.classical import _ObservationController
from ..evaluation.controllers import BUILTIN_CONTROLLERS, make_controller_factory, resolve_device
from ..evaluation.protocol import METRIC_NAMES, evaluate
from ..evaluation.shield import ShieldedController, check_shield, shielded
from ..files import atomic_write_text
from ..policies.multisoc import RecurrentGraphPolicy
from ..vec_env import MultiRobotVecEnv, make_vec_env
from .resume import (
    RESUME_DIR,
    check_resumable,
    load_resume_state,
    parse_duration,
    save_resume_state,
    write_from_handler,
)
from .snapshot import read_arrays, read_snapshot, write_snapshot
from .spec import EVAL_SEED, check_output_dir, check_vec_env_kwargs, policy_class, read_data_file
from .training import (
    atomic_save,
    build_model,
    check_run_size,
    graceful_signals,
    merge_env_kwargs,
    next_run_dir,
    plain,
    run_params,
    save_normalization,
    with_normalization,
    write_run_files,
)
from .zoo import validate_keys

#: how DAgger mixes the expert and the student: a coin per robot and step, or per robot-episode
MIXING = ("step", "episode")

#: the value loss leaves out steps whose discounted return is cut off (a time limit, the end of the data) before
#: the discount falls to this share: their Monte Carlo target would be biased low
RETURN_HORIZON_SHARE = 0.1


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}={value!r} is not allowed; expected an integer >= {minimum}")
    return int(value)


def _check_float(name: str, value: Any, low: float, high: float = math.inf, *, low_open: bool = False) -> float:
    ok = isinstance(value, (int, float, np.floating)) and not isinstance(value, bool) and math.isfinite(float(value))
    if ok:
        ok = (float(value) > low if low_open else float(value) >= low) and float(value) <= high
    if not ok:
        bound = f"{'>' if low_open else '>='} {low}" + (f" and <= {high}" if math.isfinite(high) else "")
        raise ValueError(f"{name}={value!r} is not allowed; expected a finite number {bound}")
    return float(value)


def experts() -> list[str]:
    """The built-in controllers that plan from each robot's own observation, so that they can label any state a
    student reaches (a privileged planner that reads the simulator, ``oracle``, cannot: it has ``attach``)."""
    return [name for name, factory in BUILTIN_CONTROLLERS.items()
            if not hasattr(getattr(factory, "func", factory), "attach")]


def check_expert(expert: Any) -> str:
    """The name of an expert (:func:`experts`).

    :raises ValueError: for anything else, naming the allowed ones
    """
    if isinstance(expert, str) and expert in BUILTIN_CONTROLLERS and expert not in experts():
        raise ValueError(f"expert={expert!r} reads the simulator, not the robot's observation, so it cannot label "
                         f"the states a student reaches; allowed: {experts()}")
    if not isinstance(expert, str) or expert not in BUILTIN_CONTROLLERS:
        raise ValueError(f"expert={expert!r} is not a built-in controller; allowed: {experts()}")
    return expert


# ---------------------------------------------------------------------------------------------------- the expert
class ExpertLabeler:
    """The expert's actions for every robot of a :class:`~sb3_multisoc.vec_env.MultiRobotVecEnv`, from the robots'
    raw observations, each group of rows planned with its own scene's config and map.

    :param expert: a name of :data:`~sb3_multisoc.evaluation.controllers.BUILTIN_CONTROLLERS`
    :param shield: None, or ``"orca"``: the expert's actions pass through the ORCA shield
    :param shield_responsibility: the shield's share of the avoidance
    """

    def __init__(self, expert: str = "orca-full", shield: str | None = None,
                 shield_responsibility: float = 1.0) -> None:
        self.expert = check_expert(expert)
        self.shield, self.shield_responsibility = check_shield(shield, shield_responsibility)
        self._controllers: list[Any] = []
        self._scenes: list[tuple[Any, Any]] = []

    def _make(self) -> Any:
        inner = BUILTIN_CONTROLLERS[self.expert]
        if self.shield is None:
            return inner()
        return shielded(inner, shield=self.shield, responsibility=self.shield_responsibility)

    @staticmethod
    def _configure(controller: Any, config: Any, obstacles: Any) -> None:
        # the engine's own map (a random_obstacles scene draws its map per episode), where the controller takes it
        if isinstance(controller, ShieldedController):
            ExpertLabeler._configure(controller.inner, config, obstacles)
            controller.orca.configure(config, obstacles)
        elif isinstance(controller, _ObservationController):
            controller.configure(config, obstacles)
        elif callable(getattr(controller, "configure", None)):
            controller.configure(config)

    def label(self, base: MultiRobotVecEnv, observations: Mapping[str, np.ndarray],
              episode_starts: np.ndarray) -> np.ndarray:
        """The expert's action of every sub-env, clipped into the action space.

        :param base: the simulators (the innermost vec env)
        :param observations: key -> (num_envs, ...) raw observations
        :param episode_starts: (num_envs,) True on a robot's first step of its episode
        :return: (num_envs, 2) float32 actions
        """
        actions = np.zeros((base.num_envs, *base.action_space.shape), dtype=np.float32)
        for g, (rows, config, obstacles) in enumerate(base.scene_rows()):
            if g == len(self._controllers):
                self._controllers.append(self._make())
                self._scenes.append((None, None))
            controller = self._controllers[g]
            if self._scenes[g][0] is not config or self._scenes[g][1] is not obstacles:
                self._configure(controller, config, obstacles)
                self._scenes[g] = (config, obstacles)
            ids = np.arange(base.num_envs)[rows]
            actions[rows] = controller.act_batch({k: v[rows] for k, v in observations.items()}, ids,
                                                 np.asarray(episode_starts)[rows])
        space = base.action_space
        return np.clip(actions, space.low, space.high).astype(np.float32)


# ----------------------------------------------------------------------------------------------- demonstrations
@dataclass
class Chunk:
    """``T`` consecutive steps of ``E`` robots (arrays ``(T, E, ...)``), as one rollout of RecurrentPPO."""

    observations: dict[str, np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray
    episode_starts: np.ndarray
    dones: np.ndarray
    truncated: np.ndarray
    #: where the expert's action was executed (all True in behaviour cloning)
    expert_driven: np.ndarray
    #: the DAgger round that collected it (0: behaviour cloning)
    round: int

    @property
    def n_steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def n_envs(self) -> int:
        return int(self.actions.shape[1])


@dataclass
class Demonstrations:
    """The data set: chunks in the order they were collected; the chunks of one round follow each other in time
    (the env was reset at the start of the round)."""

    chunks: list[Chunk] = field(default_factory=list)

    @property
    def agent_steps(self) -> int:
        """Labelled agent-steps (one robot, one step)."""
        return sum(c.n_steps * c.n_envs for c in self.chunks)

    def rounds(self) -> list[list[int]]:
        """The chunk indices of each round, in time order."""
        out: dict[int, list[int]] = {}
        for i, chunk in enumerate(self.chunks):
            out.setdefault(chunk.round, []).append(i)
        return [out[k] for k in sorted(out)]


def _policy_predict(model: Any, observations: Mapping[str, np.ndarray], state: Any,
                    episode_starts: np.ndarray) -> tuple[np.ndarray, Any]:
    return model.policy.predict(observations, state=state, episode_start=episode_starts, deterministic=True)


def collect(model: Any, venv: VecEnv, labeler: ExpertLabeler, agent_steps: int, *, beta: float = 1.0,
            mixing: str = "step", rng: np.random.Generator, round_index: int = 0, noise: float = 0.0,
            progress: Callable[[int], None] | None = None) -> list[Chunk]:
    """Drive ``venv`` for at least ``agent_steps`` agent-steps (whole rollouts of the entry's ``n_steps``) and return
    the labelled chunks.

    The env is reset first. Each robot executes the expert's action with probability ``beta`` (per step, or drawn
    once per robot-episode with ``mixing="episode"``), else the student's deterministic action; the expert labels
    every step. With ``beta = 1`` the student is not run at all. With ``noise > 0`` the expert's executed action
    gets Gaussian noise of that standard deviation (clipped into the action space), while its label stays the
    clean action (DART, Laskey et al. 2017): the demonstrations then visit states off the expert's path with the
    expert's correction, and the robot's own velocity no longer predicts the label (a clone that copies its
    velocity stands still once slowed down).

    :param model: the RecurrentPPO student (its ``n_steps`` is the chunk length)
    :param venv: the training env (VecNormalize, if any, outermost; it keeps gathering its statistics)
    :param labeler: the expert
    :param agent_steps: agent-steps to collect (rounded up to whole chunks)
    :param beta: probability of the expert's action
    :param mixing: one of :data:`MIXING`
    :param rng: the mixing coins' generator
    :param round_index: recorded in each chunk
    :param noise: standard deviation of the noise on the expert's executed actions (action units); 0: none
    :param progress: called with the agent-steps of each env step
    """
    if mixing not in MIXING:
        raise ValueError(f"mixing={mixing!r} is not allowed; choose one of {list(MIXING)}")
    base = venv.unwrapped
    if not isinstance(base, MultiRobotVecEnv):
        raise ValueError(f"the env's simulators are a {type(base).__name__}, not a MultiRobotVecEnv (make_vec_env)")
    normalizer = venv if isinstance(venv, VecNormalize) else None
    n_envs, horizon = venv.num_envs, int(model.n_steps)
    n_chunks = max(1, math.ceil(agent_steps / (n_envs * horizon)))
    obs = venv.reset()
    starts = np.ones(n_envs, dtype=bool)
    expert_episode = rng.random(n_envs) < beta
    state = None
    chunks: list[Chunk] = []
    for _ in range(n_chunks):
        raw_obs = {k: np.zeros((horizon, n_envs, *v.shape[1:]), dtype=np.float32) for k, v in obs.items()}
        arrays = {name: np.zeros((horizon, n_envs), dtype=dtype) for name, dtype in (
            ("rewards", np.float32), ("episode_starts", bool), ("dones", bool), ("truncated", bool),
            ("expert_driven", bool))}
        actions_out = np.zeros((horizon, n_envs, *venv.action_space.shape), dtype=np.float32)
        for t in range(horizon):
            raw = normalizer.get_original_obs() if normalizer is not None else obs
            expert = labeler.label(base, raw, starts)
            if mixing == "episode":
                expert_episode = np.where(starts, rng.random(n_envs) < beta, expert_episode)
                use_expert = expert_episode
            else:
                use_expert = rng.random(n_envs) < beta
            driven = expert
            if noise > 0.0:
                space = venv.action_space
                driven = np.clip(expert + rng.normal(0.0, noise, expert.shape), space.low, space.high)
                driven = driven.astype(np.float32)
            if beta >= 1.0:
                executed = driven
            else:
                student, state = _policy_predict(model, obs, state, starts)
                executed = np.where(use_expert[:, None], driven, student).astype(np.float32)
            for key in raw_obs:
                raw_obs[key][t] = raw[key]
            actions_out[t] = expert
            arrays["episode_starts"][t] = starts
            arrays["expert_driven"][t] = use_expert if beta < 1.0 else True
            obs, rewards, dones, infos = venv.step(executed)
            arrays["rewards"][t] = normalizer.get_original_reward() if normalizer is not None else rewards
            arrays["dones"][t] = dones
            arrays["truncated"][t] = [bool(info.get("TimeLimit.truncated", False)) for info in infos]
            starts = np.asarray(dones, dtype=bool)
            if progress is not None:
                progress(n_envs)
        chunks.append(Chunk(raw_obs, actions_out, arrays["rewards"], arrays["episode_starts"], arrays["dones"],
                            arrays["truncated"], arrays["expert_driven"], round_index))
    return chunks


def discounted_returns(chunks: list[Chunk], gamma: float, reward_scale: Callable[[np.ndarray], np.ndarray]
                       ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Monte Carlo discounted returns of consecutive chunks (one round), and where they are complete enough to fit.

    A return is cut off at a time-limit truncation and at the end of the round; a step less than
    ``log(RETURN_HORIZON_SHARE) / log(gamma)`` steps before such a cut is left out of the value loss (its target
    misses more than that share of the discounted future). Steps before a real termination always count.

    :param chunks: the chunks of one round, in time order
    :param gamma: discount factor
    :param reward_scale: the rewards as PPO sees them (VecNormalize's ``normalize_reward``, or identity)
    :return: ``(returns, valid)``: one ``(T, E)`` array of each per chunk
    """
    rewards = np.concatenate([reward_scale(c.rewards.astype(np.float64)) for c in chunks])
    dones = np.concatenate([c.dones for c in chunks])
    truncated = np.concatenate([c.truncated for c in chunks])
    n, n_envs = rewards.shape
    if gamma <= 0.0:
        horizon = 1.0
    elif gamma < 1.0:
        horizon = math.log(RETURN_HORIZON_SHARE) / math.log(gamma)
    else:
        horizon = math.inf
    returns = np.zeros((n, n_envs))
    valid = np.zeros((n, n_envs), dtype=bool)
    running = np.zeros(n_envs)
    to_end = np.zeros(n_envs)  # steps from t to the end of its episode (or of the data), t included
    cut = np.ones(n_envs, dtype=bool)  # the episode of step t is cut off (the data ends inside it)
    for t in range(n - 1, -1, -1):
        ended = dones[t]  # step t is the last of its episode
        running = np.where(ended, 0.0, running)
        cut = np.where(ended, truncated[t], cut)
        to_end = np.where(ended, 0.0, to_end)
        running = rewards[t] + gamma * running
        to_end = to_end + 1.0
        returns[t] = running
        valid[t] = ~cut | (to_end >= horizon)
    bounds = np.cumsum([0] + [c.n_steps for c in chunks])
    return ([returns[a:b].astype(np.float32) for a, b in zip(bounds[:-1], bounds[1:], strict=True)],
            [valid[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)])


# ----------------------------------------------------------------------------------------------- the BC update
@dataclass
class _Flat:
    """The data set flattened as RecurrentPPO's buffer flattens a rollout (env-major within each chunk)."""

    observations: dict[str, np.ndarray]
    actions: np.ndarray
    episode_starts: np.ndarray
    returns: np.ndarray
    valid: np.ndarray
    #: the first row of each (chunk, env) segment of ``T`` rows
    segment_rows: np.ndarray
    #: 1 on each segment's first row (a sub-env change, in sb3-contrib's words)
    env_change: np.ndarray
    #: the index of each chunk's first segment, to refresh the segments' initial states round by round
    chunk_segments: list[int]
    #: rows of a segment (the entry's ``n_steps``)
    segment_length: int


def _flatten(data: Demonstrations, normalize: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]],
             gamma: float, reward_scale: Callable[[np.ndarray], np.ndarray]) -> _Flat:
    returns: dict[int, np.ndarray] = {}
    valid: dict[int, np.ndarray] = {}
    for chunk_ids in data.rounds():
        r, v = discounted_returns([data.chunks[i] for i in chunk_ids], gamma, reward_scale)
        for i, ret, ok in zip(chunk_ids, r, v, strict=True):
            returns[i], valid[i] = ret, ok

    def env_major(array: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(array.swapaxes(0, 1).reshape(-1, *array.shape[2:]))

    obs_parts: dict[str, list[np.ndarray]] = {k: [] for k in data.chunks[0].observations}
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("actions", "episode_starts", "returns", "valid")}
    segment_rows, chunk_segments = [], []
    offset = 0
    for i, chunk in enumerate(data.chunks):
        normalized = normalize({k: v.reshape(-1, *v.shape[2:]) for k, v in chunk.observations.items()})
        for k, v in normalized.items():
            obs_parts[k].append(env_major(np.asarray(v, dtype=np.float32).reshape(chunk.observations[k].shape)))
        parts["actions"].append(env_major(chunk.actions))
        parts["episode_starts"].append(env_major(chunk.episode_starts.astype(np.float32)))
        parts["returns"].append(env_major(returns[i]))
        parts["valid"].append(env_major(valid[i].astype(np.float32)))
        chunk_segments.append(len(segment_rows))
        segment_rows.extend(offset + e * chunk.n_steps for e in range(chunk.n_envs))
        offset += chunk.n_steps * chunk.n_envs
    env_change = np.zeros(offset, dtype=np.float32)
    env_change[np.asarray(segment_rows)] = 1.0
    return _Flat({k: np.concatenate(v) for k, v in obs_parts.items()},
                 *(np.concatenate(parts[k]) for k in ("actions", "episode_starts", "returns", "valid")),
                 np.asarray(segment_rows, dtype=np.int64), env_change, chunk_segments, data.chunks[0].n_steps)


def _to_tensor(array: np.ndarray, device: th.device) -> th.Tensor:
    return th.as_tensor(array, device=device)


@th.no_grad()
def _segment_states(policy: RecurrentActorCriticPolicy, data: Demonstrations, flat: _Flat,
                    batch_rows: int = 8192) -> tuple[np.ndarray, np.ndarray]:
    """The recurrent state of the current policy at the first row of every segment: the policy is run through
    each round's chunks in time order from zeros (the round started with a reset), in evaluation mode as
    RecurrentPPO's rollouts run it.

    :return: ``(h, c)``, each ``(n_segments, n_layers, hidden)``
    """
    was_training = policy.training
    policy.set_training_mode(False)
    n_layers, _, hidden = policy.lstm_hidden_state_shape
    n_segments = len(flat.segment_rows)
    h_out = np.zeros((n_segments, n_layers, hidden), dtype=np.float32)
    c_out = np.zeros_like(h_out)
    device = policy.device
    for chunk_ids in data.rounds():
        n_envs = data.chunks[chunk_ids[0]].n_envs
        h = th.zeros((n_layers, n_envs, hidden), device=device)
        c = th.zeros_like(h)
        for i in chunk_ids:
            chunk = data.chunks[i]
            first = flat.chunk_segments[i]
            h_out[first:first + n_envs] = h.swapaxes(0, 1).cpu().numpy()
            c_out[first:first + n_envs] = c.swapaxes(0, 1).cpu().numpy()
            start = int(flat.segment_rows[first])
            rows = slice(start, start + chunk.n_steps * n_envs)
            obs = {k: v[rows] for k, v in flat.observations.items()}
            features = []
            for a in range(0, chunk.n_steps * n_envs, batch_rows):
                features.append(policy.extract_features({k: _to_tensor(v[a:a + batch_rows], device)
                                                         for k, v in obs.items()}))
            _, (h, c) = policy._run_rnn(th.cat(features), (h, c), _to_tensor(flat.episode_starts[rows], device))
    policy.set_training_mode(was_training)
    return h_out, c_out


def _minibatch(flat: _Flat, segments: np.ndarray, states: tuple[np.ndarray, np.ndarray], device: th.device
               ) -> tuple[dict[str, th.Tensor], th.Tensor, RNNStates, th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
    """The padded sequences of ``segments`` as RecurrentPPO's minibatches are built: cut at episode starts and
    segment starts, padded with zeros, the initial state of each from its segment (a sequence that starts an
    episode is reset by ``evaluate_actions`` anyway)."""
    length = flat.segment_length
    rows_in = (flat.segment_rows[segments][:, None] + np.arange(length)[None, :]).reshape(-1)
    seq_starts, _, _ = create_sequencers(flat.episode_starts[rows_in], flat.env_change[rows_in], device)
    lengths = np.diff(np.append(seq_starts, len(rows_in)))
    max_length = int(lengths.max())
    steps = np.arange(max_length)
    inside = steps[None, :] < lengths[:, None]
    rows = rows_in[np.where(inside, seq_starts[:, None] + steps[None, :], 0)].reshape(-1)
    padding = ~inside.reshape(-1)

    def gather(array: np.ndarray) -> th.Tensor:
        out = array[rows]
        out[padding] = 0
        return _to_tensor(out, device)

    # the segment of each sequence's first row, and that row's state (zeros within a segment: an episode start)
    first_rows = rows_in[seq_starts]
    seg_of_row = np.repeat(segments, length)[seq_starts]
    at_segment_start = flat.env_change[first_rows] > 0
    h = np.where(at_segment_start[:, None, None], states[0][seg_of_row], 0.0).astype(np.float32)
    c = np.where(at_segment_start[:, None, None], states[1][seg_of_row], 0.0).astype(np.float32)
    h_t = _to_tensor(h.swapaxes(0, 1), device).contiguous()
    c_t = _to_tensor(c.swapaxes(0, 1), device).contiguous()
    observations = {k: gather(v) for k, v in flat.observations.items()}
    mask = _to_tensor((~padding).astype(np.float32), device)
    return (observations, gather(flat.actions), RNNStates((h_t, c_t), (h_t, c_t)), gather(flat.episode_starts),
            gather(flat.returns), gather(flat.valid) * mask, mask)


def fit(model: Any, data: Demonstrations, *, epochs: int, batch_size: int, learning_rate: float,
        vf_coef: float = 0.5, max_grad_norm: float | None = 0.5, log_std_min: float | None = None,
        gamma: float = 0.99, normalizer: VecNormalize | None = None, rng: np.random.Generator,
        optimizer: th.optim.Optimizer | None = None, deadline: float | None = None,
        progress: Callable[[int], None] | None = None,
        should_stop: Callable[[int], bool] | None = None) -> list[dict[str, float]]:
    """Behaviour cloning of ``model.policy`` on ``data`` (see the module docstring), ``epochs`` passes.

    :param model: the RecurrentPPO student
    :param data: the demonstrations
    :param epochs: passes over the data
    :param batch_size: agent-steps per minibatch (whole segments of the entry's ``n_steps``; at least one)
    :param learning_rate: Adam's step size
    :param vf_coef: weight of the value loss
    :param max_grad_norm: gradient clipping (None: none)
    :param log_std_min: floor of the policy's log-std after each step (None: none)
    :param gamma: discount of the value targets
    :param normalizer: the VecNormalize whose current statistics normalise observations and rewards
    :param rng: the minibatch shuffles' generator
    :param optimizer: an Adam kept across DAgger rounds (None: a new one)
    :param deadline: ``time.monotonic()`` after which no new epoch starts
    :param progress: called after each minibatch with its agent-steps
    :param should_stop: called before each epoch with the number of epochs this call has run; True: no new epoch
        (``pretrain``'s time limit, signals and test hook)
    :return: per epoch: ``nll`` (mean negative log-likelihood of the expert's actions over the epoch's
        minibatches), ``value_loss`` (mean squared error of the values), ``log_std`` (its mean after the epoch)
    """
    policy = model.policy
    device = policy.device
    if normalizer is not None:
        def normalize(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
            return normalizer.normalize_obs(obs)

        def scale(rewards: np.ndarray) -> np.ndarray:
            return normalizer.normalize_reward(rewards) if normalizer.norm_reward else rewards
    else:
        def normalize(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
            return obs

        def scale(rewards: np.ndarray) -> np.ndarray:
            return rewards
    flat = _flatten(data, normalize, gamma, scale)
    length = data.chunks[0].n_steps
    per_batch = max(1, batch_size // length)
    if optimizer is None:
        optimizer = th.optim.Adam(policy.parameters(), lr=learning_rate)
    history = []
    for done in range(epochs):
        if deadline is not None and time.monotonic() > deadline:
            break
        if should_stop is not None and should_stop(done):
            break
        states = _segment_states(policy, data, flat)
        policy.set_training_mode(True)
        order = rng.permutation(len(flat.segment_rows))
        totals = {"nll": 0.0, "value_loss": 0.0}
        weight = {"nll": 0.0, "value_loss": 0.0}
        for a in range(0, len(order), per_batch):
            segments = order[a:a + per_batch]
            obs, actions, lstm_states, starts, returns, valid, mask = _minibatch(flat, segments, states, device)
            values, log_prob, _ = policy.evaluate_actions(obs, actions, lstm_states, starts)
            n = mask.sum()
            nll = -(log_prob * mask).sum() / n
            n_valid = valid.sum()
            value_loss = (((values.flatten() - returns) ** 2) * valid).sum() / th.clamp(n_valid, min=1.0)
            loss = nll + vf_coef * value_loss
            optimizer.zero_grad()
            loss.backward()
            if max_grad_norm is not None:
                th.nn.utils.clip_grad_norm_(policy.parameters(), max_grad_norm)
            optimizer.step()
            if log_std_min is not None and hasattr(policy, "log_std"):
                with th.no_grad():
                    policy.log_std.clamp_(min=log_std_min)
            totals["nll"] += float(nll.detach()) * float(n)
            weight["nll"] += float(n)
            totals["value_loss"] += float(value_loss.detach()) * float(n_valid)
            weight["value_loss"] += float(n_valid)
            if progress is not None:
                progress(int(n))
        row = {k: totals[k] / weight[k] if weight[k] else math.nan for k in totals}
        row["log_std"] = float(policy.log_std.detach().mean()) if hasattr(policy, "log_std") else math.nan
        history.append(row)
    policy.set_training_mode(False)
    return history


def _edges(policy: Any) -> Any:
    """The argmax edges of a MultiSoc policy's Edge-Selector (its deterministic actions take them), else nothing."""
    extractor = getattr(policy, "features_extractor", None)
    if callable(getattr(extractor, "deterministic_edges", None)):
        return extractor.deterministic_edges()
    return contextlib.nullcontext()


@th.no_grad()
def action_error(model: Any, data: Demonstrations, normalizer: VecNormalize | None = None) -> float:
    """Mean absolute difference (per action component) between the policy's mean actions and the expert's on
    ``data`` (e.g. held-out demonstrations), the policy run through each round from zeros as it would drive
    (evaluation mode: a MultiSoc policy takes its argmax edges, as its deterministic actions do)."""
    policy = model.policy
    flat = _flatten(data, (lambda o: normalizer.normalize_obs(o)) if normalizer is not None else (lambda o: o),
                    0.99, lambda r: r)
    states = _segment_states(policy, data, flat)
    policy.set_training_mode(False)
    segments = np.arange(len(flat.segment_rows))
    errors, count = 0.0, 0.0
    for a in range(0, len(segments), 64):
        obs, actions, lstm_states, starts, _, _, mask = _minibatch(flat, segments[a:a + 64], states, policy.device)
        with _edges(policy):
            distribution, _ = policy.get_distribution(obs, lstm_states.pi, starts)
        mean = distribution.distribution.mean
        errors += float(((mean - actions).abs().mean(dim=1) * mask).sum())
        count += float(mask.sum())
    return errors / max(count, 1.0)


# ------------------------------------------------------------------------------------------ keeping the head start
def updates_done(model: Any) -> int:
    """PPO updates (whole rollouts) done so far, from the model's step count: what a resumed run restores."""
    return int(model.num_timesteps) // max(1, model.n_steps * model.n_envs)


class CriticWarmupCallback(BaseCallback):
    """For the first ``n_updates`` PPO updates only the critic learns (the value MLP and head): the extractor, the
    shared RNN and the actor are frozen, so that the advantages of a critic still fitting the new returns do not
    move a cloned actor. An entry callback (``callback: [{sb3_multisoc.run.imitation.CriticWarmupCallback:
    {n_updates: 5}}]``); a run continued past them trains everything.

    :param n_updates: PPO updates (rollouts) with the actor frozen
    """

    def __init__(self, n_updates: int = 5, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.n_updates = _check_int("n_updates", n_updates, 0)
        self._frozen: list[th.nn.Parameter] = []

    def _critic_parameters(self) -> set[int]:
        policy = self.model.policy
        critic = list(policy.value_net.parameters()) + list(policy.mlp_extractor.value_net.parameters())
        return {id(p) for p in critic}

    def _on_rollout_start(self) -> None:
        # the update count so far says whether this rollout's update is a warm-up one; deciding at the rollout's
        # start freezes the actor before any other callback's end-of-rollout step (ImitationTermCallback's)
        updates = updates_done(self.model)
        critic = self._critic_parameters()
        if updates < self.n_updates and not self._frozen:
            self._frozen = [p for p in self.model.policy.parameters() if id(p) not in critic and p.requires_grad]
            for p in self._frozen:
                p.requires_grad_(False)
        elif updates >= self.n_updates and self._frozen:
            self._thaw()

    def _thaw(self) -> None:
        for p in self._frozen:
            p.requires_grad_(True)
        self._frozen = []

    def _on_training_end(self) -> None:
        self._thaw()

    def _on_step(self) -> bool:
        return True


class ImitationTermCallback(BaseCallback):
    """A behaviour-cloning term during PPO, on the states PPO visits: the expert labels every state of a rollout
    and, just before PPO's update of it, the policy takes ``n_epochs`` passes of minibatch steps that maximise the
    log-likelihood of the expert's actions (DAgger's labels on the student's own states, without a stored data
    set). It keeps a cloned head start from being eroded by PPO's first updates; the term fades out.

    The steps run through RecurrentPPO's own minibatches of the rollout (``rollout_buffer.get``, the expert's
    actions standing in for the executed ones, restored before PPO's update), with a fresh Adam per update at
    ``coef`` times PPO's current learning rate, ``coef`` annealed linearly to 0 over ``anneal_updates`` updates.
    A fresh Adam takes steps of about its learning rate on every parameter, whatever its gradient's size: the
    term must fade: kept constant, it wrecks a clone within a few hundred updates (docs/GENERALIST.md, "A cloning
    term during PPO"). PPO's own Adam would share its moments with PPO's gradients instead, and its momentum
    leaves the cloning steps little effect (and the gradient clipping makes ``coef`` irrelevant).
    The log-std and the critic are left to PPO; parameters frozen by :class:`CriticWarmupCallback` stay frozen.
    Nothing is kept between updates but what the model and the env
    hold, so a resumed run continues bit for bit. Once the term is 0 the expert no longer runs.

    An entry callback::

        callback:
          - sb3_multisoc.run.imitation.ImitationTermCallback: {expert: orca-full, coef: 1.0, anneal_updates: 100}

    :param expert: a name of :func:`experts`
    :param coef: the cloning steps' learning rate as a multiple of PPO's (> 0)
    :param anneal_updates: PPO updates over which ``coef`` falls linearly to 0; None: constant
    :param n_epochs: passes over each rollout
    :param batch_size: agent-steps per minibatch; None: PPO's
    :param shield: None, or ``"orca"``: the expert's actions pass through the ORCA shield
    :param shield_responsibility: the shield's share of the avoidance
    """

    def __init__(self, expert: str = "orca-full", coef: float = 1.0, anneal_updates: int | None = 100,
                 n_epochs: int = 1, batch_size: int | None = None, shield: str | None = None,
                 shield_responsibility: float = 1.0, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.labeler = ExpertLabeler(expert, shield, shield_responsibility)
        self.coef = _check_float("coef", coef, 0.0, low_open=True)
        self.anneal_updates = None if anneal_updates is None else _check_int("anneal_updates", anneal_updates, 1)
        self.n_epochs = _check_int("n_epochs", n_epochs, 1)
        self.batch_size = None if batch_size is None else _check_int("batch_size", batch_size, 1)
        self._labels: np.ndarray | None = None
        self._t = 0
        self._active = False
        self._weight = 0.0
        self._env: MultiRobotVecEnv | None = None
        self._normalizer: VecNormalize | None = None
        #: per update the term was on: ``num_timesteps``, the term's weight and the mean NLL of the expert's actions
        self.history: list[dict[str, float]] = []

    def _raw_obs(self, after_step: bool = False) -> dict[str, np.ndarray]:
        # after a step, what the simulators returned (VecNormalize keeps it); at a rollout's start the simulators'
        # own observation of their state (also right after a resume, when VecNormalize has not stepped yet)
        if after_step:
            return self._normalizer.get_original_obs() if self._normalizer is not None else self.locals["new_obs"]
        return self._env.observe()

    def weight(self) -> float:
        """The term's weight for the rollout that starts now (``coef`` annealed by the updates done so far)."""
        if self.anneal_updates is None:
            return self.coef
        return self.coef * max(0.0, 1.0 - updates_done(self.model) / self.anneal_updates)

    def _on_training_start(self) -> None:
        buffer = getattr(self.model, "rollout_buffer", None)
        if buffer is None or not hasattr(buffer, "hidden_states_pi"):
            raise ValueError(f"ImitationTermCallback needs a recurrent model (RecurrentPPO), not "
                             f"{type(self.model).__name__}")
        base = self.training_env.unwrapped
        if not isinstance(base, MultiRobotVecEnv):
            raise ValueError(f"ImitationTermCallback needs the env of make_vec_env (a MultiRobotVecEnv), "
                             f"not {type(base).__name__}")
        base.scene_rows()  # the expert needs each row's scene: the batched backend
        self._env = base
        self._normalizer = unwrap_vec_normalize(self.training_env)

    def _on_rollout_start(self) -> None:
        self._weight = self.weight()
        self._active = self._weight > 0.0
        self._t = 0
        if not self._active:
            return
        buffer = self.model.rollout_buffer
        self._labels = np.zeros((buffer.buffer_size, buffer.n_envs, *self.training_env.action_space.shape),
                                dtype=np.float32)
        starts = np.asarray(self.model._last_episode_starts, dtype=bool)
        self._labels[0] = self.labeler.label(self._env, self._raw_obs(), starts)

    def _on_step(self) -> bool:
        if self._active:
            self._t += 1
            if self._t < len(self._labels):  # the observation after this step is the next row's
                dones = np.asarray(self.locals["dones"], dtype=bool)
                self._labels[self._t] = self.labeler.label(self._env, self._raw_obs(after_step=True), dones)
        return True

    def _on_rollout_end(self) -> None:
        if not self._active:
            return
        weight = self._weight
        policy, buffer = self.model.policy, self.model.rollout_buffer
        executed = buffer.actions
        buffer.actions = self._labels.reshape(executed.shape)
        parameters = [p for name, p in policy.named_parameters() if p.requires_grad and name != "log_std"]
        learning_rate = weight * float(policy.optimizer.param_groups[0]["lr"])
        optimizer = th.optim.Adam(parameters, lr=learning_rate)
        batch_size = self.batch_size or int(self.model.batch_size)
        # PPO's own shuffles stay as they would be without the term
        numpy_state = np.random.get_state()  # noqa: NPY002 (the legacy generator get() draws from)
        total, count = 0.0, 0
        policy.set_training_mode(True)
        frozen = False
        try:
            for _ in range(self.n_epochs):
                if frozen:
                    break
                for batch in buffer.get(batch_size):
                    mask = batch.mask > 1e-8
                    _, log_prob, _ = policy.evaluate_actions(batch.observations, batch.actions, batch.lstm_states,
                                                             batch.episode_starts)
                    nll = -log_prob[mask].mean()
                    frozen = not nll.requires_grad  # the actor is frozen (a critic warm-up): nothing to pull
                    if frozen:
                        break
                    optimizer.zero_grad()
                    nll.backward()
                    th.nn.utils.clip_grad_norm_(parameters, self.model.max_grad_norm)
                    optimizer.step()
                    total += float(nll.detach()) * int(mask.sum())
                    count += int(mask.sum())
        finally:
            np.random.set_state(numpy_state)  # noqa: NPY002
            # get() flattened the buffer: the executed actions go back in its flat layout for PPO's update
            buffer.actions = buffer.swap_and_flatten(executed) if buffer.generator_ready else executed
            policy.set_training_mode(False)
        nll_mean = total / count if count else math.nan  # nan: the actor was frozen
        self.history.append({"timesteps": float(self.num_timesteps), "weight": weight, "nll": nll_mean})
        self.logger.record("imitation/weight", weight)
        self.logger.record("imitation/nll", nll_mean)


# ------------------------------------------------------------------------------------------------ the command
@dataclass
class PretrainSettings:
    """The numbers of a pretraining run, checked (``ValueError`` naming the option)."""

    expert: str = "orca-full"
    demo_steps: int = 20_000
    epochs: int = 10
    dagger_rounds: int = 0
    dagger_steps: int = 10_000
    dagger_epochs: int | None = None
    beta: float = 0.5
    beta_decay: float = 0.5
    mixing: str = "step"
    learning_rate: float = 1e-3
    batch_size: int | None = None
    vf_coef: float | None = None
    log_std_min: float | None = None
    shield: str | None = None
    shield_responsibility: float = 1.0
    demo_noise: float = 0.0

    def __post_init__(self) -> None:
        check_expert(self.expert)
        _check_int("demo_steps", self.demo_steps, 1)
        _check_int("epochs", self.epochs, 0)
        _check_int("dagger_rounds", self.dagger_rounds, 0)
        _check_int("dagger_steps", self.dagger_steps, 1)
        if self.dagger_epochs is not None:
            _check_int("dagger_epochs", self.dagger_epochs, 0)
        _check_float("beta", self.beta, 0.0, 1.0)
        _check_float("beta_decay", self.beta_decay, 0.0, 1.0)
        if self.mixing not in MIXING:
            raise ValueError(f"mixing={self.mixing!r} is not allowed; choose one of {list(MIXING)}")
        _check_float("learning_rate", self.learning_rate, 0.0, low_open=True)
        if self.batch_size is not None:
            _check_int("batch_size", self.batch_size, 1)
        if self.vf_coef is not None:
            _check_float("vf_coef", self.vf_coef, 0.0)
        if self.log_std_min is not None:
            _check_float("log_std_min", self.log_std_min, -20.0, 5.0)
        self.shield, self.shield_responsibility = check_shield(self.shield, self.shield_responsibility)
        _check_float("demo_noise", self.demo_noise, 0.0, 2.0)

    def round_beta(self, k: int) -> float:
        """The expert's share in round ``k`` (0: behaviour cloning)."""
        return 1.0 if k == 0 else self.beta * self.beta_decay ** (k - 1)


def pretrain(
    algo: str = "recurrent_ppo",
    env: str = "R5H20",
    *,
    config_file: str | None = None,
    hyperparams: Mapping[str, Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    settings: PretrainSettings | None = None,
    seed: int = 0,
    eval_episodes: int = 20,
    eval_seed: int = EVAL_SEED,
    log_folder: str = "logs",
    time_limit: float | str | None = None,
    progress: bool = False,
    device: str = "cpu",
    verbose: int = 1,
    argv: list[str] | None = None,
    stop_after_epochs: int | None = None,
) -> Path:
    """Behaviour cloning (and DAgger) of the entry's policy from a built-in controller; returns the run directory.

    The run directory (``<log_folder>/<algo>/<env>_pretrain_<id>``) holds ``config.yml`` (the entry, as ``train``
    writes it), ``args.yml``, ``command.txt``, ``versions.yml``, ``pretrain.yml`` (the record: expert, seed,
    demonstration agent-steps per round, the losses of every epoch, wall-clock), ``evaluations.csv`` (the paper's
    metrics after every round, on validation seeds; ``timesteps`` counts labelled agent-steps), a checkpoint per
    round in ``checkpoints/``, ``best_model.zip`` and the final ``<env_id>.zip`` with ``vecnormalize.pkl``:
    ``sb3-multisoc train <entry> -i <that .zip>`` continues it with PPO.

    A run that stops early (``time_limit``, SIGTERM or Ctrl-C, ``stop_after_epochs``) saves the model so far as
    ``<env_id>.zip`` and its resumable state in ``<run>/resume/``; :func:`continue_pretrain` (``pretrain -i RUN``)
    continues it where it stopped, to the same model as a run that was not interrupted.

    :param algo: zoo algorithm name (``recurrent_ppo``: the student must be recurrent)
    :param env: env id or entry name
    :param config_file: YAML file (default ``zoo_configs/<algo>.yml``)
    :param hyperparams: overrides of the entry (``-params``)
    :param env_kwargs: overrides of the env config (``--env-kwargs``)
    :param settings: the pretraining's own numbers (:class:`PretrainSettings`)
    :param seed: seed of the model, the env and the shuffles
    :param eval_episodes: episodes of each evaluation (0: none)
    :param eval_seed: seed of the evaluations' first episode
    :param log_folder: root of the run directories
    :param time_limit: wall-clock limit (seconds or ``"2h30m"``) counted from the call: no new round or epoch
        starts after it; the model so far and the resumable state are saved
    :param progress: progress bars (collection and epochs)
    :param device: ``cpu``, ``cuda``, ``auto``
    :param verbose: verbosity
    :param argv: the command line, for the record
    :param stop_after_epochs: stop the same way before the first round or epoch at which this many epochs have been
        fitted in all (a stop point that does not depend on the clock, as ``train``'s ``stop_at``)
    """
    started = time.monotonic()
    settings = settings or PretrainSettings()
    _check_int("seed", seed, 0)
    _check_int("eval_episodes", eval_episodes, 0)
    _check_int("eval_seed", eval_seed, 0)
    if stop_after_epochs is not None:
        _check_int("stop_after_epochs", stop_after_epochs, 0)
    deadline = None if time_limit is None else started + parse_duration(time_limit)
    device = resolve_device(device)
    check_output_dir(log_folder, "-f/--log-folder")
    env_id, params = read_entry(algo, env, config_file, hyperparams, env_kwargs)
    run_dir = next_run_dir(Path(log_folder), algo, f"{env.replace('/', '_')}_pretrain")
    args = {"algo": algo, "env": env, "env_id": env_id, "config_file": config_file, "seed": seed,
            "eval_episodes": eval_episodes, "eval_seed": eval_seed, "time_limit": time_limit,
            **{k: getattr(settings, k) for k in settings.__dataclass_fields__}}
    write_run_files(run_dir, params, argv, args)
    try:
        venv, model = make_student(algo, env_id, params, seed=seed, device=device)
    except (ValueError, TypeError):
        shutil.rmtree(run_dir, ignore_errors=True)
        raise
    try:
        check_resumable(venv)  # the labeler needs the batched simulators too: this only says it early
        record: dict[str, Any] = {
            "command": shlex.join(["sb3-multisoc", *(argv or [])]), "entry": env, "env_id": env_id, "seed": seed,
            "expert": settings.expert, "shield": settings.shield, "rounds": [],
        }
        log_std_min = settings.log_std_min
        if log_std_min is None and hasattr(model.policy, "log_std"):
            log_std_min = float(model.policy.log_std.detach().min())  # the entry's log_std_init
        record["log_std_min"] = log_std_min
        state = _Progress(Demonstrations(), record, np.random.default_rng([seed, 41]),
                          th.optim.Adam(model.policy.parameters(), lr=settings.learning_rate))
        _run(model, venv, settings, params, run_dir, env_id, state, eval_episodes=eval_episodes,
             eval_seed=eval_seed, stopper=_Stopper(deadline, stop_after_epochs), progress=progress, verbose=verbose,
             started=started)
    finally:
        venv.close()
    return run_dir


def continue_pretrain(
    run: str | Path,
    *,
    time_limit: float | str | None = None,
    progress: bool = False,
    device: str = "cpu",
    verbose: int = 1,
    argv: list[str] | None = None,
    stop_after_epochs: int | None = None,
) -> Path:
    """Continue a pretraining run that stopped early (``sb3-multisoc pretrain -i RUN``): the rest of the round it
    stopped in (its remaining epochs, or its collection), then the remaining rounds, with the settings of the run's
    ``args.yml`` and ``config.yml``. ``pretrain.yml``, ``evaluations.csv`` and ``command.txt`` are continued; the
    final model is the one a run that was not interrupted ends with (``tests/test_imitation.py``).

    The resumable state (``<run>/resume/``) is read as data, never as code: ``model.zip`` through the safe loader
    (:func:`~sb3_multisoc.run.safe_load.load_sb3_zip`); ``state.json``/``state.npz`` (the simulators, VecNormalize,
    the global random generators) as ``train -i`` reads them (:func:`~sb3_multisoc.run.resume.load_resume_state`);
    ``pretrain.json``/``pretrain.npz`` (round and epoch reached, the record so far, Adam's state, the shuffles'
    generator) through :func:`~sb3_multisoc.run.snapshot.read_snapshot`; ``demonstrations.npz`` (the data set) as
    numeric arrays of the shapes this run collects, each checked in its header before it is read.

    :param run: the run directory (or its ``resume`` folder)
    :param time_limit: this process's wall-clock limit, as :func:`pretrain`'s (the run's recorded one is not
        applied again)
    :param progress: progress bars
    :param device: ``cpu``, ``cuda``, ``auto``
    :param verbose: verbosity
    :param argv: the command line, for ``command.txt`` and the record
    :param stop_after_epochs: as :func:`pretrain`'s (epochs of the whole run, those before the stop included)
    :return: the run directory
    :raises ValueError: one line, for a directory that is not a pretraining run, a missing or invalid resumable
        state, or a state that is not this run's
    """
    started = time.monotonic()
    if stop_after_epochs is not None:
        _check_int("stop_after_epochs", stop_after_epochs, 0)
    deadline = None if time_limit is None else started + parse_duration(time_limit)
    device = resolve_device(device)
    run_dir, resume, saved, settings, env_id, params = read_pretrain_run(run)
    venv = _student_env(env_id, params, seed=int(saved["seed"]))
    try:
        check_resumable(venv)
        # as data (the safe loader); the global generators that loading draws on are then set from the state
        model = build_model(saved["algo"], None, venv, str(resume / "model.zip"), seed=None, verbose=0,
                            tensorboard_log=None, device=device)
        load_resume_state(model, resume)
        state = _read_progress(resume, model, venv, settings)
        # loading the model seeded the env's next reset; the run being continued seeded only its first one
        venv.unwrapped.seed(int(saved["seed"]) if state.round == 0 and state.entry is None else None)
        _keep_evaluations(run_dir / "evaluations.csv", state.evaluations)
        command = shlex.join(["sb3-multisoc", *(argv or [])])
        with open(run_dir / "command.txt", "a") as handle:
            handle.write(command + "\n")
        state.record.setdefault("continued", []).append(command)
        if verbose:
            where = (f"round {state.round}, after {len(state.history)} epochs" if state.entry is not None
                     else f"round {state.round}, before its collection")
            print(f"continuing {run_dir} at {where}")
        _run(model, venv, settings, params, run_dir, env_id, state, eval_episodes=int(saved["eval_episodes"]),
             eval_seed=int(saved["eval_seed"]), stopper=_Stopper(deadline, stop_after_epochs), progress=progress,
             verbose=verbose, started=started - state.wall_clock_s)
    finally:
        venv.close()
    return run_dir


def _check_student(algo: str, params: Mapping[str, Any], what: str) -> None:
    policy = params.get("policy", "MultiSocPolicy")
    resolved = policy_class(algo, policy)
    if not (isinstance(resolved, type) and issubclass(resolved, RecurrentGraphPolicy)):
        raise ValueError(f"policy={policy!r} of {what} is not a recurrent graph policy; pretrain clones "
                         "MultiSocPolicy or AttnGraphPolicy (a recurrent entry of recurrent_ppo.yml)")


def read_entry(algo: str, env: str, config_file: str | None = None, hyperparams: Mapping[str, Any] | None = None,
               env_kwargs: Mapping[str, Any] | None = None) -> tuple[str, dict[str, Any]]:
    """The entry's env id and hyperparameters (overrides applied, as ``train`` reads them), checked: a recurrent
    graph policy, a valid env config that fits in memory.

    :raises ValueError: for an entry that is not recurrent, naming its policy
    """
    if algo != "recurrent_ppo":
        raise ValueError(f"algo={algo!r} is not allowed: pretrain clones a recurrent policy; use recurrent_ppo")
    env_id, params = run_params(algo, env, config_file, hyperparams, env_kwargs, None)
    _check_student(algo, params, f"entry {env!r}")
    make_config(env_id, **params["env_kwargs"])
    check_run_size(algo, env_id, params, where="the run")
    return env_id, params


#: what a pretraining run's ``args.yml`` holds besides the :class:`PretrainSettings`
_RUN_ARGS = ("algo", "env", "env_id", "seed", "eval_episodes", "eval_seed")


def read_pretrain_run(path: str | Path) -> tuple[Path, Path, dict[str, Any], PretrainSettings, str, dict[str, Any]]:
    """What ``pretrain -i path`` continues, checked before anything is built: ``(run_dir, resume folder, args.yml,
    settings, env id, hyperparameters of config.yml)``.

    :raises ValueError: one line, for a path that is not a pretraining run directory, or has no complete resumable
        state
    """
    shown = str(path)
    run_dir = Path(path)
    if run_dir.name == RESUME_DIR and (run_dir.parent / "args.yml").is_file():
        run_dir = run_dir.parent
    if run_dir.is_file():
        raise ValueError(f"-i {shown!r}: a file; pretrain -i continues a pretraining run directory (PPO starts from "
                         "a model with train -i MODEL.zip)")
    if not run_dir.is_dir():
        raise ValueError(f"-i {shown!r}: no such directory (pretrain -i continues a pretraining run directory, "
                         "logs/<algo>/<entry>_pretrain_<id>)")
    args_path = run_dir / "args.yml"
    if not args_path.is_file():
        raise ValueError(f"-i {shown!r}: not a pretraining run directory (it has no args.yml)")
    saved = read_data_file(args_path, "the run's args.yml")
    if not isinstance(saved, Mapping):
        raise ValueError(f"{args_path}: the run's arguments must be a mapping, not {type(saved).__name__}")
    fields = list(PretrainSettings.__dataclass_fields__)
    missing = [key for key in (*_RUN_ARGS, *fields) if key not in saved]
    if missing:
        raise ValueError(f"-i {shown!r}: not a pretraining run directory (its args.yml has no {missing[0]!r}; "
                         "sb3-multisoc train -i continues a train run)")
    saved = dict(saved)
    try:
        settings = PretrainSettings(**{key: saved[key] for key in fields})
        for key in ("seed", "eval_episodes", "eval_seed"):
            _check_int(key, saved[key], 0)
        if saved["algo"] != "recurrent_ppo":
            raise ValueError(f"algo={saved['algo']!r} is not recurrent_ppo")
        if not isinstance(saved["env_id"], str):
            raise ValueError(f"env_id={saved['env_id']!r} is not an env id")
    except ValueError as error:
        raise ValueError(f"{args_path}: {error}") from None
    resume = run_dir / RESUME_DIR
    absent = [name for name in _RESUME_FILES if not (resume / name).is_file()]
    if not resume.is_dir():
        raise ValueError(f"-i {shown!r}: no resumable state in it ({resume} is written when pretrain stops at "
                         "--time-limit, SIGTERM or Ctrl-C; a finished run has none)")
    if absent:
        raise ValueError(f"-i {shown!r}: the resumable state in {resume} is incomplete (no {absent[0]})")
    config_path = run_dir / "config.yml"
    params = read_data_file(config_path, "the run's config.yml")
    if not isinstance(params, Mapping):
        raise ValueError(f"{config_path}: the run's hyperparameters must be a mapping, not {type(params).__name__}")
    params = dict(params)
    params["env_kwargs"] = dict(params.get("env_kwargs") or {})
    try:
        validate_keys(saved["algo"], params, where=str(config_path))
        _check_student(saved["algo"], params, str(config_path))
        make_config(saved["env_id"], **params["env_kwargs"])
    except (ValueError, TypeError, KeyError) as error:
        text = " ".join(str(error).split())
        raise ValueError(text if text.startswith(str(config_path)) else f"{config_path}: {text}") from None
    check_run_size(saved["algo"], saved["env_id"], params, where=str(config_path))
    return run_dir, resume, saved, settings, saved["env_id"], params


def _student_env(env_id: str, params: Mapping[str, Any], *, seed: int) -> VecEnv:
    venv = make_vec_env(env_id, n_copies=int(params.get("n_envs", 1)), seed=seed,
                        **check_vec_env_kwargs(params.get("vec_env_kwargs")),
                        **merge_env_kwargs(params["env_kwargs"], params.get("train_env_kwargs")))
    return with_normalization(venv, params.get("normalize", False), None)


def make_student(algo: str, env_id: str, params: Mapping[str, Any], *, seed: int, device: str = "cpu"
                 ) -> tuple[VecEnv, Any]:
    """The entry's training env (VecNormalize as the entry asks) and a new model on it, as ``train`` builds them.

    :return: ``(venv, model)``
    """
    venv = _student_env(env_id, params, seed=seed)
    model = build_model(algo, dict(params), venv, None, seed=seed, verbose=0, tensorboard_log=None,
                        device=resolve_device(device))
    return venv, model


@contextlib.contextmanager
def _bar(enabled: bool, total: int, desc: str) -> Iterator[Callable[[int], None] | None]:
    if not enabled:
        yield None
        return
    from tqdm.auto import tqdm

    with tqdm(total=total, desc=desc, unit="step", file=sys.stderr) as bar:
        yield bar.update



# ------------------------------------------------------------------------------------------ stopping and resuming
#: the files of a pretraining run's resumable state, besides those of ``train``'s (``model.zip``, ``state.json``
#: and ``state.npz``: the simulators, VecNormalize and the global random generators, :mod:`~sb3_multisoc.run.resume`)
PRETRAIN_STATE = "pretrain"
#: the data set of the resumable state (numeric arrays, ``c<i>.<field>`` and ``c<i>.obs.<key>`` of chunk ``i``)
DEMONSTRATIONS_FILE = "demonstrations.npz"
#: the ``format`` and ``version`` of ``pretrain.json``
PRETRAIN_STATE_FORMAT = "sb3-multisoc pretraining state"
PRETRAIN_STATE_VERSION = 1

_RESUME_FILES = ("model.zip", "state.json", "state.npz", f"{PRETRAIN_STATE}.json", f"{PRETRAIN_STATE}.npz",
                 DEMONSTRATIONS_FILE)

#: the arrays of a :class:`Chunk` besides its observations, with their dtypes
_CHUNK_ARRAYS = (("actions", np.float32), ("rewards", np.float32), ("episode_starts", np.bool_),
                 ("dones", np.bool_), ("truncated", np.bool_), ("expert_driven", np.bool_))

#: what a round's record holds once its demonstrations are collected (its epochs, evaluation and the rest come after)
_ENTRY_KEYS = ("round", "beta", "agent_steps", "student_share", "data_set_agent_steps", "collect_s", "fit_s")

#: the parts of ``pretrain.json``'s tree
_PROGRESS_KEYS = ("round", "entry", "history", "rng", "optimizer", "record", "best", "evaluations", "wall_clock_s",
                  "chunks")


@dataclass
class _Progress:
    """Where a pretraining run is, and what it carries from one round or epoch to the next: what its resumable
    state holds besides the model, VecNormalize, the simulators and the global generators."""

    data: Demonstrations
    record: dict[str, Any]
    #: the DAgger coins', the DART noise's and the minibatch shuffles' generator
    rng: np.random.Generator
    #: Adam of the cloning, kept across rounds
    optimizer: th.optim.Optimizer
    #: the round in progress, or the next one
    round: int = 0
    #: round ``round``'s record so far (:data:`_ENTRY_KEYS`) once its demonstrations are in ``data``, else None
    entry: dict[str, Any] | None = None
    #: the epochs of round ``round`` fitted so far
    history: list[dict[str, float]] = field(default_factory=list)
    #: the best validation success so far (``best_model.zip``)
    best: float = -math.inf
    #: rows of ``evaluations.csv``
    evaluations: int = 0
    #: wall-clock seconds of the processes before this one
    wall_clock_s: float = 0.0

    @property
    def epochs_done(self) -> int:
        """Epochs fitted in the whole run."""
        return sum(len(r["epochs"]) for r in self.record["rounds"]) + len(self.history)


class _Stopper:
    """When a pretraining run stops, checked before each round's collection and before each epoch: past the
    deadline, once ``stop_after_epochs`` epochs are fitted in all, or at the first SIGTERM or Ctrl-C
    (:meth:`request`, which ``train``'s signal handler calls)."""

    def __init__(self, deadline: float | None, stop_after_epochs: int | None) -> None:
        self.deadline = deadline
        self.stop_after_epochs = stop_after_epochs
        #: why a stop was requested (the signal's name), or None
        self.requested: str | None = None

    def request(self, reason: str = "requested") -> None:
        """Stop before the next epoch or round, saving the resumable state (safe to call from a signal handler)."""
        self.requested = reason
        write_from_handler(f"{reason}: pretrain stops before its next epoch or round, with its resumable state "
                           "(send it again to stop at once)")

    def reason(self, epochs_done: int) -> str | None:
        """Why the run stops now (None: it goes on)."""
        if self.requested is not None:
            return self.requested
        if self.stop_after_epochs is not None and epochs_done >= self.stop_after_epochs:
            return f"stop_after_epochs={self.stop_after_epochs}"
        if self.deadline is not None and time.monotonic() > self.deadline:
            return "time limit"
        return None


def _run(model: Any, venv: VecEnv, settings: PretrainSettings, params: Mapping[str, Any], run_dir: Path,
         env_id: str, state: _Progress, *, eval_episodes: int, eval_seed: int, stopper: _Stopper, progress: bool,
         verbose: int, started: float) -> None:
    """The rounds from where ``state`` is: SIGTERM and Ctrl-C stop the run before its next epoch or round (a second
    one at once), as ``train``'s stop at its next rollout."""
    try:
        with graceful_signals(stopper):
            _pretrain_rounds(model, venv, settings, params, run_dir, env_id, state, eval_episodes=eval_episodes,
                             eval_seed=eval_seed, stopper=stopper, progress=progress, verbose=verbose,
                             started=started)
    except KeyboardInterrupt:
        if verbose:
            kept = (f"; the last resumable state is in {run_dir / RESUME_DIR}" if (run_dir / RESUME_DIR).is_dir()
                    else "")
            print(f"interrupted in round {state.round}{kept}")
        raise


def _pretrain_rounds(model: Any, venv: VecEnv, settings: PretrainSettings, params: Mapping[str, Any], run_dir: Path,
                     env_id: str, state: _Progress, *, eval_episodes: int, eval_seed: int, stopper: _Stopper,
                     progress: bool, verbose: int, started: float) -> None:
    labeler = ExpertLabeler(settings.expert, settings.shield, settings.shield_responsibility)
    normalizer = venv if isinstance(venv, VecNormalize) else None
    batch_size = settings.batch_size or int(params.get("batch_size", 64))
    vf_coef = settings.vf_coef if settings.vf_coef is not None else float(params.get("vf_coef", 0.5))
    max_grad_norm = float(params.get("max_grad_norm", 0.5))
    gamma = float(params.get("gamma", 0.99))
    data, record = state.data, state.record
    log_std_min = record["log_std_min"]
    eval_kwargs = {k: v for k, v in params["env_kwargs"].items() if k != "mode"}
    final_path = run_dir / f"{env_id}.zip"

    def stop(reason: str) -> None:
        wall_clock = time.monotonic() - started
        save_resume_state(model, run_dir, extra=lambda folder: _write_progress(folder, state, wall_clock))
        atomic_save(model, final_path)
        save_normalization(venv, run_dir / "vecnormalize.pkl")
        _write_record(run_dir, state, started, reason)
        if verbose:
            where = (f"after {len(state.history)} epochs of round {state.round}" if state.entry is not None
                     else f"before round {state.round}")
            print(f"stopped ({reason}) {where}; saved {final_path} and the resumable state "
                  f"{run_dir / RESUME_DIR}; continue with: sb3-multisoc pretrain -i {run_dir}")

    while state.round <= settings.dagger_rounds:
        k = state.round
        beta = settings.round_beta(k)
        if state.entry is None:
            reason = stopper.reason(state.epochs_done)
            if reason is not None:
                stop(reason)
                return
            steps = settings.demo_steps if k == 0 else settings.dagger_steps
            t0 = time.monotonic()
            with _bar(progress, steps, f"round {k}: collect (beta {beta:.2f})") as bar:
                chunks = collect(model, venv, labeler, steps, beta=beta, mixing=settings.mixing, rng=state.rng,
                                 round_index=k, noise=settings.demo_noise, progress=bar)
            data.chunks.extend(chunks)
            state.entry = {
                "round": k, "beta": beta, "agent_steps": sum(c.n_steps * c.n_envs for c in chunks),
                "student_share": float(np.mean(np.concatenate([~c.expert_driven.ravel() for c in chunks]))),
                "data_set_agent_steps": data.agent_steps, "collect_s": round(time.monotonic() - t0, 2), "fit_s": 0.0,
            }
            state.history = []
        epochs = settings.epochs if k == 0 or settings.dagger_epochs is None else settings.dagger_epochs
        t1 = time.monotonic()
        remaining = epochs - len(state.history)
        why: list[str] = []
        if remaining > 0:
            before = state.epochs_done

            def should_stop(done: int, before: int = before, why: list[str] = why) -> bool:
                reason = stopper.reason(before + done)
                if reason is not None:
                    why.append(reason)
                return reason is not None

            with _bar(progress, remaining * data.agent_steps, f"round {k}: fit") as bar:
                state.history.extend(fit(
                    model, data, epochs=remaining, batch_size=batch_size, learning_rate=settings.learning_rate,
                    vf_coef=vf_coef, max_grad_norm=max_grad_norm, log_std_min=log_std_min, gamma=gamma,
                    normalizer=normalizer, rng=state.rng, optimizer=state.optimizer, progress=bar,
                    should_stop=should_stop))
        if len(state.history) < epochs:
            state.entry["fit_s"] = round(state.entry["fit_s"] + time.monotonic() - t1, 2)
            stop(why[0] if why else "stopped")
            return
        mae = action_error(model, Demonstrations([c for c in data.chunks if c.round == k]), normalizer)
        t2 = time.monotonic()
        checkpoint = run_dir / "checkpoints" / f"model_{data.agent_steps}_steps.zip"
        checkpoint.parent.mkdir(exist_ok=True)
        atomic_save(model, checkpoint)
        save_normalization(venv, checkpoint.parent / f"{checkpoint.stem}_vecnormalize.pkl")
        partial = state.entry
        entry: dict[str, Any] = {
            **{key: partial[key] for key in ("round", "beta", "agent_steps", "student_share", "data_set_agent_steps")},
            "epochs": state.history, "action_mae": mae, "collect_s": partial["collect_s"],
            "fit_s": round(partial["fit_s"] + t2 - t1, 2),
        }
        if eval_episodes > 0:
            result = evaluate(make_controller_factory(str(checkpoint)), env_id, n_episodes=eval_episodes,
                              seed=eval_seed, **eval_kwargs)
            row = {"timesteps": data.agent_steps, **{m: result.metrics[m] for m in METRIC_NAMES}}
            path = run_dir / "evaluations.csv"
            new = not path.exists()
            with open(path, "a", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=list(row))
                if new:
                    writer.writeheader()
                writer.writerow(row)
            state.evaluations += 1
            entry["evaluation"] = {m: row[m] for m in ("success_rate", "collision_rate", "timeout_rate")}
            if row["success_rate"] > state.best:
                state.best = float(row["success_rate"])
                atomic_save(model, run_dir / "best_model.zip")
                save_normalization(venv, run_dir / "best_vecnormalize.pkl")
        entry["eval_s"] = round(time.monotonic() - t2, 2)
        record["rounds"].append(entry)
        state.round, state.entry, state.history = k + 1, None, []
        if verbose:
            last = entry["epochs"][-1] if entry["epochs"] else {}
            evaluation = entry.get("evaluation", {})
            print(f"round {k} (beta {beta:.2f}): {data.agent_steps} labelled agent-steps, "
                  f"nll {last.get('nll', math.nan):.3f}, value loss {last.get('value_loss', math.nan):.3f}, "
                  f"mean-action error on this round's states {mae:.3f}"
                  + (f", validation success {evaluation['success_rate']:.3f}" if evaluation else ""))
        _write_record(run_dir, state, started, None)
    atomic_save(model, final_path)
    save_normalization(venv, run_dir / "vecnormalize.pkl")
    _write_record(run_dir, state, started, None)
    if (run_dir / RESUME_DIR).exists():  # finished: the resumable state is spent
        shutil.rmtree(run_dir / RESUME_DIR)
    if verbose:
        print(f"saved {final_path} (continue with PPO: sb3-multisoc train --env {record['entry']} -i {final_path})")


def _write_record(run_dir: Path, state: _Progress, started: float, stopped: str | None) -> None:
    out = {**state.record, "demonstration_agent_steps": state.data.agent_steps,
           "wall_clock_s": round(time.monotonic() - started, 2), "stopped": stopped}
    if stopped is not None:
        out["resume"] = {"round": state.round, "epochs_done": len(state.history) if state.entry is not None else None,
                         "continue_with": f"sb3-multisoc pretrain -i {run_dir}"}
    atomic_write_text(run_dir / "pretrain.yml", yaml.safe_dump(plain(out), sort_keys=False))


def _write_progress(folder: Path, state: _Progress, wall_clock_s: float) -> None:
    """``pretrain.json``/``pretrain.npz`` and ``demonstrations.npz`` of the resumable state, into ``folder`` (the one
    :func:`~sb3_multisoc.run.resume.save_resume_state` builds)."""
    tree = {"round": state.round, "entry": state.entry, "history": state.history, "rng": state.rng,
            "optimizer": state.optimizer.state_dict(), "record": state.record, "best": state.best,
            "evaluations": state.evaluations, "wall_clock_s": float(wall_clock_s),
            "chunks": [chunk.round for chunk in state.data.chunks]}
    write_snapshot(tree, folder, PRETRAIN_STATE, {"format": PRETRAIN_STATE_FORMAT, "version": PRETRAIN_STATE_VERSION})
    arrays: dict[str, np.ndarray] = {}
    for i, chunk in enumerate(state.data.chunks):
        for key, value in chunk.observations.items():
            arrays[f"c{i}.obs.{key}"] = value
        for name, _ in _CHUNK_ARRAYS:
            arrays[f"c{i}.{name}"] = getattr(chunk, name)
    with open(folder / DEMONSTRATIONS_FILE, "wb") as handle:
        np.savez(handle, **arrays)  # stored, not compressed; no pickles (every array is numeric)


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _check_plain(value: Any, where: str) -> None:
    """Refuse anything in a record but YAML's data (mappings with string keys, lists, strings, numbers, bools)."""
    stack = [(value, where)]
    while stack:
        item, place = stack.pop()
        if isinstance(item, dict):
            for key, child in item.items():
                if not isinstance(key, str):
                    raise ValueError(f"{place} has the key {key!r}, not a string")
                stack.append((child, f"{place}[{key!r}]"))
        elif isinstance(item, list):
            stack.extend((child, f"{place}[{i}]") for i, child in enumerate(item))
        elif not (item is None or isinstance(item, (str, bool, int, float, np.bool_, np.integer, np.floating))):
            raise ValueError(f"{place} is a {type(item).__name__}, not a value of a record")


def _chunks_of_round(settings: PretrainSettings, k: int, n_envs: int, horizon: int) -> int:
    """How many chunks :func:`collect` gathers in round ``k``."""
    steps = settings.demo_steps if k == 0 else settings.dagger_steps
    return max(1, math.ceil(steps / (n_envs * horizon)))


def _load_optimizer(optimizer: th.optim.Optimizer, saved: Any, parameters: list[th.Tensor]) -> None:
    """Adam's saved state into ``optimizer``, once it is checked to be Adam's state of these parameters."""
    fresh = optimizer.state_dict()
    if not (isinstance(saved, dict) and set(saved) == {"state", "param_groups"}):
        raise ValueError("'optimizer' is not an optimiser's state (state and param_groups)")
    groups = saved["param_groups"]
    if not (isinstance(groups, list) and len(groups) == len(fresh["param_groups"])):
        raise ValueError("'optimizer' does not have Adam's parameter group of this policy")
    for group, expected in zip(groups, fresh["param_groups"], strict=True):
        if not (isinstance(group, dict) and set(group) == set(expected) and group["params"] == expected["params"]):
            raise ValueError("'optimizer' does not have Adam's parameter group of this policy")
        for key, value in group.items():
            items = value if isinstance(value, tuple) and key != "params" else [value]
            if key != "params" and not all(v is None or isinstance(v, bool) or (_is_real(v) and math.isfinite(v))
                                           for v in items):
                raise ValueError(f"'optimizer' has {key}={value!r}, not a setting of Adam")
    moments = saved["state"]
    if not (isinstance(moments, dict) and all(_is_int(i) and 0 <= i < len(parameters) for i in moments)):
        raise ValueError("'optimizer' has a state that is not by parameter index")
    for i, values in moments.items():
        if not (isinstance(values, dict) and set(values) == {"step", "exp_avg", "exp_avg_sq"}):
            raise ValueError(f"'optimizer' has a state of parameter {i} other than Adam's (step, exp_avg, exp_avg_sq)")
        for key, shape in (("step", ()), ("exp_avg", tuple(parameters[i].shape)),
                           ("exp_avg_sq", tuple(parameters[i].shape))):
            value = values[key]
            if not (isinstance(value, th.Tensor) and value.is_floating_point() and tuple(value.shape) == shape):
                raise ValueError(f"'optimizer' has {key} of parameter {i} that is not a float tensor of shape {shape}")
    optimizer.load_state_dict(saved)


def _read_progress(folder: Path, model: Any, venv: VecEnv, settings: PretrainSettings) -> _Progress:
    """The state of :func:`_write_progress` in ``folder``, read as untrusted input and checked against this run
    (its settings, its model's parameters and observation space); the data set is read last, each array checked in
    its header against the shape this run collects before it is read."""
    metadata, tree = read_snapshot(folder, PRETRAIN_STATE)
    path = folder / f"{PRETRAIN_STATE}.json"
    if metadata.get("format") != PRETRAIN_STATE_FORMAT or metadata.get("version") != PRETRAIN_STATE_VERSION:
        raise ValueError(f"{path} has format {metadata.get('format')!r} version {metadata.get('version')!r}; this "
                         f"version of sb3-multisoc reads {PRETRAIN_STATE_FORMAT!r} version {PRETRAIN_STATE_VERSION}")
    n_envs, horizon = venv.num_envs, int(model.n_steps)
    try:
        if not (isinstance(tree, dict) and set(tree) == set(_PROGRESS_KEYS)):
            raise ValueError(f"the state is not a dict of {list(_PROGRESS_KEYS)}")
        k = tree["round"]
        if not (_is_int(k) and 0 <= k <= settings.dagger_rounds + 1):
            raise ValueError(f"'round' is {k!r}, not a round of this run (0 to {settings.dagger_rounds})")
        record, entry, history = tree["record"], tree["entry"], tree["history"]
        _check_plain(record, "'record'")
        _check_plain(entry, "'entry'")
        _check_plain(history, "'history'")
        if not (isinstance(record, dict) and isinstance(record.get("rounds"), list) and len(record["rounds"]) == k
                and all(isinstance(r, dict) and isinstance(r.get("epochs"), list) for r in record["rounds"])):
            raise ValueError(f"'record' does not hold the {k} rounds before round {k}")
        if "log_std_min" not in record or not (record["log_std_min"] is None or _is_real(record["log_std_min"])):
            raise ValueError("'record' has no log_std_min (a number or null)")
        epochs = settings.epochs if k == 0 or settings.dagger_epochs is None else settings.dagger_epochs
        if entry is not None and not (isinstance(entry, dict) and set(entry) == set(_ENTRY_KEYS)
                                      and entry["round"] == k and all(_is_real(entry[key]) for key in _ENTRY_KEYS)):
            raise ValueError(f"'entry' is not the record of round {k} so far ({list(_ENTRY_KEYS)})")
        if not (isinstance(history, list) and all(isinstance(h, dict) for h in history)
                and len(history) <= (epochs if entry is not None else 0)):
            raise ValueError(f"'history' is not the epochs of round {k} so far (at most {epochs})")
        if k > settings.dagger_rounds and entry is not None:
            raise ValueError(f"'round' is {k}, past the run's last round {settings.dagger_rounds}")
        if not isinstance(tree["rng"], np.random.Generator):
            raise ValueError("'rng' is not a numpy Generator")
        if not (_is_real(tree["best"]) and not math.isnan(tree["best"])):
            raise ValueError(f"'best' is {tree['best']!r}, not a success rate")
        if not (_is_int(tree["evaluations"]) and 0 <= tree["evaluations"] <= k):
            raise ValueError(f"'evaluations' is {tree['evaluations']!r}, not a row count of the {k} rounds done")
        if not (_is_real(tree["wall_clock_s"]) and 0 <= tree["wall_clock_s"] < math.inf):
            raise ValueError(f"'wall_clock_s' is {tree['wall_clock_s']!r}, not a duration")
        expected_rounds = [r for r in range(k + (entry is not None))
                           for _ in range(_chunks_of_round(settings, r, n_envs, horizon))]
        if tree["chunks"] != expected_rounds:
            raise ValueError(f"'chunks' lists the rounds {_short(tree['chunks'])}, not the {len(expected_rounds)} "
                             f"chunks that this run collects before round {k}"
                             + (" and in it" if entry is not None else ""))
        optimizer = th.optim.Adam(model.policy.parameters(), lr=settings.learning_rate)
        _load_optimizer(optimizer, tree["optimizer"], list(model.policy.parameters()))
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
    space = model.observation_space
    shapes: dict[str, tuple[tuple[int, ...], Any]] = {}
    for i in range(len(expected_rounds)):
        for key, sub in space.spaces.items():
            shapes[f"c{i}.obs.{key}"] = ((horizon, n_envs, *sub.shape), np.float32)
        shapes[f"c{i}.actions"] = ((horizon, n_envs, *venv.action_space.shape), np.float32)
        for name, dtype in _CHUNK_ARRAYS[1:]:
            shapes[f"c{i}.{name}"] = ((horizon, n_envs), dtype)
    arrays = read_arrays(folder / DEMONSTRATIONS_FILE, shapes)
    chunks = [Chunk({key: arrays[f"c{i}.obs.{key}"] for key in space.spaces},
                    *(arrays[f"c{i}.{name}"] for name, _ in _CHUNK_ARRAYS), r)
              for i, r in enumerate(expected_rounds)]
    return _Progress(Demonstrations(chunks), record, tree["rng"], optimizer, round=k, entry=entry,
                     history=history, best=float(tree["best"]), evaluations=int(tree["evaluations"]),
                     wall_clock_s=float(tree["wall_clock_s"]))


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _keep_evaluations(path: Path, rows: int) -> None:
    """Keep the header and the first ``rows`` rows of ``evaluations.csv``: rows that a run continued from an older
    state wrote past it are written again as the run goes on."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    if len(lines) > rows + 1:
        atomic_write_text(path, "".join(lines[:rows + 1]))


# ------------------------------------------------------------------------------------------------------- the CLI
#: the command line's flag of each :class:`PretrainSettings` field
_FLAGS = {name: "--" + name.replace("_", "-") for name in PretrainSettings.__dataclass_fields__}

#: the options that ``pretrain -i`` takes for this process (the others are the run's, from its args.yml)
_PROCESS_OPTIONS = ("resume", "time_limit", "progress", "device", "verbose")


def _add_pretrain_arguments(pr: Any) -> list[argparse.Action]:
    actions = [
        pr.add_argument("-i", "--resume", default=None, metavar="RUN_DIR",
                        help="continue a pretraining run that stopped (--time-limit, SIGTERM, Ctrl-C) where it "
                             "stopped, with its settings"),
        pr.add_argument("--algo", default="recurrent_ppo"),
        pr.add_argument("--env", default="R5H20", help="env id or entry of the YAML file (a recurrent entry)"),
        pr.add_argument("-conf", "--conf-file", dest="conf", default=None,
                        help="YAML file (default zoo_configs/<algo>.yml)"),
        pr.add_argument("-params", "--hyperparams", dest="params", nargs="*", default=None, metavar="K:V"),
        pr.add_argument("--env-kwargs", nargs="*", default=None, metavar="K:V"),
        pr.add_argument("--waypoints", action="store_true",
                        help="robots (expert and student) plan around the walls and observe their next waypoint "
                             "(robot.waypoints)"),
        pr.add_argument("--expert", default="orca-full", help=f"built-in controller: {', '.join(experts())}"),
        pr.add_argument("--shield", default=None, help="orca: the expert's actions pass through the ORCA shield"),
        pr.add_argument("--shield-responsibility", type=float, default=1.0,
                        help="the shield's share of the avoidance"),
        pr.add_argument("--demo-steps", type=int, default=20_000, help="agent-steps of the expert's demonstrations"),
        pr.add_argument("--epochs", type=int, default=10, help="passes over the data set after each round"),
        pr.add_argument("--dagger-rounds", type=int, default=0, help="DAgger rounds after behaviour cloning"),
        pr.add_argument("--dagger-steps", type=int, default=10_000, help="agent-steps the student drives per round"),
        pr.add_argument("--dagger-epochs", type=int, default=None,
                        help="epochs after a DAgger round (default --epochs)"),
        pr.add_argument("--beta", type=float, default=0.5,
                        help="the expert's share in DAgger round 1 (round k: beta * beta_decay^(k-1))"),
        pr.add_argument("--beta-decay", type=float, default=0.5),
        pr.add_argument("--mixing", default="step",
                        help="step: a coin per robot and step; episode: per robot-episode"),
        pr.add_argument("--demo-noise", type=float, default=0.0,
                        help="std of Gaussian noise on the expert's executed actions, labels clean (DART); 0: none"),
        pr.add_argument("--learning-rate", type=float, default=1e-3, help="Adam's step size of the cloning"),
        pr.add_argument("--batch-size", type=int, default=None,
                        help="agent-steps per minibatch (default the entry's)"),
        pr.add_argument("--vf-coef", type=float, default=None, help="weight of the value loss (default the entry's)"),
        pr.add_argument("--log-std-min", type=float, default=None,
                        help="floor of the policy's log-std (default its initial one, the entry's log_std_init)"),
        pr.add_argument("--seed", type=int, default=0),
        pr.add_argument("--eval-episodes", type=int, default=20,
                        help="validation episodes after each round (0: none)"),
        pr.add_argument("--eval-seed", type=int, default=EVAL_SEED),
        pr.add_argument("--time-limit", default=None, metavar="DURATION",
                        help="e.g. 2h: no new round or epoch after it; the model so far and the resumable state "
                             "(<run>/resume/) are saved, and -i RUN_DIR continues it"),
        pr.add_argument("-f", "--log-folder", default="logs"),
        pr.add_argument("-P", "--progress", action="store_true", help="show progress bars"),
        pr.add_argument("--device", default="cpu", help="cpu, auto or cuda[:N]"),
        pr.add_argument("--verbose", type=int, default=1),
    ]
    return actions


def add_pretrain_parser(sub: Any) -> None:
    """Add ``sb3-multisoc pretrain`` to the CLI's subparsers."""
    pr = sub.add_parser("pretrain", help="behaviour cloning (and DAgger) from a built-in controller; a .zip that "
                                         "train -i continues with PPO (docs/guide.md)")
    pr.set_defaults(func=cmd_pretrain)
    _add_pretrain_arguments(pr)


def _given_options(argv: list[str]) -> dict[str, tuple[str, Any]]:
    """The options that the command line ``pretrain ARGS...`` gives explicitly: dest -> (flag, value)."""
    probe = argparse.ArgumentParser(add_help=False)
    actions = _add_pretrain_arguments(probe)
    for action in actions:
        action.default = argparse.SUPPRESS
    rest = argv[argv.index("pretrain") + 1:] if "pretrain" in argv else argv
    parsed, _ = probe.parse_known_args(rest)
    flags = {action.dest: "/".join(action.option_strings) for action in actions}
    return {dest: (flags[dest], value) for dest, value in vars(parsed).items()}


def _refuse_run_options(args: Any) -> None:
    """``pretrain -i RUN``: every option that is the run's must be left out or equal the run's (args.yml)."""
    run_dir, _, saved, _, _, _ = read_pretrain_run(args.resume)
    argv = getattr(args, "argv", None)
    if argv is not None:
        given = _given_options(list(argv))
    else:  # no command line: what differs from the defaults
        defaults = {a.dest: ("/".join(a.option_strings), a.default)
                    for a in _add_pretrain_arguments(argparse.ArgumentParser(add_help=False))}
        given = {dest: (flag, getattr(args, dest)) for dest, (flag, default) in defaults.items()
                 if hasattr(args, dest) and getattr(args, dest) != default}
    for dest, (flag, value) in given.items():
        if dest in _PROCESS_OPTIONS:
            continue
        if dest in ("conf", "params", "env_kwargs", "waypoints", "log_folder"):
            raise ValueError(f"{flag} cannot change the run that -i {args.resume!r} continues: its settings are in "
                             f"{run_dir / 'config.yml'} and {run_dir / 'args.yml'}")
        if dest in saved and value != saved[dest]:
            raise ValueError(f"{flag} {value!r} cannot change the run that -i {args.resume!r} continues: it has "
                             f"{dest}={saved[dest]!r} ({run_dir / 'args.yml'})")


def cmd_pretrain(args: Any) -> int:
    """``sb3-multisoc pretrain``: :func:`pretrain` from the parsed command line (``-i RUN``:
    :func:`continue_pretrain`)."""
    from .zoo import parse_pairs

    if args.resume is not None:
        _refuse_run_options(args)
        continue_pretrain(args.resume, time_limit=args.time_limit, progress=args.progress, device=args.device,
                          verbose=args.verbose, argv=list(getattr(args, "argv", None) or []))
        return 0
    fields = {name: getattr(args, name) for name in PretrainSettings.__dataclass_fields__}
    try:
        settings = PretrainSettings(**fields)
    except ValueError as error:  # name the flag, not the field
        text = str(error)
        for name, flag in _FLAGS.items():
            if text.startswith(f"{name}="):
                text = flag + text[len(name):]
                break
        raise ValueError(text) from None
    env_kwargs = parse_pairs(args.env_kwargs, "--env-kwargs")
    if args.waypoints:
        env_kwargs["robot.waypoints"] = True
    for flag, value, minimum in (("--seed", args.seed, 0), ("--eval-episodes", args.eval_episodes, 0),
                                 ("--eval-seed", args.eval_seed, 0)):
        if value < minimum:
            raise ValueError(f"{flag}={value} is not allowed; expected an integer >= {minimum}")
    pretrain(args.algo, args.env, config_file=args.conf, hyperparams=parse_pairs(args.params, "-params"),
             env_kwargs=env_kwargs, settings=settings, seed=args.seed, eval_episodes=args.eval_episodes,
             eval_seed=args.eval_seed, log_folder=args.log_folder, time_limit=args.time_limit,
             progress=args.progress, device=args.device, verbose=args.verbose, argv=list(args.argv))
    return 0
