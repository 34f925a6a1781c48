"""The evaluation loop itself: ``run_episode`` and ``evaluate`` on scripted episodes with known answers.

Each scene is built by hand after the env's reset (robots and humans placed, goals set), the robots follow a
scripted controller and the humans a scripted policy, so every robot's outcome can be derived by hand: its
return, intrusion steps, travel time and length, smallest surface distance to a human, and status. The values
below are those derivations; :func:`recount` checks them a second way, a plain-Python recount of the reward and
events from the positions the episode went through (recorded by :class:`SceneEnv`, without the env's own
bookkeeping).

Default geometry: radii 0.3 m (surface gap = centre distance - 0.6), ``v_pref`` 1 m/s, ``time_step`` 0.25 s
(0.25 m a step at full speed), discomfort below 0.25 m at 2.5 per m, potential factor 2, collision -20, a
prediction hit at horizon k costs -20 / 2**(k + 1), sensor range 5 m around 360 degrees.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from multicrowdnav import MultiCrowdNavEnv, make_config
from multicrowdnav.humans.policies import HumanPolicy
from multicrowdnav.world import ACTIVE
from sb3_multisoc.evaluation import RobotOutcome, evaluate, run_episode
from sb3_multisoc.evaluation import protocol as evaluation

RADIUS = 0.3
Velocity = Callable[[int], Sequence[float]]


def still(_: int) -> tuple[float, float]:
    return (0.0, 0.0)


def constant(vx: float, vy: float) -> Velocity:
    return lambda _: (vx, vy)


def after(n: int, before: Velocity, then: Velocity) -> Velocity:
    """``before`` for the first ``n`` steps, ``then`` afterwards."""
    return lambda t: before(t) if t < n else then(t)


@dataclass
class Scene:
    """Starts, goals and scripted velocities [m/s] of step ``t`` (0-based) for every robot and human."""

    robots: list[tuple[tuple[float, float], tuple[float, float], Velocity]]
    humans: list[tuple[tuple[float, float], Velocity]] = field(default_factory=list)


class ScriptedHumans(HumanPolicy):
    """Humans that move as the scene says, whatever they see."""

    def __init__(self, config: Any, scene: Scene) -> None:
        super().__init__(config)
        self.scene = scene

    def velocities(self, batch: Any, candidate: np.ndarray) -> np.ndarray:
        t = batch.worlds[0].step_count
        row = np.array([velocity(t) for _, velocity in self.scene.humans], dtype=float).reshape(-1, 2)
        return np.broadcast_to(row, (batch.n_copies, *row.shape)).copy()


class ScriptedRobots:
    """A controller that drives each robot with the scene's velocity of the current step."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.t = 0

    def reset(self, agents: Sequence[str]) -> None:
        assert len(agents) == len(self.scene.robots)
        self.t = 0

    def act(self, observations: Mapping[str, Any]) -> dict[str, np.ndarray]:
        actions = {agent: np.array(self.scene.robots[int(agent.split("_")[1])][2](self.t), dtype=np.float32)
                   for agent in observations}
        self.t += 1
        return actions


class SceneEnv(MultiCrowdNavEnv):
    """The real env with the scene put in place after every reset and every state recorded.

    :attr:`frames` holds the positions of all entities after the reset and after each step.
    """

    def __init__(self, config: Any, scene: Scene) -> None:
        super().__init__(config)
        assert len(scene.robots) == self.config.n_robots and len(scene.humans) == self.config.n_humans
        self.scene = scene
        self.engine.human_policy = ScriptedHumans(self.config.human, scene)
        self.frames: list[np.ndarray] = []

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        w = self.world
        n_robots = self.config.n_robots
        starts = [start for start, _, _ in self.scene.robots] + [start for start, _ in self.scene.humans]
        w.position[:] = np.array(starts, dtype=float).reshape(-1, 2)
        w.prev_position[:] = w.position
        w.velocity[:] = 0.0
        w.goal[:n_robots] = [goal for _, goal, _ in self.scene.robots]
        w.goal[n_robots:] = w.position[n_robots:] + 1000.0  # far away: no human reaches its goal
        w.radius[:] = RADIUS
        w.v_pref[:] = 1.0
        w.heading[:] = 0.0
        w.robot_status[:] = ACTIVE
        w.robot_start[:] = w.position[:n_robots]
        w.robot_path_length[:] = 0.0
        w.robot_steps[:] = 0
        self.engine.sense()
        obs, _ = self.engine.observe()
        self.frames = [w.position.copy()]
        return self._split(obs, list(range(n_robots))), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        result = super().step(actions)
        self.frames.append(self.world.position.copy())
        return result


