"""The shipped models: they load with their observation statistics and navigate better than going straight."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pytest

import sb3_multisoc
from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import GoalSeekingController, ModelController
from sb3_multisoc.policies import MultiSocPolicy
from sb3_multisoc.policies.attngraph import AttnGraphPolicy

PRETRAINED = Path(sb3_multisoc.__file__).parent / "pretrained"
SHIPPED = {
    "demo": (PRETRAINED / "demo.zip", MultiSocPolicy),
    "attngraph_r3h5": (PRETRAINED / "attngraph_r3h5" / "attngraph_r3h5.zip", AttnGraphPolicy),
    "multisoc_r1h20": (PRETRAINED / "multisoc_r1h20" / "multisoc_r1h20.zip", MultiSocPolicy),
    "multisoc_r1h20_base": (PRETRAINED / "multisoc_r1h20_base" / "multisoc_r1h20_base.zip", MultiSocPolicy),
    "multisoc_r5h20": (PRETRAINED / "multisoc_r5h20" / "multisoc_r5h20.zip", MultiSocPolicy),
    "multisoc_r3h17": (PRETRAINED / "multisoc_r3h17" / "multisoc_r3h17.zip", MultiSocPolicy),
    "multisoc_r5h15_nhead2": (PRETRAINED / "multisoc_r5h15_nhead2" / "multisoc_r5h15_nhead2.zip",
                              MultiSocPolicy),
    "multisoc_r5h15_nhead4": (PRETRAINED / "multisoc_r5h15_nhead4" / "multisoc_r5h15_nhead4.zip",
                              MultiSocPolicy),
    "multisoc_r5h15_nhead8": (PRETRAINED / "multisoc_r5h15_nhead8" / "multisoc_r5h15_nhead8.zip",
                              MultiSocPolicy),
    "attngraph_r1h20": (PRETRAINED / "attngraph_r1h20" / "attngraph_r1h20.zip", AttnGraphPolicy),
    "attngraph_r1h20_base": (PRETRAINED / "attngraph_r1h20_base" / "attngraph_r1h20_base.zip", AttnGraphPolicy),
    "multisoc_generalist_v1": (PRETRAINED / "multisoc_generalist_v1" / "multisoc_generalist_v1.zip", MultiSocPolicy),
    "multisoc_generalist": (PRETRAINED / "multisoc_generalist" / "multisoc_generalist.zip", MultiSocPolicy),
}
#: what a model observes beyond the paper's observation, set on its test env (the model refuses an env without it)
OBSERVES = {"multisoc_generalist": {"robot": {"waypoints": True, "wall_rays": 72, "waypoint_look_ahead": 1.5}}}


@pytest.fixture(scope="module")
def straight_to_goal():
    return evaluate(GoalSeekingController, "R3H5", n_episodes=20, seed=2000).metrics


@pytest.mark.parametrize("name", list(SHIPPED))
def test_shipped_model_loads_and_beats_straight_to_goal(name: str, straight_to_goal) -> None:
    path, policy_class = SHIPPED[name]
    controller = ModelController.from_path(path)
    assert isinstance(controller.model.policy, policy_class)
    assert controller.normalizer is not None, "the model's vecnormalize.pkl was not found beside it"
    assert controller.model.policy.architecture == "compact"
    # the zip names every size, so the model does not depend on what the preset means today
    with zipfile.ZipFile(path) as archive:
        saved_kwargs = json.loads(archive.read("data"))["policy_kwargs"]
    assert set(policy_class.architectures["compact"]) <= set(saved_kwargs), saved_kwargs
    # seeds 2000+ are not the 1000+ that selected the checkpoint
    metrics = evaluate(lambda: ModelController.from_path(path), "R3H5", n_episodes=20, seed=2000,
                       **OBSERVES.get(name, {})).metrics
    assert metrics["collision_rate"] < straight_to_goal["collision_rate"] - 0.1, (metrics, straight_to_goal)
    assert metrics["success_rate"] > 0.5, metrics


def test_package_data_ships_every_model_file() -> None:
    """setup.cfg's package_data patterns cover every file under pretrained/ (wheels would drop the others)."""
    import configparser
    import fnmatch

    config = configparser.ConfigParser()
    config.read(Path(__file__).parents[1] / "setup.cfg")
    patterns = [p.strip() for p in config["options.package_data"]["sb3_multisoc"].split(",")]
    package = PRETRAINED.parent
    for file in PRETRAINED.rglob("*"):
        if file.is_file() and "__pycache__" not in file.parts:
            relative = file.relative_to(package).as_posix()
            assert any(fnmatch.fnmatch(relative, p) and relative.count("/") == p.count("/") for p in patterns), (
                f"{relative} is not matched by package_data {patterns}"
            )


