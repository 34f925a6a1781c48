"""The batched evaluation (``evaluate(..., batch_size=B)``, the default) against the per-episode path
(``batch_size=1``).

Episode ``k`` is reset with ``seed + k`` on whichever copy of the batched engine takes it, so the built-in
controllers give the per-episode path's outcomes bit for bit, whatever the batch size and worker count. A model's
batched forward pass differs from the one-episode forward by float rounding only (about 1e-7 relative in the
actions), so its episodes are the same up to rare divergences.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence

import numpy as np
import pytest

from multicrowdnav import make_config
from multicrowdnav.config import SceneDistribution, SceneSpec
from multicrowdnav.distribution import draw_scene
from sb3_multisoc.baselines.classical import ORCARobotController
from sb3_multisoc.evaluation import RobotOutcome, evaluate, run_batched, supports_batch
from sb3_multisoc.evaluation.controllers import BUILTIN_CONTROLLERS, GoalSeekingController, make_controller_factory
from sb3_multisoc.evaluation.shield import ShieldedController, shielded

DOORWAY = {"scenario": "doorway"}
WAYPOINTS = {"scenario": "doorway", "robot": {"waypoints": True}}


def both_paths(factory, env_id: str, n_episodes: int, batch_size: int, seed: int = 100, **overrides):
    old = evaluate(factory, env_id, n_episodes=n_episodes, seed=seed, batch_size=1, **overrides)
    new = evaluate(factory, env_id, n_episodes=n_episodes, seed=seed, batch_size=batch_size, **overrides)
    return old, new


def finishing_steps(outcomes: Sequence[RobotOutcome]) -> set[int]:
    """Episodes whose robots did not all end at the same step."""
    steps: dict[int, set[int]] = {}
    for o in outcomes:
        steps.setdefault(o.episode, set()).add(o.steps)
    return {k for k, s in steps.items() if len(s) > 1}


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("goal", {}),
        ("orca", {}),
        ("orca-full", {}),
        ("sf", {}),
        ("orca-full", DOORWAY),
        ("sf", DOORWAY),
        ("goal", WAYPOINTS),
        ("orca-full", WAYPOINTS),
        ("orca", {"robot": {"kinematics": "unicycle"}}),
    ],
)
def test_builtin_controllers_are_bit_identical(name: str, overrides: dict) -> None:
    """7 episodes 3 at a time (the last batch short), R3H10: the same outcomes and metrics, bit for bit."""
    old, new = both_paths(BUILTIN_CONTROLLERS[name], "R3H10", n_episodes=7, batch_size=3, **overrides)
    assert new.outcomes == old.outcomes
    assert new.metrics == old.metrics
    assert [(o.episode, o.robot) for o in new.outcomes] == [(k, j) for k in range(7) for j in range(3)]
    if not overrides:
        assert finishing_steps(old.outcomes), "no episode whose robots finish at different steps"


def test_shielded_builtin_controller_is_bit_identical() -> None:
    factory = functools.partial(shielded, GoalSeekingController, responsibility=0.5)
    old, new = both_paths(factory, "R3H10", n_episodes=5, batch_size=2)
    assert new.outcomes == old.outcomes and new.metrics == old.metrics


def test_results_do_not_depend_on_batch_size() -> None:
    base = evaluate(BUILTIN_CONTROLLERS["orca"], "R3H5", n_episodes=10, seed=7, batch_size=1)
    for batch_size in (2, 4, 64):
        result = evaluate(BUILTIN_CONTROLLERS["orca"], "R3H5", n_episodes=10, seed=7, batch_size=batch_size)
        assert result.outcomes == base.outcomes and result.metrics == base.metrics


def test_results_do_not_depend_on_workers() -> None:
    base = evaluate(BUILTIN_CONTROLLERS["orca"], "R3H5", n_episodes=10, seed=7, batch_size=1)
    result = evaluate(BUILTIN_CONTROLLERS["orca"], "R3H5", n_episodes=10, seed=7, batch_size=3, n_workers=2)
    assert result.outcomes == base.outcomes and result.metrics == base.metrics


def test_scene_distribution_matches_the_per_episode_path() -> None:
    """A distribution config: episodes grouped by their drawn scene (shared by several episodes here), each group
    batched on its own engine; the outcomes are the per-episode path's."""
    dist = SceneDistribution(scenes=(
        SceneSpec(scenario="circle_crossing", n_humans=(2, 3), human_policies=("orca", "sf")),
        SceneSpec(scenario="doorway", n_humans=(0, 1)),
        SceneSpec(scenario="multi_robot", n_humans=(0, 0)),
    ))
    config = make_config("R2H3", scenes=dist, max_steps=60)
    n_episodes = 12
    scenes = [draw_scene(config.replace(mode="episode"), seed=50 + k) for k in range(n_episodes)]
    assert len(set(scenes)) < n_episodes and len({s.n_humans for s in scenes}) > 1
    for name in ("orca-full", "goal"):
        old = evaluate(BUILTIN_CONTROLLERS[name], config, n_episodes=n_episodes, seed=50, batch_size=1)
        new = evaluate(BUILTIN_CONTROLLERS[name], config, n_episodes=n_episodes, seed=50, batch_size=4)
        assert new.outcomes == old.outcomes and new.metrics == old.metrics


