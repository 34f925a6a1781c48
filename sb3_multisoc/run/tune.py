"""Hyperparameter search with Optuna: ``sb3-multisoc tune`` (docs/tuning.md).

Every trial is one :func:`~sb3_multisoc.run.training.train` run into ``<log-folder>/tune/<study>/trial_<n>/``, with
the trial's sampled hyperparameters as overrides of a zoo entry. The objective is the success rate of the
run's last periodic evaluation (the paper's protocol, ``evaluations.csv``); every evaluation is reported to
Optuna as an intermediate value, and the pruner may stop the run after it (:class:`TrialEvalCallback`).

Search spaces live in ``zoo_configs/<algo>_search.yml``, one per entry of the hyperparameter file (or
``default``); ``--search-space FILE`` replaces that file. Each key is a hyperparameter, dotted for a nested one
(``policy_kwargs.log_std_init``), with a distribution::

    learning_rate: {type: float, low: 1.0e-5, high: 1.0e-3, log: true}
    n_epochs: {type: int, low: 3, high: 10}
    batch_size: {type: categorical, choices: [800, 1600, 3200]}

Several processes, on one machine or many, share a study through ``--storage``: an RDB URL (``sqlite:///x.db``,
``postgresql://...``) or the path of an Optuna journal file. Each process writes the study's reports into its own
``<log-folder>/tune/<study>/``: ``best.yml`` (a zoo entry named after the study), ``trials.csv``, ``summary.md``
and ``history.png``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import socket
import threading
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback

from ..evaluation.controllers import resolve_device
from ..files import atomic_write, atomic_write_text
from .spec import apply_overrides, did_you_mean
from .training import sigterm_interrupts, train
from .zoo import CONFIG_DIR, load_hyperparams, validate_keys

try:
    import optuna
    from optuna.trial import FrozenTrial, TrialState
except ImportError as _error:  # optuna is an optional dependency (the ``tune`` extra)
    raise ImportError("sb3-multisoc tune needs Optuna: pip install 'sb3-multisoc[tune]' (or pip install optuna)"
                      ) from _error

SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "none")
#: the evaluation metric that trials maximise (a column of ``evaluations.csv``)
OBJECTIVE = "success_rate"
#: the keys that each distribution type takes
PARAM_KEYS = {
    "float": ("type", "low", "high", "log", "step"),
    "int": ("type", "low", "high", "log", "step"),
    "categorical": ("type", "choices"),
}
#: entry keys that a search space may not sample, and why
FIXED_KEYS = {
    "n_timesteps": "the budget of every trial is -n/--n-timesteps",
    "env": "a study tunes one entry (--env)",
    "callback": "tune adds its own callback to the entry's",
    "run_callbacks": "it is a record that train writes",
}


# --- search spaces ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Distribution:
    """One hyperparameter's distribution in a search space.

    :param name: the hyperparameter, dotted for a nested key (``policy_kwargs.log_std_init``)
    :param kind: ``float``, ``int`` or ``categorical``
    :param low: lower bound (``float``/``int``)
    :param high: upper bound, included (``float``/``int``)
    :param log: sample on a log scale
    :param step: discretisation step (``float``/``int``)
    :param choices: the values of a ``categorical``
    """

    name: str
    kind: str
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = None
    choices: tuple[Any, ...] = ()

    def suggest(self, trial: optuna.Trial) -> Any:
        """The trial's value of this hyperparameter."""
        if self.kind == "float":
            return trial.suggest_float(self.name, self.low, self.high, log=self.log, step=self.step)
        if self.kind == "int":
            return trial.suggest_int(self.name, self.low, self.high, log=self.log, step=self.step or 1)
        return trial.suggest_categorical(self.name, list(self.choices))

    def to_dict(self) -> dict[str, Any]:
        """The YAML form (what the study records, to check that every process searches the same space)."""
        if self.kind == "categorical":
            return {"type": self.kind, "choices": list(self.choices)}
        out: dict[str, Any] = {"type": self.kind, "low": self.low, "high": self.high}
        if self.log:
            out["log"] = True
        if self.step is not None:
            out["step"] = self.step
        return out


def default_search_file(algo: str) -> Path:
    """``zoo_configs/<algo>_search.yml`` (installed beside the hyperparameter files)."""
    return CONFIG_DIR / f"{algo}_search.yml"


