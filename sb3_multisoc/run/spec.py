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

import contextlib
import contextvars
import copy
import dataclasses
import difflib
import importlib
import inspect
import math
import reprlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from multicrowdnav.schema import Check

__all__ = ["ALGOS", "EVAL_SEED", "EntrySpec", "LinearToZero", "RunSettings", "accepts", "algo_class", "apply_overrides",
           "callback_items", "check_entry", "check_policy_kwargs", "did_you_mean", "entry_keys", "parse_schedule",
           "policy_class", "resolve"]


#: algorithms the launcher knows, by zoo name
ALGOS = {
    "recurrent_ppo": "sb3_contrib.RecurrentPPO",
    "ppo": "stable_baselines3.PPO",
}

#: the default seed of a run's periodic evaluations: disjoint from every test set of the docs (seeds 1000 and 100000
#: and the 1000 episodes after each), so that the best checkpoint is chosen on validation episodes only
EVAL_SEED = 1_000_000
#: the evaluation seed of a run directory whose ``args.yml`` has none (written before ``--eval-seed`` existed)
LEGACY_EVAL_SEED = 1000

#: the packages whose classes a file that is data (a run directory's ``config.yml``) may name
TRUSTED_PACKAGES = ("stable_baselines3", "sb3_contrib", "sb3_multisoc", "multicrowdnav")
#: the flag of ``train`` that says a run directory is trusted (its dotted paths may name any class)
TRUST_FLAG = "--trust-run"
#: what each kind of dotted path must name when it comes from data: the base class it must derive from, and the
#: packages it may come from (activations and optimizers are torch's)
_KINDS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "callback": ("callbacks", "stable_baselines3.common.callbacks:BaseCallback", TRUSTED_PACKAGES),
    "activation_fn": ("activation modules", "torch.nn:Module", ("torch", *TRUSTED_PACKAGES)),
    "optimizer_class": ("optimizers", "torch.optim:Optimizer", ("torch", *TRUSTED_PACKAGES)),
    "features_extractor_class": ("features extractors", "stable_baselines3.common.torch_layers:BaseFeaturesExtractor",
                                 TRUSTED_PACKAGES),
}
#: the source of the dotted paths being resolved when it is data (see :func:`untrusted`), else None
_UNTRUSTED: contextvars.ContextVar[str | None] = contextvars.ContextVar("untrusted_source", default=None)


@contextlib.contextmanager
def untrusted(source: str) -> Iterator[None]:
    """Within the block, :func:`resolve` treats every dotted path as coming from ``source``, a file that is data
    (a run directory's ``config.yml``): it resolves only classes of :data:`TRUSTED_PACKAGES` (and torch's
    activations and optimizers) of the kind the key needs, and refuses anything else naming the key, the path and
    :data:`TRUST_FLAG`.

    :param source: the file the paths come from, for the messages
    """
    token = _UNTRUSTED.set(source)
    try:
        yield
    finally:
        _UNTRUSTED.reset(token)


def did_you_mean(word: Any, choices: Any) -> str:
    """`` Did you mean 'x'?`` for the closest of ``choices`` to ``word``, or ``""`` when none is close: the tail
    of every "unknown key" message of the launcher.

    :param word: what was given
    :param choices: what is allowed (strings)
    """
    hint = difflib.get_close_matches(str(word), [str(choice) for choice in choices], n=1)
    return f" Did you mean {hint[0]!r}?" if hint else ""


def accepts(check: Callable[..., Any], *args: Any) -> bool:
    """Whether ``check(*args)`` passes: False where it raises ``ValueError`` (the launcher's checks do).

    :param check: a check that raises ``ValueError`` for a bad value
    :param args: what it checks
    """
    try:
        check(*args)
    except ValueError:
        return False
    return True


def _within(module: str, packages: tuple[str, ...]) -> bool:
    return any(module == package or module.startswith(package + ".") for package in packages)


