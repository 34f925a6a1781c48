"""Fault injection: killed and interrupted training runs, corrupt model files, bad command-line values.

* SIGKILL (and SIGINT) while a checkpoint is half written: a driver script slows ``model.save`` down so
  that the signal lands deterministically in the middle of the write of the second checkpoint; the first
  checkpoint must stay loadable and no partial file may take a checkpoint's name;
* SIGINT or SIGTERM during training saves ``interrupted.zip``, and ``-i interrupted.zip`` resumes from it
  (the step counter continues);
* truncated, empty, foreign and garbage ``.zip`` files passed to ``evaluate`` give a one-line error and no
  traceback.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import pytest

TINY = ["--env", "R2H0-tiny", "--seed", "0", "--verbose", "0"]
CHECKPOINT_NAME = re.compile(r"^model_\d+_steps\.zip$")

#: a ``sb3-multisoc`` run whose second checkpoint write stops half way (marker file written, then sleeps)
DRIVER = textwrap.dedent(
    """
    import io, os, sys, time
    from pathlib import Path

    from sb3_contrib import RecurrentPPO

    marker = Path(sys.argv[1])
    original = RecurrentPPO.save
    calls = {"checkpoints": 0}


    def slow_save(self, path, *args, **kwargs):
        name = Path(str(path)).name
        if name.startswith(".model_"):  # atomic_save's temporary file of a checkpoint
            calls["checkpoints"] += 1
            if calls["checkpoints"] == 2:
                buffer = io.BytesIO()
                original(self, buffer, *args, **kwargs)
                data = buffer.getvalue()
                with open(path, "wb") as handle:
                    handle.write(data[: len(data) // 2])
                    handle.flush()
                    os.fsync(handle.fileno())
                marker.write_text(str(path))
                time.sleep(600)
        return original(self, path, *args, **kwargs)


    RecurrentPPO.save = slow_save
    from sb3_multisoc.run.cli import main

    sys.exit(main(sys.argv[2:]))
    """
)


def _default_sigint() -> None:
    """In the child: the default SIGINT disposition. A shell's background job (``cmd &``) inherits SIGINT
    ignored, and Python then installs no KeyboardInterrupt handler, so Ctrl-C tests would hang there."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sb3_multisoc", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def _wait_for(predicate, process: subprocess.Popen, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if process.poll() is not None:
            out, err = process.communicate()
            raise AssertionError(f"training exited early ({process.returncode}): {err[-2000:]}")
        if time.monotonic() > deadline:
            process.kill()
            raise AssertionError("timed out waiting for the training run")
        time.sleep(0.1)


def _load(path: Path):
    from sb3_contrib import RecurrentPPO

    import sb3_multisoc  # noqa: F401  (registers the policies)

    return RecurrentPPO.load(path, device="cpu")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_signal_during_a_checkpoint_write_keeps_the_previous_checkpoint(tmp_path: Path, sig: int) -> None:
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    marker = tmp_path / "writing"
    process = subprocess.Popen(
        [sys.executable, str(driver), str(marker), "train", *TINY, "-n", "100000", "--save-freq", "256"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint,
    )
    try:
        _wait_for(marker.exists, process)
        partial = tmp_path / marker.read_text()  # relative to the run's working directory
        assert partial.exists() and partial.stat().st_size > 0  # half a zip is on disk right now
        process.send_signal(sig)
        if sig == signal.SIGINT:
            # the first Ctrl-C asks for a stop at the next rollout boundary; the second (this write hangs) stops
            # at once
            time.sleep(1.0)
            process.send_signal(sig)
        out, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    run = tmp_path / "logs" / "recurrent_ppo" / "R2H0-tiny_1"
    checkpoints = run / "checkpoints"
    names = sorted(p.name for p in checkpoints.iterdir())
    complete = [n for n in names if CHECKPOINT_NAME.match(n)]
    # the checkpoint being written never got its final name; the previous one is intact and loads
    assert complete == ["model_256_steps.zip"], names
    model = _load(checkpoints / "model_256_steps.zip")
    assert model.num_timesteps >= 256
    with zipfile.ZipFile(checkpoints / "model_256_steps.zip") as archive:
        assert archive.testzip() is None
    if sig == signal.SIGKILL:
        assert process.returncode == -signal.SIGKILL
        # the partial temporary file is left behind (nothing can clean up after SIGKILL) but it is hidden
        # and never named like a checkpoint
        leftovers = [n for n in names if not CHECKPOINT_NAME.match(n)]
        assert leftovers, "the half-written temporary file should be on disk"
        assert all(n.startswith(".") and ".tmp" in n and not n.endswith(".zip") for n in leftovers), leftovers
        for name in leftovers:
            with pytest.raises(zipfile.BadZipFile):
                zipfile.ZipFile(checkpoints / name)
    else:
        # Ctrl-C: the half-written temporary file is removed and the model saved as interrupted.zip
        assert process.returncode == 130, err[-2000:]
        assert names == ["model_256_steps.zip"], names
        assert "interrupted at" in out
        assert _load(run / "interrupted.zip").num_timesteps >= 256
        assert "Traceback" not in err


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_saves_interrupted_zip_and_i_resumes_it(tmp_path: Path, sig: int) -> None:
    """A second Ctrl-C, or SIGTERM (a scheduler's time limit), stops at once: interrupted.zip is saved and -i resumes
    it. (One signal stops at the next rollout boundary with the resumable state: tests/test_preemption.py.)"""
    process = subprocess.Popen(
        # rollouts of 512 steps (about a second), so that both signals land in the same one
        [sys.executable, "-m", "sb3_multisoc", "train", *TINY, "-n", "1000000", "--save-freq", "256",
         "-params", "n_steps:512", "batch_size:1024"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint,
    )
    run = tmp_path / "logs" / "recurrent_ppo" / "R2H0-tiny_1"
    try:
        _wait_for(lambda: (run / "checkpoints" / "model_256_steps.zip").exists(), process)
        time.sleep(0.2)  # in the first rollout, after the first checkpoint
        process.send_signal(sig)  # a stop at the next boundary...
        time.sleep(0.1)
        process.send_signal(sig)  # ...and, the second time, at once
        out, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 128 + sig, err[-2000:]
    assert "Traceback" not in err
    match = re.search(r"interrupted at (\d+) agent-steps; saved (\S+)", out)
    assert match, out
    steps = int(match.group(1))
    interrupted = run / "interrupted.zip"
    assert (tmp_path / match.group(2)).resolve() == interrupted.resolve()  # printed relative to the cwd
    assert steps >= 256
    assert _load(interrupted).num_timesteps == steps
    assert not [p for p in run.rglob(".*tmp*")], "temporary files left behind"
    # resume
    result = cli("train", *TINY, "-n", "256", "-i", str(interrupted), cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    resumed = _load(tmp_path / "logs" / "recurrent_ppo" / "R2H0-tiny_2" / "R2H0.zip")
    assert resumed.num_timesteps >= steps + 256


def _truncated(tmp_path: Path) -> Path:
    """The first half of a real model file."""
    from sb3_contrib import RecurrentPPO

    from sb3_multisoc.vec_env import make_vec_env

    venv = make_vec_env("R2H0", n_copies=1, seed=0)
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=8, policy_kwargs={"architecture": "compact"},
                         device="cpu")
    full = tmp_path / "full.zip"
    model.save(full)
    venv.close()
    data = full.read_bytes()
    path = tmp_path / "truncated.zip"
    path.write_bytes(data[: len(data) // 2])
    return path


def _foreign(tmp_path: Path) -> Path:
    path = tmp_path / "foreign.zip"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("notes.txt", "not a model")
    return path


def _garbage_members(tmp_path: Path) -> Path:
    """Looks like an SB3 file from the outside (data, policy.pth) but the members are garbage."""
    path = tmp_path / "garbage.zip"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", '{"policy_class": "MultiSocPolicy RecurrentPPO", "oops": ')
        archive.writestr("policy.pth", b"\x00\x01 not torch")
    return path


def _empty(tmp_path: Path) -> Path:
    path = tmp_path / "empty.zip"
    path.write_bytes(b"")
    return path


@pytest.mark.parametrize("make_file", [_truncated, _foreign, _garbage_members, _empty],
                         ids=["truncated", "foreign", "garbage-members", "empty"])
def test_corrupt_model_files_give_a_clear_error(tmp_path: Path, make_file) -> None:
    path = make_file(tmp_path)
    workers = ["--n-workers", "2"] if make_file is _foreign else []
    result = cli("evaluate", str(path), "--robots", "2", "--humans", "2", "--episodes", "1", *workers, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    error = lines[-1]
    # the parameter (model=...) or the file itself (the restricted loader's refusals) starts the line
    assert error.startswith(("sb3-multisoc evaluate: error: model=", f"sb3-multisoc evaluate: error: {path}")), error
    assert path.name in error
    assert sum("error" in line for line in lines) == 1, result.stderr
    assert not result.stdout.strip()


def test_truncated_model_passed_to_train_i_gives_a_clear_error(tmp_path: Path) -> None:
    path = _truncated(tmp_path)
    result = cli("train", *TINY, "-n", "64", "-i", str(path), cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith("sb3-multisoc train: error:")


def test_non_numeric_env_kwargs_give_a_clear_error(tmp_path: Path) -> None:
    """``--env-kwargs n_humans:abc`` gives a one-line error naming ``n_humans``, not a traceback (it once reached
    ``make_config``'s ``n_humans > 0`` comparison, a TypeError that the CLI did not catch)."""
    result = cli("evaluate", "goal", "--episodes", "1", "--no-save", "--env-kwargs", "n_humans:abc", cwd=tmp_path)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr, result.stderr[-1500:]
    assert "n_humans" in result.stderr


def test_an_exception_during_a_save_leaves_neither_a_partial_file_nor_a_temporary(tmp_path: Path) -> None:
    from sb3_multisoc.run.training import atomic_save

    class DiskFull(OSError):
        pass

    class Model:
        def save(self, path):
            Path(path).write_bytes(b"PK\x03\x04 half a zip")
            raise DiskFull("no space left on device")

    (tmp_path / "model_512_steps.zip").write_bytes(b"previous")
    with pytest.raises(DiskFull):
        atomic_save(Model(), tmp_path / "model_512_steps.zip")
    assert [p.name for p in tmp_path.iterdir()] == ["model_512_steps.zip"]
    assert (tmp_path / "model_512_steps.zip").read_bytes() == b"previous"


@pytest.mark.parametrize("interrupt", [KeyboardInterrupt, "TrainingTerminated"])
def test_an_interrupt_inside_a_writer_whose_cleanup_fails_still_reaches_the_caller(tmp_path: Path,
                                                                                   interrupt) -> None:
    """As ``th.save`` does: Ctrl-C inside its zip writer, whose ``__exit__`` then raises a RuntimeError."""
    from sb3_multisoc import training
    from sb3_multisoc.run.training import atomic_save

    interrupt = getattr(training, interrupt) if isinstance(interrupt, str) else interrupt

    class ZipWriter:
        def __init__(self, path):
            self.path = path

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 448 vs 338")

    class Model:
        def save(self, path):
            with ZipWriter(path):
                Path(path).write_bytes(b"PK\x03\x04 half a zip")
                raise interrupt()

    (tmp_path / "model_512_steps.zip").write_bytes(b"previous")
    with pytest.raises(interrupt):
        atomic_save(Model(), tmp_path / "model_768_steps.zip")
    assert [p.name for p in tmp_path.iterdir()] == ["model_512_steps.zip"]


def test_runs_started_together_get_distinct_directories(tmp_path: Path) -> None:
    """Several trainings launched at once (e.g. one per seed) race for the next run id; none may fail."""
    from concurrent.futures import ThreadPoolExecutor

    from sb3_multisoc.run.training import next_run_dir

    with ThreadPoolExecutor(8) as pool:
        dirs = list(pool.map(lambda _: next_run_dir(tmp_path, "recurrent_ppo", "R1H20"), range(16)))
    assert sorted(int(d.name.rsplit("_", 1)[1]) for d in dirs) == list(range(1, 17))
