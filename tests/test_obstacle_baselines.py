"""Baselines among obstacles: the classical robots on the scene's map, shipped models adapted to obstacle scenes."""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from multicrowdnav import MultiCrowdNavEnv, make_config
from multicrowdnav.observation import ObservationLayout, observation_space
from multicrowdnav.scenarios import make_scenario
from sb3_multisoc.baselines.classical import ORCARobotController, SocialForceRobotController, scene_obstacles
from sb3_multisoc.evaluation import evaluate, start_episode
from sb3_multisoc.evaluation.controllers import (
    ModelController,
    add_obstacle_label,
    drop_obstacle_nodes,
    make_controller_factory,
)

# ---------------------------------------------------------------------------------------- classical robots


def test_configure_takes_the_scene_map() -> None:
    config = make_config("R3H10", scenario="doorway", mode="episode")
    controller = ORCARobotController()
    assert controller.obstacles is None  # no map before configure
    controller.configure(config)
    assert controller.obstacles is not None
    assert controller.obstacles.shapes == make_scenario(config).obstacles.shapes
    again = SocialForceRobotController()
    again.configure(make_config("R3H10", scenario="doorway", mode="episode"))
    assert again.obstacles is controller.obstacles  # cached per (equal) config: RVO2's preprocessing is reused
    # extra obstacles count too; a scene without any has no map; obstacle_map=False keeps the observed points
    extra = make_config("R3H10", mode="episode", obstacles=[{"center": [0.0, 0.0], "radius": 1.0}])
    assert len(scene_obstacles(extra)) == 1
    controller.configure(make_config("R3H10", mode="episode"))
    assert controller.obstacles is None
    points = ORCARobotController(obstacle_map=False)
    points.configure(config)
    assert points.obstacles is None


def _wall_clearance(controller: Any, scenario: str, seeds: range, **overrides: Any) -> tuple[float, list[str]]:
    """Smallest surface clearance of any robot from the walls over episodes, and the robots' collisions."""
    env = MultiCrowdNavEnv("R3H10", scenario=scenario, mode="episode", **overrides)
    walls = env.engine.batch.obstacles
    clearance, collisions = np.inf, []
    for seed in seeds:
        observations, _ = env.reset(seed=seed)
        start_episode(controller, env)
        while env.agents:
            live = list(env.agents)
            observations, _, terminations, truncations, infos = env.step(
                controller.act({agent: observations[agent] for agent in live})
            )
            for agent in live:
                j = env.robot_index(agent)
                gap = walls.clearance(env.world.position[j : j + 1])[0] - env.world.radius[j]
                clearance = min(clearance, float(gap))
                if terminations[agent] and infos[agent]["status"] == "collided":
                    collisions.append(infos[agent]["collision"])
    return clearance, collisions


@pytest.mark.parametrize("responsibility", [0.5, 1.0])
def test_orca_robot_keeps_its_clearance_from_the_walls(responsibility: float) -> None:
    controller = ORCARobotController(responsibility=responsibility)
    clearance, collisions = _wall_clearance(controller, "doorway", range(1000, 1006))
    # RVO2's obstacle lines keep the robot's ORCA radius (its own plus safety_space) off every wall
    assert clearance >= controller.safety_space - 1e-3
    assert "obstacle" not in collisions


def test_social_force_robot_does_not_touch_the_walls() -> None:
    clearance, collisions = _wall_clearance(SocialForceRobotController(), "doorway", range(1000, 1006))
    assert clearance > 0.0
    assert "obstacle" not in collisions


def test_without_the_map_the_robot_plans_with_the_observed_points() -> None:
    with_map = ORCARobotController()
    points = ORCARobotController(obstacle_map=False)
    env = MultiCrowdNavEnv("R3H10", scenario="corridor", mode="episode")
    observations, _ = env.reset(seed=1000)
    for controller in (with_map, points):
        start_episode(controller, env)
    # the observations hold obstacle nodes; with the map they are left out, so the two plans differ somewhere
    for _ in range(20):
        a, b = with_map.act(observations), points.act(observations)
        if any(not np.array_equal(a[k], b[k]) for k in a):
            break
        observations, *_ = env.step(a)
    else:
        pytest.fail("the map made no difference in 20 steps of a corridor")


