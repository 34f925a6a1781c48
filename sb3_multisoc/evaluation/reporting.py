"""Learning curves of a run (``sb3-multisoc plot``).

The grids and the demo moved to the experiments layer (:mod:`sb3_multisoc.experiments.grid`), above the training
and the backends they use; their names still import from here (:data:`MOVED_NAMES`), resolved when first read.
"""

from __future__ import annotations

import csv
import importlib
from pathlib import Path
from typing import Any

from ..files import atomic_write

__all__ = ["plot_run"]

#: the module the grid and demo names of this module moved to (``from sb3_multisoc.evaluation.reporting import
#: run_grid`` keeps working: a name this module does not define is read from it)
MOVED_NAMES = "sb3_multisoc.experiments.grid"


def __getattr__(name: str) -> Any:
    # an alias kept for old import paths, not a dependency: importlib by name, so the layers stay as they are
    if name.startswith("__"):
        raise AttributeError(name)
    module = importlib.import_module(MOVED_NAMES)
    try:
        return getattr(module, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None


def _read_csv(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path) as handle:
        return list(csv.DictReader(handle))


def plot_run(run_dir: Path, out: Path | None = None) -> Path:
    """PNG of a run's learning curves: evaluation success rate and training return against agent-steps.

    :param run_dir: ``logs/<algo>/<env>_<id>`` with ``progress.csv`` and optionally ``evaluations.csv``
    :param out: PNG path (default ``<run_dir>/learning_curves.png``)
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    progress = _read_csv(run_dir / "progress.csv")
    evaluations = _read_csv(run_dir / "evaluations.csv")
    if not progress and not evaluations:
        raise ValueError(f"run={str(run_dir)!r} has neither progress.csv nor evaluations.csv")
    fig, (ax_success, ax_return) = plt.subplots(1, 2, figsize=(10, 4))
    if evaluations:
        steps = [float(r["timesteps"]) for r in evaluations]
        ax_success.plot(steps, [100 * float(r["success_rate"]) for r in evaluations], "o-", label="success")
        ax_success.plot(steps, [100 * float(r["collision_rate"]) for r in evaluations], "s--", label="collision")
        ax_success.legend()
    else:
        ax_success.text(0.5, 0.5, "no evaluations (train with --eval-freq)", ha="center", va="center")
    ax_success.set_xlabel("agent-steps")
    ax_success.set_ylabel("% of robots")
    ax_success.set_title("evaluation")
    rows = [r for r in progress if r.get("rollout/ep_rew_mean") not in (None, "")]
    if rows:
        steps = [float(r["time/total_timesteps"]) for r in rows]
        ax_return.plot(steps, [float(r["rollout/ep_rew_mean"]) for r in rows])
    else:
        ax_return.text(0.5, 0.5, "no finished training episodes yet", ha="center", va="center")
    ax_return.set_xlabel("agent-steps")
    ax_return.set_ylabel("mean robot-episode return")
    ax_return.set_title("training")
    fig.suptitle(run_dir.name)
    fig.tight_layout()
    out = Path(out) if out else run_dir / "learning_curves.png"
    try:
        atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    finally:
        plt.close(fig)
    return out