def load_search_space(algo: str, entry: str, search_file: str | Path | None = None,
                      base: Mapping[str, Any] | None = None) -> dict[str, Distribution]:
    """The search space of ``entry`` (else of ``default``) in ``search_file``, validated.

    :param algo: zoo algorithm name (hyperparameter names are checked against it)
    :param entry: entry name of the hyperparameter file
    :param search_file: YAML file of search spaces (default ``zoo_configs/<algo>_search.yml``)
    :param base: the entry's hyperparameters, to check that dotted keys land in mappings
    :raises ValueError: for a missing file or entry, or an invalid distribution
    """
    path = Path(search_file) if search_file is not None else default_search_file(algo)
    if not path.is_file():
        raise ValueError(f"search space file {str(path)!r} does not exist")
    try:
        table = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise ValueError(f"search space file {str(path)!r} is not valid YAML: {error}") from error
    if not isinstance(table, Mapping):
        raise ValueError(f"search space file {str(path)!r} must map entry names to search spaces")
    key = entry if entry in table else "default" if "default" in table else None
    if key is None:
        raise ValueError(f"no search space {entry!r} (and no 'default') in {str(path)!r}.{did_you_mean(entry, table)}")
    return parse_search_space(table[key], algo, where=f"{path.name}:{key}", base=base)


def parse_search_space(space: Any, algo: str, where: str = "search space",
                       base: Mapping[str, Any] | None = None) -> dict[str, Distribution]:
    """Validate one search space (``{name: {type: ..., ...}}``) and return its distributions by name.

    :param space: the mapping read from YAML
    :param algo: zoo algorithm name
    :param where: where the space comes from, for the error messages
    :param base: the entry's hyperparameters, to check that dotted keys land in mappings
    :raises ValueError: naming the key, its value and what is allowed
    """
    if not isinstance(space, Mapping) or not space:
        raise ValueError(f"{where}: {space!r} must be a non-empty mapping of hyperparameter names to "
                         "distributions such as {type: float, low: 1.0e-5, high: 1.0e-3, log: true}")
    out: dict[str, Distribution] = {}
    for name, spec in space.items():
        name = str(name)
        top = name.split(".")[0]
        if any(not part for part in name.split(".")):
            raise ValueError(f"{where}: {name!r} is not a hyperparameter name (dotted parts must not be empty)")
        if top in FIXED_KEYS:
            raise ValueError(f"{where}: {name!r} cannot be searched: {FIXED_KEYS[top]}")
        validate_keys(algo, {top: None}, where=where)
        out[name] = _distribution(name, spec, where)
    for name in out:  # a key and a field inside it would overwrite one another
        for other in out:
            if other.startswith(name + "."):
                raise ValueError(f"{where}: {name!r} and {other!r} both set {other!r}; keep one of them")
    if base is not None:  # dotted keys must land in mappings of the entry: fail now, not in a trial
        apply_params(base, {name: d.choices[0] if d.kind == "categorical" else d.low for name, d in out.items()},
                     where=where)
    return out


def _number(name: str, key: str, value: Any, kind: str, where: str) -> float | int:
    """A bound or step: YAML reads ``1e-5`` (no dot) as a string, so numeric strings are read as floats."""
    if kind == "float" and isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            pass
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: {name}: {key}={value!r} must be an integer for type 'int'")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}: {name}: {key}={value!r} must be a finite number")
    return float(value)


def _choice(value: Any) -> Any:
    """A categorical value; ``1e-5`` (which YAML reads as a string) as a number, ``lin_3e-4`` as it is."""
    if isinstance(value, str) and re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+", value):
        return float(value)
    return value


def _distribution(name: str, spec: Any, where: str) -> Distribution:
    kinds = sorted(PARAM_KEYS)
    if not isinstance(spec, Mapping) or "type" not in spec:
        raise ValueError(f"{where}: {name}: {spec!r} must be a mapping with a 'type' (one of {kinds}), e.g. "
                         "{type: float, low: 1.0e-5, high: 1.0e-3, log: true}")
    kind = spec["type"]
    if kind not in PARAM_KEYS:
        raise ValueError(f"{where}: {name}: type={kind!r} is not one of {kinds}.{did_you_mean(kind, kinds)}")
    for key in spec:
        if key not in PARAM_KEYS[kind]:
            raise ValueError(f"{where}: {name}: unknown key {key!r} for type {kind!r}; allowed: "
                             f"{list(PARAM_KEYS[kind])}")
    if kind == "categorical":
        choices = spec.get("choices")
        if not isinstance(choices, list) or not choices:
            raise ValueError(f"{where}: {name}: choices={choices!r} must be a non-empty list")
        for choice in choices:
            if choice is not None and not isinstance(choice, (bool, int, float, str)):
                raise ValueError(f"{where}: {name}: choice {choice!r} must be a number, string, bool or null "
                                 "(Optuna's categorical values)")
        return Distribution(name, kind, choices=tuple(_choice(c) for c in choices))
    for key in ("low", "high"):
        if key not in spec:
            raise ValueError(f"{where}: {name}: type {kind!r} needs 'low' and 'high'")
    low, high = (_number(name, key, spec[key], kind, where) for key in ("low", "high"))
    if low > high:
        raise ValueError(f"{where}: {name}: low={low!r} > high={high!r}; low must be <= high")
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise ValueError(f"{where}: {name}: log={log!r} must be true or false")
    step = spec.get("step")
    if step is not None:
        step = _number(name, "step", step, kind, where)
        if step <= 0:
            raise ValueError(f"{where}: {name}: step={step!r} must be > 0")
        if log:
            raise ValueError(f"{where}: {name}: log=true and step={step!r} cannot be combined (Optuna samples "
                             "a log scale continuously); remove one of them")
    if log and low <= 0:
        raise ValueError(f"{where}: {name}: log=true needs low > 0, not low={low!r}")
    return Distribution(name, kind, low=low, high=high, log=log, step=step)


