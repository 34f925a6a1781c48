"""The MultiSoc paper's reported results (its Tables I and II): the one copy that the tools quote.

Model cards (``scripts/ship_model.py``) and result grids (``paper_rows`` in a grid YAML, see
:func:`sb3_multisoc.evaluation.reporting.run_grid`) look rows up here with :func:`paper_metrics`, so each number of the
paper is written once. Rates and the intrusion ratio are fractions (the paper prints the intrusion ratio in %),
travel time in s and length in m, over 1000 test episodes (400 for the density-factor block) with seed 1000.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

#: the metrics each row may give, in the order of the paper's columns
PAPER_METRICS = ("success_rate", "collision_rate", "intrusion_ratio", "travel_time", "travel_length", "reward")


@dataclass(frozen=True, kw_only=True)
class PaperRow:
    """One row of the paper's results.

    :param table: ``"I"`` (baseline comparison) or ``"II"`` (model qualification)
    :param model: ``"MultiSoc"`` or ``"AttnGraph"``
    :param trained_on: training setting, an env id (``"R5H20"``)
    :param test: test setting, an env id
    :param human_policy: the humans' policy in the test (training always uses ORCA)
    :param n_head: MultiSoc's density factor N_head
    :param metrics: the reported values (see :data:`PAPER_METRICS`); AttnGraph's reward is not given
    """

    table: str
    model: str
    trained_on: str
    test: str
    human_policy: str = "orca"
    n_head: int = 4
    metrics: dict[str, float] = field(default_factory=dict)


def _row(table: str, model: str, trained_on: str, test: str, *values: float | None, **keys: Any) -> PaperRow:
    metrics = {name: float(v) for name, v in zip(PAPER_METRICS, values, strict=False) if v is not None}
    return PaperRow(table=table, model=model, trained_on=trained_on, test=test, metrics=metrics, **keys)


#: every row of the paper's Tables I and II
PAPER_ROWS: tuple[PaperRow, ...] = (
    # Table I: AttnGraph against MultiSoc, ORCA humans in training and tests
    _row("I", "AttnGraph", "R1H20", "R1H20", 0.92, 0.05, 0.0651, 15.47, 13.99),
    _row("I", "MultiSoc", "R1H20", "R1H20", 0.96, 0.03, 0.0433, 14.70, 14.79, 19.10),
    _row("I", "AttnGraph", "R1H20", "R5H20", 0.85, 0.13, 0.0584, 15.81, 14.38),
    _row("I", "MultiSoc", "R1H20", "R5H20", 0.94, 0.04, 0.0342, 15.35, 15.87, 17.24),
    _row("I", "AttnGraph", "R1H20", "R6H6", 0.68, 0.31, 0.1192, 16.39, 14.49),
    _row("I", "MultiSoc", "R1H20", "R6H6", 0.81, 0.02, 0.0398, 16.62, 20.02, 5.91),
    _row("I", "MultiSoc", "R5H20", "R6H6", 0.85, 0.14, 0.1361, 12.8, 12.28, -1.85),
    # Table II, block 1: pure multi-agent scalability
    _row("II", "MultiSoc", "R3H0", "R3H0", 0.91, 0.03, 0.011, 12.27, 13.81, 18.75),
    _row("II", "MultiSoc", "R3H0", "R10H0", 0.81, 0.12, 0.0406, 15.17, 16.86, 8.55),
    _row("II", "MultiSoc", "R3H0", "R20H0", 0.59, 0.07, 0.0726, 17.78, 19.46, -4.54),
    _row("II", "MultiSoc", "R10H0", "R3H0", 0.92, 0.00, 0.0075, 11.83, 12.29, 20.47),
    _row("II", "MultiSoc", "R10H0", "R10H0", 0.94, 0.00, 0.0192, 13.54, 13.49, 18.29),
    _row("II", "MultiSoc", "R10H0", "R20H0", 0.89, 0.01, 0.0431, 15.76, 16.20, 13.2),
    # block 2: human-policy robustness (tested among other human policies)
    _row("II", "MultiSoc", "R3H17", "R3H17", 0.92, 0.07, 0.0760, 13.59, 13.18, 14.96),
    _row("II", "MultiSoc", "R3H17", "R3H17", 0.94, 0.06, 0.0759, 13.45, 13.12, 15.35, human_policy="orca+sf"),
    _row("II", "MultiSoc", "R3H17", "R3H17", 0.66, 0.33, 0.0827, 12.32, 10.66, 5.47, human_policy="orca+fov"),
    # block 3: scalability among humans
    _row("II", "MultiSoc", "R1H20", "R1H20", 0.96, 0.03, 0.0433, 14.70, 14.79, 19.07),
    _row("II", "MultiSoc", "R5H20", "R1H20", 0.95, 0.03, 0.0894, 14.33, 13.82, 17.67),
    _row("II", "MultiSoc", "R5H20", "R5H20", 0.89, 0.08, 0.0679, 14.22, 13.68, 14.0),
    _row("II", "MultiSoc", "R5H20", "R10H20", 0.89, 0.08, 0.0695, 14.85, 14.40, 12.68),
    # block 4: the density factor (400 test episodes)
    _row("II", "MultiSoc", "R5H15", "R5H15", 0.88, 0.05, 0.0339, 18.10, 18.93, 15.78, n_head=2),
    _row("II", "MultiSoc", "R5H15", "R5H15", 0.91, 0.02, 0.0239, 17.36, 17.30, 17.95, n_head=4),
    _row("II", "MultiSoc", "R5H15", "R5H15", 0.86, 0.02, 0.0283, 18.38, 17.86, 17.46, n_head=8),
)

#: the keys a lookup may name (those of :class:`PaperRow` but the metrics)
LOOKUP_KEYS = ("table", "model", "trained_on", "test", "human_policy", "n_head")


def paper_metrics(
    *,
    trained_on: str,
    test: str,
    model: str = "MultiSoc",
    human_policy: str = "orca",
    n_head: int = 4,
    table: str | None = None,
) -> dict[str, float] | None:
    """The paper's metrics for one setting, or None when the paper has no such row.

    :param trained_on: training setting (``"R5H20"``)
    :param test: test setting
    :param model: ``"MultiSoc"`` or ``"AttnGraph"``
    :param human_policy: the humans' policy in the test
    :param n_head: MultiSoc's density factor
    :param table: ``"I"`` or ``"II"``; None prefers Table II where both give the row (their R1H20 rewards differ)
    :return: a copy of the row's metrics
    """
    if table not in (None, "I", "II"):
        raise ValueError(f"table={table!r} is not allowed; choose 'I', 'II' or None")
    found = [
        row for row in PAPER_ROWS
        if (row.model, row.trained_on, row.test, row.human_policy, row.n_head)
        == (model, trained_on, test, human_policy, n_head) and table in (None, row.table)
    ]
    if not found:
        return None
    found.sort(key=lambda row: row.table != "II")
    return dict(found[0].metrics)
