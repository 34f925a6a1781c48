"""Loading SB3 model files as data: a restricted unpickler for the ``.zip``'s serialized items and for
``vecnormalize.pkl``.

An SB3 ``.zip`` stores some of the model's attributes (``policy_class``, the spaces, the schedules, ``_last_obs``,
...) cloudpickled in its ``data`` JSON, and ``VecNormalize.save`` writes a plain pickle: loading either with
``pickle``/``cloudpickle`` runs whatever code the file names. Here every such item is decoded by
:class:`RestrictedUnpickler`, which resolves only the exact ``(module, name)`` pairs of :data:`ALLOWED_GLOBALS`
(numpy arrays, dtypes and random generators, gymnasium spaces, SB3's ``RunningMeanStd``, ``VecNormalize`` and
schedules, ``collections.deque``/``OrderedDict``, and the policy classes of SB3, sb3-contrib and this project), and
builds only the ones marked as data: a policy class may be named (``policy_class``) but not called. Anything else,
cloudpickle's functions and code objects included, is refused with a one-line ``ValueError`` naming the file, the
item and the global. The decoded items then go to SB3's own ``load`` as ``custom_objects``, so cloudpickle never
runs; the ``.pth`` members are read by SB3 with ``torch.load(weights_only=True)``.

This keeps a file from running code when it is loaded. It does not make a model trustworthy: the network is still
whatever the file holds (see ``docs/guide.md``).
"""

from __future__ import annotations

import base64
import binascii
import importlib
import io
import json
import math
import pickle
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .integrity import RefusedFile, check_package_file

__all__ = ["ALLOWED_GLOBALS", "NotLoadedSchedule", "RestrictedUnpickler", "SavedAsCode", "load_sb3_zip",
           "load_vec_normalize", "read_zip_data", "restricted_loads", "run_schedules"]

#: the most bytes a model ``.zip`` may inflate to (all members); the shipped models are under 2 MB
MAX_ZIP_BYTES = 1 << 30