def apply_params(base: Mapping[str, Any], values: Mapping[str, Any], where: str = "search space") -> dict[str, Any]:
    """A copy of the entry ``base`` with a trial's ``values`` set, through the one override function
    (:func:`~sb3_multisoc.run.spec.apply_overrides`: a dotted name sets a nested field and keeps the others).

    :raises ValueError: if a dotted name goes through a value of the entry that is not a mapping
    """
    return apply_overrides(base, values, where=where)


# --- the trial callback -----------------------------------------------------------------------------------------

@dataclass
class _TrialLink:
    """What a running trial shares with the :class:`TrialEvalCallback` inside its ``train`` call."""

    trial: optuna.Trial
    values: list[float] = field(default_factory=list)
    timesteps: list[int] = field(default_factory=list)
    pruned: bool = False


# train() builds callbacks from the entry's dotted paths and kwargs: the live trial cannot travel through
# YAML-safe kwargs, so the callback finds it here by (study name, trial number)
_LIVE_TRIALS: dict[tuple[str, int], _TrialLink] = {}
_LIVE_LOCK = threading.Lock()


class TrialEvalCallback(BaseCallback):
    """Reports each new row of the run's ``evaluations.csv`` (written by
    :class:`~sb3_multisoc.run.training.PaperEvalCallback`) to the Optuna trial and stops training when the pruner
    says so. Evaluation ``k`` (counted from 0) is reported as step ``k``.

    ``tune`` adds it to the entry's callbacks as ``{"sb3_multisoc.run.tune.TrialEvalCallback": {study_name,
    trial_number}}``; outside a running ``tune`` trial it does nothing.

    :param study_name: the study of the trial
    :param trial_number: the trial's number in the study
    """

    def __init__(self, study_name: str, trial_number: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.study_name = study_name
        self.trial_number = int(trial_number)
        self.link: _TrialLink | None = None
        self._path: Path | None = None
        self._size = -1

    def _init_callback(self) -> None:
        with _LIVE_LOCK:
            self.link = _LIVE_TRIALS.get((self.study_name, self.trial_number))
        if self.link is None:
            warnings.warn(f"TrialEvalCallback: trial {self.trial_number} of study {self.study_name!r} is not "
                          "running in this process; nothing is reported", stacklevel=2)
            return
        # train() logs into the run directory, where PaperEvalCallback writes evaluations.csv
        self._path = Path(self.logger.get_dir()) / "evaluations.csv"
        self._size = -1

    def _poll(self) -> None:
        """Report the rows added since the last look (one ``stat`` per step while nothing changed)."""
        link = self.link
        if link is None or link.pruned or self._path is None:
            return
        try:
            size = self._path.stat().st_size
        except FileNotFoundError:
            return
        if size == self._size:
            return
        self._size = size
        with open(self._path, newline="") as handle:
            rows = list(csv.DictReader(handle))
        for row in rows[len(link.values):]:
            value = float(row[OBJECTIVE])
            step = len(link.values)
            link.values.append(value)
            link.timesteps.append(int(float(row["timesteps"])))
            link.trial.report(value, step)
            if link.trial.should_prune():
                link.pruned = True
                if self.verbose:
                    print(f"trial {self.trial_number} pruned at evaluation {step} ({OBJECTIVE} {value:.3f})")
                return

    def _on_step(self) -> bool:
        # the entry's callbacks run before train's evaluation, so a new row shows up one step later
        self._poll()
        return self.link is None or not self.link.pruned

    def _on_rollout_end(self) -> None:
        self._poll()  # an evaluation on the rollout's last step

    def _on_training_end(self) -> None:
        self._poll()


# --- storages, samplers, pruners --------------------------------------------------------------------------------

def is_rdb_url(storage: str) -> bool:
    """``sqlite:///x.db``, ``postgresql://...``: any string with ``://`` is an RDB URL, the rest journal paths."""
    return "://" in storage


def make_storage(storage: str | None, heartbeat_interval: int | None = None) -> optuna.storages.BaseStorage | None:
    """The Optuna storage that ``--storage`` names.

    :param storage: None (in memory, this process only), an RDB URL (``sqlite:///x.db``, ``postgresql://...``)
        or the path of a journal file (created with its directory)
    :param heartbeat_interval: seconds between the heartbeats of running trials (RDB only); a trial whose
        heartbeat stops for twice as long (a killed process) is marked FAIL when a process starts its next trial
    """
    if heartbeat_interval is not None and (storage is None or not is_rdb_url(storage)):
        raise ValueError(f"--heartbeat-interval {heartbeat_interval} needs an RDB --storage URL (sqlite:///x.db, "
                         f"postgresql://...), not {storage!r}: Optuna's journal and in-memory storages keep no "
                         "heartbeat")
    if storage is None:
        return None
    if is_rdb_url(storage):
        if heartbeat_interval is None:
            return optuna.storages.RDBStorage(storage)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(storage, heartbeat_interval=heartbeat_interval)
    path = Path(storage)
    if path.suffix in (".db", ".sqlite", ".sqlite3"):
        raise ValueError(f"--storage {storage!r} looks like an SQLite database: give it as the URL "
                         f"sqlite:///{storage} (a path without '://' names an Optuna journal file)")
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        from optuna.storages.journal import JournalFileBackend
    except ImportError:  # Optuna < 4.0 names it JournalFileStorage
        from optuna.storages import JournalFileStorage as JournalFileBackend
    return optuna.storages.JournalStorage(JournalFileBackend(str(path)))


def describe_storage(storage: str | None) -> str:
    """``storage`` for the reports, without a password."""
    if storage is None:
        return "in memory (this process only)"
    if is_rdb_url(storage):
        return re.sub(r"://([^:/@]*):[^@/]*@", r"://\1:***@", storage)
    return f"journal file {storage}"


def make_sampler(sampler: str, seed: int | None, n_startup_trials: int) -> optuna.samplers.BaseSampler:
    """``tpe``: multivariate TPE that counts running trials as bad ones (constant liar, so that processes
    sharing a study explore different points), after ``n_startup_trials`` random ones; ``random``."""
    if sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    with warnings.catch_warnings():  # multivariate and constant_liar are flagged experimental in some versions
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=n_startup_trials, multivariate=True,
                                          constant_liar=True)


