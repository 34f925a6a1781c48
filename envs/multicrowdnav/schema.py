"""The schema of the config dataclasses: each field's allowed values, declared once in its metadata.

A config class declares each field with a helper of this module (``real_field``, ``int_field``, ``pair_field``...),
which keeps a :class:`Check` in the field's metadata; its ``__post_init__`` calls :func:`validate_fields`, which
applies them and raises :class:`ValueError` naming the parameter, the value and what is allowed.
:func:`config_from_dict` builds a (nested) config from plain mappings and rejects unknown keys with a suggestion.

It imports no config class, so that the modules that declare config fields of their own (the scenarios' geometry,
:mod:`multicrowdnav.scenarios`) and :mod:`multicrowdnav.config`, which gathers them, can all use it.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .obstacles import obstacles_from_value


def _check_range(
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> None:
    """Raise ``ValueError`` unless ``value`` is a finite real number in the given interval."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}={value!r} must be a real number")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an int too large for a float
        finite = False
    if not finite:
        raise ValueError(f"{name}={value!r} must be finite and in range")
    lo_ok = low is None or (value >= low if low_inclusive else value > low)
    hi_ok = high is None or (value <= high if high_inclusive else value < high)
    if not (lo_ok and hi_ok):
        left = "(-inf" if low is None else ("[" if low_inclusive else "(") + f"{low:g}"
        right = "inf)" if high is None else f"{high:g}" + ("]" if high_inclusive else ")")
        raise ValueError(f"{name}={value!r} is out of range; allowed: {left}, {right}")


def check_int(name: str, value: Any, low: int, high: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name}={value!r} must be an integer")
    if value < low or (high is not None and value > high):
        hi = "inf" if high is None else str(high)
        raise ValueError(f"{name}={value!r} is out of range; allowed: integers in [{low}, {hi}]")


def check_seed(seed: Any) -> int | None:
    """``seed`` as a plain int (None stays None), refused by name unless it is an integer >= 0.

    :param seed: a seed: a Python or numpy integer >= 0 (not a bool), or None
    :raises ValueError: for anything else (numpy's ``SeedSequence`` would fail only at the first reset)
    """
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r} is not allowed; allowed: integers >= 0 (or None)")
    return int(seed)


def _check_choice(name: str, value: Any, choices: Sequence[str]) -> None:
    if not isinstance(value, str) or value not in choices:
        hint = difflib.get_close_matches(str(value), list(choices), n=1)
        extra = f" Did you mean {hint[0]!r}?" if hint else ""
        raise ValueError(f"{name}={value!r} is not allowed; choose one of {list(choices)}.{extra}")


def _check_bool(name: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"{name}={value!r} must be a bool")


def _check_pair(name: str, value: Any, low: float, high: float | None = None) -> None:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError(f"{name}={value!r} must be a pair (min, max)")
    _check_range(f"{name}[0]", value[0], low, high)
    _check_range(f"{name}[1]", value[1], low, high)
    if value[0] > value[1]:
        raise ValueError(f"{name}={value!r} must satisfy min <= max")


CHECK_KINDS = ("real", "optional_real", "int", "bool", "choice", "pair", "nested", "obstacles", "optional_nested",
               "int_pair", "choices", "ranges", "specs", "ints")


