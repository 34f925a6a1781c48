"""One observation contract: the declared layout, the columns the kernels write, the checked width, the adapters."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

import multicrowdnav
from multicrowdnav import adapters
from multicrowdnav.adapters import AdaptedObservations, add_obstacle_label, drop_obstacle_nodes, robots_as_humans
from multicrowdnav.batched import BatchedMultiCrowdNav
from multicrowdnav.observation import (
    LABELS_WITH_OBSTACLES,
    LABELS_WITHOUT_OBSTACLES,
    NodeColumns,
    ObservationLayout,
    build_batch_observations,
)

#: (scenario, declared obstacle label): a scene without obstacles, two with
SCENES = [("circle_crossing", False), ("doorway", True), ("random_obstacles", True)]


def _batch(env_id: str, scenario: str, n_steps: int = 4, seed: int = 3) -> tuple[ObservationLayout, dict]:
    """The env's declared layout and its observations (stacked on the robot axis) after a few goal-seeking steps."""
    env = multicrowdnav.parallel_env(env_id, scenario=scenario)
    observations, _ = env.reset(seed=seed)
    for _ in range(n_steps):
        layout = env.observation_layout
        observations, *_ = env.step({a: np.clip(observations[a]["ego"][layout.EGO_GOAL], -1, 1) for a in env.agents})
    return env.observation_layout, env.observation_batch[1]


def _check_rows(layout: ObservationLayout, batch: dict[str, np.ndarray]) -> None:
    """Every filled row has exactly one label of ``layout``, slot 0 is the robot, padding is zero."""
    nodes, filled = batch["nodes"], batch["node_mask"] > 0.5
    layout.check_nodes(nodes)
    np.testing.assert_array_equal(nodes[filled][:, layout.labels].sum(axis=1), 1.0)
    np.testing.assert_array_equal(nodes[:, 0, layout.label_robot], 1.0)
    np.testing.assert_array_equal(nodes[:, 0, layout.node_position(0)], 0.0)
    np.testing.assert_array_equal(nodes[~filled], 0.0)


# ------------------------------------------------------------------------------------------- the declared layout
@pytest.mark.parametrize(("scenario", "obstacles"), SCENES)
def test_the_declared_layout_is_what_the_env_emits(scenario: str, obstacles: bool) -> None:
    env = multicrowdnav.parallel_env("R3H5", scenario=scenario)
    layout = env.observation_layout
    assert layout == ObservationLayout.for_scene(1 + env.config.max_observed, env.config.n_predictions, obstacles)
    assert layout.label_names == (LABELS_WITH_OBSTACLES if obstacles else LABELS_WITHOUT_OBSTACLES)
    assert layout.space() == env.observation_space("robot_0")
    assert ObservationLayout.from_space(env.observation_space("robot_0")) == layout  # the checked width agrees
    layout, batch = _batch("R3H5", scenario)
    _check_rows(layout, batch)
    nodes, filled = batch["nodes"], batch["node_mask"] > 0.5
    assert (nodes[:, 1:, layout.label_robot] == 1.0).any() and (nodes[:, 1:, layout.label_human] == 1.0).any()
    if obstacles:
        wall = filled & (nodes[..., layout.label_obstacle] == 1.0)
        assert wall.any(), "each scene with obstacles should show some robot a wall point"
        for step in range(1, layout.n_predictions + 1):  # a wall point is static: its predictions are its position
            np.testing.assert_array_equal(nodes[wall][:, layout.node_position(step)],
                                          nodes[wall][:, layout.node_position(0)])


def test_a_scene_without_obstacles_can_declare_the_obstacle_label() -> None:
    config = multicrowdnav.make_config("R3H5", scenario="circle_crossing")
    plain, labelled = BatchedMultiCrowdNav(config, 2), BatchedMultiCrowdNav(config, 2, obstacle_layout=True)
    assert not plain.layout.has_obstacles and labelled.layout.label_names == LABELS_WITH_OBSTACLES
    assert labelled.observation_space == labelled.layout.space()
    obs_plain, _ = plain.reset(seeds=[1, 2])
    obs_labelled, _ = labelled.reset(seeds=[1, 2])
    _check_rows(labelled.layout, obs_labelled)
    np.testing.assert_array_equal(obs_labelled["nodes"][..., labelled.layout.label_obstacle], 0.0)
    # the label column appended is the only difference, bit for bit
    for key in obs_plain:
        np.testing.assert_array_equal(add_obstacle_label(obs_plain)[key], obs_labelled[key])


