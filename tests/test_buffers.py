"""BatchedRecurrentDictRolloutBuffer gives RecurrentPPO exactly the minibatches of sb3-contrib's buffer."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer
from stable_baselines3 import PPO

import sb3_multisoc  # noqa: F401  (registers MultiSocPolicy)
from sb3_multisoc.policies.buffers import BatchedRecurrentDictRolloutBuffer, BatchedSequencesCallback
from sb3_multisoc.vec_env import make_vec_env

TINY = {"architecture": "compact", "node_size": 16, "node_hidden": 16, "gat_width": 16, "gat_hidden": 16,
        "ego_hidden": 16, "rnn_hidden": 16, "head_width": 16}


def tiny_model(seed: int = 0) -> RecurrentPPO:
    # respawn mode and a short time limit: episodes start in the middle of sequences
    env = make_vec_env("R3H4", n_copies=2, seed=seed, mode="respawn", max_steps=9)
    return RecurrentPPO("MultiSocPolicy", env, n_steps=24, batch_size=48, n_epochs=2, seed=seed,
                        policy_kwargs=TINY)


def assert_samples_equal(batched, reference) -> None:
    for name in reference._fields:
        got, expected = getattr(batched, name), getattr(reference, name)
        if name == "observations":
            assert set(got) == set(expected)
            pairs = [(got[key], expected[key]) for key in expected]
        elif name == "lstm_states":
            pairs = [(g, e) for got_pair, expected_pair in zip(got, expected, strict=True)
                     for g, e in zip(got_pair, expected_pair, strict=True)]
        else:
            pairs = [(got, expected)]
        for g, e in pairs:
            assert g.dtype == e.dtype and g.shape == e.shape, name
            assert th.equal(g, e), name


def test_batched_samples_equal_sb3_contribs() -> None:
    model = tiny_model()
    model.learn(48, callback=BatchedSequencesCallback())
    buffer = model.rollout_buffer
    assert type(buffer) is BatchedRecurrentDictRolloutBuffer
    assert buffer.episode_starts.sum() > buffer.n_envs, "no episode start inside the rollout"
    n_samples = buffer.buffer_size * buffer.n_envs
    env_change = np.zeros((buffer.buffer_size, buffer.n_envs))
    env_change[0] = 1.0
    env_change = buffer.swap_and_flatten(env_change)
    for split in (0, 1, 37, n_samples - 1):
        order = np.roll(np.arange(n_samples), -split)
        for batch_inds in (order[:48], order[48:], order, order[:1]):
            assert_samples_equal(
                buffer._get_samples(batch_inds, env_change),
                RecurrentDictRolloutBuffer._get_samples(buffer, batch_inds, env_change),
            )


def test_training_with_the_batched_buffer_is_identical() -> None:
    parameters = []
    for callback in (BatchedSequencesCallback(), None):
        model = tiny_model(seed=3)
        model.learn(96, callback=callback)
        parameters.append(th.nn.utils.parameters_to_vector(model.policy.parameters()).detach())
    assert th.equal(*parameters)


def test_batched_sequences_callback_needs_a_recurrent_dict_buffer() -> None:
    model = PPO("MultiInputPolicy", make_vec_env("R2H3", n_copies=1, seed=0), n_steps=8, batch_size=8)
    with pytest.raises(ValueError, match="BatchedSequencesCallback needs RecurrentPPO"):
        model.learn(8, callback=BatchedSequencesCallback())