@dataclass(frozen=True)
class Check:
    """The allowed values of one config field, kept in its metadata (``field(metadata={"check": ...})``).

    The config classes declare each field's range once, with the helpers below; :func:`validate_fields`
    applies them when a config is built, and the tests draw valid and invalid values from :func:`config_schema`.

    :param kind: one of :data:`CHECK_KINDS`
    :param low: lower bound (``choice``: the allowed names; ``nested``: the config class)
    :param high: upper bound, or None for none
    :param low_inclusive: whether ``low`` itself is allowed
    :param high_inclusive: whether ``high`` itself is allowed
    """

    kind: str
    low: Any = None
    high: Any = None
    low_inclusive: bool = True
    high_inclusive: bool = True

    def validate(self, name: str, value: Any) -> Any:
        """Raise ``ValueError`` naming ``name``, the value and what is allowed; return the value normalised."""
        if self.kind == "real" or (self.kind == "optional_real" and value is not None):
            _check_range(name, value, self.low, self.high, low_inclusive=self.low_inclusive,
                         high_inclusive=self.high_inclusive)
        elif self.kind == "int":
            check_int(name, value, self.low, self.high)
        elif self.kind == "bool":
            _check_bool(name, value)
        elif self.kind == "choice":
            _check_choice(name, value, self.low)
        elif self.kind == "pair":
            _check_pair(name, value, self.low, self.high)
            return tuple(float(v) for v in value)  # lists from YAML become tuples, so configs stay hashable
        elif self.kind == "obstacles":
            return obstacles_from_value(value, name)
        elif self.kind == "nested" or (self.kind == "optional_nested" and value is not None):
            if isinstance(value, Mapping):
                return config_from_dict(self.low, value, prefix=f"{name}.")
            if not isinstance(value, self.low):
                raise ValueError(f"{name}={value!r} must be a {self.low.__name__} or a mapping of its fields")
        elif self.kind == "int_pair":
            if not isinstance(value, (tuple, list)) or len(value) != 2:
                raise ValueError(f"{name}={value!r} must be a pair of integers (min, max)")
            check_int(f"{name}[0]", value[0], self.low, self.high)
            check_int(f"{name}[1]", value[1], self.low, self.high)
            if value[0] > value[1]:
                raise ValueError(f"{name}={value!r} is an empty range; it must satisfy min <= max")
            return (int(value[0]), int(value[1]))
        elif self.kind == "choices":
            if isinstance(value, str):
                value = (value,)
            if not isinstance(value, (tuple, list)) or not value:
                raise ValueError(f"{name}={value!r} must be a non-empty list of names from {list(self.low)}")
            for i, item in enumerate(value):
                _check_choice(f"{name}[{i}]", item, self.low)
            return tuple(value)
        elif self.kind == "ints":
            if not isinstance(value, (tuple, list)):
                raise ValueError(f"{name}={value!r} must be a list of integers")
            for i, item in enumerate(value):
                check_int(f"{name}[{i}]", item, self.low, self.high)
            return tuple(int(v) for v in value)
        elif self.kind == "ranges":  # {field of self.low: [min, max]}: ranges of a config's real fields
            items = value.items() if isinstance(value, Mapping) else value
            try:
                items = [(str(k), v) for k, v in items]
            except (TypeError, ValueError):
                raise ValueError(f"{name}={value!r} must be a mapping of {self.low.__name__} fields to "
                                 "[min, max] ranges") from None
            reals = {f for f, check in config_schema(self.low) if check.kind == "real"}
            ints = {f for f, check in config_schema(self.low) if check.kind == "int"}  # drawn as integers
            out = []
            for key, pair in items:
                if key not in reals | ints:
                    hint = difflib.get_close_matches(key, sorted(reals | ints), n=1)
                    extra = f" Did you mean {hint[0]!r}?" if hint else ""
                    raise ValueError(f"{name} has no range {key!r}.{extra} Allowed: {sorted(reals | ints)}")
                field_check = dict(config_schema(self.low))[key]
                _check_pair(f"{name}.{key}", pair, -math.inf if field_check.low is None else field_check.low,
                            field_check.high)
                if key in ints:
                    if not all(float(bound).is_integer() for bound in pair):
                        raise ValueError(f"{name}.{key}={list(pair)} is not allowed; allowed: a range of integers "
                                         "[first, last], both included")
                    pair = (int(pair[0]), int(pair[1]))
                else:
                    pair = (float(pair[0]), float(pair[1]))
                for bound in pair:
                    field_check.validate(f"{name}.{key}", bound)
                out.append((key, pair))
            return tuple(out)
        elif self.kind == "specs":  # a non-empty list of self.low configs (or mappings of their fields)
            if not isinstance(value, (tuple, list)) or not value:
                raise ValueError(f"{name}={value!r} must be a non-empty list of {self.low.__name__} mappings")
            out = []
            for i, item in enumerate(value):
                if isinstance(item, Mapping):
                    try:
                        item = config_from_dict(self.low, item, prefix=f"{name}[{i}].")
                    except ValueError as error:
                        raise ValueError(f"{name}[{i}]: {error}") from None
                elif not isinstance(item, self.low):
                    raise ValueError(f"{name}[{i}]={item!r} must be a {self.low.__name__} or a mapping of its fields")
                out.append(item)
            return tuple(out)
        return value


