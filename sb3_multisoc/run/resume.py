"""Resumable training state: stop a run at a rollout boundary and continue it exactly where it stopped.

A model ``.zip`` holds the parameters, the optimiser and the step count, but not what the next rollout starts
from: the simulators' worlds and random streams, the last observations and recurrent states, the random
generators of torch and numpy (action sampling, minibatch order), VecNormalize's running return and
VecMonitor's unfinished episodes. :func:`save_resume_state` writes all of it to ``<run>/resume/`` between
a PPO update and the next rollout, and :func:`load_resume_state` puts it back, so that a run split in two
ends with the same parameters as a run that was not interrupted (``tests/test_resume.py``).

Besides SB3's ``model.zip``, the state is data (:mod:`sb3_multisoc.run.snapshot`): ``state.json`` (the format
version, step counters, RNG states, the simulators' fields) and ``state.npz`` (their arrays: positions,
velocities, goals, VecNormalize's statistics, the recurrent states, ...). A state is read as untrusted input:
:func:`read_resume_state` checks every part of it (its classes, arrays, types, and then, against the run that
continues it, its shapes, and that its simulators step), and refuses what is wrong with a one-line ValueError that
names the file. Version 1 was a pickle (``state.pkl`` and ``vecnormalize.pkl``): unpickling runs code, so no
command reads one but ``sb3-multisoc migrate RUN --trust-pickle`` (:func:`migrate_resume_state`), which converts it
to data.

:class:`StopCallback` decides when to stop: at a wall-clock deadline (``--time-limit``) or at an agent-step
count (``--stop-at``). It checks at the start of each rollout, saves the state and ends ``learn``.
"""

from __future__ import annotations

import copy
import os
import pickle
import random
import re
import shutil
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from multicrowdnav.batched import BatchedMultiCrowdNav
from multicrowdnav.distribution import SceneMixtureEngine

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

#: the parts of a state (what :func:`_state` writes)
STATE_KEYS = ("num_timesteps", "model", "simulator", "monitor", "normalize", "rng")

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


def write_from_handler(message: str) -> None:
    """Write one line to stderr from a signal handler: a raw write, since print() there can land inside another
    write to the same stream (errors are ignored: a closed stream must not stop the run)."""
    try:
        os.write(2, (message + "\n").encode())
    except OSError:
        pass


