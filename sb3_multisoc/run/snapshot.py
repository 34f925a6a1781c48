"""Object graphs as plain data: a JSON tree plus named arrays, for the resumable training state.

A pickle stores live objects by their import path and runs code when it is loaded. The resumable state of a run
(:mod:`sb3_multisoc.run.resume`) is instead written as data that a person or another tool can read:

* ``state.json``: a tree of JSON values. Containers and objects are tagged dicts (``{"$": "tuple", ...}``), so
  tuples, deques, numpy scalars, random generators and float dict keys come back as they were.
* ``state.npz``: every array and tensor of the tree, by key (plain ``.npy`` members; no pickles).

Objects are written as their class name (``module:qualname``) and their fields. Only the classes of
:data:`ALLOWED_CLASSES` are written or rebuilt: an exact name is looked up in that table, never followed through
attributes, and anything else is refused, naming its path in the tree. Rebuilding one is ``cls.__new__`` then
``__setstate__`` or the fields, as pickle does, so the same hooks run; a namedtuple of the table is called with its
items. A class that moved is found through :data:`CLASS_ALIASES` (old ``module:qualname`` -> its name in the table).
Objects and arrays referenced twice stay shared, as with pickle; a numpy view becomes a copy, as with pickle.

A snapshot is read as untrusted input: every node is checked (tags, ids, keys, types), the tree may nest at most
:data:`MAX_DEPTH` levels, and each array's shape and dtype are read from its ``.npy`` header (and compared with what
the tree records) before anything is allocated: only numeric dtypes (:data:`ARRAY_KINDS`), and at most
:data:`MAX_ARRAY_BYTES` in all. Whatever is wrong ends in a one-line ValueError naming the file and the place.
Tensors are read onto the CPU (the caller moves them where they belong).
"""

from __future__ import annotations

import importlib
import inspect
import io
import json
import math
import zipfile
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from zlib import error as zlib_error

import numpy as np
import torch as th
from numpy.lib import format as npy_format

__all__ = ["ALLOWED_CLASSES", "ARRAY_KINDS", "CLASS_ALIASES", "MAX_ARRAY_BYTES", "MAX_DEPTH", "MAX_JSON_BYTES",
           "from_data", "read_arrays", "read_snapshot", "to_data", "write_snapshot"]

#: every class a snapshot may hold, as ``module:qualname`` (``cls.__module__`` and ``cls.__qualname__``): what the
#: resumable state of a run is made of (the batched simulators and the scene mixture of every scenario and human
#: policy, their configs, obstacles and planners; gymnasium's spaces of the observations; sb3-contrib's recurrent
#: states; SB3's running statistics). ``tests/test_untrusted_state.py`` writes the state of every scenario and
#: human policy, so a class that a new feature adds to the simulators fails there until it is listed here.
ALLOWED_CLASSES: frozenset[str] = frozenset({
    "gymnasium.spaces.box:Box",
    "gymnasium.spaces.dict:Dict",
    "multicrowdnav.batched:BatchedMultiCrowdNav",
    "multicrowdnav.config:GeometryConfig",
    "multicrowdnav.config:HumanConfig",
    "multicrowdnav.config:MultiCrowdNavConfig",
    "multicrowdnav.config:RewardConfig",
    "multicrowdnav.config:RobotConfig",
    "multicrowdnav.config:SceneDistribution",
    "multicrowdnav.config:SceneSpec",
    "multicrowdnav.distribution:SceneMixtureEngine",
    "multicrowdnav.humans.jupedsim_policy:JuPedSimPolicy",
    "multicrowdnav.humans.policies:MixedPolicy",
    "multicrowdnav.humans.policies:ORCAPolicy",
    "multicrowdnav.humans.policies:SocialForcePolicy",
    "multicrowdnav.obstacles:Circle",
    "multicrowdnav.obstacles:FreeSpace",
    "multicrowdnav.obstacles:ObstacleMap",
    "multicrowdnav.obstacles:Polygon",
    "multicrowdnav.planning:WaypointPlanner",
    "multicrowdnav.scenarios.circle_crossing:CircleCrossing",
    "multicrowdnav.scenarios.circle_crossing:MultiRobot",
    "multicrowdnav.scenarios.corridor:Corridor",
    "multicrowdnav.scenarios.doorway:Doorway",
    "multicrowdnav.scenarios.intersection:Intersection",
    "multicrowdnav.scenarios.random_obstacles:RandomObstacles",
    "multicrowdnav.scenarios.square_crossing:SquareCrossing",
    "multicrowdnav.scenarios.zones:Zone",
    "multicrowdnav.sensing:ObstacleNodes",
    "multicrowdnav.world:World",
    "multicrowdnav.world:WorldBatch",
    "sb3_contrib.common.recurrent.type_aliases:RNNStates",
    "stable_baselines3.common.running_mean_std:RunningMeanStd",
})

