"""Reward terms of the paper on hand-built situations."""

from __future__ import annotations

import numpy as np
import pytest

from multicrowdnav import MultiCrowdNavEnv
from multicrowdnav.scenarios.reward import RewardTerms
from multicrowdnav.sensing import visibility_matrix

R_C = -20.0


def _parked_env(env_id: str = "R2H2", **overrides) -> MultiCrowdNavEnv:
    """An env after reset with every entity standing still far from the others, goals 50 m north."""
    env = MultiCrowdNavEnv(env_id, **overrides)
    env.reset(seed=0)
    w = env.world
    n = w.n_entities
    w.position[:] = np.c_[100.0 + 20.0 * np.arange(n), np.full(n, 100.0)]
    w.prev_position[:] = w.position
    w.velocity[:] = 0.0
    w.goal[:] = w.position + [0.0, 50.0]
    w.heading[:] = np.pi / 2
    return env


def _place(env, i, position, prev=None, goal=None):
    w = env.world
    w.position[i] = position
    w.prev_position[i] = position if prev is None else prev
    if goal is not None:
        w.goal[i] = goal


def _goal_distance(env) -> np.ndarray:
    w = env.world
    return np.hypot(*(w.goal[w.robots] - w.position[w.robots]).T)


def _terms(env, prev_goal_distance=None, sees=None):
    """Call the scenario's reward on the current world state (robots see everything by default)."""
    w = env.world
    if prev_goal_distance is None:
        prev_goal_distance = _goal_distance(env)  # no progress
    if sees is None:
        sees = np.ones((w.n_entities, w.n_entities), dtype=bool)
    predictions = w.predict(env.config.n_predictions)
    return env.scenario.reward(w, np.asarray(prev_goal_distance, dtype=float), predictions, sees)


def _robot_and_human_apart(gap: float) -> RewardTerms:
    """The reward terms of robot 0 (radius 0.25 m) at the origin with human 2 (radius 0.5 m) ``gap`` [m] east of it,
    surface to surface (a binary fraction, so that the distance is exact), the others far away."""
    env = _parked_env()
    w = env.world
    w.radius[0], w.radius[2] = 0.25, 0.5
    _place(env, 0, [0.0, 0.0])
    _place(env, 2, [0.75 + gap, 0.0])
    return _terms(env)


# ---------------------------------------------------------------------- baseline
def test_no_event_no_reward():
    env = _parked_env()
    t = _terms(env)
    np.testing.assert_array_equal(t.reward, 0.0)
    assert not t.collided.any() and not t.reached_goal.any() and not t.intrusion.any()


# ---------------------------------------------------------------------- collision
@pytest.mark.parametrize("progress", [-3.0, 0.0, 5.0])
@pytest.mark.parametrize("other", [1, 2])  # robot 1 or human 0 (entity 2)
def test_collision_gives_exactly_the_penalty_whatever_the_progress(progress, other):
    env = _parked_env()
    _place(env, 0, [0.0, 0.0], goal=[0.0, 10.0])
    _place(env, other, [0.5, 0.0])  # surface distance -0.1
    prev = _goal_distance(env) + progress / 2.0
    t = _terms(env, prev)
    assert t.collided[0]
    assert t.reward[0] == R_C
    assert t.collided_with_human[0] == (other == 2)
    assert not t.reached_goal[0]


def test_collision_overrides_prediction_and_discomfort_and_goal_reward():
    env = _parked_env(reward={"goal_reward": 10.0})
    _place(env, 0, [0.0, 0.0], goal=[0.0, 0.1])  # at the goal
    _place(env, 2, [0.5, 0.0], prev=[1.5, 0.0])  # overlapping human, coming closer
    t = _terms(env, _goal_distance(env) + 3.0)
    assert t.reward[0] == R_C
    assert not t.reached_goal[0]


def test_surface_contact_is_not_a_collision():
    t = _robot_and_human_apart(0.0)  # touching
    assert not t.collided[0]
    assert t.min_distance[0] == 0.0
    assert t.reward[0] == pytest.approx((0.0 - 0.25) * 2.5)


def test_collision_penalty_is_configurable():
    env = _parked_env(reward={"collision_penalty": -7.0})
    _place(env, 0, [0.0, 0.0])
    _place(env, 1, [0.3, 0.0])
    assert _terms(env).reward[0] == -7.0


