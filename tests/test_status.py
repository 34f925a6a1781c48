"""Robot status transitions in ``episode`` and ``respawn`` modes."""

from __future__ import annotations

import numpy as np
import pytest

from multicrowdnav import COLLIDED, REACHED_GOAL, TIMED_OUT, MultiCrowdNavEnv
from multicrowdnav.controllers import goal_seeking_action

ZERO = np.zeros(2)


def _env(env_id: str = "R2H0", **overrides) -> MultiCrowdNavEnv:
    """Env after reset with the robots parked far apart, goals 50 m north of them (humans untouched)."""
    env = MultiCrowdNavEnv(env_id, **overrides)
    env.reset(seed=0)
    w = env.world
    for j in range(w.n_robots):
        _place(env, j, [100.0 + 20.0 * j, 100.0], [100.0 + 20.0 * j, 150.0])
    return env


def _place(env, j, position, goal):
    w = env.world
    w.position[j] = position
    w.prev_position[j] = position
    w.velocity[j] = 0.0
    w.goal[j] = goal


def _zero_actions(env, **given):
    actions = {a: ZERO for a in env.agents}
    actions.update(given)
    return actions


# ====================================================================== episode mode
def test_reaching_the_goal_terminates_and_removes_the_robot():
    env = _env()
    _place(env, 0, [0.0, 0.0], [0.4, 0.0])
    obs, rewards, terminations, truncations, infos = env.step(_zero_actions(env, robot_0=[1.0, 0.0]))
    assert terminations == {"robot_0": True, "robot_1": False}
    assert truncations == {"robot_0": False, "robot_1": False}
    assert infos["robot_0"]["status"] == "reached_goal"
    assert infos["robot_0"]["reached_goal"] is True
    assert infos["robot_0"]["collision"] is None
    assert infos["robot_0"]["path_length"] == pytest.approx(0.25)
    assert infos["robot_0"]["travel_time"] == pytest.approx(0.25)
    assert rewards["robot_0"] == pytest.approx(2 * 0.25)
    assert "robot_0" in obs  # the last observation of the finished robot is returned
    assert env.agents == ["robot_1"]
    assert env.world.robot_status[0] == REACHED_GOAL
    # no more reward, observation or action for it
    obs, rewards, terminations, _, infos = env.step(_zero_actions(env))
    assert set(obs) == set(rewards) == set(terminations) == set(infos) == {"robot_1"}
    with pytest.raises(KeyError):
        env.step({"robot_0": ZERO, "robot_1": ZERO})
    assert env.world.robot_status[0] == REACHED_GOAL


@pytest.mark.parametrize(
    "motion, expected",
    [
        ("goal_seeking", [[0.4, 0.0], [0.4, 0.0], [0.4, 0.0]]),
        ("stop", [[0.25, 0.0], [0.25, 0.0], [0.25, 0.0]]),
        ("constant_velocity", [[0.5, 0.0], [0.75, 0.0], [1.0, 0.0]]),
    ],
)
def test_finished_robot_keeps_moving_per_finished_robot_motion(motion, expected):
    env = _env(finished_robot_motion=motion)
    _place(env, 0, [0.0, 0.0], [0.4, 0.0])
    env.step(_zero_actions(env, robot_0=[1.0, 0.0]))
    assert env.agents == ["robot_1"]
    for position in expected:
        env.step(_zero_actions(env))
        np.testing.assert_allclose(env.world.position[0], position, atol=1e-12)
    assert env.world.robot_status[0] == REACHED_GOAL


def test_goal_seeking_finished_robot_approaches_its_goal_at_v_pref():
    env = _env(finished_robot_motion="goal_seeking")
    _place(env, 0, [0.0, 0.0], [0.5, 0.0])
    env.world.radius[0] = 0.3
    env.step(_zero_actions(env, robot_0=[1.0, 0.0]))  # at 0.25: 0.25 from the goal -> reached
    assert env.agents == ["robot_1"]
    env.world.goal[0] = [5.25, 0.0]  # pretend the goal is farther: it moves at v_pref, not faster
    env.step(_zero_actions(env))
    np.testing.assert_allclose(env.world.position[0], [0.5, 0.0])
    np.testing.assert_allclose(env.world.velocity[0], [1.0, 0.0])