def resolve(path: str, kind: str | None = None, key: str | None = None) -> Any:
    """Import ``"package.module.Name"`` and return ``Name`` (no ``eval``): exactly one attribute of a module that
    ``import_module`` imports, never an attribute of an attribute.

    A path of a file the user wrote (``-conf``) may name any class, as in the zoo. Within :func:`untrusted` (a run
    directory's ``config.yml``) it must name a class defined in :data:`TRUSTED_PACKAGES` that derives from the
    base class of ``kind``.

    :param path: the dotted path
    :param kind: what it must be when it comes from data: ``callback``, ``activation_fn``, ``optimizer_class`` or
        ``features_extractor_class`` (None: a path of the launcher's own, such as :data:`ALGOS`)
    :param key: the key that gives it (``callback``, ``policy_kwargs.activation_fn``), for the messages
    :raises ValueError: if the module or attribute does not exist, or (from data) it is not an allowed class
    """
    named = f"{key}={path!r}" if key else repr(path)
    if not isinstance(path, str) or "." not in path:
        raise ValueError(f"{named} is not a dotted path such as "
                         "'sb3_multisoc.run.callbacks.GumbelTemperatureCallback'")
    source = _UNTRUSTED.get()
    noun, base_path, packages = _KINDS.get(kind or "", ("classes", "", TRUSTED_PACKAGES))
    module_name, _, attribute = path.rpartition(".")
    refused = (f"{named} is refused: {source} is in a run directory, which is data, and {key or 'its paths'} may "
               f"only name {noun} defined in {', '.join(packages)}"
               f"{f' (subclasses of {base_path})' if base_path else ''}; if you trust who wrote the run directory, "
               f"continue it with {TRUST_FLAG}")
    if source is not None and not _within(module_name, packages):  # nothing else is even imported
        raise ValueError(refused)
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"cannot import {module_name!r} for {named}: {error}") from error
    if not hasattr(module, attribute):
        hint = difflib.get_close_matches(attribute, dir(module), n=1)  # (the hint names the whole path)
        extra = f" Did you mean {module_name}.{hint[0]}?" if hint else ""
        raise ValueError(f"{module_name!r} has no attribute {attribute!r} ({named}).{extra}")
    value = getattr(module, attribute)
    if source is not None:
        base = None
        if base_path:
            base_module, _, base_name = base_path.partition(":")
            base = getattr(importlib.import_module(base_module), base_name)
        if not (isinstance(value, type) and _within(getattr(value, "__module__", "") or "", packages)
                and (base is None or issubclass(value, base))):
            raise ValueError(refused)
    return value


def parse_schedule(value: Any, key: str = "schedule") -> Any:
    """``lin_3e-4`` -> linear schedule from 3e-4 to 0 (as in the zoo); numbers pass through.

    :param value: a number or a schedule string
    :param key: the hyperparameter it is, for the message
    :raises ValueError: for a schedule whose initial value is not a finite number > 0, naming ``key``
    """
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            initial = float(value[4:])
        except ValueError:
            initial = math.nan
        if not (math.isfinite(initial) and initial > 0):
            raise ValueError(f"{key}={value!r} is not a schedule: it must look like 'lin_3e-4', a linear schedule "
                             "from a finite initial value > 0 down to 0")

        return LinearToZero(initial)
    return value


@dataclasses.dataclass(frozen=True)
class LinearToZero:
    """The zoo's ``lin_<initial>`` schedule: ``initial`` at the start of training, 0 at its end.

    A class, not a closure, so that a model saves it as data (its name and ``initial``), which the restricted
    unpickler of :mod:`sb3_multisoc.run.safe_load` reads back without running code.

    :param initial: the value at the start of training (progress remaining 1)
    """

    initial: float

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial

    def __repr__(self) -> str:
        return f"lin_{self.initial!r}"


