"""Reproducibility of the command line: same command and seed, bit-identical numbers.

* ``sb3-multisoc evaluate`` (a built-in controller and a trained ``.zip``) prints bit-identical JSON metrics
  twice in a row and with ``--n-workers 1`` or ``2``, and writes the same numbers to its JSON file;
* ``sb3-multisoc train`` with the same seed gives identical parameters after a short run, also when the
  simulator copies step in worker processes (``--num-cpus 2``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

TINY = ["--env", "R2H0-tiny", "--seed", "0", "--verbose", "0", "-n", "256"]


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "sb3_multisoc", *args], cwd=cwd, capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


EPISODES = 3


def _evaluate_json(model: str, cwd: Path, *extra: str) -> str:
    return cli("evaluate", model, "--robots", "3", "--humans", "5", "--human-policy", "orca+sf", "--episodes",
               str(EPISODES), "--seed", "77", "--max-steps", "40", "--format", "json", *extra, cwd=cwd).stdout.strip()


def _assert_bit_identical(runs: dict[str, str]) -> None:
    reference_name, reference = next(iter(runs.items()))
    metrics = json.loads(reference)
    assert metrics["n_episodes"] == EPISODES and metrics["n_robots"] == 3.0
    for name, text in runs.items():
        # the printed JSON holds repr() of every float: equal text means equal bits
        assert text == reference, f"{name} differs from {reference_name}:\n{text}\n{reference}"


@pytest.mark.slow
def test_builtin_controller_evaluation_is_bit_identical(tmp_path: Path) -> None:
    runs = {
        "first": _evaluate_json("goal", tmp_path, "--out-dir", str(tmp_path / "a")),
        "second": _evaluate_json("goal", tmp_path, "--out-dir", str(tmp_path / "b")),
        "two workers": _evaluate_json("goal", tmp_path, "--n-workers", "2", "--no-save"),
    }
    _assert_bit_identical(runs)
    # the files hold the same metrics as stdout (None for NaN in both)
    name = "eval_goal_R3H5_orca-sf_seed77.json"
    saved_a = json.loads((tmp_path / "a" / name).read_text())["metrics"]
    saved_b = json.loads((tmp_path / "b" / name).read_text())["metrics"]
    assert saved_a == saved_b == json.loads(runs["first"])
    assert (tmp_path / "a" / name.replace(".json", ".csv")).read_text() == (
        tmp_path / "b" / name.replace(".json", ".csv")).read_text()


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The same tiny training run twice, and once more with its copies in 2 worker processes."""
    root = tmp_path_factory.mktemp("train")
    out: dict[str, Path] = {}
    # "initial": the same command with a budget of 0, i.e. the seeded initialisation the others start from
    for name, extra in (("a", []), ("b", []), ("cpus", ["--num-cpus", "2"]), ("initial", ["-n", "0"])):
        cli("train", *TINY, "-f", str(root / name), *extra, cwd=root)
        out[name] = root / name / "recurrent_ppo" / "R2H0-tiny_1" / "R2H0.zip"
        assert out[name].is_file()
    return out


def _state(path: Path):
    from sb3_contrib import RecurrentPPO

    import sb3_multisoc  # noqa: F401  (registers the policies)

    return RecurrentPPO.load(path, device="cpu")


def _assert_same_parameters(first: Path, second: Path, initial: Path) -> None:
    import torch

    a, b = _state(first), _state(second)
    assert a.num_timesteps == b.num_timesteps >= 256
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert sa.keys() == sb.keys()
    different = [k for k in sa if not torch.equal(sa[k], sb[k])]
    assert not different, f"parameters differ: {different}"
    # and the optimiser moved them: equal runs are not merely the seeded initialisation, untrained
    start = _state(initial)
    assert start.num_timesteps == 0
    s0 = start.policy.state_dict()
    moved = [k for k in sa if sa[k].is_floating_point() and not torch.equal(sa[k], s0[k])]
    weights = [k for k in sa if k.endswith("weight")]
    assert set(weights) <= set(moved), f"not trained: {sorted(set(weights) - set(moved))}"


@pytest.mark.slow
def test_training_with_the_same_seed_gives_identical_parameters(trained: dict[str, Path]) -> None:
    _assert_same_parameters(trained["a"], trained["b"], trained["initial"])


@pytest.mark.slow
def test_training_with_worker_processes_gives_the_same_parameters(trained: dict[str, Path]) -> None:
    _assert_same_parameters(trained["a"], trained["cpus"], trained["initial"])


@pytest.mark.slow
def test_trained_model_evaluation_is_bit_identical(trained: dict[str, Path], tmp_path: Path) -> None:
    model = str(trained["a"])
    runs = {
        "first": _evaluate_json(model, tmp_path, "--no-save"),
        "second": _evaluate_json(model, tmp_path, "--no-save"),
    }
    _assert_bit_identical(runs)
    # two workers batch other episodes together: the same episodes, up to the float effects of batched matrix
    # products on the policy's forward pass (docs/guide.md, "Evaluation"; the built-in controllers' stay bit for bit)
    first = json.loads(runs["first"])
    workers = json.loads(_evaluate_json(model, tmp_path, "--n-workers", "2", "--no-save"))
    for key in ("success_rate", "collision_rate", "timeout_rate", "n_episodes", "n_robots"):
        assert workers[key] == first[key], key
    for key, value in first.items():
        if isinstance(value, float) and value == value:  # not NaN
            assert abs(workers[key] - value) <= 1e-6 * max(1.0, abs(value)), key


#: compared bit for bit (or against a committed fixture): rerun under other CPU kernels by .ci/run
pytestmark = pytest.mark.exact