@pytest.mark.parametrize("obstacles", [False, True])
def test_the_kernels_write_the_columns_the_layout_names(obstacles: bool) -> None:
    """A hand scene: robot 0 at the origin, robot 1 and a human ahead of it, K = 2 predictions (and a wall point)."""
    position = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]])
    predictions = position[:, :, None, :] + np.array([0.1, 0.2])[None, None, :, None] * np.array([1.0, -1.0])
    sees = np.ones((1, 3, 3), dtype=bool)
    kwargs = {}
    if obstacles:
        kwargs = {"obstacle_points": np.array([[[[-3.0, 0.0]], [[0.0, 0.0]]]]),
                  "obstacle_count": np.array([[1, 0]], dtype=np.int64)}
    zeros = np.zeros((1, 3))
    obs, _ = build_batch_observations(position, zeros[..., None].repeat(2, -1), position, zeros, zeros + 0.3,
                                      zeros + 1.0, predictions, np.array([True, True, False]), sees, 2, 4, **kwargs)
    layout = ObservationLayout.for_scene(5, 2, obstacles)
    columns = layout.columns
    assert isinstance(columns, NodeColumns) and columns.label_stop == layout.node_size == obs["nodes"].shape[-1]
    assert (columns.is_obstacle == -1) is not obstacles
    row = obs["nodes"][0]  # robot 0's observation: itself, robot 1 (1 m), the human (2 m), the wall point (3 m)
    for slot, entity in ((0, 0), (1, 1), (2, 2)):
        np.testing.assert_array_equal(row[slot, layout.node_position(0)], position[0, entity].astype(np.float32))
        for step in (1, 2):
            np.testing.assert_array_equal(row[slot, layout.node_position(step)],
                                          predictions[0, entity, step - 1].astype(np.float32))
    np.testing.assert_array_equal(row[[0, 1], columns.is_robot], 1.0)
    assert row[2, columns.is_human] == 1.0 and row[2, columns.is_robot] == 0.0
    if obstacles:
        assert row[3, columns.is_obstacle] == 1.0 and row[:3, columns.is_obstacle].sum() == 0.0
        np.testing.assert_array_equal(row[3, layout.trajectory], np.tile([-3.0, 0.0], 3))


def test_the_columns_agree_with_the_slices() -> None:
    for k in range(5):
        for labels in ObservationLayout.LABEL_SETS:
            layout = ObservationLayout(4, k, labels)
            c = layout.columns
            assert layout.trajectory == slice(c.trajectory_start, c.trajectory_stop)
            assert layout.labels == slice(c.label_start, c.label_stop) and layout.n_labels == len(labels)
            assert [layout.label_column(name) for name in labels] == list(range(c.label_start, c.label_stop))
            assert (c.is_robot, c.is_human) == (layout.label_robot, layout.label_human)
            assert ObservationLayout.from_width(4, layout.node_size) == layout  # the checked width round trip
            assert ObservationLayout.from_width(4, layout.node_size, n_predictions=k) == layout
    assert ObservationLayout(2, 1, list(LABELS_WITH_OBSTACLES)).label_names == LABELS_WITH_OBSTACLES


# ------------------------------------------------------------------------------------------------ checked widths
@pytest.mark.parametrize("width", [0, 1, 2, 3, -4])
def test_from_width_rejects_a_width_no_layout_has(width: int) -> None:
    with pytest.raises(ValueError, match=rf"width={width} is not a node width; allowed: 2 \(K \+ 1\) \+ 2"):
        ObservationLayout.from_width(5, width)