def real_field(default: float, low: float | None, high: float | None, *, low_inclusive: bool = True) -> Any:
    return field(default=default, metadata={"check": Check("real", low, high, low_inclusive)})


def optional_real_field(default: float | None, low: float, high: float, *, low_inclusive: bool = True) -> Any:
    return field(default=default, metadata={"check": Check("optional_real", low, high, low_inclusive)})


def int_field(default: int, low: int, high: int | None = None) -> Any:
    return field(default=default, metadata={"check": Check("int", low, high)})


def bool_field(default: bool) -> Any:
    return field(default=default, metadata={"check": Check("bool")})


def choice_field(default: str, choices: Sequence[str]) -> Any:
    return field(default=default, metadata={"check": Check("choice", choices)})


def pair_field(default: tuple[float, float], low: float, high: float) -> Any:
    return field(default=default, metadata={"check": Check("pair", low, high)})


def nested_field(cls: type) -> Any:
    return field(default_factory=cls, metadata={"check": Check("nested", cls)})


def obstacles_field() -> Any:
    return field(default=(), metadata={"check": Check("obstacles")})


def checked_field(default: Any, kind: str, low: Any = None, high: Any = None) -> Any:
    return field(default=default, metadata={"check": Check(kind, low, high)})


def config_schema(cls: type) -> list[tuple[str, Check]]:
    """``(field name, check)`` of every field of a config class, in declaration order."""
    return [(f.name, f.metadata["check"]) for f in dataclasses.fields(cls)]


def validate_fields(config: Any, prefix: str = "") -> None:
    """Check every field of a config against its :class:`Check` (in declaration order), normalising in place."""
    for name, check in config_schema(type(config)):
        value = getattr(config, name)
        normalised = check.validate(prefix + name, value)
        if normalised is not value:
            object.__setattr__(config, name, normalised)


def suggest_unknown(cls: type, keys: set[str], prefix: str) -> None:
    names = [f.name for f in dataclasses.fields(cls)]
    for key in sorted(keys):
        hint = difflib.get_close_matches(key, names, n=1)
        extra = f" Did you mean {prefix + hint[0]!r}?" if hint else ""
        raise ValueError(f"unknown config key {prefix + key!r} for {cls.__name__}.{extra} Known keys: {names}")


def config_from_dict(cls: type, values: Mapping[str, Any], prefix: str = "") -> Any:
    """Build the config dataclass ``cls`` from a mapping, rejecting unknown keys with a suggestion.

    :param cls: a config dataclass (those of :mod:`multicrowdnav.config`, a scenario's geometry...)
    :param values: field values; nested configs may be given as mappings
    :param prefix: used in error messages for nested configs
    """
    if not isinstance(values, Mapping):
        raise ValueError(f"{prefix or cls.__name__} must be a mapping, got {values!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - names
    if unknown:
        suggest_unknown(cls, unknown, prefix)
    return cls(**dict(values))


# the old private names, kept for code that still imports them
_real = real_field
_optional_real = optional_real_field
_int = int_field
_bool = bool_field
_choice = choice_field
_pair = pair_field
_nested = nested_field
_obstacles = obstacles_field
_field = checked_field
_check_int = check_int
_suggest_unknown = suggest_unknown
