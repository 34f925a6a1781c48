"""A short soak (benchmarks/soak.py): random valid configurations, random/extreme/adversarial actions."""

from __future__ import annotations

import gc
import importlib.util
import sys
import weakref
from pathlib import Path

import numpy as np
import pytest

from multicrowdnav import MultiCrowdNavEnv

SOAK_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "soak.py"


def _load_soak():
    name = "multicrowdnav_soak_benchmark"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, SOAK_PATH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses resolve annotations through sys.modules
    spec.loader.exec_module(module)
    return module


soak_module = _load_soak()


@pytest.mark.slow
def test_short_soak_has_no_failures() -> None:
    result = soak_module.soak(steps=5000, seed=123, max_config_steps=250)
    assert result.failures == 0, result.summary()
    assert result.steps >= 5000
    assert result.configs >= 15
    assert result.episodes >= result.configs
    # every kind of action and both modes were exercised
    assert all(n > 0 for n in result.action_kind_steps.values()), result.action_kind_steps
    assert all(n > 0 for n in result.mode_steps.values()), result.mode_steps
    assert result.orca_steps > 0
    assert np.isfinite(result.orca_worst_overlap) and result.orca_worst_overlap >= 0.0
    assert result.rss_end_mb > 0 and result.rss_start_mb > 0
    assert result.envs_alive_after_release == 0  # every env is freed once dropped
    assert "failures:" in result.summary()


@pytest.mark.slow
def test_soak_over_walls_obstacles_and_scene_distributions_has_no_failures() -> None:
    result = soak_module.soak(steps=3000, seed=11, max_config_steps=150, walled_share=1.0)
    assert result.failures == 0, result.summary()
    assert result.distributions > 0 and result.configs > result.distributions
    walled = {"corridor", "doorway", "intersection", "square_crossing", "random_obstacles"}
    assert walled <= {name for name, n in result.scenario_steps.items() if n > 0}, result.scenario_steps
    assert result.envs_alive_after_release == 0
    assert "steps by scenario" in result.summary()


def test_walled_draws_build_and_reset() -> None:
    """Every draw of the walled soak is a valid config whose scenes fit their robots and humans."""
    from multicrowdnav import make_config

    rng = np.random.default_rng(1)
    kinds = set()
    for _ in range(60):
        overrides = soak_module.draw_walled_overrides(rng)
        env = MultiCrowdNavEnv(make_config(None, **overrides))
        env.reset(seed=int(rng.integers(2**31)))
        kinds.add("distribution" if env.scene_config.scenes is not None else env.config.scenario)
    assert {"distribution", "corridor", "doorway", "random_obstacles"} <= kinds, kinds


def test_soak_draws_are_valid_and_cover_the_ranges() -> None:
    rng = np.random.default_rng(0)
    draws = [soak_module.draw_overrides(rng) for _ in range(400)]
    from multicrowdnav import HUMAN_POLICIES, make_config

    configs = [make_config(None, **d) for d in draws]  # every draw is valid
    # every human policy but JuPedSim's (an external simulator, tested on its own)
    assert {c.human.policy for c in configs} == set(soak_module.SOAKED_POLICIES) == set(HUMAN_POLICIES) - {"jupedsim"}
    assert {c.mode for c in configs} == {"episode", "respawn"}
    assert min(c.n_robots for c in configs) == 1 and max(c.n_robots for c in configs) == 30
    assert min(c.n_humans for c in configs) == 0 and max(c.n_humans for c in configs) == 100
    fovs = [c.robot.fov_deg for c in configs]
    assert min(fovs) >= 90.0 and max(fovs) == 360.0 and min(fovs) == 90.0
    assert any(c.human.randomize_attributes for c in configs) and any(c.human.see_robots for c in configs)


def test_soak_checks_catch_bad_observations_and_infos() -> None:
    """The checks of the soak are not vacuous: NaN, out-of-space values and dirty padding are reported."""
    env = MultiCrowdNavEnv("R2H3", max_observed=6, robot={"sensor_range": 0.0})
    space = env.observation_space("robot_0")
    obs, _ = env.reset(seed=0)
    check = soak_module.check_observations
    assert check(obs, space, env.possible_agents) is None
    bad = {a: {k: v.copy() for k, v in o.items()} for a, o in obs.items()}
    bad["robot_1"]["ego"][3] = np.nan
    assert "not finite" in check(bad, space)
    bad = {a: {k: v.copy() for k, v in o.items()} for a, o in obs.items()}
    bad["robot_0"]["nodes"][-1, 0] = 1.0  # a padding row that is not zero
    assert "padding" in check(bad, space)
    bad = {a: {k: v.copy() for k, v in o.items()} for a, o in obs.items()}
    bad["robot_0"]["node_mask"][0] = 2.0
    assert check(bad, space) is not None
    bad = {a: {k: v.astype(np.float64) for k, v in o.items()} for a, o in obs.items()}
    assert "dtype" in check(bad, space)
    assert "expected" in check(obs, space, ["robot_0"])
    infos = {"robot_0": {"path_length": float("inf"), "status": "active"}}
    assert "path_length" in soak_module.check_infos(infos)
    nested = {"robot_0": {"x": {"y": [1.0, np.array([0.0, np.nan])]}}}
    assert "x.y[1]" in soak_module.check_infos(nested)
    assert soak_module.check_finite({"a": [1, 2.0, None, "s", True]}, "ok") is None


def test_human_overlap_measures_the_deepest_pair() -> None:
    env = MultiCrowdNavEnv("R1H3")
    env.reset(seed=0)
    w = env.world
    w.position[1:] = [[0.0, 0.0], [0.5, 0.0], [5.0, 0.0]]
    w.radius[1:] = 0.3
    assert soak_module.human_overlap(w) == pytest.approx(0.1)
    w.position[2] = [0.7, 0.0]
    assert soak_module.human_overlap(w) == 0.0


def test_envs_are_released_once_dropped() -> None:
    """Regression: ``observation_space``/``action_space`` were ``functools.lru_cache``'d methods, a cache on
    the class holding ``self``: every env whose spaces were asked for stayed alive for the life of the process
    (a 1M-step soak grew RSS by 139 MB, ~28 kB per configuration, all 4,976 envs still alive)."""
    env = MultiCrowdNavEnv("R2H4")
    env.reset(seed=0)
    env.observation_space("robot_0")
    env.action_space("robot_1")
    ref = weakref.ref(env)
    del env
    gc.collect()
    assert ref() is None, "the env is still referenced after it was dropped"


@pytest.mark.slow
def test_soak_is_reproducible_from_its_seed() -> None:
    first = soak_module.soak(steps=800, seed=5, max_config_steps=80)
    second = soak_module.soak(steps=800, seed=5, max_config_steps=80)
    for key in ("steps", "agent_steps", "configs", "episodes", "collisions", "goals", "orca_worst_overlap",
                "action_kind_steps", "mode_steps", "policy_steps", "failures"):
        assert getattr(first, key) == getattr(second, key), key