def test_from_width_errors_name_the_width_and_what_is_allowed() -> None:
    with pytest.raises(ValueError, match="width=7.0 is not a node width; allowed: integers"):
        ObservationLayout.from_width(5, 7.0)
    # with the predictions declared, the labels left must be 2 or 3
    with pytest.raises(ValueError, match=r"width=9 is not a node width with n_predictions=4; allowed: 12 .* or 13"):
        ObservationLayout.from_width(5, 9, n_predictions=4)  # fits K = 3 with 3 labels, but K = 4 is declared
    with pytest.raises(ValueError, match=r"width=12 is not a node width with n_predictions=5; allowed: 14 .* or 15"):
        ObservationLayout.from_width(5, 12, n_predictions=5)
    bad = spaces.Dict({**ObservationLayout(3, 0).space().spaces, "nodes": spaces.Box(-1, 1, shape=(3, 2))})
    with pytest.raises(ValueError, match="is not a MultiCrowdNav observation: its nodes: width=2 is not a node width"):
        ObservationLayout.from_space(bad)


def test_the_layout_rejects_undeclared_labels_and_bad_sizes() -> None:
    for labels in [3, ("is_human", "is_robot"), ("is_robot",), ("is_robot", "is_human", "is_door")]:
        with pytest.raises(ValueError, match="label_names=.* is not allowed; allowed: "):
            ObservationLayout(3, 1, labels)
    with pytest.raises(ValueError, match="n_nodes=0 is not allowed"):
        ObservationLayout(0, 1)
    with pytest.raises(ValueError, match="n_predictions=-1 is not allowed"):
        ObservationLayout(3, -1)
    with pytest.raises(ValueError, match="no is_obstacle column"):
        _ = ObservationLayout(3, 1).label_obstacle
    with pytest.raises(ValueError, match=r"do not have the layout .*: the last two dimensions must be \(3, 7\)"):
        ObservationLayout(3, 1, LABELS_WITH_OBSTACLES).check_nodes(np.zeros((2, 3, 6)))


# ---------------------------------------------------------------------------------------------------- adapters
def test_the_adapters_moved_beside_the_observation_and_keep_their_old_names() -> None:
    from sb3_multisoc.evaluation import controllers

    for name in ("drop_obstacle_nodes", "add_obstacle_label", "robots_as_humans"):
        assert getattr(controllers, name) is getattr(adapters, name)


def test_drop_obstacle_nodes_is_the_identity_without_obstacles() -> None:
    layout, batch = _batch("R3H5", "circle_crossing")
    for out in (drop_obstacle_nodes(batch), drop_obstacle_nodes(batch, layout)):
        assert out.keys() == batch.keys() and all(out[key] is batch[key] for key in batch)
    assert all(add_obstacle_label(batch)[key] is batch[key] for key in ("ego", "node_mask", "visibility"))


def test_add_then_drop_the_obstacle_label_is_the_identity() -> None:
    _, batch = _batch("R4H6", "circle_crossing")
    labelled = add_obstacle_label(batch)
    layout = ObservationLayout.from_observation({"nodes": labelled["nodes"][0]})
    assert layout.has_obstacles and labelled["nodes"].dtype == batch["nodes"].dtype
    back = drop_obstacle_nodes(labelled, layout)
    for key in batch:
        assert back[key].dtype == batch[key].dtype
        np.testing.assert_array_equal(back[key], batch[key])
    assert all(add_obstacle_label(labelled)[key] is labelled[key] for key in labelled)  # already labelled


@pytest.mark.parametrize("scenario", ["doorway", "random_obstacles"])
def test_drop_obstacle_nodes_leaves_the_entities_in_the_layout_without(scenario: str) -> None:
    layout, batch = _batch("R3H5", scenario)
    out = drop_obstacle_nodes(batch, layout)
    plain = ObservationLayout.for_scene(layout.n_nodes, layout.n_predictions)
    _check_rows(plain, out)
    entities = (batch["node_mask"] > 0.5) & (batch["nodes"][..., layout.label_obstacle] < 0.5)
    np.testing.assert_array_equal(out["node_mask"].sum(axis=1), entities.sum(axis=1))
    for r in range(batch["nodes"].shape[0]):  # the same entity rows, in their order, without the obstacle column
        kept = batch["nodes"][r, entities[r]]
        np.testing.assert_array_equal(out["nodes"][r, : len(kept)], np.delete(kept, layout.label_obstacle, axis=1))
    np.testing.assert_array_equal(out["ego"], batch["ego"])


