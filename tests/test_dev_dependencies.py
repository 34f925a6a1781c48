"""The dev dependencies: one install path gives them all, and CI fails rather than skips without one."""

from __future__ import annotations

import configparser
import re
import sys
from pathlib import Path

import pytest

from .conftest import DEV_DEPENDENCIES, in_ci, require_dev

ROOT = Path(__file__).resolve().parents[1]


def _dev_extra() -> list[str]:
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    return [line.strip() for line in config["options.extras_require"]["dev"].splitlines() if line.strip()]


def test_the_dev_extra_names_every_dev_dependency() -> None:
    """``pip install -e '.[dev]'`` installs what the skippable tests need (pyrvo included), as bootstrap.sh does."""
    names = {re.match(r"[A-Za-z0-9_.-]+", requirement).group() for requirement in _dev_extra()}
    assert set(DEV_DEPENDENCIES) <= names, sorted(names)
    assert "pyrvo==0.4.3" in _dev_extra(), "pyrvo is pinned: tests/data/rvo2_circle20.npz is its run, bit for bit"
    bootstrap = (ROOT / "scripts" / "bootstrap.sh").read_text()
    dev_lines = [line for line in bootstrap.splitlines() if '-e ".[dev]"' in line]
    assert dev_lines and not any("--no-deps" in line for line in dev_lines), dev_lines
    # the only package installed without its declared dependencies is JuPedSim (its viewer's, over a gigabyte)
    no_deps = [line for line in bootstrap.splitlines() if "--no-deps" in line and not line.lstrip().startswith("#")]
    assert all("jupedsim==" in line for line in no_deps), no_deps


@pytest.mark.parametrize("ci", ["true", "TRUE", "1"])
def test_a_missing_dev_dependency_fails_in_ci(monkeypatch: pytest.MonkeyPatch, ci: str) -> None:
    monkeypatch.setenv("CI", ci)
    monkeypatch.setitem(sys.modules, "optuna", None)  # `import optuna` now raises ImportError
    assert in_ci()
    with pytest.raises(pytest.fail.Exception, match="optuna is a dev dependency, missing in CI"):
        require_dev("optuna")


@pytest.mark.parametrize("ci", [None, "", "false", "0"])
def test_a_missing_dev_dependency_skips_outside_ci(monkeypatch: pytest.MonkeyPatch, ci: str | None) -> None:
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    assert not in_ci()
    with pytest.raises(pytest.skip.Exception):
        require_dev("pyrvo")


def test_require_dev_returns_the_module_and_knows_only_dev_dependencies(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CI", "true")
    assert require_dev("hypothesis").__name__ == "hypothesis"
    with pytest.raises(ValueError, match="not a dev dependency"):
        require_dev("numpy")


@pytest.mark.parametrize("name", DEV_DEPENDENCIES)
def test_every_dev_dependency_imports(name: str) -> None:
    """Skips outside CI without the package, as the tests that need it do; fails in CI."""
    assert require_dev(name).__name__ == name
