"""Model files are read as data: SB3 ``.zip`` items and VecNormalize pickles through the restricted unpickler (the
same models as SB3's own load, and crafted files run no code), one statistics file per model, and a model that
needs its statistics never runs without them."""

from __future__ import annotations

import base64
import json
import os
import pickle
import shutil
import subprocess
import sys
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cloudpickle
import numpy as np
import pytest
import torch as th
from sb3_contrib import RecurrentPPO

from sb3_multisoc.evaluation import controllers
from sb3_multisoc.evaluation.controllers import ModelController, load_model, make_controller_factory
from sb3_multisoc.run import integrity
from sb3_multisoc.run.integrity import RefusedFile, needs_normalization, verify_folder
from sb3_multisoc.run.safe_load import (
    NotLoadedSchedule,
    load_sb3_zip,
    load_vec_normalize,
    read_zip_data,
    restricted_loads,
    run_schedules,
)

ROOT = Path(__file__).parents[1]
SHIPPED = {**controllers.shipped_models(), "demo": controllers.PRETRAINED_DIR / "demo.zip"}
COMMITTED = sorted((ROOT / "training_state").glob("*/*.zip")) + sorted((ROOT / "training_state").glob("*/resume/*.zip"))
VERSION_1_MODEL = ROOT / "tests" / "data" / "resume_v1_run" / "resume" / "model.zip"
SB3_MULTISOC = str(Path(sys.executable).parent / "sb3-multisoc")


class _System:
    """Pickles as ``os.system('touch PWNED')``: what a hostile file would hold."""

    def __reduce__(self) -> tuple[Any, ...]:
        return os.system, ("touch PWNED",)


EVIL = pickle.dumps(_System())


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """Every test runs in its own folder, where no PWNED may appear."""
    monkeypatch.chdir(tmp_path)
    yield
    assert not (tmp_path / "PWNED").exists(), "a crafted file ran code"


def _rewrite_data(source: Path, target: Path, change: Callable[[dict[str, Any]], None]) -> Path:
    """A copy of an SB3 .zip whose data JSON ``change`` edited in place."""
    with zipfile.ZipFile(source) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(members["data"])
    change(data)
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(target, "w") as archive:
        for name, blob in members.items():
            archive.writestr(name, blob)
    return target


def _global(module: str, name: str) -> bytes:
    """Protocol-4 opcodes that push the global ``module``/``name`` (STACK_GLOBAL), as a crafted file would."""
    m, n = module.encode(), name.encode()
    return b"\x8c" + bytes([len(m)]) + m + b"\x8c" + bytes([len(n)]) + n + b"\x93"


def _serialized(blob: bytes) -> dict[str, str]:
    return {":serialized:": base64.b64encode(blob).decode()}


def _copy_shipped(name: str, root: Path) -> Path:
    """A copy of the shipped model folder ``name`` under ``root``; the path of its .zip."""
    shutil.copytree(controllers.PRETRAINED_DIR / name, root / name)
    return root / name / f"{name}.zip"


