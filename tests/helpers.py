"""Test helpers shared by several test modules (pytest's own hooks and :func:`~tests.conftest.require_dev` are in
``conftest.py``).

* :func:`load_script`: a script that is not a package module (a benchmark, a data generator) as a module;
* :func:`pettingzoo_tests`: PettingZoo's API and seed tests over a module's presets;
* :func:`freeze`, :func:`assert_starts_keep_clear`, :func:`respawns_and_new_goals`: scene edits and spawn checks;
* :func:`final_state`: what a training run left in its folder.
"""

from __future__ import annotations

import csv
import importlib.util
import pickle
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import multicrowdnav
from multicrowdnav import MultiCrowdNavEnv

#: the repository's root
ROOT = Path(__file__).resolve().parents[1]


def load_script(path: Path, name: str) -> ModuleType:
    """Import the script at ``path`` as a module named ``name`` (it runs the script's top level, not its main).

    :param path: the script, e.g. ``ROOT / "benchmarks" / "compare.py"``
    :param name: the module's name (its ``__name__``; not put in ``sys.modules``)
    """
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def pettingzoo_tests(presets: Sequence[tuple[str, dict[str, Any]]]) -> tuple[Callable[..., None], Callable[..., None]]:
    """PettingZoo's ``parallel_api_test`` (200 cycles) and ``parallel_seed_test`` on every preset, as the two test
    functions of a module: ``test_parallel_api, test_parallel_seed = pettingzoo_tests(PRESETS)``.

    :param presets: ``(env_id, overrides)`` pairs for :func:`multicrowdnav.parallel_env`
    """

    @pytest.mark.parametrize(("env_id", "overrides"), presets)
    def test_parallel_api(env_id: str, overrides: dict) -> None:
        parallel_api_test(multicrowdnav.parallel_env(env_id, **overrides), num_cycles=200)

    @pytest.mark.parametrize(("env_id", "overrides"), presets)
    def test_parallel_seed(env_id: str, overrides: dict) -> None:
        parallel_seed_test(lambda: multicrowdnav.parallel_env(env_id, **overrides))

    return test_parallel_api, test_parallel_seed


def freeze(env: MultiCrowdNavEnv, i: int, position: np.ndarray) -> None:
    """Put entity ``i`` (a human) at ``position`` [m] and keep it there: zero velocity, its goal there, v_pref 0.

    ``v_pref`` 0 also keeps it still when the scenario hands it a new goal on arrival.
    """
    world = env.world
    world.position[i] = position
    world.prev_position[i] = position
    world.goal[i] = position
    world.velocity[i] = 0.0
    world.v_pref[i] = 0.0


def assert_starts_keep_clear(env: MultiCrowdNavEnv) -> None:
    """Every two entities' positions keep at least ``spawn_margin`` between their surfaces."""
    w = env.world
    gap = np.hypot(*(w.position[:, None] - w.position[None]).transpose(2, 0, 1)) - w.radius[:, None] - w.radius
    np.fill_diagonal(gap, np.inf)
    assert gap.min() >= env.config.spawn_margin - 1e-9


def respawns_and_new_goals(
    env: MultiCrowdNavEnv,
    steps: int,
    actions: Callable[[], dict[str, np.ndarray]],
    assert_spawn_ok: Callable[..., None],
) -> tuple[int, int]:
    """Step a ``respawn``-mode env and check every respawn and new human goal on the way.

    After each step (a reset when no agent is left, checking every entity) the robots whose episode ended are
    checked with ``assert_spawn_ok(env, robots)`` (starts and goals), the humans that got a new goal with
    ``assert_spawn_ok(env, humans, starts=False)``, and each new goal is joined to where the human stands unless it
    stands in an occupied cell of the scenario's free space. Steps that truncate (time limit) are not checked.

    :param env: the env, reset
    :param steps: steps (and resets) to take
    :param actions: the actions of the next step, from the current state
    :param assert_spawn_ok: the module's check of the starts and goals of some entities
    :return: ``(respawns, new_goals)``: how many robot respawns and new human goals were checked
    """
    w = env.world
    respawns = new_goals = 0
    for _ in range(steps):
        if not env.agents:
            env.reset()
            assert_spawn_ok(env, np.arange(w.n_entities))
            continue
        before = w.goal.copy()
        _, _, _, truncations, infos = env.step(actions())
        if any(truncations.values()):
            continue
        robots = np.array([j for j, a in enumerate(env.possible_agents) if infos[a].get("robot_episode_done")], int)
        if robots.size:
            assert_spawn_ok(env, robots)
            respawns += robots.size
        changed = np.flatnonzero((w.goal != before).any(axis=1))
        humans = changed[changed >= w.n_robots]
        if humans.size:
            assert_spawn_ok(env, humans, starts=False)
            for i in humans.tolist():  # joined to where the human stands, unless it stands in an occupied cell
                space = env.scenario.free_space(env.scenario._grid_radius(w, i))
                if space.label(w.position[i]) >= 0:
                    assert space.connected(w.position[i], w.goal[i])
            new_goals += humans.size
    return respawns, new_goals


def final_state(run: Path, model_name: str = "R2H3.zip") -> tuple[Any, Any, list[dict[str, str]]]:
    """What a training run ended with: its model (on the CPU), its VecNormalize and its evaluations.

    :param run: the run's folder
    :param model_name: the final model's file in it
    :return: ``(model, vecnormalize, rows of evaluations.csv)``: a ``RecurrentPPO``, a ``VecNormalize``
    """
    from sb3_contrib import RecurrentPPO  # torch: only for the tests that read a run

    model = RecurrentPPO.load(run / model_name, device="cpu")
    with open(run / "vecnormalize.pkl", "rb") as handle:
        normalize = pickle.load(handle)
    with open(run / "evaluations.csv") as handle:
        rows = list(csv.DictReader(handle))
    return model, normalize, rows
