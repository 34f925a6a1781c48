"""Object graphs as plain data: a JSON tree plus named arrays, for the resumable training state.

A pickle stores live objects by their import path and runs code when it is loaded. The resumable state of a run
(:mod:`sb3_multisoc.run.resume`) is instead written as data that a person or another tool can read:

* ``state.json``: a tree of JSON values. Containers and objects are tagged dicts (``{"$": "tuple", ...}``), so
  tuples, deques, numpy scalars, random generators and float dict keys come back as they were.
* ``state.npz``: every array and tensor of the tree, by key (read with ``allow_pickle=False``).

Objects are written as their class name and their fields. Only classes of the modules in
:data:`ALLOWED_MODULES` are rebuilt on load (``cls.__new__`` then ``__setstate__`` or the fields, as pickle
does, so the same hooks run); anything else is refused when the state is written, naming its path in the tree.
A class that moved is found through :data:`CLASS_ALIASES` (old ``module:name`` -> new). Objects and arrays
referenced twice stay shared, as with pickle; a numpy view becomes a copy, as with pickle.
"""

from __future__ import annotations

import importlib
import io
import json
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

__all__ = ["ALLOWED_MODULES", "CLASS_ALIASES", "from_data", "read_snapshot", "to_data", "write_snapshot"]

#: module prefixes whose classes a snapshot may hold (our simulator and plugin, gymnasium's spaces, sb3-contrib's
#: recurrent state tuples, SB3's running statistics)
ALLOWED_MODULES = ("multicrowdnav.", "sb3_multisoc.", "gymnasium.spaces.", "sb3_contrib.common.recurrent.type_aliases",
                   "stable_baselines3.common.running_mean_std")

#: ``"old.module:Class"`` -> ``"new.module:Class"`` for classes that moved since a snapshot was written
CLASS_ALIASES: dict[str, str] = {}

_PRIMITIVES = (bool, int, float, str, type(None))


