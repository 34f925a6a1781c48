"""The layout of ``multicrowdnav.scenarios``: one module per scenario, each declaring the geometry fields it reads,
and :class:`~multicrowdnav.config.GeometryConfig` gathering them (each field declared once, in the old order)."""

from __future__ import annotations

import configparser
import dataclasses
import importlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import multicrowdnav
from multicrowdnav import GeometryConfig, make_config
from multicrowdnav.batched import BatchedMultiCrowdNav
from multicrowdnav.registry import SCENARIO_CLASSES
from multicrowdnav.scenarios import ScenarioGeometry

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "envs" / "multicrowdnav" / "scenarios"
#: the package's modules that hold no scenario of their own
SHARED = {"__init__", "base", "reward", "zones"}
#: registered names whose class lives in another scenario's module (the same scene without humans)
VARIANT_OF = {"multi_robot": "circle_crossing"}
#: GeometryConfig's fields in the order they were declared in multicrowdnav.config (``Known keys`` in messages)
FIELD_ORDER = ["corridor_length", "corridor_width", "room_length", "room_width", "door_width", "wall_thickness",
               "zone_depth", "square_width", "arena_size", "n_obstacles", "obstacle_size", "layout_seed"]
#: the smallest settings that build each scenario (random_obstacles: a room with a few obstacles)
SETTINGS = {"circle_crossing": ("R2H3", {}), "multi_robot": ("R2H0", {}),
            "random_obstacles": ("R2H3", {"geometry": {"n_obstacles": 4}})}


def _field_names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def test_each_registered_scenario_lives_in_its_own_module() -> None:
    modules = {name: cls.__module__ for name, cls in SCENARIO_CLASSES.items()}
    for name, module in modules.items():
        assert module == f"multicrowdnav.scenarios.{VARIANT_OF.get(name, name)}", (name, module)
    # every other module of the package is a scenario's: one file per scenario
    files = {path.stem for path in PACKAGE.glob("*.py")}
    assert files - SHARED == {VARIANT_OF.get(name, name) for name in SCENARIO_CLASSES}
    assert not (ROOT / "envs" / "multicrowdnav" / "scenarios.py").exists()


def test_each_scenario_declares_its_geometry_in_its_module() -> None:
    shared = {"multicrowdnav.scenarios.base", "multicrowdnav.scenarios.zones"}
    for name, cls in SCENARIO_CLASSES.items():
        geometry = cls.geometry_class
        assert issubclass(geometry, ScenarioGeometry) and dataclasses.is_dataclass(geometry), name
        assert geometry.__dataclass_params__.frozen and all(f.kw_only for f in dataclasses.fields(geometry)), name
        # its own geometry class, or the shared one of a scenario without sizes of its own
        assert geometry.__module__ in {cls.__module__} | shared, (name, geometry)
        assert issubclass(GeometryConfig, geometry), f"GeometryConfig does not inherit {name}'s {geometry.__name__}"


def test_geometry_config_is_the_union_of_the_scenarios_geometry_fields_each_declared_once() -> None:
    union = set().union(*(_field_names(cls.geometry_class) for cls in SCENARIO_CLASSES.values()))
    assert set(_field_names(GeometryConfig)) == union
    assert _field_names(GeometryConfig) == FIELD_ORDER
    declared: dict[str, list[str]] = {}
    for cls in GeometryConfig.__mro__:
        for name in vars(cls).get("__annotations__", {}):
            declared.setdefault(name, []).append(cls.__qualname__)
    assert {name: where for name, where in declared.items() if len(where) != 1} == {}
    assert "__annotations__" not in vars(GeometryConfig) or not vars(GeometryConfig)["__annotations__"]


def test_geometry_config_keeps_its_checks_and_messages() -> None:
    assert GeometryConfig().door_width == 1.2 and GeometryConfig().obstacle_size == (0.3, 1.5)
    assert make_config("R1H2", geometry={"door_width": 1.5}).geometry.door_width == 1.5
    with pytest.raises(ValueError, match=r"geometry.door_width=-1 is out of range; allowed: \(0, 1000\]"):
        GeometryConfig(door_width=-1)
    with pytest.raises(ValueError, match=r"geometry.n_obstacles=51 is out of range; allowed: integers in \[0, 50\]"):
        make_config("R1H2", geometry={"n_obstacles": 51})
    with pytest.raises(ValueError, match=r"Did you mean 'geometry.door_width'\? Known keys: \['corridor_length', "
                                         r"'corridor_width', 'room_length'"):
        make_config("R1H2", geometry={"door_widht": 1.5})
    with pytest.raises(TypeError):
        GeometryConfig(16.0)  # keyword-only, as before


class _Recorder:
    """A stand-in for ``config.geometry`` that notes which fields are read."""

    def __init__(self, geometry: GeometryConfig) -> None:
        self._geometry = geometry
        self.read: set[str] = set()

    def __getattr__(self, name: str) -> Any:
        self.read.add(name)
        return getattr(self._geometry, name)


@pytest.mark.parametrize("name", sorted(SCENARIO_CLASSES))
def test_a_scenario_reads_only_the_fields_of_its_geometry_class(name: str) -> None:
    env_id, overrides = SETTINGS.get(name, ("R2H3", {}))
    config = make_config(env_id, scenario=name, mode="respawn", max_steps=5, **overrides)
    recorder = _Recorder(config.geometry)
    object.__setattr__(config, "geometry", recorder)
    engine = BatchedMultiCrowdNav(config, 2)
    engine.reset(seeds=[0, 1])
    for _ in range(8):  # past max_steps: the copies reset, robots respawn, humans get new goals
        engine.step(np.zeros((engine.n_envs, 2), dtype=np.float32))
    assert recorder.read <= set(_field_names(SCENARIO_CLASSES[name].geometry_class)), recorder.read


def test_the_old_module_names_still_import_and_resolve() -> None:
    from sb3_multisoc.run.snapshot import _resolve

    old = importlib.import_module("multicrowdnav.scenario_random")
    assert old is importlib.import_module("multicrowdnav.scenarios.random_obstacles")
    assert old.RandomObstacles is multicrowdnav.RandomObstacles
    # what the single-module multicrowdnav.scenarios exported, and the class names committed states hold
    from multicrowdnav.scenarios import (  # noqa: F401
        _BATCH,
        _FREE_CELL,
        _PACKING,
        _TRIES_WITH_OBSTACLES,
        RewardTerms,
        SpawnArea,
        ZoneScenario,
        _first_clear,
        _walls_around,
        make_scenario,
    )

    for name in ("Intersection", "MultiRobot", "SquareCrossing", "Zone", "CircleCrossing", "Corridor", "Doorway"):
        assert _resolve(f"multicrowdnav.scenarios:{name}").__module__.startswith("multicrowdnav.scenarios.")
    assert _resolve("multicrowdnav.scenario_random:RandomObstacles") is multicrowdnav.RandomObstacles


def test_setup_cfg_installs_the_package() -> None:
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    packages = config["options"]["packages"].split()
    subpackages = {f"multicrowdnav.{p.parent.name}" for p in (ROOT / "envs" / "multicrowdnav").glob("*/__init__.py")}
    assert subpackages <= set(packages)