#: data: may be built (called, or instantiated with ``__new__``) with the pickle's arguments; each of these only
#: builds values from its arguments and calls no code that the pickle chooses
_DATA = {
    # numpy arrays, scalars and dtypes (numpy 2 names; numpy 1's ``numpy.core`` names resolve to the same objects)
    "numpy:dtype": "numpy:dtype",
    "numpy:ndarray": "numpy:ndarray",
    "numpy._core.multiarray:_reconstruct": "numpy._core.multiarray:_reconstruct",
    "numpy.core.multiarray:_reconstruct": "numpy._core.multiarray:_reconstruct",
    "numpy._core.multiarray:scalar": "numpy._core.multiarray:scalar",
    "numpy.core.multiarray:scalar": "numpy._core.multiarray:scalar",
    "numpy._core.numeric:_frombuffer": "numpy._core.numeric:_frombuffer",
    "numpy.core.numeric:_frombuffer": "numpy._core.numeric:_frombuffer",
    # numpy random generators (a gymnasium space pickles its np_random)
    "numpy.random._pickle:__generator_ctor": "numpy.random._pickle:__generator_ctor",
    "numpy.random._pickle:__bit_generator_ctor": "numpy.random._pickle:__bit_generator_ctor",
    "numpy.random._pickle:__randomstate_ctor": "numpy.random._pickle:__randomstate_ctor",
    "numpy.random._generator:Generator": "numpy.random._generator:Generator",
    "numpy.random.mtrand:RandomState": "numpy.random.mtrand:RandomState",
    "numpy.random._pcg64:PCG64": "numpy.random._pcg64:PCG64",
    "numpy.random._pcg64:PCG64DXSM": "numpy.random._pcg64:PCG64DXSM",
    "numpy.random._mt19937:MT19937": "numpy.random._mt19937:MT19937",
    "numpy.random._philox:Philox": "numpy.random._philox:Philox",
    "numpy.random._sfc64:SFC64": "numpy.random._sfc64:SFC64",
    "numpy.random.bit_generator:SeedSequence": "numpy.random.bit_generator:SeedSequence",
    "numpy.random.bit_generator:__pyx_unpickle_SeedSequence":
        "numpy.random.bit_generator:__pyx_unpickle_SeedSequence",
    # gymnasium spaces
    "gymnasium.spaces.box:Box": "gymnasium.spaces.box:Box",
    "gymnasium.spaces.dict:Dict": "gymnasium.spaces.dict:Dict",
    "gymnasium.spaces.discrete:Discrete": "gymnasium.spaces.discrete:Discrete",
    "gymnasium.spaces.multi_discrete:MultiDiscrete": "gymnasium.spaces.multi_discrete:MultiDiscrete",
    "gymnasium.spaces.multi_binary:MultiBinary": "gymnasium.spaces.multi_binary:MultiBinary",
    "gymnasium.spaces.tuple:Tuple": "gymnasium.spaces.tuple:Tuple",
    # containers
    "collections:deque": "collections:deque",
    "collections:OrderedDict": "collections:OrderedDict",
    # SB3: the observation statistics and the schedules (data classes with a __call__ of arithmetic)
    "stable_baselines3.common.running_mean_std:RunningMeanStd":
        "stable_baselines3.common.running_mean_std:RunningMeanStd",
    "stable_baselines3.common.vec_env.vec_normalize:VecNormalize":
        "stable_baselines3.common.vec_env.vec_normalize:VecNormalize",
    "stable_baselines3.common.utils:FloatSchedule": "stable_baselines3.common.utils:FloatSchedule",
    "stable_baselines3.common.utils:ConstantSchedule": "stable_baselines3.common.utils:ConstantSchedule",
    "stable_baselines3.common.utils:LinearSchedule": "stable_baselines3.common.utils:LinearSchedule",
    # the zoo's lin_ schedules as train builds them (a frozen dataclass: its initial value)
    "sb3_multisoc.run.spec:LinearToZero": "sb3_multisoc.run.spec:LinearToZero",
    # what load_model puts in place of a schedule saved as code (and a model re-saved from it pickles)
    "sb3_multisoc.run.safe_load:NotLoadedSchedule": "sb3_multisoc.run.safe_load:NotLoadedSchedule",
}

#: classes that a file may name (a model's ``policy_class``) but never call or instantiate
_CLASSES = {
    "stable_baselines3.common.policies:ActorCriticPolicy": "stable_baselines3.common.policies:ActorCriticPolicy",
    "stable_baselines3.common.policies:ActorCriticCnnPolicy":
        "stable_baselines3.common.policies:ActorCriticCnnPolicy",
    "stable_baselines3.common.policies:MultiInputActorCriticPolicy":
        "stable_baselines3.common.policies:MultiInputActorCriticPolicy",
    "sb3_contrib.common.recurrent.policies:RecurrentActorCriticPolicy":
        "sb3_contrib.common.recurrent.policies:RecurrentActorCriticPolicy",
    "sb3_contrib.common.recurrent.policies:RecurrentActorCriticCnnPolicy":
        "sb3_contrib.common.recurrent.policies:RecurrentActorCriticCnnPolicy",
    "sb3_contrib.common.recurrent.policies:RecurrentMultiInputActorCriticPolicy":
        "sb3_contrib.common.recurrent.policies:RecurrentMultiInputActorCriticPolicy",
    # this project's policies, where they live and where models saved by earlier layouts name them
    "sb3_multisoc.policies.multisoc:MultiSocPolicy": "sb3_multisoc.policies.multisoc:MultiSocPolicy",
    "sb3_multisoc.policies.attngraph:AttnGraphPolicy": "sb3_multisoc.policies.attngraph:AttnGraphPolicy",
    "sb3_multisoc.policies:MultiSocPolicy": "sb3_multisoc.policies.multisoc:MultiSocPolicy",
    "sb3_multisoc.policies:AttnGraphPolicy": "sb3_multisoc.policies.attngraph:AttnGraphPolicy",
    "sb3_multisoc.attngraph:AttnGraphPolicy": "sb3_multisoc.policies.attngraph:AttnGraphPolicy",
    "sb3_multisoc:MultiSocPolicy": "sb3_multisoc.policies.multisoc:MultiSocPolicy",
    "sb3_multisoc:AttnGraphPolicy": "sb3_multisoc.policies.attngraph:AttnGraphPolicy",
}

