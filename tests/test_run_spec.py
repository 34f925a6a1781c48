"""The run specification: a zoo entry checked against one declared schema, and the one override function."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from sb3_multisoc.run.cli import main
from sb3_multisoc.run.spec import (
    ZOO_KEYS,
    EntrySpec,
    RunSettings,
    apply_overrides,
    check_entry,
    check_policy_kwargs,
    entry_keys,
)
from sb3_multisoc.run.zoo import list_entries, load_hyperparams, parse_pairs

GUMBEL = "sb3_multisoc.run.callbacks.GumbelTemperatureCallback"


@pytest.mark.parametrize(("entry", "message"), [
    ({"gamma": 1.5}, r"gamma=1.5 is out of range; allowed: \[0, 1\]"),
    ({"n_envs": 0}, r"n_envs=0 is out of range"),
    ({"batch_size": 2.5}, r"batch_size=2.5 must be an integer"),
    ({"learning_rate": "lin_x"}, r"learning_rate='lin_x' is not a schedule: it must look like 'lin_3e-4'"),
    ({"learning_rate": -1e-4}, r"learning_rate=-0.0001 is out of range"),
    ({"max_grad_norm": 0}, r"max_grad_norm=0 is out of range"),
    ({"learnig_rate": 1e-4}, r"unknown hyperparameter 'learnig_rate' in E\. Did you mean 'learning_rate'\?"),
    ({"env_kwargs": [1]}, r"env_kwargs=\[1\] must be a mapping"),
    ({"vec_env_kwargs": {"stager_time_limits": True}}, r"Did you mean 'stagger_time_limits'\?"),
    ({"callback": [GUMBEL + "x"]}, r"has no attribute 'GumbelTemperatureCallbackx'"),
    ({"callback": [{GUMBEL: {"warmpu": 0.1}}]}, r"unknown keyword 'warmpu' in callback .*Did you mean 'warmup'\?"),
    ({"callback": [{GUMBEL: {"warmup": 2.0}}]}, None),  # the callback's own check runs when it is built
])
def test_a_bad_entry_is_one_error_naming_the_key_and_what_is_allowed(entry, message) -> None:
    if message is None:
        check_entry("recurrent_ppo", entry, "E")
        return
    with pytest.raises(ValueError, match=message):
        check_entry("recurrent_ppo", entry, "E")


def test_policy_kwargs_are_checked_against_the_policy_with_a_suggestion() -> None:
    check_policy_kwargs("recurrent_ppo", "MultiSocPolicy", {"n_head": 2, "log_std_init": -0.5, "ortho_init": False,
                                                            "architecture": "compact", "ego_position": False})
    with pytest.raises(ValueError, match=r"unknown keyword 'n_haed' in P\. Did you mean 'n_head'\?"):
        check_policy_kwargs("recurrent_ppo", "MultiSocPolicy", {"n_haed": 2}, "P")
    with pytest.raises(ValueError, match=r"Did you mean 'log_std_init'\?"):
        check_policy_kwargs("recurrent_ppo", "AttnGraphPolicy", {"log_std_iint": 0.0}, "P")


def test_the_schema_is_declared_once() -> None:
    names = {f.name for f in dataclasses.fields(EntrySpec)} - {"algo_kwargs"}
    assert ZOO_KEYS - {"run_callbacks"} <= names  # the zoo's own keys are fields of the spec
    assert names <= entry_keys("recurrent_ppo")  # every declared hyperparameter is one the algorithm takes
    for name, _, params in list_entries("recurrent_ppo"):  # the shipped entries pass it
        assert isinstance(check_entry("recurrent_ppo", params, name), EntrySpec)


def test_run_settings_are_checked() -> None:
    assert RunSettings(seed=3, eval_freq=100).eval_freq == 100
    with pytest.raises(ValueError, match=r"num_threads=-1 is out of range"):
        RunSettings(num_threads=-1)
    with pytest.raises(ValueError, match=r"eval_episodes=0 is out of range"):
        RunSettings(eval_episodes=0)
    with pytest.raises(TypeError):
        RunSettings(3)  # keyword-only


def test_overrides_merge_deeply_and_dotted_keys_set_one_field() -> None:
    base = {"policy_kwargs": {"architecture": "compact", "n_head": 4}, "env_kwargs": {"reward": {"a": 1, "b": 2}}}
    merged = apply_overrides(base, {"policy_kwargs.n_head": 2, "env_kwargs": {"reward": {"b": 3}},
                                    "new.deep.key": 1})
    assert merged == {"policy_kwargs": {"architecture": "compact", "n_head": 2},
                      "env_kwargs": {"reward": {"a": 1, "b": 3}}, "new": {"deep": {"key": 1}}}
    assert base["policy_kwargs"]["n_head"] == 4  # the input is left as it was
    with pytest.raises(ValueError, match=r"'n_steps.x' sets a field of 'n_steps', but n_steps is 16, not a mapping"):
        apply_overrides({"n_steps": 16}, {"n_steps.x": 1})
    # the command line's pairs are overrides in the order given, the later one winning
    assert parse_pairs(["policy_kwargs.n_head:2", "policy_kwargs:{n_head: 8}", "gamma:0.9"], "-params") == {
        "policy_kwargs.n_head": 2, "policy_kwargs": {"n_head": 8}, "gamma": 0.9}
    assert apply_overrides(base, parse_pairs(["policy_kwargs.n_head:2", "policy_kwargs:{gat_heads: 2}"], "-p"))[
        "policy_kwargs"] == {"architecture": "compact", "n_head": 2, "gat_heads": 2}


def _tiny(tmp_path, **changes):
    _, entry = load_hyperparams("recurrent_ppo", "R2H0-tiny")
    entry = {"env": "R2H0", **entry, "n_timesteps": 256, **changes}
    config = tmp_path / "tiny.yml"
    config.write_text(yaml.safe_dump({"tiny": {k: v for k, v in entry.items() if v is not None}}))
    return config


def test_train_adds_no_callback_that_shapes_learning(tmp_path, capsys) -> None:
    # an entry whose MultiSoc policy anneals a temperature must list the callback that does it: train does not
    # add it (nothing is written before the check)
    config = _tiny(tmp_path, callback=None)
    with pytest.raises(SystemExit) as exited:
        main(["train", "--env", "tiny", "-conf", str(config), "-f", str(tmp_path / "logs"), "--verbose", "0"])
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert f"needs the callback {GUMBEL}" in err and f"add {GUMBEL!r} to its callback list" in err
    assert not (tmp_path / "logs").exists()
    # with it, config.yml is the whole run: the entry's callbacks, then train's infrastructure only
    config = _tiny(tmp_path)
    assert main(["train", "--env", "tiny", "-conf", str(config), "-f", str(tmp_path / "logs"), "--verbose", "0",
                 "--num-threads", "1", "-params", "policy_kwargs.n_head:2"]) == 0
    saved = yaml.safe_load((tmp_path / "logs" / "recurrent_ppo" / "tiny_1" / "config.yml").read_text())
    assert saved["callback"] == [GUMBEL]
    assert saved["run_callbacks"][0] == GUMBEL
    infrastructure = {"BatchedSequencesCallback", "TimeLimitBootstrapCallback", "StopCallback", "PaperEvalCallback",
                      "CheckpointCallback", "TorchThreadsCallback", "ParallelUpdateCallback"}
    for item in saved["run_callbacks"][1:]:
        name = item if isinstance(item, str) else next(iter(item))
        assert name.rpartition(".")[2] in infrastructure, name
    assert saved["policy_kwargs"] == {"architecture": "compact", "n_head": 2}  # the override kept architecture
    assert saved["env_kwargs"]["mode"] == "respawn"  # the entry's, not forced by train


def test_a_flag_the_user_did_not_give_overwrites_nothing(tmp_path) -> None:
    from sb3_multisoc.run.cli import _env_overrides, build_parser

    def overrides(*argv: str) -> dict:
        return _env_overrides(build_parser().parse_args(["evaluate", "goal", "--robots", "1", *argv]))

    assert overrides("--env-kwargs", "human: {policy: sf}")["human"] == {"policy": "sf"}
    assert overrides("--env-kwargs", "human.policy:sf", "--human-policy", "orca")["human"] == {"policy": "orca"}
    assert overrides("--env-kwargs", "robot: {v_pref: 0.8}", "--waypoints")["robot"] == {"v_pref": 0.8,
                                                                                          "waypoints": True}


def test_grid_conditions_apply_their_settings_through_the_same_overrides() -> None:
    from sb3_multisoc.evaluation.reporting import _conditions

    sf, orca, dotted = _conditions({"max_steps": 100, "conditions": {
        "sf": {"robots": 2, "humans": 5, "human": {"policy": "sf", "fov": 3.0}},  # no human_policy: stays sf
        "orca": {"human_policy": "orca", "human": {"policy": "sf"}},  # the shorthand wins
        "dotted": {"human.policy": "orca+sf", "robot.waypoints": True},
    }})
    assert (sf.env_id, sf.human_policy, sf.overrides) == ("R2H5", "sf", {"max_steps": 100,
                                                                        "human": {"policy": "sf", "fov": 3.0}})
    assert orca.human_policy == "orca" and orca.overrides["human"] == {"policy": "orca"}
    assert dotted.human_policy == "orca+sf" and dotted.overrides["robot"] == {"waypoints": True}


def test_a_runs_config_yml_replays_it_exactly(tmp_path) -> None:
    """``-conf <run>/config.yml`` is the whole run: the same seed gives the same parameters, bit for bit."""
    import zipfile

    config = _tiny(tmp_path)
    common = ["--seed", "3", "--verbose", "0", "--num-threads", "1", "-n", "256"]
    assert main(["train", "--env", "tiny", "-conf", str(config), "-f", str(tmp_path / "a"), *common,
                 "-params", "policy_kwargs.n_head:2", "gamma:0.95"]) == 0
    first = tmp_path / "a" / "recurrent_ppo" / "tiny_1"
    assert main(["train", "--env", "ignored", "-conf", str(first / "config.yml"), "-f", str(tmp_path / "b"),
                 *common]) == 0
    second = tmp_path / "b" / "recurrent_ppo" / "ignored_1"
    replayed = yaml.safe_load((second / "config.yml").read_text())
    assert replayed == yaml.safe_load((first / "config.yml").read_text())
    assert yaml.safe_load((second / "args.yml").read_text())["env_id"] == "R2H0"
    with zipfile.ZipFile(first / "R2H0.zip") as a, zipfile.ZipFile(second / "R2H0.zip") as b:
        assert a.read("policy.pth") == b.read("policy.pth")