def test_shipped_models_resolve_by_name() -> None:
    from sb3_multisoc.evaluation.controllers import make_controller_factory, shipped_models

    shipped = shipped_models()
    assert {"attngraph_r3h5", "multisoc_r1h20", "multisoc_r1h20_base", "multisoc_r5h20", "multisoc_r3h0",
            "multisoc_r10h0", "attngraph_r1h20", "attngraph_r1h20_base", "multisoc_r3h17", "multisoc_r5h15_nhead2",
            "multisoc_r5h15_nhead4", "multisoc_r5h15_nhead8"} <= set(shipped)
    for name, path in shipped.items():
        assert path == PRETRAINED / name / f"{name}.zip" and path.is_file()
        assert (path.parent / "vecnormalize.pkl").is_file(), f"{name} ships without its vecnormalize.pkl"
        assert make_controller_factory(name).args == (str(path),)
    with pytest.raises(ValueError, match="shipped model"):
        make_controller_factory("multisoc_nope")


def test_density_models_differ_only_in_n_head() -> None:
    """Table II's density block compares N_head alone: the three R5H15 models' settings and networks are the
    same but for it."""
    import yaml

    from sb3_multisoc.evaluation.controllers import load_model

    configs, kwargs = {}, {}
    for n_head in (2, 4, 8):
        folder = PRETRAINED / f"multisoc_r5h15_nhead{n_head}"
        config = yaml.safe_load((folder / "config.yml").read_text())
        config.pop("run_callbacks")  # the time limit of the run's last segment
        config["policy_kwargs"].pop("n_head", None)  # 4 is the compact preset's, left implicit
        configs[n_head] = config
        model_kwargs = dict(load_model(folder / f"multisoc_r5h15_nhead{n_head}.zip").policy_kwargs)
        assert model_kwargs.pop("n_head") == n_head
        kwargs[n_head] = model_kwargs
    assert configs[2] == configs[4] == configs[8]
    assert kwargs[2] == kwargs[4] == kwargs[8]


def test_model_cards_list_the_digests_of_their_files() -> None:
    """Every model card names the SHA-256 of each shipped file (loading a pickle runs it: users can check); the
    card at the top of ``pretrained/`` covers the files there (the demo model), so every shipped file has one."""
    import hashlib
    import re

    cards = [PRETRAINED / "README.md", *sorted(PRETRAINED.glob("*/README.md"))]
    folders = {p for p in PRETRAINED.iterdir() if p.is_dir() and p.name != "__pycache__"}
    assert {card.parent for card in cards[1:]} == folders, "a model folder without its card"
    for card in cards:
        listed = dict(re.findall(r"^\| `([^`]+)` \| `([0-9a-f]{64})` \|$", card.read_text(), flags=re.M))
        files = {p.name for p in card.parent.iterdir() if p.is_file() and p.name != "README.md"}
        assert set(listed) == files, f"{card}: lists {sorted(listed)}, folder has {sorted(files)}"
        for name, digest in listed.items():
            assert hashlib.sha256((card.parent / name).read_bytes()).hexdigest() == digest, f"{card.parent / name}"
        # and the package versions the model was trained (or at least saved) with
        packages = re.search(r"^\| packages \| Python 3[^|]* torch [^|]*stable_baselines3 [^|]*numpy [^|]*\|$",
                             card.read_text(), flags=re.M)
        assert packages, f"{card}: no packages row"