# ---------------------------------------------------------------------- progress
@pytest.mark.parametrize("d_prev, d_now", [(10.0, 9.75), (5.0, 5.25), (3.0, 3.0), (8.0, 7.1)])
def test_potential_progress(d_prev, d_now):
    env = _parked_env()
    _place(env, 0, [0.0, 0.0], goal=[d_now, 0.0])
    t = _terms(env, [d_prev, _goal_distance(env)[1]])
    assert t.reward[0] == pytest.approx(2.0 * (d_prev - d_now))
    assert t.reward[1] == 0.0


def test_potential_factor_is_configurable():
    env = _parked_env(reward={"potential_factor": 3.0})
    _place(env, 0, [0.0, 0.0], goal=[4.0, 0.0])
    assert _terms(env, [5.0, _goal_distance(env)[1]]).reward[0] == pytest.approx(3.0)


# ---------------------------------------------------------------------- discomfort
@pytest.mark.parametrize("gap", [0.0, 0.05, 0.1, 0.2, 0.249])
@pytest.mark.parametrize("other", [1, 2])
def test_discomfort_below_the_distance(gap, other):
    env = _parked_env()
    _place(env, 0, [0.0, 0.0])
    _place(env, other, [0.6 + gap, 0.0])
    t = _terms(env)
    assert not t.collided[0]
    assert t.min_distance[0] == pytest.approx(gap)
    assert t.reward[0] == pytest.approx((gap - 0.25) * 2.5)


@pytest.mark.parametrize("gap", [0.26, 0.5, 3.0])
def test_no_discomfort_beyond_the_distance(gap):
    env = _parked_env()
    _place(env, 0, [0.0, 0.0])
    _place(env, 2, [0.6 + gap, 0.0])
    assert _terms(env).reward[0] == 0.0


def test_discomfort_uses_the_nearest_entity():
    env = _parked_env()
    _place(env, 0, [0.0, 0.0])
    _place(env, 1, [0.7, 0.0])  # robot at 0.1
    _place(env, 2, [-0.8, 0.0])  # human at 0.2
    _place(env, 3, [0.0, 0.65])  # human at 0.05
    t = _terms(env)
    assert t.reward[0] == pytest.approx((0.05 - 0.25) * 2.5)
    # and robot 1 is 0.1 from robot 0 (its nearest)
    assert t.reward[1] == pytest.approx((0.1 - 0.25) * 2.5)


def test_discomfort_adds_to_progress():
    env = _parked_env()
    _place(env, 0, [0.0, 0.0], goal=[0.0, 5.0])
    _place(env, 2, [0.75, 0.0])
    t = _terms(env, [5.25, _goal_distance(env)[1]])
    assert t.reward[0] == pytest.approx(0.5 + (0.15 - 0.25) * 2.5)


# ---------------------------------------------------------------------- prediction penalty
def _human_moving(env, i, position, displacement):
    """Human ``i`` at ``position`` having moved ``displacement`` in the last step."""
    position = np.asarray(position, dtype=float)
    _place(env, i, position, prev=position - np.asarray(displacement, dtype=float))


@pytest.mark.parametrize("k, expected", [(1, -5.0), (2, -2.5), (3, -1.25), (4, -0.625), (5, -0.3125)])
def test_prediction_penalty_for_the_kth_predicted_position(k, expected):
    env = _parked_env()
    # human at the origin moving 1 m per step along +x; robot exactly on its k-th predicted position
    _human_moving(env, 2, [0.0, 0.0], [1.0, 0.0])
    _place(env, 0, [float(k), 0.0])
    t = _terms(env)
    assert not t.collided[0]
    assert t.min_distance[0] > 0.25  # no discomfort: only the prediction term
    assert t.reward[0] == pytest.approx(expected)
    assert t.reward[0] == pytest.approx(R_C / 2 ** (k + 1))


def test_prediction_penalty_takes_the_minimum_over_k_and_entities():
    env = _parked_env()
    # overlapping the 1st and 2nd predictions of human 0 (0.35 from both): min is -5, not the sum
    _human_moving(env, 2, [0.0, 0.0], [0.7, 0.0])
    _place(env, 0, [1.05, 0.0])
    t = _terms(env)
    assert t.min_distance[0] > 0.25
    assert t.reward[0] == pytest.approx(-5.0)
    # now also the 2nd prediction of human 1: still -5, not -7.5
    _human_moving(env, 3, [1.05, -2.0], [0.0, 1.0])
    t = _terms(env)
    assert t.min_distance[0] > 0.25
    assert t.reward[0] == pytest.approx(-5.0)
    # only 2nd predictions of two humans: -2.5
    _human_moving(env, 2, [-0.35, 0.0], [0.7, 0.0])  # predictions at 0.35, 1.05, 1.75
    t = _terms(env)
    assert t.reward[0] == pytest.approx(-2.5)


