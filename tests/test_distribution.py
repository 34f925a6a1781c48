"""Scene distributions (MultiCrowdNavConfig.scenes): draws, validation, the ParallelEnv and the training vec env."""

from __future__ import annotations

import collections

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import multicrowdnav
from multicrowdnav.distribution import SceneMixtureEngine, check_distribution, draw_scene

SCENES = {
    "robots": [1, 3],
    "scenes": [
        {"scenario": "circle_crossing", "weight": 2.0, "n_humans": [2, 8],
         "human_policies": ["orca", "sf", "orca+fov"]},
        {"scenario": "doorway", "weight": 1.0, "n_humans": [0, 4], "geometry": {"door_width": [1.2, 2.0]}},
        {"scenario": "random_obstacles", "weight": 1.0, "n_humans": [0, 3], "human_policies": ["orca+sf"]},
        {"scenario": "multi_robot", "weight": 1.0, "n_humans": [0, 0]},
    ],
}


def _config(**overrides):
    return multicrowdnav.make_config("R3H10", scenes=SCENES, **overrides)


def test_draws_follow_the_weights_and_ranges() -> None:
    config = _config()
    counts: collections.Counter = collections.Counter()
    policies: collections.Counter = collections.Counter()
    for seed in range(3000):
        scene = draw_scene(config, seed)
        assert scene.scenes is None and scene.n_robots == 3
        counts[scene.scenario] += 1
        if scene.scenario == "circle_crossing":
            assert 2 <= scene.n_humans <= 8
            policies[scene.human.policy] += 1
        elif scene.scenario == "doorway":
            assert 0 <= scene.n_humans <= 4 and 1.2 <= scene.geometry.door_width <= 2.0
        elif scene.scenario == "random_obstacles":
            assert scene.human.policy == "orca+sf"
        else:
            assert scene.n_humans == 0
    expected = {"circle_crossing": 0.4, "doorway": 0.2, "random_obstacles": 0.2, "multi_robot": 0.2}
    for name, share in expected.items():  # 3000 draws: one standard error is under 0.01
        assert abs(counts[name] / 3000 - share) < 0.03, (name, counts)
    assert set(policies) == {"orca", "sf", "orca+fov"}
    assert max(policies.values()) / min(policies.values()) < 1.3
    layouts = {draw_scene(config, seed).geometry.layout_seed for seed in range(200)
               if draw_scene(config, seed).scenario == "random_obstacles"}
    assert len(layouts) > 20  # a new obstacle layout for (nearly) every random_obstacles episode


def test_draws_are_deterministic_for_a_seed() -> None:
    config = _config()
    assert [draw_scene(config, s) for s in range(50)] == [draw_scene(config, s) for s in range(50)]
    assert len({draw_scene(config, s) for s in range(50)}) > 25
    assert draw_scene(multicrowdnav.make_config("R3H10"), 5) == multicrowdnav.make_config("R3H10")


