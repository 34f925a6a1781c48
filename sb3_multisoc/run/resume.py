"""Resumable training state: stop a run at a rollout boundary and continue it exactly where it stopped.

A model ``.zip`` holds the parameters, the optimiser and the step count, but not what the next rollout starts
from: the simulators' worlds and random streams, the last observations and recurrent states, the random
generators of torch and numpy (action sampling, minibatch order), VecNormalize's running return and
VecMonitor's unfinished episodes. :func:`save_resume_state` writes all of it to ``<run>/resume/`` between
a PPO update and the next rollout, and :func:`load_resume_state` puts it back, so that a run split in two
ends with the same parameters as a run that was not interrupted (``tests/test_resume.py``).

Besides SB3's ``model.zip``, the state is data (:mod:`sb3_multisoc.run.snapshot`): ``state.json`` (the format
version, step counters, RNG states, the simulators' fields) and ``state.npz`` (their arrays: positions,
velocities, goals, VecNormalize's statistics, the recurrent states, ...). Version 1 was a pickle
(``state.pkl`` and ``vecnormalize.pkl``); :func:`migrate_resume_state` converts one, and loading one migrates it
first.

:class:`StopCallback` decides when to stop: at a wall-clock deadline (``--time-limit``) or at an agent-step
count (``--stop-at``). It checks at the start of each rollout, saves the state and ends ``learn``.
"""

from __future__ import annotations

import json
import os
import pickle
import random
import re
import shutil
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from ..vec_env import MultiRobotVecEnv, ShieldedVecEnv
from .snapshot import read_snapshot, write_snapshot

#: the folder of a run directory that holds its resumable state
RESUME_DIR = "resume"

#: version of the resumable state's layout (1: ``state.pkl`` and ``vecnormalize.pkl``; 2: ``state.json`` and
#: ``state.npz``)
STATE_VERSION = 2

#: the ``format`` field of ``state.json``
STATE_FORMAT = "sb3-multisoc resumable state"

#: VecNormalize's attributes that the state keeps (statistics and settings; the wrapped env is the run's own)
NORMALIZE_KEYS = (
    "obs_rms", "ret_rms", "returns", "clip_obs", "clip_reward", "gamma", "epsilon", "training", "norm_obs",
    "norm_reward", "norm_obs_keys",
)

#: attributes of the algorithm that the next rollout starts from (``model.save`` drops or resets some)
MODEL_STATE_KEYS = (
    "_last_obs", "_last_original_obs", "_last_episode_starts", "_last_lstm_states", "ep_info_buffer",
    "ep_success_buffer",
)

_DURATION = re.compile(r"(?:(\d+(?:\.\d+)?)h)?(?:(\d+(?:\.\d+)?)m)?(?:(\d+(?:\.\d+)?)s)?")