def test_prediction_penalty_applies_to_robots_predicted_paths_too():
    env = _parked_env()
    _place(env, 1, [0.0, 0.0], prev=[-1.0, 0.0])
    _place(env, 0, [1.0, 0.0])
    t = _terms(env)
    assert t.reward[0] == pytest.approx(-5.0)


def test_prediction_penalty_ignores_entities_the_robot_does_not_see():
    env = _parked_env()
    _human_moving(env, 2, [0.0, 0.0], [1.0, 0.0])
    _place(env, 0, [1.0, 0.0])
    n = env.world.n_entities
    sees = np.ones((n, n), dtype=bool)
    sees[0, 2] = False
    assert _terms(env, sees=sees).reward[0] == 0.0
    sees[:] = True
    sees[2, 0] = False  # the human not seeing the robot is irrelevant
    assert _terms(env, sees=sees).reward[0] == pytest.approx(-5.0)


def test_prediction_penalty_can_be_disabled():
    env = _parked_env(reward={"prediction_penalty": False})
    _human_moving(env, 2, [0.0, 0.0], [1.0, 0.0])
    _place(env, 0, [1.0, 0.0])
    assert _terms(env).reward[0] == 0.0


def test_own_prediction_is_not_penalised():
    env = _parked_env()
    _place(env, 0, [0.0, 0.0], prev=[-0.25, 0.0])  # moving robot overlaps its own predictions
    assert _terms(env).reward[0] == 0.0


@pytest.mark.parametrize("fov_deg, expected", [(60.0, 0.5), (360.0, 0.5 - 5.0)])
def test_prediction_penalty_in_env_step_depends_on_the_robots_fov(fov_deg, expected):
    # a fast human walks straight at the robot from behind; with a 60 deg FoV facing away, the
    # robot does not see it and gets no prediction penalty
    env = _parked_env("R1H1", robot={"fov_deg": fov_deg}, human={"v_pref": 1.5})
    _place(env, 0, [0.0, 0.0], goal=[50.0, 0.0])
    _place(env, 1, [-1.025, 0.0], goal=[50.0, 0.0])
    env.world.heading[:] = 0.0
    _, rewards, _, _, infos = env.step({"robot_0": np.array([1.0, 0.0])})
    w = env.world
    np.testing.assert_allclose(w.position[0], [0.25, 0.0])
    np.testing.assert_allclose(w.position[1], [-0.65, 0.0])
    assert env.visibility[0, 1] == (fov_deg == 360.0)
    assert rewards["robot_0"] == pytest.approx(expected)
    assert infos["robot_0"]["intrusion"]  # inside the human's predicted path, seen or not


# ---------------------------------------------------------------------- goal reward
def test_goal_reward_option():
    env = _parked_env(reward={"goal_reward": 10.0})
    _place(env, 0, [0.0, 0.0], goal=[0.2, 0.0])
    t = _terms(env, [0.45, _goal_distance(env)[1]])
    assert t.reached_goal[0]
    assert t.reward[0] == pytest.approx(2.0 * 0.25 + 10.0)
    assert not t.reached_goal[1] and t.reward[1] == 0.0


def test_no_goal_reward_by_default():
    env = _parked_env()
    _place(env, 0, [0.0, 0.0], goal=[0.2, 0.0])
    t = _terms(env, [0.45, _goal_distance(env)[1]])
    assert t.reached_goal[0]
    assert t.reward[0] == pytest.approx(0.5)


def test_goal_reached_is_strictly_within_the_radius():
    env = _parked_env()
    _place(env, 0, [0.0, 0.0], goal=[0.31, 0.0])
    assert not _terms(env).reached_goal[0]
    _place(env, 0, [0.0, 0.0], goal=[0.29, 0.0])
    assert _terms(env).reached_goal[0]


# ---------------------------------------------------------------------- state after the action
def test_reward_is_computed_after_the_action_moving_out_of_a_collision():
    env = _parked_env("R2H0")
    _place(env, 0, [0.0, 0.0], goal=[-50.0, 0.0])
    _place(env, 1, [0.5, 0.0], goal=[50.0, 0.0])  # overlapping at the start of the step
    _, rewards, terminations, _, infos = env.step({"robot_0": [-1.0, 0.0], "robot_1": [1.0, 0.0]})
    for name in ("robot_0", "robot_1"):
        assert rewards[name] == pytest.approx(0.5)  # pure progress of 0.25 m
        assert not terminations[name]
        assert infos[name]["status"] == "active"
        assert infos[name]["collision"] is None


