"""Validation success against agent-steps for several evaluation curves (``evaluations.csv`` files, as ``train`` and
``pretrain`` write them, or the copies in ``docs/curves/``), one line each, into one PNG.

    python scripts/plot_curves.py --out docs/img/walls_quick_v2.png --title "walls-quick-rays" \
        "PPO from scratch, seed 0=docs/curves/walls_quick_rays_v2_scratch_seed0.csv" \
        "DART + DAgger, then PPO, seed 0=docs/curves/walls_quick_rays_v2_dart_then_ppo_seed0.csv"

A curve's ``timesteps`` column is its x axis as written (the files of a pretrained run count the labelled
agent-steps first); ``--hline LABEL=VALUE`` draws a reference level (e.g. ``orca-full``'s validation success).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path


def read_curve(path: str | Path) -> tuple[list[float], list[float]]:
    """``(timesteps, success_rate)`` of an ``evaluations.csv``."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows or "timesteps" not in rows[0] or "success_rate" not in rows[0]:
        raise SystemExit(f"{path}: expected a CSV with the columns timesteps and success_rate")
    return [float(r["timesteps"]) for r in rows], [float(r["success_rate"]) for r in rows]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("curves", nargs="+", metavar="LABEL=CSV")
    parser.add_argument("--out", required=True, help="PNG path")
    parser.add_argument("--title", default="")
    parser.add_argument("--hline", action="append", default=[], metavar="LABEL=VALUE")
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for item in args.curves:
        label, sep, path = item.rpartition("=")
        if not sep or not label:
            raise SystemExit(f"{item!r}: expected LABEL=CSV")
        x, y = read_curve(path)
        ax.plot([v / 1e6 for v in x], [100 * v for v in y], marker="o", markersize=3, label=label)
    for item in args.hline:
        label, sep, value = item.rpartition("=")
        if not sep:
            raise SystemExit(f"{item!r}: expected LABEL=VALUE")
        ax.axhline(100 * float(value), linestyle="--", color="grey", linewidth=1)
        ax.annotate(label, (0, 100 * float(value)), textcoords="offset points", xytext=(4, 3), fontsize=8,
                    color="grey")
    ax.set_xlabel("agent-steps [M] (labelled steps of a pretraining included)")
    ax.set_ylabel("validation success [%]")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title(args.title)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(args.out)


if __name__ == "__main__":
    main()
