"""Humans driven by JuPedSim (``human.policy: jupedsim``): the API, goals, walls, determinism, the equality with a
plain JuPedSim simulation, and the errors.

JuPedSim is an optional package: outside CI a missing install skips these tests (but the missing-install error
test), in CI (``CI=true``) it fails them, as :func:`tests.conftest.require_dev` does for the dev extra.
"""

from __future__ import annotations

import importlib
import pickle
import re
import sys

import numpy as np
import pytest

import multicrowdnav
from multicrowdnav import MultiCrowdNavEnv, make_config
from multicrowdnav.batched import BatchedMultiCrowdNav
from multicrowdnav.config import JUPEDSIM_MODELS, jupedsim_iterations
from multicrowdnav.humans.jupedsim_policy import INSTALL, WAYPOINT_DISTANCE, JuPedSimPolicy, walkable_area

from .conftest import in_ci
from .helpers import pettingzoo_tests


def _jupedsim():
    if not in_ci():
        return pytest.importorskip("jupedsim")
    try:
        return importlib.import_module("jupedsim")
    except ImportError as error:
        pytest.fail(f"jupedsim is missing in CI (CI=true): {error}; install it with `bash scripts/bootstrap.sh`",
                    pytrace=False)


@pytest.fixture
def jps():
    return _jupedsim()


def _jupedsim_env(env_id: str, **overrides) -> MultiCrowdNavEnv:
    _jupedsim()
    human = {"policy": "jupedsim", **overrides.pop("human", {})}
    return MultiCrowdNavEnv(env_id, human=human, **overrides)


def _still(env: MultiCrowdNavEnv) -> dict[str, np.ndarray]:
    return {a: np.zeros(2, dtype=np.float32) for a in env.agents}


PRESETS = [
    ("R2H10", {"human": {"policy": "jupedsim"}}),
    ("R2H8", {"scenario": "doorway", "human": {"policy": "jupedsim", "jupedsim_model": "social_force"}}),
    ("R2H6", {"mode": "respawn", "max_steps": 40,
              "human": {"policy": "jupedsim", "jupedsim_model": "anticipation_velocity"}}),
]
_api, _seed = pettingzoo_tests(PRESETS)


@pytest.mark.parametrize(("env_id", "overrides"), PRESETS)
def test_parallel_api(env_id: str, overrides: dict) -> None:
    _jupedsim()
    _api(env_id, overrides)


@pytest.mark.parametrize(("env_id", "overrides"), PRESETS)
def test_parallel_seed(env_id: str, overrides: dict) -> None:
    _jupedsim()
    _seed(env_id, overrides)


def test_the_models_are_jupedsims(jps) -> None:
    """Every name of ``human.jupedsim_model`` builds its JuPedSim model, and every model of JuPedSim has a name."""
    from multicrowdnav.humans.jupedsim_policy import _model

    classes = {type(_model(jps, name, 0)).__name__ for name in JUPEDSIM_MODELS}
    assert classes == {name for name in dir(jps) if re.fullmatch(r"[A-Za-z]+Model(V\d)?", name)}
    assert jps.__version__ == "1.4.2"


def test_humans_reach_their_goals_in_an_open_scene() -> None:
    """In circle crossing without walls every human reaches its goal (and gets a new one) within the time limit."""
    env = _jupedsim_env("R1H6", max_steps=200, human={"jupedsim_model": "collision_free_speed"})
    env.reset(seed=3)
    humans = env.world.humans
    first = env.world.goal[humans].copy()
    reached = np.zeros(6, dtype=bool)
    robot = env.world.robots
    for _ in range(200):
        env.world.position[robot] = [30.0, 30.0]  # the robot out of the way (the humans ignore it anyway)
        if not env.agents:
            break
        env.step(_still(env))
        reached |= (env.world.goal[humans] != first).any(axis=1)
    assert reached.all(), reached