def test_reward_is_computed_after_the_action_moving_into_a_collision():
    env = _parked_env("R2H0")
    _place(env, 0, [0.0, 0.0], goal=[50.0, 0.0])
    _place(env, 1, [1.0, 0.0], goal=[-50.0, 0.0])  # clear at the start of the step
    _, rewards, terminations, _, infos = env.step({"robot_0": [1.0, 0.0], "robot_1": [-1.0, 0.0]})
    for name in ("robot_0", "robot_1"):
        assert rewards[name] == R_C
        assert terminations[name]
        assert infos[name]["status"] == "collided"
        assert infos[name]["collision"] == "robot"


def test_step_progress_matches_the_distance_travelled_towards_the_goal():
    env = _parked_env("R1H0")
    _place(env, 0, [0.0, 0.0], goal=[3.0, 4.0])
    _, rewards, *_ = env.step({"robot_0": [0.6, 0.8]})
    assert rewards["robot_0"] == pytest.approx(2.0 * 0.25)
    _, rewards, *_ = env.step({"robot_0": [-0.6, -0.8]})
    assert rewards["robot_0"] == pytest.approx(-2.0 * 0.25)
    # actions are clipped to v_pref = 1 before they move the robot
    _, rewards, *_ = env.step({"robot_0": [6.0, 8.0]})
    assert rewards["robot_0"] == pytest.approx(2.0 * 0.25)


# ---------------------------------------------------------------------- intrusion
def test_intrusion_within_discomfort_distance_of_a_human():
    env = _parked_env()
    _place(env, 0, [0.0, 0.0])
    _place(env, 2, [0.8, 0.0])  # 0.2 from a human
    t = _terms(env)
    assert t.intrusion[0]
    assert t.min_human_distance[0] == pytest.approx(0.2)
    assert not t.intrusion[1]


def test_robots_do_not_cause_intrusion():
    env = _parked_env()
    _place(env, 0, [0.0, 0.0])
    _place(env, 1, [0.7, 0.0], prev=[1.7, 0.0])  # close robot, and the robot is in its predicted path
    t = _terms(env)
    assert t.reward[0] < 0.0  # the robot does get discomfort/prediction terms
    assert not t.intrusion[0]
    assert not t.intrusion[1]


def test_intrusion_inside_a_humans_predicted_path():
    env = _parked_env()
    _human_moving(env, 2, [0.0, 0.0], [1.0, 0.0])
    _place(env, 0, [3.0, 0.1])  # far from the human now (2.4 m) but on its 3rd prediction
    t = _terms(env)
    assert t.min_human_distance[0] > 2.0
    assert t.intrusion[0]


def test_no_intrusion_far_from_humans_and_their_paths():
    env = _parked_env()
    _human_moving(env, 2, [0.0, 0.0], [1.0, 0.0])
    _place(env, 0, [3.0, 1.0])  # beside the path
    t = _terms(env)
    assert not t.intrusion[0]
    assert t.reward[0] == 0.0


def test_intrusion_threshold_is_strict():
    t = _robot_and_human_apart(0.25)  # exactly the discomfort distance
    assert not t.intrusion[0]
    assert t.reward[0] == 0.0


def test_env_uses_visibility_from_the_state_after_the_step():
    # sanity of _terms' default: visibility_matrix of the world gives the same reward as "sees all"
    env = _parked_env()
    _human_moving(env, 2, [0.0, 0.0], [1.0, 0.0])
    _place(env, 0, [1.0, 0.0])
    w = env.world
    sees = visibility_matrix(w.position, w.heading, w.radius, np.full(4, 5.0), np.full(4, 2 * np.pi))
    assert _terms(env, sees=sees).reward[0] == pytest.approx(-5.0)


def test_lone_robot_has_no_distance_terms():
    env = MultiCrowdNavEnv("R1H0")
    env.reset(seed=0)
    w = env.world
    _place(env, 0, [0.0, 0.0], goal=[3.0, 0.0])
    t = _terms(env, [3.5])
    assert t.min_distance[0] == np.inf and t.min_human_distance[0] == np.inf
    assert not t.collided[0] and not t.intrusion[0]
    assert t.reward[0] == pytest.approx(1.0)
    assert w.n_entities == 1
