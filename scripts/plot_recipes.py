"""Overlay the periodic-evaluation success curves of several runs (recipes x seeds) in one PNG.

Runs with the same label (one per seed) share a colour. The x axis counts the agent-steps each run trained
itself: a run started from a model (``-i model.zip``) is shifted by that model's step count. Each run's
``evaluations.csv`` may also be given directly (a copy kept in ``docs/curves/``).

Usage, from the repository root::

    python scripts/plot_recipes.py --out docs/img/r1h20_recipes.png \\
        --run "A: warm-up=logs/recurrent_ppo/R1H20-cpu_1" --run "A: warm-up=logs/recurrent_ppo/R1H20-cpu_2" ...
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import zipfile
from pathlib import Path

import yaml

from sb3_multisoc.files import atomic_write


def start_steps(run: Path) -> int:
    """Agent-steps of the model a run started from (0 for a run from scratch)."""
    args_file = run / "args.yml"
    if not args_file.is_file():
        return 0
    agent = yaml.safe_load(args_file.read_text()).get("trained_agent")
    if not agent or not str(agent).endswith(".zip") or not Path(agent).is_file():
        return 0
    with zipfile.ZipFile(agent) as archive:
        return int(json.loads(archive.read("data"))["num_timesteps"])


def read_curve(path: Path, csv_offset: int = 0) -> tuple[list[float], list[float]]:
    """(agent-steps trained in the run [M], success [%]) of a run directory or an ``evaluations.csv``.

    :param csv_offset: agent-steps of the starting model, subtracted from an ``evaluations.csv``'s counts (a run
        directory gives its own from ``args.yml``)
    """
    csv_path = path if path.suffix == ".csv" else path / "evaluations.csv"
    offset = csv_offset if path.suffix == ".csv" else start_steps(path)
    with open(csv_path) as handle:
        rows = list(csv.DictReader(handle))
    return ([(int(r["timesteps"]) - offset) / 1e6 for r in rows], [100 * float(r["success_rate"]) for r in rows])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", action="append", required=True, metavar="LABEL=PATH",
                        help="a run directory or evaluations.csv under a label (repeat; one per seed)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--title", default="periodic evaluations (100 episodes, seeds 1000-1099)")
    parser.add_argument("--hline", action="append", default=[], metavar="LABEL=PERCENT")
    parser.add_argument("--csv-start-steps", type=int, default=0,
                        help="agent-steps of the model the runs given as .csv files started from")
    parser.add_argument("--ymin", type=float, default=0.0, help="lower end of the success axis [%%]")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    colours: dict[str, str] = {}
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for item in args.run:
        label, _, path = item.partition("=")
        if not path:
            raise SystemExit(f"--run {item!r} must look like LABEL=PATH")
        steps, success = read_curve(Path(path), args.csv_start_steps)
        first = label not in colours
        colours.setdefault(label, palette[len(colours) % len(palette)])
        ax.plot(steps, success, "o-", markersize=3, color=colours[label], label=label if first else None, alpha=0.85)
    for item in args.hline:
        label, _, value = item.partition("=")
        ax.axhline(float(value), linestyle="-.", linewidth=0.8, color="k", alpha=0.6)
        ax.text(0.0, float(value) + 1, label, fontsize=8)
    ax.set_xlabel("agent-steps trained in the run [M]")
    ax.set_ylabel("success [%]")
    ax.set_ylim(args.ymin, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(args.title)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    try:
        atomic_write(args.out, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    finally:
        plt.close(fig)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