def test_finished_robot_remains_an_obstacle():
    env = _env(finished_robot_motion="stop")
    _place(env, 0, [0.0, 0.0], [0.4, 0.0])
    _place(env, 1, [1.0, 0.0], [-50.0, 0.0])
    env.step(_zero_actions(env, robot_0=[1.0, 0.0]))  # robot 0 done at (0.25, 0); robot 1 0.15 away
    assert env.agents == ["robot_1"]
    _, rewards, terminations, _, infos = env.step({"robot_1": [-1.0, 0.0]})  # robot 1 now at 0.75
    assert rewards == {"robot_1": -20.0}
    assert terminations == {"robot_1": True}
    assert infos["robot_1"]["status"] == "collided"
    assert infos["robot_1"]["collision"] == "robot"
    assert env.world.robot_status.tolist() == [REACHED_GOAL, COLLIDED]
    assert env.agents == []


def test_collision_with_a_robot_terminates_both():
    env = _env()
    _place(env, 0, [0.0, 0.0], [50.0, 0.0])
    _place(env, 1, [1.0, 0.0], [-50.0, 0.0])
    _, rewards, terminations, truncations, infos = env.step({"robot_0": [1.0, 0.0], "robot_1": [-1.0, 0.0]})
    assert rewards == {"robot_0": -20.0, "robot_1": -20.0}
    assert terminations == {"robot_0": True, "robot_1": True}
    assert truncations == {"robot_0": False, "robot_1": False}
    for name in ("robot_0", "robot_1"):
        assert infos[name]["status"] == "collided"
        assert infos[name]["collision"] == "robot"
        assert infos[name]["reached_goal"] is False
    assert env.agents == []  # all finished: the episode is over
    with pytest.raises(RuntimeError):
        env.step({})


def test_collision_with_a_human():
    env = _env("R1H1")
    w = env.world
    w.position[1] = w.prev_position[1] = w.goal[1] = [1.0, 0.0]  # a human standing at its goal
    w.velocity[1] = 0.0
    _place(env, 0, [0.25, 0.0], [50.0, 0.0])
    _, rewards, terminations, _, infos = env.step({"robot_0": [1.0, 0.0]})
    np.testing.assert_allclose(w.position[1], [1.0, 0.0])
    assert rewards["robot_0"] == -20.0
    assert terminations["robot_0"]
    assert infos["robot_0"]["status"] == "collided"
    assert infos["robot_0"]["collision"] == "human"
    assert infos["robot_0"]["min_human_distance"] < 0.0


def test_collision_takes_precedence_over_reaching_the_goal():
    env = _env()
    _place(env, 0, [0.0, 0.0], [0.25, 0.0])
    _place(env, 1, [0.8, 0.0], [50.0, 0.0])
    _, rewards, _, _, infos = env.step({"robot_0": [1.0, 0.0], "robot_1": ZERO})
    assert infos["robot_0"]["status"] == "collided"
    assert rewards["robot_0"] == -20.0


def test_time_limit_truncates_live_robots_with_timed_out():
    env = _env(max_steps=3)
    for _ in range(2):
        _, _, terminations, truncations, infos = env.step(_zero_actions(env))
        assert not any(terminations.values()) and not any(truncations.values())
        assert all(info["status"] == "active" for info in infos.values())
    _, _, terminations, truncations, infos = env.step(_zero_actions(env))
    assert terminations == {"robot_0": False, "robot_1": False}
    assert truncations == {"robot_0": True, "robot_1": True}
    assert all(info["status"] == "timed_out" for info in infos.values())
    assert env.world.robot_status.tolist() == [TIMED_OUT, TIMED_OUT]
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step({})


def test_time_limit_after_one_robot_finished():
    env = _env(max_steps=3)
    _place(env, 0, [0.0, 0.0], [0.4, 0.0])
    env.step(_zero_actions(env, robot_0=[1.0, 0.0]))
    env.step(_zero_actions(env))
    _, _, terminations, truncations, infos = env.step(_zero_actions(env))
    assert terminations == {"robot_1": False} and truncations == {"robot_1": True}
    assert env.world.robot_status.tolist() == [REACHED_GOAL, TIMED_OUT]
    assert env.agents == []


def test_reaching_the_goal_on_the_last_step_is_reported_as_reached():
    env = _env(max_steps=2)
    env.step(_zero_actions(env))
    _place(env, 0, [0.0, 0.0], [0.4, 0.0])
    _, _, terminations, truncations, infos = env.step(_zero_actions(env, robot_0=[1.0, 0.0]))
    assert terminations["robot_0"] is True
    assert infos["robot_0"]["status"] == "reached_goal"
    assert infos["robot_1"]["status"] == "timed_out"
    assert truncations["robot_1"] is True and terminations["robot_1"] is False
    assert env.world.robot_status.tolist() == [REACHED_GOAL, TIMED_OUT]
    assert env.agents == []