def scene_env(env_id: str, scene: Scene, **overrides: Any) -> SceneEnv:
    return SceneEnv(make_config(env_id, mode="episode", **overrides), scene)


def recount(env: SceneEnv) -> list[dict[str, Any]]:
    """Each robot's outcome recounted in plain Python from the recorded positions (the paper's reward on them).

    A robot is active from the start until the first step after which it overlaps some entity (collided) or is
    closer to its goal than its radius (reached_goal), else until ``max_steps`` (timed_out).
    """
    cfg = env.config
    rc = cfg.reward
    frames = [[tuple(map(float, p)) for p in frame] for frame in env.frames]
    n_robots, n = cfg.n_robots, cfg.n_entities
    goals = [tuple(map(float, goal)) for _, goal, _ in env.scene.robots]
    results = []
    for j in range(n_robots):
        ret, intrusions, steps, length, nearest_human = 0.0, 0, 0, 0.0, math.inf
        status = "active"
        for t in range(1, len(frames)):
            now, before = frames[t], frames[t - 1]
            steps += 1
            length += math.dist(now[j], before[j])
            gaps = {i: math.dist(now[i], now[j]) - 2 * RADIUS for i in range(n) if i != j}
            closest = min(gaps.values(), default=math.inf)
            closest_human = min((g for i, g in gaps.items() if i >= n_robots), default=math.inf)
            penalty, in_human_path = 0.0, False
            for i in gaps:
                velocity = (now[i][0] - before[i][0], now[i][1] - before[i][1])
                for k in range(1, cfg.n_predictions + 1):
                    predicted = (now[i][0] + k * velocity[0], now[i][1] + k * velocity[1])
                    if math.dist(predicted, now[j]) < 2 * RADIUS:
                        in_human_path |= i >= n_robots
                        if gaps[i] <= cfg.robot.sensor_range:  # seen (360 degrees, no walls)
                            penalty = min(penalty, rc.collision_penalty / 2 ** (k + 1))
            collided = closest < 0.0
            reached = math.dist(now[j], goals[j]) < RADIUS and not collided
            if collided:
                reward = rc.collision_penalty
            else:
                reward = rc.potential_factor * (math.dist(before[j], goals[j]) - math.dist(now[j], goals[j]))
                reward += penalty
                if closest < rc.discomfort_dist:
                    reward += (closest - rc.discomfort_dist) * rc.discomfort_factor
            ret += reward
            intrusions += closest_human < rc.discomfort_dist or in_human_path
            nearest_human = min(nearest_human, closest_human)
            if collided or reached or t == cfg.max_steps:
                status = "collided" if collided else "reached_goal" if reached else "timed_out"
                break
        results.append({"status": status, "steps": steps, "travel_time": steps * cfg.time_step,
                        "path_length": length, "intrusion_steps": intrusions, "episode_return": ret,
                        "min_human_distance": None if cfg.n_humans == 0 else nearest_human})
    return results


def check(outcome: RobotOutcome, expected: Mapping[str, Any]) -> None:
    """``outcome`` has the ``expected`` values (floats to 1e-9)."""
    for key, value in expected.items():
        got = getattr(outcome, key)
        if isinstance(value, float):
            assert got == pytest.approx(value, abs=1e-9), (outcome.robot, key, got, value)
        else:
            assert got == value, (outcome.robot, key, got, value)


def run(env: SceneEnv, expected: list[Mapping[str, Any]]) -> list[RobotOutcome]:
    """Run the scene through ``run_episode``; check it against ``expected`` and against :func:`recount`."""
    outcomes = run_episode(ScriptedRobots(env.scene), env, seed=0, episode=3)
    assert [o.robot for o in outcomes] == list(range(env.config.n_robots))
    assert all(o.episode == 3 for o in outcomes)
    for outcome, hand in zip(outcomes, expected, strict=True):
        check(outcome, hand)
    for outcome, counted in zip(outcomes, recount(env), strict=True):
        check(outcome, counted)
    return outcomes