@pytest.mark.parametrize(
    ("scenes", "message"),
    [
        ({"scenes": [{"scenario": "doorwy"}]}, "Did you mean 'doorway'"),
        ({"scenes": [{"n_humans": [5, 2]}]}, "empty range"),
        ({"scenes": [{"geometry": {"door_widht": [1, 2]}}]}, "Did you mean 'door_width'"),
        ({"scenes": [{"human_policies": ["orca", "sff"]}]}, r"human_policies\[1\]='sff'"),
        ({"scenes": []}, "non-empty list"),
        ({"robots": [0]}, r"robots\[0\]=0"),
        ({"scenes": [{"weight": 0}]}, "weight=0"),
        ({"scenes": [{"scenario": "multi_robot", "n_humans": [0, 3]}]}, "multi_robot"),
        ({"scenez": []}, "Did you mean 'scenes.scenes'"),
    ],
)
def test_bad_distributions_fail_when_built(scenes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        multicrowdnav.make_config("R3H10", scenes=scenes)


def test_a_distribution_the_floor_cannot_take_fails_naming_the_scene() -> None:
    config = multicrowdnav.make_config("R3H10", scenes={"scenes": [
        {"scenario": "circle_crossing", "n_humans": [0, 5]},
        {"scenario": "corridor", "n_humans": [10, 400], "geometry": {"corridor_width": [3.0, 4.0]}}]})
    with pytest.raises(ValueError, match=r"scenes\.scenes\[1\] \(corridor, 3 robots, 400 humans"):
        check_distribution(config)
    with pytest.raises(ValueError, match=r"scenes\.scenes\[1\]"):
        multicrowdnav.parallel_env(config)


def test_parallel_env_draws_each_episode_and_keeps_its_spaces() -> None:
    env = multicrowdnav.parallel_env(_config(robot={"waypoints": True}))
    parallel_api_test(env, num_cycles=200)
    space = env.observation_space("robot_0")
    assert space["nodes"].shape[-1] == 2 * 6 + 3  # the layout with the obstacle label, in every scene
    seen = set()
    for seed in range(12):
        obs, _ = env.reset(seed=seed)
        assert env.config == draw_scene(env.scene_config, seed)
        seen.add(env.config.scenario)
        for observation in obs.values():
            assert space.contains(observation)
    assert len(seen) >= 3
    # the same seed, the same episode, whatever came before
    first, _ = env.reset(seed=4)
    env.reset(seed=9)
    again, _ = env.reset(seed=4)
    for agent in first:
        for key in first[agent]:
            assert np.array_equal(first[agent][key], again[agent][key])


def test_evaluation_over_a_distribution_is_deterministic_and_worker_independent() -> None:
    from sb3_multisoc.evaluation import evaluate
    from sb3_multisoc.evaluation.controllers import make_controller_factory

    factory = make_controller_factory("orca-full")
    one = evaluate(factory, _config(robot={"waypoints": True}), n_episodes=8, seed=1000)
    two = evaluate(factory, _config(robot={"waypoints": True}), n_episodes=8, seed=1000, n_workers=2)
    assert one.metrics == two.metrics
    assert [o.status for o in one.outcomes] == [o.status for o in two.outcomes]


def test_mixture_engine_groups_copies_by_robot_count_and_redraws_at_the_time_limit() -> None:
    config = _config(mode="respawn", max_steps=20)
    engine = SceneMixtureEngine(config, n_copies=5)
    assert engine.groups == [(1, 2), (1, 1), (3, 2)]  # copies 0, 2, 4 have one robot; 1 and 3 three
    assert engine.n_envs == 1 * 3 + 3 * 2
    obs, infos = engine.reset(seeds=list(range(5)))
    assert obs["nodes"].shape[0] == engine.n_envs and len(infos) == engine.n_envs
    scenes = [[e.config for e in engine.engines]]
    rng = np.random.default_rng(0)
    for step in range(1, 61):
        obs, rewards, terminations, truncations, infos = engine.step(rng.uniform(-1, 1, (engine.n_envs, 2)))
        if step % 20 == 0:
            assert truncations.all()
            for info in infos:
                assert "terminal_observation" in info and info["final_status"] in (
                    "timed_out", "reached_goal", "collided")
            scenes.append([e.config for e in engine.engines])
        else:
            assert not truncations.any()
    assert len({c for group in scenes for c in group}) > 4  # new scenes at each time limit
    # a seeded engine draws the same scenes and steps the same episodes
    again = SceneMixtureEngine(config, n_copies=5)
    again.reset(seeds=list(range(5)))
    assert [e.config for e in again.engines] == scenes[0]


def test_vec_env_passes_sb3_checks_and_recurrent_ppo_learns_a_little() -> None:
    from sb3_contrib import RecurrentPPO
    from stable_baselines3.common.env_checker import check_env  # noqa: F401  (single envs only; see below)

    import sb3_multisoc

    venv = sb3_multisoc.make_vec_env(_config(max_steps=30), n_copies=4, seed=0, stagger_time_limits=True)
    assert venv.num_envs == 1 + 3 + 1 + 3
    obs = venv.reset()
    assert venv.observation_space.contains({key: value[0] for key, value in obs.items()})
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=0,
                         policy_kwargs={"architecture": "compact", "edge_sampling": "argmax"})
    model.learn(256, callback=[sb3_multisoc.BatchedSequencesCallback(), sb3_multisoc.TimeLimitBootstrapCallback()])
    assert model.num_timesteps >= 256
    for param in model.policy.parameters():
        assert np.isfinite(param.detach().numpy()).all()