#: ``(module, name)`` as a pickle names it -> ``(where it is imported from, whether it may be built)``
ALLOWED_GLOBALS: dict[tuple[str, str], tuple[str, bool]] = {
    **{tuple(key.split(":")): (target, False) for key, target in _CLASSES.items()},  # type: ignore[misc]
    **{tuple(key.split(":")): (target, True) for key, target in _DATA.items()},  # type: ignore[misc]
}


def _import(target: str) -> Any:
    """The object of a table entry's ``module:name``."""
    module, name = target.split(":")
    return getattr(importlib.import_module(module), name)  # one attribute: no walking through dotted names


def _checked_reconstruct(reconstruct: Callable[..., Any]) -> Callable[..., Any]:
    """numpy's ``_reconstruct`` only as pickles use it: an empty array that ``__setstate__`` then fills from the
    pickle's bytes (any other shape would allocate memory that the file does not hold)."""

    def _reconstruct(subtype: Any, shape: Any, dtype: Any) -> Any:
        import numpy as np

        if subtype is not np.ndarray or not isinstance(shape, tuple) or math.prod(int(n) for n in shape) != 0:
            raise pickle.UnpicklingError(f"numpy _reconstruct({getattr(subtype, '__name__', subtype)!r}, {shape!r}): "
                                         "only an empty ndarray (what numpy pickles) is allowed")
        return reconstruct(subtype, shape, dtype)

    return _reconstruct


def _checked_bit_generator_ctor(ctor: Callable[..., Any]) -> Callable[..., Any]:
    """numpy's pickling helper calls any class it is given: here only a bit generator's (or its name)."""

    def __bit_generator_ctor(bit_generator: Any = "MT19937") -> Any:
        from numpy.random.bit_generator import BitGenerator

        if not (isinstance(bit_generator, str) or (isinstance(bit_generator, type)
                                                  and issubclass(bit_generator, BitGenerator))):
            raise pickle.UnpicklingError(f"numpy __bit_generator_ctor({bit_generator!r}): not a bit generator")
        return ctor(bit_generator)

    return __bit_generator_ctor


def _checked_generator_ctor(ctor: Callable[..., Any]) -> Callable[..., Any]:
    """numpy's ``__generator_ctor``/``__randomstate_ctor`` call the callable they are given: here only numpy's
    own bit generator helper."""

    def __generator_ctor(bit_generator_name: Any = "MT19937", bit_generator_ctor: Any = None) -> Any:
        from numpy.random.bit_generator import BitGenerator

        if isinstance(bit_generator_name, BitGenerator):
            return ctor(bit_generator_name)
        helper = _checked_bit_generator_ctor(_import("numpy.random._pickle:__bit_generator_ctor"))
        if bit_generator_ctor is not None and getattr(bit_generator_ctor, "__name__", "") != "__bit_generator_ctor":
            raise pickle.UnpicklingError("numpy generator pickle with a bit generator helper of its own")
        return ctor(bit_generator_name, helper)

    return __generator_ctor


#: the entries that are wrapped in a check of their arguments
_WRAPPED: dict[str, Callable[[Callable[..., Any]], Callable[..., Any]]] = {
    "numpy._core.multiarray:_reconstruct": _checked_reconstruct,
    "numpy.random._pickle:__bit_generator_ctor": _checked_bit_generator_ctor,
    "numpy.random._pickle:__generator_ctor": _checked_generator_ctor,
    "numpy.random._pickle:__randomstate_ctor": _checked_generator_ctor,
}


class RefusedGlobal(pickle.UnpicklingError):
    """A pickle names a global that :data:`ALLOWED_GLOBALS` does not allow (or calls one it may only name)."""