def test_shipped_model_gives_the_same_episodes_up_to_rounding() -> None:
    """multisoc_r1h20 on 20 R1H20 episodes, 8 at a time (slots reused, recurrent state reset per episode).

    The batched forward pass rounds differently (about 1e-7 relative in the actions), so a trajectory moves by
    micrometres: an episode keeps its status and step count unless a decision is on a knife's edge. Tolerances:
    at least 18 of 20 statuses equal (on 1000 episodes the two paths differ in a few, docs/benchmarks.md); where
    status and steps agree, path lengths within 1 mm and returns within 0.01 (differences seen: below 1e-4).
    """
    factory = make_controller_factory("multisoc_r1h20")
    old, new = both_paths(factory, "R1H20", n_episodes=20, batch_size=8, seed=1000)
    pairs = list(zip(old.outcomes, new.outcomes, strict=True))
    assert [(o.episode, o.robot) for o, _ in pairs] == [(n.episode, n.robot) for _, n in pairs]
    same = [(o, n) for o, n in pairs if o.status == n.status and o.steps == n.steps]
    assert len(same) >= 18
    for o, n in same:
        assert n.path_length == pytest.approx(o.path_length, abs=1e-3)
        assert n.episode_return == pytest.approx(o.episode_return, abs=1e-2)
        assert abs(n.intrusion_steps - o.intrusion_steps) <= 1
    for key in ("success_rate", "collision_rate", "timeout_rate"):
        assert abs(new.metrics[key] - old.metrics[key]) <= 2 / 20 + 1e-12


class PlainORCA:
    """A controller without ``act_batch`` (the protocol's two methods and ``configure``)."""

    def __init__(self) -> None:
        self.inner = ORCARobotController()
        self.calls = 0

    def configure(self, config) -> None:
        self.inner.configure(config)

    def reset(self, agents: Sequence[str]) -> None:
        self.inner.reset(agents)

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return self.inner.act(observations)


def test_controllers_without_act_batch_run_the_per_episode_path() -> None:
    assert not supports_batch(PlainORCA())
    assert not supports_batch(ShieldedController(PlainORCA()))
    assert supports_batch(ShieldedController(GoalSeekingController()))
    # every built-in controller is batched, but the oracle: it plans from the simulator's own episode (attach)
    assert all(supports_batch(make()) for name, make in BUILTIN_CONTROLLERS.items() if name != "oracle")
    assert not supports_batch(BUILTIN_CONTROLLERS["oracle"]())
    plain = evaluate(PlainORCA, "R3H5", n_episodes=4, seed=3)
    builtin = evaluate(BUILTIN_CONTROLLERS["orca"], "R3H5", n_episodes=4, seed=3)
    assert plain.outcomes == builtin.outcomes


def test_run_batched_reports_every_episode_and_checks_its_arguments() -> None:
    config = make_config("R2H3", mode="episode")
    reports: list[tuple[int, int]] = []
    outcomes = run_batched(GoalSeekingController(), config, [4, 1, 2], seed=10, batch_size=2,
                           report=lambda s, n: reports.append((s, n)))
    assert [(o.episode, o.robot) for o in outcomes] == [(k, j) for k in (1, 2, 4) for j in range(2)]
    assert len(reports) == 3 and all(n == 2 for _, n in reports)
    assert sum(s for s, _ in reports) == sum(o.status == "reached_goal" for o in outcomes)
    with pytest.raises(ValueError, match="batch_size"):
        evaluate(GoalSeekingController, "R2H3", n_episodes=2, batch_size=0)
    with pytest.raises(ValueError, match="mode='episode'"):
        run_batched(GoalSeekingController(), make_config("R2H3", mode="respawn"), [0], seed=0)
    with pytest.raises(ValueError, match="act_batch"):
        run_batched(PlainORCA(), config, [0], seed=0)


class NaNRobots(GoalSeekingController):
    def act_batch(self, observations, rows, episode_starts):
        return np.full((len(rows), 2), np.nan, dtype=np.float32)


def test_bad_batched_actions_name_the_robot() -> None:
    with pytest.raises(ValueError, match="robot_0 in episode 0 .* finite"):
        evaluate(NaNRobots, "R2H3", n_episodes=2, seed=0)


#: compared bit for bit (or against a committed fixture): rerun under other CPU kernels by .ci/run
pytestmark = pytest.mark.exact
