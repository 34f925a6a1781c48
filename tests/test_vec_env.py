"""The multi-robot -> SB3 VecEnv bridge, with the real SuperSuit and the real RecurrentPPO."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.vec_env import VecMonitor

import sb3_multisoc  # noqa: F401  (registers MultiSocPolicy)
from multicrowdnav import MultiCrowdNavEnv, make_config
from sb3_multisoc.vec_env import MultiRobotVecEnv, make_vec_env, make_vec_normalize

#: robots that reach their goals within a few steps when driven straight at them
EASY = {"robot_area": 3.0, "robot_min_travel": 1.0, "max_steps": 30}


def goal_actions(obs: dict[str, np.ndarray]) -> np.ndarray:
    to_goal = obs["ego"][:, 4:6]
    dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
    return (to_goal / np.maximum(dist, 1e-9) * np.minimum(1.0, dist / 0.25)).astype(np.float32)


def test_layout_and_distinct_copy_seeds() -> None:
    venv = make_vec_env("R3H4", n_copies=3, seed=7, monitor=False)
    assert venv.num_envs == 9
    obs = venv.reset()
    starts = obs["ego"][:, :2].reshape(3, 3, 2)
    assert not np.allclose(starts[0], starts[1]) and not np.allclose(starts[1], starts[2])
    venv.close()


def test_seeding_is_reproducible_and_independent_of_processes() -> None:
    first = make_vec_env("R2H3", n_copies=4, seed=11, monitor=False)
    again = make_vec_env("R2H3", n_copies=4, seed=11, monitor=False)
    multi = make_vec_env("R2H3", n_copies=4, num_cpus=2, seed=11, monitor=False)
    other = make_vec_env("R2H3", n_copies=4, seed=12, monitor=False)
    try:
        obs = [v.reset()["ego"] for v in (first, again, multi, other)]
        np.testing.assert_array_equal(obs[0], obs[1])
        np.testing.assert_array_equal(obs[0], obs[2])
        assert not np.allclose(obs[0], obs[3])
        # copies in different processes do not share streams either
        per_copy = obs[2][:, :2].reshape(4, 2, 2)
        for a in range(4):
            for b in range(a + 1, 4):
                assert not np.allclose(per_copy[a], per_copy[b])
        actions = np.zeros((8, 2), dtype=np.float32)
        for _ in range(5):
            step_single = first.step(actions)
            step_multi = multi.step(actions)
        np.testing.assert_array_equal(step_single[0]["nodes"], step_multi[0]["nodes"])
        np.testing.assert_array_equal(step_single[1], step_multi[1])
    finally:
        for v in (first, again, multi, other):
            v.close()


@pytest.mark.slow
def test_recurrent_ppo_seed_works() -> None:
    """RecurrentPPO's ``seed`` seeds the simulators through ``VecEnv.seed`` (the venv itself gets no seed here):
    the same seed gives the same episodes and parameters, another seed other episodes."""

    def build(seed: int, learn: bool) -> tuple[RecurrentPPO, np.ndarray]:
        # the seed also seeds torch's and numpy's global generators: each model learns before the next is built
        venv = make_vec_env("R2H2", n_copies=2, max_steps=10)
        model = RecurrentPPO("MultiInputLstmPolicy", venv, n_steps=8, batch_size=16, seed=seed, n_epochs=1)
        starts = venv.reset()["ego"]  # the first reset after seed() draws from the seed
        if learn:
            model.learn(32)
            assert model.num_timesteps == 32
        venv.close()
        return model, starts

    (first, starts), (again, starts_again), (_, starts_other) = build(5, True), build(5, True), build(6, False)
    np.testing.assert_array_equal(starts, starts_again)
    assert not np.allclose(starts, starts_other)
    np.testing.assert_array_equal(first.rollout_buffer.observations["ego"], again.rollout_buffer.observations["ego"])
    params, params_again = first.policy.state_dict(), again.policy.state_dict()
    assert all(th.equal(params[k], params_again[k]) for k in params)


def test_time_limit_is_a_truncation_with_terminal_observation() -> None:
    venv = make_vec_env("R2H3", n_copies=2, seed=0, max_steps=6, monitor=False, robot={"v_pref": 0.01})
    venv.reset()
    for step in range(6):
        obs, rewards, dones, infos = venv.step(np.zeros((4, 2), dtype=np.float32))
        if step < 5:
            assert not dones.any()
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert venv.observation_space.contains(info["terminal_observation"])
        assert info["final_status"] == "timed_out"
    # the returned observation is the first of the next episode
    assert not np.allclose(obs["ego"][:, :2], infos[0]["terminal_observation"]["ego"][:2])


def test_respawned_robot_ends_only_its_own_episode() -> None:
    venv = make_vec_env("R3H0", n_copies=2, seed=1, monitor=False, **EASY)
    obs = venv.reset()
    seen_done = np.zeros(6, dtype=bool)
    for _ in range(29):
        obs, rewards, dones, infos = venv.step(goal_actions(obs))
        for i in np.flatnonzero(dones):
            seen_done[i] = True
            info = infos[i]
            assert info["robot_episode_done"] and info["final_status"] in ("reached_goal", "collided")
            assert info["TimeLimit.truncated"] is False
            terminal = info["terminal_observation"]
            if info["final_status"] == "reached_goal":
                assert np.linalg.norm(terminal["ego"][4:6]) < 0.3  # it was at its goal
            assert np.linalg.norm(obs["ego"][i, 4:6]) >= 1.0  # and now has a new one
        for i in np.flatnonzero(~dones):
            assert "terminal_observation" not in infos[i]
    assert seen_done.all()


def test_episode_starts_follow_robot_boundaries_in_recurrent_ppo() -> None:
    venv = make_vec_env("R2H0", n_copies=2, seed=3, monitor=False, **{**EASY, "max_steps": 6})
    recorded: list[np.ndarray] = []
    original = venv.step_wait

    def recording_step_wait():
        out = original()
        recorded.append(out[2].copy())
        return out

    venv.step_wait = recording_step_wait  # type: ignore[method-assign]
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=16, batch_size=32, seed=0, n_epochs=1,
                         policy_kwargs={"architecture": "compact"})
    model.learn(16 * venv.num_envs)
    dones = np.array(recorded)
    # the buffer was flattened env-major for the update: back to (n_steps, n_envs)
    starts = model.rollout_buffer.episode_starts.reshape(venv.num_envs, 16).T
    np.testing.assert_array_equal(starts[1:], dones[:-1].astype(np.float32))
    assert dones.any()


def test_render_mode_and_render() -> None:
    venv = make_vec_env("R2H3", n_copies=2, seed=0, render_mode="rgb_array")
    assert venv.render_mode == "rgb_array"
    venv.reset()
    frame = venv.render()
    assert frame.shape == (640, 640, 3) and frame.dtype == np.uint8
    assert make_vec_env("R1H1", n_copies=1).render() is None


def test_vec_monitor_per_robot_episodes() -> None:
    venv = make_vec_env("R3H0", n_copies=1, seed=2, **EASY)
    assert isinstance(venv, VecMonitor)
    obs = venv.reset()
    episodes = []
    for _ in range(29):
        obs, rewards, dones, infos = venv.step(goal_actions(obs))
        episodes += [info["episode"] for info in infos if "episode" in info]
    assert len(episodes) >= 3
    for episode in episodes:
        assert episode["l"] >= 1 and np.isfinite(episode["r"])
        assert episode["final_status"] in ("reached_goal", "collided")


def test_vec_normalize_keeps_masks() -> None:
    venv = make_vec_normalize(make_vec_env("R2H6", n_copies=2, seed=0))
    obs = venv.reset()
    for _ in range(5):
        obs, *_ = venv.step(np.zeros((4, 2), dtype=np.float32))
    assert set(np.unique(obs["node_mask"])) <= {0.0, 1.0}
    assert set(np.unique(obs["visibility"])) <= {0.0, 1.0}
    assert np.isfinite(obs["nodes"]).all() and np.isfinite(obs["ego"]).all()


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="mode='episode'"):
        MultiRobotVecEnv(make_config("R2H2"))
    with pytest.raises(ValueError, match="n_copies"):
        make_vec_env("R2H2", n_copies=0)
    with pytest.raises(ValueError, match="num_cpus"):
        make_vec_env("R2H2", num_cpus=-1)
    with pytest.raises(ValueError, match="backend='gpu' is not allowed"):
        make_vec_env("R2H2", backend="gpu")
    with pytest.raises(ValueError, match="num_cpus=2 needs backend='supersuit'"):
        make_vec_env("R2H2", n_copies=2, num_cpus=2, backend="batched")
    assert make_vec_env("R2H2", n_copies=2, num_cpus=2, monitor=False).backend == "supersuit"
    assert make_vec_env("R2H2", n_copies=2, monitor=False).backend == "batched"


def test_bad_seeds_and_keyword_typos_are_refused_by_name() -> None:
    # refused when the env is built or seeded, not at the first reset by numpy's SeedSequence
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match=rf"seed={bad!r} is not allowed; allowed: integers >= 0 \(or None\)"):
            make_vec_env("R1H2", n_copies=2, seed=bad)
    venv = make_vec_env("R1H2", n_copies=2, seed=np.int64(3), monitor=False)  # numpy integers are seeds
    for bad in (1.5, -2, False):
        with pytest.raises(ValueError, match=rf"seed={bad!r} is not allowed"):
            venv.seed(bad)
    assert venv.seed(np.uint32(5)) == [5, 5]
    venv.reset()
    # a typo of make_vec_env's own keywords is suggested as such, not as a config key
    with pytest.raises(ValueError, match="unknown keyword 'sead' for make_vec_env.*Did you mean 'seed'"):
        make_vec_env("R1H2", sead=3)
    with pytest.raises(ValueError, match="unknown keyword 'n_copy' for make_vec_env.*Did you mean 'n_copies'"):
        make_vec_env("R1H2", n_copy=4)
    with pytest.raises(ValueError, match="unknown config key 'rewardd' for MultiCrowdNavConfig. Did you mean 'reward'"):
        make_vec_env("R1H2", rewardd={})
    with pytest.raises(ValueError, match="unknown config key 'humn'.*Did you mean 'human'"):
        make_vec_env("R1H2", **{"humn.policy": "sf"})


def test_batched_backend_rejects_bad_actions_by_name() -> None:
    venv = make_vec_env("R2H2", n_copies=2, monitor=False)
    venv.reset()
    with pytest.raises(ValueError, match=r"actions have shape \(3, 2\); expected \(4, 2\)"):
        venv.step(np.zeros((3, 2), dtype=np.float32))
    actions = np.zeros((4, 2), dtype=np.float32)
    actions[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"action 3 \(copy 1, robot 1\) is \[0.0, nan\]; it must be finite"):
        venv.step(actions)


def test_robot_finishing_on_the_time_limit_step_is_terminal_with_its_own_final_observation() -> None:
    def steps_to_goal(max_steps: int):
        venv = make_vec_env("R1H0", n_copies=1, seed=4, monitor=False, **{**EASY, "max_steps": max_steps})
        obs = venv.reset()
        for step in range(1, max_steps + 1):
            obs, _, dones, infos = venv.step(goal_actions(obs))
            if dones[0]:
                return step, infos[0]
        raise AssertionError("never done")

    k, first = steps_to_goal(40)
    assert first["final_status"] == "reached_goal" and k < 40
    step, info = steps_to_goal(k)  # now the goal is reached exactly on the time-limit step
    assert step == k
    assert info["final_status"] == "reached_goal"
    assert info["TimeLimit.truncated"] is False  # a real terminal transition: no bootstrap
    assert np.linalg.norm(info["terminal_observation"]["ego"][4:6]) < 0.3


def test_batched_stacking_equals_supersuits_generic_path() -> None:
    """The bridge's stacking shortcuts give exactly SuperSuit's arrays, through resets and respawns."""
    import supersuit
    from supersuit.vector import ConcatVecEnv

    from sb3_multisoc.vec_env import _copy_fn

    config = make_config("R3H4", mode="respawn", **EASY)
    ours = MultiRobotVecEnv(config, n_copies=3, backend="supersuit")
    reference_fns = [
        lambda c=c: supersuit.pettingzoo_env_to_vec_env_v1(_copy_fn(config, c, None)().par_env) for c in range(3)
    ]
    reference = ConcatVecEnv(reference_fns, ours.observation_space, ours.action_space)
    assert type(ours.venv) is not ConcatVecEnv, "the shortcut is not in use"
    seed = 5 * 2**20
    obs, _ = ours.venv.reset(seed=seed)
    expected, _ = reference.reset(seed=seed)
    rng = np.random.default_rng(0)
    n_ended = n_truncated = 0
    for _ in range(70):  # past the time limit of 30 steps: automatic resets; goals reached: respawns
        for key in expected:
            np.testing.assert_array_equal(obs[key], expected[key], err_msg=key)
            assert obs[key].dtype == expected[key].dtype and obs[key].shape == expected[key].shape
        actions = np.clip(goal_actions(obs) + rng.normal(0, 0.2, (9, 2)), -1, 1).astype(np.float32)
        obs, rewards, terms, truncs, infos = ours.venv.step(actions)
        expected, expected_rewards, _, expected_truncs, expected_infos = reference.step(actions)
        np.testing.assert_array_equal(rewards, expected_rewards)
        np.testing.assert_array_equal(truncs, expected_truncs)
        n_ended += sum(bool(info.get("robot_episode_done")) for info in infos)
        n_truncated += int(truncs.sum())
        for info, expected_info in zip(infos, expected_infos, strict=True):
            assert info.keys() == expected_info.keys()
    assert n_ended > 0 and n_truncated > 0, (n_ended, n_truncated)
    ours.close()
    reference.close()


def _assert_same(ours, reference, path: str = "") -> None:
    """Equal values of equal types, recursively (arrays: equal dtype, shape and every element)."""
    if isinstance(reference, dict):
        assert ours.keys() == reference.keys(), (path, ours.keys() ^ reference.keys())
        for key in reference:
            _assert_same(ours[key], reference[key], f"{path}/{key}")
    elif isinstance(reference, np.ndarray):
        assert ours.dtype == reference.dtype and ours.shape == reference.shape, path
        np.testing.assert_array_equal(ours, reference, err_msg=path)
    elif isinstance(reference, (list, tuple)):
        assert type(ours) is type(reference) and len(ours) == len(reference), path
        for i, (a, b) in enumerate(zip(ours, reference, strict=True)):
            _assert_same(a, b, f"{path}[{i}]")
    else:
        assert type(ours) is type(reference) and ours == reference, (path, ours, reference)


@pytest.mark.parametrize(
    ("env_id", "overrides"),
    [
        ("R4H10", {}),
        ("R3H6", {"human": {"policy": "sf"}}),
        ("R3H6", {"human": {"policy": "orca+sf", "randomize_attributes": True}}),
        ("R3H6", {"human": {"policy": "orca+fov", "see_robots": True}}),
        ("R3H0", {}),
    ],
)
def test_batched_backend_equals_the_supersuit_backend(env_id: str, overrides: dict) -> None:
    """Same seed, same episodes: observations, rewards, flags and every info, bit for bit.

    Over 90 steps with a 25-step time limit, so that respawns, human goal changes and automatic resets of
    every copy all happen.
    """
    kwargs = {**EASY, "max_steps": 25, **overrides}
    batched = make_vec_env(env_id, n_copies=3, seed=9, monitor=False, backend="batched", **kwargs)
    reference = make_vec_env(env_id, n_copies=3, seed=9, monitor=False, backend="supersuit", **kwargs)
    obs = batched.reset()
    _assert_same(obs, reference.reset())
    _assert_same(batched.reset_infos, reference.reset_infos)
    rng = np.random.default_rng(1)
    n_ended = 0
    for step in range(90):
        if step % 2:
            actions = rng.uniform(-2.0, 2.0, (batched.num_envs, 2)).astype(np.float32)
        else:
            actions = goal_actions(obs)
        out = batched.step(actions)
        _assert_same(out, reference.step(actions), f"step {step}")
        obs = out[0]
        n_ended += sum(bool(info.get("robot_episode_done")) for info in out[3])
    assert n_ended > 0


def test_recurrent_ppo_learns_the_same_on_both_backends() -> None:
    """A seeded MultiSoc RecurrentPPO run reaches identical parameters whichever backend steps the copies."""
    parameters = {}
    for backend in ("batched", "supersuit"):
        venv = make_vec_env("R2H3", n_copies=2, seed=4, backend=backend, **{**EASY, "max_steps": 12})
        model = RecurrentPPO("MultiSocPolicy", venv, n_steps=16, batch_size=32, n_epochs=2, seed=4,
                             policy_kwargs={"architecture": "compact"})
        model.learn(2 * 16 * venv.num_envs)
        parameters[backend] = [p.detach().clone() for p in model.policy.parameters()]
    initial = RecurrentPPO("MultiSocPolicy", make_vec_env("R2H3", n_copies=2, seed=4), seed=4,
                           policy_kwargs={"architecture": "compact"}).policy.parameters()
    assert any(not th.equal(p, q) for p, q in zip(parameters["batched"], initial, strict=True)), "nothing learned"
    for p, q in zip(parameters["batched"], parameters["supersuit"], strict=True):
        assert th.equal(p, q)


def test_batched_backend_renders_the_frames_of_the_supersuit_backend() -> None:
    frames = {}
    for backend in ("batched", "supersuit"):
        venv = make_vec_env("R2H3", n_copies=2, seed=6, render_mode="rgb_array", backend=backend,
                            **{**EASY, "max_steps": 8})
        obs = venv.reset()
        frames[backend] = [venv.render()]
        for _ in range(11):  # through a time-limit reset of copy 0 (its trail restarts)
            obs, *_ = venv.step(goal_actions(obs))
            frames[backend].append(venv.render())
    for ours, reference in zip(frames["batched"], frames["supersuit"], strict=True):
        np.testing.assert_array_equal(ours, reference)


@pytest.mark.parametrize("draw", range(12))
def test_batched_backend_equals_supersuit_on_random_configs(draw: int) -> None:
    """Random valid configurations of the soak benchmark (sizes capped for speed), random actions."""
    from tests.test_soak import soak_module

    rng = np.random.default_rng(1000 + draw)
    overrides = soak_module.draw_overrides(rng)
    overrides.update(mode="respawn", max_steps=min(overrides["max_steps"], 30),
                     n_robots=min(overrides["n_robots"], 6), n_humans=min(overrides["n_humans"], 25))
    if overrides["n_humans"] == 0 or overrides["scenario"] == "multi_robot":
        overrides.update(n_humans=0, scenario="multi_robot")
    envs = [make_vec_env("R1H1", n_copies=2, seed=draw, monitor=False, backend=b, **overrides)
            for b in ("batched", "supersuit")]
    _assert_same(envs[0].reset(), envs[1].reset())
    v_pref = envs[0].config.robot.v_pref
    for step in range(45):
        actions = rng.uniform(-1.5 * v_pref, 1.5 * v_pref, (envs[0].num_envs, 2)).astype(np.float32)
        _assert_same(envs[0].step(actions), envs[1].step(actions), f"{overrides} step {step}")


def test_batched_engine_rejects_bad_arguments_by_name() -> None:
    from multicrowdnav import BatchedMultiCrowdNav

    config = make_config("R2H2", mode="respawn")
    with pytest.raises(ValueError, match="auto_reset=True is not allowed with mode='episode'"):
        BatchedMultiCrowdNav(make_config("R2H2"), 2, auto_reset=True)
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match=f"n_copies={bad!r} must be an integer >= 1"):
            BatchedMultiCrowdNav(config, bad)
    with pytest.raises(ValueError, match="render_mode='human' is not supported"):
        BatchedMultiCrowdNav(config, 2, render_mode="human")
    engine = BatchedMultiCrowdNav(config, 2)
    with pytest.raises(RuntimeError, match="before reset"):
        engine.step(np.zeros((4, 2), dtype=np.float32))
    with pytest.raises(ValueError, match="seeds has 3 entries; expected one per copy \\(2\\)"):
        engine.reset(seeds=[1, 2, 3])
    obs, infos = engine.reset(seeds=[1, None])
    assert obs["ego"].shape == (4, 9) and len(infos) == 4
    with pytest.raises(ValueError, match="actions must be a numeric"):
        engine.step([["a", "b"]] * 4)


@pytest.mark.parametrize("motion", ["goal_seeking", "stop", "constant_velocity"])
def test_episode_mode_engine_copies_run_the_envs_episodes(motion: str) -> None:
    """In episode mode, copy ``c`` of an engine runs what a MultiCrowdNavEnv with the same seed runs, bit for bit,
    until its episode ends (finished robots keep moving; each one's reward and status freeze)."""
    from multicrowdnav import BatchedMultiCrowdNav

    config = make_config("R3H4", max_steps=60, finished_robot_motion=motion)
    seeds = [5, 6, 7]
    engine = BatchedMultiCrowdNav(config, len(seeds))
    obs, _ = engine.reset(seeds=seeds)
    envs = [MultiCrowdNavEnv(config) for _ in seeds]
    env_obs = [env.reset(seed=seed)[0] for env, seed in zip(envs, seeds, strict=True)]
    rng = np.random.default_rng(0)
    n_ended = 0
    for _ in range(config.max_steps):
        velocity = rng.uniform(-1.0, 1.0, size=(len(seeds), config.n_robots, 2))
        result = engine.advance(velocity)
        for c, env in enumerate(envs):
            if not env.agents:
                continue
            live = [env.robot_index(a) for a in env.agents]
            assert result.live[c].tolist() == [j in live for j in range(config.n_robots)]
            env_obs, rewards, terms, truncs, infos = env.step({a: velocity[c, env.robot_index(a)] for a in env.agents})
            np.testing.assert_array_equal(engine.batch.position[c], env.world.position)
            for agent, ob in env_obs.items():
                row = c * config.n_robots + env.robot_index(agent)
                for key, value in ob.items():
                    np.testing.assert_array_equal(result.observations[key][row], value)
                assert result.infos[row] == infos[agent]
                assert float(result.rewards[c, env.robot_index(agent)]) == rewards[agent]
                assert bool(result.finished[c, env.robot_index(agent)]) == terms[agent]
            n_ended += not env.agents
    assert n_ended == len(seeds)


@pytest.mark.parametrize("backend", ["batched", "supersuit"])
def test_staggered_time_limits_spread_the_copies_resets(backend: str) -> None:
    """Copy c starts its clock at c * max_steps // n_copies: the copies hit their time limits on different steps
    (copy c first after max_steps - offset steps, then every max_steps), the same for the same seed."""
    max_steps, n_copies = 12, 4

    def truncation_steps() -> dict[int, list[int]]:
        venv = make_vec_env("R2H3", n_copies=n_copies, seed=0, monitor=False, backend=backend,
                            stagger_time_limits=True, max_steps=max_steps)
        assert isinstance(venv, MultiRobotVecEnv) and venv.clock_offsets() == [0, 3, 6, 9]
        venv.reset()
        steps: dict[int, list[int]] = {c: [] for c in range(n_copies)}
        for t in range(1, 2 * max_steps + 1):
            _, _, dones, infos = venv.step(np.zeros((venv.num_envs, 2), dtype=np.float32))
            for c in range(n_copies):
                if infos[2 * c].get("TimeLimit.truncated"):
                    steps[c].append(t)
        venv.close()
        return steps

    steps = truncation_steps()
    assert steps == {c: [max_steps - 3 * c, 2 * max_steps - 3 * c] for c in range(n_copies)}
    assert truncation_steps() == steps


def test_staggered_time_limits_need_the_copies_in_this_process() -> None:
    with pytest.raises(ValueError, match="stagger_time_limits"):
        make_vec_env("R2H3", n_copies=2, num_cpus=2, stagger_time_limits=True)
    with pytest.raises(ValueError, match="stagger_time_limits"):
        make_vec_env("R2H3", n_copies=2, stagger_time_limits=1)