def algo_class(algo: str) -> type:
    """The algorithm class of a zoo name (:data:`ALGOS`), with the policy aliases of this package registered
    (importing any module of the package imports its root, which registers them).

    :raises ValueError: for an unknown name, with a suggestion
    """
    if algo not in ALGOS:
        raise ValueError(f"--algo={algo!r} is not supported; choose one of {sorted(ALGOS)}.{did_you_mean(algo, ALGOS)}")
    return resolve(ALGOS[algo])


def policy_class(algo: str, policy: Any) -> Any:
    """The class a zoo entry's ``policy`` names: an alias of the algorithm (``MultiSocPolicy``) or a class as it is;
    any other string is returned as it is (a dotted path the algorithm resolves itself).

    :param algo: zoo algorithm name
    :param policy: the entry's ``policy``
    """
    return algo_class(algo).policy_aliases.get(policy, policy) if isinstance(policy, str) else policy


def callback_items(entry: Any) -> list[Any]:
    """The zoo's ``callback`` value as a list of its items (each a dotted path or a ``{path: kwargs}`` mapping):
    None is no callback, a single item a list of one.

    :param entry: the entry's ``callback``
    """
    return list(entry) if isinstance(entry, list) else [] if entry is None else [entry]


def _check(kind: str, low: Any = None, high: Any = None, *, low_inclusive: bool = True) -> dict[str, Check]:
    return {"check": Check(kind, low, high, low_inclusive)}


def _real(low: float | None, high: float | None = None, *, low_inclusive: bool = True, schedule: bool = False,
          optional: bool = False, zoo: bool = False) -> Any:
    """A real hyperparameter; ``schedule``: also a zoo schedule string such as ``lin_3e-4``; ``optional``: None
    allowed (the algorithm's "off"); ``zoo``: a key of the zoo's own, not a keyword of the algorithm."""
    return field(default=None, metadata={**_check("real", low, high, low_inclusive=low_inclusive),
                                         "schedule": schedule, "optional": optional, "zoo": zoo})


def _int(low: int, high: int | None = None, *, optional: bool = False, zoo: bool = False) -> Any:
    return field(default=None, metadata={**_check("int", low, high), "optional": optional, "zoo": zoo})


def _bool() -> Any:
    return field(default=None, metadata={**_check("bool"), "optional": False})


def _any(doc_kind: str, *, zoo: bool = False) -> Any:
    """A field checked by its own function in :meth:`EntrySpec.__post_init__` (``doc_kind`` names its type)."""
    return field(default=None, metadata={"kind": doc_kind, "zoo": zoo})


