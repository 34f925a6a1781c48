"""A run directory's resumable state is data that someone may have sent: reading it runs no code, allocates nothing
implausible, and whatever is wrong with it ends in one line naming the file (issue 44).

Every crafted state is a real saved state (a tiny run of ``tests/test_resume.py``'s entry, stopped after its first
rollout) with one thing changed.
"""

from __future__ import annotations

import copy
import json
import pickle
import shutil
import subprocess
import sys
import tracemalloc
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from sb3_contrib.common.recurrent.type_aliases import RNNStates

import multicrowdnav
from sb3_multisoc import make_vec_env
from sb3_multisoc.run import snapshot
from sb3_multisoc.run.resume import RESUME_DIR, _simulator, migrate_resume_state, read_resume_state
from sb3_multisoc.run.snapshot import to_data
from sb3_multisoc.run.training import train

from .test_resume import COMMON, ENTRY, TRAINING_STATES, VERSION_1_RUN

POPEN = "sb3_multisoc.policies.kernels:th.cuda._memory_viz.subprocess.Popen"


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real run directory with its resumable state (128 agent-steps)."""
    folder = tmp_path_factory.mktemp("saved")
    config = folder / "resume.yml"
    config.write_text(yaml.safe_dump(ENTRY))
    return train(env="resume-test", config_file=str(config), log_folder=str(folder / "logs"), stop_at=1,
                 **{**COMMON, "eval_freq": 0})


@pytest.fixture()
def run(tmp_path: Path, saved_run: Path) -> Path:
    """A copy of :func:`saved_run` to craft."""
    return Path(shutil.copytree(saved_run, tmp_path / "run"))


def document(run: Path) -> dict[str, Any]:
    return json.loads((run / RESUME_DIR / "state.json").read_text())


def rewrite(run: Path, edit: Callable[[dict[str, Any]], Any]) -> None:
    """Apply ``edit`` to the parsed ``state.json`` of ``run`` and write it back."""
    doc = document(run)
    edit(doc)
    (run / RESUME_DIR / "state.json").write_text(json.dumps(doc))


def entry(node: dict[str, Any], key: str) -> list:
    """The ``[key, value]`` pair of a dict node."""
    return next(pair for pair in node["items"] if pair[0] == key)


def part(doc: dict[str, Any], name: str) -> list:
    """The ``[key, value]`` pair of the state's part ``name`` (the tree's top level is a dict node)."""
    return entry(doc["tree"], name)


def nodes(tree: Any) -> list[dict[str, Any]]:
    """Every tagged node of ``tree``, depth first."""
    found, stack = [], [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            if "$" in node:
                found.append(node)
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return found


def refused(run: Path, pattern: str) -> str:
    """The one-line ValueError that reading the state of ``run`` ends in, matching ``pattern``."""
    with pytest.raises(ValueError, match=pattern) as error:
        read_resume_state(run / RESUME_DIR)
    message = str(error.value)
    assert "\n" not in message and str(run / RESUME_DIR) in message, message
    return message


# ------------------------------------------------------------------------------------------------- hole 1: classes

def popen(ident: int, target: Path) -> dict[str, Any]:
    return {"$": "namedtuple", "id": ident, "class": POPEN,
            "items": [{"$": "list", "id": ident + 1, "items": ["touch", str(target)]}]}


def test_the_popen_namedtuple_in_the_tree_is_refused_and_runs_nothing(run: Path, tmp_path: Path) -> None:
    pwned = tmp_path / "PWNED"
    rewrite(run, lambda doc: doc["tree"]["items"].append(["x", popen(900001, pwned)]))
    index = len(document(run)["tree"]["items"]) - 1
    message = refused(run, rf"tree.items\[{index}\]\[1\].class: class '{POPEN}' is not one that a state may hold")
    assert "ALLOWED_CLASSES" in message
    assert not pwned.exists()


def test_the_popen_namedtuple_inside_the_model_part_is_refused(run: Path, tmp_path: Path) -> None:
    pwned = tmp_path / "PWNED"
    rewrite(run, lambda doc: part(doc, "model")[1]["items"].append(["_last_obs", popen(900001, pwned)]))
    refused(run, r"tree.items\[1\]\[1\].items\[\d+\]\[1\].class: class .*Popen' is not one")
    assert not pwned.exists()


@pytest.mark.slow
def test_train_i_refuses_the_popen_state_with_one_line_and_leaves_resume_whole(run: Path, tmp_path: Path) -> None:
    pwned = tmp_path / "PWNED"
    rewrite(run, lambda doc: doc["tree"]["items"].append(["x", popen(900001, pwned)]))
    before = {p.name: p.read_bytes() for p in (run / RESUME_DIR).iterdir()}
    result = subprocess.run([sys.executable, "-m", "sb3_multisoc", "train", "-i", str(run), "--verbose", "0"],
                            cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "is not one that a state may hold" in lines[0], lines
    assert not pwned.exists()
    assert {p.name: p.read_bytes() for p in (run / RESUME_DIR).iterdir()} == before


def test_a_field_that_would_shadow_a_method_is_refused(run: Path) -> None:
    def edit(doc: dict) -> None:
        part(doc, "simulator")[1]["fields"]["step"] = 5

    rewrite(run, edit)
    refused(run, r"tree.items\[2\]\[1\].fields: field 'step' is not data of BatchedMultiCrowdNav")


def test_every_scenario_and_human_policy_writes_only_classes_of_the_table() -> None:
    """The writer refuses a class outside :data:`ALLOWED_CLASSES`: the simulators of every scenario and human policy
    (with obstacles, waypoints and a scene mixture on the way) can be saved."""
    policies = multicrowdnav.HUMAN_POLICIES
    settings = [{"scenario": name, "n_humans": 0 if name == "multi_robot" else 3,
                 "human": {"policy": policies[i % len(policies)]}} for i, name in enumerate(multicrowdnav.SCENARIOS)]
    settings[0].update(obstacles=[{"center": [0.5, 0.5], "radius": 0.3}], robot={"waypoints": True})
    settings.append({"scenes": {"scenes": [{"scenario": "doorway", "n_humans": [1, 3],
                                            "human_policies": list(policies)},
                                           {"scenario": "random_obstacles", "n_humans": [1, 2]}],
                                "robots": [1, 2], "copies_per_engine": 1}})
    seen: set[str] = set()
    for kwargs in settings:
        venv = make_vec_env("R2H3", n_copies=2, seed=0, **kwargs)
        venv.reset()
        for _ in range(3):
            venv.step(np.stack([venv.action_space.sample() for _ in range(venv.num_envs)]))
        tree, _ = to_data(_simulator(venv).venv)  # raises for a class outside the table
        seen |= {node["class"] for node in nodes(tree) if "class" in node}
        venv.close()
    assert seen <= snapshot.ALLOWED_CLASSES
    assert "multicrowdnav.distribution:SceneMixtureEngine" in seen and "multicrowdnav.planning:WaypointPlanner" in seen


@pytest.mark.skipif(not TRAINING_STATES, reason="no training_state/ in this checkout")
def test_the_committed_states_name_only_classes_of_the_table_or_its_aliases() -> None:
    names = {node["class"] for folder in TRAINING_STATES
             for node in nodes(json.loads((folder / "state.json").read_text())["tree"]) if "class" in node}
    assert names and names <= snapshot.ALLOWED_CLASSES | set(snapshot.CLASS_ALIASES)


# ---------------------------------------------------------------------------------------- hole 2: pickled states

class _Touch:
    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self) -> tuple:
        return (subprocess.call, (["touch", str(self.target)],))


def pickled_run(run: Path, pwned: Path) -> Path:
    """``run`` with a version-1 layout whose ``state.pkl`` runs ``touch`` when unpickled."""
    folder = run / RESUME_DIR
    for name in ("state.json", "state.npz"):
        (folder / name).unlink()
    (folder / "state.pkl").write_bytes(pickle.dumps({"version": 1, "x": _Touch(pwned)}))
    return folder


PICKLED = r"state.pkl is a pickled version-1 resumable state, and unpickling a file runs whatever code it names"


def test_a_pickled_state_is_never_unpickled_by_reading_or_migrating_without_trust(run: Path, tmp_path: Path) -> None:
    pwned = tmp_path / "PWNED"
    folder = pickled_run(run, pwned)
    message = refused(run, PICKLED)
    assert message.endswith(f"convert it to data with: sb3-multisoc migrate {run} --trust-pickle")
    with pytest.raises(ValueError, match=PICKLED):
        migrate_resume_state(folder)
    with pytest.raises(ValueError, match=PICKLED):
        train(trained_agent=str(run), verbose=0)
    assert not pwned.exists() and (folder / "state.pkl").is_file()


@pytest.mark.slow
def test_the_cli_refuses_a_pickled_state_and_migrates_a_trusted_one(run: Path, tmp_path: Path) -> None:
    pwned = tmp_path / "PWNED"
    pickled_run(run, pwned)

    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "sb3_multisoc", *args], cwd=tmp_path, capture_output=True,
                              text=True, timeout=300)

    for args in (["train", "-i", str(run)], ["migrate", str(run)]):
        result = cli(*args)
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1, result.stderr[-2000:]
        assert "pickled version-1" in lines[0] and f"sb3-multisoc migrate {run} --trust-pickle" in lines[0]
    assert not pwned.exists()
    trusted = Path(shutil.copytree(VERSION_1_RUN, tmp_path / "v1"))
    result = cli("migrate", str(trusted), "--trust-pickle")
    assert result.returncode == 0, result.stderr[-2000:]
    assert sorted(p.name for p in (trusted / RESUME_DIR).iterdir()) == ["model.zip", "state.json", "state.npz"]
    assert read_resume_state(trusted / RESUME_DIR)["num_timesteps"] == 384


# ------------------------------------------------------------------------------------------- resource limits

def replace_member(run: Path, key: str, write: Callable[[zipfile.ZipFile, str], None]) -> None:
    """Rewrite ``state.npz`` of ``run`` with its member ``key`` written by ``write(archive, name)``."""
    path = run / RESUME_DIR / "state.npz"
    with zipfile.ZipFile(path) as old:
        members = {info.filename: old.read(info) for info in old.infolist()}
    with zipfile.ZipFile(path, "w") as new:
        for name, data in members.items():
            if name == f"{key}.npy":
                write(new, name)
            else:
                new.writestr(name, data)


def npy_header(shape: tuple[int, ...], dtype: str) -> bytes:
    import io

    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def peak_of_refusal(run: Path, pattern: str) -> int:
    """Bytes that the refused read of ``run``'s state took at its peak (Python and numpy allocations)."""
    tracemalloc.start()
    try:
        refused(run, pattern)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def first_array(doc: dict[str, Any], name: str = "rng") -> dict[str, Any]:
    return next(node for node in nodes(part(doc, name)[1]) if node["$"] in ("array", "tensor"))


