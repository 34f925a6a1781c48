"""Evaluation: the paper's protocol and metrics, the controllers it runs, and their tables.

* :mod:`.protocol`: :func:`evaluate` (episode ``k`` uses seed ``seed + k``; batched across episodes) and the
  paper's metrics;
* :mod:`.controllers`: what can be evaluated (shipped and saved models, the built-in robots), by name;
* :mod:`.shield`: the ORCA safety shield around any controller (defined in :mod:`sb3_multisoc.baselines.shield`);
* :mod:`.reporting`: learning-curve plots; :mod:`.tables` Markdown tables; :mod:`.paper` the paper's own numbers.

Grids of conditions x models (``sb3-multisoc grid``) and the demo are one layer up, in
:mod:`sb3_multisoc.experiments.grid`.
"""

from .protocol import (
    DEFAULT_BATCH_SIZE,
    METRIC_NAMES,
    BatchController,
    Controller,
    EvaluationProgress,
    EvaluationResult,
    RobotOutcome,
    compute_metrics,
    evaluate,
    run_batched,
    run_episode,
    start_episode,
    supports_batch,
)

__all__ = [
    "DEFAULT_BATCH_SIZE",
    "METRIC_NAMES",
    "BatchController",
    "Controller",
    "EvaluationProgress",
    "EvaluationResult",
    "RobotOutcome",
    "compute_metrics",
    "evaluate",
    "run_batched",
    "run_episode",
    "start_episode",
    "supports_batch",
]