def test_episode_ends_when_every_robot_finished():
    env = _env()
    _place(env, 0, [0.0, 0.0], [0.4, 0.0])
    _place(env, 1, [10.0, 0.0], [10.6, 0.0])
    env.step(_zero_actions(env, robot_0=[1.0, 0.0], robot_1=[1.0, 0.0]))
    assert env.agents == ["robot_1"]
    _, _, terminations, truncations, _ = env.step({"robot_1": [1.0, 0.0]})
    assert terminations == {"robot_1": True} and truncations == {"robot_1": False}
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step({"robot_1": ZERO})
    # a reset starts a new episode
    env.reset(seed=1)
    assert env.agents == ["robot_0", "robot_1"]


def test_goal_seeking_rollout_every_robot_finishes_once():
    env = MultiCrowdNavEnv("R4H0")
    observations, _ = env.reset(seed=3)
    w = env.world
    start = w.position[w.robots].copy()
    goal = w.goal[w.robots].copy()
    finished: dict[str, dict] = {}
    for _ in range(env.config.max_steps):
        if not env.agents:
            break
        actions = {a: goal_seeking_action(observations[a], env.config.time_step) for a in env.agents}
        observations, _, terminations, truncations, infos = env.step(actions)
        for name in terminations:
            if terminations[name] or truncations[name]:
                assert name not in finished
                finished[name] = infos[name]
    assert env.agents == []
    assert set(finished) == set(env.possible_agents)
    reached = [name for name, info in finished.items() if info["status"] == "reached_goal"]
    assert reached  # straight lines in an empty world: most robots arrive
    for name, info in finished.items():
        assert info["status"] in ("reached_goal", "collided")
        j = env.possible_agents.index(name)
        if info["status"] == "reached_goal":
            # straight to the goal: path length = start-goal distance up to the radius tolerance
            assert info["path_length"] == pytest.approx(np.hypot(*(goal[j] - start[j])), abs=0.31)


# ====================================================================== respawn mode
def test_respawn_robot_reaching_its_goal_stays_and_gets_a_new_episode():
    env = _env(mode="respawn")
    space = env.observation_space("robot_0")
    _place(env, 0, [0.0, 0.0], [0.4, 0.0])
    env.step(_zero_actions(env, robot_0=[0.0, 1.0], robot_1=ZERO))  # not there yet: path 0.25
    _place(env, 0, [0.0, 0.0], [0.4, 0.0])
    obs, rewards, terminations, truncations, infos = env.step(_zero_actions(env, robot_0=[1.0, 0.0]))
    info = infos["robot_0"]
    assert env.agents == ["robot_0", "robot_1"]
    assert terminations == {"robot_0": False, "robot_1": False}
    assert truncations == {"robot_0": False, "robot_1": False}
    assert info["robot_episode_done"] is True
    assert info["final_status"] == "reached_goal"
    assert info["status"] == "active"
    assert info["path_length"] == pytest.approx(0.5)  # the finished episode's
    assert info["travel_time"] == pytest.approx(0.5)
    assert "robot_episode_done" not in infos["robot_1"]
    # terminal observation: matches the space and shows the robot at its goal
    terminal = info["terminal_observation"]
    assert space.contains(terminal)
    assert np.hypot(*terminal["ego"][4:6]) < env.config.robot.radius
    np.testing.assert_allclose(terminal["ego"][0:2], [0.25, 0.0], atol=1e-6)
    # new episode: start and goal far apart, bookkeeping reset, observation of the new start
    w = env.world
    assert np.hypot(*(w.goal[0] - w.position[0])) >= env.config.robot_min_travel
    np.testing.assert_array_equal(w.robot_start[0], w.position[0])
    np.testing.assert_array_equal(w.prev_position[0], w.position[0])
    assert w.robot_path_length[0] == 0.0 and w.robot_steps[0] == 0
    assert w.robot_status[0] == 0
    np.testing.assert_allclose(obs["robot_0"]["ego"][0:2], w.position[0], atol=1e-5)
    assert np.hypot(*obs["robot_0"]["ego"][4:6]) >= env.config.robot_min_travel - 1e-4
    # the next step counts from the new start (no progress reward for the respawn jump)
    d_before = np.hypot(*(w.goal[0] - w.position[0]))
    _, rewards, _, _, infos = env.step(_zero_actions(env, robot_0=[1.0, 0.0]))
    d_after = np.hypot(*(w.goal[0] - w.position[0]))
    assert rewards["robot_0"] == pytest.approx(2.0 * (d_before - d_after))
    assert infos["robot_0"]["path_length"] == pytest.approx(0.25)
    assert infos["robot_0"]["travel_time"] == pytest.approx(0.25)
    assert "robot_episode_done" not in infos["robot_0"]