class RestrictedUnpickler(pickle._Unpickler):  # type: ignore[name-defined,misc]
    """An unpickler that resolves only :data:`ALLOWED_GLOBALS` and builds only its data entries.

    Built on the pure-Python unpickler so that, besides ``find_class``, the opcodes that call something (``REDUCE``,
    ``NEWOBJ``, ``NEWOBJ_EX``, ``INST``, ``OBJ``) and ``BUILD`` can be checked: a callable must be one of the data
    entries, and ``BUILD`` may not set attributes on an allowed class or function itself. Extension codes
    (``copyreg``'s registry) and persistent ids are refused.
    """

    dispatch = dict(pickle._Unpickler.dispatch)  # type: ignore[attr-defined]

    def __init__(self, file: Any) -> None:
        super().__init__(file)
        self._buildable: dict[int, Any] = {}
        self._named: dict[int, Any] = {}

    def find_class(self, module: str, name: str) -> Any:
        entry = ALLOWED_GLOBALS.get((module, name))
        if entry is None:
            raise RefusedGlobal(f"{module}.{name}")
        target, buildable = entry
        value = _import(target)
        if target in _WRAPPED:
            value = _WRAPPED[target](value)
        (self._buildable if buildable else self._named)[id(value)] = value
        return value

    def _check_call(self, func: Any) -> None:
        if id(func) not in self._buildable:
            what = getattr(func, "__qualname__", type(func).__qualname__)
            module = getattr(func, "__module__", "?")
            raise RefusedGlobal(f"{module}.{what} (called; it may only be named)" if id(func) in self._named
                                else f"{module}.{what} (called; not a global of the file)")

    def get_extension(self, code: int) -> None:
        raise RefusedGlobal(f"copyreg extension code {code}")

    def persistent_load(self, pid: Any) -> Any:
        raise RefusedGlobal(f"persistent id {pid!r}")

    def _instantiate(self, klass: Any, args: list[Any]) -> None:
        self._check_call(klass)
        super()._instantiate(klass, args)

    def load_reduce(self) -> None:
        self._check_call(self.stack[-2])
        super().load_reduce()

    def load_newobj(self) -> None:
        self._check_call(self.stack[-2])
        super().load_newobj()

    def load_newobj_ex(self) -> None:
        self._check_call(self.stack[-3])
        super().load_newobj_ex()

    def load_build(self) -> None:
        target = self.stack[-2]
        if id(target) in self._buildable or id(target) in self._named or isinstance(target, type):
            raise RefusedGlobal(f"BUILD on {getattr(target, '__qualname__', target)!r} (sets attributes of a "
                                "class or function, not of an object the file holds)")
        super().load_build()

    dispatch[pickle.REDUCE[0]] = load_reduce
    dispatch[pickle.NEWOBJ[0]] = load_newobj
    dispatch[pickle.NEWOBJ_EX[0]] = load_newobj_ex
    dispatch[pickle.BUILD[0]] = load_build


class SavedAsCode(RefusedFile):
    """An item refused because it is a function pickled with its code (cloudpickle's function builders): what
    :func:`load_sb3_zip` may replace (a schedule), unlike any other refused global."""


def restricted_loads(data: bytes, where: str) -> Any:
    """Unpickle ``data`` with :class:`RestrictedUnpickler`.

    :param where: the file (and item) in the error message
    :raises ValueError: naming ``where`` and the refused global, or what else is wrong with the pickle
    """
    try:
        return RestrictedUnpickler(io.BytesIO(data)).load()
    except RefusedGlobal as error:
        kind = SavedAsCode if str(error).startswith("cloudpickle.") else RefusedFile
        raise kind(f"{where}: refusing the global {error}, which model files may not use (allowed: numpy "
                         "arrays and generators, gymnasium spaces, SB3's statistics, schedules and policy classes; "
                         "sb3_multisoc.run.safe_load.ALLOWED_GLOBALS)") from None
    except RecursionError:
        raise RefusedFile(f"{where}: the pickle is nested too deeply") from None
    except MemoryError:
        raise RefusedFile(f"{where}: the pickle asks for more memory than there is") from None
    except Exception as error:  # noqa: BLE001 - a damaged pickle fails in many ways
        raise RefusedFile(f"{where}: not a readable pickle ({type(error).__name__}: {error})") from None


