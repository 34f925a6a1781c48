"""scripts/attention_diagnostic.py: what the Edge-Selector's heads select, on a constructed observation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from multicrowdnav.observation import ObservationLayout

from .helpers import load_script

SCRIPT = load_script(Path(__file__).parent.parent / "scripts" / "attention_diagnostic.py", "attention_diagnostic")


def _constructed() -> tuple[np.ndarray, np.ndarray, ObservationLayout]:
    """Two robot-steps in the layout with obstacles (K = 0): slots 1.. a wall point at 1 m, a human at 2 m, a robot at
    3 m, a wall point at 4 m (step 0); the same without the robot and the human (step 1)."""
    layout = ObservationLayout.for_scene(6, 0, obstacles=True)
    nodes = np.zeros((2, 6, layout.node_size), dtype=np.float32)
    mask = np.zeros((2, 6), dtype=np.float32)
    for t, slots in enumerate(([(1.0, "is_obstacle"), (2.0, "is_human"), (3.0, "is_robot"), (4.0, "is_obstacle")],
                               [(1.0, "is_obstacle"), (4.0, "is_obstacle")])):
        nodes[t, 0, layout.label_robot] = 1.0
        mask[t, 0] = 1.0
        for s, (distance, label) in enumerate(slots, start=1):
            nodes[t, s, layout.node_position(0)] = [0.0, distance]
            nodes[t, s, layout.label_column(label)] = 1.0
            mask[t, s] = 1.0
    return nodes, mask, layout


def test_statistics_of_a_constructed_observation() -> None:
    nodes, mask, layout = _constructed()
    selected = np.zeros((2, 2, 6), dtype=bool)
    selected[0, 0, 4] = selected[1, 0, 2] = True  # head 0: the far wall point both times (slot 2 is it at step 1)
    selected[0, 1, 2] = selected[1, 1, 1] = True  # head 1: the human at step 0, the near wall point at step 1
    stats = SCRIPT.attention_statistics(nodes, mask, selected, layout)
    assert stats["steps"] == 2 and stats["distinct_nodes"] == 2.0
    head0, head1 = stats["heads"]
    assert head0 == {"nearest_human": 0.0, "nearest_robot": 0.0, "nearest_wall": 0.0, "mean_distance": 4.0}
    assert head1 == {"nearest_human": 1.0, "nearest_robot": 0.0, "nearest_wall": 0.5, "mean_distance": 1.5}
    # the steps before a collision: here step 1 only (no human, no robot: no rate)
    last = SCRIPT.attention_statistics(nodes, mask, selected, layout, np.array([False, True]))
    assert last["heads"][1] == {"nearest_human": None, "nearest_robot": None, "nearest_wall": 1.0,
                                "mean_distance": 1.0}
    assert "nearest wall" in SCRIPT.report(stats, "every step")


def test_runs_a_model_on_a_scene() -> None:
    from sb3_contrib import RecurrentPPO

    import sb3_multisoc

    venv = sb3_multisoc.make_vec_env("R1H0", n_copies=1, seed=0, scenario="doorway", monitor=False)
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, seed=0, policy_kwargs={"architecture": "compact"})
    data = SCRIPT.collect(model, "R1H0", 1, 0, scenario="doorway", max_steps=12)
    n_heads = model.policy.features_extractor.edge_selector.n_heads
    assert data["selected"].shape[1:] == (n_heads, data["nodes"].shape[1]) and len(data["nodes"]) >= 1
    assert (data["selected"].sum(axis=2) <= 1).all()
    layout = ObservationLayout.from_space(model.observation_space)
    stats = SCRIPT.attention_statistics(data["nodes"], data["node_mask"], data["selected"], layout)
    assert stats["steps"] == len(data["nodes"])
    assert stats["heads"][0]["nearest_wall"] is None or 0.0 <= stats["heads"][0]["nearest_wall"] <= 1.0


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__])