def parse_duration(text: str | float | int) -> float:
    """Seconds in ``"2h30m"``, ``"90m"``, ``"45s"``, ``"1.5h"`` or a plain number of seconds.

    :raises ValueError: for anything else, or a duration that is not positive
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        seconds = float(text)
    else:
        match = _DURATION.fullmatch(str(text).strip())
        if str(text).strip().replace(".", "", 1).isdigit():
            seconds = float(text)
        elif match is None or not any(match.groups()):
            raise ValueError(f"time limit {text!r} is not a duration such as '2h30m', '90m', '45s' or 3600")
        else:
            hours, minutes, secs = (float(g) if g else 0.0 for g in match.groups())
            seconds = 3600 * hours + 60 * minutes + secs
    if not np.isfinite(seconds) or seconds <= 0:
        raise ValueError(f"time limit {text!r} must be a positive duration")
    return seconds


def _unwrap(venv: VecEnv, cls: type) -> Any | None:
    """The first wrapper of class ``cls`` in the chain ``venv``, ``venv.venv``, ... (or None)."""
    while venv is not None:
        if isinstance(venv, cls):
            return venv
        venv = getattr(venv, "venv", None)
    return None


def _simulator(venv: VecEnv) -> MultiRobotVecEnv:
    sim = _unwrap(venv, MultiRobotVecEnv)
    if sim is None:
        raise ValueError(f"resumable state needs a MultiRobotVecEnv (sb3_multisoc.make_vec_env); got {venv!r}")
    if sim.backend != "batched":
        raise ValueError(f"resumable state needs the batched backend (the default with num_cpus 0 or 1, whose state "
                         f"is data); this vec env has backend={sim.backend!r}")
    return sim


def check_resumable(venv: VecEnv) -> None:
    """Raise a ValueError now if the state of ``venv`` cannot be saved (rather than at the deadline)."""
    _simulator(venv)


def _state(model: Any) -> dict[str, Any]:
    """Everything the next rollout of ``model`` starts from, besides ``model.zip``."""
    venv = model.get_env()
    sim = _simulator(venv)
    monitor = _unwrap(venv, VecMonitor)
    normalize = _unwrap(venv, VecNormalize)
    return {
        "num_timesteps": int(model.num_timesteps),
        "model": {key: getattr(model, key, None) for key in MODEL_STATE_KEYS},
        "simulator": sim.venv,
        "monitor": None if monitor is None else {
            "episode_returns": monitor.episode_returns, "episode_lengths": monitor.episode_lengths,
            "episode_count": monitor.episode_count,
        },
        "normalize": None if normalize is None else {key: getattr(normalize, key) for key in NORMALIZE_KEYS},
        # SB3 shuffles the minibatches with numpy's global generator
        "rng": {"torch": th.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()},  # noqa: NPY002
    }


def _write_state(state: dict[str, Any], folder: Path) -> None:
    write_snapshot(state, folder, "state", {"format": STATE_FORMAT, "version": STATE_VERSION})


def save_resume_state(model: Any, run_dir: str | Path) -> Path:
    """Write ``<run_dir>/resume/`` (``model.zip``, ``state.json`` and ``state.npz``).

    Call it between a PPO update and the next rollout. The folder is built beside the old one and swapped in,
    so a crash leaves either the previous state or the new one.

    :param model: the algorithm (RecurrentPPO or PPO) being trained
    :param run_dir: the run directory
    :return: the ``resume`` folder
    """
    run_dir = Path(run_dir)
    final = run_dir / RESUME_DIR
    building = run_dir / f".{RESUME_DIR}.tmp{os.getpid()}"
    if building.exists():
        shutil.rmtree(building)
    building.mkdir(parents=True)
    state = _state(model)
    try:
        model.save(str(building / "model.zip"))
        _write_state(state, building)
        _swap_in(building, final)
    finally:
        if building.exists():
            shutil.rmtree(building)
    return final


def _swap_in(building: Path, final: Path) -> None:
    """Replace the folder ``final`` by ``building`` (two renames; no signal between them)."""
    old = final.parent / f".{final.name}.old{os.getpid()}"
    # no signal between the two renames, which would leave no resume/ (the old state only under its .old name)
    blocked = {signal.SIGINT, signal.SIGTERM}
    masked = hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread()
    if masked:
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, blocked)
    try:
        if final.exists():
            os.replace(final, old)
        os.replace(building, final)
    finally:
        if masked:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)
    if old.exists():
        shutil.rmtree(old)


def migrate_resume_state(folder: str | Path) -> bool:
    """Convert a version-1 resumable state (``state.pkl``, ``vecnormalize.pkl``) in ``folder`` to data, in place.

    Unpickling runs code: migrate only states you trust (those of ``training_state/`` were written by this
    project). The new files are written beside the old ones, then the pickles are removed.

    :param folder: a ``resume`` folder (or its run directory)
    :return: whether anything was converted (False for a state that is already data)
    """
    folder = Path(folder)
    if not (folder / "state.pkl").is_file() and (folder / RESUME_DIR / "state.pkl").is_file():
        folder = folder / RESUME_DIR
    if (folder / "state.json").is_file() or not (folder / "state.pkl").is_file():
        return False
    with open(folder / "state.pkl", "rb") as handle:
        old = pickle.load(handle)
    if old.get("version") != 1:
        raise ValueError(f"{folder / 'state.pkl'} has layout version {old.get('version')!r}; expected 1")
    normalize = None
    if (folder / "vecnormalize.pkl").is_file():
        with open(folder / "vecnormalize.pkl", "rb") as handle:
            saved = pickle.load(handle)  # VecNormalize.save pickles the wrapper without its env
        normalize = {key: getattr(saved, key) for key in NORMALIZE_KEYS if key != "returns"}
        normalize["returns"] = old["normalize_returns"]
    state = {key: old[key] for key in ("num_timesteps", "model", "simulator", "monitor", "rng")}
    state["normalize"] = normalize
    building = folder.parent / f".{folder.name}.migrating{os.getpid()}"
    if building.exists():
        shutil.rmtree(building)
    shutil.copytree(folder, building)
    try:
        _write_state(state, building)
        for name in ("state.pkl", "vecnormalize.pkl"):
            (building / name).unlink(missing_ok=True)
        _swap_in(building, folder)
    finally:
        if building.exists():
            shutil.rmtree(building)
    return True


def resume_dir(path: str | Path) -> Path | None:
    """The ``resume`` folder that ``path`` names (a run directory or the folder itself), or None."""
    path = Path(path)
    for candidate in (path, path / RESUME_DIR):
        has_state = (candidate / "state.json").is_file() or (candidate / "state.pkl").is_file()
        if has_state and (candidate / "model.zip").is_file():
            return candidate
    return None


def read_resume_state(folder: str | Path) -> dict[str, Any]:
    """The state of :func:`save_resume_state` in ``folder``, as objects (a version-1 pickle is migrated first)."""
    folder = Path(folder)
    if not (folder / "state.json").is_file():
        migrate_resume_state(folder)
    try:
        metadata, state = read_snapshot(folder, "state")
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as error:
        raise ValueError(f"{folder / 'state.json'}: not a readable resumable state ({error})") from error
    if metadata.get("format") != STATE_FORMAT or metadata.get("version") != STATE_VERSION:
        raise ValueError(f"{folder / 'state.json'} has format {metadata.get('format')!r} version "
                         f"{metadata.get('version')!r}; this version of sb3-multisoc reads {STATE_FORMAT!r} "
                         f"version {STATE_VERSION}")
    return state


def load_resume_state(model: Any, folder: str | Path) -> int:
    """Put the state saved by :func:`save_resume_state` into ``model`` and its env (built as the run built it,
    and loaded from ``folder/model.zip``).

    :return: the agent-step count of the state
    """
    folder = Path(folder)
    state = read_resume_state(folder)
    if int(state["num_timesteps"]) != int(model.num_timesteps):
        raise ValueError(f"{folder}: the state is at {state['num_timesteps']} agent-steps but model.zip at "
                         f"{model.num_timesteps}")
    venv = model.get_env()
    sim = _simulator(venv)
    saved = state["simulator"]
    if type(saved) is not type(sim.venv) or getattr(saved, "n_envs", None) not in (None, sim.num_envs):
        raise ValueError(f"{folder}: the saved simulators ({type(saved).__name__}) do not match this run's "
                         f"({type(sim.venv).__name__}, {sim.num_envs} sub-envs)")
    sim.venv.close()
    sim.venv = saved
    shielded = _unwrap(venv, ShieldedVecEnv)
    if shielded is not None:  # the shield acts on the restored robots' observations
        shielded.refresh()
    monitor = _unwrap(venv, VecMonitor)
    if monitor is not None and state["monitor"] is not None:
        for key, value in state["monitor"].items():
            setattr(monitor, key, value)
    normalize = _unwrap(venv, VecNormalize)
    if (normalize is None) != (state["normalize"] is None):
        raise ValueError(f"{folder}: the state was saved {'with' if state['normalize'] else 'without'} "
                         f"VecNormalize, but this run is {'with' if normalize else 'without'} it")
    if normalize is not None:
        for key, value in state["normalize"].items():
            setattr(normalize, key, value)
    for key, value in state["model"].items():
        if value is not None:
            setattr(model, key, value)
    th.set_rng_state(state["rng"]["torch"])
    np.random.set_state(state["rng"]["numpy"])  # noqa: NPY002
    random.setstate(state["rng"]["python"])
    return int(state["num_timesteps"])


class StopCallback(BaseCallback):
    """Stop ``learn`` at a rollout boundary, after saving the resumable state to ``<run_dir>/resume/``.

    It stops at the first rollout start at or after ``stop_at`` agent-steps, or at the first one where the
    slowest rollout-and-update seen so far (times ``margin``) would end past ``time_limit`` seconds after
    training started. ``stopped`` tells the caller that the run is unfinished.

    :param run_dir: the run directory
    :param time_limit: wall-clock seconds (None: no limit)
    :param stop_at: agent-steps (None: no such stop)
    :param margin: safety factor on the measured duration of one iteration
    :param started: ``time.monotonic()`` at which ``time_limit`` starts counting (default: when training starts;
        ``train`` passes the start of the process, as a scheduler counts)

    :meth:`request` (what ``train``'s SIGTERM and Ctrl-C handler calls) stops the run at the next rollout boundary
    the same way, whatever the limits.
    """

    def __init__(self, run_dir: str | Path, time_limit: float | None = None, stop_at: int | None = None,
                 margin: float = 1.5, verbose: int = 0, started: float | None = None) -> None:
        super().__init__(verbose)
        if time_limit is not None and not (np.isfinite(time_limit) and time_limit > 0):
            raise ValueError(f"time_limit={time_limit!r} must be a positive number of seconds or None")
        if stop_at is not None and (isinstance(stop_at, bool) or not isinstance(stop_at, int) or stop_at < 0):
            raise ValueError(f"stop_at={stop_at!r} must be an agent-step count >= 0 or None")
        if not margin >= 1.0:
            raise ValueError(f"margin={margin!r} must be >= 1")
        self.run_dir = Path(run_dir)
        self.time_limit = time_limit
        self.stop_at = stop_at
        self.margin = float(margin)
        self.stopped = False
        #: agent-steps of the saved state (None until stopped)
        self.saved_at: int | None = None
        self._started = started
        self._start = 0.0
        self._last_start: float | None = None
        self._longest = 0.0
        #: why a stop was requested (the signal's name), or None
        self.requested: str | None = None

    def request(self, reason: str = "requested") -> None:
        """Stop at the next rollout boundary, saving the resumable state (safe to call from a signal handler)."""
        self.requested = reason
        # a raw write: print() from a signal handler can land inside another write to the same stream
        message = (f"{reason}: the run stops at the end of this rollout and update, with its resumable state "
                   "(send it again to stop at once)\n")
        try:
            os.write(2, message.encode())
        except OSError:
            pass

    def _init_callback(self) -> None:
        check_resumable(self.model.get_env())
        self._start = time.monotonic() if self._started is None else self._started

    def _should_stop(self, now: float) -> bool:
        if self.requested is not None:
            return True
        if self.stop_at is not None and self.model.num_timesteps >= self.stop_at:
            return True
        if self.time_limit is None:
            return False
        if self._last_start is not None:
            self._longest = max(self._longest, now - self._last_start)
        self._last_start = now
        return now - self._start + self.margin * self._longest >= self.time_limit

    def _on_rollout_start(self) -> None:
        if self.stopped or not self._should_stop(time.monotonic()):
            return
        path = save_resume_state(self.model, self.run_dir)
        self.stopped = True
        self.saved_at = int(self.model.num_timesteps)
        if self.verbose:
            print(f"stopping at {self.saved_at} agent-steps; resumable state in {path}")

    def _on_step(self) -> bool:
        return not self.stopped