def save_resume_state(model: Any, run_dir: str | Path, extra: Callable[[Path], None] | None = None) -> Path:
    """Write ``<run_dir>/resume/`` (``model.zip``, ``state.json`` and ``state.npz``).

    Call it between a PPO update and the next rollout. The folder is built beside the old one and swapped in,
    so a crash leaves either the previous state or the new one.

    :param model: the algorithm (RecurrentPPO or PPO) being trained
    :param run_dir: the run directory
    :param extra: writes more files of the state into the folder it is given (the folder being built, swapped in
        with the rest: ``sb3-multisoc pretrain`` adds its data set and optimiser), or None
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
        if extra is not None:
            extra(building)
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


def pickled_state_message(folder: str | Path) -> str:
    """What ``-i`` says of a ``resume`` folder that holds a version-1 (pickled) state."""
    folder = Path(folder)
    run = folder.parent if folder.name == RESUME_DIR else folder
    return (f"{folder / 'state.pkl'} is a pickled version-1 resumable state, and unpickling a file runs whatever "
            f"code it names, so it is not read; if you trust where it came from, convert it to data with: "
            f"sb3-multisoc migrate {run} --trust-pickle")


def migrate_resume_state(folder: str | Path, *, trust_pickle: bool = False) -> bool:
    """Convert a version-1 resumable state (``state.pkl``, ``vecnormalize.pkl``) in ``folder`` to data, in place
    (``sb3-multisoc migrate RUN --trust-pickle``).

    Unpickling runs code: migrate only states you trust (those of ``training_state/`` were written by this
    project). The new files are written beside the old ones, then the pickles are removed.

    :param folder: a ``resume`` folder (or its run directory)
    :param trust_pickle: that the pickles may be loaded (they run code); without it, a pickled state is refused
    :return: whether anything was converted (False for a state that is already data)
    :raises ValueError: for a pickled state without ``trust_pickle``, or one that is not a version-1 state
    """
    folder = Path(folder)
    if not (folder / "state.pkl").is_file() and (folder / RESUME_DIR / "state.pkl").is_file():
        folder = folder / RESUME_DIR
    if (folder / "state.json").is_file() or not (folder / "state.pkl").is_file():
        return False
    if trust_pickle is not True:
        raise ValueError(pickled_state_message(folder))
    with open(folder / "state.pkl", "rb") as handle:
        old = pickle.load(handle)  # the caller trusts it (trust_pickle)
    if not isinstance(old, dict) or old.get("version") != 1:
        version = old.get("version") if isinstance(old, dict) else type(old).__name__
        raise ValueError(f"{folder / 'state.pkl'} has layout version {version!r}; expected 1")
    normalize = None
    if (folder / "vecnormalize.pkl").is_file():
        with open(folder / "vecnormalize.pkl", "rb") as handle:
            saved = pickle.load(handle)  # (VecNormalize.save pickles the wrapper without its env)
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


def refuse_pickled_state(folder: str | Path) -> None:
    """Raise the ValueError of :func:`pickled_state_message` if ``folder`` holds a pickled state and no data."""
    folder = Path(folder)
    if not (folder / "state.json").is_file() and (folder / "state.pkl").is_file():
        raise ValueError(pickled_state_message(folder))


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _check_state(state: Any) -> None:
    """Refuse a state whose parts are not of the types :func:`_state` writes (shapes are checked against the
    run, in :func:`load_resume_state`). Errors name the part (``state['model']['_last_obs']``)."""
    if not isinstance(state, dict):
        raise ValueError(f"the state is a {type(state).__name__}, not a dict of {list(STATE_KEYS)}")
    missing, extra = [k for k in STATE_KEYS if k not in state], [k for k in state if k not in STATE_KEYS]
    if missing or extra:
        raise ValueError(f"the state has no {missing}" if missing else f"the state has unknown parts {extra}")
    steps = state["num_timesteps"]
    if not (_is_int(steps) and 0 <= steps < 2**62):
        raise ValueError(f"state['num_timesteps'] is {steps!r}, not an agent-step count >= 0")
    model = state["model"]
    if not isinstance(model, dict) or not set(model) <= set(MODEL_STATE_KEYS):
        what = type(model).__name__ if not isinstance(model, dict) else sorted(set(model) - set(MODEL_STATE_KEYS))
        raise ValueError(f"state['model'] holds {what}; a state sets only the algorithm's {list(MODEL_STATE_KEYS)}")
    for key in ("_last_obs", "_last_original_obs"):
        value = model.get(key)
        arrays = value.values() if isinstance(value, dict) else [value]
        if value is not None and not all(isinstance(a, np.ndarray) for a in arrays):
            raise ValueError(f"state['model'][{key!r}] is not an array or a dict of arrays")
    if not isinstance(model.get("_last_episode_starts"), (np.ndarray, type(None))):
        raise ValueError("state['model']['_last_episode_starts'] is not an array")
    lstm = model.get("_last_lstm_states")
    if lstm is not None and not (isinstance(lstm, RNNStates) and all(
            isinstance(pair, tuple) and len(pair) == 2 and all(isinstance(t, th.Tensor) for t in pair)
            for pair in lstm)):
        raise ValueError("state['model']['_last_lstm_states'] is not an RNNStates of (hidden, cell) tensor pairs")
    for key in ("ep_info_buffer", "ep_success_buffer"):
        if not isinstance(model.get(key), (deque, type(None))):
            raise ValueError(f"state['model'][{key!r}] is not a deque")
    if not isinstance(state["simulator"], (BatchedMultiCrowdNav, SceneMixtureEngine)):
        raise ValueError(f"state['simulator'] is a {type(state['simulator']).__name__}, not the batched simulators")
    monitor = state["monitor"]
    if monitor is not None and not (
            isinstance(monitor, dict) and set(monitor) == {"episode_returns", "episode_lengths", "episode_count"}
            and all(isinstance(monitor[k], np.ndarray) for k in ("episode_returns", "episode_lengths"))
            and _is_int(monitor["episode_count"])):
        raise ValueError("state['monitor'] is not VecMonitor's episode_returns, episode_lengths (arrays) and "
                         "episode_count (an int)")
    _check_normalize(state["normalize"])
    _check_rng(state["rng"])


def _check_statistics(value: Any, where: str) -> None:
    ok = isinstance(value, RunningMeanStd) and set(vars(value)) == {"mean", "var", "count"} and all(
        isinstance(getattr(value, k), (np.ndarray, np.floating, float)) for k in ("mean", "var"))
    if not (ok and _is_real(value.count) and np.isfinite(value.count) and value.count >= 0):
        raise ValueError(f"{where} is not a RunningMeanStd (mean, var and a count >= 0)")


def _check_normalize(normalize: Any) -> None:
    if normalize is None:
        return
    if not isinstance(normalize, dict) or not set(normalize) <= set(NORMALIZE_KEYS):
        what = (sorted(set(normalize) - set(NORMALIZE_KEYS)) if isinstance(normalize, dict)
                else type(normalize).__name__)
        raise ValueError(f"state['normalize'] holds {what}; a state sets only VecNormalize's {list(NORMALIZE_KEYS)}")
    obs_rms = normalize.get("obs_rms")
    for key, value in (obs_rms.items() if isinstance(obs_rms, dict) else [(None, obs_rms)]):
        if not (value is None and key is None):
            _check_statistics(value, "state['normalize']['obs_rms']" + ("" if key is None else f"[{key!r}]"))
    if "ret_rms" in normalize:
        _check_statistics(normalize["ret_rms"], "state['normalize']['ret_rms']")
    if not isinstance(normalize.get("returns", np.zeros(0)), np.ndarray):
        raise ValueError("state['normalize']['returns'] is not an array")
    for key in ("clip_obs", "clip_reward", "gamma", "epsilon"):
        if key in normalize and not (_is_real(normalize[key]) and np.isfinite(normalize[key])):
            raise ValueError(f"state['normalize'][{key!r}] is {normalize[key]!r}, not a finite number")
    for key in ("training", "norm_obs", "norm_reward"):
        if key in normalize and not isinstance(normalize[key], (bool, np.bool_)):
            raise ValueError(f"state['normalize'][{key!r}] is {normalize[key]!r}, not true or false")
    keys = normalize.get("norm_obs_keys")
    if keys is not None and not (isinstance(keys, list) and all(isinstance(k, str) for k in keys)):
        raise ValueError("state['normalize']['norm_obs_keys'] is not a list of observation keys")


def _check_rng(rng: Any) -> None:
    """The three generators' states, tried on throwaway generators (the run's are set only once all is checked)."""
    if not isinstance(rng, dict) or set(rng) != {"torch", "numpy", "python"}:
        raise ValueError("state['rng'] is not the states of the torch, numpy and python generators")
    for name, trial in (("torch", lambda v: th.Generator().set_state(v)),
                        ("numpy", lambda v: np.random.RandomState().set_state(v)),  # noqa: NPY002
                        ("python", lambda v: random.Random().setstate(v))):
        if name == "torch" and not (isinstance(rng[name], th.Tensor) and rng[name].dtype == th.uint8):
            raise ValueError("state['rng']['torch'] is not a uint8 tensor")
        try:
            trial(rng[name])
        except (TypeError, ValueError, RuntimeError, IndexError, OverflowError) as error:
            raise ValueError(f"state['rng'][{name!r}] is not a state of {name}'s generator "
                             f"({' '.join(str(error).split())[:200]})") from None


def read_resume_state(folder: str | Path) -> dict[str, Any]:
    """The state of :func:`save_resume_state` in ``folder``, as objects, read as untrusted input.

    :raises ValueError: one line naming the file and what is wrong: a pickled version-1 state (see
        :func:`migrate_resume_state`), a state of another format or version, a class outside
        :data:`~sb3_multisoc.run.snapshot.ALLOWED_CLASSES`, an implausible array, a malformed tree or a part of the
        wrong type
    """
    folder = Path(folder)
    refuse_pickled_state(folder)
    metadata, state = read_snapshot(folder, "state")
    if metadata.get("format") != STATE_FORMAT or metadata.get("version") != STATE_VERSION:
        raise ValueError(f"{folder / 'state.json'} has format {metadata.get('format')!r} version "
                         f"{metadata.get('version')!r}; this version of sb3-multisoc reads {STATE_FORMAT!r} "
                         f"version {STATE_VERSION}")
    try:
        _check_state(state)
    except ValueError as error:
        raise ValueError(f"{folder / 'state.json'}: {error}") from None
    return state


def _shape(value: Any) -> tuple[int, ...] | None:
    return tuple(value.shape) if isinstance(value, (np.ndarray, th.Tensor)) else None


def _check_against_run(state: dict[str, Any], model: Any, sim: MultiRobotVecEnv, normalize: VecNormalize | None
                       ) -> None:
    """Refuse a state whose shapes are not this run's, or whose simulators do not step."""
    n_envs = sim.num_envs
    saved = state["simulator"]
    if type(saved) is not type(sim.venv) or getattr(saved, "n_envs", None) != n_envs:
        raise ValueError(f"the saved simulators ({type(saved).__name__}, {getattr(saved, 'n_envs', None)!r} "
                         f"sub-envs) do not match this run's ({type(sim.venv).__name__}, {n_envs} sub-envs)")
    for name in ("observation_space", "action_space"):
        if getattr(saved, name, None) != getattr(sim.venv, name):
            raise ValueError(f"the saved simulators' {name} is not this run's")
    space = model.observation_space
    for key in ("_last_obs", "_last_original_obs"):
        value = state["model"].get(key)
        if value is None:
            continue
        shapes = {k: _shape(v) for k, v in value.items()} if isinstance(value, dict) else _shape(value)
        expected = ({k: (n_envs, *s.shape) for k, s in space.spaces.items()} if hasattr(space, "spaces")
                    else (n_envs, *space.shape))
        if shapes != expected:
            raise ValueError(f"state['model'][{key!r}] has shapes {shapes}; this run observes {expected}")
    starts = state["model"].get("_last_episode_starts")
    if starts is not None and starts.shape != (n_envs,):
        raise ValueError(f"state['model']['_last_episode_starts'] has shape {starts.shape}, not ({n_envs},)")
    lstm, current = state["model"].get("_last_lstm_states"), getattr(model, "_last_lstm_states", None)
    if lstm is not None and current is not None:
        shapes = [[tuple(t.shape) for t in pair] for pair in lstm]
        if shapes != [[tuple(t.shape) for t in pair] for pair in current]:
            raise ValueError(f"state['model']['_last_lstm_states'] has shapes {shapes}, not this model's")
    if state["monitor"] is not None:
        for key in ("episode_returns", "episode_lengths"):
            if state["monitor"][key].shape != (n_envs,):
                raise ValueError(f"state['monitor'][{key!r}] has shape {state['monitor'][key].shape}, not ({n_envs},)")
    if normalize is not None and state["normalize"] is not None:
        returns = state["normalize"].get("returns")
        if returns is not None and returns.shape != (n_envs,):
            raise ValueError(f"state['normalize']['returns'] has shape {returns.shape}, not ({n_envs},)")
        saved_rms, run_rms = state["normalize"].get("obs_rms"), normalize.obs_rms
        pairs = ([(k, saved_rms.get(k), run_rms.get(k)) for k in set(saved_rms) | set(run_rms)]
                 if isinstance(saved_rms, dict) and isinstance(run_rms, dict) else [(None, saved_rms, run_rms)])
        for key, a, b in pairs:
            if a is None or b is None or np.shape(a.mean) != np.shape(b.mean) or np.shape(a.var) != np.shape(b.var):
                raise ValueError(f"state['normalize']['obs_rms'] ({key}) does not have this run's observation shapes")
    # the simulators are our classes filled with the state's data: one step of a copy shows that they run
    try:
        trial = copy.deepcopy(saved)
        trial.step(np.zeros((n_envs, *sim.action_space.shape), dtype=sim.action_space.dtype))
        trial.close()
    except Exception as error:  # any failure of a malformed simulator is the state's
        text = " ".join(str(error).split())[:300]
        raise ValueError(f"the saved simulators do not step ({type(error).__name__}: {text})") from None