def make_pruner(pruner: str | optuna.pruners.BasePruner, n_startup_trials: int,
                n_warmup_evals: int) -> optuna.pruners.BasePruner:
    """``median``: stop a trial whose evaluation is below the median of the other trials' at the same
    evaluation, once ``n_startup_trials`` trials finished and from evaluation ``n_warmup_evals`` (counted from 0)
    on; ``none``; or a pruner object."""
    if isinstance(pruner, optuna.pruners.BasePruner):
        return pruner
    if pruner == "none":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(n_startup_trials=n_startup_trials, n_warmup_steps=n_warmup_evals)


# --- the study --------------------------------------------------------------------------------------------------

@dataclass
class TuneResult:
    """What :func:`tune` returns.

    :param study: the Optuna study (with the trials of every process that shares it)
    :param directory: ``<log-folder>/tune/<study-name>``: the trial runs and the reports
    :param best_file: ``best.yml``, or None while no trial completed
    """

    study: optuna.Study
    directory: Path
    best_file: Path | None


def _check_int(name: str, value: Any, minimum: int, allowed: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name}={value!r}: must be {allowed}")


def _check_study_name(name: Any) -> str:
    if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or "\\" in name \
            or name != name.strip():
        raise ValueError(f"--study-name {name!r}: must be a non-empty name without '/' or '\\' (it names the "
                         "directory <log-folder>/tune/<study-name>)")
    return name


