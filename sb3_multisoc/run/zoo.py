"""rl-baselines3-zoo style hyperparameter files: loading, validation and model construction.

A file in ``zoo_configs/`` (one per algorithm, e.g. ``recurrent_ppo.yml``) maps entry names to
hyperparameters. An entry name is an env id (``R5H20``) or any name with an ``env`` key giving the id
(``R5H20-compact: {env: R5H20, ...}``); ``default`` applies to ids without an entry. Keys follow the zoo:
``n_timesteps``, ``policy``, ``n_envs`` (simulator copies), ``policy_kwargs`` and ``env_kwargs`` (YAML
mappings), ``train_env_kwargs`` (env overrides for the training env only, merged over ``env_kwargs``: a goal
reward that the periodic evaluations, which keep the paper's reward, must not see), ``vec_env_kwargs``
(keywords of :func:`~sb3_multisoc.vec_env.make_vec_env`, e.g. ``stagger_time_limits``), ``normalize``
(bool or VecNormalize kwargs), ``callback`` (dotted class path, list of them, or ``{path: kwargs}``
mappings), schedules such as ``lin_3e-4``, and every keyword of the algorithm's
constructor. Classes are given as dotted paths and resolved by import, never ``eval``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback

from . import spec
from .spec import ALGOS, algo_class, callback_items, did_you_mean, parse_schedule, resolve

__all__ = ["ALGOS", "CONFIG_DIR", "ZOO_KEYS", "algo_class", "allowed_keys", "build_callbacks", "deep_merge",
           "is_env_id", "list_entries", "load_hyperparams", "model_kwargs", "parse_pairs", "parse_schedule", "resolve",
           "validate_keys"]

#: keys of a zoo entry that are not constructor arguments of the algorithm (declared by the run spec)
ZOO_KEYS = spec.ZOO_KEYS

#: the directory of the YAML files shipped with the project: inside the installed package, or at the top of a
#: source checkout (setup.cfg installs ``zoo_configs/`` as ``sb3_multisoc/zoo_configs/``)
_PACKAGE = Path(__file__).resolve().parents[1]  # sb3_multisoc/
CONFIG_DIR = next(
    (path for path in (_PACKAGE / "zoo_configs", _PACKAGE.parent / "zoo_configs") if path.is_dir()),
    _PACKAGE / "zoo_configs",
)


def allowed_keys(algo: str) -> set[str]:
    """Constructor keywords of the algorithm plus the zoo's own keys."""
    return spec.entry_keys(algo)


def is_env_id(name: str) -> bool:
    """Whether ``name`` is an env id such as ``R5H20`` (:func:`multicrowdnav.config.parse_env_id` reads it)."""
    from multicrowdnav.config import parse_env_id

    return spec.accepts(parse_env_id, name)


def load_hyperparams(algo: str, entry: str, config_file: str | Path | None = None) -> tuple[str, dict[str, Any]]:
    """Read the entry for ``entry`` (an env id or a named entry) from the algorithm's YAML file.

    :return: ``(env_id, hyperparams)``
    :raises ValueError: for a missing file/entry or unknown keys (with a suggestion)
    """
    algo_class(algo)  # an unknown algorithm is reported as such, not as a missing file
    path, table = _read_table(algo, config_file)
    if "run_callbacks" in table:  # a run directory's config.yml: the one entry that run ran, to replay it
        return _replayed_entry(algo, path, table, entry)
    if entry in table:
        params = _entry_mapping(table[entry], f"{path.name}:{entry}")
    elif "default" in table and is_env_id(entry):  # a plain R<r>H<h> id takes the default; a typo does not
        params = _entry_mapping(table["default"], f"{path.name}:default")
    else:
        fallback = " (a plain R<robots>H<humans> id takes its 'default')" if "default" in table else ""
        raise ValueError(f"no entry {entry!r} in {str(path)!r}{fallback}.{did_you_mean(entry, table)}")
    _check_entry(algo, params, f"{path.name}:{entry}")
    env_id = str(params.pop("env", entry))
    return env_id, params


def _entry_mapping(value: Any, where: str) -> dict[str, Any]:
    """An entry of a config file as a mapping of hyperparameters (``T: 5`` is not one)."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}: an entry must be a mapping of hyperparameters, not {spec.short_repr(value)}")
    return dict(value)


def _check_entry(algo: str, params: Mapping[str, Any], where: str) -> None:
    """An entry's keys and values, and its policy's keywords, checked against the run spec."""
    checked = validate_keys(algo, params, where=where)
    spec.check_policy_kwargs(algo, checked.policy or "MultiSocPolicy", checked.policy_kwargs,
                             where=f"{where}: policy_kwargs")


def _replayed_entry(algo: str, path: Path, table: Mapping[str, Any], entry: str) -> tuple[str, dict[str, Any]]:
    """The entry of a run's ``config.yml`` (``-conf <run>/config.yml``): its env id from the ``args.yml`` beside it
    (else ``entry``, which must then be an env id); ``run_callbacks``, train's record of what it ran, is dropped
    (the entry's ``callback`` and train's infrastructure build the same list again)."""
    params = {key: value for key, value in table.items() if key != "run_callbacks"}
    args_file = path.parent / "args.yml"
    if args_file.is_file():
        saved = spec.read_data_file(args_file, "run arguments") or {}
        if not isinstance(saved, Mapping):
            raise ValueError(f"run arguments {str(args_file)!r} must be a mapping, not {spec.short_repr(saved)}")
        env_id = saved.get("env_id", entry)
        if not isinstance(env_id, str) or not is_env_id(env_id):
            raise ValueError(f"run arguments {str(args_file)!r}: env_id={spec.short_repr(env_id)} is not an env id "
                             "such as R5H20")
    elif is_env_id(entry):
        env_id = entry
    else:
        raise ValueError(f"{str(path)!r} is a run's config.yml without its args.yml: give its env id with --env "
                         f"(such as R5H20), not {entry!r}")
    _check_entry(algo, params, str(path))
    params.pop("env", None)
    return env_id, params


def list_entries(algo: str, config_file: str | Path | None = None) -> list[tuple[str, str, dict[str, Any]]]:
    """Every entry of the algorithm's YAML file as ``(name, env_id, hyperparams)``, in file order."""
    path, table = _read_table(algo, config_file)
    return [(name, *load_hyperparams(algo, name, path)) for name in table]


