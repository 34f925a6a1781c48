"""Every grid file in docs/ is valid as it is shipped: its conditions build configs and its models resolve."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from multicrowdnav import make_config
from sb3_multisoc.evaluation.controllers import make_controller_factory
from sb3_multisoc.evaluation.reporting import ENV_ENTRY_KEYS, _conditions, _model_entry

DOCS = Path(__file__).resolve().parents[1] / "docs"
GRIDS = sorted(DOCS.glob("*grid*.yml"))


def test_the_docs_have_grids() -> None:
    assert {"generalist_grid.yml", "generalist_grid_shield.yml", "results_grid.yml"} <= {g.name for g in GRIDS}


@pytest.mark.parametrize("grid", GRIDS, ids=[g.name for g in GRIDS])
def test_a_docs_grid_is_valid(grid: Path) -> None:
    spec = yaml.safe_load(grid.read_text())
    for condition in _conditions(spec):
        make_config(condition.env_id, **{**condition.overrides, "mode": "episode"})
    trained = set(spec.get("train") or {})
    for label, entry in (spec.get("models") or {}).items():
        model, options = _model_entry(label, entry)
        if label not in trained:  # a model the grid trains first need not exist yet
            make_controller_factory(model, **{k: v for k, v in options.items() if k not in ENV_ENTRY_KEYS})
