"""``sb3-multisoc grid`` on its two backends (sb3_multisoc.run.distributed): the same table from ``local`` and from a
real two-node Ray cluster started here on 127.0.0.1; partial tables while cells are pending, after a stop and
after failures; every failing cell reported and retried exactly once; clear errors for bad backend choices."""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import make_controller_factory
from sb3_multisoc.evaluation.reporting import FAILED, PENDING, GridFailed, run_grid
from sb3_multisoc.experiments import grid as reporting
from sb3_multisoc.run.distributed import MAX_ATTEMPTS, Cell, run_cells

from .conftest import require_dev

PRETRAINED = Path(reporting.__file__).resolve().parents[1] / "pretrained"
RAY_TOKEN = secrets.token_hex(32)


def write_grid(tmp_path: Path, models: dict[str, str], train: dict | None = None) -> Path:
    """2 small conditions, 3 short episodes each."""
    spec = {
        "title": "Backends", "episodes": 3, "seed": 1000, "max_steps": 40, "models": models,
        "conditions": {"R1H2": {"robots": 1, "humans": 2}, "R2H2": {"robots": 2, "humans": 2, "human_policy": "sf"}},
        "paper": {"R2H2": {"paper: X": {"success_rate": 0.5}}},
    }
    if train:
        spec["train"] = train
    grid = tmp_path / "grid.yml"
    grid.write_text(yaml.safe_dump(spec, sort_keys=False))
    return grid


def broken_model(tmp_path: Path) -> str:
    """A ``.zip`` that is no model: its evaluate cells fail at every attempt."""
    path = tmp_path / "broken.zip"
    path.write_bytes(b"not a zip file")
    return str(path)


def rows(text: str) -> dict[tuple[str, str], list[str]]:
    """The table's rows by (test, model): the metric cells."""
    table = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| R"):
            table[cells[0], cells[1]] = cells[2:]
    return table


# --- the local backend ----------------------------------------------------------------------------------------


def test_local_partial_table_failures_and_one_retry(tmp_path: Path) -> None:
    grid = write_grid(tmp_path, {"goal": "goal", "orca": "orca", "broken": broken_model(tmp_path)})
    out = tmp_path / "table.md"
    seen: list[tuple[str, str]] = []  # each report with the table on disk at that moment
    with pytest.raises(GridFailed) as failed:
        run_grid(grid, out=out, report=lambda message: seen.append((message, out.read_text())))
    # each broken cell: reported twice (the retry, then giving up); the other cells went on
    names = ["evaluate 'broken' on 'R1H2'", "evaluate 'broken' on 'R2H2'"]
    assert [m.split(" failed")[0] for m, _ in seen] == [f"cell {n}" for n in names for _ in range(MAX_ATTEMPTS)]
    assert "(attempt 1 of 2)" in seen[0][0] and seen[0][0].endswith("retrying")
    assert "(attempt 2 of 2)" in seen[1][0] and seen[1][0].endswith("giving up")
    assert "broken.zip" in seen[0][0]
    assert sorted(failed.value.failures) == sorted(names)
    assert str(failed.value).startswith("2 of 6 grid cells failed")
    # at the first failure the table showed the two finished cells and "…" for the pending ones
    first = rows(seen[0][1])
    assert "%" in first["R1H2 (orca)", "goal"][0] and "%" in first["R1H2 (orca)", "orca"][0]
    assert first["R1H2 (orca)", "broken"][0] == PENDING
    assert all(cell == PENDING for cell in first["R2H2 (sf)", "orca"])
    assert first["R2H2 (sf)", "paper: X"][0] == "50.0%"
    # the final table: numbers for the good cells, "failed" for the broken ones, the same as returned
    final = rows(out.read_text())
    assert final["R1H2 (orca)", "broken"] == [FAILED] + ["-"] * 8 and final["R2H2 (sf)", "broken"][0] == FAILED
    assert all("%" in final[c, m][0] for c in ("R1H2 (orca)", "R2H2 (sf)") for m in ("goal", "orca"))
    assert out.read_text().endswith(failed.value.table + "\n") and PENDING not in out.read_text()