#: (status initial, steps, path length) of each robot of ``evaluate(controller, "R3H5", n_episodes=4, seed=1000,
#: human={"policy": "orca"})``, recorded with the controllers as they were before they used obstacle maps
_BEFORE_MAPS = {
    "orca": [("r", 27, 6.75), ("r", 41, 10.25), ("c", 32, 6.0769), ("c", 22, 4.5534), ("r", 39, 9.5158),
             ("r", 54, 13.4897), ("r", 24, 6.0), ("r", 31, 7.6462), ("r", 85, 16.8278), ("r", 34, 8.5),
             ("r", 29, 7.25), ("r", 64, 15.9222)],
    "orca-full": [("r", 27, 6.75), ("r", 41, 10.25), ("r", 45, 11.2188), ("c", 22, 4.5648), ("r", 38, 9.2842),
                  ("r", 54, 13.4909), ("r", 24, 6.0), ("r", 31, 7.6855), ("r", 85, 16.7456), ("r", 34, 8.5),
                  ("r", 29, 7.25), ("r", 63, 15.72)],
    "sf": [("r", 43, 8.6775), ("r", 70, 14.3365), ("c", 27, 6.0713), ("c", 86, 14.2055), ("r", 49, 9.5924),
           ("r", 58, 14.039), ("r", 30, 6.4999), ("c", 19, 3.2707), ("r", 142, 24.3537), ("r", 71, 12.2869),
           ("r", 42, 8.3355), ("r", 78, 16.6005)],
}


@pytest.mark.parametrize("name", sorted(_BEFORE_MAPS))
def test_obstacle_free_episodes_are_unchanged(name: str) -> None:
    result = evaluate(make_controller_factory(name), "R3H5", n_episodes=4, seed=1000, human={"policy": "orca"})
    got = [(o.status[0], o.steps, o.path_length) for o in result.outcomes]
    assert [g[:2] for g in got] == [e[:2] for e in _BEFORE_MAPS[name]]
    np.testing.assert_allclose([g[2] for g in got], [e[2] for e in _BEFORE_MAPS[name]], atol=1e-3)


# ---------------------------------------------------------------------------------------- observation adapters


def _hand_batch() -> dict[str, np.ndarray]:
    """One robot, K = 1, five slots: robot, wall point, human, wall point, robot (nearest first)."""
    layout = ObservationLayout.for_scene(n_nodes=5, n_predictions=1, obstacles=True)
    nodes = np.zeros((1, 5, layout.node_size), dtype=np.float32)
    kinds = [layout.label_robot, layout.label_obstacle, layout.label_human, layout.label_obstacle, layout.label_robot]
    for s, label in enumerate(kinds):
        nodes[0, s, layout.trajectory] = [s, -s, s + 0.5, -s - 0.5]
        nodes[0, s, label] = 1.0
    visibility = np.eye(5, dtype=np.float32)[None].copy()
    visibility[0, 0, :] = 1.0  # the robot sees every node
    visibility[0, 2, 4] = visibility[0, 4, 2] = visibility[0, 4, 0] = 1.0
    return {"ego": np.arange(9, dtype=np.float32)[None], "nodes": nodes, "node_mask": np.ones((1, 5), np.float32),
            "visibility": visibility}


def test_drop_obstacle_nodes_repacks_the_slots() -> None:
    batch = _hand_batch()
    out = drop_obstacle_nodes(batch)
    layout = ObservationLayout(n_nodes=5, n_predictions=1)
    assert out["nodes"].shape == (1, 5, layout.node_size) and out["nodes"].dtype == np.float32
    kept = [0, 2, 4]  # robot, human, robot, in their order
    np.testing.assert_array_equal(out["nodes"][0, :3, layout.trajectory], batch["nodes"][0, kept, 0:4])
    np.testing.assert_array_equal(out["nodes"][0, :3, layout.labels], [[1, 0], [0, 1], [1, 0]])
    np.testing.assert_array_equal(out["nodes"][0, 3:], 0.0)
    np.testing.assert_array_equal(out["node_mask"], [[1, 1, 1, 0, 0]])
    expected = np.zeros((5, 5))
    expected[:3, :3] = batch["visibility"][0][np.ix_(kept, kept)]
    np.testing.assert_array_equal(out["visibility"][0], expected)
    np.testing.assert_array_equal(out["ego"], batch["ego"])
    # and back: an all-zero is_obstacle column, nothing else changed
    back = add_obstacle_label(out)
    np.testing.assert_array_equal(back["nodes"][..., :-1], out["nodes"])
    np.testing.assert_array_equal(back["nodes"][..., -1], 0.0)
    assert drop_obstacle_nodes(out)["nodes"] is out["nodes"]  # a 2-label batch goes as it is