#: ``"old.module:Class"`` -> its name in :data:`ALLOWED_CLASSES`, for classes that moved since a snapshot was
#: written (committed states name the scenarios of the single-module ``multicrowdnav.scenarios``)
CLASS_ALIASES: dict[str, str] = {
    **{f"multicrowdnav.scenarios:{name}": f"multicrowdnav.scenarios.{module}:{name}" for name, module in {
        "CircleCrossing": "circle_crossing", "MultiRobot": "circle_crossing", "Corridor": "corridor",
        "Doorway": "doorway", "Intersection": "intersection", "SquareCrossing": "square_crossing", "Zone": "zones",
        "RandomObstacles": "random_obstacles",
    }.items()},
    "multicrowdnav.scenario_random:RandomObstacles": "multicrowdnav.scenarios.random_obstacles:RandomObstacles",
}

#: numpy dtype kinds that arrays, tensors and scalars of a snapshot may have (bool, signed, unsigned, float)
ARRAY_KINDS = "biuf"

#: the most bytes all the arrays of one snapshot may take once read (the committed states take 1-3 MB)
MAX_ARRAY_BYTES = 2**30

#: how many times its size an array may grow when read from a compressed member of the ``.npz`` (the writer
#: stores members uncompressed; a deflated member of zeros grows a thousandfold)
MAX_INFLATION = 16

#: the largest ``.json`` file a snapshot may have (the committed states' are 50-150 kB)
MAX_JSON_BYTES = 64 * 2**20

#: how deep the tree of a snapshot may nest (the committed states' nest 22 JSON levels)
MAX_DEPTH = 200

#: the bit generators a snapshot's numpy generators may use
BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")

_PRIMITIVES = (bool, int, float, str, type(None))

_resolved: dict[str, type] = {}