def test_a_header_claiming_shape_1e13_is_refused_before_allocating(run: Path) -> None:
    key = first_array(document(run))["key"]
    replace_member(run, key, lambda z, name: z.writestr(name, npy_header((10**13,), "<f8") + bytes(64)))
    claims = (rf"member '{key}' claims shape \(10000000000000,\) and dtype float64 \(80000000000000 bytes\), "
              r"but holds 64 bytes of data")
    assert peak_of_refusal(run, claims) < 50 * 2**20
    # a state written before the tree recorded shapes: the same
    rewrite(run, lambda doc: [first_array(doc).pop(k) for k in ("shape", "dtype")])
    assert peak_of_refusal(run, claims) < 50 * 2**20


def test_a_member_of_another_shape_than_the_tree_records_is_refused(run: Path) -> None:
    node = first_array(document(run))
    replace_member(run, node["key"], lambda z, name: z.writestr(name, npy_header((8,), "<f8") + bytes(64)))
    refused(run, rf"member '{node['key']}' has shape \(8,\) and dtype float64; the tree records "
                 rf"\({node['shape'][0]},\) and {np.dtype(node['dtype'])}")


def test_a_deflated_member_that_inflates_a_thousandfold_is_refused_before_inflating(run: Path) -> None:
    """The issue's 4 MB ``state.npz`` of a deflated array of shape (2**29,): here 64 MiB of zeros in 64 kB."""
    doc = document(run)
    node = first_array(doc)
    node.update(shape=[2**23], dtype="<f8")
    (run / RESUME_DIR / "state.json").write_text(json.dumps(doc))

    def write(archive: zipfile.ZipFile, name: str) -> None:
        info = zipfile.ZipInfo(name)
        info.compress_type = zipfile.ZIP_DEFLATED
        with archive.open(info, "w") as handle:
            handle.write(npy_header((2**23,), "<f8"))
            zeros = bytes(2**20)
            for _ in range(64):
                handle.write(zeros)

    replace_member(run, node["key"], write)
    info = zipfile.ZipFile(run / RESUME_DIR / "state.npz").getinfo(f"{node['key']}.npy")
    assert info.file_size > 500 * info.compress_size
    peak = peak_of_refusal(run, rf"state.npz: not a readable .npz archive \(member '{node['key']}.npy' claims "
                                rf"{info.file_size} bytes, from {info.compress_size} bytes")
    assert peak < 50 * 2**20