def test_drop_obstacle_nodes_on_doorway_observations() -> None:
    env = MultiCrowdNavEnv("R3H10", scenario="doorway")
    observations, _ = env.reset(seed=4)
    for _ in range(5):
        observations, *_ = env.step({a: np.zeros(2) for a in env.agents})
    agents = sorted(observations)
    batch = {key: np.stack([observations[a][key] for a in agents]) for key in observations[agents[0]]}
    layout = ObservationLayout.from_observation(observations[agents[0]])
    assert layout.has_obstacles and (batch["nodes"][:, :, layout.label_obstacle] > 0).any()
    out = drop_obstacle_nodes(batch)
    assert out["nodes"].shape[-1] == layout.node_size - 1
    for r in range(len(agents)):
        rows = np.flatnonzero((batch["node_mask"][r] > 0) & (batch["nodes"][r, :, layout.label_obstacle] == 0))
        n = len(rows)
        assert out["node_mask"][r].sum() == n and (out["node_mask"][r, :n] == 1).all()
        np.testing.assert_array_equal(out["nodes"][r, :n], batch["nodes"][r, rows, :-1])
        np.testing.assert_array_equal(out["visibility"][r, :n, :n], batch["visibility"][r][np.ix_(rows, rows)])
        assert not out["nodes"][r, n:].any() and not out["visibility"][r, n:].any()
        assert not out["visibility"][r, :, n:].any()
        distance = np.linalg.norm(out["nodes"][r, 1:n, 0:2], axis=1)
        assert (np.diff(distance) >= -1e-6).all()  # still nearest first


class _RecordingModel:
    """A stand-in for an SB3 model: its observation space, and the batches it was given."""

    def __init__(self, obstacles: bool) -> None:
        config = make_config("R2H5")
        self.observation_space = observation_space(config.max_observed, config.n_predictions, obstacles=obstacles)
        self.policy = object()  # not recurrent
        self.batches: list[dict[str, np.ndarray]] = []

    def predict(self, batch: dict[str, np.ndarray], deterministic: bool = True) -> tuple[np.ndarray, None]:
        self.batches.append(batch)
        return np.zeros((len(batch["ego"]), 2), dtype=np.float32), None


def _run_steps(controller: ModelController, scenario: str | None, n_steps: int = 3) -> None:
    env = MultiCrowdNavEnv("R2H5", mode="episode", **({} if scenario is None else {"scenario": scenario}))
    observations, _ = env.reset(seed=0)
    start_episode(controller, env)
    for _ in range(n_steps):
        observations, *_ = env.step(controller.act({a: observations[a] for a in env.agents}))


@pytest.mark.parametrize("scenario", ["doorway", "corridor"])
def test_model_without_obstacles_gets_them_dropped_and_warns_once(scenario: str) -> None:
    model = _RecordingModel(obstacles=False)
    controller = ModelController(model)
    with pytest.warns(UserWarning, match="trained without obstacles and does not see them") as caught:
        _run_steps(controller, scenario)
    assert len([w for w in caught if "trained without obstacles" in str(w.message)]) == 1
    for batch in model.batches:
        for key, space in model.observation_space.spaces.items():
            assert batch[key].shape[1:] == space.shape
        labels = ObservationLayout.from_space(model.observation_space).labels
        assert batch["nodes"][:, :, labels].sum(axis=2).max() <= 1.0


@pytest.mark.parametrize(("model_obstacles", "scenario"), [(True, "doorway"), (True, None), (False, None)])
def test_other_models_get_no_warning(model_obstacles: bool, scenario: str | None) -> None:
    model = _RecordingModel(obstacles=model_obstacles)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _run_steps(ModelController(model), scenario)
    width = model.observation_space["nodes"].shape[1]
    assert all(batch["nodes"].shape[2] == width for batch in model.batches)
    if model_obstacles and scenario is not None:  # a model trained with obstacles takes them as they are
        assert any(batch["nodes"][:, :, -1].any() for batch in model.batches)
    if model_obstacles and scenario is None:
        assert not any(batch["nodes"][:, :, -1].any() for batch in model.batches)


@pytest.mark.parametrize("name", ["multisoc_r1h20", "multisoc_r5h20"])
def test_shipped_models_run_in_a_doorway(name: str) -> None:
    factory: Callable[[], Any] = make_controller_factory(name)
    assert not ObservationLayout.from_space(factory().model.observation_space).has_obstacles
    with pytest.warns(UserWarning, match="trained without obstacles"):
        result = evaluate(factory, "R2H5", n_episodes=1, seed=1000, scenario="doorway")
    assert len(result.outcomes) == 2


def test_builtin_factories_are_the_classical_controllers() -> None:
    assert make_controller_factory("orca") is ORCARobotController
    full = make_controller_factory("orca-full")
    assert isinstance(full, functools.partial) and full().responsibility == 1.0 and full().obstacle_map