def _read_table(algo: str, config_file: str | Path | None) -> tuple[Path, Mapping[str, Any]]:
    """The algorithm's YAML file (``config_file``, default the shipped one) and its table of entries."""
    path = Path(config_file) if config_file else CONFIG_DIR / f"{algo}.yml"
    if not path.is_file():
        raise ValueError(f"config file {str(path)!r} does not exist")
    table = spec.read_data_file(path, "config file") or {}
    if not isinstance(table, Mapping):
        raise ValueError(f"config file {str(path)!r} must map entry names to hyperparameters")
    return path, table


def validate_keys(algo: str, params: Mapping[str, Any], where: str = "hyperparams") -> spec.EntrySpec:
    """Check an entry (or overrides of one) against the run spec (:func:`~sb3_multisoc.run.spec.check_entry`)."""
    return spec.check_entry(algo, params, where)


def parse_value(text: str, key: str | None = None, what: str | None = None) -> Any:
    """A command-line value ``k:v`` -> YAML scalar/list/mapping (``0.1``, ``true``, ``[64, 64]``, ``{a: 1}``).

    :param text: the value (after the first ``:``)
    :param key: its key, named in the error
    :param what: the flag it came with (``--env-kwargs``, ``-params``), named in the error
    :raises ValueError: for text that is not YAML, naming the flag, the key and the value
    """
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        where = " ".join(part for part in (what, f"key {key!r}" if key is not None else None) if part)
        raise ValueError(f"{where + ': ' if where else ''}cannot parse value {text!r} as YAML: "
                         f"{_yaml_problem(error)}") from error


def _yaml_problem(error: yaml.YAMLError) -> str:
    """YAML's error on one line (its own message spans lines, with a caret under the spot)."""
    problem = getattr(error, "problem", None)
    if not problem:
        return " ".join(str(error).split())
    context = getattr(error, "context", None)
    mark = getattr(error, "problem_mark", None)
    return (f"{context}, " if context else "") + problem + (f" (column {mark.column + 1})" if mark else "")


def parse_pairs(pairs: list[str] | None, what: str) -> dict[str, Any]:
    """``["lr:0.1", "policy_kwargs.n_head:2"]`` -> ``{"lr": 0.1, "policy_kwargs.n_head": 2}``: overrides for
    :func:`~sb3_multisoc.run.spec.apply_overrides`, in the order given (a dotted key sets one nested field)."""
    out: dict[str, Any] = {}
    for pair in pairs or []:
        if ":" not in pair:
            raise ValueError(f"{what} {pair!r} must look like key:value")
        key, _, value = pair.partition(":")
        parts = [part.strip() for part in key.split(".")]
        if not all(parts):
            raise ValueError(f"{what} {pair!r}: the key {key!r} has an empty part")
        out.pop(".".join(parts), None)  # a key given twice: the later one, in its place in the order
        out[".".join(parts)] = parse_value(value, key=".".join(parts), what=what)
    return out


def deep_merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``overrides`` on top (:func:`~sb3_multisoc.run.spec.apply_overrides`)."""
    return spec.apply_overrides(base, overrides)


def build_callbacks(spec: Any) -> list[Any]:
    """Callbacks from the zoo's ``callback`` value (path, list of paths, or ``{path: kwargs}``)."""
    callbacks = []
    for item in callback_items(spec):
        if isinstance(item, str):
            callbacks.append(resolve(item, kind="callback", key="callback")())
        elif isinstance(item, Mapping) and len(item) == 1:
            (path, kwargs), = item.items()
            callbacks.append(resolve(path, kind="callback", key="callback")(**(kwargs or {})))
        else:
            raise ValueError(f"callback entry {item!r} must be a dotted path or a {{path: kwargs}} mapping")
        if not isinstance(callbacks[-1], BaseCallback):
            raise ValueError(f"callback entry {item!r} made a {type(callbacks[-1]).__name__}, not a callback "
                             "(a subclass of stable_baselines3.common.callbacks.BaseCallback)")
    return callbacks


def resolve_policy_kwargs(policy_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    """Dotted class paths in ``activation_fn``/``optimizer_class``/``features_extractor_class`` become classes."""
    kwargs = dict(policy_kwargs or {})
    for key in spec.CLASS_PATH_KEYS:
        if isinstance(kwargs.get(key), str):
            kwargs[key] = resolve(kwargs[key], kind=key, key=f"policy_kwargs.{key}")
    return kwargs


def model_kwargs(params: Mapping[str, Any]) -> dict[str, Any]:
    """Constructor kwargs for the algorithm from validated hyperparams (schedules parsed)."""
    kwargs = {k: v for k, v in params.items() if k not in ZOO_KEYS}
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in kwargs:
            kwargs[key] = parse_schedule(kwargs[key], key)
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = resolve_policy_kwargs(kwargs["policy_kwargs"])
    return kwargs


def make_callable(value: Any) -> Callable[[float], float]:
    return value if callable(value) else (lambda _: float(value))


_is_env_id = is_env_id  # the name before it was public