@pytest.mark.parametrize("model", JUPEDSIM_MODELS)
def test_humans_never_cross_a_wall(model: str) -> None:
    """In the doorway no human's centre enters a wall, nor moves through one, in a whole episode."""
    env = _jupedsim_env("R1H10", scenario="doorway", mode="respawn", max_steps=120, human={"jupedsim_model": model})
    env.reset(seed=5)
    obstacles = env.world.obstacles
    humans = env.world.humans
    moved = 0.0
    for _ in range(120):
        before = env.world.position[humans].copy()
        env.step(_still(env))
        after = env.world.position[humans]
        assert (obstacles.clearance(after) > 0.0).all()
        assert not obstacles.blocked(before, after).any()
        moved += float(np.abs(after - before).sum())
    assert moved > 10.0  # they walked


@pytest.mark.exact
@pytest.mark.parametrize("model", ["collision_free_speed", "anticipation_velocity", "warp_driver"])
def test_same_seed_same_episode(model: str) -> None:
    """Two runs of a seed give the same episode, bit for bit (the anticipation velocity model draws its own seed
    from the episode's); another seed another one."""

    def run(seed: int) -> np.ndarray:
        env = _jupedsim_env("R2H8", scenario="doorway", max_steps=60, human={"jupedsim_model": model})
        env.reset(seed=seed)
        rng = np.random.default_rng(0)
        states = []
        while env.agents:
            env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
            states.append(np.concatenate([env.world.position.ravel(), env.world.velocity.ravel(),
                                          env.world.goal.ravel()]))
        return np.stack(states)

    first, second = run(11), run(11)
    assert first.shape == second.shape and first.tobytes() == second.tobytes()
    other = run(12)
    assert first.shape != other.shape or not np.array_equal(first, other)


def test_trajectories_are_those_of_a_plain_jupedsim_simulation(jps) -> None:
    """The humans of the env walk as the agents of a JuPedSim simulation of the same area, agents and parameters
    driven directly, as long as no goal changes (to a rounding: the engine integrates displacement / time_step)."""
    env = _jupedsim_env("R1H8", scenario="doorway", human={"jupedsim_model": "collision_free_speed"})
    env.reset(seed=2)
    world = env.world
    humans = world.humans
    start, goal = world.position[humans].copy(), world.goal[humans].copy()
    sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(), geometry=walkable_area(world.obstacles,
                                                                                      np.concatenate([start, goal])),
                         dt=0.01)
    ids = []
    for h in range(world.n_humans):
        stage = sim.add_waypoint_stage(tuple(goal[h]), WAYPOINT_DISTANCE)
        journey = sim.add_journey(jps.JourneyDescription([stage]))
        ids.append(sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(
            position=tuple(start[h]), journey_id=journey, stage_id=stage, radius=float(world.radius[1 + h]),
            desired_speed=float(world.v_pref[1 + h]))))
    steps = 0
    while env.agents and (world.goal[humans] == goal).all() and steps < 60:
        env.step(_still(env))
        sim.iterate(25)
        direct = np.array([sim.agent(i).position for i in ids])
        np.testing.assert_allclose(world.position[humans], direct, rtol=0.0, atol=1e-12)
        steps += 1
    assert steps >= 20


def test_the_batched_engine_runs_each_copy_as_a_single_env() -> None:
    """Copy ``c`` of a batched engine reseeded with ``s`` runs the episode of an env reset with ``s``."""
    config = make_config("R2H6", human={"policy": "jupedsim"})
    _jupedsim()
    engine = BatchedMultiCrowdNav(config, n_copies=2)
    engine.reset(seeds=[4, 9])
    env = MultiCrowdNavEnv(config)
    env.reset(seed=9)
    for _ in range(30):
        engine.advance(np.zeros((2, 2, 2)))
        env.step(_still(env))
        assert env.agents
        np.testing.assert_array_equal(engine.batch.position[1], env.world.position)


def test_a_pickled_engine_goes_on_from_the_worlds_state() -> None:
    """JuPedSim's simulations do not pickle: a restored engine rebuilds them from the world's state and goes on."""
    _jupedsim()
    engine = BatchedMultiCrowdNav(make_config("R1H6", scenario="doorway", human={"policy": "jupedsim"}), n_copies=1)
    engine.reset(seeds=[1])
    for _ in range(5):
        engine.advance(np.zeros((1, 1, 2)))
    restored = pickle.loads(pickle.dumps(engine))
    before = restored.batch.position.copy()
    for _ in range(5):
        restored.advance(np.zeros((1, 1, 2)))
    assert not np.array_equal(before, restored.batch.position)
    assert (restored.batch.obstacles.clearance(restored.batch.position[0, 1:]) > 0.0).all()