def _zip_document(path: Path) -> dict[str, Any]:
    """The ``data`` JSON of an SB3 ``.zip``, its items undecoded (the archive's size checked first)."""
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
            total = sum(info.file_size for info in infos)
            if total > MAX_ZIP_BYTES:
                raise RefusedFile(f"{path}: its members inflate to {total} bytes, more than the {MAX_ZIP_BYTES} "
                                 "a model file may")
            if "data" not in {info.filename for info in infos}:
                raise RefusedFile(f"{path}: not an SB3 model (no data entry)")
            text = archive.read("data").decode()
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError, EOFError, NotImplementedError) as error:
        raise RefusedFile(f"{path}: not a readable SB3 .zip file ({error})") from None
    try:
        document = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as error:
        raise RefusedFile(f"{path}: its data entry is not JSON ({error})") from None
    if not isinstance(document, dict):
        raise RefusedFile(f"{path}: its data entry is a JSON {type(document).__name__}, not an object")
    return document


def _serialized(item: Any) -> bool:
    return isinstance(item, dict) and ":serialized:" in item


def read_item(path: str | Path, key: str, item: Mapping[str, Any]) -> Any:
    """One ``:serialized:`` item of a ``.zip``'s data, decoded by :func:`restricted_loads`."""
    where = f"{path}: data item {key!r}"
    try:
        blob = base64.b64decode(str(item[":serialized:"]).encode(), validate=True)
    except (binascii.Error, ValueError):
        raise RefusedFile(f"{where}: not base64") from None
    return restricted_loads(blob, where)


def read_zip_data(path: str | Path) -> dict[str, Any]:
    """The ``data`` JSON of an SB3 ``.zip`` with every ``:serialized:`` item decoded by
    :func:`restricted_loads` (the other items as JSON has them).

    :raises ValueError: naming the file (and the item) when it is not an SB3 model or an item is refused
    """
    path = Path(path)
    return {key: read_item(path, key, item) if _serialized(item) else item
            for key, item in _zip_document(path).items()}


class NotLoadedSchedule:
    """What :func:`load_sb3_zip` puts in place of a schedule that the file saved as code (a function pickled with
    its bytecode: ``lin_3e-4`` of this project before schedules were data), when the caller does not need it
    (evaluation). The policy's optimizer is built with ``schedule(1)`` and then takes the learning rate saved in the
    file; any other call, i.e. training the model, is refused.

    :param key: the model attribute (``learning_rate``, ``clip_range``, ...)
    """

    def __init__(self, key: str) -> None:
        self.key = key

    def __call__(self, progress_remaining: float) -> float:
        if progress_remaining == 1:
            return 0.0  # the optimizer's initial lr; the file's optimizer state replaces it
        raise ValueError(f"the model's {self.key} schedule was saved as code and not loaded (model files are read "
                         "as data); train from it with -i and an entry that sets it, or continue its run with -i RUN")

    def __repr__(self) -> str:
        return f"NotLoadedSchedule({self.key!r})"


#: the model attributes that are schedules (a float, or a callable of the progress remaining)
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")


