"""Sensing: field of view, surface-to-surface range, the per-robot visibility matrix and predictions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from multicrowdnav import MultiCrowdNavEnv, World
from multicrowdnav.sensing import surface_distances, visibility_matrix


def _vis(position, heading=None, radius=None, sensor_range=5.0, fov_deg=360.0):
    position = np.asarray(position, dtype=np.float64)
    n = position.shape[0]
    heading = np.zeros(n) if heading is None else np.asarray(heading, dtype=np.float64)
    radius = np.full(n, 0.3) if radius is None else np.asarray(radius, dtype=np.float64)
    sensor_range = np.broadcast_to(np.asarray(sensor_range, dtype=np.float64), (n,)).copy()
    fov = np.broadcast_to(np.radians(np.asarray(fov_deg, dtype=np.float64)), (n,)).copy()
    return visibility_matrix(position, heading, radius, sensor_range, fov)


def _ring(angles, distance=2.0):
    """Observer at the origin followed by one entity per angle at ``distance``."""
    pts = [(0.0, 0.0)] + [(distance * math.cos(a), distance * math.sin(a)) for a in angles]
    return np.array(pts)


# ---------------------------------------------------------------------- field of view
def test_full_fov_sees_every_direction_whatever_the_heading():
    angles = np.linspace(-math.pi, math.pi, 16, endpoint=False)
    for heading in (0.0, 1.3, -2.9):
        sees = _vis(_ring(angles), heading=[heading] + [0.0] * len(angles))
        assert sees[0].all()


@pytest.mark.parametrize("heading", [0.0, 0.7, math.pi / 2, math.pi, -2.5])
@pytest.mark.parametrize("fov_deg", [60.0, 90.0, 180.0, 270.0])
def test_limited_fov_is_an_angle_centred_on_the_heading(heading, fov_deg):
    half = math.radians(fov_deg) / 2
    inside = [0.0, 0.9 * half, -0.9 * half]
    outside = [1.1 * half, -1.1 * half]
    if fov_deg < 360.0 - 1e-9:
        outside.append(math.pi)  # straight behind
    offsets = inside + outside
    angles = [heading + o for o in offsets]
    n = 1 + len(angles)
    h = np.zeros(n)
    h[0] = heading
    sees = _vis(_ring(angles), heading=h, fov_deg=[fov_deg] + [360.0] * (n - 1))
    expected = [True] * len(inside) + [False] * len(outside)
    assert sees[0, 1:].tolist() == expected
    # the observed entities (360 deg FoV) all see the observer
    assert sees[1:, 0].all()


def test_fov_makes_visibility_asymmetric():
    # both face +x; 0 sees 1 ahead of it, 1 does not see 0 behind it
    sees = _vis([[0.0, 0.0], [2.0, 0.0]], heading=[0.0, 0.0], fov_deg=90.0)
    assert sees[0, 1] and not sees[1, 0]


def test_fov_uses_the_observers_own_angle():
    # 0 has a narrow FoV, 1 a full one; the entity 2 is at 90 deg from both headings
    pos = [[0.0, 0.0], [4.0, 0.0], [0.0, 2.0]]
    sees = _vis(pos, heading=[0.0, 0.0, 0.0], fov_deg=[60.0, 360.0, 360.0])
    assert not sees[0, 2]
    assert sees[1, 2]


# ---------------------------------------------------------------------- range
def test_range_is_surface_to_surface_and_inclusive():
    # radii 0.25 and 0.5 and centres 5.75 apart: surface distance exactly 5.0 == range -> seen
    radius = [0.25, 0.5]
    assert _vis([[0.0, 0.0], [5.75, 0.0]], radius=radius, sensor_range=5.0)[0, 1]
    assert not _vis([[0.0, 0.0], [5.76, 0.0]], radius=radius, sensor_range=5.0)[0, 1]


def test_large_entity_is_seen_by_its_surface():
    # centre at 7 m is beyond a 5 m range, but the surface (radius 2.5) is 4.2 m away
    sees = _vis([[0.0, 0.0], [7.0, 0.0]], radius=[0.3, 2.5], sensor_range=5.0)
    assert sees[0, 1]
    sees = _vis([[0.0, 0.0], [7.0, 0.0]], radius=[0.3, 0.3], sensor_range=5.0)
    assert not sees[0, 1]


def test_range_is_per_observer():
    sees = _vis([[0.0, 0.0], [4.0, 0.0]], sensor_range=[5.0, 1.0])
    assert sees[0, 1] and not sees[1, 0]


def test_range_check_applies_with_limited_fov_too():
    # straight ahead but out of range
    sees = _vis([[0.0, 0.0], [10.0, 0.0]], fov_deg=90.0, sensor_range=5.0)
    assert not sees[0, 1]


# ---------------------------------------------------------------------- degenerate cases
def test_coincident_entities_see_each_other_even_with_narrow_fov():
    sees = _vis([[1.0, 1.0], [1.0, 1.0]], heading=[0.0, 2.0], fov_deg=10.0)
    assert sees.all()


def test_diagonal_is_always_true():
    rng = np.random.default_rng(3)
    n = 12
    pos = rng.uniform(-5, 5, size=(n, 2))
    sees = _vis(pos, heading=rng.uniform(-math.pi, math.pi, n), sensor_range=0.0, fov_deg=1.0)
    assert np.all(np.diag(sees))


def test_random_scenes_match_a_brute_force_definition():
    rng = np.random.default_rng(0)
    for _ in range(20):
        n = 15
        pos = rng.uniform(-6, 6, size=(n, 2))
        heading = rng.uniform(-math.pi, math.pi, n)
        radius = rng.uniform(0.2, 0.5, n)
        rng_ = rng.uniform(1.0, 6.0, n)
        fov_deg = rng.choice([45.0, 120.0, 200.0, 360.0], n)
        sees = _vis(pos, heading, radius, rng_, fov_deg)
        for i in range(n):
            for k in range(n):
                if i == k:
                    assert sees[i, k]
                    continue
                d = pos[k] - pos[i]
                dist = np.hypot(*d)
                in_range = dist - radius[i] - radius[k] <= rng_[i]
                ang = math.atan2(d[1], d[0]) - heading[i]
                ang = (ang + math.pi) % (2 * math.pi) - math.pi
                in_fov = fov_deg[i] >= 360.0 or abs(ang) <= math.radians(fov_deg[i]) / 2
                if abs(abs(ang) - math.radians(fov_deg[i]) / 2) < 1e-9:
                    continue  # on the boundary: either answer is acceptable
                assert sees[i, k] == (in_range and in_fov), (i, k)


def test_surface_distances():
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0]])
    radius = np.array([0.25, 0.5, 0.25])
    d = surface_distances(pos, radius, slice(0, 2))
    assert d.shape == (2, 3)
    assert d[0, 0] == np.inf and d[1, 1] == np.inf
    assert d[0, 1] == pytest.approx(0.25)
    assert d[0, 2] == pytest.approx(2.5)
    assert d[1, 0] == pytest.approx(0.25)


# ---------------------------------------------------------------------- env: M^j on the slots
def _expected_slots(env: MultiCrowdNavEnv, j: int) -> list[int]:
    """Slot order by brute force: robot j, then the entities it sees, nearest centre first."""
    w = env.world
    sees = env.visibility
    seen = [k for k in range(w.n_entities) if k != j and sees[j, k]]
    d2 = [float(np.sum((w.position[k] - w.position[j]) ** 2)) for k in seen]
    order = [seen[i] for i in np.argsort(d2, kind="stable")]
    return [j] + order[: env.config.max_observed]


def _check_visibility_obs(env: MultiCrowdNavEnv, observations: dict) -> int:
    w = env.world
    sees = env.visibility
    n_slots = env.config.n_nodes
    checked = 0
    for name, obs in observations.items():
        j = env.possible_agents.index(name)
        slots = _expected_slots(env, j)
        # the slots hold those entities (identified by their relative position)
        rel = w.position[slots] - w.position[j]
        np.testing.assert_allclose(obs["nodes"][: len(slots), 0:2], rel, atol=1e-4)
        expected = np.zeros((n_slots, n_slots), dtype=np.float32)
        for a, ea in enumerate(slots):
            for b, eb in enumerate(slots):
                expected[a, b] = float(sees[ea, eb] and sees[j, ea])
        np.testing.assert_array_equal(obs["visibility"], expected)
        checked += int(np.sum(expected)) - len(slots)
    return checked


def test_observation_visibility_is_the_papers_M_restricted_to_the_slots():
    env = MultiCrowdNavEnv(
        "R3H15",
        max_observed=8,
        robot={"fov_deg": 140.0, "sensor_range": 6.0},
        human={"policy": "orca+fov", "sensor_range": 3.0},
    )
    observations, _ = env.reset(seed=11)
    rng = np.random.default_rng(0)
    off_diagonal = _check_visibility_obs(env, observations)
    asymmetric = 0
    for _ in range(40):
        if not env.agents:
            break
        actions = {a: rng.uniform(-1, 1, 2) for a in env.agents}
        observations, *_ = env.step(actions)
        off_diagonal += _check_visibility_obs(env, observations)
        for obs in observations.values():
            v = obs["visibility"]
            asymmetric += int(np.sum(v != v.T))
    # the scenes were not trivial: some edges between observed nodes, some one-way ones
    assert off_diagonal > 0
    assert asymmetric > 0


# ---------------------------------------------------------------------- prediction
def test_world_predict_is_constant_velocity_from_positions():
    w = World(n_robots=1, n_humans=3, time_step=0.25)
    rng = np.random.default_rng(1)
    w.position[:] = rng.uniform(-5, 5, size=(4, 2))
    w.prev_position[:] = w.position + rng.uniform(-0.5, 0.5, size=(4, 2))
    w.velocity[:] = 123.0  # the applied velocity is not what robots can measure; it must not be used
    v_est = (w.position - w.prev_position) / w.time_step
    np.testing.assert_allclose(w.estimated_velocity, v_est)
    pred = w.predict(5)
    assert pred.shape == (4, 5, 2)
    for k in range(1, 6):
        np.testing.assert_allclose(pred[:, k - 1], w.position + k * w.time_step * v_est, atol=1e-12)
    assert w.predict(0).shape == (4, 0, 2)


def test_world_predict_uses_the_time_step():
    w = World(n_robots=1, n_humans=0, time_step=0.1)
    w.position[0] = [1.0, 0.0]
    w.prev_position[0] = [0.9, 0.0]  # v_est = 1 m/s
    np.testing.assert_allclose(w.predict(3)[0, :, 0], [1.1, 1.2, 1.3])


def _check_prediction_columns(env: MultiCrowdNavEnv, observations: dict) -> None:
    w = env.world
    K = env.config.n_predictions
    for name, obs in observations.items():
        j = env.possible_agents.index(name)
        slots = _expected_slots(env, j)
        for s, e in enumerate(slots):
            v_est = (w.position[e] - w.prev_position[e]) / w.time_step
            for m in range(K + 1):
                expected = w.position[e] + m * w.time_step * v_est - w.position[j]
                np.testing.assert_allclose(obs["nodes"][s, 2 * m : 2 * m + 2], expected, atol=1e-4)


def test_observation_node_columns_hold_relative_predictions():
    env = MultiCrowdNavEnv("R3H10", max_observed=12, robot={"sensor_range": 8.0})
    observations, _ = env.reset(seed=5)
    _check_prediction_columns(env, observations)
    rng = np.random.default_rng(2)
    moving = 0
    for _ in range(10):
        if not env.agents:
            break
        observations, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        _check_prediction_columns(env, observations)
        for obs in observations.values():
            filled = obs["node_mask"] > 0
            # the predictions are not the current positions (entities are moving)
            moving += int(np.sum(np.abs(obs["nodes"][filled, 2:4] - obs["nodes"][filled, 0:2]) > 1e-3))
    assert moving > 0