#: the shipped models that beat the built-in ORCA robot (``orca-full``) on the same test episodes (seed 5000), which
#: no checkpoint selection saw: (model, env id, episodes, least success rate, fewer collisions too). Their cards have
#: the 1000-episode figures (model / ORCA):
#:
#: * multisoc_r1h20 at R1H20 (100 episodes): success 97.2% / 85.1%, collisions 2.5% / 13.8%, intrusion 2.8% / 29.8%;
#: * multisoc_r5h20 at R5H20 (40 episodes, 200 robot-episodes): success 96.2% / 83.5%, collisions 3.4% / 15.5%,
#:   intrusion 2.8% / 32.9%;
#: * multisoc_r3h17 at R3H17 (40 episodes, 120 robot-episodes): success 93.8% / 89.7%, collisions 6.0% / 9.9%,
#:   intrusion 4.4% / 28.0%.
AGAINST_ORCA_FULL = [
    ("multisoc_r1h20", "R1H20", 100, 0.9, True),
    ("multisoc_r5h20", "R5H20", 40, 0.9, True),
    ("multisoc_r3h17", "R3H17", 40, 0.85, False),
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "env_id", "n_episodes", "min_success", "fewer_collisions"), AGAINST_ORCA_FULL)
def test_shipped_model_beats_orca_full(name: str, env_id: str, n_episodes: int, min_success: float,
                                       fewer_collisions: bool) -> None:
    """The shipped model succeeds at least ``min_success`` of the time and intrudes less than a third as often as
    the built-in ORCA robot on the same episodes (and collides less, where ``fewer_collisions``)."""
    from sb3_multisoc.evaluation.controllers import BUILTIN_CONTROLLERS, make_controller_factory

    ours = evaluate(make_controller_factory(name), env_id, n_episodes=n_episodes, seed=5000).metrics
    orca = evaluate(BUILTIN_CONTROLLERS["orca-full"], env_id, n_episodes=n_episodes, seed=5000).metrics
    assert ours["success_rate"] >= min_success, ours
    if fewer_collisions:
        assert ours["collision_rate"] < orca["collision_rate"], (ours, orca)
    assert ours["intrusion_ratio"] < orca["intrusion_ratio"] / 3, (ours, orca)


@pytest.mark.slow
def test_multisoc_r1h20_needs_other_robots_as_humans() -> None:
    """Trained with a single robot, multisoc_r1h20 has seen the robot label only on its own node: among other
    robots it collides, unless they are labelled as humans (docs/RESULTS.md, Table I: 65.1% against 93.8% success
    at R5H20 on 1000 episodes). Here on the same 30 R5H20 episodes (150 robot-episodes)."""
    from sb3_multisoc.evaluation.controllers import make_controller_factory

    plain = evaluate(make_controller_factory("multisoc_r1h20"), "R5H20", n_episodes=30, seed=5000).metrics
    relabelled = evaluate(make_controller_factory("multisoc_r1h20", robots_as_humans=True), "R5H20", n_episodes=30,
                          seed=5000).metrics
    assert relabelled["success_rate"] >= 0.85, relabelled
    assert relabelled["success_rate"] >= plain["success_rate"] + 0.1, (plain, relabelled)


@pytest.mark.parametrize("name", ["multisoc_r3h0", "multisoc_r10h0"])
def test_robot_only_models_navigate_among_robots(name: str) -> None:
    """The shipped robots-only models on 50 R3H0 episodes that no checkpoint selection saw (their cards have the
    1000-episode figures: multisoc_r3h0 98.0%, multisoc_r10h0 98.7% success at R3H0)."""
    from sb3_multisoc.evaluation.controllers import make_controller_factory

    controller = make_controller_factory(name)()
    assert controller.normalizer is not None and isinstance(controller.model.policy, MultiSocPolicy)
    ours = evaluate(make_controller_factory(name), "R3H0", n_episodes=50, seed=5000).metrics
    straight = evaluate(GoalSeekingController, "R3H0", n_episodes=50, seed=5000).metrics
    assert ours["success_rate"] >= 0.9, ours
    assert ours["collision_rate"] < straight["collision_rate"], (ours, straight)