def load_sb3_zip(algo_cls: Any, path: str | Path, *, fallbacks: Mapping[str, Any] | None = None,
                 optional_schedules: bool = False, **load_kwargs: Any) -> Any:
    """``algo_cls.load(path, **load_kwargs)`` without cloudpickle: the serialized items are decoded by
    :func:`read_zip_data` and given to SB3 as ``custom_objects``. The same model as SB3's own ``load``
    (``tests/test_safe_load.py``).

    An item that is a function saved with its code (:class:`SavedAsCode`) is replaced, in this order, by
    ``fallbacks`` (e.g. the schedules that a run's ``config.yml`` names, :func:`run_schedules`), by ``None`` for
    ``lr_schedule`` (which SB3 rebuilds from ``learning_rate`` on load), or, with ``optional_schedules``, by a
    :class:`NotLoadedSchedule` for a schedule; an item that ``load_kwargs`` sets is not decoded (SB3 sets it on the
    model after the file's: ``-i model.zip`` with the entry's hyperparameters); any other refused item is an
    error.

    :param algo_cls: the algorithm (``RecurrentPPO``, ``PPO``, ...)
    :param path: the ``.zip``
    :param fallbacks: replacements for refused items, by key
    :param optional_schedules: the caller does not train the model (evaluation): refused schedules are replaced
    :raises ValueError: naming the file, the item and the global when an item is refused; for a file inside the
        package's shipped models that does not match its card (:func:`~sb3_multisoc.run.integrity.check_package_file`)
    """
    path = Path(path)
    check_package_file(path)  # a shipped model's file, by whatever path: its card's digest
    document = _zip_document(path)
    custom: dict[str, Any] = {}
    for key, value in document.items():
        if not _serialized(value):
            continue
        if key in load_kwargs:  # SB3 sets it on the model after the file's: nothing to decode
            custom[key] = load_kwargs[key]
            continue
        try:
            item = read_item(path, key, value)
        except SavedAsCode:
            if fallbacks is not None and key in fallbacks:
                item = fallbacks[key]
            elif key == "lr_schedule":
                item = None  # SB3's _setup_model rebuilds it from learning_rate
            elif optional_schedules and key in SCHEDULE_KEYS:
                item = NotLoadedSchedule(key)
            else:
                raise
        custom[key] = item
    policy_class = custom.get("policy_class")
    if "policy_class" in custom and not any(policy_class is _import(target) for target in set(_CLASSES.values())):
        raise RefusedFile(f"{path}: data item 'policy_class' is {policy_class!r}, not a policy class")
    caller_objects = load_kwargs.pop("custom_objects", None) or {}
    return algo_cls.load(path, custom_objects={**custom, **caller_objects}, **load_kwargs)


def run_schedules(model_path: str | Path) -> dict[str, Any]:
    """The schedules that the run of ``<run>/resume/model.zip`` was trained with, from ``<run>/config.yml`` (as
    :func:`~sb3_multisoc.run.spec.parse_schedule` reads them): what :func:`load_sb3_zip` uses for a schedule that
    the file saved as code when the run continues (``-i RUN``). Empty for another path."""
    path = Path(model_path)
    config = path.parent.parent / "config.yml"
    if path.parent.name != "resume" or not config.is_file():
        return {}
    import yaml

    from .spec import parse_schedule

    try:
        params = yaml.safe_load(config.read_text())
    except yaml.YAMLError:
        return {}
    if not isinstance(params, dict):
        return {}
    return {key: parse_schedule(params[key]) for key in SCHEDULE_KEYS
            if isinstance(params.get(key), (str, int, float)) and not isinstance(params.get(key), bool)}


def load_vec_normalize(path: str | Path, venv: Any = None) -> Any:
    """``VecNormalize.load(path, venv)`` through :func:`restricted_loads` (``venv`` None: the statistics alone,
    as ``pickle.load`` gives them).

    :raises ValueError: naming the file, when it is refused or is not VecNormalize statistics (or, inside the
        package's shipped models, does not match its card)
    """
    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.vec_env import VecNormalize

    path = Path(path)
    check_package_file(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise RefusedFile(f"{path}: cannot be read ({error})") from None
    normalizer = restricted_loads(data, str(path))
    if type(normalizer) is not VecNormalize:
        raise RefusedFile(f"{path}: holds a {type(normalizer).__name__}, not VecNormalize statistics")
    stats = getattr(normalizer, "obs_rms", None)
    parts = stats.values() if isinstance(stats, dict) else [stats]
    if not all(isinstance(part, RunningMeanStd) for part in parts) or not isinstance(
            getattr(normalizer, "ret_rms", None), RunningMeanStd):
        raise RefusedFile(f"{path}: its obs_rms/ret_rms are not RunningMeanStd statistics")
    if venv is not None:
        normalizer.set_venv(venv)
    return normalizer