def test_local_stopped_grid_keeps_a_partial_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    grid = write_grid(tmp_path, {"goal": "goal", "orca": "orca"})
    out = tmp_path / "table.md"
    calls = []
    evaluate_cell = reporting._evaluate_cell

    def stopped_at_the_third(args: dict, *trained: dict) -> dict:
        calls.append(args["label"])
        if len(calls) == 3:
            raise KeyboardInterrupt  # Ctrl-C: not a cell failure, no retry
        return evaluate_cell(args, *trained)

    monkeypatch.setattr(reporting, "_evaluate_cell", stopped_at_the_third)
    with pytest.raises(KeyboardInterrupt):
        run_grid(grid, out=out)
    table = rows(out.read_text())
    assert len(calls) == 3
    assert "%" in table["R1H2 (orca)", "goal"][0] and "%" in table["R1H2 (orca)", "orca"][1]
    assert table["R2H2 (sf)", "goal"] == [PENDING] * 9 and table["R2H2 (sf)", "orca"] == [PENDING] * 9
    assert "# Backends" in out.read_text()


def flaky(args: dict) -> int:
    """Fails on its first run: the marker file does not exist yet."""
    marker = Path(args["marker"])
    with open(marker.with_suffix(".log"), "a") as log:
        log.write("run\n")
    if not marker.exists():
        marker.touch()
        raise OSError("first run fails")
    return 1


def always_fails(args: dict) -> int:
    raise ValueError(f"bad value {args['value']!r}")


def add_one(args: dict, previous: int) -> int:
    return previous + 1


def test_run_cells_retries_once_and_skips_what_needs_a_failed_cell(tmp_path: Path) -> None:
    cells = [
        Cell("flaky", flaky, {"marker": str(tmp_path / "flaky")}),
        Cell("after flaky", add_one, after=("flaky",)),
        Cell("bad", always_fails, {"value": 3}),
        Cell("after bad", add_one, after=("bad",)),
    ]
    reports: list[str] = []
    done: list[str] = []
    outcomes = run_cells(cells, on_result=lambda o: done.append(o.cell.name), report=reports.append)
    assert (tmp_path / "flaky.log").read_text() == "run\nrun\n"  # ran exactly twice
    assert outcomes["flaky"].ok and outcomes["flaky"].attempts == 2 and outcomes["after flaky"].result == 2
    assert outcomes["bad"].error == "ValueError: bad value 3" and outcomes["bad"].attempts == MAX_ATTEMPTS
    assert outcomes["after bad"].error == "not run: bad failed" and outcomes["after bad"].attempts == 0
    assert done == ["flaky", "after flaky", "bad", "after bad"]
    assert reports == ["cell flaky failed (attempt 1 of 2): OSError: first run fails; retrying",
                       "cell bad failed (attempt 1 of 2): ValueError: bad value 3; retrying",
                       "cell bad failed (attempt 2 of 2): ValueError: bad value 3; giving up"]


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"backend": "dask"}, ["backend='dask'", "local, ray"]),
        ({"backend": "local", "address": "127.0.0.1:6379"}, ["address='127.0.0.1:6379'", "backend='ray'"]),
        ({"backend": "ray", "address": " "}, ["address=' '", "HOST:PORT"]),
    ],
)
def test_bad_backend_choices_are_named(tmp_path: Path, kwargs: dict, words: list[str]) -> None:
    grid = write_grid(tmp_path, {"goal": "goal"})
    with pytest.raises(ValueError) as error:
        run_grid(grid, **kwargs)
    assert all(word in str(error.value) for word in words), str(error.value)
    with pytest.raises(ValueError):
        run_cells([Cell("a", add_one)], **kwargs)


def test_bad_cells_are_named() -> None:
    with pytest.raises(ValueError, match="'a' is used twice"):
        run_cells([Cell("a", add_one), Cell("a", add_one)])
    with pytest.raises(ValueError, match=r"names \['b'\], which are not earlier cells"):
        run_cells([Cell("a", add_one, after=("b",)), Cell("b", add_one)])
    with pytest.raises(ValueError, match="num_cpus=0 must be an integer >= 1"):
        run_cells([Cell("a", add_one, num_cpus=0)])


def test_bad_condition_fails_before_any_cell(tmp_path: Path) -> None:
    grid = tmp_path / "grid.yml"
    grid.write_text(yaml.safe_dump({"episodes": 1, "models": {"goal": "goal"},
                                    "conditions": {"R1H2": {"robots": 1, "humans": 2, "time_step": -1.0}}}))
    with pytest.raises(ValueError, match=r"condition 'R1H2': time_step=-1.0 is out of range"):
        run_grid(grid, out=tmp_path / "table.md")
    assert not (tmp_path / "table.md").exists()


