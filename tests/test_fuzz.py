"""Property-based fuzzing with hypothesis: config validation, valid configs, actions and degenerate scenes.

* every invalid value of every config field (out of range, NaN, inf, wrong types, bools for numbers or
  numbers for bools, bad choices, malformed pairs) raises ``ValueError`` naming the parameter, through
  the dataclass constructors and through ``make_config``; so does every malformed ``obstacles`` list (not a list,
  bad mappings, degenerate polygons, unknown keys);
* every valid value is accepted, and random valid configurations build an env that resets and steps with
  finite outputs inside the observation space;
* every finite action is clipped to ``v_pref`` along its own direction;
* the observation builder on degenerate scenes set by hand (coincident entities, an entity exactly at the
  sensor range, zero velocities, every entity outside the field of view) gives finite observations inside
  the space with consistent masks (padding slots all zero), and the env steps on from them.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from multicrowdnav import HUMAN_POLICIES, MultiCrowdNavEnv, make_config
from multicrowdnav.config import (
    CHECK_KINDS,
    FINISHED_ROBOT_MOTIONS,
    KINEMATICS,
    MODES,
    Check,
    GeometryConfig,
    HumanConfig,
    MultiCrowdNavConfig,
    RewardConfig,
    RobotConfig,
    config_schema,
)
from multicrowdnav.obstacles import Circle, Polygon, box, obstacles_from_value, wall

#: the human policies the draws take: JuPedSim's humans (an external simulator with its own placement rules, which
#: refuses overlapping humans and robots that humans see) are tested in tests/test_jupedsim.py
FUZZED_POLICIES = tuple(p for p in HUMAN_POLICIES if p != "jupedsim")

FUZZ = settings(max_examples=60, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
FUZZ_ENV = settings(FUZZ, max_examples=50)

INF = math.inf
NAN = math.nan

# --------------------------------------------------------------------------------------------- field specs
# (class, field, name in messages, kind, low, high, low_inclusive, high_inclusive), derived from the checks the
# config classes declare (multicrowdnav.config.config_schema); kinds: real, int, bool, choice (low = the
# choices), pair, optional_real, nested (low = the class), obstacles
PREFIXES = {RobotConfig: "robot.", HumanConfig: "human.", RewardConfig: "reward.", GeometryConfig: "geometry.",
            MultiCrowdNavConfig: ""}
#: the nested config classes and their field names in MultiCrowdNavConfig
NESTED = {cls: prefix.rstrip(".") for cls, prefix in PREFIXES.items() if prefix}
SPECS: list[tuple[type, str, str, str, Any, Any, bool, bool]] = [
    (cls, name, prefix + name, check.kind, check.low, check.high, check.low_inclusive, check.high_inclusive)
    for cls, prefix in PREFIXES.items()
    for name, check in config_schema(cls)
]
SPEC_IDS = [s[2] for s in SPECS]


def test_every_field_declares_its_check() -> None:
    for cls in PREFIXES:
        for f in dataclasses.fields(cls):
            check = f.metadata.get("check")
            assert isinstance(check, Check) and check.kind in CHECK_KINDS, f"{cls.__name__}.{f.name}"
    # spot checks that the declared ranges are the documented ones
    assert dict(config_schema(RobotConfig))["fov_deg"] == Check("real", 0.0, 360.0, low_inclusive=False)
    assert dict(config_schema(HumanConfig))["policy"].low is HUMAN_POLICIES
    assert dict(config_schema(MultiCrowdNavConfig))["human"] == Check("nested", HumanConfig)
    assert dict(config_schema(MultiCrowdNavConfig))["geometry"] == Check("nested", GeometryConfig)
    assert dict(config_schema(MultiCrowdNavConfig))["obstacles"] == Check("obstacles")


# --------------------------------------------------------------------------------------------- strategies
#: values of the wrong type for any numeric or choice field (numpy arrays of choices are tested on their own)
WRONG_TYPES = st.one_of(
    st.none(),
    st.text(max_size=8),
    st.binary(max_size=4),
    st.lists(st.floats(allow_nan=False), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.complex_numbers(allow_nan=False, allow_infinity=False).filter(lambda z: z.imag != 0),
    st.just(object()),
)


finite = st.floats(-50.0, 50.0, allow_nan=False)
point = st.tuples(finite, finite)
#: malformed single obstacles: each raises inside a list
BAD_OBSTACLES = st.one_of(
    st.integers(), st.floats(), st.text(max_size=5), st.none(), st.lists(st.integers(), max_size=3),
    st.just({}),
    st.just({"vertices": [[0.0, 0.0], [1.0, 1.0]]}),  # too few vertices
    st.just({"vertices": [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]}),  # collinear: no area
    st.just({"vertices": [[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 2.0]]}),  # a bow tie: edges cross
    st.just({"vertices": [[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]}),  # a repeated vertex
    st.just({"vertices": [[0.0, 0.0], [1.0, 0.0], [0.0, NAN]]}),
    st.just({"vertices": [[0.0, 0.0], [1.0, 0.0], [0.0, INF]]}),
    st.just({"vertices": [[0.0, 0.0], [1.0, 0.0], [0.0, 1e9]]}),  # out of range
    st.just({"vertices": [[0.0, 0.0], [1.0, 0.0], [0.0, "1"]]}),
    st.just({"vertices": [[0.0, 0.0], [1.0, 0.0], [True, 1.0]]}),
    st.just({"vertices": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]}),
    st.just({"vertices": "abc"}),
    st.just({"center": [0.0, 0.0]}),  # no radius
    st.just({"radius": 1.0}),  # no center
    st.builds(lambda r: {"center": [0.0, 0.0], "radius": r},
              st.one_of(st.floats(max_value=1e-3, exclude_max=True), st.just(NAN), st.just(INF), st.just(True),
                        st.text(max_size=2), st.floats(min_value=1e4, exclude_min=True))),
    st.just({"center": [0.0, NAN], "radius": 1.0}),
    st.just({"center": 3.0, "radius": 1.0}),
    st.just({"start": [0.0, 0.0], "end": [0.0, 0.0]}),  # a wall with no length
    st.just({"start": [0.0, 0.0], "end": [1.0, 0.0], "thickness": 0.0}),
    st.just({"start": [0.0, 0.0], "end": [1.0, 0.0], "thickness": -1.0}),
    st.just({"start": [0.0, 0.0]}),
    st.builds(lambda key: {"center": [0.0, 0.0], "radius": 1.0, key: 1},
              st.text(min_size=1, max_size=6).filter(lambda k: k not in ("center", "radius"))),  # unknown keys
    st.just({"vertices": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], "color": "red"}),
)
#: valid single obstacles: shapes and the mappings YAML gives
GOOD_OBSTACLES = st.one_of(
    st.builds(lambda c, r: Circle(center=c, radius=r), point, st.floats(1e-3, 5.0)),
    st.builds(lambda c, r: {"center": list(c), "radius": r}, point, st.floats(1e-3, 5.0)),
    st.builds(lambda c, w, h: box(c, (w, h)), point, st.floats(0.01, 5.0), st.floats(0.01, 5.0)),
    st.builds(lambda a, d, t: {"start": list(a), "end": [a[0] + d[0], a[1] + d[1]], "thickness": t}, point,
              st.tuples(st.floats(0.1, 5.0), st.floats(-5.0, 5.0)), st.floats(0.01, 1.0)),
    st.builds(lambda a, d: wall(a, (a[0], a[1] + d)), point, st.floats(0.1, 5.0)),
    st.builds(lambda c, s, flip: {"vertices": [[c[0], c[1]], [c[0] + s, c[1]], [c[0], c[1] + s]][:: -1 if flip else 1]},
              point, st.floats(0.01, 5.0), st.booleans()),
    st.just(Polygon(vertices=((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (1.0, 0.5), (0.0, 2.0)))),  # not convex
)


def _out_of_range_reals(low, high, low_inclusive, high_inclusive) -> st.SearchStrategy:
    parts = [st.just(NAN), st.just(INF), st.just(-INF)]
    if low is not None:
        parts.append(st.floats(max_value=low, exclude_max=low_inclusive, allow_nan=False, allow_infinity=False,
                               min_value=low - 1e12))
        parts.append(st.integers(min_value=-10**9, max_value=math.ceil(low) - 1))
        if not low_inclusive:
            parts.append(st.just(float(low)))
            if float(low).is_integer():
                parts.append(st.just(int(low)))
    if high is not None:
        parts.append(st.floats(min_value=high, exclude_min=high_inclusive, allow_nan=False, allow_infinity=False,
                               max_value=high + 1e12))
        parts.append(st.integers(min_value=math.floor(high) + 1, max_value=10**9))
    return st.one_of(*parts)


def invalid_values(spec) -> st.SearchStrategy:
    _, _, _, kind, low, high, lo_inc, hi_inc = spec
    if kind == "real":
        return st.one_of(_out_of_range_reals(low, high, lo_inc, hi_inc), st.booleans(), WRONG_TYPES)
    if kind == "optional_real":  # None is valid here
        return st.one_of(_out_of_range_reals(low, high, lo_inc, hi_inc), st.booleans(),
                         WRONG_TYPES.filter(lambda v: v is not None))
    if kind == "int":
        parts = [st.integers(min_value=low - 10**6, max_value=low - 1), st.booleans(),
                 st.floats(allow_nan=True, allow_infinity=True), WRONG_TYPES]
        if high is not None:
            parts.append(st.integers(min_value=high + 1, max_value=high + 10**6))
        return st.one_of(*parts)
    if kind == "bool":
        return st.one_of(st.integers(), st.floats(), WRONG_TYPES)
    if kind == "choice":
        return st.one_of(st.text(max_size=12).filter(lambda s: s not in low), st.integers(), st.floats(),
                         st.sampled_from([c.upper() for c in low] + [c + " " for c in low]),
                         WRONG_TYPES.filter(lambda v: not isinstance(v, str)))
    if kind == "pair":
        element = st.floats(min_value=low, max_value=high)
        good_pair = st.tuples(element, element).map(sorted).map(tuple)
        return st.one_of(
            st.none(), st.floats(), st.text(max_size=3), st.dictionaries(st.text(max_size=2), st.floats(), max_size=2),
            st.lists(element, min_size=0, max_size=1), st.lists(element, min_size=3, max_size=5),
            st.tuples(_out_of_range_reals(low, high, True, True), element),
            st.tuples(element, _out_of_range_reals(low, high, True, True)),
            st.tuples(st.booleans() | st.text(max_size=2) | st.none(), element),
            good_pair.filter(lambda p: p[0] < p[1]).map(lambda p: (p[1], p[0])),  # min > max
        )
    if kind == "nested":
        wrong_class = st.builds(RewardConfig) if low is not RewardConfig else st.builds(RobotConfig)
        return st.one_of(st.integers(), st.floats(), st.text(max_size=5), st.none(),
                         st.lists(st.integers(), max_size=2), st.just({"no_such_field": 1}), wrong_class)
    if kind == "optional_nested":  # None is valid here (no scene distribution)
        return st.one_of(st.integers(), st.floats(), st.text(max_size=5), st.lists(st.integers(), max_size=2),
                         st.just({"no_such_field": 1}), st.just({"scenes": []}), st.builds(RobotConfig))
    if kind == "obstacles":
        bad_list = st.tuples(st.lists(GOOD_OBSTACLES, max_size=2), BAD_OBSTACLES, st.lists(GOOD_OBSTACLES, max_size=2))
        return st.one_of(
            st.integers(), st.floats(), st.text(max_size=5), st.none(), st.booleans(),
            st.just({"center": [0.0, 0.0], "radius": 1.0}),  # one mapping, not a list of them
            GOOD_OBSTACLES.filter(lambda v: not isinstance(v, dict)),  # one shape, not a list
            bad_list.map(lambda parts: [*parts[0], parts[1], *parts[2]]),
            bad_list.map(lambda parts: (*parts[0], parts[1], *parts[2])),
        )
    raise AssertionError(kind)


def _real(low, high, low_inclusive, high_inclusive) -> st.SearchStrategy:
    return st.floats(min_value=low, max_value=high, exclude_min=not low_inclusive, exclude_max=not high_inclusive,
                     allow_nan=False, allow_infinity=False)


def valid_values(spec) -> st.SearchStrategy:
    _, _, _, kind, low, high, lo_inc, hi_inc = spec
    if kind == "real":
        ints = st.integers(min_value=math.ceil(low), max_value=math.floor(high))
        return st.one_of(_real(low, high, lo_inc, hi_inc),
                         ints.filter(lambda v: (v >= low if lo_inc else v > low) and v <= high))
    if kind == "optional_real":
        return st.one_of(st.none(), _real(low, high, lo_inc, hi_inc))
    if kind == "int":
        return st.integers(min_value=low, max_value=high if high is not None else 10**12)
    if kind == "bool":
        return st.booleans()
    if kind == "choice":
        return st.sampled_from(low)
    if kind == "pair":
        element = st.floats(min_value=low, max_value=high)
        return st.tuples(element, element).map(lambda p: (min(p), max(p))) | st.lists(element, min_size=2,
                                                                                        max_size=2).map(sorted)
    if kind == "nested":
        return st.one_of(st.builds(low), st.just({}))
    if kind == "optional_nested":
        return st.one_of(st.none(), st.builds(low), st.just({}))
    if kind == "obstacles":
        return st.one_of(st.lists(GOOD_OBSTACLES, max_size=4), st.lists(GOOD_OBSTACLES, max_size=3).map(tuple))
    raise AssertionError(kind)


def _build(cls: type, name: str, value: Any, via: str) -> Any:
    """Build ``cls`` with one field set, directly or through ``make_config`` (nested fields as mappings)."""
    base: dict[str, Any] = {}
    if cls is MultiCrowdNavConfig:
        if name == "scenario" and value == "multi_robot":
            base["n_humans"] = 0
        if name == "robot_area":
            base["robot_min_travel"] = 0.0  # the only cross-field rule; checked on its own below
        if name == "robot_min_travel":
            base["robot_area"] = 1e3
        if name == "n_humans":
            base["scenario"] = "circle_crossing"
        if via == "make_config":
            return make_config(None, **{**base, name: value})
        return MultiCrowdNavConfig(**{**base, name: value})
    if via == "make_config":
        return make_config(None, **{NESTED[cls]: {name: value}})
    return cls(**{name: value})


# --------------------------------------------------------------------------------------------- config fuzzing
@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
@FUZZ
@given(data=st.data())
def test_every_invalid_value_raises_a_value_error_naming_the_parameter(spec, data) -> None:
    cls, name, full_name, kind, *_ = spec
    value = data.draw(invalid_values(spec), label="value")
    via = data.draw(st.sampled_from(["constructor", "make_config"]), label="via")
    if via == "make_config" and kind == "nested":
        assume(value is not None)  # make_config(robot=None) means "the default", by design
    with pytest.raises(ValueError) as info:
        _build(cls, name, value, via)
    message = str(info.value)
    assert full_name in message, message
    assert "\n" not in message  # one line


@pytest.mark.parametrize("spec", SPECS, ids=SPEC_IDS)
@settings(FUZZ, max_examples=25)
@given(data=st.data())
def test_every_valid_value_is_accepted(spec, data) -> None:
    cls, name, *_ = spec
    value = data.draw(valid_values(spec), label="value")
    via = data.draw(st.sampled_from(["constructor", "make_config"]), label="via")
    built = _build(cls, name, value, via)
    if cls is not MultiCrowdNavConfig:
        built = getattr(built, NESTED[cls]) if via == "make_config" else built
    stored = getattr(built, name)
    if spec[3] == "pair":
        assert stored == (float(value[0]), float(value[1]))
    elif spec[3] == "nested" or (spec[3] == "optional_nested" and value is not None):
        assert isinstance(stored, spec[4])
    elif spec[3] == "obstacles":
        assert stored == obstacles_from_value(value) and type(stored) is tuple
        assert all(isinstance(shape, (Polygon, Circle)) for shape in stored)
    else:
        assert stored == value and type(stored) is type(value)
    hash(built)  # configs stay hashable


@FUZZ
@given(area=_real(1e-3, 1e3, True, True), fraction=st.floats(0.0, 2.0))
def test_robot_min_travel_must_fit_in_the_robot_area(area, fraction) -> None:
    limit = 2.0 * math.sqrt(2.0) * area * 0.95
    travel = min(1e3, fraction * limit)
    if travel > limit:
        with pytest.raises(ValueError, match="robot_min_travel"):
            MultiCrowdNavConfig(robot_area=area, robot_min_travel=travel)
    else:
        assert MultiCrowdNavConfig(robot_area=area, robot_min_travel=travel).robot_min_travel == travel


@FUZZ
@given(n_humans=st.integers(1, 5000))
def test_multi_robot_scenario_needs_zero_humans(n_humans) -> None:
    with pytest.raises(ValueError, match="n_humans"):
        MultiCrowdNavConfig(scenario="multi_robot", n_humans=n_humans)


@pytest.mark.parametrize("value", ["5", None, [3], {"n": 1}, "many"])
def test_make_config_with_a_non_numeric_n_humans_raises_a_value_error(value) -> None:
    """A non-numeric ``n_humans`` raises a ValueError naming it (``make_config`` once compared ``n_humans > 0``
    before validation: a TypeError, and ``sb3-multisoc evaluate --env-kwargs n_humans:abc`` printed a traceback)."""
    with pytest.raises(ValueError, match="n_humans"):
        make_config("R2H4", n_humans=value)


@pytest.mark.parametrize(("cls", "name"), [(RobotConfig, "radius"), (RewardConfig, "collision_penalty"),
                                           (MultiCrowdNavConfig, "time_step"), (HumanConfig, "sf_b")])
def test_huge_integers_raise_a_value_error_naming_the_parameter(cls, name) -> None:
    """Integers beyond any float raise a ValueError naming the parameter (``_check_range`` once called
    ``math.isfinite`` on them, which raises OverflowError above 1e308)."""
    with pytest.raises(ValueError, match=name):
        cls(**{name: 10**400})
    with pytest.raises(ValueError, match=name):
        cls(**{name: -(10**400)})


@pytest.mark.parametrize(("cls", "name", "choice"), [(RobotConfig, "kinematics", "holonomic"),
                                                     (HumanConfig, "policy", "sf"),
                                                     (MultiCrowdNavConfig, "mode", "respawn")])
def test_numpy_arrays_for_choice_fields_raise_a_value_error_naming_the_parameter(cls, name, choice) -> None:
    """Numpy arrays raise a ValueError naming the choice field (``_check_choice`` once used ``value not in
    choices``: a 1-element array of a valid choice passed and was stored as an array, a longer one raised numpy's
    'truth value is ambiguous' ValueError without the name)."""
    for value in (np.array([choice]), np.array([choice, choice])):
        with pytest.raises(ValueError, match=name):
            cls(**{name: value})


# --------------------------------------------------------------------------------------------- valid configs
@st.composite
def valid_env_overrides(draw) -> dict[str, Any]:
    """Random valid configurations over the whole valid ranges, with small counts (fast spawning).

    ``human.sf_b`` stays >= 0.01: below that overlapping social-force humans overflow (see
    test_social_force_with_a_small_b_and_overlapping_humans_stays_finite).
    """
    n_robots = draw(st.integers(1, 4))
    n_humans = draw(st.integers(0, 8))
    scenario = "multi_robot" if n_humans == 0 and draw(st.booleans()) else "circle_crossing"
    robot_area = draw(_real(0.0, 50.0, False, True))
    limit = 2.0 * math.sqrt(2.0) * robot_area * 0.95
    human = {
        "policy": draw(st.sampled_from(FUZZED_POLICIES)),
        "radius": draw(_real(0.0, 2.0, False, True)),
        "v_pref": draw(_real(0.0, 10.0, False, True)),
        "randomize_attributes": draw(st.booleans()),
        "radius_range": tuple(sorted(draw(st.tuples(_real(1e-3, 2.0, True, True), _real(1e-3, 2.0, True, True))))),
        "v_pref_range": tuple(sorted(draw(st.tuples(_real(1e-3, 10.0, True, True), _real(1e-3, 10.0, True, True))))),
        "sensor_range": draw(_real(0.0, 1e3, True, True)),
        "fov_deg": draw(_real(0.0, 360.0, False, True)),
        "limited_fov_deg": draw(_real(0.0, 360.0, False, True)),
        "see_robots": draw(st.booleans()),
        "mix_orca_probability": draw(_real(0.0, 1.0, True, True)),
        "neighbor_dist": draw(_real(0.0, 1e3, True, True)),
        "max_neighbors": draw(st.integers(0, 1000)),
        "time_horizon": draw(_real(0.0, 1e3, False, True)),
        "safety_space": draw(_real(0.0, 5.0, True, True)),
        "sf_a": draw(_real(0.0, 1e3, True, True)),
        "sf_b": draw(_real(0.01, 1e3, True, True)),
        "sf_ki": draw(_real(0.0, 1e3, True, True)),
        "goal_tolerance": draw(st.none() | _real(0.0, 10.0, False, True)),
        "goal_noise": draw(_real(0.0, 10.0, True, True)),
        "time_horizon_obst": draw(_real(0.0, 1e3, False, True)),
        "sf_wall_a": draw(_real(0.0, 1e3, True, True)),
        "sf_wall_b": draw(_real(0.01, 1e3, True, True)),
    }
    return {
        "n_robots": n_robots,
        "n_humans": n_humans,
        "scenario": scenario,
        "mode": draw(st.sampled_from(MODES)),
        "time_step": draw(_real(0.0, 10.0, False, True)),
        "max_steps": draw(st.integers(1, 10**9)),
        "max_observed": draw(st.integers(0, 30)),
        "n_predictions": draw(st.integers(0, 100)),
        "circle_radius": draw(_real(0.0, 1e3, False, True)),
        "spawn_noise": draw(_real(0.0, 1e2, True, True)),
        "spawn_margin": draw(_real(0.0, 2.0, True, True)),
        "robot_area": robot_area,
        "robot_min_travel": draw(_real(0.0, min(1e3, limit), True, True)),
        "finished_robot_motion": draw(st.sampled_from(FINISHED_ROBOT_MOTIONS)),
        "robot": {
            "radius": draw(_real(0.0, 2.0, False, True)),
            "v_pref": draw(_real(0.0, 10.0, False, True)),
            "fov_deg": draw(_real(0.0, 360.0, False, True)),
            "sensor_range": draw(_real(0.0, 1e3, True, True)),
            "kinematics": draw(st.sampled_from(KINEMATICS)),
            "max_rotation": draw(_real(0.0, math.pi, False, True)),
        },
        "human": human,
        "reward": {
            "collision_penalty": draw(_real(-1e4, 0.0, True, True)),
            "potential_factor": draw(_real(0.0, 1e4, True, True)),
            "discomfort_dist": draw(_real(0.0, 10.0, True, True)),
            "discomfort_factor": draw(_real(0.0, 1e4, True, True)),
            "prediction_penalty": draw(st.booleans()),
            "goal_reward": draw(_real(-1e4, 1e4, True, True)),
        },
    }


def assert_observation_ok(obs: dict[str, np.ndarray], space) -> None:
    """Finite, inside the space, and with consistent masks (padding rows/columns all zero)."""
    for key, value in obs.items():
        assert value.dtype == np.float32, key
        assert np.all(np.isfinite(value)), key
    assert space.contains(obs)
    mask = obs["node_mask"]
    assert set(np.unique(mask).tolist()) <= {0.0, 1.0}
    assert mask[0] == 1.0
    empty = mask == 0.0
    assert not obs["nodes"][empty].any()
    assert not obs["visibility"][empty].any() and not obs["visibility"][:, empty].any()
    np.testing.assert_array_equal(np.diag(obs["visibility"]), mask)
    # filled slots are contiguous: self, then the nearest
    n_filled = int(mask.sum())
    assert mask[:n_filled].all()


def assert_step_ok(env: MultiCrowdNavEnv, result) -> None:
    observations, rewards, terminations, truncations, infos = result
    space = env.observation_space(env.possible_agents[0])
    for obs in observations.values():
        assert_observation_ok(obs, space)
    assert set(rewards) == set(terminations) == set(truncations) == set(infos)
    assert all(math.isfinite(r) for r in rewards.values()), rewards
    for info in infos.values():
        for key, value in info.items():
            if isinstance(value, float):
                assert math.isfinite(value), (key, value)
        if "terminal_observation" in info:
            assert_observation_ok(info["terminal_observation"], space)
    w = env.world
    assert np.isfinite(w.position).all() and np.isfinite(w.velocity).all() and np.isfinite(w.heading).all()


def assert_still_steps_ok(env: MultiCrowdNavEnv, steps: int = 3) -> None:
    """Up to ``steps`` steps with the robots standing still (fewer if the episode ends), each :func:`assert_step_ok`."""
    for _ in range(steps):
        if not env.agents:
            break
        assert_step_ok(env, env.step({a: np.zeros(2) for a in env.agents}))



@FUZZ_ENV
@given(overrides=valid_env_overrides(), seed=st.integers(0, 2**31 - 1), action_seed=st.integers(0, 1000))
def test_valid_configs_build_reset_and_step_with_finite_outputs(overrides, seed, action_seed) -> None:
    env = MultiCrowdNavEnv(None, **overrides)
    space = env.observation_space(env.possible_agents[0])
    observations, infos = env.reset(seed=seed)
    assert set(observations) == set(env.possible_agents)
    for obs in observations.values():
        assert_observation_ok(obs, space)
    rng = np.random.default_rng(action_seed)
    v = env.config.robot.v_pref
    for _ in range(4):
        if not env.agents:
            env.reset()
        actions = {a: rng.uniform(-2 * v, 2 * v, size=2) for a in env.agents}
        assert_step_ok(env, env.step(actions))


# --------------------------------------------------------------------------------------------- actions
_ACTION_ENV = MultiCrowdNavEnv("R1H0", max_steps=10**9, robot_area=1e3)


@FUZZ
@given(
    vx=st.floats(allow_nan=False, allow_infinity=False),
    vy=st.floats(allow_nan=False, allow_infinity=False),
    v_pref=_real(1e-6, 10.0, True, True),  # subnormal speeds lose the direction to rounding, legitimately
)
def test_every_finite_action_is_clipped_to_v_pref_along_its_direction(vx, vy, v_pref) -> None:
    """Any finite action, however large, moves the robot at v_pref along it (for |action| > ~1e154 the norm once
    overflowed to inf and the robot stopped)."""
    env = _ACTION_ENV
    if not env.agents:
        env.reset(seed=0)
    env.world.v_pref[0] = v_pref  # what the config's robot.v_pref sets at reset
    env.step({"robot_0": np.array([vx, vy])})
    applied = env.world.velocity[0]
    assert np.isfinite(applied).all()
    norm = math.hypot(vx, vy)
    speed = math.hypot(*applied)
    if norm <= v_pref:
        assert applied[0] == pytest.approx(vx, rel=1e-9, abs=1e-300)
        assert applied[1] == pytest.approx(vy, rel=1e-9, abs=1e-300)
    else:
        assert speed == pytest.approx(v_pref, rel=1e-6), (vx, vy, applied)
        # same direction
        scale = max(abs(vx), abs(vy))
        ux, uy = vx / scale, vy / scale
        un = math.hypot(ux, uy)
        assert applied[0] / v_pref == pytest.approx(ux / un, abs=1e-6)
        assert applied[1] / v_pref == pytest.approx(uy / un, abs=1e-6)


@FUZZ
@given(bad=st.sampled_from([NAN, INF, -INF]), which=st.integers(0, 1))
def test_non_finite_actions_are_rejected_with_a_value_error(bad, which) -> None:
    env = MultiCrowdNavEnv("R2H2")
    env.reset(seed=0)
    action = np.zeros(2)
    action[which] = bad
    with pytest.raises(ValueError, match="robot_1"):
        env.step({"robot_0": np.zeros(2), "robot_1": action})


# --------------------------------------------------------------------------------------------- degenerate scenes
def _observe_all(env: MultiCrowdNavEnv) -> tuple[dict[str, np.ndarray], np.ndarray]:
    env.engine.sense()
    return env.engine.observe()


def _split(batch: dict[str, np.ndarray], r: int) -> dict[str, np.ndarray]:
    return {k: v[r] for k, v in batch.items()}


def _assert_batch_ok(env: MultiCrowdNavEnv, batch: dict[str, np.ndarray]) -> None:
    space = env.observation_space(env.possible_agents[0])
    for r in range(env.config.n_robots):
        assert_observation_ok(_split(batch, r), space)


scene_policy = st.sampled_from(FUZZED_POLICIES)
coordinate = st.floats(-20.0, 20.0, allow_nan=False)


@FUZZ_ENV
@given(
    n_robots=st.integers(1, 4), n_humans=st.integers(0, 6), policy=scene_policy,
    n_points=st.integers(1, 3), data=st.data(), mode=st.sampled_from(MODES),
    fov=_real(0.0, 360.0, False, True), max_observed=st.integers(0, 12),
)
def test_coincident_entities(n_robots, n_humans, policy, n_points, data, mode, fov, max_observed) -> None:
    env = MultiCrowdNavEnv(None, n_robots=n_robots, n_humans=n_humans, mode=mode, max_observed=max_observed,
                           scenario="circle_crossing", robot={"fov_deg": fov}, human={"policy": policy})
    env.reset(seed=data.draw(st.integers(0, 10**6), label="seed"))
    w = env.world
    points = data.draw(st.lists(st.tuples(coordinate, coordinate), min_size=n_points, max_size=n_points), label="pts")
    where = data.draw(st.lists(st.integers(0, n_points - 1), min_size=w.n_entities, max_size=w.n_entities))
    w.position[:] = np.array(points)[where]
    moving = data.draw(st.booleans(), label="moving")
    w.prev_position[:] = w.position - (0.1 if moving else 0.0)
    w.velocity[:] = 0.4 if moving else 0.0
    batch, n_unobserved = _observe_all(env)
    _assert_batch_ok(env, batch)
    # every coincident entity within the range is seen (the direction test is skipped at distance 0)
    for j in range(n_robots):
        together = [k for k in range(w.n_entities) if k != j and np.array_equal(w.position[k], w.position[j])]
        assert all(env.visibility[j, k] for k in together)
        assert int(batch["node_mask"][j].sum()) == 1 + min(max_observed, int(env.visibility[j].sum()) - 1)
        assert n_unobserved[j] == max(0, int(env.visibility[j].sum()) - 1 - max_observed)
    assert_still_steps_ok(env)


@FUZZ_ENV
@given(
    r_robot=_real(0.05, 2.0, True, True), r_other=_real(0.05, 2.0, True, True),
    sensor_range=_real(0.0, 50.0, True, True), heading=st.floats(-math.pi, math.pi),
    fov=_real(10.0, 360.0, True, True), offset=st.floats(-0.95, 0.95), other_is_robot=st.booleans(),
    origin=st.tuples(coordinate, coordinate),
)
def test_entity_exactly_at_the_sensor_range(r_robot, r_other, sensor_range, heading, fov, offset, other_is_robot,
                                            origin) -> None:
    """Surface distance == range (up to rounding): seen iff the computed surface distance <= range; a hair
    closer is always seen, a hair farther never; the observation is valid either way."""
    env_id = "R2H0" if other_is_robot else "R1H1"
    env = MultiCrowdNavEnv(env_id, scenario="circle_crossing", robot={"radius": r_robot, "sensor_range": sensor_range,
                                                                      "fov_deg": fov},
                           human={"radius": r_other}, max_observed=3)
    env.reset(seed=0)
    w = env.world
    w.radius[1] = r_other
    angle = heading + offset * math.radians(fov) / 2
    direction = np.array([math.cos(angle), math.sin(angle)])
    w.heading[0] = heading
    w.position[0] = origin

    def place(distance: float) -> tuple[bool, float]:
        w.position[1] = w.position[0] + distance * direction
        w.prev_position[:] = w.position
        batch, _ = _observe_all(env)
        _assert_batch_ok(env, batch)
        delta = w.position[1] - w.position[0]
        surface = math.sqrt(delta[0] ** 2 + delta[1] ** 2) - r_robot - r_other
        seen = bool(env.visibility[0, 1])
        assert bool(batch["node_mask"][0, 1]) == seen
        if seen:
            np.testing.assert_allclose(batch["nodes"][0, 1, 0:2], delta.astype(np.float32), rtol=1e-6, atol=1e-5)
            assert batch["visibility"][0, 0, 1] == 1.0
        else:
            assert not batch["nodes"][0, 1].any()
        return seen, surface

    exact = r_robot + r_other + sensor_range
    seen, surface = place(exact)
    assert abs(surface - sensor_range) <= 1e-9 * max(1.0, exact + float(np.abs(origin).max()))
    assert seen == (surface <= sensor_range)
    tolerance = 1e-7 * max(1.0, exact + float(np.abs(origin).max()))
    assert place(exact - tolerance)[0] is True  # a hair closer
    assert place(exact + tolerance)[0] is False  # a hair farther
    place(exact)
    assert_step_ok(env, env.step({a: np.zeros(2) for a in env.agents}))


@FUZZ_ENV
@given(
    n_robots=st.integers(1, 4), n_humans=st.integers(0, 6), policy=scene_policy, mode=st.sampled_from(MODES),
    data=st.data(), at_goal=st.booleans(), motion=st.sampled_from(FINISHED_ROBOT_MOTIONS),
)
def test_zero_velocities(n_robots, n_humans, policy, mode, data, at_goal, motion) -> None:
    env = MultiCrowdNavEnv(None, n_robots=n_robots, n_humans=n_humans, mode=mode, scenario="circle_crossing",
                           human={"policy": policy}, finished_robot_motion=motion)
    env.reset(seed=data.draw(st.integers(0, 10**6), label="seed"))
    w = env.world
    w.velocity[:] = 0.0
    w.prev_position[:] = w.position
    w.heading[:] = data.draw(st.lists(st.floats(-math.pi, math.pi), min_size=w.n_entities, max_size=w.n_entities))
    if at_goal:  # zero distance to the goal too: no direction anywhere
        w.goal[:] = w.position
    batch, _ = _observe_all(env)
    _assert_batch_ok(env, batch)
    assert not batch["ego"][:, 2:4].any()
    K = env.config.n_predictions
    for r in range(n_robots):
        filled = batch["node_mask"][r] == 1.0
        nodes = batch["nodes"][r][filled]
        for m in range(1, K + 1):  # zero velocity: every prediction is the current position
            np.testing.assert_array_equal(nodes[:, 2 * m: 2 * m + 2], nodes[:, 0:2])
    assert_still_steps_ok(env)


@FUZZ_ENV
@given(
    n_robots=st.integers(1, 4), n_humans=st.integers(0, 8), fov=_real(10.0, 300.0, True, True),
    heading=st.floats(-math.pi, math.pi), data=st.data(), policy=scene_policy,
)
def test_every_entity_outside_the_field_of_view(n_robots, n_humans, fov, heading, data, policy) -> None:
    assume(n_robots + n_humans > 1)
    n_others = n_robots + n_humans - 1
    dists = data.draw(st.lists(st.floats(1e-3, 30.0), min_size=n_others, max_size=n_others))
    env = MultiCrowdNavEnv(None, n_robots=n_robots, n_humans=n_humans, scenario="circle_crossing",
                           robot={"fov_deg": fov, "sensor_range": 100.0}, human={"policy": policy})
    env.reset(seed=0)
    w = env.world
    w.position[0] = 0.0
    w.heading[0] = heading
    half = math.radians(fov) / 2
    # outside the FoV: at least 1 degree beyond its edge, on either side, up to straight behind
    beyond = data.draw(st.lists(st.floats(math.radians(1.0), math.pi - half), min_size=n_others, max_size=n_others))
    sides = data.draw(st.lists(st.sampled_from([-1.0, 1.0]), min_size=n_others, max_size=n_others))
    for k in range(1, w.n_entities):
        angle = heading + sides[k - 1] * (half + beyond[k - 1])
        w.position[k] = dists[k - 1] * np.array([math.cos(angle), math.sin(angle)])
    w.prev_position[:] = w.position
    batch, n_unobserved = _observe_all(env)
    _assert_batch_ok(env, batch)
    obs = _split(batch, 0)
    expected_mask = np.zeros(env.config.n_nodes, dtype=np.float32)
    expected_mask[0] = 1.0
    np.testing.assert_array_equal(obs["node_mask"], expected_mask)
    assert n_unobserved[0] == 0
    assert not obs["nodes"][1:].any()
    assert obs["visibility"].sum() == 1.0 and obs["visibility"][0, 0] == 1.0
    for _ in range(2):
        if not env.agents:
            break
        assert_step_ok(env, env.step({a: np.zeros(2) for a in env.agents}))


@pytest.mark.parametrize("sf_b", [1e-3, 1e-4, 1e-6])
@pytest.mark.parametrize("policy", ["sf", "orca+sf"])
def test_social_force_with_a_small_b_and_overlapping_humans_stays_finite(sf_b, policy) -> None:
    """Overlapping humans are pushed apart at v_pref for a valid small ``human.sf_b``. ``A exp((r_i + r_j - d) / B)``
    once overflowed there: the velocity became NaN/inf (B = 1e-4) or, when only ``vx**2 + vy**2`` overflowed, the
    speed clipping turned the strongest repulsion into a standstill (B = 1e-3)."""
    env = MultiCrowdNavEnv("R1H2", human={"policy": policy, "sf_b": sf_b, "mix_orca_probability": 0.0})
    env.reset(seed=0)
    w = env.world
    w.position[1:] = [[0.0, 3.0], [0.1, 3.0]]  # 0.5 m overlap
    w.prev_position[:] = w.position
    w.velocity[:] = 0.0
    env.engine.sense()
    result = env.step({"robot_0": np.zeros(2)})
    assert_step_ok(env, result)
    human_speed = np.hypot(*w.velocity[1:].T)
    np.testing.assert_allclose(human_speed, env.config.human.v_pref, rtol=1e-6)
    assert w.velocity[1, 0] < 0.0 < w.velocity[2, 0]  # pushed apart
