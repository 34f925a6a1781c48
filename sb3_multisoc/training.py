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
import importlib.metadata
import math
import shlex
import signal
import sys
import threading
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure

from multicrowdnav import make_config

from .buffers import BatchedSequencesCallback
from .callbacks import GumbelTemperatureCallback, TimeLimitBootstrapCallback, TorchThreadsCallback
from .controllers import ModelController
from .evaluation import METRIC_NAMES, evaluate
from .files import atomic_write, atomic_write_text
from .parallel import ParallelUpdateCallback
from .policies import RecurrentGraphPolicy
from .vec_env import make_vec_env, make_vec_normalize
from .zoo import algo_class, build_callbacks, load_hyperparams, model_kwargs, validate_keys

VERSION_PACKAGES = (
    "sb3-multisoc", "stable_baselines3", "sb3_contrib", "torch", "numpy", "numba", "gymnasium", "pettingzoo",
    "SuperSuit",
)


class TrainingTerminated(KeyboardInterrupt):
    """Raised in the training loop when the process receives SIGTERM (a scheduler's time limit, ``kill``), so
    that it is handled like Ctrl-C: ``interrupted.zip`` is saved and ``-i`` resumes it."""


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """Within the block SIGTERM raises :class:`TrainingTerminated` (main thread only; restored afterwards)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise TrainingTerminated(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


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

    def __init__(self, save_freq: int, save_dir: Path, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.save_freq = int(save_freq)
        self.save_dir = Path(save_dir)
        self._next = 0

    def _init_callback(self) -> None:
        self._next = self.num_timesteps + self.save_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.save_freq * max(1, math.ceil((self.num_timesteps - self._next + 1) / self.save_freq))
            path = atomic_save(self.model, self.save_dir / f"model_{self.num_timesteps}_steps.zip")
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
    ) -> None:
        super().__init__(verbose)
        self.eval_freq = int(eval_freq)
        self.env_id = env_id
        self.env_kwargs = {k: v for k, v in env_kwargs.items() if k != "mode"}
        self.n_episodes = n_episodes
        self.seed = seed
        self.run_dir = Path(run_dir)
        self.best_success = -math.inf
        self._next = 0

    def _init_callback(self) -> None:
        self._next = self.num_timesteps + self.eval_freq
        path = self.run_dir / "evaluations.csv"
        if path.exists():  # resumed run: keep the best so far
            with open(path) as handle:
                rows = list(csv.DictReader(handle))
            if rows:
                self.best_success = max(float(r["success_rate"]) for r in rows)

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next:
            return True
        self._next += self.eval_freq
        normalizer = self.model.get_vec_normalize_env()
        result = evaluate(
            lambda: ModelController(self.model, normalizer=normalizer),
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
    run_dir = base / f"{env_name}_{max(ids, default=0) + 1}"
    run_dir.mkdir()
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
    save_freq: int = 0,
    log_folder: str = "logs",
    tensorboard: bool = False,
    progress: bool = False,
    num_cpus: int = 0,
    num_threads: int = 0,
    rollout_threads: int = 0,
    update_workers: int = 0,
    verbose: int = 1,
    argv: list[str] | None = None,
) -> Path:
    """Train as ``sb3-multisoc train`` does and return the run directory.

    :param algo: zoo algorithm name (``recurrent_ppo``)
    :param env: env id or entry name of the YAML file
    :param config_file: YAML file (default ``zoo_configs/<algo>.yml``)
    :param n_timesteps: agent-steps budget (overrides the file)
    :param seed: random seed
    :param hyperparams: overrides of the file's hyperparameters (``-params``)
    :param env_kwargs: overrides of the env config (``--env-kwargs``)
    :param trained_agent: ``.zip`` to resume from (``-i``)
    :param eval_freq: agent-steps between evaluations (0: none)
    :param eval_episodes: episodes per evaluation
    :param save_freq: agent-steps between checkpoints (0: none)
    :param log_folder: root of the run directories
    :param tensorboard: also log to TensorBoard in the run directory
    :param progress: show a progress bar
    :param num_cpus: worker processes for the simulator copies
    :param num_threads: torch intra-op threads (0: leave torch's default); with ``rollout_threads``, those of
        the PPO updates only (``benchmarks/train_throughput.py`` compares settings)
    :param rollout_threads: torch intra-op threads while collecting rollouts, ``num_threads`` (or torch's
        default) during the PPO updates (:class:`~sb3_multisoc.callbacks.TorchThreadsCallback`); 0: one count
        for both. Without update workers the compact preset trains fastest on 2 cores with
        ``num_threads=2, rollout_threads=1``
    :param update_workers: worker processes that evaluate a share of every PPO minibatch
        (:class:`~sb3_multisoc.parallel.ParallelUpdateCallback`; graph policies only); 0: none. On 2 cores
        ``update_workers=1, num_threads=1`` is the fastest setting for the compact preset
    :param verbose: verbosity
    :param argv: the command line, for ``args.yml``/``command.txt``
    """
    for name, value in (("num_threads", num_threads), ("rollout_threads", rollout_threads),
                        ("update_workers", update_workers)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name}={value!r} must be an integer >= 0 (0: torch's default / none)")
    env_id, params = load_hyperparams(algo, env, config_file)
    overrides = dict(hyperparams or {})
    validate_keys(algo, overrides, where="-params")
    params.update(overrides)
    if n_timesteps is not None:
        params["n_timesteps"] = n_timesteps
    params["env_kwargs"] = {**(params.get("env_kwargs") or {}), **(env_kwargs or {})}
    params["env_kwargs"].setdefault("mode", "respawn")
    make_config(env_id, **params["env_kwargs"])  # fail on bad env kwargs before anything is written
    if trained_agent is not None and not Path(trained_agent).is_file():
        raise ValueError(f"-i {trained_agent!r}: no such model file")
    total = int(float(params.get("n_timesteps", 1e6)))

    run_dir = next_run_dir(Path(log_folder), algo, env.replace("/", "_"))
    atomic_write_text(run_dir / "config.yml", yaml.safe_dump(_plain(params), sort_keys=True))
    atomic_write_text(
        run_dir / "args.yml",
        yaml.safe_dump(_plain({
            "algo": algo, "env": env, "env_id": env_id, "config_file": config_file, "n_timesteps": total,
            "seed": seed, "trained_agent": trained_agent, "eval_freq": eval_freq, "eval_episodes": eval_episodes,
            "save_freq": save_freq, "tensorboard": tensorboard, "num_cpus": num_cpus, "num_threads": num_threads,
            "rollout_threads": rollout_threads, "update_workers": update_workers,
        })),
    )
    atomic_write_text(run_dir / "command.txt", shlex.join(["sb3-multisoc", *(argv or [])]) + "\n")
    atomic_write_text(run_dir / "versions.yml", yaml.safe_dump(package_versions()))

    if num_threads:
        th.set_num_threads(num_threads)
    venv = make_vec_env(env_id, n_copies=int(params.get("n_envs", 1)), num_cpus=num_cpus, seed=seed,
                        **params["env_kwargs"])
    normalize = params.get("normalize", False)
    if normalize:
        norm_kwargs = dict(normalize) if isinstance(normalize, Mapping) else {}
        if trained_agent and (Path(trained_agent).parent / "vecnormalize.pkl").exists():
            from stable_baselines3.common.vec_env import VecNormalize

            venv = VecNormalize.load(str(Path(trained_agent).parent / "vecnormalize.pkl"), venv)
        else:
            venv = make_vec_normalize(venv, **norm_kwargs)

    cls = algo_class(algo)
    kwargs = model_kwargs(params)
    policy = params.get("policy", "MultiSocPolicy")
    policy_class = cls.policy_aliases.get(policy, policy) if isinstance(policy, str) else policy
    if isinstance(policy_class, type) and issubclass(policy_class, RecurrentGraphPolicy):
        # the saved model then records its sizes, not just a preset's name (see explicit_sizes)
        kwargs["policy_kwargs"] = policy_class.explicit_sizes(kwargs.get("policy_kwargs"))
    if trained_agent:
        model = cls.load(trained_agent, env=venv, device="cpu", tensorboard_log=str(run_dir) if tensorboard else None)
        if seed is not None:
            model.set_random_seed(seed)
    else:
        model = cls(policy, venv, seed=seed, verbose=verbose, device="cpu",
                    tensorboard_log=str(run_dir) if tensorboard else None, **kwargs)
    formats = ["stdout", "csv"] + (["tensorboard"] if tensorboard else [])
    model.set_logger(configure(str(run_dir), formats if verbose else [f for f in formats if f != "stdout"]))

    callbacks = build_callbacks(params.get("callback"))
    if hasattr(model.policy, "gumbel_schedule") and not any(
        isinstance(c, GumbelTemperatureCallback) for c in callbacks
    ):
        callbacks.append(GumbelTemperatureCallback())
    if isinstance(model.rollout_buffer, RecurrentDictRolloutBuffer):
        callbacks.append(BatchedSequencesCallback())  # the same minibatches, built faster
    if rollout_threads:
        callbacks.append(TorchThreadsCallback(rollout_threads, num_threads or th.get_num_threads()))
    if update_workers:
        if not isinstance(model.policy, RecurrentGraphPolicy):
            raise ValueError(f"update_workers={update_workers} needs a graph policy (MultiSocPolicy or "
                             f"AttnGraphPolicy), not {type(model.policy).__name__}")
        callbacks.append(ParallelUpdateCallback(update_workers))
    if save_freq > 0:
        callbacks.append(CheckpointCallback(save_freq, run_dir / "checkpoints", verbose=verbose))
    if eval_freq > 0:
        callbacks.append(PaperEvalCallback(eval_freq, env_id, params["env_kwargs"], eval_episodes, 1000, run_dir,
                                           verbose=verbose))
    # last: it hands the step's time-limit terminal observations over once their values are in the rewards
    callbacks.append(TimeLimitBootstrapCallback())
    final_path = run_dir / f"{env_id}.zip"
    try:
        # SIGTERM is handled like Ctrl-C; outside this block a second signal acts as usual (the saves below
        # are atomic, so even a kill during them leaves complete files)
        with _sigterm_interrupts():
            model.learn(total_timesteps=total, callback=CallbackList(callbacks), progress_bar=progress,
                        reset_num_timesteps=trained_agent is None)
    except KeyboardInterrupt:
        path = atomic_save(model, run_dir / "interrupted.zip")
        save_normalization(venv, run_dir / "vecnormalize.pkl")
        print(f"interrupted at {model.num_timesteps} agent-steps; saved {path} (resume with -i {path})")
        venv.close()
        raise
    atomic_save(model, final_path)
    save_normalization(venv, run_dir / "vecnormalize.pkl")
    venv.close()
    if verbose:
        print(f"saved {final_path}")
    return run_dir


def _plain(value: Any) -> Any:
    """YAML-safe copy (callables by name, numpy scalars as Python numbers)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if callable(value):
        return getattr(value, "__name__", repr(value))
    return value