def test_arrays_past_the_state_budget_are_refused(run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(snapshot, "MAX_ARRAY_BYTES", 10_000)
    refused(run, r"would take .* MiB, past the 0 MiB that the arrays of a state may take in all")


@pytest.mark.parametrize(("dtype", "data"), [("<c16", bytes(16)), ("<U2", bytes(8)), ("|O", bytes(8)),
                                              ("<M8[s]", bytes(8))])
def test_members_of_a_dtype_that_is_not_numeric_are_refused(run: Path, dtype: str, data: bytes) -> None:
    rewrite(run, lambda doc: [first_array(doc).pop(k) for k in ("shape", "dtype")])
    key = first_array(document(run))["key"]
    replace_member(run, key, lambda z, name: z.writestr(name, npy_header((1,), dtype) + data))
    refused(run, rf"member '{key}' has dtype .*\(allowed kinds: 'biuf'\)")


def test_a_json_file_past_its_limit_is_refused_unread(run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(snapshot, "MAX_JSON_BYTES", 1000)
    refused(run, r"state.json: not readable as JSON \(\d+ bytes, more than the 1000 a state may have\)")


# ----------------------------------------------------------------------------------------- malformed states

def scalar_node(doc: dict[str, Any]) -> dict[str, Any]:
    return next(node for node in nodes(doc["tree"]) if node["$"] == "scalar")


def set_part(name: str, value: Any) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        part(doc, name)[1] = value
    return edit


def drop_part(name: str) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        doc["tree"]["items"].remove(part(doc, name))
    return edit


def without(tag: str, key: str) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        del next(node for node in nodes(doc["tree"]) if node["$"] == tag)[key]
    return edit


def nested(levels: int) -> dict[str, Any]:
    node: dict[str, Any] = {"$": "list", "id": 10**6, "items": []}
    for i in range(1, levels):
        node = {"$": "list", "id": 10**6 + i, "items": [node]}
    return node


MALFORMED = {
    "num_timesteps a list": (set_part("num_timesteps", {"$": "list", "id": 10**6, "items": [1]}),
                             r"state\['num_timesteps'\] is \[1\], not an agent-step count"),
    "num_timesteps inf": (set_part("num_timesteps", {"$": "float", "value": "inf"}),
                          r"state\['num_timesteps'\] is inf, not an agent-step count"),
    "num_timesteps a bare NaN": (set_part("num_timesteps", float("nan")), r"nan is written as a 'float' node"),
    "num_timesteps a float string": (set_part("num_timesteps", {"$": "float", "value": "1e999"}),
                                     r"float '1e999' is not 'nan', 'inf' or '-inf'"),
    "simulator missing": (drop_part("simulator"), r"the state has no \['simulator'\]"),
    "rng missing": (drop_part("rng"), r"the state has no \['rng'\]"),
    "rng of another generator": (lambda doc: entry(part(doc, "rng")[1], "python")[1]["items"].pop(),
                                 r"state\['rng'\]\['python'\] is not a state of python's generator"),
    "dtype zz9": (lambda doc: scalar_node(doc).update(dtype="zz9"), r"dtype 'zz9' is not a numpy dtype"),
    "dtype of objects": (lambda doc: scalar_node(doc).update(dtype="|O"), r"dtype '\|O' is not allowed"),
    "a bad slice": (lambda doc: doc["tree"]["items"].append(["x", {"$": "slice", "items": ["a", 1, 2]}]),
                    r"a slice is \[start, stop, step\] of ints or null"),
    "300-deep tagged nesting": (lambda doc: doc["tree"]["items"].append(["x", nested(300)]),
                                r"the tree nests deeper than 200 levels"),
    "an unknown tag": (lambda doc: doc["tree"]["items"].append(["x", {"$": "eval", "id": 10**6}]),
                       r"tree.items\[\d+\]\[1\]: unknown tag 'eval'"),
    "a node without its id": (without("list", "id"), r"a 'list' node without 'id'"),
    "an array without its key": (without("array", "key"), r"a 'array' node without 'key'"),
    "an array key not in the npz": (lambda doc: first_array(doc).update(key="a9999"),
                                    r"array 'a9999' is not in state.npz"),
    "an array used twice": (lambda doc: [first_array(doc, "model").update(key=first_array(doc)["key"]),
                                         [first_array(doc, "model").pop(k) for k in ("shape", "dtype")]],
                            r"array 'a\d+' is referred to twice \(a shared array is a 'ref' node\)"),
    "a reference to no id": (lambda doc: doc["tree"]["items"].append(["x", {"$": "ref", "id": 123456789}]),
                             r"refers to id 123456789, which no node before it defines"),
    "an id defined twice": (lambda doc: doc["tree"]["items"].append(["x", {"$": "list", "id": 0, "items": []}]),
                            r"id 0 is defined twice"),
    "a dict key that is a list": (lambda doc: doc["tree"]["items"].append(
        [{"$": "list", "id": 10**6, "items": []}, 1]), r"a list cannot be a key"),
    "model.policy: 5": (lambda doc: part(doc, "model")[1]["items"].append(["policy", 5]),
                        r"state\['model'\] holds \['policy'\]; a state sets only the algorithm's"),
    "model a number": (set_part("model", 5), r"state\['model'\] holds int"),
    "normalize with a new key": (lambda doc: part(doc, "normalize")[1]["items"].append(["venv", None]),
                                 r"state\['normalize'\] holds \['venv'\]"),
    "simulator a list": (set_part("simulator", {"$": "list", "id": 10**6, "items": []}),
                         r"state\['simulator'\] is a list, not the batched simulators"),
    "a namedtuple of another length": (lambda doc: next(
        n for n in nodes(doc["tree"]) if n["$"] == "namedtuple")["items"].pop(), r"RNNStates has 2 items, not 1"),
    "an unknown bit generator": (lambda doc: next(n for n in nodes(doc["tree"]) if n["$"] == "generator").update(
        bit_generator="SeedSequence"), r"unknown bit generator 'SeedSequence'"),
    "a generator state of another kind": (lambda doc: next(n for n in nodes(doc["tree"]) if n["$"] == "generator")
                                          .update(state=5), r"not a state of PCG64"),
    "format of another tool": (lambda doc: doc.update(format="pickle"), r"has format 'pickle' version 2"),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_a_malformed_state_ends_in_one_line(run: Path, case: str) -> None:
    edit, pattern = MALFORMED[case]
    rewrite(run, edit)
    refused(run, pattern)


@pytest.mark.parametrize(("case", "text", "pattern"), [
    ("a JSON top-level list", "[1, 2]", r"state.json: not a state \(a JSON object with a 'tree'; got a list\)"),
    ("no tree", '{"format": "x"}', r"not a state .*got a dict with keys \['format'\]"),
    ("50k-deep nesting", '{"tree": ' + "[" * 50_000 + "]" * 50_000 + "}", r"state.json: nested too deep"),
    ("not JSON", "{'tree': 1", r"state.json: not readable as JSON"),
    ("not UTF-8", b"\xff\xfe{", r"state.json: not readable as JSON"),
    ("empty", "", r"state.json: not readable as JSON"),
])
def test_a_json_file_that_is_not_a_state_ends_in_one_line(run: Path, case: str, text: str | bytes,
                                                          pattern: str) -> None:
    path = run / RESUME_DIR / "state.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    refused(run, pattern)


@pytest.mark.parametrize("cut", ["empty", "half", "no central directory"])
def test_a_truncated_or_empty_npz_ends_in_one_line(run: Path, cut: str) -> None:
    path = run / RESUME_DIR / "state.npz"
    data = path.read_bytes()
    path.write_bytes({"empty": b"", "half": data[: len(data) // 2], "no central directory": data[:-22]}[cut])
    refused(run, r"state.npz: not a readable .npz archive")


def test_an_npz_member_with_a_bad_crc_ends_in_one_line(run: Path) -> None:
    key = first_array(document(run), "model")["key"]
    path = run / RESUME_DIR / "state.npz"
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(f"{key}.npy")
        start = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.file_size - 1
    data = bytearray(path.read_bytes())
    data[start] ^= 0xFF
    path.write_bytes(bytes(data))
    refused(run, r"state.npz: Bad CRC-32")


def test_a_tensor_saved_on_a_missing_device_is_read_onto_the_cpu(run: Path) -> None:
    def edit(doc: dict) -> None:
        for node in nodes(doc["tree"]):
            if node["$"] == "tensor":
                node["device"] = "cuda:7"

    rewrite(run, edit)
    state = read_resume_state(run / RESUME_DIR)
    lstm = state["model"]["_last_lstm_states"]
    assert isinstance(lstm, RNNStates) and lstm.pi[0].device.type == "cpu"
    assert state["rng"]["torch"].device.type == "cpu"


# ------------------------------------------------------------------------- checked against the run that continues it

@pytest.mark.parametrize(("case", "pattern"), [
    ("one sub-env fewer", r"the saved simulators \(BatchedMultiCrowdNav, 7 sub-envs\) do not match this run's "
                          r"\(BatchedMultiCrowdNav, 8 sub-envs\)"),
    ("observations of another shape", r"state\['model'\]\['_last_obs'\] has shapes"),
    ("simulators without their worlds", r"the saved simulators do not step \(AttributeError: .*'batch'"),
])
def test_a_state_that_is_not_this_runs_is_refused_before_anything_changes(run: Path, case: str,
                                                                           pattern: str) -> None:
    folder = run / RESUME_DIR
    state = read_resume_state(folder)
    if case == "one sub-env fewer":
        state["simulator"].n_envs -= 1
    elif case == "observations of another shape":
        state["model"]["_last_obs"]["ego"] = state["model"]["_last_obs"]["ego"][:, :-1]
    else:
        del state["simulator"].batch
    from sb3_multisoc.run.resume import _write_state

    _write_state(state, folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    with pytest.raises(ValueError, match=pattern) as error:
        train(trained_agent=str(run), verbose=0, num_threads=1)
    assert "\n" not in str(error.value) and str(folder / "state.json") in str(error.value)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_the_crafted_state_helpers_start_from_a_readable_state(saved_run: Path) -> None:
    state = read_resume_state(saved_run / RESUME_DIR)
    assert state["num_timesteps"] == 128
    assert copy.deepcopy(document(saved_run)) == document(saved_run)
