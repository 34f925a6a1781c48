"""Shared test helpers.

:func:`require_dev` stands where a test would call ``pytest.importorskip`` for one of the dev extra's packages:
outside CI a missing package skips the test, as ``importorskip`` does; in CI (``CI=true``, as ``.ci/run`` runs)
it fails it, so that a broken install cannot hide behind skips.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

import pytest

#: the dev extra's optional packages (setup.cfg) whose tests would otherwise be skipped without them
DEV_DEPENDENCIES = ("pyrvo", "optuna", "ray", "hypothesis", "wandb")


def in_ci() -> bool:
    """True when the ``CI`` environment variable says so (``true``, ``1`` or ``yes``, any case)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def require_dev(name: str) -> ModuleType:
    """Import and return the dev dependency ``name``; when it is missing, skip (fail in CI).

    Usable at module level (``optuna = require_dev("optuna")``) and inside a test or fixture.

    :raises ValueError: for a name that is not one of :data:`DEV_DEPENDENCIES`
    """
    if name not in DEV_DEPENDENCIES:
        raise ValueError(f"require_dev({name!r}): not a dev dependency; allowed: {list(DEV_DEPENDENCIES)}")
    if not in_ci():
        return pytest.importorskip(name)
    try:
        return importlib.import_module(name)
    except ImportError as error:
        pytest.fail(f"{name} is a dev dependency, missing in CI (CI=true): {error}; install it with "
                    "`bash scripts/bootstrap.sh` or `pip install -e '.[dev]'`", pytrace=False)