def test_respawn_episode_return_sums_the_robot_episode_rewards():
    env = _env(mode="respawn")
    _place(env, 0, [0.0, 0.0], [1.4, 0.0])
    total = 0.0
    for _ in range(10):
        _, rewards, _, _, infos = env.step(_zero_actions(env, robot_0=[1.0, 0.0]))
        total += rewards["robot_0"]
        if infos["robot_0"].get("robot_episode_done"):
            break
    assert infos["robot_0"]["final_status"] == "reached_goal"
    assert infos["robot_0"]["episode_return"] == pytest.approx(total)
    assert total == pytest.approx(2 * 1.25)  # 5 steps of 0.25 m; reached 0.15 m from the goal


def test_respawn_after_a_collision_clear_of_the_others():
    env = _env("R3H5", mode="respawn")
    _place(env, 0, [0.0, 0.0], [50.0, 0.0])
    _place(env, 1, [1.0, 0.0], [-50.0, 0.0])
    _, rewards, terminations, _, infos = env.step(
        {"robot_0": [1.0, 0.0], "robot_1": [-1.0, 0.0], "robot_2": ZERO}
    )
    w = env.world
    for j, name in enumerate(("robot_0", "robot_1")):
        assert rewards[name] == -20.0
        assert not terminations[name]
        assert infos[name]["robot_episode_done"] is True
        assert infos[name]["final_status"] == "collided"
        assert infos[name]["collision"] == "robot"
        gap = np.hypot(*(w.position - w.position[j]).T) - w.radius - w.radius[j]
        gap[j] = np.inf
        assert gap.min() >= env.config.spawn_margin - 1e-9
        assert np.hypot(*(w.goal[j] - w.position[j])) >= env.config.robot_min_travel
    assert env.agents == ["robot_0", "robot_1", "robot_2"]


def test_respawn_truncates_every_robot_at_max_steps():
    env = _env(mode="respawn", max_steps=4)
    for _ in range(3):
        _, _, terminations, truncations, _ = env.step(_zero_actions(env))
        assert not any(terminations.values()) and not any(truncations.values())
    _, _, terminations, truncations, infos = env.step(_zero_actions(env))
    assert terminations == {"robot_0": False, "robot_1": False}
    assert truncations == {"robot_0": True, "robot_1": True}
    assert all(info["final_status"] == "timed_out" for info in infos.values())
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step({})


def test_respawn_robot_reaching_its_goal_on_the_last_step_keeps_its_final_status():
    env = _env(mode="respawn", max_steps=2)
    env.step(_zero_actions(env))
    _place(env, 0, [0.0, 0.0], [0.4, 0.0])
    _, _, _, truncations, infos = env.step(_zero_actions(env, robot_0=[1.0, 0.0]))
    assert truncations == {"robot_0": True, "robot_1": True}
    assert infos["robot_0"]["robot_episode_done"] is True
    assert np.hypot(*infos["robot_0"]["terminal_observation"]["ego"][4:6]) < 0.3
    # the robot episode that just ended reached its goal: it must not be reported as a timeout
    assert infos["robot_0"]["final_status"] == "reached_goal"
    assert infos["robot_1"]["final_status"] == "timed_out"


def test_respawn_goal_seeking_rollout_counts_many_robot_episodes():
    env = MultiCrowdNavEnv("R3H0", mode="respawn", max_steps=120)
    observations, _ = env.reset(seed=5)
    done = 0
    for _ in range(120):
        actions = {a: goal_seeking_action(observations[a], env.config.time_step) for a in env.agents}
        observations, _, terminations, _, infos = env.step(actions)
        assert not any(terminations.values())
        for name, info in infos.items():
            if info.get("robot_episode_done"):
                done += 1
                assert info["final_status"] in ("reached_goal", "collided")
                j = env.possible_agents.index(name)
                assert np.hypot(*(env.world.goal[j] - env.world.position[j])) >= env.config.robot_min_travel
    assert env.agents == []
    assert done >= 3