def load_resume_state(model: Any, folder: str | Path) -> int:
    """Put the state saved by :func:`save_resume_state` into ``model`` and its env (built as the run built it,
    and loaded from ``folder/model.zip``). Everything is checked before anything is changed.

    :return: the agent-step count of the state
    :raises ValueError: for a state that :func:`read_resume_state` refuses, or that is not this run's
    """
    folder = Path(folder)
    state = read_resume_state(folder)
    if int(state["num_timesteps"]) != int(model.num_timesteps):
        raise ValueError(f"{folder}: the state is at {state['num_timesteps']} agent-steps but model.zip at "
                         f"{model.num_timesteps}")
    venv = model.get_env()
    sim = _simulator(venv)
    normalize = _unwrap(venv, VecNormalize)
    if (normalize is None) != (state["normalize"] is None):
        raise ValueError(f"{folder}: the state was saved {'with' if state['normalize'] else 'without'} "
                         f"VecNormalize, but this run is {'with' if normalize else 'without'} it")
    try:
        _check_against_run(state, model, sim, normalize)
    except ValueError as error:
        raise ValueError(f"{folder / 'state.json'}: {error}") from None
    saved = state["simulator"]
    sim.venv.close()
    sim.venv = saved
    shielded = _unwrap(venv, ShieldedVecEnv)
    if shielded is not None:  # the shield acts on the restored robots' observations
        shielded.refresh()
    monitor = _unwrap(venv, VecMonitor)
    if monitor is not None and state["monitor"] is not None:
        for key, value in state["monitor"].items():
            setattr(monitor, key, value)
    if normalize is not None:
        for key, value in state["normalize"].items():
            setattr(normalize, key, value)
    lstm = state["model"].get("_last_lstm_states")
    if lstm is not None:  # read onto the CPU: to the model's device
        state["model"]["_last_lstm_states"] = RNNStates(*(tuple(t.to(model.device) for t in pair) for pair in lstm))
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
        write_from_handler(f"{reason}: the run stops at the end of this rollout and update, with its resumable "
                           "state (send it again to stop at once)")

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