def tune(
    env: str,
    *,
    algo: str = "recurrent_ppo",
    config_file: str | Path | None = None,
    search_space: str | Path | None = None,
    n_trials: int = 10,
    n_jobs: int = 1,
    sampler: str = "tpe",
    pruner: str | optuna.pruners.BasePruner = "median",
    n_startup_trials: int = 5,
    n_warmup_evals: int = 1,
    storage: str | None = None,
    study_name: str | None = None,
    n_timesteps: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int = 20,
    seed: int = 0,
    log_folder: str | Path = "logs",
    heartbeat_interval: int | None = None,
    num_threads: int = 0,
    device: str = "auto",
    verbose: int = 0,
) -> TuneResult:
    """Run ``n_trials`` trials of a study (created, or continued when ``storage`` holds it) and write its reports.

    :param env: entry of the hyperparameter file (its values are the trials' defaults)
    :param algo: zoo algorithm name
    :param config_file: hyperparameter file (default ``zoo_configs/<algo>.yml``)
    :param search_space: search space file (default ``zoo_configs/<algo>_search.yml``)
    :param n_trials: trials this call runs (processes sharing a study each run their own)
    :param n_jobs: trials at once in threads of this process; they share the GIL, so several processes on one
        ``storage`` are the way to use more cores
    :param sampler: ``tpe`` or ``random``, seeded with ``seed``
    :param pruner: ``median``, ``none``, or an Optuna pruner
    :param n_startup_trials: random trials before TPE, and finished trials before the median pruner prunes
    :param n_warmup_evals: evaluations (counted from 0) that the median pruner never prunes at
    :param storage: None (in memory), an RDB URL, or the path of a journal file
    :param study_name: name of the study and of its directory (default: ``env``)
    :param n_timesteps: agent-steps budget of each trial (default: the entry's ``n_timesteps``)
    :param eval_freq: agent-steps between evaluations (default: a quarter of the budget)
    :param eval_episodes: episodes per evaluation
    :param seed: seed of the sampler; trial ``n`` trains with seed ``seed + n``
    :param log_folder: root of the outputs: ``<log_folder>/tune/<study_name>/``
    :param heartbeat_interval: seconds between heartbeats of running trials (RDB storages only): a trial whose
        process died is then marked FAIL by the next process, after twice this interval
    :param num_threads: torch threads of each trial (0: torch's default; 1 when ``n_jobs > 1``)
    :param device: device of the trials (``auto``, ``cpu``, ``cuda[:N]``)
    :param verbose: verbosity of the trials' training
    :raises ValueError: for bad options or search spaces, before any trial runs
    """
    _check_int("n_trials", n_trials, 1, "an integer >= 1")
    _check_int("n_jobs", n_jobs, 1, "an integer >= 1 (threads of this process)")
    _check_int("eval_episodes", eval_episodes, 1, "an integer >= 1")
    _check_int("n_startup_trials", n_startup_trials, 0, "an integer >= 0")
    _check_int("n_warmup_evals", n_warmup_evals, 0, "an integer >= 0")
    _check_int("num_threads", num_threads, 0, "an integer >= 0 (0: torch's default)")
    _check_int("seed", seed, 0, "an integer >= 0 (trial n trains with seed + n)")
    if heartbeat_interval is not None:
        _check_int("heartbeat_interval", heartbeat_interval, 1, "an integer >= 1 (seconds)")
    if sampler not in SAMPLERS:
        raise ValueError(f"--sampler {sampler!r}: must be one of {list(SAMPLERS)}")
    if not isinstance(pruner, optuna.pruners.BasePruner) and pruner not in PRUNERS:
        raise ValueError(f"--pruner {pruner!r}: must be one of {list(PRUNERS)}")
    study_name = _check_study_name(env if study_name is None else study_name)
    device = resolve_device(device)

    env_id, base = load_hyperparams(algo, env, config_file)
    budget = n_timesteps if n_timesteps is not None else int(float(base.get("n_timesteps", 1e6)))
    _check_int("n_timesteps", budget, 1, "an agent-step budget >= 1")
    eval_freq = max(1, budget // 4) if eval_freq is None else eval_freq
    if isinstance(eval_freq, bool) or not isinstance(eval_freq, int) or not 1 <= eval_freq <= budget:
        raise ValueError(f"eval_freq={eval_freq!r}: must be an integer in [1, n_timesteps={budget}] so that each "
                         "trial has at least one evaluation (its objective)")
    space = load_search_space(algo, env, search_space, base=base)
    if n_jobs > 1 and not num_threads:
        num_threads = 1  # trials in threads share torch's (process-wide) thread count: one each
    settings = {"algo": algo, "entry": env, "env_id": env_id, "n_timesteps": budget, "eval_freq": eval_freq,
                "eval_episodes": eval_episodes, "objective": OBJECTIVE,
                "search_space": {name: d.to_dict() for name, d in space.items()}}

    storage_obj = make_storage(storage, heartbeat_interval)
    study = optuna.create_study(storage=storage_obj, sampler=make_sampler(sampler, seed, n_startup_trials),
                                pruner=make_pruner(pruner, n_startup_trials, n_warmup_evals),
                                study_name=study_name, direction="maximize", load_if_exists=True)
    _check_settings(study, settings, storage)
    out_dir = Path(log_folder) / "tune" / study_name
    out_dir.mkdir(parents=True, exist_ok=True)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    report_lock = threading.Lock()

    def objective(trial: optuna.Trial) -> float:
        trial_seed = seed + trial.number
        values = {name: distribution.suggest(trial) for name, distribution in space.items()}
        trial_dir = out_dir / f"trial_{trial.number}"
        for key, value in (("seed", trial_seed), ("worker", worker), ("trial_dir", str(trial_dir))):
            trial.set_user_attr(key, value)
        params = apply_params(base, values)
        overrides = {top: params[top] for top in dict.fromkeys(name.split(".")[0] for name in values)}
        callback_path = f"{TrialEvalCallback.__module__}.{TrialEvalCallback.__qualname__}"
        overrides["callback"] = [*_as_list(base.get("callback")),
                                 {callback_path: {"study_name": study.study_name, "trial_number": trial.number}}]
        argv = _train_argv(algo, env, config_file, budget, trial_seed, eval_freq, eval_episodes, trial_dir,
                           {k: v for k, v in overrides.items() if k != "callback"})
        link = _TrialLink(trial)
        key = (study.study_name, trial.number)
        with _LIVE_LOCK:
            _LIVE_TRIALS[key] = link
        try:
            run_dir = train(algo, env, config_file=None if config_file is None else str(config_file),
                            n_timesteps=budget, seed=trial_seed, hyperparams=overrides, eval_freq=eval_freq,
                            eval_episodes=eval_episodes, log_folder=str(trial_dir), num_threads=num_threads,
                            device=device, verbose=verbose, argv=argv)
        except Exception as error:
            trial.set_user_attr("error", repr(error)[:500])
            raise
        finally:
            with _LIVE_LOCK:
                _LIVE_TRIALS.pop(key, None)
        trial.set_user_attr("run_dir", str(run_dir))
        trial.set_user_attr("evaluations", link.values)
        trial.set_user_attr("evaluation_timesteps", link.timesteps)
        if link.pruned:
            raise optuna.TrialPruned(f"pruned at evaluation {len(link.values) - 1} "
                                     f"({link.timesteps[-1]} agent-steps, {OBJECTIVE} {link.values[-1]:.3f})")
        if not link.values:
            raise RuntimeError(f"trial {trial.number} ran no evaluation (eval_freq={eval_freq}, budget {budget})")
        return link.values[-1]

    def write(study: optuna.Study, trial: FrozenTrial | None = None) -> dict[str, Path]:
        with report_lock:  # trials in threads finish concurrently; the reports are rewritten whole
            return write_reports(study, out_dir, env_id=env_id, base=base, settings=settings,
                                 storage=describe_storage(storage))

    try:
        # SIGTERM acts like Ctrl-C in the whole loop, not only inside learn() (where train handles it): Optuna
        # then marks the running trial FAIL instead of leaving it RUNNING, and the reports below are written
        with sigterm_interrupts():
            # errors of a trial's training (a diverged policy, a sampled combination that SB3 rejects) fail that
            # trial, recorded in its user attribute "error", and the study goes on
            study.optimize(objective, n_trials=n_trials, n_jobs=n_jobs, callbacks=[write],
                           catch=(ValueError, RuntimeError, AssertionError, FloatingPointError))
    finally:
        files = write(study)
    return TuneResult(study, out_dir, files.get("best.yml"))


def _check_settings(study: optuna.Study, settings: Mapping[str, Any], storage: str | None) -> None:
    """Record the settings that make trials comparable in a new study, or check a continued study's."""
    recorded = study.user_attrs.get("sb3_multisoc")
    if recorded is None:
        study.set_user_attr("sb3_multisoc", dict(settings))
        recorded = study.user_attrs.get("sb3_multisoc")  # another process may have created it at the same time
    plain = json.loads(json.dumps(settings))
    for key, value in plain.items():
        if recorded.get(key) != value:
            raise ValueError(f"study {study.study_name!r} in {describe_storage(storage)} was run with {key}="
                             f"{recorded.get(key)!r}; this command has {key}={value!r}. Continue it with the same "
                             "settings, or start another study with --study-name")


def _as_list(callback: Any) -> list[Any]:
    return [] if callback is None else list(callback) if isinstance(callback, list) else [callback]


def _flow(value: Any) -> str:
    """A value as ``-params`` reads it back (YAML flow style, one line)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=math.inf).strip()
    return text[:-4] if text.endswith("\n...") else text  # a scalar's document-end marker


def _train_argv(algo: str, env: str, config_file: str | Path | None, budget: int, seed: int, eval_freq: int,
                eval_episodes: int, trial_dir: Path, overrides: Mapping[str, Any]) -> list[str]:
    """The ``train`` command line that trains the trial's run (without the pruning), for its command.txt."""
    argv = ["train", "--algo", algo, "--env", env]
    if config_file is not None:
        argv += ["-conf", str(config_file)]
    argv += ["-n", str(budget), "--seed", str(seed), "--eval-freq", str(eval_freq), "--eval-episodes",
             str(eval_episodes), "-f", str(trial_dir)]
    if overrides:
        argv += ["-params", *(f"{key}:{_flow(value)}" for key, value in overrides.items())]
    return argv


# --- reports ----------------------------------------------------------------------------------------------------

def write_reports(study: optuna.Study, out_dir: Path, *, env_id: str, base: Mapping[str, Any],
                  settings: Mapping[str, Any], storage: str) -> dict[str, Path]:
    """``best.yml`` (once a trial completed), ``trials.csv``, ``summary.md`` and ``history.png`` in ``out_dir``,
    each written atomically.

    :param study: the study, with every process's trials
    :param out_dir: the study's directory
    :param env_id: env id of the tuned entry
    :param base: the entry's hyperparameters
    :param settings: the study's settings (budget, evaluations, search space)
    :param storage: the storage, as the summary names it
    :return: the files written, by name (no ``best.yml`` while no trial completed: an earlier one is removed)
    """
    trials = sorted(study.get_trials(deepcopy=False), key=lambda t: t.number)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    best = study.best_trial if complete else None  # Optuna's choice among equal values, as the CLI prints it
    names = list(settings["search_space"])
    for trial in trials:  # params of an earlier search space, if any
        names += [n for n in trial.params if n not in names]
    files: dict[str, Path] = {}
    if best is not None:
        entry = {study.study_name: {"env": env_id, **apply_params(base, best.params)}}
        header = (f"# sb3-multisoc tune: trial {best.number} of study {study.study_name!r}, {OBJECTIVE} "
                  f"{best.value:.4g} (last evaluation of {settings['eval_episodes']} episodes at "
                  f"-n {settings['n_timesteps']})\n"
                  f"# entry {settings['entry']!r} with the trial's values: sb3-multisoc train --env "
                  f"{study.study_name} -conf {out_dir / 'best.yml'}\n")
        files["best.yml"] = atomic_write_text(out_dir / "best.yml", header + yaml.safe_dump(entry, sort_keys=False))
    else:  # one left by an earlier study of this name (in memory) is not this study's
        (out_dir / "best.yml").unlink(missing_ok=True)
    files["trials.csv"] = atomic_write(out_dir / "trials.csv", lambda tmp: _write_trials_csv(tmp, trials, names))
    importances, note = _importances(study, complete)
    files["summary.md"] = atomic_write_text(out_dir / "summary.md", _summary(
        study, trials, names, best, importances, note, settings, storage))
    files["history.png"] = atomic_write(out_dir / "history.png", lambda tmp: _plot_history(study.study_name,
                                                                                              trials, tmp))
    return files


def _duration(trial: FrozenTrial) -> float | None:
    if trial.datetime_start is None or trial.datetime_complete is None:
        return None
    return (trial.datetime_complete - trial.datetime_start).total_seconds()


def _write_trials_csv(path: Path, trials: Sequence[FrozenTrial], names: Sequence[str]) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["number", "state", "value", *(f"params_{n}" for n in names), "evaluations", "seed",
                         "duration_s", "datetime_start", "datetime_complete", "worker", "run_dir", "error"])
        for t in trials:
            duration = _duration(t)
            writer.writerow([
                t.number, t.state.name, "" if t.value is None else t.value, *(t.params.get(n, "") for n in names),
                json.dumps([t.intermediate_values[k] for k in sorted(t.intermediate_values)]),
                t.user_attrs.get("seed", ""), "" if duration is None else f"{duration:.3f}",
                t.datetime_start or "", t.datetime_complete or "", t.user_attrs.get("worker", ""),
                t.user_attrs.get("run_dir", t.user_attrs.get("trial_dir", "")), t.user_attrs.get("error", ""),
            ])