@dataclass(frozen=True, kw_only=True)
class EntrySpec:
    """One zoo entry (rl-baselines3-zoo format): everything that shapes a run's learning. A field left at None
    is not in the entry (the algorithm's or the launcher's default applies). Each field's allowed values are
    declared once, in its metadata (``Check``); a bad value is one error naming the key, the value and the range.

    The zoo's own keys (:data:`ZOO_KEYS`):

    :param env: the env id (``R5H20``) of an entry whose name is not one
    :param n_timesteps: the budget [agent-steps] (0 saves the initial model)
    :param policy: the policy: an alias (``MultiSocPolicy``, ``AttnGraphPolicy``, ``MultiInputLstmPolicy``...)
    :param n_envs: simulator copies; each adds one sub-env per robot
    :param env_kwargs: env config overrides (:func:`multicrowdnav.make_config`'s keywords)
    :param train_env_kwargs: env config overrides of the training env only, merged over ``env_kwargs``
    :param vec_env_kwargs: keywords of :func:`~sb3_multisoc.vec_env.make_vec_env`, those of :data:`VEC_ENV_KEYS`
    :param normalize: VecNormalize: a bool, or a mapping of its keywords (:data:`NORMALIZE_KEYS`)
    :param callback: a dotted class path, a list of them, or ``{path: kwargs}`` mappings
    :param frame_stack: frames to stack
    :param policy_kwargs: keywords of the policy class (checked against its signature; ``activation_fn``,
        ``optimizer_class`` and ``features_extractor_class`` as dotted class paths)

    The hyperparameters of the PPO family, declared for their ranges (any other keyword of the algorithm's
    constructor is allowed as it is):

    :param n_steps: rollout length per sub-env
    :param batch_size: minibatch size [agent-steps]
    :param n_epochs: epochs per update
    :param learning_rate: a number, or a schedule (``lin_3e-4``)
    :param gamma: discount
    :param gae_lambda: GAE's lambda
    :param clip_range: a number, or a schedule
    :param clip_range_vf: a number, a schedule, or None (no value clipping)
    :param ent_coef: entropy coefficient
    :param vf_coef: value loss coefficient
    :param max_grad_norm: gradient clipping norm
    :param target_kl: early-stopping KL, or None
    :param normalize_advantage: normalise the advantages per minibatch
    :param algo_kwargs: the entry's other keywords of the algorithm's constructor
    """

    env: str | None = _any("str", zoo=True)
    n_timesteps: float | None = _real(0.0, 1e12, zoo=True)
    policy: str | None = _any("str", zoo=True)
    n_envs: int | None = _int(1, 4096, zoo=True)
    env_kwargs: Mapping[str, Any] | None = _any("mapping", zoo=True)
    train_env_kwargs: Mapping[str, Any] | None = _any("mapping", zoo=True)
    vec_env_kwargs: Mapping[str, Any] | None = _any("mapping", zoo=True)
    normalize: bool | Mapping[str, Any] | None = _any("bool or mapping", zoo=True)
    callback: Any = _any("callbacks", zoo=True)
    frame_stack: int | None = _int(1, 64, zoo=True)
    policy_kwargs: Mapping[str, Any] | None = _any("mapping")
    n_steps: int | None = _int(1, 100_000)
    batch_size: int | None = _int(1, 100_000_000)
    n_epochs: int | None = _int(1, 10_000)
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
                if spec.metadata.get("schedule") and isinstance(value, str) and value.startswith("lin_"):
                    parse_schedule(value, spec.name)  # 'lin_3e-4' or an error naming the key and the value
                    continue
                if isinstance(value, str) and spec.metadata["check"].kind == "real":
                    value = _yaml_number(spec.name, value)  # YAML reads 1e-4 (no dot) as a string
                spec.metadata["check"].validate(spec.name, value)
            elif spec.metadata["kind"] == "str" and not isinstance(value, str):
                raise ValueError(f"{spec.name}={value!r} must be a string")
            elif spec.metadata["kind"] == "mapping" and not isinstance(value, Mapping):
                raise ValueError(f"{spec.name}={value!r} must be a mapping")
            elif spec.metadata["kind"] == "bool or mapping":
                _check_normalize(value)
            elif spec.metadata["kind"] == "callbacks":
                _check_callbacks(value)
        check_vec_env_kwargs(self.vec_env_kwargs)
        check_class_paths(self.policy_kwargs)


#: the keywords of VecNormalize that ``normalize`` may set, with their checks (``norm_obs_keys``: a list of names)
NORMALIZE_KEYS: dict[str, Check | None] = {
    "training": Check("bool"), "norm_obs": Check("bool"), "norm_reward": Check("bool"),
    "clip_obs": Check("real", 0.0, None, low_inclusive=False), "clip_reward": Check("real", 0.0, None,
                                                                                     low_inclusive=False),
    "gamma": Check("real", 0.0, 1.0), "epsilon": Check("real", 0.0, 1.0, low_inclusive=False), "norm_obs_keys": None,
}