@pytest.fixture()
def package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of multisoc_r1h20 standing for the installed package's pretrained/ folder (nothing is written into
    the package itself)."""
    root = tmp_path / "pretrained"
    _copy_shipped("multisoc_r1h20", root)
    monkeypatch.setattr(controllers, "PRETRAINED_DIR", root)
    monkeypatch.setattr(integrity, "PACKAGE_MODELS", root)
    return root / "multisoc_r1h20"


# --- the same models as SB3's own load -------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_restricted_load_is_sb3_load(name: str) -> None:
    """Every shipped model and its statistics: the same parameters, spaces, schedules and actions as SB3's own
    ``load`` and ``pickle.load``."""
    path = SHIPPED[name]
    ours, theirs = load_sb3_zip(RecurrentPPO, path, device="cpu"), RecurrentPPO.load(path, device="cpu")
    assert type(ours.policy) is type(theirs.policy)
    state, expected = ours.policy.state_dict(), theirs.policy.state_dict()
    assert state.keys() == expected.keys() and all(th.equal(state[k], expected[k]) for k in state)
    assert ours.observation_space == theirs.observation_space and ours.action_space == theirs.action_space
    assert [ours.lr_schedule(p) for p in (1, 0.5)] == [theirs.lr_schedule(p) for p in (1, 0.5)]
    assert [ours.clip_range(p) for p in (1, 0.5)] == [theirs.clip_range(p) for p in (1, 0.5)]
    assert ours.num_timesteps == theirs.num_timesteps
    stats = path.parent / "vecnormalize.pkl"
    normalizer = load_vec_normalize(stats)
    with open(stats, "rb") as handle:
        reference = pickle.load(handle)
    space = ours.observation_space
    space.seed(0)
    raw = {k: np.stack([space[k].sample() for _ in range(3)]) for k in space.spaces}
    obs, expected_obs = normalizer.normalize_obs(raw), reference.normalize_obs(raw)
    assert all(np.array_equal(obs[k], expected_obs[k]) for k in raw)
    starts = np.ones(3, dtype=bool)
    a, sa = ours.predict(obs, episode_start=starts, deterministic=True)
    b, sb = theirs.predict(obs, episode_start=starts, deterministic=True)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sa[0], sb[0])


def test_statistics_are_sb3s() -> None:
    """The statistics of every shipped model as ``pickle.load`` gives them."""
    for path in {p.parent / "vecnormalize.pkl" for p in SHIPPED.values()}:
        ours = load_vec_normalize(path)
        with open(path, "rb") as handle:
            theirs = pickle.load(handle)
        assert ours.__dict__.keys() == theirs.__dict__.keys()
        for key in theirs.obs_rms:
            np.testing.assert_array_equal(ours.obs_rms[key].mean, theirs.obs_rms[key].mean)
            np.testing.assert_array_equal(ours.obs_rms[key].var, theirs.obs_rms[key].var)
            assert ours.obs_rms[key].count == theirs.obs_rms[key].count
        obs = {k: np.ones((2, *s.shape), dtype=s.dtype) for k, s in theirs.observation_space.spaces.items()}
        np.testing.assert_array_equal(ours.normalize_obs(obs)["ego"], theirs.normalize_obs(obs)["ego"])


def test_committed_training_states_load() -> None:
    for path in COMMITTED:
        ours, theirs = load_sb3_zip(RecurrentPPO, path), RecurrentPPO.load(path)
        state, expected = ours.policy.state_dict(), theirs.policy.state_dict()
        assert all(th.equal(state[k], expected[k]) for k in expected), path
    for path in sorted((ROOT / "training_state").glob("*/best_vecnormalize.pkl")):
        assert load_vec_normalize(path).obs_rms["ego"].count > 1


def test_a_schedule_saved_as_code() -> None:
    """A model whose schedules were pickled with their bytecode (version 1 of the resumable state): refused as
    such; evaluation loads it without them; a continued run takes them from its config.yml."""
    with pytest.raises(RefusedFile, match=r"data item 'learning_rate': refusing the global "
                                          r"cloudpickle\.cloudpickle\._make_function"):
        load_sb3_zip(RecurrentPPO, VERSION_1_MODEL)
    model = load_model(VERSION_1_MODEL)
    assert isinstance(model.learning_rate, NotLoadedSchedule)
    with pytest.raises(ValueError, match="learning_rate schedule was saved as code and not loaded"):
        model.lr_schedule(0.5)
    theirs = RecurrentPPO.load(VERSION_1_MODEL)
    assert model.policy.optimizer.param_groups[0]["lr"] == theirs.policy.optimizer.param_groups[0]["lr"]
    continued = load_sb3_zip(RecurrentPPO, VERSION_1_MODEL, fallbacks=run_schedules(VERSION_1_MODEL))
    assert [continued.lr_schedule(p) for p in (1, 0.3)] == [theirs.lr_schedule(p) for p in (1, 0.3)]


# --- crafted files run no code ---------------------------------------------------------------------------------


def test_a_pickle_that_runs_code_is_refused(tmp_path: Path) -> None:
    with pytest.raises(RefusedFile, match=r"^here: refusing the global posix\.system, which model files may not"):
        restricted_loads(EVIL, "here")
    code = cloudpickle.dumps(lambda progress: progress * 3e-4)
    with pytest.raises(RefusedFile, match=r"refusing the global cloudpickle\.cloudpickle\.\w+"):
        restricted_loads(code, "here")
    # no walking through attributes to a module that is allowed
    walk = b"\x80\x04" + _global("sb3_multisoc.policies.kernels", "th.cuda._memory_viz.subprocess.Popen") + b"."
    with pytest.raises(RefusedFile, match=r"refusing the global sb3_multisoc\.policies\.kernels\.th\.cuda"):
        restricted_loads(walk, "here")
    for name in (b"getattr", b"eval"):
        with pytest.raises(RefusedFile, match=rf"builtins\.{name.decode()}"):
            restricted_loads(b"cbuiltins\n" + name + b"\n.", "here")


def test_allowed_globals_are_built_only_as_data() -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    from sb3_multisoc.policies import MultiSocPolicy

    # a policy class may be named (policy_class) ...
    assert restricted_loads(pickle.dumps(MultiSocPolicy), "here") is MultiSocPolicy
    # ... but not called
    policy = _global("sb3_multisoc.policies.multisoc", "MultiSocPolicy")
    called = b"\x80\x04" + policy + b")R."
    with pytest.raises(RefusedFile, match=r"MultiSocPolicy \(called; it may only be named\)"):
        restricted_loads(called, "here")
    # no attributes set on an allowed class itself
    build = b"\x80\x04" + policy + b"}\x8c\x01x\x88sb."
    with pytest.raises(RefusedFile, match="BUILD on 'MultiSocPolicy'"):
        restricted_loads(build, "here")
    # numpy's helpers take only what numpy pickles
    huge = pickle.dumps(np.zeros(3)).replace(b"K\x00\x85", b"J\x00\xe4\x0bT\x85")  # _reconstruct shape (0,) -> 1.4e9
    with pytest.raises(RefusedFile, match=r"only an empty ndarray"):
        restricted_loads(huge, "here")
    ctor = (b"\x80\x04" + _global("numpy.random._pickle", "__bit_generator_ctor")
            + _global("stable_baselines3.common.vec_env.vec_normalize", "VecNormalize") + b"\x85R.")
    with pytest.raises(RefusedFile, match="not a bit generator"):
        restricted_loads(ctor, "here")
    assert VecNormalize  # the class named above


def test_a_crafted_zip_item_is_refused(tmp_path: Path) -> None:
    source = SHIPPED["multisoc_r3h0"]
    evil = _rewrite_data(source, tmp_path / "evil.zip", lambda d: d.update(clip_range=_serialized(EVIL)))
    with pytest.raises(ValueError, match=rf"^{tmp_path / 'evil.zip'}: data item 'clip_range': refusing the global "
                                         r"posix\.system"):
        load_model(evil)
    with pytest.raises(RefusedFile, match="data item 'clip_range'"):
        read_zip_data(evil)
    (tmp_path / "vecnormalize.pkl").write_bytes((source.parent / "vecnormalize.pkl").read_bytes())
    with pytest.raises(ValueError, match="data item 'clip_range': refusing the global posix.system"):
        make_controller_factory(str(evil))()
    not_a_policy = _rewrite_data(source, tmp_path / "space.zip",
                                 lambda d: d.update(policy_class=d["observation_space"]))
    with pytest.raises(RefusedFile, match="data item 'policy_class' is Dict"):
        load_model(not_a_policy)


def test_a_crafted_statistics_file_is_refused(tmp_path: Path) -> None:
    model = _copy_shipped("multisoc_r3h0", tmp_path)
    (model.parent / "vecnormalize.pkl").write_bytes(EVIL)
    with pytest.raises(ValueError, match=r"vecnormalize\.pkl: refusing the global posix\.system"):
        ModelController.from_path(model)
    (model.parent / "vecnormalize.pkl").write_bytes(pickle.dumps({"obs_rms": 1}))
    with pytest.raises(ValueError, match=r"vecnormalize\.pkl: holds a dict, not VecNormalize statistics"):
        ModelController.from_path(model)


def test_train_loads_as_data(tmp_path: Path) -> None:
    """``train -i model.zip``'s statistics and model go through the restricted loader too."""
    from sb3_multisoc.run.training import _build_model, _normalized
    from sb3_multisoc.vec_env import make_vec_env

    folder = tmp_path / "run"
    folder.mkdir()
    model = _rewrite_data(SHIPPED["multisoc_r3h0"], folder / "model.zip", lambda d: None)
    (folder / "vecnormalize.pkl").write_bytes(EVIL)
    venv = make_vec_env("R3H0", n_copies=1, seed=0)
    try:
        with pytest.raises(ValueError, match=r"vecnormalize\.pkl: refusing the global posix\.system"):
            _normalized(venv, True, str(model))
        (folder / "vecnormalize.pkl").write_bytes((SHIPPED["multisoc_r3h0"].parent / "vecnormalize.pkl").read_bytes())
        normalized = _normalized(venv, True, str(model))
        assert normalized.venv is venv and normalized.obs_rms["ego"].count > 1
        loaded = _build_model("recurrent_ppo", None, normalized, str(model), seed=None, verbose=0,
                              tensorboard_log=None)
        assert loaded.num_timesteps == RecurrentPPO.load(model).num_timesteps
        _rewrite_data(SHIPPED["multisoc_r3h0"], model, lambda d: d.update(ep_info_buffer=_serialized(EVIL)))
        with pytest.raises(ValueError, match="data item 'ep_info_buffer': refusing the global posix.system"):
            _build_model("recurrent_ppo", None, normalized, str(model), seed=None, verbose=0, tensorboard_log=None)
    finally:
        venv.close()