def test_a_scene_distribution_with_jupedsim_humans_steps() -> None:
    _jupedsim()
    scenes = {"scenes": [{"scenario": "doorway", "n_humans": [2, 4], "human_policies": ["orca", "jupedsim"]},
                         {"scenario": "circle_crossing", "n_humans": [3, 5], "human_policies": ["jupedsim"]}]}
    env = MultiCrowdNavEnv("R1H4", scenes=scenes, max_steps=20)
    for seed in range(4):
        env.reset(seed=seed)
        while env.agents:
            env.step(_still(env))


def test_a_bad_model_name_is_refused_naming_the_models() -> None:
    with pytest.raises(ValueError, match=r"human.jupedsim_model='cfs' is not allowed; choose one of \[.*"
                                         r"'collision_free_speed'.*'warp_driver'\]"):
        make_config("R1H5", human={"policy": "jupedsim", "jupedsim_model": "cfs"})


def test_humans_that_see_robots_are_refused() -> None:
    with pytest.raises(ValueError, match="human.see_robots=True is not allowed with human.policy='jupedsim'"):
        make_config("R1H5", human={"policy": "jupedsim", "see_robots": True})
    scenes = {"scenes": [{"scenario": "doorway", "n_humans": [2, 4], "human_policies": ["jupedsim"]}]}
    with pytest.raises(ValueError, match="see_robots=True is not allowed"):
        MultiCrowdNavEnv("R1H4", scenes=scenes, human={"see_robots": True})
    make_config("R1H5", human={"policy": "orca", "see_robots": True})  # the other policies still may


def test_a_time_step_that_is_not_whole_iterations_is_refused() -> None:
    with pytest.raises(ValueError, match=r"human.jupedsim_dt=0.03 does not divide time_step=0.25"):
        make_config("R1H5", human={"policy": "jupedsim", "jupedsim_dt": 0.03})
    with pytest.raises(ValueError, match=r"human.jupedsim_dt=0.02 does not divide time_step=0.01"):
        make_config("R1H5", time_step=0.01, human={"policy": "jupedsim", "jupedsim_dt": 0.02})
    make_config("R1H5", human={"policy": "jupedsim", "jupedsim_dt": 0.05})
    # by default, the longest step of at most 0.01 s that divides time_step
    assert jupedsim_iterations(0.25, None) == 25 and 0.25 / 25 == 0.01
    assert jupedsim_iterations(0.1, None) == 10 and jupedsim_iterations(0.33, None) == 33
    assert jupedsim_iterations(0.005, None) == 1
    make_config("R1H5", time_step=0.4747, human={"policy": "jupedsim"})
    make_config("R1H5", human={"policy": "orca", "jupedsim_dt": 0.03})  # unused without JuPedSim humans


def test_a_missing_install_names_the_command(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "jupedsim", None)  # `import jupedsim` now raises ImportError
    config = make_config("R1H5", human={"policy": "jupedsim"})  # the config itself needs no install
    with pytest.raises(ImportError, match="needs the jupedsim package") as error:
        MultiCrowdNavEnv(config)
    assert INSTALL in str(error.value)
    MultiCrowdNavEnv("R1H5").reset(seed=0)  # nothing else needs it


def test_the_policy_is_registered_and_on_the_command_line() -> None:
    assert "jupedsim" in multicrowdnav.HUMAN_POLICIES
    _jupedsim()
    assert isinstance(MultiCrowdNavEnv("R1H3", human={"policy": "jupedsim"}).human_policy, JuPedSimPolicy)


def test_an_unplaceable_human_is_an_error(jps) -> None:
    """A human put by hand into a wall is not moved: the restart of its simulation fails, naming it."""
    env = _jupedsim_env("R1H3", scenario="doorway")
    env.reset(seed=0)
    env.world.position[1] = env.world.obstacles.shapes[0].vertices[0]  # a corner of a wall
    with pytest.raises(RuntimeError, match="JuPedSim cannot place human 0"):
        env.step(_still(env))