def _importances(study: optuna.Study, complete: Sequence[FrozenTrial]) -> tuple[dict[str, float], str]:
    if len(complete) < 2:
        return {}, f"Skipped: {len(complete)} complete trial(s); the importances need at least 2."
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            importances = dict(optuna.importance.get_param_importances(study))
    except Exception as error:  # e.g. every complete trial has the same parameters
        return {}, f"Skipped: optuna.importance.get_param_importances failed: {error!r}"
    # e.g. when every complete trial has the same value, the evaluator says that the importances are equal
    return importances, " ".join(f"Optuna's warning: {w.message}" for w in caught)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value).replace("|", "\\|")


def _summary(study: optuna.Study, trials: Sequence[FrozenTrial], names: Sequence[str], best: FrozenTrial | None,
             importances: Mapping[str, float], note: str, settings: Mapping[str, Any], storage: str) -> str:
    counts = {state.name: sum(t.state == state for t in trials) for state in TrialState}
    lines = [
        f"# Study {study.study_name}",
        "",
        f"- entry: `{settings['entry']}` ({settings['algo']}, env {settings['env_id']})",
        f"- objective: {OBJECTIVE} of the last periodic evaluation (paper protocol, {settings['eval_episodes']} "
        f"episodes every {settings['eval_freq']} agent-steps), maximised",
        f"- budget: {settings['n_timesteps']} agent-steps per trial",
        f"- storage: {storage}",
        "- trials: " + ", ".join(f"{n} {name.lower()}" for name, n in counts.items() if n),
    ]
    if best is not None:
        params = ", ".join(f"{k}={_cell(v)}" for k, v in best.params.items())
        lines.append(f"- best: trial {best.number}, {OBJECTIVE} {best.value:.4g} ({params}); `best.yml`")
    else:
        lines.append("- best: none yet (no complete trial)")
    lines += ["", "## Trials", "",
              "| trial | state | value | " + " | ".join(names) + " | evaluations | seed | duration (s) |",
              "|" + "---|" * (len(names) + 6)]
    for t in trials:
        evaluations = ", ".join(f"{t.intermediate_values[k]:.3g}" for k in sorted(t.intermediate_values))
        duration = _duration(t)
        cells = [t.number, t.state.name, t.value, *(t.params.get(n) for n in names), evaluations,
                 t.user_attrs.get("seed"), None if duration is None else round(duration, 1)]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    if counts["RUNNING"]:
        lines += ["", "RUNNING trials are running in some process, or their process was killed (Optuna leaves "
                  "those RUNNING; see docs/tuning.md)."]
    lines += ["", "## Parameter importances", ""]
    if importances:
        lines += ["optuna.importance.get_param_importances (its default evaluator), over the complete trials:", "",
                  "| parameter | importance |", "|---|---|"]
        lines += [f"| {name} | {value:.3f} |" for name, value in importances.items()]
    if note:
        lines += ([""] if importances else []) + [note]
    lines += ["", "![optimisation history](history.png)", ""]
    return "\n".join(lines)


