"""benchmarks/compare.py: a benchmark run on this checkout and on a reference commit (a git worktree), side by
side, with the ratios of their figures."""

from __future__ import annotations

import subprocess
import sys

import pytest

from .helpers import ROOT, load_script

compare = load_script(ROOT / "benchmarks" / "compare.py", "benchmark_compare")


def test_flatten_names_numbers_by_their_path_and_list_items_by_their_label() -> None:
    document = {"meta": {"load": [1.5, 2]}, "results": [{"policy": "compact", "agent_steps_per_s": 3000, "ok": True},
                                                       {"x": 2.5}]}
    assert compare.flatten(document) == {"meta.load.0": 1.5, "meta.load.1": 2.0,
                                         "results.compact.agent_steps_per_s": 3000.0, "results.1.x": 2.5}
    # one policy at two thread settings: each item is named by its label and its setting
    twice = {"results": [{"policy": "compact", "threads": "1+1", "s": 1},
                         {"policy": "compact", "threads": "2", "s": 2}]}
    assert compare.flatten(twice) == {"results.compact/1+1.s": 1.0, "results.compact/2.s": 2.0}


def test_parse_json_skips_text_before_the_document() -> None:
    assert compare.parse_json("load average before: (1, 2)\n[\n {\"a\": 1}\n]\n") == [{"a": 1}]
    with pytest.raises(ValueError, match="no JSON document"):
        compare.parse_json("just text\n")


def _has_history() -> bool:
    return subprocess.run(["git", "rev-parse", "--verify", "HEAD"], cwd=ROOT, capture_output=True).returncode == 0


@pytest.mark.slow
@pytest.mark.skipif(not _has_history(), reason="not a git checkout")
def test_compare_runs_both_trees_and_prints_ratios() -> None:
    result = subprocess.run([sys.executable, "benchmarks/compare.py", "--ref", "HEAD", "--repeats", "1", "--",
                             "benchmarks/sim_throughput.py", "--settings", "R1H0", "--steps", "60", "--repeats", "1",
                             "--json"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    lines = result.stdout.splitlines()
    assert lines[1] == "| key | this | ref | this / ref |"
    row = next(line for line in lines if line.startswith("| R1H0.env_steps_per_s |"))
    assert float(row.rstrip(" |").split("|")[-1]) > 0
    worktrees = subprocess.run(["git", "worktree", "list"], cwd=ROOT, capture_output=True, text=True).stdout
    assert "sb3ms-ref-" not in worktrees  # removed afterwards


def test_compare_refuses_a_bad_reference_and_a_missing_script() -> None:
    bad = subprocess.run([sys.executable, "benchmarks/compare.py", "--ref", "no-such-commit-xyz", "--",
                          "benchmarks/sim_throughput.py", "--json"], cwd=ROOT, capture_output=True, text=True)
    assert bad.returncode == 2 and "--ref 'no-such-commit-xyz' is not a commit" in bad.stderr
    missing = subprocess.run([sys.executable, "benchmarks/compare.py", "--ref", "HEAD", "--", "benchmarks/nope.py"],
                             cwd=ROOT, capture_output=True, text=True)
    assert missing.returncode == 2 and "no such benchmark script" in missing.stderr
