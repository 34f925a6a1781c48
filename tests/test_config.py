"""Config validation: bad values and unknown keys fail when the config is built."""

from __future__ import annotations

import dataclasses

import pytest

import multicrowdnav
from multicrowdnav.config import HumanConfig, MultiCrowdNavConfig, RobotConfig, make_config, parse_env_id


def test_env_ids() -> None:
    assert parse_env_id("R5H20") == (5, 20)
    cfg = make_config("R3H0")
    assert (cfg.n_robots, cfg.n_humans, cfg.scenario) == (3, 0, "multi_robot")
    for bad in ("R0", "5H20", "R5h20", "R-1H2", ""):
        with pytest.raises(ValueError, match="env_id"):
            parse_env_id(bad)


def test_defaults_follow_the_paper() -> None:
    cfg = make_config("R5H20")
    assert cfg.time_step == 0.25 and cfg.max_steps == 150
    assert cfg.robot.radius == 0.3 and cfg.robot.v_pref == 1.0 and cfg.robot.sensor_range == 5.0
    assert cfg.human.neighbor_dist == 10 and cfg.human.max_neighbors == 10 and cfg.human.time_horizon == 5
    assert cfg.reward.collision_penalty == -20
    assert cfg.circle_radius == pytest.approx(8.485, abs=1e-3)


@pytest.mark.parametrize(
    ("overrides", "name"),
    [
        ({"n_robots": 0}, "n_robots"),
        ({"n_humans": -1}, "n_humans"),
        ({"time_step": 0.0}, "time_step"),
        ({"max_steps": 1.5}, "max_steps"),
        ({"mode": "train"}, "mode"),
        ({"robot": {"fov_deg": 400}}, "robot.fov_deg"),
        ({"robot": {"radius": float("nan")}}, "robot.radius"),
        ({"human": {"policy": "orcaa"}}, "human.policy"),
        ({"human": {"v_pref_range": (1.5, 0.5)}}, "human.v_pref_range"),
        ({"human": {"max_neighbors": -2}}, "human.max_neighbors"),
        ({"reward": {"collision_penalty": 5.0}}, "reward.collision_penalty"),
        ({"finished_robot_motion": "teleport"}, "finished_robot_motion"),
        ({"scenario": "multi_robot", "n_humans": 4}, "n_humans"),
    ],
)
def test_invalid_values_name_the_parameter(overrides: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        make_config("R2H4", **overrides)


def test_unknown_keys_suggest() -> None:
    with pytest.raises(ValueError, match="max_steps"):
        make_config("R2H4", max_step=10)
    with pytest.raises(ValueError, match="sensor_range"):
        make_config("R2H4", robot={"sensor_rang": 3.0})
    with pytest.raises(ValueError, match="policy"):
        multicrowdnav.parallel_env("R2H4", **{"human.polcy": "sf"})


def test_configs_are_frozen_and_keyword_only() -> None:
    cfg = MultiCrowdNavConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_robots = 3  # type: ignore[misc]
    with pytest.raises(TypeError):
        RobotConfig(0.3)  # type: ignore[misc]


def test_overrides_and_round_trip() -> None:
    cfg = make_config("R5H20", human={"policy": "sf"}, **{"robot.fov_deg": 90.0})
    assert cfg.human.policy == "sf" and cfg.robot.fov_deg == 90.0 and cfg.n_robots == 5
    again = make_config(None, **cfg.to_dict())
    assert again == cfg
    assert cfg.replace(max_steps=20).max_steps == 20
    assert isinstance(make_config(None, human=HumanConfig(policy="orca+sf")).human, HumanConfig)
