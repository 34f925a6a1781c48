"""Experiment tracking with Weights & Biases, as rl-baselines3-zoo's ``--track`` does (optional extra ``track``).

``sb3-multisoc train --track`` starts a W&B run named after the run directory, with the run's settings as its
config, and adds :class:`WandbOutputFormat` to SB3's logger: every value SB3 records (``rollout/``, ``train/``,
``eval/``, ``time/``) is logged to W&B at its agent-step. W&B's files go to ``<run dir>/wandb/``. A run continued
with ``-i <run dir> --track`` continues the same W&B run (its id is kept in ``<run dir>/wandb_run_id.txt``).
Offline (``WANDB_MODE=offline``) nothing leaves the machine; ``wandb sync <run dir>/wandb/offline-run-*``
uploads it later.
"""

from __future__ import annotations

import re
import secrets
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.logger import KVWriter

__all__ = ["TRACK_KEYS", "WandbOutputFormat", "check_track", "import_wandb", "start_run"]

#: the keys of ``train(track=...)``: W&B project, entity (user or team; None: W&B's default) and tags
TRACK_KEYS = ("project", "entity", "tags")

#: file of the run directory that holds the W&B run id
RUN_ID_FILE = "wandb_run_id.txt"


def import_wandb() -> Any:
    """The ``wandb`` module, or a ValueError that says how to install it."""
    try:
        import wandb
    except ImportError as error:
        raise ValueError("--track logs to Weights & Biases, which is not installed: pip install "
                         "'sb3-multisoc[track]' (or pip install wandb)") from error
    return wandb


def check_track(track: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """``track`` with its defaults (project ``sb3-multisoc``, no entity, no tags), checked; None stays None.

    :raises ValueError: an unknown key, a project that is not a non-empty string, tags that are not strings, or
        W&B not installed
    """
    if track is None:
        return None
    if not isinstance(track, Mapping):
        raise ValueError(f"track={track!r} must be a mapping with keys {list(TRACK_KEYS)} (or None: no tracking)")
    unknown = sorted(set(track) - set(TRACK_KEYS))
    if unknown:
        raise ValueError(f"track has unknown keys {unknown}; allowed: {list(TRACK_KEYS)}")
    settings = {"project": "sb3-multisoc", "entity": None, "tags": [], **track}
    project, entity, tags = settings["project"], settings["entity"], settings["tags"]
    if not isinstance(project, str) or not re.fullmatch(r"[^/\\#?%:]{1,128}", project):
        raise ValueError(f"--wandb-project-name {project!r} must be a name of 1-128 characters without / \\ # ? % :")
    if entity is not None and (not isinstance(entity, str) or not entity.strip()):
        raise ValueError(f"--wandb-entity {entity!r} must be a W&B user or team name")
    if isinstance(tags, str) or not isinstance(tags, Sequence) or not all(isinstance(t, str) and t for t in tags):
        raise ValueError(f"-tags {tags!r} must be a list of non-empty strings")
    import_wandb()
    return {"project": project, "entity": entity, "tags": list(tags)}


def start_run(run_dir: Path, track: Mapping[str, Any], config: Mapping[str, Any]) -> Any:
    """Start (or, for a continued run directory, resume) the W&B run of ``run_dir``.

    :param run_dir: the run directory (W&B writes to ``<run_dir>/wandb/``)
    :param track: the checked settings of :func:`check_track`
    :param config: the run's settings, shown as the W&B run's config
    :return: the ``wandb`` run (call ``finish()`` at the end)
    """
    wandb = import_wandb()
    id_file = run_dir / RUN_ID_FILE
    run_id = id_file.read_text().strip() if id_file.is_file() else secrets.token_hex(4)
    id_file.write_text(run_id + "\n")
    return wandb.init(project=track["project"], entity=track["entity"], tags=track["tags"], name=run_dir.name,
                      id=run_id, resume="allow", config=dict(config), dir=str(run_dir))


class WandbOutputFormat(KVWriter):
    """An SB3 logger output that logs every recorded scalar to a W&B run at the logger's step (agent-steps).

    :param run: a ``wandb`` run
    """

    def __init__(self, run: Any) -> None:
        self.run = run

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
        values = {}
        for key, value in key_values.items():
            excluded = key_excluded.get(key) or ()
            if "wandb" in excluded:
                continue
            if isinstance(value, (bool, int, float, np.integer, np.floating)):
                values[key] = float(value)
            elif isinstance(value, str):
                values[key] = value
        if values:
            self.run.log(values, step=int(step))

    def close(self) -> None:
        pass