def _class_name(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _resolve(name: Any, where: str = "tree") -> type:
    """The class of :data:`ALLOWED_CLASSES` that a snapshot names (directly or through :data:`CLASS_ALIASES`).

    The module is imported and the class taken from its namespace by its exact name; it must be a class that names
    itself so. Nothing else is looked up.
    """
    if not isinstance(name, str):
        raise ValueError(f"{where}: the class name is {_short(name)}, not a string")
    canonical = CLASS_ALIASES.get(name, name)
    if canonical not in ALLOWED_CLASSES:
        raise ValueError(f"{where}: class {_short(name)} is not one that a state may hold (the table "
                         "sb3_multisoc.run.snapshot.ALLOWED_CLASSES; a class that moved is found through "
                         "CLASS_ALIASES)")
    cls = _resolved.get(canonical)
    if cls is None:
        module, _, qualname = canonical.partition(":")
        try:
            namespace = vars(importlib.import_module(module))
        except ImportError:
            namespace = {}
        cls = namespace.get(qualname)
        if not (isinstance(cls, type) and _class_name(cls) == canonical):
            raise ValueError(f"{where}: class {name!r}, which this version does not have; add it to "
                             "sb3_multisoc.run.snapshot.CLASS_ALIASES if it moved")
        _resolved[canonical] = cls
    return cls


def to_data(obj: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """``obj`` as a JSON-serialisable tree and the arrays it refers to.

    :param obj: an object graph of primitives, containers, numeric numpy arrays and scalars, torch tensors, numpy
        generators and objects of :data:`ALLOWED_CLASSES`
    :return: ``(tree, arrays)``
    :raises TypeError: for anything else, naming its path in the graph (so that no state is written that
        :func:`from_data` would refuse)
    """
    arrays: dict[str, np.ndarray] = {}
    memo: dict[int, int] = {}
    keep: list[Any] = []  # holds every memoised object, so that no id is reused while encoding

    def shared(value: Any) -> int | dict | None:
        ref = memo.get(id(value))
        if ref is not None:
            return {"$": "ref", "id": ref}
        memo[id(value)] = len(memo)
        keep.append(value)
        return None

    def array_node(tag: str, me: int, array: np.ndarray, path: str) -> dict[str, Any]:
        if array.dtype.kind not in ARRAY_KINDS:
            raise TypeError(f"{path}: an array of dtype {array.dtype} cannot be stored (allowed kinds: "
                            f"{ARRAY_KINDS!r})")
        key = f"a{len(arrays)}"
        arrays[key] = array
        return {"$": tag, "id": me, "key": key, "shape": list(array.shape), "dtype": array.dtype.str}

    def encode(value: Any, path: str) -> Any:
        if isinstance(value, _PRIMITIVES) and type(value) in _PRIMITIVES:
            if isinstance(value, float) and not np.isfinite(value):
                return {"$": "float", "value": repr(value)}
            return value
        if isinstance(value, (np.generic,)):
            if value.dtype.kind not in ARRAY_KINDS:
                raise TypeError(f"{path}: numpy scalar of dtype {value.dtype} cannot be stored")
            return {"$": "scalar", "dtype": value.dtype.str, "value": encode(value.item(), path)}
        if isinstance(value, np.dtype):
            if value.kind not in ARRAY_KINDS:
                raise TypeError(f"{path}: dtype {value} cannot be stored (allowed kinds: {ARRAY_KINDS!r})")
            return {"$": "dtype", "value": value.str}
        if isinstance(value, slice):
            return {"$": "slice", "items": [encode(v, path) for v in (value.start, value.stop, value.step)]}
        ref = shared(value)
        if ref is not None:
            return ref
        me = memo[id(value)]
        if isinstance(value, np.ndarray):
            if value.dtype.hasobject:
                raise TypeError(f"{path}: an array of Python objects cannot be stored")
            return array_node("array", me, value, path)
        if isinstance(value, th.Tensor):
            node = array_node("tensor", me, value.detach().cpu().numpy(), path)
            return {**node, "device": str(value.device)}
        if isinstance(value, np.random.Generator):
            bit_generator = value.bit_generator
            if type(bit_generator).__name__ not in BIT_GENERATORS:
                raise TypeError(f"{path}: a generator of {type(bit_generator).__name__} cannot be stored (allowed: "
                                f"{list(BIT_GENERATORS)})")
            return {"$": "generator", "id": me, "bit_generator": type(bit_generator).__name__,
                    "state": encode(bit_generator.state, f"{path}.bit_generator.state")}
        if type(value) is list:
            return {"$": "list", "id": me, "items": [encode(v, f"{path}[{i}]") for i, v in enumerate(value)]}
        if type(value) is tuple:
            return {"$": "tuple", "id": me, "items": [encode(v, f"{path}[{i}]") for i, v in enumerate(value)]}
        if type(value) is deque:
            return {"$": "deque", "id": me, "maxlen": value.maxlen,
                    "items": [encode(v, f"{path}[{i}]") for i, v in enumerate(value)]}
        if type(value) in (set, frozenset):
            items = sorted(value, key=repr)
            return {"$": type(value).__name__, "id": me, "items": [encode(v, path) for v in items]}
        if type(value) is dict:
            return {"$": "dict", "id": me,
                    "items": [[encode(k, f"{path} key"), encode(v, f"{path}[{k!r}]")] for k, v in value.items()]}
        name = _class_name(type(value))
        if name not in ALLOWED_CLASSES:
            raise TypeError(f"{path}: an object of class {name} cannot be stored as data (not in "
                            "sb3_multisoc.run.snapshot.ALLOWED_CLASSES)")
        if isinstance(value, tuple):  # a NamedTuple
            return {"$": "namedtuple", "id": me, "class": name,
                    "items": [encode(v, f"{path}[{i}]") for i, v in enumerate(value)]}
        fields = _fields(value, path)
        return {"$": "object", "id": me, "class": name,
                "fields": {k: encode(v, f"{path}.{k}") for k, v in fields.items()}}

    return encode(obj, "state"), arrays


def _fields(value: Any, path: str) -> dict[str, Any]:
    """What pickle would store of ``value``: its ``__dict__`` and slots, or what its own ``__getstate__`` returns
    (a dict of fields, which its ``__setstate__`` takes back on load, as with pickle)."""
    if hasattr(type(value), "__getstate__") and type(value).__getstate__ is not object.__getstate__:
        state = value.__getstate__()
        if not isinstance(state, dict) or not all(isinstance(k, str) for k in state) or not hasattr(
                type(value), "__setstate__"):
            raise TypeError(f"{path}: {_class_name(type(value))} defines __getstate__ without returning a dict of "
                            "fields that its __setstate__ takes back, which snapshots do not support")
        return dict(state)
    fields = dict(getattr(value, "__dict__", {}))
    for cls in type(value).__mro__:
        for slot in getattr(cls, "__slots__", ()):
            if slot not in ("__dict__", "__weakref__") and hasattr(value, slot):
                fields[slot] = getattr(value, slot)
    return fields


def _numeric_dtype(value: Any, where: str) -> np.dtype:
    """The numpy dtype that ``value`` (a dtype string of the tree) names, if it is one of :data:`ARRAY_KINDS`."""
    if not isinstance(value, str) or len(value) > 16:
        raise ValueError(f"{where}: dtype {_short(value)} is not a dtype string such as '<f8'")
    try:
        dtype = np.dtype(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: dtype {value!r} is not a numpy dtype") from None
    if dtype.kind not in ARRAY_KINDS or dtype.fields is not None or dtype.subdtype is not None:
        raise ValueError(f"{where}: dtype {value!r} is not allowed (allowed kinds: {ARRAY_KINDS!r})")
    return dtype


def _checked_shape(value: Any, where: str) -> tuple[int, ...]:
    if not (isinstance(value, (list, tuple)) and len(value) <= 32
            and all(type(n) is int and n >= 0 for n in value)):
        raise ValueError(f"{where}: shape {_short(value)} is not a list of sizes >= 0")
    return tuple(value)


def _nbytes(shape: tuple[int, ...], dtype: np.dtype) -> int:
    return math.prod(shape) * dtype.itemsize  # Python ints: no overflow


def _check_field(cls: type, name: str, where: str) -> None:
    """Refuse a field that would shadow a method, property or special attribute of ``cls`` (a field is data)."""
    attribute = inspect.getattr_static(cls, name, None)
    if (name.startswith("__") and name.endswith("__")) or hasattr(type(attribute), "__get__"):
        raise ValueError(f"{where}: field {_short(name)} is not data of {cls.__name__} (it names one of its "
                         "methods or special attributes)")


class _Budget:
    """The bytes of arrays read so far, against :data:`MAX_ARRAY_BYTES`."""

    def __init__(self) -> None:
        self.used = 0

    def take(self, nbytes: int, where: str, what: str) -> None:
        if self.used + nbytes > MAX_ARRAY_BYTES:
            raise ValueError(f"{where}: {what} would take {nbytes / 2**20:.6g} MiB, past the "
                             f"{MAX_ARRAY_BYTES / 2**20:.0f} MiB that the arrays of a state may take in all "
                             f"({self.used / 2**20:.6g} MiB read before)")
        self.used += nbytes


def from_data(tree: Any, arrays: Mapping[str, np.ndarray]) -> Any:
    """The object graph that :func:`to_data` encoded (``arrays``: a mapping of its arrays, or the ``.npz`` reader
    of :func:`read_snapshot`).

    :raises ValueError: for a tree that :func:`to_data` would not write: an unknown tag, a class outside
        :data:`ALLOWED_CLASSES`, a missing or mistyped key, a reference to an id not defined before, an array that
        is missing, of another shape or dtype than the tree records, or not numeric; it names the node's place in
        the tree (``tree.items[3][1].fields.batch``)
    """
    memo: dict[int, Any] = {}
    budget = _Budget()
    used_keys: set[str] = set()

    def need(node: dict, key: str, kind: type | tuple[type, ...], where: str) -> Any:
        if key not in node:
            raise ValueError(f"{where}: a {node.get('$')!r} node without {key!r}")
        value = node[key]
        if not isinstance(value, kind) or (isinstance(value, bool) and kind is int):
            raise ValueError(f"{where}.{key}: {_short(value)} is not a {getattr(kind, '__name__', kind)}")
        return value

    def define(node: dict, value: Any, where: str) -> Any:
        ident = need(node, "id", int, where)
        if ident in memo:
            raise ValueError(f"{where}: id {ident} is defined twice")
        memo[ident] = value
        return value

    def items(node: dict, where: str, depth: int) -> list:
        return [decode(v, f"{where}.items[{i}]", depth) for i, v in enumerate(need(node, "items", list, where))]

    def array(node: dict, where: str) -> np.ndarray:
        key = need(node, "key", str, where)
        if key in used_keys:
            raise ValueError(f"{where}: array {key!r} is referred to twice (a shared array is a 'ref' node)")
        used_keys.add(key)
        shape = _checked_shape(node["shape"], f"{where}.shape") if "shape" in node else None
        dtype = _numeric_dtype(node["dtype"], f"{where}.dtype") if "dtype" in node else None
        if shape is not None and dtype is not None:
            budget.take(_nbytes(shape, dtype), where, f"array {key!r} of shape {shape} and dtype {dtype}")
        if isinstance(arrays, _NpzReader):
            value = arrays.read(key, where, shape, dtype, budget)
        else:
            if key not in arrays:
                raise ValueError(f"{where}: array {key!r} is not among the arrays")
            value = np.array(arrays[key])
            if value.dtype.kind not in ARRAY_KINDS:
                raise ValueError(f"{where}: array {key!r} has dtype {value.dtype} (allowed kinds: {ARRAY_KINDS!r})")
        if (shape is not None and value.shape != shape) or (dtype is not None and value.dtype != dtype):
            raise ValueError(f"{where}: array {key!r} has shape {value.shape} and dtype {value.dtype}; the tree "
                             f"records {shape} and {dtype}")
        return value

    def decode(node: Any, where: str, depth: int) -> Any:
        if type(node) in _PRIMITIVES:
            if isinstance(node, float) and not math.isfinite(node):  # JSON's NaN and Infinity: a "float" node
                raise ValueError(f"{where}: {node!r} is written as a 'float' node")
            return node
        if not isinstance(node, dict):
            raise ValueError(f"{where}: a bare JSON {type(node).__name__} (containers are tagged nodes)")
        if depth > MAX_DEPTH:
            raise ValueError(f"{where}: the tree nests deeper than {MAX_DEPTH} levels")
        depth += 1
        tag = node.get("$")
        if tag == "ref":
            ident = need(node, "id", int, where)
            if ident not in memo:
                raise ValueError(f"{where}: refers to id {ident}, which no node before it defines")
            return memo[ident]
        if tag == "float":
            text = need(node, "value", str, where)
            if text not in ("nan", "inf", "-inf"):
                raise ValueError(f"{where}: float {_short(text)} is not 'nan', 'inf' or '-inf'")
            return float(text)
        if tag == "scalar":
            dtype = _numeric_dtype(node.get("dtype"), f"{where}.dtype")
            value = decode(node.get("value"), f"{where}.value", depth)
            if type(value) not in (bool, int, float):
                raise ValueError(f"{where}.value: {_short(value)} is not a number")
            try:
                return dtype.type(value)
            except (OverflowError, ValueError, TypeError):
                raise ValueError(f"{where}: {_short(value)} is not a value of dtype {dtype}") from None
        if tag == "dtype":
            return _numeric_dtype(node.get("value"), f"{where}.value")
        if tag == "slice":
            parts = items(node, where, depth)
            if len(parts) != 3 or not all(v is None or type(v) is int for v in parts):
                raise ValueError(f"{where}: a slice is [start, stop, step] of ints or null; got {_short(parts)}")
            return slice(*parts)
        if tag == "array":
            return define(node, array(node, where), where)
        if tag == "tensor":
            # onto the CPU, whatever device it was saved from: the caller moves it to its model's device
            return define(node, th.from_numpy(array(node, where)), where)
        if tag == "generator":
            name = need(node, "bit_generator", str, where)
            if name not in BIT_GENERATORS:
                raise ValueError(f"{where}: unknown bit generator {_short(name)} (allowed: {list(BIT_GENERATORS)})")
            value = define(node, np.random.Generator(getattr(np.random, name)()), where)
            state = decode(node.get("state"), f"{where}.state", depth)
            try:
                value.bit_generator.state = state
            except (TypeError, ValueError, KeyError) as error:
                raise ValueError(f"{where}: not a state of {name} ({error})") from None
            return value
        if tag == "list":
            value = define(node, [], where)
            value.extend(items(node, where, depth))
            return value
        if tag == "deque":
            maxlen = node.get("maxlen")
            if not (maxlen is None or (type(maxlen) is int and maxlen >= 0)):
                raise ValueError(f"{where}.maxlen: {_short(maxlen)} is not null or a length >= 0")
            value = define(node, deque(maxlen=maxlen), where)
            value.extend(items(node, where, depth))
            return value
        if tag == "dict":
            value = define(node, {}, where)
            for i, pair in enumerate(need(node, "items", list, where)):
                if not (isinstance(pair, list) and len(pair) == 2):
                    raise ValueError(f"{where}.items[{i}]: not a [key, value] pair")
                key = decode(pair[0], f"{where}.items[{i}][0]", depth)
                try:
                    hash(key)
                except TypeError:
                    raise ValueError(f"{where}.items[{i}][0]: a {type(key).__name__} cannot be a key") from None
                value[key] = decode(pair[1], f"{where}.items[{i}][1]", depth)
            return value
        if tag in ("tuple", "set", "frozenset"):
            parts = items(node, where, depth)
            try:
                value = {"tuple": tuple, "set": set, "frozenset": frozenset}[tag](parts)
            except TypeError:
                raise ValueError(f"{where}: a {tag} of unhashable items") from None
            return define(node, value, where)
        if tag == "namedtuple":
            cls = _resolve(node.get("class"), f"{where}.class")
            if not (issubclass(cls, tuple) and hasattr(cls, "_fields")):
                raise ValueError(f"{where}: class {node['class']!r} is not a namedtuple")
            parts = items(node, where, depth)
            if len(parts) != len(cls._fields):
                raise ValueError(f"{where}: {cls.__name__} has {len(cls._fields)} items, not {len(parts)}")
            return define(node, cls(*parts), where)
        if tag == "object":
            cls = _resolve(node.get("class"), f"{where}.class")
            if issubclass(cls, tuple):
                raise ValueError(f"{where}: class {node['class']!r} is a namedtuple, written as a 'namedtuple' node")
            value = define(node, cls.__new__(cls), where)  # before the fields: they may refer back to it
            stored = need(node, "fields", dict, where)
            for k in stored:
                _check_field(cls, k, f"{where}.fields")
            fields = {k: decode(v, f"{where}.fields.{k}", depth) for k, v in stored.items()}
            setstate = getattr(value, "__setstate__", None)
            if setstate is not None and type(value).__setstate__ is not getattr(object, "__setstate__", None):
                setstate(fields)
            else:
                for k, v in fields.items():
                    object.__setattr__(value, k, v)
            return value
        raise ValueError(f"{where}: unknown tag {_short(tag)}")

    return decode(tree, "tree", 0)


class _NpzReader:
    """The members of a ``.npz`` file, each checked (``.npy`` header: shape, dtype, size) before it is read."""

    def __init__(self, path: Path) -> None:
        self.path = path
        size = path.stat().st_size
        self.archive = zipfile.ZipFile(path)
        self.members: dict[str, zipfile.ZipInfo] = {}
        for info in self.archive.infolist():
            if not info.filename.endswith(".npy"):
                raise ValueError(f"member {_short(info.filename)} is not a .npy array")
            limit = info.compress_size * (1 if info.compress_type == zipfile.ZIP_STORED else MAX_INFLATION) + 4096
            if info.compress_size > size or info.file_size > limit:
                raise ValueError(f"member {info.filename!r} claims {info.file_size} bytes, from "
                                 f"{info.compress_size} bytes of a {size}-byte file")
            self.members[info.filename[:-4]] = info

    def read(self, key: str, where: str, shape: tuple[int, ...] | None, dtype: np.dtype | None,
             budget: _Budget) -> np.ndarray:
        info = self.members.get(key)
        if info is None:
            raise ValueError(f"{where}: array {key!r} is not in {self.path.name}")
        with self.archive.open(info) as handle:
            version = npy_format.read_magic(handle)
            if version not in ((1, 0), (2, 0)):
                raise ValueError(f"{where}: member {key!r} has .npy version {version}")
            read_header = npy_format.read_array_header_1_0 if version == (1, 0) else npy_format.read_array_header_2_0
            found_shape, _, found_dtype = read_header(handle)  # the header only: nothing allocated yet
            data_bytes = info.file_size - handle.tell()
        if found_dtype.kind not in ARRAY_KINDS or found_dtype.fields is not None or found_dtype.hasobject:
            raise ValueError(f"{where}: member {key!r} has dtype {found_dtype} (allowed kinds: {ARRAY_KINDS!r})")
        nbytes = _nbytes(found_shape, found_dtype)
        if nbytes != data_bytes:
            raise ValueError(f"{where}: member {key!r} claims shape {found_shape} and dtype {found_dtype} "
                             f"({nbytes} bytes), but holds {data_bytes} bytes of data")
        if (shape is not None and found_shape != shape) or (dtype is not None and found_dtype != dtype):
            raise ValueError(f"{where}: member {key!r} has shape {found_shape} and dtype {found_dtype}; the "
                             f"tree records {shape} and {dtype}")
        if shape is None or dtype is None:  # a state written before the tree recorded them
            budget.take(nbytes, where, f"array {key!r} of shape {found_shape} and dtype {found_dtype}")
        with self.archive.open(info) as handle:  # checked: read it (numpy fills one array of that size)
            return npy_format.read_array(handle, allow_pickle=False)

    def close(self) -> None:
        self.archive.close()


def write_snapshot(obj: Any, folder: str | Path, name: str, metadata: Mapping[str, Any]) -> None:
    """Write ``<folder>/<name>.json`` (``metadata`` and the tree) and ``<folder>/<name>.npz`` (the arrays).

    The caller makes the folder atomic (``resume`` builds a new folder and swaps it in).
    """
    tree, arrays = to_data(obj)
    folder = Path(folder)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    (folder / f"{name}.npz").write_bytes(buffer.getvalue())
    (folder / f"{name}.json").write_text(json.dumps({**metadata, "tree": tree}, separators=(",", ":")) + "\n")


def read_snapshot(folder: str | Path, name: str) -> tuple[dict[str, Any], Any]:
    """``(metadata, object graph)`` of :func:`write_snapshot`'s files, read as untrusted input.

    :raises ValueError: one line naming the file and what is wrong with it (see :func:`from_data`)
    """
    folder = Path(folder)
    json_path, npz_path = folder / f"{name}.json", folder / f"{name}.npz"
    try:
        if json_path.stat().st_size > MAX_JSON_BYTES:
            raise ValueError(f"{json_path.stat().st_size} bytes, more than the {MAX_JSON_BYTES} a state may have")
        document = json.loads(json_path.read_bytes())
    except RecursionError:
        raise ValueError(f"{json_path}: nested too deep to be a state") from None
    except (OSError, ValueError) as error:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise ValueError(f"{json_path}: not readable as JSON ({_one_line(error)})") from None
    if not isinstance(document, dict) or "tree" not in document:
        raise ValueError(f"{json_path}: not a state (a JSON object with a 'tree'; got a {type(document).__name__}"
                         + (f" with keys {sorted(document)[:8]}" if isinstance(document, dict) else "") + ")")
    tree = document.pop("tree")
    try:
        arrays = _NpzReader(npz_path)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
        raise ValueError(f"{npz_path}: not a readable .npz archive ({_one_line(error)})") from None
    try:
        return document, from_data(tree, arrays)
    except (zipfile.BadZipFile, EOFError, OSError, zlib_error) as error:
        raise ValueError(f"{npz_path}: {_one_line(error)}") from None
    except (ValueError, TypeError, KeyError, IndexError, AttributeError, OverflowError, RecursionError,
            MemoryError) as error:
        # ValueErrors of the tree's checks name their place; the others come from a class's __setstate__
        raise ValueError(f"{json_path}: {_one_line(error)}") from None
    finally:
        arrays.close()


def read_arrays(path: str | Path, expected: Mapping[str, tuple[tuple[int, ...], Any]]) -> dict[str, np.ndarray]:
    """The arrays of a ``.npz`` file (``np.savez``'s: plain ``.npy`` members, no pickles), read as untrusted input:
    exactly the members that ``expected`` names, each of the shape and dtype given there (numeric kinds only),
    checked in its ``.npy`` header before anything is allocated.

    :param path: the ``.npz`` file
    :param expected: member name (without ``.npy``) -> ``(shape, dtype)``
    :raises ValueError: one line naming the file: not a readable archive, a member missing, not expected, or of
        another shape or dtype
    """
    path = Path(path)
    try:
        reader = _NpzReader(path)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
        raise ValueError(f"{path}: not a readable .npz archive ({_one_line(error)})") from None
    try:
        unexpected = sorted(set(reader.members) - set(expected))
        if unexpected:
            raise ValueError(f"arrays {[_short(k, 40) for k in unexpected[:5]]} are not expected here")
        budget = _Budget()  # not drawn on: every shape and dtype is given
        return {key: reader.read(key, key, _checked_shape(list(shape), key),
                                 _numeric_dtype(np.dtype(dtype).str, key), budget)
                for key, (shape, dtype) in expected.items()}
    except (zipfile.BadZipFile, EOFError, OSError, zlib_error, ValueError) as error:
        raise ValueError(f"{path}: {_one_line(error)}") from None
    finally:
        reader.close()


def _one_line(error: BaseException) -> str:
    """``error`` on one line, a place deep in the tree shortened (``tree.items[1][1]...items[0].fields.x``)."""
    text = " ".join(str(error).split()) or type(error).__name__
    place, colon, rest = text.partition(": ")
    if place.startswith("tree") and colon and len(place) > 160:
        text = f"{place[:70]}...{place[-70:]}: {rest}"
    return text if len(text) <= 600 else text[:597] + "..."
