"""SIGTERM and Ctrl-C: the run stops at a rollout boundary with its resumable state, and ``-i`` continues it exactly.

Real signals to a real training process, at seeded random moments; the continued run must end with the parameters,
VecNormalize statistics and evaluations of a run that nothing interrupted.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml
from sb3_contrib import RecurrentPPO

from sb3_multisoc.run.training import train

from .helpers import final_state

ENTRY = {
    "preempt-test": {
        "policy": "MultiSocPolicy",
        "callback": ["sb3_multisoc.run.callbacks.GumbelTemperatureCallback"],
        "env": "R2H3",
        "n_timesteps": 128 * 24,
        "n_envs": 4,
        "n_steps": 16,
        "batch_size": 64,
        "n_epochs": 2,
        "normalize": {"norm_obs_keys": ["ego"]},
        "policy_kwargs": {"architecture": "compact"},
        "env_kwargs": {"mode": "respawn", "robot_area": 4.0, "robot_min_travel": 3.0, "max_steps": 20},
        "vec_env_kwargs": {"stagger_time_limits": True},
    }
}
ARGS = ["--env", "preempt-test", "--seed", "4", "--eval-freq", "640", "--eval-episodes", "2", "--num-threads", "1",
        "--verbose", "0"]
SB3_MULTISOC = str(Path(sys.executable).parent / "sb3-multisoc")


def _final(run: Path) -> tuple[dict[str, th.Tensor], object, list[dict[str, str]]]:
    model, normalize, rows = final_state(run)
    return model.policy.state_dict(), normalize, rows


def _progress_rows(run: Path) -> int:
    path = run / "progress.csv"
    if not path.is_file():
        return 0
    with open(path) as handle:
        return max(0, sum(1 for _ in handle) - 1)


@pytest.mark.slow
@pytest.mark.parametrize("which", [signal.SIGTERM, signal.SIGINT])
def test_a_signalled_run_stops_at_a_boundary_and_continues_exactly(tmp_path: Path, which: signal.Signals) -> None:
    config = tmp_path / "preempt.yml"
    config.write_text(yaml.safe_dump(ENTRY))
    whole = train(env="preempt-test", config_file=str(config), seed=4, eval_freq=640, eval_episodes=2, verbose=0,
                  num_threads=1, log_folder=str(tmp_path / "whole"))
    rng = np.random.default_rng(int(which))
    logs = tmp_path / "split"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen([SB3_MULTISOC, "train", "-conf", str(config), *ARGS, "-f", str(logs)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    run = logs / "recurrent_ppo" / "preempt-test_1"
    deadline = time.monotonic() + 300
    while _progress_rows(run) < 2 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert process.poll() is None, process.communicate()[0]
    time.sleep(float(rng.uniform(0.0, 0.6)))  # somewhere inside a rollout or an update
    process.send_signal(which)
    output, _ = process.communicate(timeout=300)
    assert process.returncode == 0, output
    assert "stopped (SIG" in output, output
    assert (run / "resume").is_dir() and not (run / "interrupted.zip").exists(), output
    assert not (run / "R2H3.zip").exists()
    continued = train(trained_agent=str(run), verbose=0, num_threads=1)
    assert continued == run
    params_a, norm_a, evals_a = _final(whole)
    params_b, norm_b, evals_b = _final(run)
    for key, value in params_a.items():
        assert th.equal(value, params_b[key]), key
    assert np.array_equal(norm_a.obs_rms["ego"].mean, norm_b.obs_rms["ego"].mean)
    assert np.array_equal(norm_a.obs_rms["ego"].var, norm_b.obs_rms["ego"].var)
    assert np.array_equal(norm_a.ret_rms.var, norm_b.ret_rms.var)
    assert evals_a == evals_b


@pytest.mark.slow
def test_a_second_signal_stops_at_once_and_the_last_state_stays_loadable(tmp_path: Path) -> None:
    config = tmp_path / "preempt.yml"
    config.write_text(yaml.safe_dump(ENTRY))
    logs = tmp_path / "twice"
    # a first run leaves a resumable state at 256 agent-steps
    first = train(env="preempt-test", config_file=str(config), seed=4, verbose=0, num_threads=1, stop_at=256,
                  log_folder=str(logs))
    saved = (first / "resume" / "state.json").read_bytes()
    process = subprocess.Popen([SB3_MULTISOC, "train", "-i", str(first), "--num-threads", "1"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 300
    while _progress_rows(first) < 3 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGTERM)
    process.send_signal(signal.SIGTERM)
    output, _ = process.communicate(timeout=300)
    # either the second signal interrupted at once (interrupted.zip) or the stop had already saved a new state;
    # in both cases a complete resumable state is there and continues to the end
    assert (first / "resume" / "state.json").is_file(), output
    assert process.returncode in (0, 128 + signal.SIGTERM), output
    if process.returncode != 0:
        assert (first / "resume" / "state.json").read_bytes() == saved or "stopped" in output
    final = train(trained_agent=str(first), verbose=0, num_threads=1)
    assert RecurrentPPO.load(final / "R2H3.zip", device="cpu").num_timesteps == ENTRY["preempt-test"]["n_timesteps"]


def test_time_limit_counts_from_the_start_of_the_process() -> None:
    from sb3_multisoc.run.training import _process_age

    age = _process_age()
    assert 0.0 < age < 24 * 3600
    script = "import time; time.sleep(1.5); from sb3_multisoc.run.training import _process_age; print(_process_age())"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    assert float(out) >= 1.5  # the second and a half before the import counts