def _check_normalize(value: Any) -> None:
    """The zoo's ``normalize``: a bool, or a mapping of VecNormalize's keywords (:data:`NORMALIZE_KEYS`)."""
    if isinstance(value, bool):
        return
    if not isinstance(value, Mapping):
        raise ValueError(f"normalize={value!r} must be a bool or a mapping of VecNormalize's keywords "
                         f"{list(NORMALIZE_KEYS)}")
    for key, item in value.items():
        if key not in NORMALIZE_KEYS:
            raise ValueError(f"normalize has the key {_short(key)}, not a keyword of VecNormalize; allowed: "
                             f"{list(NORMALIZE_KEYS)}.{did_you_mean(key, NORMALIZE_KEYS)}")
        check = NORMALIZE_KEYS[key]
        if check is not None:
            check.validate(f"normalize.{key}", item)
        elif item is not None and not (isinstance(item, list) and all(isinstance(k, str) for k in item)):
            raise ValueError(f"normalize.norm_obs_keys={item!r} must be a list of observation keys such as ['ego']")


#: the keywords of ``policy_kwargs`` that name a class by its dotted path (resolved by :func:`resolve`)
CLASS_PATH_KEYS = ("activation_fn", "optimizer_class", "features_extractor_class")


def check_class_paths(policy_kwargs: Mapping[str, Any] | None) -> None:
    """Each dotted class path of ``policy_kwargs`` (:data:`CLASS_PATH_KEYS`) resolves to a class of its kind."""
    for key in CLASS_PATH_KEYS:
        value = (policy_kwargs or {}).get(key)
        if value is not None and not isinstance(value, type):
            resolve(value, kind=key, key=f"policy_kwargs.{key}")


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
            raise ValueError(f"unknown vec_env_kwargs key {key!r}; allowed: {list(VEC_ENV_KEYS)}."
                             f"{did_you_mean(key, VEC_ENV_KEYS)}")
    return dict(value)


def _yaml_number(name: str, value: str) -> float:
    try:
        return float(value)
    except ValueError:
        raise ValueError(f"{name}={value!r} must be a real number") from None


_DECLARED = frozenset(f.name for f in dataclasses.fields(EntrySpec)) - {"algo_kwargs"}
#: the keys of a zoo entry that are not keywords of the algorithm's constructor: the fields of :class:`EntrySpec`
#: marked as the zoo's own, and ``run_callbacks``, which train writes into a run's ``config.yml`` (the callbacks it
#: ran: a record, not read back)
ZOO_KEYS = frozenset(f.name for f in dataclasses.fields(EntrySpec) if f.metadata.get("zoo")) | {"run_callbacks"}


#: keywords of the algorithm's constructor that ``train`` passes itself, with the option that sets each
TRAIN_SETS = {"seed": "train's --seed", "verbose": "train's --verbose", "device": "train's --device",
              "tensorboard_log": "train's -tb"}


def _constructor_keys(algo: str) -> set[str]:
    params = inspect.signature(algo_class(algo).__init__).parameters
    return set(params) - {"self", "env", "policy", "kwargs", "_init_setup_model"} - set(TRAIN_SETS)


def entry_keys(algo: str) -> set[str]:
    """Every key a zoo entry of ``algo`` may have: the zoo's own and the algorithm's constructor keywords."""
    return _constructor_keys(algo) | set(ZOO_KEYS)


