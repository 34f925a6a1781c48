"""The run specification: what a zoo entry may say, declared once, and the one way overrides are applied.

A run is a zoo entry (everything that shapes learning: the env and its config, the algorithm's
hyperparameters, the policy's keywords, the callbacks, the budget) plus :class:`RunSettings` (the
infrastructure: seed, periodic evaluations and checkpoints, threads, device, time limit). Both are declared
here as frozen, keyword-only dataclasses whose fields carry their allowed values, as the env config
(:mod:`multicrowdnav.config`) does; a bad value is one error naming the key, the value and what is allowed,
and an unknown key gets a "did you mean".

Every override goes through :func:`apply_overrides`: ``-params`` and ``--env-kwargs`` of ``train``,
``--env-kwargs`` of ``evaluate``, tune's sampled values and ``train_env_kwargs``. A dotted key sets one
nested field (``policy_kwargs.n_head: 2`` keeps the entry's other ``policy_kwargs``); a mapping is merged into
the mapping it replaces, recursively. Flags the user did not give are not overrides: they overwrite nothing.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import importlib
import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from multicrowdnav.schema import Check

__all__ = ["ALGOS", "EntrySpec", "RunSettings", "algo_class", "apply_overrides", "check_entry", "check_policy_kwargs",
           "entry_keys", "parse_schedule", "resolve"]


#: algorithms the launcher knows, by zoo name
ALGOS = {
    "recurrent_ppo": "sb3_contrib.RecurrentPPO",
    "ppo": "stable_baselines3.PPO",
}

def resolve(path: str) -> Any:
    """Import ``"package.module.Name"`` and return ``Name`` (no ``eval``).

    :raises ValueError: if the module or attribute does not exist
    """
    if not isinstance(path, str) or "." not in path:
        raise ValueError(f"{path!r} is not a dotted path such as "
                         "'sb3_multisoc.run.callbacks.GumbelTemperatureCallback'")
    module_name, _, attribute = path.rpartition(".")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"cannot import {module_name!r} for {path!r}: {error}") from error
    if not hasattr(module, attribute):
        hint = difflib.get_close_matches(attribute, dir(module), n=1)
        extra = f" Did you mean {module_name}.{hint[0]}?" if hint else ""
        raise ValueError(f"{module_name!r} has no attribute {attribute!r}.{extra}")
    return getattr(module, attribute)


def parse_schedule(value: Any) -> Any:
    """``lin_3e-4`` -> linear schedule from 3e-4 to 0 (as in the zoo); numbers pass through."""
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            initial = float(value[4:])
        except ValueError as error:
            raise ValueError(f"schedule {value!r} must look like 'lin_3e-4'") from error

        def schedule(progress_remaining: float) -> float:
            return progress_remaining * initial

        schedule.__name__ = value
        return schedule
    return value


def algo_class(algo: str) -> type:
    if algo not in ALGOS:
        hint = difflib.get_close_matches(algo, list(ALGOS), n=1)
        extra = f" Did you mean {hint[0]!r}?" if hint else ""
        raise ValueError(f"--algo={algo!r} is not supported; choose one of {sorted(ALGOS)}.{extra}")
    import sb3_multisoc  # noqa: F401  (registers the policy aliases)

    return resolve(ALGOS[algo])


def _check(kind: str, low: Any = None, high: Any = None, *, low_inclusive: bool = True) -> dict[str, Check]:
    return {"check": Check(kind, low, high, low_inclusive)}


def _real(low: float | None, high: float | None = None, *, low_inclusive: bool = True, schedule: bool = False,
          optional: bool = False) -> Any:
    """A real hyperparameter; ``schedule``: also a zoo schedule string such as ``lin_3e-4``; ``optional``: None
    allowed (the algorithm's "off")."""
    return field(default=None, metadata={**_check("real", low, high, low_inclusive=low_inclusive),
                                         "schedule": schedule, "optional": optional})


def _int(low: int, high: int | None = None, *, optional: bool = False) -> Any:
    return field(default=None, metadata={**_check("int", low, high), "optional": optional})


def _bool() -> Any:
    return field(default=None, metadata={**_check("bool"), "optional": False})


def _any(doc_kind: str) -> Any:
    """A field checked by its own function in :meth:`EntrySpec.__post_init__` (``doc_kind`` names its type)."""
    return field(default=None, metadata={"kind": doc_kind})


@dataclass(frozen=True, kw_only=True)
class EntrySpec:
    """One zoo entry (rl-baselines3-zoo format): everything that shapes a run's learning. A field left at None
    is not in the entry (the algorithm's or the launcher's default applies).

    The zoo's own keys:

    :param env: the env id (``R5H20``) of an entry whose name is not one
    :param n_timesteps: the budget [agent-steps] (>= 0; 0 saves the initial model)
    :param policy: the policy: an alias (``MultiSocPolicy``, ``AttnGraphPolicy``, ``MultiInputLstmPolicy``...)
    :param n_envs: simulator copies (>= 1); each adds one sub-env per robot
    :param env_kwargs: env config overrides (:func:`multicrowdnav.make_config`'s keywords)
    :param train_env_kwargs: env config overrides of the training env only, merged over ``env_kwargs``
    :param vec_env_kwargs: keywords of :func:`~sb3_multisoc.vec_env.make_vec_env` (``stagger_time_limits``,
        ``backend``)
    :param normalize: VecNormalize: a bool, or a mapping of its keywords
    :param callback: a dotted class path, a list of them, or ``{path: kwargs}`` mappings
    :param frame_stack: frames to stack (>= 1)
    :param policy_kwargs: keywords of the policy class (checked against its signature)

    The hyperparameters of the PPO family, with the ranges the algorithm accepts (any other keyword of the
    algorithm's constructor is allowed as it is):

    :param n_steps: rollout length per sub-env (>= 1)
    :param batch_size: minibatch size [agent-steps] (>= 1)
    :param n_epochs: epochs per update (>= 1)
    :param learning_rate: > 0, or a schedule (``lin_3e-4``)
    :param gamma: discount, in [0, 1]
    :param gae_lambda: GAE's lambda, in [0, 1]
    :param clip_range: > 0, or a schedule
    :param clip_range_vf: > 0, a schedule, or None (no value clipping)
    :param ent_coef: entropy coefficient (>= 0)
    :param vf_coef: value loss coefficient (>= 0)
    :param max_grad_norm: gradient clipping norm (> 0)
    :param target_kl: early-stopping KL (> 0), or None
    :param normalize_advantage: normalise the advantages per minibatch
    :param algo_kwargs: the entry's other keywords of the algorithm's constructor
    """

    env: str | None = _any("str")
    n_timesteps: float | None = _real(0.0)
    policy: str | None = _any("str")
    n_envs: int | None = _int(1)
    env_kwargs: Mapping[str, Any] | None = _any("mapping")
    train_env_kwargs: Mapping[str, Any] | None = _any("mapping")
    vec_env_kwargs: Mapping[str, Any] | None = _any("mapping")
    normalize: bool | Mapping[str, Any] | None = _any("bool or mapping")
    callback: Any = _any("callbacks")
    frame_stack: int | None = _int(1)
    policy_kwargs: Mapping[str, Any] | None = _any("mapping")
    n_steps: int | None = _int(1)
    batch_size: int | None = _int(1)
    n_epochs: int | None = _int(1)
    learning_rate: float | str | None = _real(0.0, low_inclusive=False, schedule=True)
    gamma: float | None = _real(0.0, 1.0)
    gae_lambda: float | None = _real(0.0, 1.0)
    clip_range: float | str | None = _real(0.0, low_inclusive=False, schedule=True)
    clip_range_vf: float | str | None = _real(0.0, low_inclusive=False, schedule=True, optional=True)
    ent_coef: float | None = _real(0.0)
    vf_coef: float | None = _real(0.0)
    max_grad_norm: float | None = _real(0.0, low_inclusive=False)
    target_kl: float | None = _real(0.0, low_inclusive=False, optional=True)
    normalize_advantage: bool | None = _bool()
    algo_kwargs: Mapping[str, Any] = field(default_factory=dict, metadata={"kind": "mapping"})

    def __post_init__(self) -> None:
        for spec in dataclasses.fields(self):
            value = getattr(self, spec.name)
            if spec.name == "algo_kwargs" or value is None:
                continue
            if "check" in spec.metadata:
                if spec.metadata.get("schedule") and isinstance(value, str):
                    parse_schedule(value)  # 'lin_3e-4' or an error naming the value
                    continue
                if isinstance(value, str) and spec.metadata["check"].kind == "real":
                    value = _yaml_number(spec.name, value)  # YAML reads 1e-4 (no dot) as a string
                spec.metadata["check"].validate(spec.name, value)
            elif spec.metadata["kind"] == "str" and not isinstance(value, str):
                raise ValueError(f"{spec.name}={value!r} must be a string")
            elif spec.metadata["kind"] == "mapping" and not isinstance(value, Mapping):
                raise ValueError(f"{spec.name}={value!r} must be a mapping")
            elif spec.metadata["kind"] == "bool or mapping" and not isinstance(value, (bool, Mapping)):
                raise ValueError(f"{spec.name}={value!r} must be a bool or a mapping of VecNormalize's keywords")
            elif spec.metadata["kind"] == "callbacks":
                _check_callbacks(value)
        check_vec_env_kwargs(self.vec_env_kwargs)


#: keywords of make_vec_env that a zoo entry may set through ``vec_env_kwargs``
VEC_ENV_KEYS = ("stagger_time_limits", "backend", "shield", "shield_responsibility")


def check_vec_env_kwargs(value: Mapping[str, Any] | None) -> dict[str, Any]:
    """Validate a zoo entry's ``vec_env_kwargs`` (keywords of :func:`~sb3_multisoc.vec_env.make_vec_env`)."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"vec_env_kwargs={value!r} must be a mapping; allowed keys: {list(VEC_ENV_KEYS)}")
    for key in value:
        if key not in VEC_ENV_KEYS:
            hint = difflib.get_close_matches(str(key), VEC_ENV_KEYS, n=1)
            extra = f" Did you mean {hint[0]!r}?" if hint else ""
            raise ValueError(f"unknown vec_env_kwargs key {key!r}; allowed: {list(VEC_ENV_KEYS)}.{extra}")
    return dict(value)


def _yaml_number(name: str, value: str) -> float:
    try:
        return float(value)
    except ValueError:
        raise ValueError(f"{name}={value!r} must be a real number") from None


#: the keys of a zoo entry that are not keywords of the algorithm's constructor (derived from EntrySpec)
ZOO_KEYS = frozenset(
    {"env", "n_timesteps", "policy", "n_envs", "env_kwargs", "train_env_kwargs", "vec_env_kwargs", "normalize",
     "callback", "frame_stack"}
    | {"run_callbacks"}  # written by train into a run's config.yml: the callbacks it ran (a record, not read back)
)
_DECLARED = frozenset(f.name for f in dataclasses.fields(EntrySpec)) - {"algo_kwargs"}


def _constructor_keys(algo: str) -> set[str]:
    params = inspect.signature(algo_class(algo).__init__).parameters
    return set(params) - {"self", "env", "policy", "kwargs", "_init_setup_model"}


def entry_keys(algo: str) -> set[str]:
    """Every key a zoo entry of ``algo`` may have: the zoo's own and the algorithm's constructor keywords."""
    return _constructor_keys(algo) | set(ZOO_KEYS)


def _unknown(key: str, allowed: set[str], where: str, what: str = "hyperparameter") -> ValueError:
    hint = difflib.get_close_matches(key, sorted(allowed), n=1)
    extra = f" Did you mean {hint[0]!r}?" if hint else ""
    return ValueError(f"unknown {what} {key!r} in {where}.{extra}")


def check_entry(algo: str, params: Mapping[str, Any], where: str = "hyperparams") -> EntrySpec:
    """Check a zoo entry against :class:`EntrySpec` and the algorithm's constructor.

    :param algo: zoo algorithm name (``recurrent_ppo``)
    :param params: the entry, or overrides of one (dotted keys are checked by their first part)
    :param where: where the entry comes from, for the messages (``recurrent_ppo.yml:R5H20``)
    :return: the entry as an :class:`EntrySpec`
    :raises ValueError: for an unknown key (with a suggestion) or a value out of its range, naming both
    """
    allowed = entry_keys(algo)
    declared: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    for key, value in params.items():
        top = str(key).split(".")[0]
        if top not in allowed:
            raise _unknown(top, allowed, where)
        if top == "run_callbacks" or "." in str(key):
            continue
        (declared if top in _DECLARED else extra)[top] = value
    try:
        return EntrySpec(**declared, algo_kwargs=extra)
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None


def _check_callbacks(value: Any) -> None:
    """The zoo's ``callback``: each dotted path imports, and its keywords are the class's."""
    for item in value if isinstance(value, list) else [value]:
        if isinstance(item, str):
            path, kwargs = item, {}
        elif isinstance(item, Mapping) and len(item) == 1:
            (path, kwargs), = item.items()
            kwargs = kwargs or {}
            if not isinstance(kwargs, Mapping):
                raise ValueError(f"callback {path!r}: its keywords {kwargs!r} must be a mapping")
        else:
            raise ValueError(f"callback entry {item!r} must be a dotted path or a {{path: kwargs}} mapping")
        cls = resolve(path)
        _check_keywords(cls, kwargs, f"callback {path}")


def _accepted_keywords(cls: type) -> tuple[set[str], bool]:
    """The keywords ``cls(...)`` takes, following ``**kwargs`` up the MRO; and whether anything is allowed (a
    ``**kwargs`` that reaches no named parameter list, e.g. a C extension)."""
    names: set[str] = set()
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        try:
            parameters = inspect.signature(init).parameters
        except (TypeError, ValueError):
            return names, True
        names |= {n for n, p in parameters.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
        if not any(p.kind == p.VAR_KEYWORD for p in parameters.values()):
            return names - {"self"}, False
    return names - {"self"}, False


def _check_keywords(cls: type, kwargs: Mapping[str, Any], what: str, skip: frozenset[str] = frozenset()) -> None:
    allowed, anything = _accepted_keywords(cls)
    if anything:
        return
    # a graph policy also takes each size of its presets as a keyword (RecurrentGraphPolicy.architectures)
    for preset in getattr(cls, "architectures", {}).values():
        allowed |= set(preset)
    allowed -= skip
    for key in kwargs:
        if key not in allowed:
            raise _unknown(str(key), allowed, what, what="keyword")


#: policy keywords that the algorithm passes itself
_POLICY_POSITIONAL = frozenset({"observation_space", "action_space", "lr_schedule"})


def check_policy_kwargs(algo: str, policy: Any, policy_kwargs: Mapping[str, Any] | None,
                        where: str = "policy_kwargs") -> None:
    """Check ``policy_kwargs`` against the policy class's constructor, with a suggestion for a typo.

    :param algo: zoo algorithm name
    :param policy: the policy alias (``MultiSocPolicy``) or class
    :param policy_kwargs: the entry's ``policy_kwargs``
    :param where: where they come from, for the message
    """
    if not policy_kwargs:
        return
    cls = algo_class(algo)
    policy_class = cls.policy_aliases.get(policy, policy) if isinstance(policy, str) else policy
    if not isinstance(policy_class, type):
        return  # a dotted path the algorithm resolves itself
    _check_keywords(policy_class, policy_kwargs, where, skip=_POLICY_POSITIONAL)


def apply_overrides(base: Mapping[str, Any], overrides: Mapping[str, Any], where: str = "overrides") -> dict[str, Any]:
    """``base`` with ``overrides`` applied, in order; the inputs are left unchanged.

    A dotted key (``policy_kwargs.n_head``) sets one nested field and keeps the mapping's other fields (a
    missing or None mapping on the way is created); a mapping value is merged into the mapping it replaces,
    recursively (``reward: {goal_reward: 10}`` keeps the other ``reward`` keys); anything else replaces.

    :param base: the entry, or env config overrides
    :param overrides: ``{key or dotted key: value}``
    :param where: where the overrides come from, for the message
    :raises ValueError: if a dotted key goes through a value that is not a mapping
    """
    merged = copy.deepcopy(dict(base))
    for key, value in overrides.items():
        *parents, leaf = str(key).split(".")
        if not leaf or not all(parents):
            raise ValueError(f"{where}: the key {key!r} has an empty part")
        node = merged
        for depth, part in enumerate(parents):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            elif not isinstance(child, dict):
                if not isinstance(child, Mapping):
                    path = ".".join(parents[:depth + 1])
                    raise ValueError(f"{where}: {key!r} sets a field of {path!r}, but {path} is {child!r}, "
                                     "not a mapping")
                child = node[part] = dict(child)
            node = child
        if isinstance(value, Mapping) and isinstance(node.get(leaf), Mapping):
            node[leaf] = _merge(node[leaf], value)
        else:
            node[leaf] = copy.deepcopy(value)
    return merged


def _merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


@dataclass(frozen=True, kw_only=True)
class RunSettings:
    """The infrastructure of a run (``train``'s options): none of it shapes what the run learns, except the seed.

    :param seed: random seed (>= 0), or None for a random one
    :param eval_freq: agent-steps between periodic evaluations (>= 0; 0: none)
    :param eval_episodes: episodes per periodic evaluation (>= 1)
    :param eval_seed: seed of the periodic evaluations' first episode (>= 0)
    :param save_freq: agent-steps between checkpoints (>= 0; 0: none)
    :param num_cpus: worker processes for the simulator copies (>= 0)
    :param num_threads: torch intra-op threads (>= 0; 0: torch's default)
    :param rollout_threads: torch threads while collecting rollouts (>= 0; 0: ``num_threads`` for both)
    :param update_workers: worker processes sharing each PPO minibatch (>= 0)
    :param stop_at: stop at the first rollout boundary at or after this many agent-steps (>= 0), or None
    """

    seed: int | None = field(default=None, metadata={**_check("int", 0), "optional": True})
    eval_freq: int = field(default=0, metadata=_check("int", 0))
    eval_episodes: int = field(default=20, metadata=_check("int", 1))
    eval_seed: int = field(default=1_000_000, metadata=_check("int", 0))
    save_freq: int = field(default=0, metadata=_check("int", 0))
    num_cpus: int = field(default=0, metadata=_check("int", 0))
    num_threads: int = field(default=0, metadata=_check("int", 0))
    rollout_threads: int = field(default=0, metadata=_check("int", 0))
    update_workers: int = field(default=0, metadata=_check("int", 0))
    stop_at: int | None = field(default=None, metadata={**_check("int", 0), "optional": True})

    def __post_init__(self) -> None:
        for spec in dataclasses.fields(self):
            value = getattr(self, spec.name)
            if value is None and spec.metadata.get("optional"):
                continue
            spec.metadata["check"].validate(spec.name, value)