def test_a_seeded_vec_env_is_deterministic() -> None:
    import sb3_multisoc

    runs = []
    for _ in range(2):
        venv = sb3_multisoc.make_vec_env(_config(max_steps=25), n_copies=4, seed=3, monitor=False,
                                         stagger_time_limits=True)
        obs = venv.reset()
        rng = np.random.default_rng(1)
        trace = [obs["ego"].copy()]
        for _ in range(60):
            obs, rewards, dones, _ = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))
            trace.append(np.concatenate([obs["ego"].ravel(), rewards, dones]))
        runs.append(trace)
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b)


def test_a_run_over_a_distribution_stopped_and_continued_ends_as_the_whole_run(tmp_path) -> None:
    import pickle

    import torch as th
    import yaml
    from sb3_contrib import RecurrentPPO

    from sb3_multisoc.run.training import train

    entry = {"mix": {
        "policy": "MultiSocPolicy", "env": "R2H3", "n_timesteps": 3 * 2 * 16 * 3, "n_envs": 3, "n_steps": 16,
        "batch_size": 48, "n_epochs": 1, "normalize": {"norm_obs_keys": ["ego"]},
        "callback": ["sb3_multisoc.run.callbacks.GumbelTemperatureCallback"],
        "policy_kwargs": {"architecture": "compact", "edge_sampling": "argmax"},
        "env_kwargs": {"mode": "respawn", "max_steps": 20, "robot": {"waypoints": True}, "scenes": {
            "robots": [1, 2], "copies_per_engine": 1, "scenes": SCENES["scenes"]}},
        "vec_env_kwargs": {"stagger_time_limits": True},
    }}
    config_file = tmp_path / "mix.yml"
    config_file.write_text(yaml.safe_dump(entry))
    common = {"env": "mix", "config_file": str(config_file), "seed": 5, "verbose": 0, "num_threads": 1}
    whole = train(log_folder=str(tmp_path / "whole"), **common)
    split = train(log_folder=str(tmp_path / "split"), stop_at=96, **common)
    assert (split / "resume").is_dir()
    split = train(trained_agent=str(split), verbose=0, num_threads=1)

    def final(run):
        model = RecurrentPPO.load(run / "R2H3.zip", device="cpu")
        with open(run / "vecnormalize.pkl", "rb") as handle:
            return model.policy.state_dict(), pickle.load(handle)

    (params_a, norm_a), (params_b, norm_b) = final(whole), final(split)
    for key, value in params_a.items():
        assert th.equal(value, params_b[key]), key
    assert np.array_equal(norm_a.obs_rms["ego"].mean, norm_b.obs_rms["ego"].mean)
    assert np.array_equal(norm_a.ret_rms.var, norm_b.ret_rms.var)


# ---------------------------------------------------------------------- issue 45: the checks catch their bugs
@pytest.mark.parametrize(("scenario", "field", "low", "high", "n_humans"), [
    ("corridor", "corridor_width", 0.5, 4.0, 40),
    ("corridor", "corridor_length", 2.0, 16.0, 20),
    ("intersection", "corridor_width", 0.5, 4.0, 10),
    ("doorway", "door_width", 0.3, 2.0, 4),
    ("random_obstacles", "arena_size", 1.5, 10.0, 3),
])
def test_the_lower_end_of_every_geometry_range_is_built(scenario: str, field: str, low: float, high: float,
                                                        n_humans: int) -> None:
    """A range whose upper end builds but whose lower end cannot is refused, naming that end (a check of the upper
    ends alone lets ``corridor_width: [0.5, 4.0]`` with 40 humans through)."""
    def config(bounds: list[float]):
        return multicrowdnav.make_config("R3H10", scenes={"scenes": [
            {"scenario": scenario, "n_humans": [0, n_humans], "geometry": {field: bounds}}]})

    check_distribution(config([high, high]))  # the upper end alone builds
    with pytest.raises(ValueError, match=rf"scenes\.scenes\[0\] \({scenario}, 3 robots, {n_humans} humans, "
                                         rf"{field}={low:g}: a corner of its geometry ranges\) cannot be built: "
                                         rf".*geometry\.{field}={low!r}"):
        check_distribution(config([low, high]))


