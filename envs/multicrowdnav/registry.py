"""Registries of the simulator's variants: scenarios and human policies, by the name configs use.

A variant registers itself where it is defined, so adding one touches its own module only::

    @register_scenario("corridor")
    class Corridor(Scenario): ...

The config validates names against these registries (:data:`SCENARIOS` and :data:`HUMAN_POLICIES` are live
views of them), and the engine builds the variant from them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

T = TypeVar("T", bound=type)

#: scenario name -> :class:`~multicrowdnav.scenarios.Scenario` subclass
SCENARIO_CLASSES: dict[str, type] = {}
#: ``human.policy`` name -> :class:`~multicrowdnav.humans.HumanPolicy` subclass
HUMAN_POLICY_CLASSES: dict[str, type] = {}


class RegisteredNames(Sequence[str]):
    """A read-only, live tuple-like view of a registry's names, in registration order."""

    def __init__(self, registry: dict[str, Any]) -> None:
        self._registry = registry

    def __getitem__(self, index: Any) -> Any:
        return tuple(self._registry)[index]

    def __len__(self) -> int:
        return len(self._registry)

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(self._registry))

    def __contains__(self, name: object) -> bool:
        return name in self._registry

    def __repr__(self) -> str:
        return repr(tuple(self._registry))


SCENARIOS = RegisteredNames(SCENARIO_CLASSES)
HUMAN_POLICIES = RegisteredNames(HUMAN_POLICY_CLASSES)


def _register(registry: dict[str, type], kind: str, names: tuple[str, ...]) -> Callable[[T], T]:
    def decorator(cls: T) -> T:
        for name in names:
            if name in registry and registry[name] is not cls:
                raise ValueError(f"{kind} {name!r} is already registered to {registry[name].__qualname__}")
            registry[name] = cls
        return cls

    return decorator


def register_scenario(*names: str) -> Callable[[T], T]:
    """Class decorator: make a scenario available as ``scenario=name``."""
    return _register(SCENARIO_CLASSES, "scenario", names)


def register_human_policy(*names: str) -> Callable[[T], T]:
    """Class decorator: make a human policy available as ``human={"policy": name}``."""
    return _register(HUMAN_POLICY_CLASSES, "human policy", names)