def _class_name(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _allowed(name: str) -> bool:
    module = name.partition(":")[0]
    return any(module == prefix.rstrip(".") or module.startswith(prefix) for prefix in ALLOWED_MODULES)


def _resolve(name: str) -> type:
    """The class a snapshot names (through :data:`CLASS_ALIASES`), refusing modules outside :data:`ALLOWED_MODULES`."""
    name = CLASS_ALIASES.get(name, name)
    if not _allowed(name):
        raise ValueError(f"the snapshot names class {name!r}, outside the allowed modules {list(ALLOWED_MODULES)}")
    module, _, qualname = name.partition(":")
    try:
        target: Any = importlib.import_module(module)
    except ImportError:
        target = None
    for part in qualname.split(".") if target is not None else [qualname]:
        target = getattr(target, part, None)
        if target is None:
            raise ValueError(f"the snapshot names class {name!r}, which this version does not have; add it to "
                             "sb3_multisoc.run.snapshot.CLASS_ALIASES if it moved")
    if not isinstance(target, type):
        raise ValueError(f"the snapshot names {name!r}, which is not a class")
    return target


def to_data(obj: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """``obj`` as a JSON-serialisable tree and the arrays it refers to.

    :param obj: an object graph of primitives, containers, numpy arrays and scalars, torch tensors, numpy
        generators and objects of :data:`ALLOWED_MODULES`
    :return: ``(tree, arrays)``
    :raises TypeError: for anything else, naming its path in the graph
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

    def encode(value: Any, path: str) -> Any:
        if isinstance(value, _PRIMITIVES) and type(value) in _PRIMITIVES:
            if isinstance(value, float) and not np.isfinite(value):
                return {"$": "float", "value": repr(value)}
            return value
        if isinstance(value, (np.generic,)):
            if value.dtype.kind not in "biuf":
                raise TypeError(f"{path}: numpy scalar of dtype {value.dtype} cannot be stored")
            return {"$": "scalar", "dtype": value.dtype.str, "value": encode(value.item(), path)}
        if isinstance(value, np.dtype):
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
            key = f"a{len(arrays)}"
            arrays[key] = value
            return {"$": "array", "id": me, "key": key}
        if isinstance(value, th.Tensor):
            key = f"a{len(arrays)}"
            arrays[key] = value.detach().cpu().numpy()
            return {"$": "tensor", "id": me, "key": key, "device": str(value.device)}
        if isinstance(value, np.random.Generator):
            bit_generator = value.bit_generator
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
        if not _allowed(name):
            raise TypeError(f"{path}: an object of class {name} cannot be stored as data (allowed modules: "
                            f"{list(ALLOWED_MODULES)})")
        if isinstance(value, tuple):  # a NamedTuple
            return {"$": "namedtuple", "id": me, "class": name,
                    "items": [encode(v, f"{path}[{i}]") for i, v in enumerate(value)]}
        fields = _fields(value, path)
        return {"$": "object", "id": me, "class": name,
                "fields": {k: encode(v, f"{path}.{k}") for k, v in fields.items()}}

    return encode(obj, "state"), arrays


def _fields(value: Any, path: str) -> dict[str, Any]:
    """What pickle would store of ``value``: its ``__dict__`` and slots."""
    if hasattr(type(value), "__getstate__") and type(value).__getstate__ is not object.__getstate__:
        raise TypeError(f"{path}: {_class_name(type(value))} defines __getstate__, which snapshots do not support")
    fields = dict(getattr(value, "__dict__", {}))
    for cls in type(value).__mro__:
        for slot in getattr(cls, "__slots__", ()):
            if slot not in ("__dict__", "__weakref__") and hasattr(value, slot):
                fields[slot] = getattr(value, slot)
    return fields


def from_data(tree: Any, arrays: Mapping[str, np.ndarray]) -> Any:
    """The object graph that :func:`to_data` encoded (``arrays`` may be an open ``np.load`` archive)."""
    memo: dict[int, Any] = {}

    def decode(node: Any) -> Any:
        if not isinstance(node, dict):
            if isinstance(node, list):
                raise ValueError("malformed snapshot: a bare JSON list")
            return node
        tag = node.get("$")
        if tag == "ref":
            return memo[node["id"]]
        if tag == "float":
            return float(node["value"])
        if tag == "scalar":
            return np.dtype(node["dtype"]).type(decode(node["value"]))
        if tag == "dtype":
            return np.dtype(node["value"])
        if tag == "slice":
            return slice(*(decode(v) for v in node["items"]))
        if tag == "array":
            value = np.array(arrays[node["key"]])
        elif tag == "tensor":
            value = th.from_numpy(np.array(arrays[node["key"]])).to(node.get("device", "cpu"))
        elif tag == "generator":
            bit_generator = getattr(np.random, node["bit_generator"], None)
            if not (isinstance(bit_generator, type) and issubclass(bit_generator, np.random.BitGenerator)):
                raise ValueError(f"malformed snapshot: unknown bit generator {node['bit_generator']!r}")
            value = np.random.Generator(bit_generator())
            memo[node["id"]] = value
            value.bit_generator.state = decode(node["state"])
            return value
        elif tag == "list":
            value = []
            memo[node["id"]] = value
            value.extend(decode(v) for v in node["items"])
            return value
        elif tag == "deque":
            value = deque(maxlen=node["maxlen"])
            memo[node["id"]] = value
            value.extend(decode(v) for v in node["items"])
            return value
        elif tag == "dict":
            value = {}
            memo[node["id"]] = value
            for k, v in node["items"]:
                value[decode(k)] = decode(v)
            return value
        elif tag in ("tuple", "set", "frozenset"):
            items = [decode(v) for v in node["items"]]
            value = {"tuple": tuple, "set": set, "frozenset": frozenset}[tag](items)
        elif tag == "namedtuple":
            value = _resolve(node["class"])(*(decode(v) for v in node["items"]))
        elif tag == "object":
            cls = _resolve(node["class"])
            value = cls.__new__(cls)
            memo[node["id"]] = value  # before the fields: they may refer back to it
            fields = {k: decode(v) for k, v in node["fields"].items()}
            setstate = getattr(value, "__setstate__", None)
            if setstate is not None and type(value).__setstate__ is not getattr(object, "__setstate__", None):
                setstate(fields)
            else:
                for k, v in fields.items():
                    object.__setattr__(value, k, v)
            return value
        else:
            raise ValueError(f"malformed snapshot: unknown tag {tag!r}")
        memo[node["id"]] = value
        return value

    return decode(tree)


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
    """``(metadata, object graph)`` of :func:`write_snapshot`'s files."""
    folder = Path(folder)
    document = json.loads((folder / f"{name}.json").read_text())
    tree = document.pop("tree")
    with np.load(folder / f"{name}.npz", allow_pickle=False) as arrays:
        return document, from_data(tree, arrays)