# --- hole 4: one statistics file per model ---------------------------------------------------------------------


def test_a_stray_statistics_file_beside_a_shipped_model_is_refused(package: Path) -> None:
    stray = package / "multisoc_r1h20_vecnormalize.pkl"
    stray.write_bytes(EVIL)
    line = rf"^{stray}: not listed in the model card \({package / 'README.md'}\); refusing to load multisoc_r1h20"
    with pytest.raises(RefusedFile, match=line):
        make_controller_factory("multisoc_r1h20")
    with pytest.raises(RefusedFile, match=line):
        ModelController.from_path(package / "multisoc_r1h20.zip")
    assert verify_folder(package) == [f"{stray}: not listed in the card (a model or pickle that loading could read;"
                                      " remove it)"]
    # a copy elsewhere: the card still decides which statistics are loaded (never the stray file)
    assert controllers.normalization_path(package / "multisoc_r1h20.zip") == package / "vecnormalize.pkl"


def test_verify_reports_a_stray_file(tmp_path: Path) -> None:
    model = _copy_shipped("multisoc_r3h0", tmp_path)
    (model.parent / "multisoc_r3h0_vecnormalize.pkl").write_bytes(EVIL)
    bad = subprocess.run([SB3_MULTISOC, "verify", str(model.parent)], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and "FAILED" in bad.stdout
    assert "multisoc_r3h0_vecnormalize.pkl: not listed in the card" in bad.stdout


# --- hole 5: a model that needs its statistics never runs without them -----------------------------------------


def test_a_shipped_model_without_its_statistics_is_refused(package: Path) -> None:
    (package / "vecnormalize.pkl").unlink()
    line = (rf"^{package / 'vecnormalize.pkl'}: listed in the model card \({package / 'README.md'}\) but missing: "
            r"refusing to load multisoc_r1h20\.zip without it")
    with pytest.raises(RefusedFile, match=line):
        make_controller_factory("multisoc_r1h20")
    with pytest.raises(RefusedFile, match=line):
        ModelController.from_path(package / "multisoc_r1h20.zip")


def test_a_model_by_path_without_its_statistics(tmp_path: Path) -> None:
    # a copy of a shipped folder: its card says
    model = _copy_shipped("multisoc_r3h0", tmp_path)
    (model.parent / "vecnormalize.pkl").unlink()
    with pytest.raises(RefusedFile, match=rf"^{model}: trained with observation normalisation \(its model card "
                                          rf".*README\.md lists vecnormalize\.pkl\), but its statistics "
                                          rf"{model.parent / 'vecnormalize.pkl'} are missing"):
        make_controller_factory(str(model))
    # a run directory: its config.yml says
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    shutil.copy(model, run / "checkpoints" / "model_100_steps.zip")
    (run / "config.yml").write_text("normalize:\n  norm_obs_keys: [ego]\n")
    with pytest.raises(RefusedFile, match=r"its run's .*run/config\.yml has normalize: \{'norm_obs_keys'"):
        ModelController.from_path(run / "checkpoints" / "model_100_steps.zip")
    (run / "config.yml").write_text("normalize: false\n")
    assert needs_normalization(run / "checkpoints" / "model_100_steps.zip")[0] is False
    # a bare .zip: the file says (SB3 saves _last_original_obs only for a VecNormalize env)
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(model, bare / "model.zip")
    with pytest.raises(RefusedFile, match=r"was trained in a VecNormalize env \(it saved _last_original_obs\)"):
        ModelController.from_path(bare / "model.zip")
    # trained without VecNormalize: runs as it is, no warning
    plain = _rewrite_data(model, bare / "plain.zip", lambda d: d.update(_last_original_obs=None))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ModelController.from_path(plain).normalizer is None
    # nothing says: a warning, once
    unknown = _rewrite_data(model, bare / "unknown.zip", lambda d: d.update(_last_original_obs=None, _last_obs=None))
    with pytest.warns(UserWarning, match=r"unknown\.zip: no statistics vecnormalize\.pkl beside it and it is unknown"):
        ModelController.from_path(unknown)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ModelController.from_path(unknown).normalizer is None


# --- hole 6: a shipped model's files by path -------------------------------------------------------------------


def test_a_shipped_file_by_path_is_checked_inside_the_package(package: Path, tmp_path: Path) -> None:
    stats = package / "vecnormalize.pkl"
    changed = load_vec_normalize(stats)
    changed.obs_rms["ego"].mean = changed.obs_rms["ego"].mean + 1.0
    changed.class_attributes, changed.returns = {}, None  # what VecNormalize.__getstate__ drops
    stats.write_bytes(pickle.dumps(changed))
    line = rf"^{stats} does not match the SHA-256 in its model card"
    with pytest.raises(RefusedFile, match=line):
        ModelController.from_path(package / "multisoc_r1h20.zip")
    with pytest.raises(RefusedFile, match=line):
        load_vec_normalize(stats)
    with pytest.raises(RefusedFile, match=line):
        make_controller_factory(str(package / "multisoc_r1h20.zip"))
    model = package / "multisoc_r1h20.zip"
    data = bytearray(model.read_bytes())
    data[-30] ^= 0xFF  # the zip's directory: still readable, another digest
    model.write_bytes(bytes(data))
    with pytest.raises(RefusedFile, match=rf"^{model} does not match the SHA-256 in its model card"):
        load_model(model)
    # a copy outside the package is not checked against the card (sb3-multisoc verify DIR does that)
    copy = tmp_path / "copy"
    shutil.copytree(package, copy)
    (copy / "multisoc_r1h20.zip").write_bytes(SHIPPED["multisoc_r1h20"].read_bytes())
    controller = ModelController.from_path(copy / "multisoc_r1h20.zip")
    assert controller.normalizer.obs_rms["ego"].mean == pytest.approx(changed.obs_rms["ego"].mean)
    assert verify_folder(copy) and "vecnormalize.pkl: SHA-256" in verify_folder(copy)[0]


def test_the_installed_files_are_checked_by_path() -> None:
    """The real package: a shipped file by path is checked (and matches)."""
    path = SHIPPED["multisoc_r1h20"]
    assert integrity.inside(path, integrity.PACKAGE_MODELS)
    integrity.check_package_file(path)
    integrity.check_package_file(path.parent / "vecnormalize.pkl")
    assert ModelController.from_path(path).normalizer is not None



def test_a_lin_schedule_is_saved_as_data(tmp_path: Path) -> None:
    """train's lin_ schedules are a class (LinearToZero), so a model trained with one loads whole through the
    restricted unpickler, schedule included, and gives the closure's values bit for bit."""
    import sb3_multisoc
    from sb3_multisoc.run.spec import LinearToZero, parse_schedule

    schedule = parse_schedule("lin_1e-3", "learning_rate")
    assert isinstance(schedule, LinearToZero)
    assert [schedule(p) for p in (1.0, 0.37, 0.0)] == [p * 1e-3 for p in (1.0, 0.37, 0.0)]
    venv = sb3_multisoc.make_vec_env("R1H0", n_copies=1, seed=0)
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=8, batch_size=8, learning_rate=schedule,
                         policy_kwargs={"architecture": "compact"}, seed=0)
    model.save(tmp_path / "lin.zip")
    loaded = load_sb3_zip(RecurrentPPO, tmp_path / "lin.zip")
    assert loaded.learning_rate == schedule
    assert [loaded.lr_schedule(p) for p in (1.0, 0.5)] == [model.lr_schedule(p) for p in (1.0, 0.5)]