def test_missing_ray_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(ValueError, match=r"pip install 'sb3-multisoc\[ray\]'"):
        run_cells([Cell("a", add_one)], backend="ray")


def test_evaluate_cell_loads_a_trained_model_from_its_bytes() -> None:
    """What a Ray evaluate cell does with a model trained on another machine: the path does not exist here."""
    files = {"demo.zip": (PRETRAINED / "demo.zip").read_bytes(),
             "vecnormalize.pkl": (PRETRAINED / "vecnormalize.pkl").read_bytes()}
    overrides = {"max_steps": 20, "human": {"policy": "orca"}}
    args = {"condition": "R1H2", "label": "demo", "model": "unused", "env_id": "R1H2", "episodes": 2, "seed": 7,
            "n_workers": 1, "overrides": overrides, "progress": False}
    metrics = reporting._evaluate_cell(args, {"model": "/nowhere/on/this/machine/demo.zip", "files": files})
    expected = evaluate(make_controller_factory(str(PRETRAINED / "demo.zip")), "R1H2", n_episodes=2, seed=7,
                        **overrides).metrics
    assert {k: repr(v) for k, v in metrics.items()} == {k: repr(v) for k, v in expected.items()}
    assert metrics["n_episodes"] == 2


# --- a real Ray cluster: a head and one more node on 127.0.0.1 -------------------------------------------------


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _stop(process: subprocess.Popen) -> None:
    """Stop a ``ray start --block`` that this test started: SIGTERM makes it stop the Ray processes it
    started; its process group is killed if it hangs."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=10)


@pytest.fixture
def ray_cluster(monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """The address of a 2-node Ray cluster (1 CPU each) on 127.0.0.1, with both nodes up.

    The nodes are ``ray start --block`` processes of this test, stopped by their process ids at the end
    (``ray stop`` would stop every Ray process of this machine, other people's too). Ray's socket paths must
    be short, hence a temporary directory directly under /tmp.
    """
    ray = require_dev("ray")
    temp_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    # Ray's token authentication: the nodes and this driver share a throwaway token (one per test process: the
    # driver keeps the first token it loads)
    monkeypatch.setenv("RAY_AUTH_TOKEN", RAY_TOKEN)
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    ray_cli = str(Path(sys.executable).with_name("ray"))
    port = _free_port()
    address = f"127.0.0.1:{port}"
    common = ["--block", "--num-cpus=1", "--object-store-memory=100000000", "--node-ip-address=127.0.0.1"]
    processes: list[subprocess.Popen] = []
    logs: list = []

    def start(name: str, *args: str) -> None:
        log = open(Path(temp_dir) / f"{name}.log", "w")
        logs.append(log)
        processes.append(subprocess.Popen([ray_cli, "start", *common, *args], env=env, cwd=temp_dir, stdout=log,
                                          stderr=subprocess.STDOUT, start_new_session=True))

    def log_tail() -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in sorted(Path(temp_dir).glob("*.log")))

    try:
        t0 = time.perf_counter()
        start("head", "--head", f"--port={port}", "--include-dashboard=false", f"--temp-dir={temp_dir}")
        deadline = time.monotonic() + 90
        while True:  # the head's GCS port accepts connections once it is up
            assert processes[0].poll() is None, f"ray start --head exited\n{log_tail()}"
            assert time.monotonic() < deadline, f"the Ray head did not start within 90 s\n{log_tail()}"
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=1):
                break
            time.sleep(0.2)
        start("worker", f"--address={address}")
        ray.init(address=address)
        while sum(bool(node["Alive"]) for node in ray.nodes()) < 2:
            assert processes[1].poll() is None, f"ray start --address exited\n{log_tail()}"
            assert time.monotonic() < deadline, f"the second Ray node did not join within 90 s\n{log_tail()}"
            time.sleep(0.2)
        print(f"2-node Ray cluster up in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        ray.shutdown()  # the grid connects by itself, as `sb3-multisoc grid --backend ray --address` does
        yield address
    finally:
        if ray.is_initialized():
            ray.shutdown()
        for process in reversed(processes):
            _stop(process)
        for log in logs:
            log.close()
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.slow
def test_ray_cluster_gives_the_local_table(ray_cluster: str, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """Built-in controllers, a failing model and a model trained by the grid itself (its evaluate cells wait for
    the train cell), over 2 conditions: the same table, failures and retries on both backends."""
    import ray

    monkeypatch.chdir(tmp_path)  # the train cells write logs/ here, on both backends
    train = {"tiny": {"env": "R2H0-tiny", "n_timesteps": 256, "seed": 0, "device": "cpu", "num_threads": 1}}
    models = {"goal": "goal", "orca": "orca", "broken": broken_model(tmp_path), "tiny": "not_trained_yet/tiny.zip"}
    grid = write_grid(tmp_path, models, train)
    out = tmp_path / "table.md"
    results = {}
    for backend in ("local", "ray"):
        reports: list[str] = []
        t0 = time.perf_counter()
        with pytest.raises(GridFailed) as failed:
            run_grid(grid, out=out, backend=backend, address=ray_cluster if backend == "ray" else None,
                     report=reports.append)
        print(f"{backend}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        results[backend] = (out.read_bytes(), failed.value.table, failed.value.failures, sorted(reports))
    assert not ray.is_initialized()  # run_grid connected to the address and disconnected at the end
    local, on_ray = results["local"], results["ray"]
    assert on_ray[0] == local[0], f"local:\n{local[1]}\nray:\n{on_ray[1]}"
    assert on_ray[1:] == local[1:]
    assert sorted(local[2]) == ["evaluate 'broken' on 'R1H2'", "evaluate 'broken' on 'R2H2'"]
    assert len(local[3]) == 2 * MAX_ATTEMPTS and all("broken.zip" in report for report in local[3])
    table = rows(local[1])
    assert "%" in table["R1H2 (orca)", "tiny"][0] and "%" in table["R2H2 (sf)", "orca"][0]
    assert table["R2H2 (sf)", "broken"][0] == FAILED
    # both trainings ran in this directory: the Ray task got the path resolved here, not its worker's directory
    assert len(list((tmp_path / "logs" / "recurrent_ppo").glob("R2H0-tiny_*/R2H0.zip"))) == 2


@pytest.mark.slow
def test_ray_without_its_token_is_one_line_and_no_table(ray_cluster: str, tmp_path: Path) -> None:
    """A driver without the cluster's authentication token: one line naming the address and Ray's reason (exit
    status 2), and no placeholder table left behind."""
    grid = write_grid(tmp_path, {"goal": "goal"})
    out = tmp_path / "table.md"
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "RAY_ADDRESS")}
    env.update(HOME=str(tmp_path), RAY_AUTH_MODE="token", RAY_USAGE_STATS_ENABLED="0")
    result = subprocess.run([sys.executable, "-m", "sb3_multisoc", "grid", str(grid), "--out", str(out),
                             "--backend", "ray", "--address", ray_cluster], env=env, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, (result.stdout[-1000:], result.stderr[-2000:])
    assert "Traceback" not in result.stderr, result.stderr[-3000:]
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("sb3-multisoc grid: error: could not connect to the Ray cluster at address="), last
    assert ray_cluster in last and "AuthenticationError" in last and "token" in last, last
    assert not out.exists()


def test_model_entries_set_the_env_of_their_cells(tmp_path: Path) -> None:
    """``env_kwargs`` of a model entry overrides its cells' config (what a model trained with wall rays needs)."""
    grid = tmp_path / "grid.yml"

    def write(entry: object) -> None:
        grid.write_text(yaml.safe_dump({
            "episodes": 2, "models": {"plain": "orca-full", "slow": entry},
            "conditions": {"R1H3": {"robots": 1, "humans": 3}}}))

    write({"model": "orca-full", "env_kwargs": {"robot.v_pref": 0.5}})
    table = rows(run_grid(grid))
    plain, slow = table[("R1H3 (orca)", "plain")], table[("R1H3 (orca)", "slow")]
    assert plain != slow  # the slower robots take longer: another row
    for entry, words in (({"model": "orca-full", "env_kwargs": ["robot.v_pref"]}, ["'slow'", "env_kwargs"]),
                         ({"model": "orca-full", "env_kwargs": {"robot.v_prf": 0.5}},
                          ["'slow'", "v_prf", "Did you mean"])):
        write(entry)
        with pytest.raises(ValueError) as error:
            run_grid(grid)
        assert all(word in str(error.value) for word in words), str(error.value)