def _unknown(key: str, allowed: set[str], where: str, what: str = "hyperparameter") -> ValueError:
    return ValueError(f"unknown {what} {key!r} in {where}.{did_you_mean(key, sorted(allowed))}")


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
    if not isinstance(params, Mapping):
        raise ValueError(f"{where}: an entry must be a mapping of hyperparameters, not {_short(params)}")
    for key, value in params.items():
        top = str(key).split(".")[0]
        if top in TRAIN_SETS:
            raise ValueError(f"{where}: {top}={_short(value)} is not a key of an entry: {TRAIN_SETS[top]} sets it")
        if top not in allowed:
            raise _unknown(top, allowed, where)
        if top == "run_callbacks" or "." in str(key):
            continue
        (declared if top in _DECLARED else extra)[top] = value
    try:
        return EntrySpec(**declared, algo_kwargs=extra)
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for messages about values that may be huge."""
    try:
        text = reprlib.repr(value)
    except RecursionError:
        text = f"<a {type(value).__name__}>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


_short = short_repr


def _check_callbacks(value: Any) -> None:
    """The zoo's ``callback``: each dotted path imports, and its keywords are the class's."""
    for item in callback_items(value):
        if isinstance(item, str):
            path, kwargs = item, {}
        elif isinstance(item, Mapping) and len(item) == 1:
            (path, kwargs), = item.items()
            kwargs = kwargs or {}
            if not isinstance(kwargs, Mapping):
                raise ValueError(f"callback {path!r}: its keywords {kwargs!r} must be a mapping")
        else:
            raise ValueError(f"callback entry {item!r} must be a dotted path or a {{path: kwargs}} mapping")
        cls = resolve(path, kind="callback", key="callback")
        if isinstance(cls, type):  # (a -conf file may name a factory function, as in the zoo)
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
    cls = policy_class(algo, policy)
    if not isinstance(cls, type):
        return  # a dotted path the algorithm resolves itself
    _check_keywords(cls, policy_kwargs, where, skip=_POLICY_POSITIONAL)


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
    eval_seed: int = field(default=EVAL_SEED, metadata=_check("int", 0))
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



#: the deepest nesting a YAML file of the launcher may have (zoo entries, grids, run directories' files nest a
#: handful of levels; a deeper one is a mistake or an attack, which would end in a RecursionError)
MAX_YAML_DEPTH = 32


def read_data_file(path: Any, what: str = "YAML file") -> Any:
    """:func:`~sb3_multisoc.files.read_yaml` (safe YAML: a ``!!python`` tag is refused), and one error line for a
    file nested deeper than :data:`MAX_YAML_DEPTH`.

    :param path: the file
    :param what: what the file is, for the error (``"grid file"``, ``"run arguments"``)
    :raises ValueError: naming the file
    """
    from ..files import read_yaml

    try:
        data = read_yaml(path, what)
    except RecursionError:
        data = None
        deep = True
    else:
        deep = _depth(data) > MAX_YAML_DEPTH
    if deep:
        raise ValueError(f"{what} {str(path)!r} nests lists or mappings more than {MAX_YAML_DEPTH} levels deep")
    return data


def _depth(value: Any) -> int:
    """The nesting depth of lists and mappings in ``value`` (iterative: no recursion limit)."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, Mapping):
            children: Any = item.values()
        elif isinstance(item, (list, tuple)):
            children = item
        else:
            continue
        deepest = max(deepest, depth)
        if deepest > MAX_YAML_DEPTH:
            return deepest
        stack.extend((child, depth + 1) for child in children)
    return deepest


def check_output_dir(path: Any, what: str, given: Any = None) -> None:
    """That the folder ``path`` is one outputs can go to, before any work: it is a folder, or it can be made
    (its nearest existing ancestor is a folder this process can write to).

    :param path: the folder
    :param what: the option that gives it (``--out-dir``, ``-f``), for the message
    :param given: the value of the option, if not ``path`` (a file in the folder)
    :raises ValueError: naming the option, the path and what is in the way
    """
    import os
    from pathlib import Path

    folder = Path(path)
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    named = f"{what} {str(path if given is None else given)!r}"
    if not existing.is_dir():
        raise ValueError(f"{named}: {str(existing)!r} is a file, not a folder, so nothing can be written there")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{named}: the folder {str(existing)!r} is not writable")


def check_output_file(path: Any, what: str) -> None:
    """:func:`check_output_dir` for the folder of the file ``path``, and that ``path`` is not a folder."""
    from pathlib import Path

    if Path(path).is_dir():
        raise ValueError(f"{what} {str(path)!r} is a folder; give a file name")
    check_output_dir(Path(path).parent, what, given=path)


