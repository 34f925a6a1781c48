"""A re-runnable mutation check: do the tests catch the bugs they guard? (issue 45; not part of CI, too slow).

Each mutation of :data:`MUTATIONS` is one exact text replacement in one module, a small and realistic bug. The
script copies the repository (without ``.git`` and ``.venv``) to a temporary folder, runs the mutation's test files
there once unmutated (they must pass), then for each mutation: applies it to the copy, runs its test files with this
interpreter (the copy first on the path, so that the copy's ``sb3_multisoc`` and ``multicrowdnav`` are imported),
and restores the module and its folder's ``__pycache__`` (numba's compiled kernels stay valid). The working tree is
never changed. A mutation is *caught* when pytest fails, *survived* when it passes, *stale* when its text is no
longer in the module (the code moved: update the list).

    .venv/bin/python scripts/mutation_check.py                 # every mutation, the tests not marked slow
    .venv/bin/python scripts/mutation_check.py --list          # the names
    .venv/bin/python scripts/mutation_check.py -k snapshot     # the mutations whose name contains "snapshot"
    .venv/bin/python scripts/mutation_check.py --slow          # with the slow tests too

It ends with ``N caught, M survived, S stale`` and exits 1 when a mutation survived (except one marked as nearly
equivalent, reported apart) or went stale.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

sys.path.insert(0, str(ROOT / "benchmarks"))
from compare import check_imports  # noqa: E402  (the check benchmarks/compare.py makes of its reference tree)

LAYOUT = "envs/multicrowdnav/scenarios/random_obstacles.py"
PLANNING = "envs/multicrowdnav/planning.py"
DISTRIBUTION = "envs/multicrowdnav/distribution.py"
SNAPSHOT = "sb3_multisoc/run/snapshot.py"
SPEC = "sb3_multisoc/run/spec.py"
PROTOCOL = "sb3_multisoc/evaluation/protocol.py"
SHIELD = "sb3_multisoc/baselines/shield.py"

LAYOUT_TESTS = ("tests/test_scenario_random.py", "tests/test_random_layouts.py")
PLANNING_TESTS = ("tests/test_waypoints.py", "tests/test_waypoint_sight.py")
DISTRIBUTION_TESTS = ("tests/test_distribution.py",)
SNAPSHOT_TESTS = ("tests/test_snapshot.py", "tests/test_untrusted_state.py")
SPEC_TESTS = ("tests/test_run_spec.py", "tests/test_overrides.py")
PROTOCOL_TESTS = ("tests/test_metrics.py", "tests/test_batched_evaluation.py", "tests/test_evaluation_loop.py")
SHIELD_TESTS = ("tests/test_shield.py",)


@dataclass(frozen=True)
class Mutation:
    """One bug: ``old`` (exactly once in ``path``) replaced by ``new``; ``tests`` are the files that guard it.

    :param name: a short unique name (``module-what``)
    :param path: the module, relative to the repository root
    :param old: the text to replace, exactly once in the module
    :param new: the text that replaces it
    :param tests: test files (relative to the root) that run for it
    :param equivalent: nearly equivalent (no behaviour a user sees changes): a survivor is reported apart
    """

    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]
    equivalent: bool = False


MUTATIONS: tuple[Mutation, ...] = (
    # ---- the random layouts (issue 45's first three rows, then the floor's size)
    Mutation("layout-connectivity-dropped", LAYOUT,
             "if np.count_nonzero(free) >= min_free and _label_count(free) == 1:",
             "if np.count_nonzero(free) >= min_free:", LAYOUT_TESTS),
    Mutation("layout-overlaps-unchecked", LAYOUT,
             "                    solid[window] = np.minimum(solid[window], own)\n", "", LAYOUT_TESTS),
    Mutation("layout-window-misses-band", LAYOUT,
             "lo = np.clip(np.floor((np.array([x0, y0]) - need + h) / cell)",
             "lo = np.clip(np.floor((np.array([x0, y0]) + h) / cell)", LAYOUT_TESTS),
    Mutation("layout-min-free-floor-dropped", LAYOUT,
             "if np.count_nonzero(free) >= min_free and _label_count(free) == 1:",
             "if _label_count(free) == 1:", LAYOUT_TESTS),
    # ---- the planner (today's: free points; the sight-line row is gone with the skip masks)
    Mutation("planning-robot-free-point-ignored", PLANNING,
             "        qx, qy = _free_point(px, py, vertex, next_vertex, prev_vertex, polygon_start, real)\n",
             "        qx, qy = px, py\n", PLANNING_TESTS),
    Mutation("planning-lead-dropped", PLANNING,
             "lead = 0.0 if robot_free else math.sqrt((qx - px) ** 2 + (qy - py) ** 2)",
             "lead = 0.0", PLANNING_TESTS),
    Mutation("planning-waypoint-through-wall", PLANNING,
             "elif robot_free or not _segment_blocked(px, py, tx, ty,",
             "elif True or not _segment_blocked(px, py, tx, ty,", PLANNING_TESTS),
    Mutation("planning-dijkstra-order", PLANNING,
             "if not done[i] and out[i] < np.inf and (best < 0 or out[i] < out[best]):",
             "if not done[i] and out[i] < np.inf and (best < 0 or out[i] > out[best]):", PLANNING_TESTS),
    Mutation("planning-dijkstra-costs", PLANNING,
             "if not done[i] and out[best] + adjacency[best, i] < out[i]:\n                out[i] = out[best] + "
             "adjacency[best, i]",
             "if not done[i] and adjacency[best, i] < out[i]:\n                out[i] = adjacency[best, i]",
             PLANNING_TESTS),
    # ---- scene distributions
    Mutation("distribution-lower-end-unchecked", DISTRIBUTION, "for end in (0, 1):", "for end in (1,):",
             DISTRIBUTION_TESTS),
    Mutation("distribution-group-stream-drops-group", DISTRIBUTION, "SCENE_STREAM, g]))", "SCENE_STREAM]))",
             DISTRIBUTION_TESTS, equivalent=True),
    Mutation("distribution-weights-ignored", DISTRIBUTION, "p=weights / weights.sum()",
             "p=np.full(len(weights), 1.0 / len(weights))", DISTRIBUTION_TESTS),
    Mutation("distribution-top-human-count-never-drawn", DISTRIBUTION,
             "rng.integers(spec.n_humans[0], spec.n_humans[1] + 1)",
             "rng.integers(spec.n_humans[0], spec.n_humans[1])", DISTRIBUTION_TESTS),
    Mutation("distribution-check-fewest-humans", DISTRIBUTION,
             "spec, spec.n_humans[1], policy,", "spec, spec.n_humans[0], policy,", DISTRIBUTION_TESTS),
    # ---- the snapshot loader
    Mutation("snapshot-memo-after-fields", SNAPSHOT,
             "            value = define(node, cls.__new__(cls), where)  # before the fields: they may refer back "
             "to it\n",
             "            value = cls.__new__(cls)\n", SNAPSHOT_TESTS),
    Mutation("snapshot-prefix-allowed", SNAPSHOT, "if canonical not in ALLOWED_CLASSES:",
             "if not canonical.startswith(('multicrowdnav', 'sb3_multisoc', 'gymnasium', 'stable_baselines3', "
             "'sb3_contrib')):", SNAPSHOT_TESTS),
    Mutation("snapshot-qualname-unchecked", SNAPSHOT,
             "if not (isinstance(cls, type) and _class_name(cls) == canonical):",
             "if not isinstance(cls, type):", SNAPSHOT_TESTS),
    Mutation("snapshot-depth-unlimited", SNAPSHOT, "if depth > MAX_DEPTH:", "if False:", SNAPSHOT_TESTS),
    Mutation("snapshot-array-key-reused", SNAPSHOT, "if key in used_keys:", "if False:", SNAPSHOT_TESTS),
    Mutation("snapshot-budget-off", SNAPSHOT, "if self.used + nbytes > MAX_ARRAY_BYTES:", "if False:",
             SNAPSHOT_TESTS),
    # ---- overrides
    Mutation("overrides-none-parent-raises", SPEC,
             "            if child is None:\n                child = node[part] = {}",
             "            if part not in node:\n                child = node[part] = {}", SPEC_TESTS),
    Mutation("overrides-sorted-by-key", SPEC,
             "    merged = copy.deepcopy(dict(base))\n    for key, value in overrides.items():",
             "    merged = copy.deepcopy(dict(base))\n    for key, value in sorted(overrides.items()):", SPEC_TESTS),
    Mutation("overrides-no-deep-merge", SPEC,
             "        if isinstance(value, Mapping) and isinstance(node.get(leaf), Mapping):",
             "        if False:", SPEC_TESTS),
    Mutation("overrides-input-changed", SPEC, "    merged = copy.deepcopy(dict(base))\n",
             "    merged = dict(base)\n", SPEC_TESTS),
    # ---- the evaluation's bookkeeping (a copy that takes its next episode)
    Mutation("protocol-returns-not-reset", PROTOCOL, "        returns[c] = 0.0\n", "", PROTOCOL_TESTS),
    Mutation("protocol-intrusions-not-reset", PROTOCOL, "        intrusions[c] = 0\n", "", PROTOCOL_TESTS),
    Mutation("protocol-min-distance-not-reset", PROTOCOL, "        min_human[c] = np.inf\n", "", PROTOCOL_TESTS),
    Mutation("protocol-episode-starts-not-set", PROTOCOL,
             "        starts[c * n_robots : (c + 1) * n_robots] = True\n", "", PROTOCOL_TESTS),
    Mutation("protocol-next-episode-seed", PROTOCOL, "_reset_copy(engine, c, seed + int(slot_episode[c]), obs)",
             "_reset_copy(engine, c, seed + c, obs)", PROTOCOL_TESTS),
    # equivalent while the engine keeps its contract (Advance.rewards: 0 for robots that were not active)
    Mutation("protocol-finished-robots-earn", PROTOCOL, "returns[was_live] += result.rewards[was_live]",
             "returns += result.rewards", PROTOCOL_TESTS, equivalent=True),
    Mutation("protocol-intrusion-per-robot-not-step", PROTOCOL,
             "/ max(1, sum(o.steps for o in group))", "/ max(1, len(group))", PROTOCOL_TESTS),
    # ---- the shield (guarded already: controls of the style)
    Mutation("shield-speed-not-clipped", SHIELD, "fast = speed > v_pref", "fast = speed > 2.0 * v_pref",
             SHIELD_TESTS),
)


def _copy_repository(target: Path) -> None:
    """The working tree (with its ``__pycache__`` folders: numba's kernels stay compiled) without git and venvs."""
    shutil.copytree(ROOT, target, symlinks=True,
                    ignore=shutil.ignore_patterns(".git", ".venv", ".pytest_cache", ".ruff_cache", "*.egg-info"))


def _pytest(copy: Path, tests: tuple[str, ...], slow: bool, timeout: float, deselect: tuple[str, ...] = (),
            first_failure: bool = True) -> tuple[int, str, list[str]]:
    """Run ``tests`` in ``copy``; ``(return code, last line, the ids of the failed tests)`` (124 on a timeout)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(copy), str(copy / "envs"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.setdefault("NUMBA_NUM_THREADS", "1")
    missing = [t for t in tests if not (copy / t).is_file()]
    if missing:
        print(f"  (not in this checkout, left out: {', '.join(missing)})", flush=True)
        tests = tuple(t for t in tests if t not in missing)
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests]
    command += ["-x"] if first_failure else []
    for test in deselect:
        command += ["--deselect", test]
    if not slow:
        command += ["-m", "not slow"]
    try:
        done = subprocess.run(command, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return 124, f"timed out after {timeout:g} s", []
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    failed = [line.split(" ", 1)[1].split(" - ")[0] for line in lines if line.startswith(("FAILED ", "ERROR "))]
    last = lines[-1] if lines else ""
    return done.returncode, last + (f" [{failed[0]}]" if failed else ""), failed


def _check_imports(copy: Path) -> None:
    """Refuse to go on when the copy's packages would not be the ones imported (the editable install wins)."""
    try:
        check_imports(copy)
    except RuntimeError as error:
        raise SystemExit(f"mutation_check: {error}; cannot go on") from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-k", dest="select", action="append", default=[],
                        help="only the mutations whose name contains this (repeat for several)")
    parser.add_argument("--list", action="store_true", help="print the mutations and exit")
    parser.add_argument("--slow", action="store_true", help="run the tests marked slow too")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per pytest run (default 600)")
    parser.add_argument("--no-baseline", action="store_true", help="skip the unmutated run of the test files")
    args = parser.parse_args(argv)
    names = [m.name for m in MUTATIONS]
    if len(set(names)) != len(names):
        raise SystemExit("mutation_check: two mutations share a name")
    chosen = [m for m in MUTATIONS if not args.select or any(part in m.name for part in args.select)]
    if args.list:
        for m in chosen:
            print(f"{m.name:45s} {m.path}{'  (nearly equivalent)' if m.equivalent else ''}")
        return 0
    if not chosen:
        raise SystemExit(f"mutation_check: no mutation name contains any of {args.select!r}; see --list")
    results: list[tuple[Mutation, str, str, float]] = []
    with tempfile.TemporaryDirectory(prefix="mutation_check_") as tmp:
        copy = Path(tmp) / "repo"
        _copy_repository(copy)
        _check_imports(copy)
        broken: tuple[str, ...] = ()
        if not args.no_baseline:
            tests = tuple(dict.fromkeys(t for m in chosen for t in m.tests))
            rc, last, failed = _pytest(copy, tests, args.slow, args.timeout, first_failure=False)
            print(f"baseline: {last}", flush=True)
            if rc != 0 and not failed:
                raise SystemExit(f"mutation_check: the unmutated tests do not run ({last}); fix them first")
            # a test that fails unmutated (work in progress elsewhere in the tree) says nothing: left out, named
            broken = tuple(failed)
            for test in broken:
                print(f"  fails unmutated, left out: {test}", flush=True)
        for m in chosen:
            module = copy / m.path
            text = module.read_text()
            if text.count(m.old) != 1:
                results.append((m, "stale", f"its text is in {m.path} {text.count(m.old)} times, not once", 0.0))
                print(f"{'stale':9s} {m.name}", flush=True)
                continue
            stat = module.stat()
            cache = module.parent / "__pycache__"
            saved = Path(tmp) / "pycache"
            if cache.is_dir():
                shutil.copytree(cache, saved)
            start = time.perf_counter()
            try:
                module.write_text(text.replace(m.old, m.new))
                rc, last, _ = _pytest(copy, m.tests, args.slow, args.timeout, broken)
            finally:
                module.write_text(text)
                os.utime(module, ns=(stat.st_atime_ns, stat.st_mtime_ns))
                if saved.is_dir():
                    shutil.rmtree(cache, ignore_errors=True)
                    shutil.move(str(saved), str(cache))
            elapsed = time.perf_counter() - start
            outcome = "survived" if rc == 0 else ("timeout" if rc == 124 else "caught")
            results.append((m, outcome, last, elapsed))
            print(f"{outcome:9s} {m.name:45s} {elapsed:6.1f} s  {last}", flush=True)
    caught = sum(r[1] in ("caught", "timeout") for r in results)
    survived = [r[0] for r in results if r[1] == "survived"]
    stale = [r[0] for r in results if r[1] == "stale"]
    real = [m for m in survived if not m.equivalent]
    print(f"\n{caught} caught, {len(survived)} survived ({len(survived) - len(real)} nearly equivalent), "
          f"{len(stale)} stale, of {len(results)} mutations")
    for m in survived:
        print(f"  survived: {m.name}{' (nearly equivalent)' if m.equivalent else ''}")
    for m in stale:
        print(f"  stale: {m.name} ({m.path})")
    return 1 if real or stale else 0


if __name__ == "__main__":
    sys.exit(main())
