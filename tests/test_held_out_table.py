"""scripts/held_out_table.py: the reduced plan of the held-out crowd grid, and the doc's tables from its records."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("held_out_table", ROOT / "scripts" / "held_out_table.py")
held_out = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(held_out)

SPEC = {
    "models": {"a_r1h20": "multisoc_r1h20", "b_r3h17": "multisoc_r3h17", "c_r3h0": "multisoc_r3h0",
               "general": {"model": "orca-full", "waypoints": True}},
    "trained_on": {"a_r1h20": "R1H20", "b_r3h17": "R3H17", "c_r3h0": "R3H0"},
    "conditions": {
        "R1H20 / orca": {"robots": 1, "humans": 20},
        "R1H20 / social_force": {"robots": 1, "humans": 20, "human_policy": "jupedsim",
                                 "human.jupedsim_model": "social_force"},
        "R3H10 doorway / orca": {"robots": 3, "humans": 10, "scenario": "doorway"},
        "R3H10 doorway / social_force": {"robots": 3, "humans": 10, "scenario": "doorway",
                                         "human_policy": "jupedsim", "human.jupedsim_model": "social_force"},
    },
}


def test_the_reduced_plan_puts_each_trained_model_on_its_own_cell() -> None:
    cells = held_out.plan(SPEC, "reduced", ["orca", "social_force"])
    pairs = [(model, label) for model, label, _ in cells]
    assert pairs == [
        ("a_r1h20", "R1H20 / orca"), ("a_r1h20", "R1H20 / social_force"),
        # a training cell the grid lacks: that circle crossing, among the same crowds
        ("b_r3h17", "R3H17 / orca"), ("b_r3h17", "R3H17 / social_force"),
        # c_r3h0 was trained without humans: left out; a model without trained_on runs everywhere
        ("general", "R1H20 / orca"), ("general", "R1H20 / social_force"),
        ("general", "R3H10 doorway / orca"), ("general", "R3H10 doorway / social_force"),
    ]
    settings = {label: s for model, label, s in cells if model == "b_r3h17"}
    assert settings["R3H17 / orca"] == {"robots": 3, "humans": 17}
    assert settings["R3H17 / social_force"] == {"robots": 3, "humans": 17, "human_policy": "jupedsim",
                                                "human.jupedsim_model": "social_force"}


def test_the_full_plan_and_the_filters() -> None:
    cells = held_out.plan(SPEC, "full", ["social_force"], models=["c_r3h0"])
    assert [label for _, label, _ in cells] == ["R1H20 / social_force", "R3H10 doorway / social_force"]
    with pytest.raises(ValueError, match="crowds"):
        held_out.plan(SPEC, "reduced", ["warp_driver"])
    with pytest.raises(ValueError, match="models"):
        held_out.plan(SPEC, "reduced", ["orca"], models=["nope"])
    with pytest.raises(ValueError, match="<cell> / <crowd>"):
        held_out.split_label("R1H20 orca")


def test_a_crowd_must_mean_the_same_everywhere() -> None:
    spec = {"conditions": {**SPEC["conditions"], "R5H20 / orca": {"robots": 5, "humans": 20, "human_policy": "sf"}}}
    with pytest.raises(ValueError, match="crowd 'orca'"):
        held_out.crowd_settings(spec["conditions"])


def _record(model: str, condition: str, episodes: int, success: float) -> dict:
    cell, crowd = held_out.split_label(condition)
    return {"model": model, "condition": condition, "cell": cell, "crowd": crowd, "env_id": "R1H20",
            "episodes": episodes, "seed": 1000, "wall_s": 1.0, "cpu_s": 1.0,
            "metrics": {"success_rate": success, "collision_rate": 1 - success, "timeout_rate": 0.0,
                        "intrusion_ratio": 0.031}}


def test_the_tables_take_the_most_episodes_and_splice_into_the_doc(tmp_path: Path) -> None:
    for i, record in enumerate([_record("m", "R1H20 / orca", 200, 0.9), _record("m", "R1H20 / orca", 1000, 0.95),
                                _record("m", "R1H20 / social_force", 200, 0.8)]):
        (tmp_path / f"r{i}__e1_s1.json").write_text(json.dumps(record))
    records = held_out.load(tmp_path)
    assert len(records) == 2
    text = held_out.tables(records, ["social_force", "orca"])
    assert "| m | 200 / 1000 | 80.0 / 20.0 / 0.0 / 3.1 | 95.0 / 5.0 / 0.0 / 3.1 |" in text
    assert "social_force (S / C / T / I) | orca (S / C / T / I)" in text
    doc = f"intro\n{held_out.BEGIN}\nold\n{held_out.END}\nafter\n"
    out = held_out.splice(doc, text)
    assert out.startswith("intro\n") and out.endswith(f"{held_out.END}\nafter\n") and "old" not in out
    with pytest.raises(ValueError, match="markers"):
        held_out.splice("no markers", text)


def test_the_shipped_grid_plans() -> None:
    spec = yaml.safe_load((ROOT / "docs" / "held_out_crowds_grid.yml").read_text())
    cells = held_out.plan(spec, "reduced", list(held_out.DEFAULT_CROWDS))
    models = {model for model, _, _ in cells}
    assert "multisoc_r3h0" not in models and "multisoc_r10h0" not in models
    assert {label for model, label, _ in cells if model == "multisoc_r5h20"} == {
        f"R5H20 / {crowd}" for crowd in held_out.DEFAULT_CROWDS}
    full = held_out.plan(spec, "full", list(held_out.crowd_settings(spec["conditions"])))
    assert len(full) == len(spec["models"]) * len(spec["conditions"])


def test_the_tables_follow_the_given_orders() -> None:
    records = [_record("z", "R5H20 / orca", 200, 0.5), _record("a", "R1H20 / social_force", 200, 0.5),
               _record("b", "R1H20 / orca", 200, 0.5), _record("a", "R1H20 / orca", 200, 0.5)]
    text = held_out.tables(records, ["orca"], ["R1H20"], ["b", "a"])
    assert text.index("#### R1H20") < text.index("#### R5H20")
    assert text.index("| b |") < text.index("| a |")
    assert "orca (S / C / T / I) | social_force (S / C / T / I)" in text
    assert "| b | 200 | 50.0 / 50.0 / 0.0 / 3.1 | - |" in text


def test_the_cells_filter() -> None:
    cells = held_out.plan(SPEC, "reduced", ["orca"], cells_kept=["R3H17", "R3H10 doorway"])
    assert [(m, label) for m, label, _ in cells] == [("b_r3h17", "R3H17 / orca"), ("general", "R3H10 doorway / orca")]