#: the memory an observation takes in the vec env's arrays (its buffers, the copies handed to the policy and
#: VecNormalize), in observations per sub-env; and in the rollout buffer (the buffer, the minibatches' copies)
ENV_OBSERVATION_COPIES, BUFFER_OBSERVATION_COPIES = 4, 3
#: the memory a process needs besides its arrays (torch, numba and the interpreter) [bytes]
BASE_MEMORY = 500 * 2**20


def physical_memory() -> int | None:
    """This machine's physical memory [bytes], or None where the OS does not say."""
    import os

    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def memory_estimate(config: Any, n_copies: int = 1, n_steps: int = 0) -> dict[str, int]:
    """The memory a run of ``config`` needs, estimated from its sizes before anything is allocated [bytes].

    :param config: the env's :class:`~multicrowdnav.MultiCrowdNavConfig`
    :param n_copies: simulator copies (``n_envs``; evaluation workers)
    :param n_steps: the rollout length of a training run (0: no rollout buffer)
    :return: ``{"observation": one sub-env's observation, "envs": the vec env, "buffer": the rollout buffer,
        "total": both and the process}``
    """
    n_nodes = 1 + int(config.max_observed)
    node_size = 16 + 2 * int(config.n_predictions)  # at least node_feature_size, obstacles included
    observation = 4 * (n_nodes * n_nodes + n_nodes * node_size + n_nodes + 16)
    robots = max([int(config.n_robots), *getattr(config.scenes, "robots", ())])
    humans = int(config.n_humans)
    if config.scenes is not None:
        humans = max([humans, *(int(scene.n_humans[1]) for scene in config.scenes.scenes)])
    sub_envs = n_copies * robots
    # each copy's engine: pairwise distances of its entities and the humans' predictions
    entities = robots + humans
    engine = n_copies * 8 * (4 * entities * entities + entities * (int(config.n_predictions) + 1) * 4)
    envs = sub_envs * observation * ENV_OBSERVATION_COPIES + engine
    buffer = sub_envs * int(n_steps) * observation * BUFFER_OBSERVATION_COPIES
    return {"observation": observation, "envs": envs, "buffer": buffer, "total": envs + buffer + BASE_MEMORY}


def check_memory(config: Any, n_copies: int = 1, n_steps: int = 0, what: str = "the run") -> dict[str, int]:
    """Refuse a run that cannot fit in this machine's memory, with the numbers (:func:`memory_estimate`).

    :param config: the env's config
    :param n_copies: simulator copies
    :param n_steps: rollout length (0: none)
    :param what: what runs, for the message (``"train's run"``, ``"evaluate"``)
    :return: the estimate
    :raises ValueError: when the estimate exceeds the physical memory
    """
    estimate = memory_estimate(config, n_copies, n_steps)
    available = physical_memory()
    if available is not None and estimate["total"] > available:
        robots = max([int(config.n_robots), *getattr(config.scenes, "robots", ())])
        gb = 2.0**30
        rollout = (f"; rollout buffer {n_copies} copies x {robots} robots x n_steps={n_steps} x "
                   f"{estimate['observation'] / 2**20:.3g} MB x {BUFFER_OBSERVATION_COPIES} = "
                   f"{estimate['buffer'] / gb:.3g} GB") if n_steps else ""
        raise ValueError(f"{what} needs about {estimate['total'] / gb:.3g} GB of memory, more than this machine's "
                         f"{available / gb:.3g} GB (one observation: {estimate['observation'] / 2**20:.3g} MB for "
                         f"max_observed={config.max_observed}; envs {n_copies} copies x {robots} robots: "
                         f"{estimate['envs'] / gb:.3g} GB{rollout}): lower n_envs, n_steps, max_observed or the "
                         "robots")
    return estimate
