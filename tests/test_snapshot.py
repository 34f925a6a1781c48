"""Object graphs as data (sb3_multisoc.run.snapshot): what goes in comes out, shared objects stay shared, and nothing
outside the allowed modules is written or rebuilt."""

from __future__ import annotations

import json
from collections import OrderedDict, deque
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
import torch as th
from sb3_contrib.common.recurrent.type_aliases import RNNStates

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
    with pytest.raises(TypeError, match=r"state\[0\]: an object of class tests.test_snapshot:Pair .*ALLOWED_CLASSES"):
        to_data([Pair(1, 2)])  # a namedtuple outside the table is not written either
    tree, arrays = to_data(MultiCrowdNavConfig())
    tree["class"] = "os:system"
    with pytest.raises(ValueError, match=r"tree.class: class 'os:system' is not one that a state may hold"):
        from_data(tree, arrays)


class Pair(NamedTuple):
    a: int
    b: int


@pytest.mark.parametrize("name", [
    # a module of the table and a walk through its attributes to subprocess.Popen (issue 44)
    "sb3_multisoc.policies.kernels:th.cuda._memory_viz.subprocess.Popen",
    "sb3_multisoc.run.snapshot:th.utils.collect_env.subprocess.Popen",
    "multicrowdnav.config:MultiCrowdNavConfig.__init__",
    "multicrowdnav.config:dataclasses",
    "sb3_multisoc.run.snapshot:importlib",
    "multicrowdnav.world:World ",
    "multicrowdnav.world",
])
def test_a_class_is_looked_up_only_by_its_exact_name_in_the_table(name: str) -> None:
    tree, arrays = to_data({"x": RNNStates((th.zeros(1),) * 2, (th.zeros(1),) * 2)})
    node = tree["items"][0][1]
    assert node["$"] == "namedtuple"
    node["class"] = name
    with pytest.raises(ValueError, match=r"^tree.items\[0\]\[1\].class: class .* is not one that a state may hold"):
        from_data(tree, arrays)
    # a class of the table that is not a namedtuple is not called with the items
    node["class"] = "multicrowdnav.world:World"
    with pytest.raises(ValueError, match="is not a namedtuple"):
        from_data(tree, arrays)


def test_the_table_holds_exact_names_of_classes_that_name_themselves_so() -> None:
    for name in snapshot.ALLOWED_CLASSES:
        cls = snapshot._resolve(name)
        assert f"{cls.__module__}:{cls.__qualname__}" == name and "." not in name.partition(":")[2]
    for old, new in snapshot.CLASS_ALIASES.items():
        assert new in snapshot.ALLOWED_CLASSES and snapshot._resolve(old) is snapshot._resolve(new)


def test_arrays_record_their_shape_and_dtype_and_are_checked_against_them() -> None:
    tree, arrays = to_data({"x": np.zeros((2, 3), np.float32)})
    node = tree["items"][0][1]
    assert node["shape"] == [2, 3] and node["dtype"] == "<f4"
    node["shape"] = [3, 2]
    with pytest.raises(ValueError, match=r"tree.items\[0\]\[1\]: array 'a0' has shape \(2, 3\).*records \(3, 2\)"):
        from_data(tree, arrays)
    del node["shape"], node["dtype"]  # as states written before the tree recorded them
    assert from_data(tree, arrays)["x"].shape == (2, 3)
    with pytest.raises(ValueError, match="dtype <U1"):
        from_data(tree, {"a0": np.array(["x"])})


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


# ---------------------------------------------------------------------- issue 45: the checks catch their bugs
def test_an_object_whose_fields_refer_back_to_it_round_trips() -> None:
    """An object enters the memo before its fields are decoded, so a field may refer back to it (a scenario's
    world that holds the scenario, say); so do lists and dicts that hold themselves."""
    from multicrowdnav.obstacles import ObstacleMap

    obstacles = ObstacleMap([])
    obstacles.itself = obstacles
    obstacles.around = [obstacles, {"again": obstacles}]
    ring: list = [1]
    ring.append(ring)
    table: dict = {"x": 1}
    table["table"] = table
    back = roundtrip({"map": obstacles, "ring": ring, "table": table})
    again = back["map"]
    assert type(again) is ObstacleMap and again.itself is again
    assert again.around[0] is again and again.around[1]["again"] is again
    assert back["ring"][1] is back["ring"] and back["table"]["table"] is back["table"]


@pytest.mark.parametrize("name", [
    "sb3_multisoc_evil.payload:X", "multicrowdnavx:Y", "multicrowdnav_evil.config:MultiCrowdNavConfig",
    "multicrowdnav.configx:MultiCrowdNavConfig", "multicrowdnav.config:MultiCrowdNavConfigX",
    "gymnasium.spaces.boxes:Box", "stable_baselines3x.common.running_mean_std:RunningMeanStd",
])
def test_look_alike_names_are_refused_before_anything_is_imported(name: str, tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """A name that starts like a module of the table is not in it: refused as such, and its module (here one that
    would import) is never imported."""
    import sys

    for package in ("sb3_multisoc_evil", "multicrowdnavx", "multicrowdnav_evil"):
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("IMPORTED = True\n")
    (tmp_path / "sb3_multisoc_evil" / "payload.py").write_text("class X:\n    pass\n")
    (tmp_path / "multicrowdnav_evil" / "config.py").write_text("class MultiCrowdNavConfig:\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    tree, arrays = to_data(MultiCrowdNavConfig())
    tree["class"] = name
    with pytest.raises(ValueError, match=r"^tree.class: class .* is not one that a state may hold"):
        from_data(tree, arrays)
    for package in ("sb3_multisoc_evil", "multicrowdnavx", "multicrowdnav_evil"):
        assert package not in sys.modules, f"{name}: {package} was imported"


def test_a_table_name_is_taken_only_from_the_class_that_names_itself_so(monkeypatch: pytest.MonkeyPatch) -> None:
    """``multicrowdnav.distribution`` imports ``BatchedMultiCrowdNav``: a table entry under that module's name
    finds a class whose own name differs, which is refused (the namespace is not a way to reach other classes)."""
    name = "multicrowdnav.distribution:BatchedMultiCrowdNav"
    monkeypatch.setattr(snapshot, "ALLOWED_CLASSES", snapshot.ALLOWED_CLASSES | {name})
    monkeypatch.setattr(snapshot, "_resolved", {})
    tree, arrays = to_data(MultiCrowdNavConfig())
    tree["class"] = name
    with pytest.raises(ValueError, match=r"tree.class: class 'multicrowdnav.distribution:BatchedMultiCrowdNav', "
                                         "which this version does not have"):
        from_data(tree, arrays)
