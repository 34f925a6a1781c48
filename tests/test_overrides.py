"""``apply_overrides`` (sb3_multisoc.run.spec), as properties: the order given, dotted keys through missing or None
mappings, deep merges, inputs left alone (issue 45: each fails on a small bug that the example tests let through)."""

from __future__ import annotations

import copy
import functools
import itertools
from collections.abc import Iterator, Mapping
from typing import Any

import pytest

from sb3_multisoc.run.spec import apply_overrides

BASE = {"policy_kwargs": {"architecture": "compact", "n_head": 4}, "gamma": 0.99,
        "env_kwargs": {"reward": {"goal": 1.0, "collision": -0.25}, "max_steps": 100}}
#: overrides that touch the same fields through dotted keys and mappings, so that their order matters
OVERRIDES = [
    ("policy_kwargs.n_head", 2),
    ("policy_kwargs", {"n_head": 8, "gat_heads": 2}),
    ("env_kwargs.reward.goal", 10.0),
    ("env_kwargs", {"reward": {"goal": 5.0}, "max_steps": 50}),
    ("gamma", 0.9),
    ("env_kwargs.reward", {"collision": -1.0}),
]


class _ReadOnly(Mapping):
    """A mapping that is not a dict (as a YAML loader's or a frozen config's may be)."""

    def __init__(self, items: dict[str, Any]) -> None:
        self._items = dict(items)

    def __getitem__(self, key: str) -> Any:
        return self._items[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)


def _one_at_a_time(base: dict, pairs) -> dict:
    return functools.reduce(lambda merged, pair: apply_overrides(merged, dict([pair])), pairs, base)


def test_overrides_apply_in_the_order_given() -> None:
    """The issue's case, then every order of three overrides of the same fields: applying them together is applying
    them one after the other, in that order (a later key wins)."""
    assert apply_overrides(BASE, {"policy_kwargs.n_head": 2, "policy_kwargs": {"n_head": 8}})[
        "policy_kwargs"]["n_head"] == 8
    assert apply_overrides(BASE, {"policy_kwargs": {"n_head": 8}, "policy_kwargs.n_head": 2})[
        "policy_kwargs"]["n_head"] == 2
    results = set()
    for pairs in itertools.permutations(OVERRIDES, 3):
        together = apply_overrides(BASE, dict(pairs))
        assert together == _one_at_a_time(BASE, pairs), pairs
        results.add(repr(together))
    assert len(results) > 20  # the orders do give different results


@pytest.mark.parametrize("path", ["a", "a.b", "a.b.c"])
def test_a_dotted_key_goes_through_none_and_missing_mappings(path: str) -> None:
    """A None or missing mapping anywhere on a dotted key's path becomes a mapping with that one field, as the
    docstring promises (``policy_kwargs: null`` in a zoo entry, then ``-params policy_kwargs.n_head:2``)."""
    parts = path.split(".")
    for depth in range(len(parts) + 1):
        # the path exists down to `depth`, the mapping there is None (or missing at the full depth)
        base: dict = {"other": 1}
        node = base
        for part in parts[:depth]:
            node[part] = {"kept": True}
            node = node[part]
        if depth < len(parts):
            node[parts[depth]] = None
        key = ".".join(parts + ["leaf"])
        merged = apply_overrides(base, {key: 3})
        node = merged
        for part in parts:
            node = node[part]
        assert node["leaf"] == 3 and merged["other"] == 1
        # the mappings above the None keep their other fields
        node = merged
        for part in parts[:depth]:
            node = node[part]
            assert node["kept"] is True


def test_a_dotted_key_through_a_value_that_is_not_a_mapping_is_refused() -> None:
    with pytest.raises(ValueError, match=r"'gamma.x' sets a field of 'gamma', but gamma is 0.99, not a mapping"):
        apply_overrides(BASE, {"gamma.x": 1})
    with pytest.raises(ValueError, match=r"'env_kwargs.max_steps.x' sets a field of 'env_kwargs.max_steps'"):
        apply_overrides(BASE, {"env_kwargs.max_steps.x": 1})
    with pytest.raises(ValueError, match=r"the key 'a..b' has an empty part"):
        apply_overrides(BASE, {"a..b": 1})
    # a mapping that is not a dict on the way is copied into a dict, not refused
    merged = apply_overrides({"a": _ReadOnly({"b": 1})}, {"a.c": 2})
    assert merged == {"a": {"b": 1, "c": 2}} and type(merged["a"]) is dict


def test_mappings_merge_deeply_and_the_inputs_are_left_alone() -> None:
    """Every pair of the overrides, in both orders: a mapping keeps the fields it does not name, at every depth;
    neither the base nor the overrides change (a later override cannot write through into them)."""
    merged = apply_overrides(BASE, {"env_kwargs": {"reward": {"goal": 5.0}}})
    assert merged["env_kwargs"] == {"reward": {"goal": 5.0, "collision": -0.25}, "max_steps": 100}
    for pairs in itertools.permutations(OVERRIDES, 2):
        base, overrides = copy.deepcopy(BASE), copy.deepcopy(dict(pairs))
        merged = apply_overrides(base, overrides)
        assert base == BASE and overrides == dict(pairs)
        merged["env_kwargs"]["reward"]["goal"] = -7.0
        merged["policy_kwargs"]["n_head"] = -7
        assert base == BASE and overrides == dict(pairs)