def test_a_mixed_corner_of_the_geometry_ranges_is_built() -> None:
    """Two ranges whose low ends build together, and whose high ends do, but not a wide door in a narrow room: the
    distribution is refused when it is built (naming that corner), not at the draw that hits it hours later."""
    def scenes(door: list[float], room: list[float]) -> dict:
        return {"scenes": [{"scenario": "doorway", "n_humans": [0, 2],
                            "geometry": {"door_width": door, "room_width": room}}]}

    multicrowdnav.MultiCrowdNavEnv("R1H2", scenes=scenes([1.2, 2.8], [3.0, 8.0]))  # every corner builds
    with pytest.raises(ValueError, match=r"scenes\.scenes\[0\] \(doorway, 1 robots, 2 humans, door_width=4, "
                                         r"room_width=3: a corner of its geometry ranges\) cannot be built: "
                                         r".*door_width"):
        multicrowdnav.MultiCrowdNavEnv("R1H2", scenes=scenes([1.2, 4.0], [3.0, 8.0]))


def test_each_group_draws_its_scenes_from_the_documented_stream() -> None:
    """A seeded reset gives group ``g`` the stream ``SeedSequence([seed of its first copy, SCENE_STREAM, g])``:
    its first scene is that stream's first draw, its next scene the stream's next draw."""
    from multicrowdnav.distribution import SCENE_STREAM

    scenes = {"robots": [1, 2], "copies_per_engine": 1, "scenes": [
        {"scenario": "circle_crossing", "n_humans": [0, 6], "human_policies": ["orca", "sf"]},
        {"scenario": "doorway", "n_humans": [0, 3], "geometry": {"door_width": [1.2, 2.0]}}]}
    config = multicrowdnav.make_config("R2H3", scenes=scenes, mode="respawn", max_steps=5)
    engine = SceneMixtureEngine(config, n_copies=3)
    assert engine.groups == [(1, 1), (1, 1), (2, 1)]
    seeds = [11, 12, 13]
    engine.reset(seeds=seeds)
    streams = [np.random.default_rng(np.random.SeedSequence([seed, SCENE_STREAM, g])) for g, seed in enumerate(seeds)]
    first = [draw_scene(config.replace(n_robots=n), rng=rng) for (n, _), rng in zip(engine.groups, streams,
                                                                                    strict=True)]
    assert [e.config for e in engine.engines] == first
    for g, rng in enumerate(streams):
        assert engine._group_rngs[g].bit_generator.state == rng.bit_generator.state
    for _ in range(5):  # the time limit: every group draws its next scene from its stream
        engine.step(np.zeros((engine.n_envs, 2)))
    assert [e.config for e in engine.engines] == [draw_scene(config.replace(n_robots=n), rng=rng)
                                                  for (n, _), rng in zip(engine.groups, streams, strict=True)]


def test_unseeded_resets_after_a_seeded_one_draw_the_same_scenes_in_two_envs() -> None:
    """Gymnasium's contract: ``reset(seed=s)`` seeds what follows, the scene draws of the unseeded resets too."""
    scenes = {"scenes": [{"scenario": name} for name in ("circle_crossing", "corridor", "doorway", "intersection")]}

    def draws(seed: int) -> list[tuple[str, int]]:
        env = multicrowdnav.MultiCrowdNavEnv("R1H5", scenes=scenes)
        env.reset(seed=seed)
        out = []
        for _ in range(8):
            obs, _ = env.reset()
            out.append((env.config.scenario, env.config.n_humans, obs["robot_0"]["ego"].tobytes()))
        return out

    assert draws(3) == draws(3)
    assert [d[:2] for d in draws(3)] != [d[:2] for d in draws(4)]