@pytest.mark.parametrize(("env_id", "scenario"), [("R4H6", "circle_crossing"), ("R3H5", "doorway")])
def test_robots_as_humans_moves_the_robot_label_to_human(env_id: str, scenario: str) -> None:
    layout, batch = _batch(env_id, scenario)
    before = batch["nodes"].copy()
    out = robots_as_humans(batch, layout)
    others = before[:, 1:]
    moved = others[..., layout.label_robot] == 1.0
    assert moved.any()
    assert (out["nodes"][:, 1:, layout.label_robot] == 0.0).all()
    np.testing.assert_array_equal(out["nodes"][:, 1:, layout.label_human], others[..., layout.label_human] + moved)
    np.testing.assert_array_equal(out["nodes"][:, 0], before[:, 0])  # the robot itself
    np.testing.assert_array_equal(out["nodes"][..., layout.trajectory], before[..., layout.trajectory])
    np.testing.assert_array_equal(batch["nodes"], before)  # the input is not written
    again = robots_as_humans(out, layout)  # idempotent
    np.testing.assert_array_equal(again["nodes"], out["nodes"])
    np.testing.assert_array_equal(robots_as_humans(batch)["nodes"], out["nodes"])  # the width gives the same layout
    with pytest.raises(ValueError, match="do not have the layout"):
        robots_as_humans(batch, ObservationLayout.for_scene(layout.n_nodes, layout.n_predictions + 1))


def test_the_wrapper_adapts_every_observation_and_its_space() -> None:
    raw = multicrowdnav.parallel_env("R3H5", scenario="doorway")
    env = AdaptedObservations(multicrowdnav.parallel_env("R3H5", scenario="doorway"), drop_obstacle_nodes)
    assert env.input_layout == raw.observation_layout and not env.layout.has_obstacles
    assert env.observation_space("robot_0") == env.layout.space()
    observations, _ = env.reset(seed=5)
    raw_observations, _ = raw.reset(seed=5)
    for _ in range(3):
        assert env.agents == raw.agents
        agents, batch = env.observation_batch
        expected = drop_obstacle_nodes(raw.observation_batch[1])
        for key in expected:
            np.testing.assert_array_equal(batch[key], expected[key])
            for i, agent in enumerate(agents):
                np.testing.assert_array_equal(observations[agent][key], expected[key][i])
                assert env.observation_space(agent)[key].contains(observations[agent][key])
        goal = raw.observation_layout.EGO_GOAL
        actions = {a: np.clip(raw_observations[a]["ego"][goal], -1, 1) for a in raw.agents}
        observations, *_ = env.step(actions)
        raw_observations, *_ = raw.step(actions)
    relabelled = AdaptedObservations(multicrowdnav.parallel_env("R4H6"), robots_as_humans)
    assert relabelled.layout == relabelled.input_layout  # a relabelling keeps the layout
    observations, _ = relabelled.reset(seed=1)
    assert all((obs["nodes"][1:, relabelled.layout.label_robot] == 0.0).all() for obs in observations.values())


def test_the_model_controller_names_a_layout_that_does_not_fit() -> None:
    from sb3_multisoc.evaluation.controllers import ModelController

    class Model:  # what ModelController reads of a model before predicting
        policy = object()
        observation_space = ObservationLayout(21, 5).space()

    controller = ModelController(Model())
    assert controller.model_layout == ObservationLayout(21, 5) and controller.model_obstacles is False
    _, batch = _batch("R3H5", "circle_crossing")  # K = 5: adapted as it is
    assert controller._adapt(batch) is batch
    config = multicrowdnav.make_config("R3H5", scenario="circle_crossing", n_predictions=4)
    other, _ = BatchedMultiCrowdNav(config, 1).reset(seeds=[0])
    with pytest.raises(ValueError, match="do not fit the layout of the model.*width=12 is not a node width"):
        controller._adapt(other)
