"""benchmarks/recipe_throughput.py: the timing window it reads from progress.csv, and a real run of a recipe."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

BENCHMARK_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "recipe_throughput.py"


@pytest.fixture(scope="module")
def benchmark():
    name = "sb3_multisoc_recipe_throughput_benchmark"
    spec = importlib.util.spec_from_file_location(name, BENCHMARK_PATH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop(name, None)


def test_window_throughput_reads_elapsed_time_from_cumulative_fps(benchmark, tmp_path: Path) -> None:
    # rollouts of 1000 agent-steps ending at 2 s, 3 s, 5 s and 6 s: SB3 logs the cumulative fps at each
    progress = tmp_path / "progress.csv"
    rows = [(1000, 2.0), (2000, 3.0), (3000, 5.0), (4000, 6.0)]
    progress.write_text("time/fps,time/total_timesteps,train/loss\n"
                        + "".join(f"{steps / seconds!r},{steps},0.1\n" for steps, seconds in rows))
    rate, steps, seconds = benchmark.window_throughput(progress, warmup_rollouts=1)
    assert steps == 3000 and seconds == pytest.approx(4.0) and rate == pytest.approx(750.0)
    rate, steps, seconds = benchmark.window_throughput(progress, warmup_rollouts=2)
    assert steps == 2000 and seconds == pytest.approx(3.0)
    with pytest.raises(ValueError, match="4 rows"):
        benchmark.window_throughput(progress, warmup_rollouts=4)


def test_recipe_follows_the_entry(benchmark) -> None:
    # R5H20-cpu: 16 copies of 5 robots, 50 steps per rollout in 2 minibatches of 2000, 5 epochs
    assert benchmark.recipe("R5H20-cpu") == {
        "env_id": "R5H20", "policy": "MultiSocPolicy", "n_copies": 16, "n_sub_envs": 80, "rollout_agent_steps": 4000,
        "n_minibatches": 2, "n_epochs": 5}
    r1h20 = benchmark.recipe("R1H20-cpu")
    assert (r1h20["n_sub_envs"], r1h20["rollout_agent_steps"], r1h20["n_minibatches"]) == (64, 3200, 2)


def test_a_recipe_is_measured_end_to_end(benchmark, capsys) -> None:
    assert benchmark.main(["R1H0-quick", "--rollouts", "2", "--warmup-rollouts", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)["results"][0]
    assert result["entry"] == "R1H0-quick" and result["env_id"] == "R1H0"
    assert result["timed_agent_steps"] == 2 * result["rollout_agent_steps"]
    assert result["agent_steps_per_s"] > 0 and 0 < result["timed_s"] < result["total_s"]


def test_unknown_entries_fail_before_any_run(benchmark) -> None:
    with pytest.raises(ValueError, match="'R5H20-cpx' is not in .*did you mean 'R5H20-cpu'"):
        benchmark.main(["R1H0-quick", "R5H20-cpx"])