@pytest.mark.parametrize("override", [{"scenario": "doorway"}, {"human.policy": "sf"}, {"human": {"policy": "sf"}}])
def test_what_the_distribution_draws_cannot_also_be_set(override: dict) -> None:
    """An explicit scenario or human policy beside ``scenes`` would be ignored by every draw: it is refused."""
    name = next(iter(override)).split(".")[0]
    with pytest.raises(ValueError, match=rf"{name}.*is not allowed with scenes=.*scenes\.scenes\[i\]"):
        multicrowdnav.make_config("R1H3", scenes={"scenes": [{"scenario": "corridor"}]}, **override)
    multicrowdnav.make_config("R1H3", **override)  # alone, each is fine


@pytest.mark.parametrize(("scenario", "field"), [("corridor", "door_width"), ("circle_crossing", "corridor_width"),
                                                 ("doorway", "arena_size")])
def test_a_geometry_range_the_scenario_does_not_read_is_refused(scenario: str, field: str) -> None:
    with pytest.raises(ValueError, match=rf"scenes\.scenes\[0\]: scene\.geometry has \['{field}'\] for "
                                         rf"scenario='{scenario}', which does not read them; allowed: "):
        multicrowdnav.make_config("R1H3", scenes={"scenes": [{"scenario": scenario, "geometry": {field: [1, 2]}}]})


def test_fewer_copies_than_robot_counts_are_refused() -> None:
    """Copy ``c`` runs ``robots[c % len(robots)]``: with 2 copies, 5 and 10 robots would never be trained on."""
    config = multicrowdnav.make_config("R1H2", scenes={"robots": [1, 3, 5, 10], "scenes": [
        {"scenario": "circle_crossing", "n_humans": [0, 2]}]}, mode="respawn")
    with pytest.raises(ValueError, match=r"n_copies=2 is not allowed with scenes\.robots=\[1, 3, 5, 10\].*"
                                         r"allowed: integers >= 4"):
        SceneMixtureEngine(config, n_copies=2)
    assert [n for n, _ in SceneMixtureEngine(config, n_copies=4).groups] == [1, 3, 5, 10]


def test_dotted_keys_update_a_distribution_and_a_value_has_no_dotted_keys() -> None:
    base = multicrowdnav.make_config("R1H5", scenes={"scenes": [{"scenario": "corridor"}], "robots": [1, 3]})
    updated = multicrowdnav.make_config(base, **{"scenes.robots": [2], "scenes.copies_per_engine": 1})
    assert updated.scenes.robots == (2,) and updated.scenes.copies_per_engine == 1
    assert updated.scenes.scenes == base.scenes.scenes
    assert multicrowdnav.make_config("R1H5", **{"scenes.robots": [1, 3]}).scenes.robots == (1, 3)
    with pytest.raises(ValueError, match=r"unknown config key 'scenes\.robot' for SceneDistribution\. "
                                         r"Did you mean 'scenes\.robots'\?"):
        multicrowdnav.make_config("R1H5", **{"scenes.robot": [1]})
    with pytest.raises(ValueError, match=r"config key 'n_robots\.x' is not allowed: n_robots is a value"):
        multicrowdnav.make_config("R1H5", **{"n_robots.x": 3})


def test_a_layout_seed_range_draws_layouts_from_it_only() -> None:
    """Training on layouts 0-49 and testing on 50-99 is two ranges: every draw is in its range, both ends occur."""
    def config(seeds: list[int]):
        return multicrowdnav.make_config("R1H3", scenes={"scenes": [
            {"scenario": "random_obstacles", "n_humans": [0, 3], "geometry": {"layout_seed": seeds}}]})

    train = {draw_scene(config([0, 49]), seed=s).geometry.layout_seed for s in range(2000)}
    test = {draw_scene(config([50, 99]), seed=s).geometry.layout_seed for s in range(2000)}
    assert train == set(range(50)) and test == set(range(50, 100))
    unbounded = multicrowdnav.make_config("R1H3", scenes={"scenes": [{"scenario": "random_obstacles",
                                                                      "n_humans": [0, 3]}]})
    assert max(draw_scene(unbounded, seed=s).geometry.layout_seed for s in range(50)) > 10**6
    with pytest.raises(ValueError, match=r"scene\.geometry\.layout_seed=\[1\.5, 9\] is not allowed; allowed: a "
                                         r"range of integers"):
        config([1.5, 9])
