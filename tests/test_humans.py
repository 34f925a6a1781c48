"""Human motion: social force, ORCA crowds in the env, robot invisibility, FoV-limited ORCA, the mix."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from multicrowdnav import MultiCrowdNavEnv, World
from multicrowdnav.config import CIRCLE_RADIUS, HumanConfig
from multicrowdnav.humans import MixedPolicy, ORCAPolicy, SocialForcePolicy, social_force_velocities

DT = 0.25


def _sf(position, velocity, goal, radius=0.3, v_pref=1.0, candidate=None):
    """Social force step for humans only (all see each other unless ``candidate`` says otherwise)."""
    position = np.asarray(position, dtype=float)
    velocity = np.asarray(velocity, dtype=float)
    goal = np.asarray(goal, dtype=float)
    n = position.shape[0]
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy()
    v_pref = np.broadcast_to(np.asarray(v_pref, dtype=float), (n,)).copy()
    delta = goal - position
    dist = np.hypot(delta[:, 0], delta[:, 1])
    pref = delta * (v_pref / np.maximum(dist, 1.0))[:, None]
    if candidate is None:
        candidate = ~np.eye(n, dtype=bool)
    return social_force_velocities(
        position, velocity, pref, radius, v_pref, candidate, np.ones(n, dtype=bool),
        a=2.0, b=1.0, ki=1.0, time_step=DT,
    )


def _far_robot_env(env_id: str, seed: int = 0, **overrides) -> MultiCrowdNavEnv:
    """Env after reset whose robots stand still far away from the crowd (goals farther away)."""
    env = MultiCrowdNavEnv(env_id, **overrides)
    env.reset(seed=seed)
    w = env.world
    for j in range(w.n_robots):
        w.position[j] = w.prev_position[j] = [1000.0 + 10.0 * j, 1000.0]
        w.goal[j] = [1000.0 + 10.0 * j, 1100.0]
    env.engine.sense()  # refresh sensing after editing the state by hand
    return env


def _zero(env):
    return {a: np.zeros(2) for a in env.agents}


# ---------------------------------------------------------------------- social force (kernel)
def test_lone_sf_human_accelerates_towards_its_goal_and_reaches_it():
    pos = np.array([[0.0, 0.0]])
    vel = np.zeros((1, 2))
    goal = np.array([[6.0, 8.0]])
    direction = goal[0] / 10.0
    speeds = []
    reached = None
    for step in range(100):
        vel = _sf(pos, vel, goal)
        speed = float(np.hypot(*vel[0]))
        if speed > 1e-9:
            # always heading to the goal
            to_goal = (goal[0] - pos[0]) / np.hypot(*(goal[0] - pos[0]))
            assert np.dot(vel[0] / speed, to_goal) > 1.0 - 1e-9
        speeds.append(speed)
        pos = pos + vel * DT
        if np.hypot(*(goal[0] - pos[0])) < 0.3:
            reached = step
            break
    assert speeds[0] == pytest.approx(0.25)  # KI * v_pref * dt from rest
    assert np.all(np.diff(speeds[:8]) > 0.0)  # accelerating
    assert max(speeds) <= 1.0 + 1e-12
    assert reached is not None and reached < 60  # 10 m at <= 1 m/s, slowing within 1 m of the goal
    assert np.dot(pos[0], direction) == pytest.approx(np.hypot(*pos[0]))  # stayed on the straight line


def test_two_sf_humans_facing_each_other_are_pushed_apart():
    pos = np.array([[-0.5, 0.0], [0.5, 0.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    goal = np.array([[10.0, 0.0], [-10.0, 0.0]])
    together = _sf(pos, vel, goal)
    alone = np.vstack([_sf(pos[:1], vel[:1], goal[:1]), _sf(pos[1:], vel[1:], goal[1:])])
    push = together - alone
    assert push[0, 0] < 0.0 and push[1, 0] > 0.0  # away from the neighbour
    np.testing.assert_allclose(push[:, 1], 0.0, atol=1e-12)
    # their approach speed drops
    assert together[0, 0] - together[1, 0] < vel[0, 0] - vel[1, 0]


@settings(max_examples=60, deadline=None, database=None)
@given(
    st.tuples(st.floats(-3, 3), st.floats(-3, 3)),
    st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
)
def test_sf_repulsion_points_away_from_the_neighbour(other, v0, v1):
    pos = np.array([[0.0, 0.0], other])
    d = float(np.hypot(*pos[1]))
    if d < 1e-3:
        return
    # velocities well inside v_pref so that the clip does not hide the repulsion direction
    vel = 0.2 * np.array([v0, v1])
    goal = np.array([[0.0, 0.0], other])  # both at/near their goals: small attraction
    v_pref = 50.0
    together = _sf(pos, vel, goal, v_pref=v_pref)
    alone = _sf(pos[:1], vel[:1], goal[:1], v_pref=v_pref)
    push = together[0] - alone[0]
    away = -pos[1] / d
    magnitude = 2.0 * math.exp((0.6 - d) / 1.0) * DT
    np.testing.assert_allclose(push, magnitude * away, rtol=1e-9, atol=1e-12)


@settings(max_examples=60, deadline=None, database=None)
@given(st.integers(0, 10_000), st.integers(2, 12))
def test_sf_speed_never_exceeds_v_pref(seed, n):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-2, 2, size=(n, 2))
    vel = rng.uniform(-3, 3, size=(n, 2))
    goal = rng.uniform(-10, 10, size=(n, 2))
    v_pref = rng.uniform(0.5, 1.5, n)
    out = _sf(pos, vel, goal, v_pref=v_pref)
    assert np.all(np.hypot(out[:, 0], out[:, 1]) <= v_pref * (1 + 1e-12))


def test_sf_coincident_humans_stay_finite():
    pos = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
    vel = np.array([[0.5, 0.0], [0.0, 0.5], [0.0, 0.0]])
    goal = np.array([[5.0, 1.0], [1.0, 5.0], [-3.0, -3.0]])
    out = _sf(pos, vel, goal)
    assert np.all(np.isfinite(out))
    # the sf human in the env too
    env = _far_robot_env("R1H3", human={"policy": "sf"})
    w = env.world
    w.position[1:] = w.prev_position[1:] = [0.0, 0.0]
    env.engine.sense()
    for _ in range(5):
        env.step(_zero(env))
    assert np.all(np.isfinite(w.position)) and np.all(np.isfinite(w.velocity))


def test_sf_ignores_non_candidates():
    pos = np.array([[0.0, 0.0], [0.5, 0.0]])
    vel = np.zeros((2, 2))
    goal = np.array([[10.0, 0.0], [-10.0, 0.0]])
    cand = np.array([[False, False], [True, False]])
    out = _sf(pos, vel, goal, candidate=cand)
    np.testing.assert_allclose(out[0], _sf(pos[:1], vel[:1], goal[:1])[0])
    assert not np.allclose(out[1], _sf(pos[1:], vel[1:], goal[1:])[0])


# ---------------------------------------------------------------------- ORCA crowd in the env
def _min_human_gap(w: World) -> float:
    p = w.position[w.humans]
    r = w.radius[w.humans]
    d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1]) - r[:, None] - r[None, :]
    np.fill_diagonal(d, np.inf)
    return float(d.min())


@pytest.mark.parametrize("env_id, seed", [("R1H20", 1), ("R1H20", 2), ("R1H50", 1)])
def test_orca_crowd_keeps_humans_apart(env_id, seed):
    # (``orca+fov`` crowds are not reciprocal: a human does not avoid those behind it, so they may touch)
    env = _far_robot_env(env_id, seed=seed)
    w = env.world
    worst = np.inf
    moved = 0.0
    for _ in range(150):
        env.step(_zero(env))
        worst = min(worst, _min_human_gap(w))
        speeds = np.hypot(*w.velocity[w.humans].T)
        assert np.all(speeds <= w.v_pref[w.humans] + 1e-9)
        moved += float(speeds.sum()) * DT
    assert env.agents == []  # ran to the time limit with the robot parked
    assert worst > -0.05
    assert moved > 20 * w.n_humans  # the humans did walk (not a frozen crowd)


# ---------------------------------------------------------------------- robots and humans
def _human_velocity_with_robot_at(robot_position, policy: str, see_robots: bool) -> np.ndarray:
    env = MultiCrowdNavEnv("R1H1", human={"policy": policy, "see_robots": see_robots})
    env.reset(seed=0)
    w = env.world
    w.position[1] = [0.0, 0.0]
    w.prev_position[1] = [-0.25, 0.0]
    w.velocity[1] = [1.0, 0.0]
    w.goal[1] = [10.0, 0.0]
    w.heading[1] = 0.0
    w.position[0] = w.prev_position[0] = robot_position
    w.goal[0] = np.asarray(robot_position) + [0.0, 50.0]
    env.engine.sense()
    env.step({"robot_0": np.zeros(2)})
    return w.velocity[1].copy()


@pytest.mark.parametrize("policy", ["orca", "sf"])
def test_humans_ignore_robots_by_default(policy):
    blocked = _human_velocity_with_robot_at([1.0, 0.05], policy, see_robots=False)
    free = _human_velocity_with_robot_at([100.0, 100.0], policy, see_robots=False)
    np.testing.assert_array_equal(blocked, free)


@pytest.mark.parametrize("policy", ["orca", "sf"])
def test_humans_react_to_robots_with_see_robots(policy):
    blocked = _human_velocity_with_robot_at([1.0, 0.05], policy, see_robots=True)
    free = _human_velocity_with_robot_at([100.0, 100.0], policy, see_robots=True)
    assert np.hypot(*(blocked - free)) > 0.05


def test_humans_walk_through_robots_by_default():
    env = _far_robot_env("R1H1")
    w = env.world
    w.position[1] = w.prev_position[1] = [-3.0, 0.0]
    w.goal[1] = [3.0, 0.0]
    w.position[0] = w.prev_position[0] = [0.0, 0.0]
    env.engine.sense()
    collided = False
    for _ in range(12):
        if not env.agents:
            break
        _, _, _, _, infos = env.step(_zero(env))
        collided |= infos["robot_0"]["collision"] == "human"
    assert collided  # the "adversarial" crowd does not avoid the robot


# ---------------------------------------------------------------------- ORCA + FoV
def _velocities_with_neighbour_behind(policy: str, behind: bool) -> np.ndarray:
    """Human A stands still facing +x at its goal; human B comes at it from behind (or is far away)."""
    env = _far_robot_env("R1H2", human={"policy": policy})
    w = env.world
    a, b = 1, 2
    w.position[a] = w.prev_position[a] = w.goal[a] = [0.0, 0.0]
    w.velocity[a] = 0.0
    w.heading[a] = 0.0
    pb = np.array([-1.2, 0.0]) if behind else np.array([-50.0, 30.0])
    w.position[b] = pb
    w.prev_position[b] = pb - [0.25, 0.0]
    w.velocity[b] = [1.0, 0.0]
    w.heading[b] = 0.0
    w.goal[b] = pb + [10.0, 0.0]
    env.engine.sense()
    env.step(_zero(env))
    return w.velocity[[a, b]].copy()


def test_orca_fov_humans_ignore_neighbours_behind_them():
    with_b = _velocities_with_neighbour_behind("orca+fov", behind=True)
    without_b = _velocities_with_neighbour_behind("orca+fov", behind=False)
    np.testing.assert_array_equal(with_b[0], without_b[0])  # A did not react to B behind it
    np.testing.assert_array_equal(with_b[0], [0.0, 0.0])
    # B sees A ahead and avoids it
    assert np.hypot(*(with_b[1] - [1.0, 0.0])) > 0.05


def test_plain_orca_humans_react_to_neighbours_behind_them():
    with_b = _velocities_with_neighbour_behind("orca", behind=True)
    without_b = _velocities_with_neighbour_behind("orca", behind=False)
    np.testing.assert_array_equal(without_b[0], [0.0, 0.0])
    assert np.hypot(*with_b[0]) > 0.05


def test_orca_fov_humans_use_the_limited_fov():
    env = MultiCrowdNavEnv("R1H3", human={"policy": "orca+fov", "limited_fov_deg": 120.0})
    env.reset(seed=0)
    fov = np.radians(120.0)
    w = env.world
    for _ in range(10):
        env.step(_zero(env))
        sees = env.visibility
        for i in range(1, 4):
            for k in range(1, 4):
                if i == k:
                    continue
                d = w.position[k] - w.position[i]
                ang = (math.atan2(d[1], d[0]) - w.heading[i] + math.pi) % (2 * math.pi) - math.pi
                if abs(abs(ang) - fov / 2) > 1e-6 and np.hypot(*d) - 0.6 <= 7.0:
                    assert sees[i, k] == (abs(ang) < fov / 2)


# ---------------------------------------------------------------------- ORCA + SF mix
def test_orca_sf_mix_is_about_half_and_half():
    env = MultiCrowdNavEnv("R1H20", human={"policy": "orca+sf"})
    draws = []
    for seed in range(60):
        env.reset(seed=seed)
        assert isinstance(env.human_policy, MixedPolicy)
        assert env.human_policy.uses_orca.shape == (1, 20)
        draws.append(env.human_policy.uses_orca.copy())
    frac = float(np.mean(draws))
    assert 0.44 < frac < 0.56  # 1200 draws: 3.5 sigma
    # the mix differs from human to human and from episode to episode
    assert 0 < np.mean(draws[0]) < 1
    assert not all(np.array_equal(draws[0], d) for d in draws[1:])


def test_orca_sf_mix_is_reproducible_from_the_seed():
    a = MultiCrowdNavEnv("R1H20", human={"policy": "orca+sf"})
    b = MultiCrowdNavEnv("R1H20", human={"policy": "orca+sf"})
    a.reset(seed=42)
    b.reset(seed=7)
    b.reset(seed=42)
    np.testing.assert_array_equal(a.human_policy.uses_orca, b.human_policy.uses_orca)


def test_orca_sf_mix_probability_is_configurable():
    env = MultiCrowdNavEnv("R1H20", human={"policy": "orca+sf", "mix_orca_probability": 1.0})
    env.reset(seed=0)
    assert env.human_policy.uses_orca.all()
    env = MultiCrowdNavEnv("R1H20", human={"policy": "orca+sf", "mix_orca_probability": 0.0})
    env.reset(seed=0)
    assert not env.human_policy.uses_orca.any()


def test_orca_sf_mix_moves_each_human_by_its_own_policy():
    env = MultiCrowdNavEnv("R1H12", human={"policy": "orca+sf"})
    env.reset(seed=3)
    for _ in range(6):
        env.step(_zero(env))
    w = env.world
    n = w.n_entities
    candidate = np.zeros((n, n), dtype=bool)
    candidate[w.humans, w.humans] = True
    np.fill_diagonal(candidate, False)
    cfg = env.config.human
    batch, candidate = env.engine.batch, candidate[None]
    mixed = env.human_policy.velocities(batch, candidate)[0]
    orca = ORCAPolicy(cfg).velocities(batch, candidate)[0]
    sf = SocialForcePolicy(cfg).velocities(batch, candidate)[0]
    uses_orca = env.human_policy.uses_orca[0]
    assert uses_orca.any() and (~uses_orca).any()
    np.testing.assert_allclose(mixed[uses_orca], orca[uses_orca], atol=1e-12)
    np.testing.assert_allclose(mixed[~uses_orca], sf[~uses_orca], atol=1e-12)
    assert not np.allclose(orca, sf)  # the two models do differ on this scene


# ---------------------------------------------------------------------- goal respawn
def test_arrived_human_gets_a_new_goal_on_the_circle():
    env = _far_robot_env("R1H5")
    cfg = env.config
    w = env.world
    new_goals = []
    for trial in range(40):
        i = 1 + trial % 5
        old_goals = w.goal.copy()
        w.position[i] = w.prev_position[i] = w.goal[i]  # standing on its goal
        w.velocity[i] = 0.0
        env.engine.sense()
        env.step(_zero(env))
        assert not np.array_equal(w.goal[i], old_goals[i])
        new_goals.append(w.goal[i].copy())
        # the others keep their goal unless they arrived too
        others = [k for k in range(1, 6) if k != i]
        for k in others:
            if np.hypot(*(w.goal[k] - old_goals[k])) > 0:
                assert np.hypot(*(w.position[k] - old_goals[k])) < w.radius[k]
    new_goals = np.array(new_goals)
    norm = np.hypot(new_goals[:, 0], new_goals[:, 1])
    slack = cfg.human.goal_noise * math.sqrt(2.0) + 1e-9
    assert np.all(np.abs(norm - CIRCLE_RADIUS) <= slack)
    angles = np.arctan2(new_goals[:, 1], new_goals[:, 0])
    # spread all around the circle
    assert np.ptp(np.cos(angles)) > 1.5 and np.ptp(np.sin(angles)) > 1.5


def test_human_goal_noise_is_configurable():
    env = _far_robot_env("R1H1", human={"goal_noise": 0.0})
    w = env.world
    w.position[1] = w.prev_position[1] = w.goal[1]
    env.engine.sense()
    env.step(_zero(env))
    assert np.hypot(*w.goal[1]) == pytest.approx(CIRCLE_RADIUS)


def test_human_config_defaults_follow_the_reference():
    cfg = HumanConfig()
    assert (cfg.radius, cfg.v_pref, cfg.sensor_range, cfg.see_robots) == (0.3, 1.0, 7.0, False)
    assert (cfg.sf_a, cfg.sf_b, cfg.sf_ki) == (2.0, 1.0, 1.0)


def test_sf_goal_attraction_uses_the_unit_goal_direction_near_the_goal():
    # the social_force module: dv = KI (v_pref e_goal - v), e_goal a unit vector, so a
    # human at rest 0.5 m from its goal gets |v| = KI * v_pref * dt = 0.25 m/s after one step
    env = _far_robot_env("R1H1", human={"policy": "sf"})
    w = env.world
    w.position[1] = w.prev_position[1] = [0.0, 0.0]
    w.velocity[1] = 0.0
    w.goal[1] = [0.5, 0.0]
    env.engine.sense()
    env.step(_zero(env))
    np.testing.assert_allclose(w.velocity[1], [0.25, 0.0], atol=1e-12)
