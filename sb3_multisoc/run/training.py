"""Training runs in the rl-baselines3-zoo layout: ``logs/<algo>/<env>_<id>/``.

A run directory holds ``config.yml`` (the hyperparameters used), ``args.yml`` (the command-line
arguments), ``command.txt``, ``versions.yml`` (package versions), ``progress.csv`` (SB3's logger),
``evaluations.csv`` (the paper's metrics from periodic evaluations), checkpoints in ``checkpoints/``, the
best model by success rate (``best_model.zip``) and the final model ``<env>.zip``. Every model file is
written atomically (temporary file, then ``os.replace``), so a run killed mid-write leaves the previous
file intact; Ctrl-C or SIGTERM saves the model before exiting, and ``-i`` resumes from any saved ``.zip``.

Frequencies (``--save-freq``, ``--eval-freq``, ``n_timesteps``) count agent-steps: one ``env.step`` of the
VecEnv is ``num_envs = copies x robots`` agent-steps.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import importlib.metadata
import inspect
import math
import os
import shlex
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import CSVOutputFormat, Logger, configure

from multicrowdnav import make_config

from ..evaluation.controllers import ModelController, check_model_file, normalization_path, resolve_device
from ..evaluation.protocol import METRIC_NAMES, evaluate
from ..evaluation.shield import ShieldedController, check_shield
from ..files import atomic_write, atomic_write_text
from ..policies.buffers import BatchedSequencesCallback
from ..policies.multisoc import MultiSocPolicy, RecurrentGraphPolicy
from ..policies.parallel import ParallelUpdateCallback
from ..vec_env import make_vec_env, make_vec_normalize
from .callbacks import GumbelTemperatureCallback, TimeLimitBootstrapCallback, TorchThreadsCallback
from .resume import (
    RESUME_DIR,
    StopCallback,
    check_resumable,
    load_resume_state,
    parse_duration,
    refuse_pickled_state,
    resume_dir,
    save_resume_state,
)
from .spec import (
    ALGOS,
    EVAL_SEED,
    LEGACY_EVAL_SEED,
    RunSettings,
    accepts,
    apply_overrides,
    callback_items,
    check_memory,
    check_output_dir,
    check_policy_kwargs,
    check_vec_env_kwargs,
    policy_class,
    read_data_file,
    untrusted,
)
from .tracking import WandbOutputFormat, check_track, start_run
from .zoo import algo_class, build_callbacks, is_env_id, load_hyperparams, model_kwargs, resolve, validate_keys

VERSION_PACKAGES = (
    "sb3-multisoc", "stable_baselines3", "sb3_contrib", "torch", "numpy", "numba", "gymnasium", "pettingzoo",
    "SuperSuit",
)


class TrainingTerminated(KeyboardInterrupt):
    """Raised in the training loop when the process receives SIGTERM (a scheduler's time limit, ``kill``) and the
    run cannot stop at a rollout boundary (no resumable state, or a second signal), so that it is handled like
    Ctrl-C: ``interrupted.zip`` is saved and ``-i`` resumes it."""


@contextlib.contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """Within the block SIGTERM raises :class:`TrainingTerminated` (main thread only; restored afterwards)."""
    with graceful_signals(None):
        yield


_sigterm_interrupts = sigterm_interrupts  # the name before it was public


@contextlib.contextmanager
def graceful_signals(stop: StopCallback | None) -> Iterator[None]:
    """Within the block, SIGTERM and SIGINT (Ctrl-C) ask ``stop`` to stop the run at the next rollout boundary,
    where it writes the resumable state as a time limit does; a second signal interrupts at once
    (:class:`TrainingTerminated`, or ``KeyboardInterrupt`` for SIGINT), and the previous resumable state stays
    whole. Without ``stop`` the first signal interrupts. Main thread only; the handlers are restored afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        if stop is not None and not stop.requested:
            stop.request(signal.Signals(signum).name)
            return
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise TrainingTerminated(f"signal {signum}")

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _process_age() -> float:
    """Seconds since this process started (Linux: from ``/proc``; elsewhere since this module was imported)."""
    try:
        with open("/proc/self/stat") as handle:
            fields = handle.read().rsplit(")", 1)[1].split()
        with open("/proc/uptime") as handle:
            uptime = float(handle.read().split()[0])
        return max(0.0, uptime - int(fields[19]) / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError, AttributeError):
        return time.monotonic() - _IMPORTED


_IMPORTED = time.monotonic()


def atomic_save(model: Any, path: Path) -> Path:
    """``model.save`` to a temporary file beside ``path``, then rename it into place
    (:func:`~sb3_multisoc.files.atomic_write`)."""
    return atomic_write(path, model.save)


def save_normalization(venv: Any, path: Path) -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    if isinstance(venv, VecNormalize):
        atomic_write(path, lambda tmp: venv.save(str(tmp)))


class CheckpointCallback(BaseCallback):
    """Atomic checkpoints every ``save_freq`` agent-steps (``checkpoints/model_<steps>_steps.zip``).

    :param save_freq: agent-steps between checkpoints
    :param save_dir: directory of the checkpoints
    """

    def __init__(self, save_freq: int, save_dir: Path, verbose: int = 0, stop: StopCallback | None = None) -> None:
        super().__init__(verbose)
        self.save_freq = int(save_freq)
        self.save_dir = Path(save_dir)
        self.stop = stop
        self._next = 0

    def _init_callback(self) -> None:
        # multiples of save_freq, also in a resumed run
        self._next = (self.model.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_step(self) -> bool:
        if self.stop is not None and self.stop.stopped:  # the step after the resumable state is discarded
            return True
        if self.num_timesteps >= self._next:
            self._next += self.save_freq * max(1, math.ceil((self.num_timesteps - self._next + 1) / self.save_freq))
            path = atomic_save(self.model, self.save_dir / f"model_{self.num_timesteps}_steps.zip")
            # each checkpoint's own statistics (normalization_path finds them), and the latest as vecnormalize.pkl
            save_normalization(self.model.get_env(), self.save_dir / f"{path.stem}_vecnormalize.pkl")
            save_normalization(self.model.get_env(), self.save_dir / "vecnormalize.pkl")
            if self.verbose:
                print(f"checkpoint: {path}")
        return True


class PaperEvalCallback(BaseCallback):
    """Every ``eval_freq`` agent-steps, run the paper's protocol and log its metrics; keep the best model.

    :param eval_freq: agent-steps between evaluations
    :param env_id: env id of the evaluation
    :param env_kwargs: config overrides (``mode`` is forced to ``"episode"``)
    :param n_episodes: episodes per evaluation
    :param seed: seed of the evaluation episodes
    :param run_dir: where ``evaluations.csv`` and ``best_model.zip`` go
    :param stop: the run's :class:`~sb3_multisoc.run.resume.StopCallback`, if any: no evaluation once it stopped
        (the resumed run makes it)
    :param shield: None, or ``"orca"``: evaluate the policy through the ORCA shield (a run trained with it,
        ``vec_env_kwargs: {shield: orca}``, is validated as it acts)
    :param shield_responsibility: the shield's share of the avoidance
    """

    def __init__(
        self,
        eval_freq: int,
        env_id: str,
        env_kwargs: Mapping[str, Any],
        n_episodes: int,
        seed: int,
        run_dir: Path,
        verbose: int = 0,
        stop: StopCallback | None = None,
        shield: str | None = None,
        shield_responsibility: float = 1.0,
    ) -> None:
        super().__init__(verbose)
        self.shield, self.shield_responsibility = check_shield(shield, shield_responsibility)
        self.stop = stop
        self.eval_freq = int(eval_freq)
        self.env_id = env_id
        self.env_kwargs = {k: v for k, v in env_kwargs.items() if k != "mode"}
        self.n_episodes = n_episodes
        self.seed = seed
        self.run_dir = Path(run_dir)
        self.best_success = -math.inf
        self._next = 0

    def _init_callback(self) -> None:
        # multiples of eval_freq, also in a resumed run (it evaluates where the uninterrupted run would)
        self._next = (self.model.num_timesteps // self.eval_freq + 1) * self.eval_freq
        path = self.run_dir / "evaluations.csv"
        if path.exists():  # resumed run: keep the best so far
            with open(path) as handle:
                rows = list(csv.DictReader(handle))
            if rows:
                self.best_success = max(float(r["success_rate"]) for r in rows)

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next or (self.stop is not None and self.stop.stopped):
            return True
        self._next += self.eval_freq
        normalizer = self.model.get_vec_normalize_env()
        def make_controller() -> Any:
            controller = ModelController(self.model, normalizer=normalizer)
            if self.shield is None:
                return controller
            return ShieldedController(controller, responsibility=self.shield_responsibility)

        result = evaluate(
            make_controller,
            self.env_id,
            n_episodes=self.n_episodes,
            seed=self.seed,
            **self.env_kwargs,
        )
        row = {"timesteps": self.num_timesteps, **{k: result.metrics[k] for k in METRIC_NAMES}}
        for key in METRIC_NAMES:
            if not math.isnan(row[key]):
                self.logger.record(f"eval/{key}", row[key])
        path = self.run_dir / "evaluations.csv"
        new = not path.exists()
        with open(path, "a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)
        if row["success_rate"] > self.best_success:
            self.best_success = row["success_rate"]
            atomic_save(self.model, self.run_dir / "best_model.zip")
            save_normalization(self.model.get_env(), self.run_dir / "best_vecnormalize.pkl")
        if self.verbose:
            print(f"eval at {self.num_timesteps} agent-steps: success {row['success_rate']:.3f}")
        return True


def next_run_dir(log_folder: Path, algo: str, env_name: str) -> Path:
    """``logs/<algo>/<env>_<id>`` with the next free id (1, 2, ...), created."""
    base = Path(log_folder) / algo
    base.mkdir(parents=True, exist_ok=True)
    ids = [int(p.name.rsplit("_", 1)[1]) for p in base.glob(f"{env_name}_*") if p.name.rsplit("_", 1)[1].isdigit()]
    next_id = max(ids, default=0) + 1
    while True:  # runs started together race for the same id: mkdir decides, the loser takes the next one
        run_dir = base / f"{env_name}_{next_id}"
        try:
            run_dir.mkdir()
        except FileExistsError:
            next_id += 1
            continue
        return run_dir


def package_versions() -> dict[str, str]:
    versions = {"python": sys.version.split()[0]}
    for name in VERSION_PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def train(
    algo: str = "recurrent_ppo",
    env: str = "R5H20",
    *,
    config_file: str | None = None,
    n_timesteps: int | None = None,
    seed: int | None = None,
    hyperparams: Mapping[str, Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    trained_agent: str | None = None,
    eval_freq: int = 0,
    eval_episodes: int = 20,
    eval_seed: int = EVAL_SEED,
    save_freq: int = 0,
    log_folder: str = "logs",
    tensorboard: bool | str = False,
    progress: bool = False,
    num_cpus: int = 0,
    num_threads: int = 0,
    rollout_threads: int = 0,
    update_workers: int = 0,
    time_limit: float | str | None = None,
    stop_at: int | None = None,
    device: str = "auto",
    verbose: int = 1,
    track: Mapping[str, Any] | None = None,
    argv: list[str] | None = None,
    trust_run: bool = False,
) -> Path:
    """Train as ``sb3-multisoc train`` does and return the run directory.

    The steps, each a function of this module: read the run's spec (:func:`_read_spec`: a new run from the zoo
    entry and the overrides, or a continued run from its directory), make the env (:func:`_make_env`), the model
    (:func:`_make_model`) and the callbacks (:func:`_make_callbacks`), learn (:func:`_learn`), save (:func:`_save`).

    :param algo: zoo algorithm name (``recurrent_ppo``)
    :param env: env id or entry name of the YAML file
    :param config_file: YAML file (default ``zoo_configs/<algo>.yml``)
    :param n_timesteps: agent-steps budget (overrides the file; when continuing a run, its new total budget)
    :param seed: random seed
    :param hyperparams: overrides of the file's hyperparameters (``-params``)
    :param env_kwargs: overrides of the env config (``--env-kwargs``)
    :param trained_agent: ``-i``: a ``.zip`` to start from (a new run, ``n_timesteps`` more agent-steps), or the
        directory of a run stopped by ``time_limit``/``stop_at`` to continue it in place, exactly where it
        stopped (its ``config.yml`` and ``args.yml`` give the settings)
    :param eval_freq: agent-steps between evaluations (0: none)
    :param eval_episodes: episodes per evaluation
    :param eval_seed: seed of the periodic evaluations' first episode (episode ``k`` uses ``eval_seed + k``); the
        default, :data:`EVAL_SEED`, is disjoint from the test sets of the docs (seeds 1000 and 100000 and the
        1000 episodes after each), so that the best checkpoint is chosen on validation episodes only
    :param save_freq: agent-steps between checkpoints (0: none)
    :param log_folder: root of the run directories
    :param tensorboard: also log to TensorBoard: True in the run directory, a folder (rl-baselines3-zoo's ``-tb DIR``)
        in ``<DIR>/<run directory name>``
    :param progress: show a progress bar
    :param num_cpus: worker processes for the simulator copies
    :param num_threads: torch intra-op threads (0: leave torch's default); with ``rollout_threads``, those of
        the PPO updates only (``benchmarks/train_throughput.py`` compares settings)
    :param rollout_threads: torch intra-op threads while collecting rollouts, ``num_threads`` (or torch's
        default) during the PPO updates (:class:`~sb3_multisoc.run.callbacks.TorchThreadsCallback`); 0: one count
        for both (docs/benchmarks.md measures the settings)
    :param update_workers: worker processes that evaluate a share of every PPO minibatch
        (:class:`~sb3_multisoc.policies.parallel.ParallelUpdateCallback`; graph policies only; CPU only); 0: none
    :param time_limit: wall-clock limit of this process (seconds, or a duration such as ``"2h30m"``): before it,
        at a rollout boundary, the run saves its resumable state to ``<run>/resume/`` and returns
        (:class:`~sb3_multisoc.run.resume.StopCallback`); ``-i <run>`` continues it
    :param stop_at: stop the same way at the first rollout boundary at or after this many agent-steps
    :param device: ``auto`` (``cuda`` when available), ``cpu``, ``cuda`` or ``cuda:N``. On a GPU the policy runs
        its PyTorch formulation (the numba kernels are CPU-only); update workers need the CPU. A resumed run
        is bit-exact on the CPU (CUDA's generators are not saved)
    :param verbose: verbosity
    :param track: log to Weights & Biases (rl-baselines3-zoo's ``--track``): ``{"project": ..., "entity": ...,
        "tags": [...]}`` (each optional; :mod:`sb3_multisoc.run.tracking`), or None
    :param argv: the command line, for ``args.yml``/``command.txt``
    :param trust_run: ``--trust-run``: the run directory that ``trained_agent`` continues is trusted, so the dotted
        paths of its ``config.yml`` (callbacks, ``policy_kwargs`` classes) may name any class, as a ``-conf`` file's
        do. Without it a run directory is data: they may only name classes of SB3, sb3-contrib and this project
        (:func:`~sb3_multisoc.run.spec.untrusted`)
    """
    settings = RunSettings(seed=seed, eval_freq=eval_freq, eval_episodes=eval_episodes, eval_seed=eval_seed,
                           save_freq=save_freq, num_cpus=num_cpus, num_threads=num_threads,
                           rollout_threads=rollout_threads, update_workers=update_workers, stop_at=stop_at)
    time_limit_s = None if time_limit is None else parse_duration(time_limit)
    track = check_track(track)
    options = TrainOptions(algo=algo, settings=settings, device=resolve_device(device), verbose=verbose,
                           tensorboard=tensorboard, progress=progress, time_limit_s=time_limit_s, track=track)
    if update_workers and options.device != "cpu":
        raise ValueError(f"update_workers={update_workers} shares the update with CPU processes; "
                         f"device={options.device!r} needs update_workers=0")
    continued = trained_agent is not None and Path(trained_agent).is_dir()
    if not continued:  # before any work: a log folder under a plain file fails here, not after the checks
        check_output_dir(log_folder, "-f/--log-folder")
    if isinstance(tensorboard, str):
        check_output_dir(tensorboard, "-tb")
    source = None if trust_run or not continued else _config_of(Path(str(trained_agent)))
    with untrusted(source) if source is not None else contextlib.nullcontext():
        spec = _read_spec(options, env, config_file=config_file, hyperparams=hyperparams, env_kwargs=env_kwargs,
                          n_timesteps=n_timesteps, trained_agent=trained_agent, argv=argv, log_folder=log_folder)
        if num_threads:
            th.set_num_threads(num_threads)
        venv = None
        try:
            venv = _make_env(spec)
            model = _make_model(spec, venv)
            stop, callbacks = _make_callbacks(spec, model, venv)
        except (ValueError, TypeError):
            if venv is not None:
                venv.close()
            if not spec.continued:  # a run that never started leaves no directory behind
                shutil.rmtree(spec.run_dir, ignore_errors=True)
            raise
    with _tracking(spec, model):
        if not _learn(spec, model, venv, callbacks, stop):
            return spec.run_dir  # stopped at a rollout boundary, with its resumable state
        _save(spec, model, venv)
    return spec.run_dir


@dataclass(frozen=True, kw_only=True)
class TrainOptions:
    """What :func:`train` was asked for, once checked: the algorithm, the run's infrastructure and this process's
    options. The run's spec carries it through every step; nothing is read back from the run directory.

    :param algo: zoo algorithm name (a continued run's own, from its ``args.yml``)
    :param settings: the run's infrastructure (seed, evaluations, checkpoints, threads, ``stop_at``)
    :param device: the torch device, resolved (``cpu``, ``cuda``, ``cuda:N``)
    :param verbose: verbosity
    :param tensorboard: log to TensorBoard: False, True (the run directory) or a folder
    :param progress: show a progress bar
    :param time_limit_s: wall-clock limit of this process [s], or None
    :param track: Weights & Biases options (checked), or None
    """

    algo: str
    settings: RunSettings
    device: str = "cpu"
    verbose: int = 1
    tensorboard: bool | str = False
    progress: bool = False
    time_limit_s: float | None = None
    track: Mapping[str, Any] | None = None


#: the settings of :class:`~sb3_multisoc.run.spec.RunSettings` that a continued run keeps from its ``args.yml`` (the
#: others are the continuing process's: its workers, threads and ``stop_at``)
KEPT_SETTINGS = ("seed", "eval_freq", "eval_episodes", "eval_seed", "save_freq")
#: the settings of :class:`~sb3_multisoc.run.spec.RunSettings` that ``args.yml`` does not record (this process's)
UNRECORDED_SETTINGS = ("stop_at",)


@dataclass(frozen=True, kw_only=True)
class _RunSpec:
    """What a run is, once read: a new run from the zoo entry and the overrides, or a continued run from its
    directory (whose ``config.yml`` and ``args.yml`` give the settings)."""

    run_dir: Path
    env_id: str
    #: the entry's hyperparameters, overrides applied (``config.yml`` without ``run_callbacks``)
    params: dict[str, Any]
    #: train's options; for a continued run, its algorithm and :data:`KEPT_SETTINGS` are those of ``args.yml``
    options: TrainOptions
    #: the run's total budget [agent-steps]
    total: int
    #: ``-i``: the model a new run starts from (None: a new model), or None for a continued run
    trained_agent: str | None
    #: the ``resume`` folder of a continued run, else None
    resume: Path | None = None

    @property
    def settings(self) -> RunSettings:
        return self.options.settings

    @property
    def continued(self) -> bool:
        return self.resume is not None

    @property
    def train_env_kwargs(self) -> dict[str, Any]:
        return merge_env_kwargs(self.params["env_kwargs"], self.params.get("train_env_kwargs"))


def _read_spec(options: TrainOptions, env: str, *, config_file: str | None, hyperparams: Mapping[str, Any] | None,
               env_kwargs: Mapping[str, Any] | None, n_timesteps: int | None, trained_agent: str | None,
               argv: list[str] | None, log_folder: str) -> _RunSpec:
    """Step 1: the run's settings, checked; a new run's directory and its files (nothing is written before every
    check passed)."""
    if trained_agent is not None and Path(trained_agent).is_dir():
        run_dir, resume, env_id, params, saved = _continued_run(
            Path(trained_agent), config_file=config_file, hyperparams=hyperparams, env_kwargs=env_kwargs)
        options = dataclasses.replace(options, algo=saved["algo"], settings=dataclasses.replace(
            options.settings, **{key: saved[key] for key in KEPT_SETTINGS}))
        if n_timesteps is not None:
            params["n_timesteps"] = n_timesteps
        check_run_size(options.algo, env_id, params, where=str(run_dir / "config.yml"))
        with open(run_dir / "command.txt", "a") as handle:
            handle.write(shlex.join(["sb3-multisoc", *(argv or [])]) + "\n")
        return _RunSpec(run_dir=run_dir, env_id=env_id, params=params, options=options,
                        total=int(float(params.get("n_timesteps", 1e6))), trained_agent=None, resume=resume)
    algo = options.algo
    env_id, params = run_params(algo, env, config_file, hyperparams, env_kwargs, n_timesteps)
    total = int(float(params.get("n_timesteps", 1e6)))
    _check_schedule_callback(algo, params)
    # fail on bad env kwargs before anything is written
    make_config(env_id, **params["env_kwargs"])
    check_run_size(algo, env_id, params, where="the run")
    if trained_agent is not None and not Path(trained_agent).is_file():
        raise ValueError(f"-i {trained_agent!r}: no such model file or run directory")
    if trained_agent is not None:  # a damaged file fails here, before the run directory is made
        try:
            check_model_file(trained_agent)
        except ValueError as error:
            raise ValueError(f"-i {trained_agent!r}: {error}") from None
        params["policy_kwargs"] = _network_of(algo, params, hyperparams, trained_agent)
    run_dir = next_run_dir(Path(log_folder), algo, env.replace("/", "_"))
    recorded = {key: value for key, value in dataclasses.asdict(options.settings).items()
                if key not in UNRECORDED_SETTINGS}
    write_run_files(run_dir, params, argv, {
        "algo": algo, "env": env, "env_id": env_id, "config_file": config_file, "n_timesteps": total,
        "trained_agent": trained_agent, "tensorboard": options.tensorboard, **recorded,
    })
    if options.settings.eval_freq == 0:
        print("note: no --eval-freq, so this run has no periodic evaluation and no best_model.zip", file=sys.stderr)
    return _RunSpec(run_dir=run_dir, env_id=env_id, params=params, options=options, total=total,
                    trained_agent=trained_agent)


_UNSET = object()


def _network_of(algo: str, params: Mapping[str, Any], hyperparams: Mapping[str, Any] | None,
                trained_agent: str) -> dict[str, Any]:
    """The ``policy_kwargs`` that a run from ``-i model.zip`` trains with: the model's, which ``config.yml`` then
    records. A ``-params policy_kwargs`` value that the model's network contradicts is refused (it would be
    ignored); where only the entry's differ, a note says so.
    """
    from .safe_load import read_zip_data

    saved = dict(read_zip_data(trained_agent).get("policy_kwargs") or {})
    explicit: dict[str, Any] = {}
    for key, value in (hyperparams or {}).items():
        if key == "policy_kwargs" and isinstance(value, Mapping):
            explicit.update(value)
        elif key.startswith("policy_kwargs."):
            explicit[key.split(".", 1)[1]] = value
    policy = policy_class(algo, params.get("policy", "MultiSocPolicy"))

    def model_value(path: str) -> Any:
        head, *rest = path.split(".")
        value = saved.get(head, _UNSET)
        if value is _UNSET:  # not saved: the policy's default
            for cls in getattr(policy, "__mro__", ()):
                parameter = inspect.signature(cls.__init__).parameters.get(head) if "__init__" in vars(cls) else None
                if parameter is not None and parameter.default is not inspect.Parameter.empty:
                    value = parameter.default
                    break
        for part in rest:
            value = value.get(part, _UNSET) if isinstance(value, Mapping) else _UNSET
        return value

    for path, value in explicit.items():
        if not isinstance(value, Mapping) and model_value(path) != value:
            shown = model_value(path)
            raise ValueError(f"-params policy_kwargs.{path}={value!r} is not allowed with -i {trained_agent!r}: a run "
                             f"from a model trains that model's network, whose {path} is "
                             f"{'not set' if shown is _UNSET else repr(shown)}; drop it, or train a new model "
                             "without -i")
    differ = sorted(key for key, value in (params.get("policy_kwargs") or {}).items()
                    if key not in explicit and not isinstance(value, Mapping) and model_value(key) != value)
    if differ:
        entry = params["policy_kwargs"]
        shown = ", ".join(f"{key}={entry[key]!r}" for key in differ)
        print(f"note: -i {trained_agent} trains its own network; the entry's policy_kwargs {shown} differ from it "
              "and are not used", file=sys.stderr)
    return saved


def check_run_size(algo: str, env_id: str, params: Mapping[str, Any], where: str) -> None:
    """The training env's config is valid, and the run fits in this machine's memory (its vec env and rollout
    buffer, :func:`~sb3_multisoc.run.spec.check_memory`), before anything is allocated or written."""
    try:
        config = make_config(env_id, **merge_env_kwargs(params.get("env_kwargs") or {},
                                                          params.get("train_env_kwargs")))
    except TypeError as error:
        raise ValueError(f"{where}: env_kwargs: {error}") from None
    n_steps = params.get("n_steps")
    if n_steps is None:  # the algorithm's default
        n_steps = inspect.signature(algo_class(algo).__init__).parameters["n_steps"].default
    check_memory(config, n_copies=int(params.get("n_envs") or 1), n_steps=int(n_steps),
                 what=f"{where} (n_envs={params.get('n_envs') or 1}, n_steps={n_steps}, {env_id})")


def _make_env(spec: _RunSpec) -> Any:
    """Step 2: the training vec env (the copies, VecNormalize with the statistics the run starts from)."""
    venv = make_vec_env(spec.env_id, n_copies=int(spec.params.get("n_envs", 1)), num_cpus=spec.settings.num_cpus,
                        seed=spec.settings.seed, **check_vec_env_kwargs(spec.params.get("vec_env_kwargs")),
                        **spec.train_env_kwargs)
    return with_normalization(venv, spec.params.get("normalize", False), _start_model(spec))


def _start_model(spec: _RunSpec) -> str | None:
    return str(spec.resume / "model.zip") if spec.resume is not None else spec.trained_agent


def _make_model(spec: _RunSpec, venv: Any) -> Any:
    """Step 3: the model (new, loaded from ``-i``, or continued with its resumable state) and its logger."""
    options = spec.options
    tensorboard = options.tensorboard
    model = build_model(options.algo, None if spec.continued else spec.params, venv, _start_model(spec),
                        seed=None if spec.continued else spec.settings.seed, verbose=options.verbose,
                        tensorboard_log=str(spec.run_dir) if tensorboard else None, device=options.device)
    if spec.resume is not None:
        load_resume_state(model, spec.resume)
    formats = ["stdout", "csv"] + (["tensorboard"] if tensorboard else [])
    tensorboard_dir = Path(tensorboard) / spec.run_dir.name if isinstance(tensorboard, str) else spec.run_dir
    model.set_logger(_logger(spec.run_dir, formats if options.verbose else [f for f in formats if f != "stdout"],
                             tensorboard_dir))
    return model


def _make_callbacks(spec: _RunSpec, model: Any, venv: Any) -> tuple[StopCallback | None, list[BaseCallback]]:
    """Step 4: the run's callbacks (the entry's and train's infrastructure), recorded in ``config.yml``."""
    stop = None
    time_limit_s, stop_at = spec.options.time_limit_s, spec.settings.stop_at
    if time_limit_s is not None or stop_at is not None:
        check_resumable(venv)
    if _resumable(venv):
        # also without a limit: SIGTERM and Ctrl-C then stop the run at a rollout boundary, resumable exactly;
        # the time limit counts from the start of the process, as a scheduler's does
        stop = StopCallback(spec.run_dir, time_limit=time_limit_s, stop_at=stop_at, verbose=spec.options.verbose,
                            started=time.monotonic() - _process_age())
    callbacks, record = _run_callbacks(model, spec.params, spec.run_dir, spec.env_id, stop=stop,
                                       settings=spec.settings, verbose=spec.options.verbose)
    # config.yml describes the whole run: the callbacks train adds (which also install the rollout buffer) too
    atomic_write_text(spec.run_dir / "config.yml",
                      yaml.safe_dump(plain({**spec.params, "run_callbacks": record}), sort_keys=True))
    return stop, callbacks


@contextlib.contextmanager
def _tracking(spec: _RunSpec, model: Any) -> Iterator[None]:
    """Around steps 5 and 6: the run's Weights & Biases run, fed by the model's logger (``--track``)."""
    if spec.options.track is None:
        yield
        return
    tracked = start_run(spec.run_dir, spec.options.track, {**spec.params, "env_id": spec.env_id,
                                                           "seed": spec.settings.seed, "n_timesteps": spec.total})
    model.logger.output_formats.append(WandbOutputFormat(tracked))
    try:
        yield
    finally:
        tracked.finish()


def _learn(spec: _RunSpec, model: Any, venv: Any, callbacks: list[BaseCallback], stop: StopCallback | None) -> bool:
    """Step 5: learn to the budget; False when the run stopped at a rollout boundary with its resumable state."""
    # a continued run (like a resumed model) keeps its step count, and learn() counts its budget on top of it
    remaining = spec.total - model.num_timesteps if spec.continued else spec.total
    if spec.continued and remaining <= 0:
        print(f"the run is complete at {model.num_timesteps} agent-steps (its budget: {spec.total}); train it further "
              f"with: sb3-multisoc train -i {spec.run_dir} -n TOTAL", file=sys.stderr)
    try:
        # SIGTERM and Ctrl-C stop at the next rollout boundary (a second one at once); outside this block a
        # signal acts as usual (the saves below are atomic, so even a kill during them leaves complete files)
        with graceful_signals(stop):
            if remaining > 0:
                model.learn(total_timesteps=remaining, callback=CallbackList(callbacks),
                            progress_bar=spec.options.progress,
                            reset_num_timesteps=spec.trained_agent is None and not spec.continued)
    except KeyboardInterrupt:
        path = atomic_save(model, spec.run_dir / "interrupted.zip")
        save_normalization(venv, spec.run_dir / "vecnormalize.pkl")
        print(f"interrupted at {model.num_timesteps} agent-steps; saved {path} (resume with -i {path})")
        venv.close()
        raise
    if stop is not None and stop.stopped:
        venv.close()
        why = f" ({stop.requested})" if stop.requested else ""
        print(f"stopped{why} at {stop.saved_at} of {spec.total} agent-steps; continue with: "
              f"sb3-multisoc train -i {spec.run_dir}")
        return False
    return True


def _save(spec: _RunSpec, model: Any, venv: Any) -> None:
    """Step 6: the final model and its statistics, and the resumable state at its end, so that ``train -i RUN -n
    TOTAL`` trains it further exactly as a run to ``TOTAL`` would have gone on (between an update and the next
    rollout, where a stop saves it)."""
    final_path = spec.run_dir / f"{spec.env_id}.zip"
    atomic_save(model, final_path)
    save_normalization(venv, spec.run_dir / "vecnormalize.pkl")
    if _resumable(venv):
        save_resume_state(model, spec.run_dir)
    elif (spec.run_dir / RESUME_DIR).exists():  # a state this run cannot renew would be a stale one
        shutil.rmtree(spec.run_dir / RESUME_DIR)
    venv.close()
    if spec.options.verbose:
        print(f"saved {final_path}")


def _resumable(venv: Any) -> bool:
    """Whether the resumable state of ``venv`` can be saved (see :func:`~sb3_multisoc.run.resume.check_resumable`)."""
    return accepts(check_resumable, venv)


def run_params(
    algo: str, env: str, config_file: str | None, hyperparams: Mapping[str, Any] | None,
    env_kwargs: Mapping[str, Any] | None, n_timesteps: int | None,
) -> tuple[str, dict[str, Any]]:
    """The entry's hyperparameters with the command line's overrides, checked.

    :param algo: zoo algorithm name
    :param env: env id or entry name
    :param config_file: the YAML file (None: the shipped one)
    :param hyperparams: ``-params`` overrides
    :param env_kwargs: ``--env-kwargs`` overrides
    :param n_timesteps: the budget, if given
    :return: ``(env_id, hyperparams)``
    """
    env_id, params = load_hyperparams(algo, env, config_file)
    overrides = dict(hyperparams or {})
    validate_keys(algo, overrides, where="-params")
    params = apply_overrides(params, overrides, where="-params")  # policy_kwargs.n_head:2 keeps the others
    if n_timesteps is not None:
        params["n_timesteps"] = n_timesteps
    params["env_kwargs"] = apply_overrides(params.get("env_kwargs") or {}, env_kwargs or {}, where="--env-kwargs")
    checked = validate_keys(algo, params, where="the run's hyperparameters")
    check_policy_kwargs(algo, checked.policy or "MultiSocPolicy", checked.policy_kwargs,
                        where="the run's policy_kwargs")
    return env_id, params


def write_run_files(run_dir: Path, params: Mapping[str, Any], argv: list[str] | None,
                    args: Mapping[str, Any]) -> None:
    """A new run directory's ``config.yml`` (``params``), ``args.yml`` (``args``), ``command.txt`` and
    ``versions.yml``, each written atomically."""
    atomic_write_text(run_dir / "config.yml", yaml.safe_dump(plain(params), sort_keys=True))
    atomic_write_text(run_dir / "args.yml", yaml.safe_dump(plain(args)))
    atomic_write_text(run_dir / "command.txt", shlex.join(["sb3-multisoc", *(argv or [])]) + "\n")
    atomic_write_text(run_dir / "versions.yml", yaml.safe_dump(package_versions()))


def _config_of(path: Path) -> str:
    """The ``config.yml`` of the run directory that ``-i path`` continues (for the messages about its paths)."""
    resume = resume_dir(path)
    return str((resume.parent if resume is not None else path) / "config.yml")


def _saved_args(path: Path) -> dict[str, Any]:
    """A run directory's ``args.yml``, checked: the algorithm, the env id and the settings the run continues with."""
    saved = read_data_file(path, "the run's args.yml")
    if not isinstance(saved, Mapping):
        raise ValueError(f"{path}: the run's arguments must be a mapping, not {type(saved).__name__}")
    saved = dict(saved)
    for key in ("algo", "env_id", "eval_freq", "eval_episodes", "save_freq"):
        if key not in saved:
            raise ValueError(f"{path}: the run's arguments have no {key!r} (a run directory written by train has)")
    if saved["algo"] not in ALGOS:
        raise ValueError(f"{path}: algo={saved['algo']!r} is not one of {sorted(ALGOS)}")
    env_id = saved["env_id"]
    if not (isinstance(env_id, str) and is_env_id(env_id)):
        raise ValueError(f"{path}: env_id={env_id!r} is not an env id such as R5H20")
    saved.setdefault("seed", None)
    saved.setdefault("eval_seed", LEGACY_EVAL_SEED)  # runs started before --eval-seed evaluated on seed 1000
    try:
        RunSettings(**{key: saved[key] for key in KEPT_SETTINGS})
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
    return saved


def _continued_run(
    path: Path, *, config_file: str | None, hyperparams: Mapping[str, Any] | None,
    env_kwargs: Mapping[str, Any] | None,
) -> tuple[Path, Path, str, dict[str, Any], dict[str, Any]]:
    """What ``-i <run directory>`` continues: ``(run_dir, resume folder, env id, params, saved args)``."""
    resume = resume_dir(path)
    if resume is None:
        raise ValueError(f"-i {str(path)!r}: no resumable state in it (resume/model.zip and resume/state.json, "
                         "written by --time-limit or --stop-at); -i also takes a model .zip")
    refuse_pickled_state(resume)  # before anything is built: -i never unpickles (sb3-multisoc migrate does)
    run_dir = resume.parent
    for name, value in (("-conf", config_file), ("-params", hyperparams), ("--env-kwargs", env_kwargs)):
        if value:
            raise ValueError(f"{name} cannot change a run that -i {str(path)!r} continues: its settings are in "
                             f"{run_dir / 'config.yml'}")
    for name in ("config.yml", "args.yml"):
        if not (run_dir / name).is_file():
            raise ValueError(f"-i {str(path)!r}: {run_dir / name} is missing")
    # the run directory's files are data: safe YAML, checked as a new run's entry is (its dotted paths only within
    # train's untrusted() unless --trust-run)
    saved = _saved_args(run_dir / "args.yml")
    params = read_data_file(run_dir / "config.yml", "the run's config.yml")
    where = str(run_dir / "config.yml")
    if not isinstance(params, Mapping):
        raise ValueError(f"{where}: the run's hyperparameters must be a mapping, not {type(params).__name__}")
    params = dict(params)
    checked = validate_keys(saved["algo"], params, where=where)
    check_policy_kwargs(saved["algo"], checked.policy or "MultiSocPolicy", checked.policy_kwargs,
                        where=f"{where}: policy_kwargs")
    params["env_kwargs"] = dict(params.get("env_kwargs") or {})
    return run_dir, resume, saved["env_id"], _with_schedule_callback(saved["algo"], params), saved


def _needs_schedule_callback(algo: str, params: Mapping[str, Any]) -> bool:
    """Whether the entry's policy anneals a Gumbel temperature and its callbacks do not apply it."""
    cls = policy_class(algo, params.get("policy", "MultiSocPolicy"))
    if not (isinstance(cls, type) and issubclass(cls, MultiSocPolicy)):
        return False
    return not any(isinstance(c, type) and issubclass(c, GumbelTemperatureCallback)
                   for c in _callback_classes(params.get("callback")))


def _callback_classes(entry: Any) -> list[Any]:
    return [resolve(item if isinstance(item, str) else next(iter(item)), kind="callback", key="callback")
            for item in callback_items(entry)]


def _check_schedule_callback(algo: str, params: Mapping[str, Any]) -> None:
    """A MultiSoc policy's temperature schedule runs only with its callback, which the entry must list (train
    adds no callback that shapes learning)."""
    if _needs_schedule_callback(algo, params):
        path = f"{GumbelTemperatureCallback.__module__}.{GumbelTemperatureCallback.__qualname__}"
        raise ValueError(f"policy={params.get('policy', 'MultiSocPolicy')!r} anneals its Edge-Selector's temperature "
                         f"(policy_kwargs.gumbel_schedule), which needs the callback {path}; the entry's callback "
                         f"is {params.get('callback')!r}: add {path!r} to its callback list")


def _with_schedule_callback(algo: str, params: dict[str, Any]) -> dict[str, Any]:
    """A run written before entries listed the temperature schedule's callback (train added it, after the
    entry's callbacks) continues with it in the same place."""
    if not _needs_schedule_callback(algo, params):
        return params
    path = f"{GumbelTemperatureCallback.__module__}.{GumbelTemperatureCallback.__qualname__}"
    return {**params, "callback": [*callback_items(params.get("callback")), path]}


def with_normalization(venv: Any, normalize: Any, start_model: str | None) -> Any:
    """VecNormalize as the entry asks, with the statistics saved beside ``start_model`` if there are any.

    :param venv: the vec env
    :param normalize: the entry's ``normalize`` (a bool or VecNormalize's keywords)
    :param start_model: the ``.zip`` the run starts from, or None
    """
    if not normalize:
        return venv
    norm_kwargs = dict(normalize) if isinstance(normalize, Mapping) else {}
    if start_model and normalization_path(start_model).exists():
        from .safe_load import load_vec_normalize

        return load_vec_normalize(normalization_path(start_model), venv)  # as data, not a pickle that runs
    return make_vec_normalize(venv, **norm_kwargs)


def build_model(algo: str, params: Mapping[str, Any] | None, venv: Any, start_model: str | None, *, seed: int | None,
                verbose: int, tensorboard_log: str | None, device: str = "cpu") -> Any:
    """A new model from the hyperparameters, or ``start_model`` loaded onto ``venv``.

    A model loaded for a new run (``-i model.zip``) trains with the entry's hyperparameters, as in the zoo:
    only its network (``policy_kwargs``) comes from the file. One continued from its resumable state keeps
    everything it was saved with (``params`` is None).
    """
    cls = algo_class(algo)
    if start_model:
        overrides = {} if params is None else {k: v for k, v in model_kwargs(params).items()
                                               if k not in ("policy_kwargs", "seed", "verbose", "device")}
        from .safe_load import load_sb3_zip, run_schedules

        # as data, not cloudpickle; a schedule saved as code is the run's (config.yml) or the entry's (overrides)
        model = load_sb3_zip(cls, start_model, fallbacks=run_schedules(start_model), env=venv, device=device,
                             tensorboard_log=tensorboard_log, **overrides)
        if seed is not None:
            model.set_random_seed(seed)
        return model
    assert params is not None
    kwargs = model_kwargs(params)
    policy = params.get("policy", "MultiSocPolicy")
    graph_policy = policy_class(algo, policy)
    if isinstance(graph_policy, type) and issubclass(graph_policy, RecurrentGraphPolicy):
        # the saved model then records its sizes, not just a preset's name (see explicit_sizes)
        kwargs["policy_kwargs"] = graph_policy.explicit_sizes(kwargs.get("policy_kwargs"))
    return cls(policy, venv, seed=seed, verbose=verbose, device=device, tensorboard_log=tensorboard_log, **kwargs)


def _run_callbacks(
    model: Any, params: Mapping[str, Any], run_dir: Path, env_id: str, *, stop: StopCallback | None,
    settings: RunSettings, verbose: int,
) -> tuple[list[BaseCallback], list[Any]]:
    """The entry's callbacks, then the infrastructure that ``train`` adds, in the order they must run: faster
    equivalents of SB3's own steps (batched minibatch sequences, batched time-limit bootstraps), threads, update
    workers, checkpoints, evaluations and the stop. Everything that shapes learning is the entry's.

    :return: ``(callbacks, record)``: the callbacks, and each one in the zoo's ``callback`` syntax
        (``"module.Class"`` or ``{"module.Class": kwargs}``) for the run's ``config.yml``
    """
    entry = params.get("callback")
    callbacks = build_callbacks(entry)
    record: list[Any] = callback_items(entry)
    rollout_threads, num_threads, update_workers = settings.rollout_threads, settings.num_threads, \
        settings.update_workers
    save_freq, eval_freq, eval_episodes, eval_seed = settings.save_freq, settings.eval_freq, \
        settings.eval_episodes, settings.eval_seed

    def add(callback: BaseCallback, **kwargs: Any) -> None:
        callbacks.append(callback)
        name = f"{type(callback).__module__}.{type(callback).__qualname__}"
        record.append({name: kwargs} if kwargs else name)

    if isinstance(model.rollout_buffer, RecurrentDictRolloutBuffer):
        add(BatchedSequencesCallback())  # the same minibatches, built faster
    if rollout_threads:
        update_threads = num_threads or th.get_num_threads()
        add(TorchThreadsCallback(rollout_threads, update_threads), rollout_threads=rollout_threads,
            update_threads=update_threads)
    if update_workers:
        if not isinstance(model.policy, RecurrentGraphPolicy):
            raise ValueError(f"update_workers={update_workers} needs a graph policy (MultiSocPolicy or "
                             f"AttnGraphPolicy), not {type(model.policy).__name__}")
        add(ParallelUpdateCallback(update_workers), n_workers=update_workers)
    if save_freq > 0:
        add(CheckpointCallback(save_freq, run_dir / "checkpoints", verbose=verbose, stop=stop), save_freq=save_freq,
            save_dir="checkpoints")
    if eval_freq > 0:
        shield = {key: value for key, value in (params.get("vec_env_kwargs") or {}).items()
                  if key in ("shield", "shield_responsibility") and value is not None}
        add(PaperEvalCallback(eval_freq, env_id, params["env_kwargs"], eval_episodes, eval_seed, run_dir,
                              verbose=verbose, stop=stop, **shield),
            eval_freq=eval_freq, env_id=env_id, n_episodes=eval_episodes, seed=eval_seed, **shield)
    if stop is not None and (stop.time_limit is not None or stop.stop_at is not None):
        add(stop, time_limit_s=stop.time_limit, stop_at=stop.stop_at)
    elif stop is not None:  # only the signals' stop: infrastructure that does not shape the run, so not recorded
        callbacks.append(stop)
    # last: it hands the step's time-limit terminal observations over once their values are in the rewards
    add(TimeLimitBootstrapCallback())
    return callbacks, record


class AppendingCSVOutputFormat(CSVOutputFormat):
    """SB3's CSV log, continued: an existing ``progress.csv`` keeps its rows and header, and new rows follow.

    Relies on ``CSVOutputFormat``'s attributes ``file``, ``keys``, ``separator`` and ``quotechar`` (SB3 2.x;
    ``tests/test_resume.py`` checks them).
    """

    def __init__(self, filename: str) -> None:
        path = Path(filename)
        if not path.is_file() or path.stat().st_size == 0:
            super().__init__(filename)
            return
        self.file = open(filename, "r+")
        header = self.file.readline().rstrip("\n")
        self.keys = header.split(",") if header else []
        self.file.seek(0, 2)
        self.separator = ","
        self.quotechar = '"'


def _logger(run_dir: Path, formats: list[str], tensorboard_dir: Path | None = None) -> Logger:
    """SB3's logger for ``formats``, whose CSV output appends to an existing ``progress.csv`` (TensorBoard events in
    ``tensorboard_dir``, default the run directory)."""
    from stable_baselines3.common.logger import make_output_format

    logger = configure(str(run_dir), [f for f in formats if f not in ("csv", "tensorboard")])
    if "tensorboard" in formats:
        logger.output_formats.append(make_output_format("tensorboard", str(tensorboard_dir or run_dir)))
    if "csv" in formats:
        logger.output_formats.append(AppendingCSVOutputFormat(str(run_dir / "progress.csv")))
    return logger


def merge_env_kwargs(base: Mapping[str, Any], extra: Mapping[str, Any] | None) -> dict[str, Any]:
    """``base`` with ``extra`` merged over it (:func:`~sb3_multisoc.run.spec.apply_overrides`: ``reward:
    {goal_reward: 10}`` keeps the other ``reward`` overrides of ``base``).

    :param base: env config overrides (``env_kwargs``)
    :param extra: overrides on top (``train_env_kwargs``), or None
    """
    if extra is None:
        return dict(base)
    if not isinstance(extra, Mapping):
        raise ValueError(f"train_env_kwargs={extra!r} must be a mapping of env config overrides")
    return apply_overrides(base, extra, where="train_env_kwargs")


def plain(value: Any) -> Any:
    """YAML-safe copy (callables by name, numpy scalars as Python numbers)."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if callable(value):
        return getattr(value, "__name__", repr(value))
    return value


# the names before they were public (sb3_multisoc.run.imitation imports them)
_build_model, _check_run_size, _normalized = build_model, check_run_size, with_normalization
_plain, _run_params, _write_run_files = plain, run_params, write_run_files
