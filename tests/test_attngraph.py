"""AttnGraphPolicy: the same padding, permutation and save/load checks as MultiSocPolicy."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch as th
from sb3_contrib import RecurrentPPO

import sb3_multisoc  # noqa: F401
from multicrowdnav import MultiCrowdNavEnv
from sb3_multisoc.policies import count_parameters
from sb3_multisoc.policies.attngraph import AttnGraphExtractor, AttnGraphPolicy
from sb3_multisoc.vec_env import make_vec_env

from .test_policy import assert_same_actions_in_fresh_process, collect_observations, pad_slots, permute_slots


def test_alias_and_sizes() -> None:
    assert RecurrentPPO.policy_aliases["AttnGraphPolicy"] is AttnGraphPolicy
    space = MultiCrowdNavEnv("R2H3").observation_space("robot_0")
    action = MultiCrowdNavEnv("R2H3").action_space("robot_0")
    paper = AttnGraphPolicy(space, action, lambda _: 1e-3)
    compact = AttnGraphPolicy(space, action, lambda _: 1e-3, architecture="compact")
    assert count_parameters(compact) < count_parameters(paper)
    assert isinstance(paper.lstm_actor, th.nn.GRU)


def test_padding_permutation_and_labels() -> None:
    obs = collect_observations("R4H12")
    space = MultiCrowdNavEnv("R4H12").observation_space("robot_0")
    th.manual_seed(0)
    extractor = AttnGraphExtractor(space, node_hidden=32, node_size=32, hh_heads=4, ego_hidden=32, embed_size=16)
    with th.no_grad():
        base = extractor(obs)
        extra = 7
        padded = pad_slots(obs, extra)
        padded["nodes"][:, -extra:] = 50.0
        th.testing.assert_close(extractor(padded), base, rtol=0, atol=1e-5)
        n = obs["nodes"].shape[1]
        order = th.cat([th.zeros(1, dtype=th.long), 1 + th.randperm(n - 1, generator=th.Generator().manual_seed(2))])
        th.testing.assert_close(extractor(permute_slots(obs, order)), base, rtol=0, atol=1e-5)
        # other robots are seen as humans: the label columns do not matter
        relabelled = dict(obs, nodes=obs["nodes"].clone())
        relabelled["nodes"][:, :, -2:] = relabelled["nodes"][:, :, -2:].flip(-1)
        th.testing.assert_close(extractor(relabelled), base, rtol=0, atol=0)
        # nobody observed: finite output
        alone = dict(obs, node_mask=th.zeros_like(obs["node_mask"]))
        alone["node_mask"][:, 0] = 1.0
        assert th.isfinite(extractor(alone)).all()


@pytest.mark.slow
def test_train_save_load_in_fresh_process(tmp_path: Path) -> None:
    venv = make_vec_env("R2H3", n_copies=2, max_steps=20)
    model = RecurrentPPO("AttnGraphPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0,
                         policy_kwargs={"architecture": "compact"}).learn(64)
    assert "AttnGraphPolicy" in assert_same_actions_in_fresh_process(model, tmp_path / "attngraph.zip")