def _plot_history(study_name: str, trials: Sequence[FrozenTrial], path: Path) -> None:
    """The objective of each trial and the best so far, drawn with matplotlib's object API (no pyplot: the
    reports may be written from Optuna's worker threads)."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    figure = Figure(figsize=(7, 4), dpi=100)
    axes = figure.add_subplot()
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    pruned = [t for t in trials if t.state == TrialState.PRUNED and t.intermediate_values]
    if complete:
        axes.plot([t.number for t in complete], [t.value for t in complete], "o", color="tab:blue",
                  label="complete trial")
        best, running = -math.inf, []
        for t in complete:
            best = max(best, t.value)
            running.append(best)
        axes.step([t.number for t in complete], running, where="post", color="tab:red", label="best so far")
    if pruned:
        axes.plot([t.number for t in pruned], [t.intermediate_values[max(t.intermediate_values)] for t in pruned],
                  "x", color="grey", label="pruned (its last evaluation)")
    if not complete and not pruned:
        axes.text(0.5, 0.5, "no finished trial yet", ha="center", va="center", transform=axes.transAxes)
    axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes.set_ylim(-0.05, 1.05)  # a rate
    axes.set_xlabel("trial")
    axes.set_ylabel(f"{OBJECTIVE} (last evaluation)")
    axes.set_title(f"optimisation history: {study_name}")
    axes.grid(alpha=0.3)
    if complete or pruned:
        axes.legend(loc="lower right")
    figure.tight_layout()
    figure.savefig(path, format="png")