def gap(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.dist(a, b) - 2 * RADIUS


def discomfort(g: float) -> float:
    return (g - 0.25) * 2.5


# --------------------------------------------------------------------------------------------------- scenes
def test_goal() -> None:
    """North at 1 m/s to a goal 2 m away: 0.25 m from it after 7 steps (inside the radius 0.3, not after 6)."""
    env = scene_env("R1H1", Scene(robots=[((0.0, 0.0), (0.0, 2.0), constant(0.0, 1.0))],
                                  humans=[((5.0, 0.0), still)]))
    [outcome] = run(env, [{
        "status": "reached_goal", "steps": 7, "travel_time": 1.75, "path_length": 1.75, "straight_distance": 2.0,
        # the potential terms add up to 2 * (2 - 0.25); nothing else: the human is 4.4 m away or more
        "episode_return": 3.5, "intrusion_steps": 0,
        "min_human_distance": gap((0.0, 0.25), (5.0, 0.0)),  # after the first step
        "collision": None,
    }])
    assert len(env.frames) == 8


def test_collision() -> None:
    """North into a human standing 1 m ahead: 0.15 m gap after one step (discomfort), overlap after two."""
    env = scene_env("R1H1", Scene(robots=[((0.0, 0.0), (0.0, 10.0), constant(0.0, 1.0))],
                                  humans=[((0.0, 1.0), still)]))
    run(env, [{
        "status": "collided", "steps": 2, "travel_time": 0.5, "path_length": 0.5,
        # step 1: progress 2 * 0.25, discomfort (0.15 - 0.25) * 2.5; step 2: the collision penalty alone
        "episode_return": 0.5 + discomfort(0.15) - 20.0,
        "intrusion_steps": 2, "min_human_distance": -0.1, "collision": "human",
    }])


def test_timeout() -> None:
    """Backing away from the goal at 0.5 m/s until max_steps=6: -2 * 0.125 a step, 0.75 m travelled."""
    env = scene_env("R1H1", Scene(robots=[((0.0, 0.0), (0.0, 10.0), constant(0.0, -0.5))],
                                  humans=[((4.0, 0.0), still)]), max_steps=6)
    run(env, [{
        "status": "timed_out", "steps": 6, "travel_time": 1.5, "path_length": 0.75, "straight_distance": 10.0,
        "episode_return": -1.5, "intrusion_steps": 0, "min_human_distance": gap((0.0, -0.125), (4.0, 0.0)),
    }])


def test_intrusion_through_the_discomfort_distance() -> None:
    """East past a human 0.7 m off the path: within 0.25 m of it at x = 1.75, 2.0 and 2.25 only."""
    env = scene_env("R1H1", Scene(robots=[((0.0, 0.0), (4.0, 0.0), constant(1.0, 0.0))],
                                  humans=[((2.0, 0.7), still)]))
    side = gap((1.75, 0.0), (2.0, 0.7))  # 0.143 m, at x = 1.75 and 2.25; 0.260 m at x = 1.5: no intrusion
    run(env, [{
        "status": "reached_goal", "steps": 15, "travel_time": 3.75, "path_length": 3.75,
        "episode_return": 2.0 * 3.75 + 2 * discomfort(side) + discomfort(0.1),
        "intrusion_steps": 3, "min_human_distance": 0.1,
    }])


def test_intrusion_through_a_humans_predicted_path() -> None:
    """A human walks at the waiting robot and stops 0.3 m from it (never within the discomfort distance): its
    constant-velocity predictions cover the robot after steps 3 to 6; then the robot drives to its goal.

    The human is at y = 2.4 - 0.25 t after step t <= 6, its k-th prediction 0.25 k closer; the first one that
    overlaps the robot (closer than 0.6) is k = 5, 4, 3, 2 after steps 3, 4, 5, 6, and costs -20 / 2**(k + 1).
    """
    env = scene_env("R1H1", Scene(
        robots=[((0.0, 0.0), (2.0, 0.0), after(6, still, constant(1.0, 0.0)))],
        humans=[((0.0, 2.4), after(6, constant(0.0, -1.0), still))],
    ))
    run(env, [{
        # waits 6 steps, then 0.25 m a step until 0.25 m from the goal: 7 more
        "status": "reached_goal", "steps": 13, "travel_time": 3.25, "path_length": 1.75,
        "episode_return": 2.0 * 1.75 - 20.0 * (1 / 64 + 1 / 32 + 1 / 16 + 1 / 8),
        "intrusion_steps": 4, "min_human_distance": 0.3,
    }])


def test_human_free_episode_has_no_human_distance() -> None:
    env = scene_env("R1H0", Scene(robots=[((0.0, 0.0), (0.0, 1.5), constant(0.0, 1.0))]))
    run(env, [{"status": "reached_goal", "steps": 5, "path_length": 1.25, "episode_return": 2.5,
               "intrusion_steps": 0, "min_human_distance": None}])


MIXED = Scene(
    robots=[
        ((0.0, 0.0), (0.0, 1.0), constant(0.0, 1.0)),  # reaches its goal after 3 steps, then hovers there
        ((10.0, 0.0), (10.0, 10.0), constant(0.0, 1.0)),  # into the human 1.5 m ahead: collides after 4
        ((20.0, 0.0), (20.0, 5.0), still),  # waits until the time limit
    ],
    humans=[((10.0, 1.5), still)],
)
MIXED_EXPECTED = [
    {"status": "reached_goal", "steps": 3, "travel_time": 0.75, "path_length": 0.75, "straight_distance": 1.0,
     "episode_return": 1.5, "intrusion_steps": 0, "min_human_distance": gap((0.0, 0.75), (10.0, 1.5))},
    # gaps 0.65, 0.4, 0.15 (discomfort), -0.1 (collision)
    {"status": "collided", "steps": 4, "travel_time": 1.0, "path_length": 1.0, "straight_distance": 10.0,
     "episode_return": 2.0 * 0.75 + discomfort(0.15) - 20.0, "intrusion_steps": 2, "min_human_distance": -0.1},
    {"status": "timed_out", "steps": 12, "travel_time": 3.0, "path_length": 0.0, "straight_distance": 5.0,
     "episode_return": 0.0, "intrusion_steps": 0, "min_human_distance": gap((20.0, 0.0), (10.0, 1.5))},
]


def test_robots_finishing_at_different_steps() -> None:
    """Three robots end at steps 3, 4 and 12 with three outcomes; a finished robot's later steps (robot 0 keeps
    moving, the collided robot 1 drives on through the human) count for none of them."""
    env = scene_env("R3H1", MIXED, max_steps=12)
    run(env, MIXED_EXPECTED)
    assert len(env.frames) == 13 and not env.agents
    # robot 1 drove on after its collision: the episode's later steps are not in its outcome
    assert env.frames[-1][1][1] > 1.0


def test_evaluate_counts_the_scripted_episodes(monkeypatch: pytest.MonkeyPatch) -> None:
    """``evaluate`` (in this process) over two episodes of the mixed scene: the metrics of those outcomes."""
    monkeypatch.setattr(evaluation, "MultiCrowdNavEnv", lambda config: SceneEnv(config, MIXED))
    result = evaluate(lambda: ScriptedRobots(MIXED), "R3H1", n_episodes=2, seed=0, max_steps=12)
    assert [(o.episode, o.robot) for o in result.outcomes] == [(k, j) for k in range(2) for j in range(3)]
    for outcome in result.outcomes:
        check(outcome, MIXED_EXPECTED[outcome.robot])
    m = result.metrics
    assert m["success_rate"] == m["collision_rate"] == m["timeout_rate"] == pytest.approx(1 / 3)
    assert m["intrusion_ratio"] == pytest.approx(2 / (3 + 4 + 12))
    assert m["travel_time"] == pytest.approx((0.75 + 1.0 + 3.0) / 3)
    assert m["travel_length"] == pytest.approx(1.75 / 3)
    assert m["reward"] == pytest.approx((1.5 + 1.5 + discomfort(0.15) - 20.0) / 3)
    assert m["min_human_distance"] == pytest.approx(sum(e["min_human_distance"] for e in MIXED_EXPECTED) / 3)
    assert m["spl"] == pytest.approx(1 / 3)  # robot 0: 0.75 m travelled, 1 m straight: min(1, 1 / 0.75) = 1
    assert m["n_episodes"] == 2 and m["n_robots"] == 3


def test_evaluate_leaves_human_free_episodes_out_of_the_human_distance(monkeypatch: pytest.MonkeyPatch) -> None:
    scene = Scene(robots=[((0.0, 0.0), (0.0, 1.5), constant(0.0, 1.0)),
                          ((10.0, 0.0), (13.0, 0.0), constant(1.0, 0.0))])
    monkeypatch.setattr(evaluation, "MultiCrowdNavEnv", lambda config: SceneEnv(config, scene))
    result = evaluate(lambda: ScriptedRobots(scene), "R2H0", n_episodes=1, seed=0)
    assert [o.min_human_distance for o in result.outcomes] == [None, None]
    assert [o.steps for o in result.outcomes] == [5, 11]  # two robots finishing at different steps
    assert [o.episode_return for o in result.outcomes] == pytest.approx([2.5, 5.5])
    assert math.isnan(result.metrics["min_human_distance"])
    assert result.metrics["success_rate"] == 1.0 and result.metrics["reward"] == pytest.approx(4.0)
