"""Object graphs as data (sb3_multisoc.run.snapshot): what goes in comes out, shared objects stay shared, and nothing
outside the allowed modules is written or rebuilt."""

from __future__ import annotations

import json
from collections import OrderedDict, deque
from pathlib import Path

import numpy as np
import pytest
import torch as th

from multicrowdnav.config import MultiCrowdNavConfig
from sb3_multisoc import snapshot
from sb3_multisoc.run.snapshot import from_data, read_snapshot, to_data, write_snapshot


def roundtrip(obj: object) -> object:
    tree, arrays = to_data(obj)
    # through JSON text, as on disk
    return from_data(json.loads(json.dumps(tree)), arrays)


def test_values_come_back_with_their_types() -> None:
    generator = np.random.default_rng(5)
    generator.normal(size=3)
    obj = {
        "ints": [1, -2, 2**100], "floats": (0.1, float("nan"), float("-inf")), "none": None, "text": "x",
        "scalars": [np.float32(0.25), np.int64(7), np.bool_(True)], 0.3: "a float key", (1, 2): "a tuple key",
        "array": np.arange(6, dtype=np.float32).reshape(2, 3), "tensor": th.arange(4, dtype=th.uint8),
        "deque": deque([1, 2], maxlen=5), "set": {3, 1}, "slice": slice(1, None, 2), "dtype": np.dtype("f4"),
        "generator": generator,
    }
    back = roundtrip(obj)
    assert back["ints"] == obj["ints"] and back["none"] is None and back["text"] == "x"
    assert back["floats"][0] == 0.1 and np.isnan(back["floats"][1]) and back["floats"][2] == float("-inf")
    assert isinstance(back["floats"], tuple) and back[0.3] == "a float key" and back[(1, 2)] == "a tuple key"
    assert [type(v) for v in back["scalars"]] == [np.float32, np.int64, np.bool_] and back["scalars"][0] == 0.25
    assert back["array"].dtype == np.float32 and np.array_equal(back["array"], obj["array"])
    assert back["tensor"].dtype == th.uint8 and th.equal(back["tensor"], obj["tensor"])
    assert isinstance(back["deque"], deque) and back["deque"].maxlen == 5 and list(back["deque"]) == [1, 2]
    assert back["set"] == {1, 3} and back["slice"] == slice(1, None, 2) and back["dtype"] == np.dtype("f4")
    # the generator continues the same stream
    assert np.array_equal(back["generator"].normal(size=4), generator.normal(size=4))


def test_shared_objects_stay_shared_and_views_become_copies() -> None:
    array = np.zeros(3)
    inner = [1]
    back = roundtrip({"a": array, "b": array, "view": array[1:], "lists": [inner, inner]})
    assert back["a"] is back["b"] and back["lists"][0] is back["lists"][1]
    assert not np.shares_memory(back["view"], back["a"])  # as pickle does


def test_our_objects_and_configs_round_trip() -> None:
    config = MultiCrowdNavConfig(n_robots=2, n_humans=3)
    back = roundtrip({"config": config})
    assert back["config"] == config and type(back["config"]) is MultiCrowdNavConfig


def test_objects_outside_the_allowed_modules_are_refused_with_their_path() -> None:
    with pytest.raises(TypeError, match=r"state\['x'\]\[1\]: an object of class collections:OrderedDict"):
        to_data({"x": [0, OrderedDict()]})
    with pytest.raises(TypeError, match="Python objects"):
        to_data(np.array([None]))
    tree, arrays = to_data(MultiCrowdNavConfig())
    tree["class"] = "os:system"
    with pytest.raises(ValueError, match="outside the allowed modules"):
        from_data(tree, arrays)


def test_a_moved_class_is_found_through_the_aliases(monkeypatch: pytest.MonkeyPatch) -> None:
    tree, arrays = to_data(MultiCrowdNavConfig())
    tree["class"] = "multicrowdnav.old_config:MultiCrowdNavConfig"
    with pytest.raises(ValueError, match="CLASS_ALIASES"):
        from_data(tree, arrays)
    monkeypatch.setitem(snapshot.CLASS_ALIASES, "multicrowdnav.old_config:MultiCrowdNavConfig",
                        "multicrowdnav.config:MultiCrowdNavConfig")
    assert from_data(tree, arrays) == MultiCrowdNavConfig()


def test_files_hold_json_and_arrays_without_pickles(tmp_path: Path) -> None:
    write_snapshot({"x": np.ones(2), "n": 3}, tmp_path, "state", {"version": 7})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json", "state.npz"]
    with np.load(tmp_path / "state.npz", allow_pickle=False) as arrays:
        assert arrays.files == ["a0"]
    metadata, obj = read_snapshot(tmp_path, "state")
    assert metadata == {"version": 7} and obj["n"] == 3 and np.array_equal(obj["x"], np.ones(2))
