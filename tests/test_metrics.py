"""Metric definitions on hand-made episodes with known answers, and protocol reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_multisoc.evaluation import RobotOutcome, compute_metrics, evaluate
from sb3_multisoc.evaluation.controllers import GoalSeekingController


def outcome(episode, robot, status, steps, length, straight, intrusions=0, min_human=1.0, ret=0.0):
    return RobotOutcome(episode=episode, robot=robot, status=status, steps=steps, travel_time=steps * 0.25,
                        path_length=length, straight_distance=straight, intrusion_steps=intrusions,
                        min_human_distance=min_human, episode_return=ret)


def test_hand_made_episodes() -> None:
    outcomes = [
        # episode 0: one success (straight path), one collision
        outcome(0, 0, "reached_goal", steps=40, length=10.0, straight=10.0, intrusions=4, min_human=0.5, ret=20.0),
        outcome(0, 1, "collided", steps=10, length=2.0, straight=8.0, intrusions=6, min_human=-0.1, ret=-20.0),
        # episode 1: a detour success and a timeout
        outcome(1, 0, "reached_goal", steps=60, length=12.0, straight=6.0, intrusions=0, min_human=1.5, ret=10.0),
        outcome(1, 1, "timed_out", steps=150, length=1.0, straight=9.0, intrusions=15, min_human=2.0, ret=-2.0),
    ]
    m = compute_metrics(outcomes)
    assert m["success_rate"] == 0.5 and m["collision_rate"] == 0.25 and m["timeout_rate"] == 0.25
    # per episode: (4 + 6) / (40 + 10) = 0.2 and 15 / 210; mean of the two
    assert m["intrusion_ratio"] == pytest.approx((0.2 + 15 / 210) / 2)
    assert m["travel_time"] == pytest.approx((10 + 2.5 + 15 + 37.5) / 4)
    assert m["travel_length"] == pytest.approx((10 + 2 + 12 + 1) / 4)
    assert m["reward"] == pytest.approx(2.0)
    assert m["min_human_distance"] == pytest.approx((0.5 - 0.1 + 1.5 + 2.0) / 4)
    assert m["spl"] == pytest.approx((1.0 + 0 + 0.5 + 0) / 4)
    assert m["n_episodes"] == 2 and m["n_robots"] == 2


def test_no_humans_gives_nan_min_distance_and_empty_is_an_error() -> None:
    m = compute_metrics([outcome(0, 0, "reached_goal", 10, 3.0, 3.0, min_human=None)])
    assert math.isnan(m["min_human_distance"]) and m["success_rate"] == 1.0
    with pytest.raises(ValueError, match="at least one"):
        compute_metrics([])


def test_protocol_counts_and_reproducibility() -> None:
    first = evaluate(GoalSeekingController, "R3H10", n_episodes=6, seed=1000)
    again = evaluate(GoalSeekingController, "R3H10", n_episodes=6, seed=1000)
    parallel = evaluate(GoalSeekingController, "R3H10", n_episodes=6, seed=1000, n_workers=2)
    other = evaluate(GoalSeekingController, "R3H10", n_episodes=6, seed=2000)
    assert len(first.outcomes) == 18
    assert first.metrics == again.metrics == parallel.metrics
    assert first.outcomes == parallel.outcomes
    assert first.metrics != other.metrics
    status = [o.status for o in first.outcomes]
    assert first.metrics["success_rate"] == status.count("reached_goal") / 18
    assert first.metrics["collision_rate"] == status.count("collided") / 18
    assert first.metrics["timeout_rate"] == status.count("timed_out") / 18
    assert 0.0 < first.metrics["collision_rate"] < first.metrics["success_rate"]  # straight driving in a crowd
    for o in first.outcomes:
        assert o.status in ("reached_goal", "collided", "timed_out")
        assert 0 <= o.intrusion_steps <= o.steps
        if o.status == "reached_goal":  # straight-line driving: path length is about the start-goal distance
            assert o.path_length == pytest.approx(o.straight_distance, abs=0.3)


def test_goal_controller_succeeds_without_obstacles() -> None:
    result = evaluate(GoalSeekingController, "R1H0", n_episodes=5, seed=0)
    assert result.metrics["success_rate"] == 1.0
    assert result.metrics["spl"] == pytest.approx(1.0, abs=0.05)
    assert np.isnan(result.metrics["min_human_distance"])


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="n_episodes"):
        evaluate(GoalSeekingController, "R1H0", n_episodes=0)
    with pytest.raises(ValueError, match="n_workers"):
        evaluate(GoalSeekingController, "R1H0", n_episodes=1, n_workers=0)


def test_progress_bar_changes_nothing_and_counts_every_episode(capsys) -> None:
    """The progress bar (stderr) sees every episode, in one process or two, and the results stay the same."""
    from sb3_multisoc.evaluation import EvaluationProgress, evaluate
    from sb3_multisoc.evaluation.controllers import GoalSeekingController

    seen: list[EvaluationProgress] = []
    original = EvaluationProgress.__exit__

    def record(self, *exc):
        seen.append(self)
        return original(self, *exc)

    EvaluationProgress.__exit__ = record
    try:
        plain = evaluate(GoalSeekingController, "R2H3", n_episodes=4, seed=5, max_steps=30)
        one = evaluate(GoalSeekingController, "R2H3", n_episodes=4, seed=5, max_steps=30, progress=True)
        two = evaluate(GoalSeekingController, "R2H3", n_episodes=4, seed=5, max_steps=30, progress=True, n_workers=2)
    finally:
        EvaluationProgress.__exit__ = original
    assert plain.metrics == one.metrics == two.metrics
    assert [bar.n_robots for bar in seen] == [8, 8]
    assert all(bar.n_success == round(plain.metrics["success_rate"] * 8) for bar in seen)
    assert capsys.readouterr().out == ""  # never on stdout
