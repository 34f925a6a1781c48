"""The private Stable-Baselines3 / sb3-contrib internals the plugin relies on, checked one by one.

setup.cfg bounds both packages to the versions these hold for. When an upgrade changes one, this file fails
first, naming the installed version and what moved, instead of a training run failing (or silently changing)
later. Each entry says which of our modules relies on it.
"""

from __future__ import annotations

import importlib.metadata
import inspect

import pytest
import sb3_contrib
import stable_baselines3
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer, create_sequencers
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.logger import CSVOutputFormat
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

VERSIONS = f"stable-baselines3 {stable_baselines3.__version__}, sb3-contrib {sb3_contrib.__version__}"


def _parameters(function: object) -> list[str]:
    return list(inspect.signature(function).parameters)


def _check(condition: bool, what: str) -> None:
    assert condition, f"{what} changed in {VERSIONS}: update the plugin and the bounds in setup.cfg"


def test_recurrent_buffer_get_samples() -> None:
    """buffers.BatchedRecurrentDictRolloutBuffer overrides _get_samples and reads the parent's arrays."""
    _check(_parameters(RecurrentDictRolloutBuffer._get_samples) == ["self", "batch_inds", "env_change", "env"],
           "RecurrentDictRolloutBuffer._get_samples(batch_inds, env_change, env)")
    _check(_parameters(create_sequencers) == ["episode_starts", "env_change", "device"],
           "sb3_contrib.common.recurrent.buffers.create_sequencers")
    source = inspect.getsource(RecurrentDictRolloutBuffer)
    for name in ("hidden_states_pi", "cell_states_pi", "hidden_states_vf", "cell_states_vf", "episode_starts",
                 "seq_start_indices"):
        _check(f"self.{name}" in source, f"RecurrentDictRolloutBuffer.{name}")


def test_recurrent_policy_hooks() -> None:
    """policies.RecurrentGraphPolicy uses the parent's distribution head, constructor record and _predict."""
    for name in ("_get_action_dist_from_latent", "_get_constructor_parameters", "_predict", "evaluate_actions"):
        _check(callable(getattr(RecurrentActorCriticPolicy, name, None)), f"RecurrentActorCriticPolicy.{name}")
    _check(_parameters(RecurrentActorCriticPolicy._predict)[1:] == ["observation", "lstm_states", "episode_starts",
                                                                      "deterministic"],
           "RecurrentActorCriticPolicy._predict(observation, lstm_states, episode_starts, deterministic)")


def test_algorithm_state_that_resume_saves() -> None:
    """resume.py saves and restores these attributes; learn(reset_num_timesteps=False) must keep _last_obs."""
    source = inspect.getsource(OnPolicyAlgorithm) + inspect.getsource(RecurrentPPO)
    for name in ("_last_obs", "_last_episode_starts", "_last_lstm_states", "_current_progress_remaining"):
        _check(name in source, f"the algorithm attribute {name}")
    from stable_baselines3.common.base_class import BaseAlgorithm

    setup = inspect.getsource(BaseAlgorithm._setup_learn)
    _check("reset_num_timesteps or self._last_obs is None" in setup,
           "BaseAlgorithm._setup_learn's reset condition (a continued run must not reset the env)")
    _check("force_reset" in _parameters(BaseAlgorithm.load), "BaseAlgorithm.load(force_reset=...)")


def test_rollout_order_that_the_imitation_term_relies_on() -> None:
    """imitation.ImitationTermCallback labels the observation after each step in on_step (before the buffer adds
    the one before it), swaps the buffer's actions around get() at on_rollout_end (after the returns, before
    train) and restores them in get()'s flat layout."""
    source = inspect.getsource(RecurrentPPO.collect_rollouts)
    order = [source.find(s) for s in ("callback.on_rollout_start()", "callback.on_step()", "rollout_buffer.add(",
                                      "self._last_obs = new_obs", "compute_returns_and_advantage",
                                      "callback.on_rollout_end()")]
    _check(-1 not in order and order == sorted(order), "RecurrentPPO.collect_rollouts' order of callbacks and buffer")
    get = inspect.getsource(RecurrentDictRolloutBuffer.get)
    for text in ("self.generator_ready = True", '"actions"', "self.swap_and_flatten", "np.random.randint"):
        _check(text in get, f"RecurrentDictRolloutBuffer.get ({text})")


def test_wrapper_state_that_resume_saves() -> None:
    """resume.py saves VecNormalize's running return and VecMonitor's unfinished episodes."""
    source = inspect.getsource(VecNormalize)
    _check("self.returns" in source, "VecNormalize.returns")
    monitor = inspect.getsource(VecMonitor)
    for name in ("episode_returns", "episode_lengths", "episode_count"):
        _check(f"self.{name}" in monitor, f"VecMonitor.{name}")


def test_csv_writer_attributes() -> None:
    """training.AppendingCSVOutputFormat sets CSVOutputFormat's file, keys, separator and quotechar itself."""
    source = inspect.getsource(CSVOutputFormat.__init__)
    for name in ("file", "keys", "separator", "quotechar"):
        _check(f"self.{name}" in source, f"CSVOutputFormat.{name}")


@pytest.mark.parametrize("package", ["stable-baselines3", "sb3-contrib"])
def test_installed_versions_are_within_the_bounds(package: str) -> None:
    """The installed version satisfies setup.cfg's bounds (the ones this file was checked against)."""
    import configparser
    from pathlib import Path

    from packaging.requirements import Requirement

    config = configparser.ConfigParser()
    config.read(Path(__file__).parents[1] / "setup.cfg")
    requirements = [Requirement(line.strip()) for line in config["options"]["install_requires"].splitlines()
                    if line.strip() and not line.strip().startswith("#")]
    requirement = next(r for r in requirements if r.name == package)
    assert requirement.specifier, f"setup.cfg leaves {package} unbounded"
    installed = importlib.metadata.version(package)
    assert requirement.specifier.contains(installed), f"{package} {installed} is outside {requirement}"
