"""The paper's results (sb3_multisoc.evaluation.paper): lookups, and the grids that quote them through
``paper_rows``."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from sb3_multisoc.evaluation.paper import PAPER_METRICS, PAPER_ROWS, paper_metrics
from sb3_multisoc.evaluation.reporting import _conditions, _paper_rows, run_grid

DOCS = Path(__file__).resolve().parent.parent / "docs"


def test_rows_are_unique_and_well_formed() -> None:
    keys = [(r.table, r.model, r.trained_on, r.test, r.human_policy, r.n_head) for r in PAPER_ROWS]
    assert len(keys) == len(set(keys))
    for row in PAPER_ROWS:
        assert set(row.metrics) <= set(PAPER_METRICS)
        assert 0.0 <= row.metrics["success_rate"] <= 1.0 and 0.0 <= row.metrics["collision_rate"] <= 1.0
        assert row.metrics["intrusion_ratio"] < 0.2  # fractions, not the paper's percentages
        assert ("reward" in row.metrics) == (row.model == "MultiSoc")  # AttnGraph's reward is not given


def test_lookups() -> None:
    assert paper_metrics(trained_on="R5H20", test="R5H20")["success_rate"] == 0.89
    # Table II is preferred where both tables give the row: their R1H20 rewards differ
    assert paper_metrics(trained_on="R1H20", test="R1H20")["reward"] == 19.07
    assert paper_metrics(trained_on="R1H20", test="R1H20", table="I")["reward"] == 19.10
    assert paper_metrics(trained_on="R1H20", test="R5H20")["success_rate"] == 0.94  # Table I only
    assert paper_metrics(trained_on="R1H20", test="R1H20", model="AttnGraph")["success_rate"] == 0.92
    assert paper_metrics(trained_on="R3H17", test="R3H17", human_policy="orca+fov")["success_rate"] == 0.66
    assert paper_metrics(trained_on="R5H15", test="R5H15", n_head=8)["success_rate"] == 0.86
    assert paper_metrics(trained_on="R5H20", test="R3H0") is None
    with pytest.raises(ValueError, match="table='III'"):
        paper_metrics(trained_on="R5H20", test="R5H20", table="III")


@pytest.mark.parametrize("grid", sorted(path.name for path in DOCS.glob("results_grid*.yml")))
def test_shipped_grids_quote_the_paper_through_paper_rows(grid: str) -> None:
    spec = yaml.safe_load((DOCS / grid).read_text())
    assert "paper" not in spec  # the numbers live in sb3_multisoc/evaluation/paper.py only
    rows = _paper_rows(spec["paper_rows"], _conditions(spec), {str(k): str(v) for k, v in spec["trained_on"].items()})
    assert {label for quoted in rows.values() for label in quoted} == set(spec["paper_rows"])


def test_paper_rows_errors() -> None:
    conditions = _conditions({"conditions": {"R3H0": {"robots": 3, "humans": 0}}})
    with pytest.raises(ValueError, match=r"keys \['test'\]"):
        _paper_rows({"x": {"test": "R3H0", "trained_on": "R3H0"}}, conditions, {})
    with pytest.raises(ValueError, match="needs a trained_on"):
        _paper_rows({"x": {}}, conditions, {})
    with pytest.raises(ValueError, match="matches no row"):
        _paper_rows({"x": {"trained_on": "R1H20"}}, conditions, {})


def test_grid_prints_the_papers_row(tmp_path: Path) -> None:
    grid = tmp_path / "grid.yml"
    grid.write_text(yaml.safe_dump({
        "episodes": 2, "seed": 1000, "models": {"goal": "goal"},
        "conditions": {"R3H0": {"robots": 3, "humans": 0}},
        "paper_rows": {"paper: MultiSoc (R3H0)": {"trained_on": "R3H0"}},
    }))
    table = run_grid(grid, tmp_path / "table.md", progress=False)
    assert "| R3H0 (orca) | paper: MultiSoc (R3H0) | 91.0% | 3.0% | - | 1.1% | 12.27 | 13.81 | 18.75 |" in table
