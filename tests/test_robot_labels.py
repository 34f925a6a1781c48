"""Other robots seen as humans (``robots_as_humans``): the relabelling, the controller, the CLI and the grid."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from multicrowdnav import MultiCrowdNavEnv
from multicrowdnav.observation import ObservationLayout
from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import ModelController, make_controller_factory, robots_as_humans
from sb3_multisoc.evaluation.reporting import run_grid

DEMO = Path(__file__).parents[1] / "sb3_multisoc" / "pretrained" / "demo.zip"


def observation_batch(env_id: str, n_steps: int = 3, **kwargs) -> dict[str, np.ndarray]:
    """Observations of every robot after a few straight-to-goal steps, stacked on a robot axis."""
    env = MultiCrowdNavEnv(env_id, **kwargs)
    observations, _ = env.reset(seed=7)
    for _ in range(n_steps):
        observations, *_ = env.step({a: np.clip(observations[a]["ego"][4:6], -1, 1) for a in env.agents})
    return {key: np.stack([observations[a][key] for a in env.agents]) for key in observations[env.agents[0]]}


@pytest.mark.parametrize(("env_id", "kwargs"), [("R4H6", {}), ("R3H6", {"scenario": "doorway"})])
def test_other_robots_get_the_human_label_and_nothing_else_changes(env_id: str, kwargs: dict) -> None:
    batch = observation_batch(env_id, **kwargs)
    layout = ObservationLayout.from_width(batch["nodes"].shape[1], batch["nodes"].shape[2])
    nodes = batch["nodes"]
    other_robots = nodes[:, 1:, layout.label_robot] > 0.5
    assert other_robots.any(), "the scene should show each robot some other robot"
    out = robots_as_humans(batch)
    new = out["nodes"]
    assert not (new[:, 1:, layout.label_robot] > 0.5).any()
    assert (new[:, 1:, layout.label_human][other_robots] == 1.0).all()
    np.testing.assert_array_equal(new[:, 0], nodes[:, 0])  # the robot itself keeps its label
    changed = np.zeros(new.shape, dtype=bool)
    changed[:, 1:, layout.label_robot] = other_robots
    changed[:, 1:, layout.label_human] = other_robots
    np.testing.assert_array_equal(new[~changed], nodes[~changed])  # positions, humans, obstacles, padding
    for key in ("ego", "node_mask", "visibility"):
        np.testing.assert_array_equal(out[key], batch[key])
    assert batch["nodes"] is nodes and (nodes[:, 1:, layout.label_robot] > 0.5).any()  # the input is not modified


def test_the_option_changes_nothing_without_other_robots() -> None:
    with_option = evaluate(make_controller_factory(str(DEMO), robots_as_humans=True), "R1H5", n_episodes=4, seed=3)
    without = evaluate(make_controller_factory(str(DEMO)), "R1H5", n_episodes=4, seed=3)
    assert with_option.metrics == without.metrics


def test_the_controller_relabels_before_the_model() -> None:
    batch = observation_batch("R4H6")
    controller = ModelController.from_path(DEMO, robots_as_humans=True)
    adapted = controller._adapt(dict(batch))
    np.testing.assert_array_equal(adapted["nodes"], robots_as_humans(batch)["nodes"])
    np.testing.assert_array_equal(ModelController.from_path(DEMO)._adapt(dict(batch))["nodes"], batch["nodes"])


def test_bad_options_are_named() -> None:
    with pytest.raises(ValueError, match="built-in controller 'orca-full'"):
        make_controller_factory("orca-full", robots_as_humans=True)
    with pytest.raises(ValueError, match="robots_as_humans='yes' must be True or False"):
        make_controller_factory(str(DEMO), robots_as_humans="yes")


def test_grid_entries_take_the_option(tmp_path: Path) -> None:
    grid = tmp_path / "grid.yml"
    grid.write_text(yaml.safe_dump({
        "episodes": 2, "models": {"plain": str(DEMO), "relabelled": {"model": str(DEMO), "robots_as_humans": True}},
        "conditions": {"R1H3": {"robots": 1, "humans": 3}}}))
    table = run_grid(grid)
    rows = [line.split("|")[3:] for line in table.splitlines() if line.startswith("| R1H3")]
    assert len(rows) == 2 and rows[0] == rows[1]  # one robot: the same episodes either way
    for entry, words in (({"model": str(DEMO), "robot_as_humans": True}, ["'relabelled'", "robot_as_humans"]),
                         ({"robots_as_humans": True}, ["needs the key 'model'"]),
                         ({"model": str(DEMO), "robots_as_humans": "yes"}, ["robots_as_humans='yes'"])):
        grid.write_text(yaml.safe_dump({"episodes": 1, "models": {"relabelled": entry},
                                        "conditions": {"R1H3": {"robots": 1, "humans": 3}}}))
        with pytest.raises(ValueError) as error:
            run_grid(grid)
        assert all(word in str(error.value) for word in words), str(error.value)


@pytest.mark.slow
def test_cli_flag_writes_its_own_files(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "sb3_multisoc", "evaluate", str(DEMO), "--robots", "2", "--humans", "3",
         "--episodes", "2", "--robots-as-humans", "--out-dir", str(tmp_path)],
        capture_output=True, text=True, cwd=tmp_path, check=True)
    assert "Success" in result.stdout
    assert sorted(p.name for p in tmp_path.glob("*.json")) == ["eval_demo_R2H3_robots-as-humans_orca_seed1000.json"]
