"""What a new user meets first: one clear line for a mistyped entry, a missing folder, a run directory as MODEL."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from sb3_multisoc.run.cli import main, resolve_model


def _error(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(list(argv))
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err  # one line, no traceback
    return err


def test_a_mistyped_entry_is_suggested_not_replaced_by_the_default(capsys: pytest.CaptureFixture[str],
                                                                    tmp_path: Path) -> None:
    err = _error(capsys, "train", "--env", "R5H20-compat", "-n", "10", "-f", str(tmp_path))
    assert "no entry 'R5H20-compat'" in err and "Did you mean 'R5H20-compact'?" in err
    assert not (tmp_path / "recurrent_ppo").exists()  # nothing half-made


def test_render_refuses_a_missing_folder_before_simulating(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    err = _error(capsys, "render", "goal", "--robots", "1", "--humans", "1", "--out", str(tmp_path / "no" / "x.gif"))
    assert "does not exist" in err and str(tmp_path / "no") in err


def test_a_run_directory_resolves_to_its_models(tmp_path: Path) -> None:
    run = tmp_path / "R3H10_1"
    (run / "checkpoints").mkdir(parents=True)
    (run / "args.yml").write_text(yaml.safe_dump({"env_id": "R3H10"}))
    for name in ("R3H10.zip", "best_model.zip", "checkpoints/model_500_steps.zip"):
        (run / name).write_bytes(b"")
    assert resolve_model(str(run)) == str(run / "R3H10.zip")
    assert resolve_model(str(run), load_best=True) == str(run / "best_model.zip")
    assert resolve_model(str(run), load_checkpoint=500) == str(run / "checkpoints" / "model_500_steps.zip")
    with pytest.raises(ValueError, match=r"model_7_steps.zip does not exist; checkpoints: \['model_500_steps.zip'\]"):
        resolve_model(str(run), load_checkpoint=7)
    (run / "R3H10.zip").unlink()
    with pytest.raises(ValueError, match="has no final model"):
        resolve_model(str(run))
    with pytest.raises(ValueError, match="need a run directory"):
        resolve_model("goal", load_best=True)
    assert resolve_model("goal") == "goal"


def test_a_flag_the_user_did_not_give_overwrites_nothing() -> None:
    from sb3_multisoc.run.cli import _env_overrides, build_parser

    parser = build_parser()
    given = parser.parse_args(["evaluate", "goal", "--env-kwargs", "human: {policy: sf}", "max_steps: 40"])
    assert _env_overrides(given)["human"] == {"policy": "sf"} and _env_overrides(given)["max_steps"] == 40
    both = parser.parse_args(["evaluate", "goal", "--env-kwargs", "human: {policy: sf}", "--human-policy", "orca+sf",
                              "--max-steps", "50"])
    assert _env_overrides(both)["human"] == {"policy": "orca+sf"} and _env_overrides(both)["max_steps"] == 50
    assert "human" not in _env_overrides(parser.parse_args(["evaluate", "goal"]))


def test_params_with_dotted_keys_merge_into_the_entry() -> None:
    from sb3_multisoc.run.training import _run_params
    from sb3_multisoc.run.zoo import parse_pairs

    for pairs in (["policy_kwargs.n_head:2"], ["policy_kwargs:{n_head: 2}"]):
        _, params = _run_params("recurrent_ppo", "R5H20-cpu", None, parse_pairs(pairs, "-params"),
                                parse_pairs(["reward.goal_reward:5"], "--env-kwargs"), None)
        assert params["policy_kwargs"]["n_head"] == 2
        assert params["policy_kwargs"]["architecture"] == "compact"  # the entry's other keys stay
        assert params["env_kwargs"] == {"mode": "respawn", "reward": {"goal_reward": 5}}
    with pytest.raises(ValueError, match="empty part"):
        parse_pairs(["policy_kwargs..n_head:2"], "-params")


def test_zoo_forms_of_the_train_flags(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    err = _error(capsys, "train", "--env", "R2H0-tiny", "-optimize")
    assert "sb3-multisoc tune --env R2H0-tiny" in err
    config = tmp_path / "tiny.yml"
    config.write_text(yaml.safe_dump({"R2H0-tiny": {
        "policy": "MultiSocPolicy", "env": "R2H0", "n_timesteps": 64, "n_envs": 2, "n_steps": 16, "batch_size": 32,
        "n_epochs": 1, "policy_kwargs": {"architecture": "compact"},
        "callback": ["sb3_multisoc.run.callbacks.GumbelTemperatureCallback"],
        "env_kwargs": {"mode": "respawn"}}}))
    assert main(["train", "--env", "R2H0-tiny", "-conf", str(config), "-tb", str(tmp_path / "tb"), "-P",
                 "-f", str(tmp_path / "logs"), "--verbose", "0", "--num-threads", "1"]) == 0
    assert "no periodic evaluation and no best_model.zip" in capsys.readouterr().err
    assert list((tmp_path / "tb" / "R2H0-tiny_1").glob("events.out.tfevents.*"))
    assert not list((tmp_path / "logs" / "recurrent_ppo" / "R2H0-tiny_1").glob("events.out.tfevents.*"))


def test_bad_files_are_one_line_and_leave_nothing_behind(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.yml"
    bad.write_text("a: [1,\n b: 2")
    assert "line 2, column 6" in _error(capsys, "grid", str(bad))
    assert "config file" in _error(capsys, "train", "--env", "R2H0", "-conf", str(bad), "-f", str(tmp_path / "l1"))
    assert "does not exist" in _error(capsys, "grid", str(tmp_path / "none.yml"))
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_text("garbage")
    err = _error(capsys, "train", "--env", "R2H0", "-i", str(corrupt), "-f", str(tmp_path / "logs"))
    assert "not a readable SB3 .zip file" in err and "Error: " not in err
    assert not (tmp_path / "logs").exists()


def test_a_grid_condition_typo_suggests_the_grid_key() -> None:
    from sb3_multisoc.evaluation.reporting import _conditions

    with pytest.raises(ValueError, match=r"condition 'X': unknown key 'humnas'\. Did you mean 'humans'\?"):
        _conditions({"conditions": {"X": {"robots": 1, "humnas": 3}}})
    assert _conditions({"conditions": {"X": {"robots": 2, "humans": 3, "scenario": "doorway"}}})[0].env_id == "R2H3"
