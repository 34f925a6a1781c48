"""``train --track``: Weights & Biases runs in offline mode (real wandb, no network), as rl-baselines3-zoo's."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_multisoc.run.tracking import check_track

from .conftest import require_dev


def _train(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    # W&B's own settings and caches go to a HOME of the test, not the user's
    env = {**os.environ, "WANDB_MODE": "offline", "HOME": str(cwd.parent / "home"), "WANDB_SILENT": "true"}
    env.pop("WANDB_DIR", None)
    return subprocess.run([sys.executable, "-m", "sb3_multisoc", "train", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_track_logs_every_value_offline_and_a_continued_run_continues_the_same_wandb_run(tmp_path: Path) -> None:
    require_dev("wandb")
    home = tmp_path / "work"
    home.mkdir()
    first = _train("--env", "R2H0-tiny", "-n", "512", "--seed", "0", "--num-threads", "1", "--stop-at", "128",
                   "--track", "--wandb-project-name", "test-project", "-tags", "tiny", "ci", cwd=home)
    assert first.returncode == 0, first.stderr[-3000:]
    run = home / "logs" / "recurrent_ppo" / "R2H0-tiny_1"
    run_id = (run / "wandb_run_id.txt").read_text().strip()
    assert run_id
    second = _train("-i", str(run), "-n", "1024", "--num-threads", "1", "--track", cwd=home)
    assert second.returncode == 0, second.stderr[-3000:]
    offline = sorted((run / "wandb").glob("offline-run-*"))
    assert len(offline) == 2 and all(p.name.endswith(run_id) for p in offline), offline
    records = [next(folder.glob("*.wandb")).read_bytes() for folder in offline]
    # what SB3's logger recorded, by its keys (the first leg stopped before its first update was logged)
    assert b"time/total_timesteps" in records[0] and b"test-project" in records[0]
    for key in (b"time/total_timesteps", b"train/value_loss", b"train/approx_kl"):
        assert key in records[1], key
    # W&B wrote nothing in the working directory outside the run directory
    assert sorted(p.name for p in home.iterdir()) == ["logs"]


def test_track_settings_are_checked() -> None:
    require_dev("wandb")
    assert check_track({}) == {"project": "sb3-multisoc", "entity": None, "tags": []}
    with pytest.raises(ValueError, match=r"unknown keys \['projet'\]"):
        check_track({"projet": "x"})
    with pytest.raises(ValueError, match="-tags"):
        check_track({"tags": "one"})
    with pytest.raises(ValueError, match="--wandb-project-name 'a/b'"):
        check_track({"project": "a/b"})


def test_wandb_flags_without_track_are_refused(tmp_path: Path) -> None:
    result = _train("--env", "R2H0-tiny", "-n", "128", "--wandb-project-name", "x", cwd=tmp_path)
    assert result.returncode == 2 and "--wandb-project-name only apply with --track" in result.stderr, result.stderr
    assert not (tmp_path / "logs").exists()
