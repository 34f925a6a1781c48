"""Observation layout: ego vector, node slots (self first, then nearest first), labels, masks, padding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium import spaces

from multicrowdnav import MultiCrowdNavEnv
from multicrowdnav.observation import EGO_SIZE, node_feature_size


def _rollout(env: MultiCrowdNavEnv, steps: int, seed: int = 0):
    """Yield the observations of a rollout with random actions (reset included)."""
    observations, infos = env.reset(seed=seed)
    yield observations, infos
    rng = np.random.default_rng(seed + 100)
    for _ in range(steps):
        if not env.agents:
            return
        observations, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        yield observations, infos


def _seen_by_brute_force(env: MultiCrowdNavEnv, j: int) -> list[int]:
    """Entities robot j sees, recomputed from the world state and the robot config (not env.visibility)."""
    w = env.world
    cfg = env.config.robot
    out = []
    for k in range(w.n_entities):
        if k == j:
            continue
        d = w.position[k] - w.position[j]
        dist = float(np.hypot(*d))
        if dist - w.radius[j] - w.radius[k] > cfg.sensor_range:
            continue
        if cfg.fov_deg < 360.0 and dist > 0.0:
            ang = math.atan2(d[1], d[0]) - w.heading[j]
            ang = (ang + math.pi) % (2 * math.pi) - math.pi
            if abs(ang) > math.radians(cfg.fov_deg) / 2 + 1e-9:
                continue
        out.append(k)
    return out


def _slot_entities(env: MultiCrowdNavEnv, j: int, obs: dict) -> list[int]:
    """Entity of each filled slot, identified by its relative position (and label)."""
    w = env.world
    rel = w.position - w.position[j]
    K = env.config.n_predictions
    out = []
    for s in range(int(obs["node_mask"].sum())):
        d = np.abs(rel - obs["nodes"][s, 0:2]).max(axis=1)
        candidates = np.flatnonzero(d < 1e-4)
        label_robot = obs["nodes"][s, 2 * K + 2] == 1.0
        candidates = [c for c in candidates if w.is_robot[c] == label_robot]
        assert len(candidates) == 1, f"slot {s} matches entities {candidates}"
        out.append(int(candidates[0]))
    return out


# ---------------------------------------------------------------------- layout
def test_layout_self_first_then_nearest_with_one_hot_labels_and_zero_padding():
    env = MultiCrowdNavEnv("R2H5", robot={"sensor_range": 100.0})
    K = env.config.n_predictions
    F = node_feature_size(K)
    N = env.config.n_nodes
    assert F == 2 * (K + 1) + 2
    for observations, _ in _rollout(env, 15):
        for name, obs in observations.items():
            j = env.possible_agents.index(name)
            w = env.world
            nodes, mask = obs["nodes"], obs["node_mask"]
            assert nodes.shape == (N, F) and mask.shape == (N,)
            n_filled = 1 + min(w.n_entities - 1, env.config.max_observed)
            np.testing.assert_array_equal(mask, [1.0] * n_filled + [0.0] * (N - n_filled))
            # slot 0: the robot itself at relative position 0, robot label
            np.testing.assert_array_equal(nodes[0, 0:2], [0.0, 0.0])
            np.testing.assert_array_equal(nodes[0, -2:], [1.0, 0.0])
            # labels one-hot, matching the entity kinds
            labels = nodes[:n_filled, -2:]
            assert set(np.unique(labels).tolist()) <= {0.0, 1.0}
            np.testing.assert_array_equal(labels.sum(axis=1), 1.0)
            entities = _slot_entities(env, j, obs)
            assert entities[0] == j
            assert sorted(entities[1:]) == sorted(set(range(w.n_entities)) - {j})
            for s, e in enumerate(entities):
                expected = [1.0, 0.0] if w.is_robot[e] else [0.0, 1.0]
                np.testing.assert_array_equal(labels[s], expected)
            # others nearest centre first
            dist = np.hypot(nodes[1:n_filled, 0], nodes[1:n_filled, 1])
            assert np.all(np.diff(dist) >= -1e-5)
            # padding is zero everywhere
            assert not nodes[n_filled:].any()
            assert not obs["visibility"][n_filled:].any()
            assert not obs["visibility"][:, n_filled:].any()
            np.testing.assert_array_equal(np.diag(obs["visibility"]), mask)


def test_ego_vector_layout():
    env = MultiCrowdNavEnv("R3H4")
    for observations, _ in _rollout(env, 8, seed=3):
        w = env.world
        for name, obs in observations.items():
            j = env.possible_agents.index(name)
            ego = obs["ego"]
            assert ego.shape == (EGO_SIZE,)
            np.testing.assert_allclose(ego[0:2], w.position[j], atol=1e-5)
            np.testing.assert_allclose(ego[2:4], w.velocity[j], atol=1e-6)
            np.testing.assert_allclose(ego[4:6], w.goal[j] - w.position[j], atol=1e-5)
            assert -math.pi - 1e-6 <= ego[6] <= math.pi + 1e-6
            assert ego[6] == pytest.approx(w.heading[j], abs=1e-6)
            assert ego[7] == pytest.approx(env.config.robot.radius)
            assert ego[8] == pytest.approx(env.config.robot.v_pref)


def test_spaces_do_not_depend_on_robot_and_human_counts():
    small = MultiCrowdNavEnv("R1H5")
    large = MultiCrowdNavEnv("R10H50")
    assert small.observation_space("robot_0") == large.observation_space("robot_9")
    assert small.action_space("robot_0") == large.action_space("robot_9")
    obs_small, _ = small.reset(seed=0)
    obs_large, _ = large.reset(seed=0)
    space = small.observation_space("robot_0")
    for obs in [*obs_small.values(), *obs_large.values()]:
        assert {k: v.shape for k, v in obs.items()} == {k: s.shape for k, s in space.spaces.items()}
        assert space.contains(obs)
    assert len(obs_large) == 10


# ---------------------------------------------------------------------- slots overflow
def test_n_unobserved_counts_the_seen_entities_that_do_not_fit_and_keeps_the_nearest():
    env = MultiCrowdNavEnv("R1H20", max_observed=3, robot={"sensor_range": 100.0})
    for observations, infos in _rollout(env, 10, seed=4):
        obs = observations["robot_0"]
        assert infos["robot_0"]["n_unobserved"] == 17
        np.testing.assert_array_equal(obs["node_mask"], [1, 1, 1, 1])
        w = env.world
        all_dist = np.sort(np.hypot(*(w.position[1:] - w.position[0]).T))
        kept = np.hypot(obs["nodes"][1:, 0], obs["nodes"][1:, 1])
        np.testing.assert_allclose(kept, all_dist[:3], atol=1e-4)


def test_n_unobserved_only_counts_seen_entities():
    env = MultiCrowdNavEnv("R2H20", max_observed=3, robot={"sensor_range": 2.0})
    for observations, infos in _rollout(env, 20, seed=8):
        for name in observations:
            j = env.possible_agents.index(name)
            n_seen = len(_seen_by_brute_force(env, j))
            assert infos[name]["n_unobserved"] == max(0, n_seen - 3)
            assert observations[name]["node_mask"].sum() == 1 + min(3, n_seen)


def test_n_unobserved_is_zero_when_everything_fits():
    env = MultiCrowdNavEnv("R2H5", robot={"sensor_range": 100.0})
    _, infos = env.reset(seed=0)
    assert all(info["n_unobserved"] == 0 for info in infos.values())


# ---------------------------------------------------------------------- limited FoV
def test_unseen_entities_never_appear_in_slots():
    env = MultiCrowdNavEnv("R3H20", robot={"fov_deg": 60.0})
    n_seen_total = 0
    n_unseen_total = 0
    for observations, _ in _rollout(env, 30, seed=6):
        for name, obs in observations.items():
            j = env.possible_agents.index(name)
            seen = set(_seen_by_brute_force(env, j))
            entities = _slot_entities(env, j, obs)
            assert entities[0] == j
            assert set(entities[1:]) == seen
            # every node in a slot lies within +-30 deg of the heading
            heading = obs["ego"][6]
            for s in range(1, len(entities)):
                rel = obs["nodes"][s, 0:2]
                ang = math.atan2(rel[1], rel[0]) - heading
                ang = (ang + math.pi) % (2 * math.pi) - math.pi
                assert abs(ang) <= math.radians(30.0) + 1e-4
            n_seen_total += len(seen)
            n_unseen_total += env.world.n_entities - 1 - len(seen)
    assert n_seen_total > 0 and n_unseen_total > 0


# ---------------------------------------------------------------------- dtype / space
@pytest.mark.parametrize("mode", ["episode", "respawn"])
def test_observations_are_finite_float32_and_inside_the_space(mode):
    env = MultiCrowdNavEnv("R3H10", mode=mode, max_observed=6)
    space = env.observation_space("robot_0")
    for observations, infos in _rollout(env, 60, seed=9):
        for name, obs in observations.items():
            for key, value in obs.items():
                assert value.dtype == np.float32, key
                assert np.all(np.isfinite(value)), key
            assert space.contains(obs)
            terminal = infos[name].get("terminal_observation")
            if terminal is not None:
                assert space.contains(terminal)


def test_zero_slots_and_zero_predictions():
    env = MultiCrowdNavEnv("R2H6", max_observed=0, n_predictions=0, robot={"sensor_range": 100.0})
    observations, infos = env.reset(seed=1)
    space = env.observation_space("robot_0")
    for name, obs in observations.items():
        assert obs["nodes"].shape == (1, 4)
        np.testing.assert_array_equal(obs["nodes"][0], [0.0, 0.0, 1.0, 0.0])
        np.testing.assert_array_equal(obs["visibility"], [[1.0]])
        assert infos[name]["n_unobserved"] == 7
        assert space.contains(obs)


def test_observation_layout_names_what_the_engine_writes() -> None:
    from multicrowdnav import ObservationLayout

    env = MultiCrowdNavEnv("R2H3", n_predictions=3, max_observed=6)
    obs, _ = env.reset(seed=4)
    layout = ObservationLayout.from_space(env.observation_space("robot_0"))
    assert layout == ObservationLayout(n_nodes=7, n_predictions=3)
    assert layout.space() == env.observation_space("robot_0")
    w = env.world
    ego = obs["robot_1"]["ego"]
    assert len(layout.EGO_FIELDS) == layout.EGO_SIZE == ego.shape[0]
    np.testing.assert_array_equal(ego[layout.EGO_POSITION], w.position[1].astype(np.float32))
    np.testing.assert_array_equal(ego[layout.EGO_GOAL], (w.goal[1] - w.position[1]).astype(np.float32))
    assert ego[layout.EGO_V_PREF] == np.float32(w.v_pref[1]) and ego[layout.EGO_RADIUS] == np.float32(w.radius[1])
    nodes, filled = obs["robot_1"]["nodes"], obs["robot_1"]["node_mask"] > 0
    # slot 0 is the robot itself, at the origin, labelled a robot; every filled slot has exactly one label
    np.testing.assert_array_equal(nodes[0, layout.node_position(0)], [0.0, 0.0])
    assert nodes[0, layout.label_robot] == 1.0 and nodes[0, layout.label_human] == 0.0
    np.testing.assert_array_equal(nodes[filled, layout.label_robot] + nodes[filled, layout.label_human], 1.0)
    assert layout.trajectory == slice(0, 8) and layout.node_position(3) == slice(6, 8)
    with pytest.raises(ValueError, match="step=4 is out of range"):
        layout.node_position(4)
    with pytest.raises(ValueError, match="is not a MultiCrowdNav observation: it needs a Dict with keys"):
        ObservationLayout.from_space(spaces.Box(0.0, 1.0, shape=(3,)))
