"""Rows of the paper's metric tables, as printed by ``sb3-multisoc evaluate`` and written by ``grid`` (no torch)."""

from __future__ import annotations

import math

#: columns of the paper's tables, with their headers
TABLE_COLUMNS = (
    ("success_rate", "Success"),
    ("collision_rate", "Collision"),
    ("timeout_rate", "Timeout"),
    ("intrusion_ratio", "Intrusion"),
    ("travel_time", "Time [s]"),
    ("travel_length", "Length [m]"),
    ("reward", "Reward"),
    ("min_human_distance", "Min dist [m]"),
    ("spl", "SPL"),
)


def format_row(metrics: dict[str, float]) -> str:
    """One markdown-style row of the paper's table."""
    cells = []
    for key, _ in TABLE_COLUMNS:
        value = metrics.get(key, math.nan)
        if key.endswith("rate") or key == "intrusion_ratio":
            cells.append("-" if math.isnan(value) else f"{100 * value:.1f}%")
        else:
            cells.append("-" if math.isnan(value) else f"{value:.2f}")
    return "| " + " | ".join(cells) + " |"


def table_header() -> str:
    return "| " + " | ".join(h for _, h in TABLE_COLUMNS) + " |\n|" + "---|" * len(TABLE_COLUMNS)
