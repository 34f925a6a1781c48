"""Run a benchmark on this checkout and on another commit, side by side in one run, and print the ratios.

The machine's speed drifts by up to 1.5x within an hour (docs/benchmarks.md), so a speed claim is a ratio of two
measurements taken in the same window. This script checks the reference commit out in a temporary git worktree,
then runs the benchmark alternately on this checkout and on the reference (``A B A B ...``), each run in its own
process, which imports the package (``sb3_multisoc``, ``multicrowdnav``) of its own tree. The benchmark script
itself is this checkout's for both (the same measurement of two versions of the code); ``--ref-script`` runs the
reference's own copy instead.

The benchmark must print one JSON document on stdout (``train_throughput.py --json``, ``sim_throughput.py --json``,
``eval_throughput.py --json -``). Every number in it is flattened to a dotted key (``results.0.agent_steps_per_s``);
the table gives the median over the repeats of each side and the ratio this / reference, for the keys that match
``--keys`` (a regular expression; default: throughputs and durations).

Usage::

    python benchmarks/compare.py --ref HEAD~3 [--repeats 2] [--keys REGEX] -- \\
        benchmarks/train_throughput.py --policies compact --threads 1 --json

Exit status 1 when a run fails (its stderr is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: default ``--keys``: throughputs and durations
DEFAULT_KEYS = r"(per_s|_s$|seconds|steps_s|throughput)"
#: fields that name an item of a list of results (its path segment instead of the index)
LABEL_KEYS = ("setting", "case", "label", "policy", "name", "controller")
#: fields that tell apart list items whose labels are equal (one policy measured at several thread settings)
SETTING_KEYS = ("threads",)


def flatten(value: Any, prefix: str = "") -> dict[str, float]:
    """Every number of a JSON document by its dotted path (a list item by its label field, else its index)."""
    out: dict[str, float] = {}
    if isinstance(value, dict):
        for key, item in value.items():
            out.update(flatten(item, f"{prefix}{key}."))
    elif isinstance(value, list):
        labels = [_label(item, index) for index, item in enumerate(value)]
        for index, (item, label) in enumerate(zip(value, labels, strict=True)):
            if labels.count(label) > 1:  # e.g. one policy at several thread settings: name each by its setting
                label = _label(item, index, secondary=True)
            out.update(flatten(item, f"{prefix}{label}."))
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        out[prefix[:-1]] = float(value)
    return out


def _label(item: Any, index: int, secondary: bool = False) -> str:
    """A list item's path segment: its first label field, else its index; with ``secondary``, followed by its
    setting fields (``threads``), ``/``-separated."""
    if not isinstance(item, dict):
        return str(index)
    label = next((item[k] for k in LABEL_KEYS if isinstance(item.get(k), str)), str(index))
    if not secondary:
        return label
    return "/".join([label, *(item[k] for k in SETTING_KEYS if isinstance(item.get(k), str))])


def parse_json(stdout: str) -> Any:
    """The JSON document a benchmark printed (text before it, such as a load average line, is skipped)."""
    starts = [m.start() for m in re.finditer(r"^[\[{]", stdout, flags=re.M)]
    for start in starts:
        try:
            return json.loads(stdout[start:])
        except json.JSONDecodeError:
            continue
    raise ValueError("the benchmark printed no JSON document on stdout (give it its --json flag)")


def run_side(tree: Path, script: Path, args: list[str]) -> dict[str, float]:
    """One run of ``script args`` importing the packages of ``tree``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tree), str(tree / "envs"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    result = subprocess.run([sys.executable, str(script), *args], cwd=tree, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"{script} in {tree} exited with {result.returncode}:\n{result.stderr[-4000:]}")
    return flatten(parse_json(result.stdout))


def check_imports(tree: Path) -> None:
    """Fail unless a process with ``tree`` first on its path imports that tree's packages."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(tree / "envs")]))
    code = "import sb3_multisoc, multicrowdnav; print(sb3_multisoc.__file__); print(multicrowdnav.__file__)"
    out = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, capture_output=True, text=True, check=True)
    for line in out.stdout.split():
        if not Path(line).resolve().is_relative_to(tree.resolve()):
            raise RuntimeError(f"a process in {tree} imported {line}, not its own tree's package")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ref", required=True, help="the reference commit (anything git rev-parse takes)")
    parser.add_argument("--repeats", type=int, default=2, help="runs of each side, alternating (default 2)")
    parser.add_argument("--keys", default=DEFAULT_KEYS, help=f"regex of the keys to compare (default {DEFAULT_KEYS!r})")
    parser.add_argument("--ref-script", action="store_true", help="run the reference's own copy of the script")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- SCRIPT [ARGS...] (a benchmark with --json)")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("give the benchmark after --, e.g. -- benchmarks/sim_throughput.py --json")
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats}: must be >= 1")
    try:
        keys = re.compile(args.keys)
    except re.error as error:
        parser.error(f"--keys {args.keys!r} is not a regular expression: {error}")
    script, script_args = (ROOT / command[0]).resolve(), command[1:]
    if not script.is_file():
        parser.error(f"{command[0]}: no such benchmark script in {ROOT}")
    commit = subprocess.run(["git", "rev-parse", "--verify", f"{args.ref}^{{commit}}"], cwd=ROOT, capture_output=True,
                            text=True)
    if commit.returncode != 0:
        parser.error(f"--ref {args.ref!r} is not a commit of this repository")
    sha = commit.stdout.strip()
    with tempfile.TemporaryDirectory(prefix="sb3ms-ref-") as tmp:
        tree = Path(tmp) / "ref"
        subprocess.run(["git", "worktree", "add", "--detach", "--quiet", str(tree), sha], cwd=ROOT, check=True)
        try:
            check_imports(ROOT)
            check_imports(tree)
            ref_script = tree / script.relative_to(ROOT) if args.ref_script else script
            runs: dict[str, list[dict[str, float]]] = {"this": [], "ref": []}
            try:
                for _ in range(args.repeats):
                    for side, side_tree, side_script in (("this", ROOT, script), ("ref", tree, ref_script)):
                        runs[side].append(run_side(side_tree, side_script, script_args))
                        print(f"  {side} run {len(runs[side])} done", file=sys.stderr, flush=True)
            except RuntimeError as error:
                print(error, file=sys.stderr)
                return 1
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=False)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True,
                           text=True).stdout.strip()
    print(f"this: {head.stdout.strip()}{' (with uncommitted changes)' if dirty else ''}, ref: {sha[:7]}; "
          f"{args.repeats} alternating runs each of {' '.join(command)}")
    print("| key | this | ref | this / ref |")
    print("|---|---|---|---|")
    for key in runs["this"][0]:
        if not keys.search(key) or not all(key in run for run in runs["ref"]):
            continue
        this = statistics.median(run[key] for run in runs["this"])
        ref = statistics.median(run[key] for run in runs["ref"])
        ratio = f"{this / ref:.3f}" if ref else "n/a"
        print(f"| {key} | {this:,.4g} | {ref:,.4g} | {ratio} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
