"""MultiSocPolicy with walls as their own input (the ``wall_rays`` observation key, issue 40 section 3)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from sb3_contrib import RecurrentPPO

import sb3_multisoc
from sb3_multisoc.evaluation.controllers import ModelController
from sb3_multisoc.policies.layers import RayEncoder

DOORWAY = {"scenario": "doorway", "robot": {"waypoints": True, "wall_rays": 36}}


def _model(tmp_path=None, **policy_kwargs):
    venv = sb3_multisoc.make_vec_env("R1H0", n_copies=2, seed=0, **DOORWAY)
    kwargs = {"architecture": "compact", **policy_kwargs}
    return RecurrentPPO("MultiSocPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, policy_kwargs=kwargs, seed=0)


def test_the_ray_encoder_is_a_circular_convolution():
    encoder = RayEncoder(12, channels=3, kernel=5, stride=2, out_size=4)
    conv = th.nn.Conv1d(1, 3, 5, stride=2, padding=2, padding_mode="circular")
    with th.no_grad():
        conv.weight.copy_(encoder.conv.weight.unsqueeze(1))
        conv.bias.copy_(encoder.conv.bias)
    rays = th.rand(7, 12)
    windows = th.relu(conv(rays.unsqueeze(1))).transpose(1, 2).flatten(1)  # (B, windows * channels)
    expected = encoder.out(windows)
    th.testing.assert_close(encoder(rays), expected)
    # turning the profile by the stride turns the convolution's windows: circular, no edge
    shifted = th.relu(encoder.conv(th.cat([rays[:, -2:], rays, rays[:, :2]], 1).unfold(1, 5, 2)))
    turned = th.relu(encoder.conv(th.cat([rays.roll(2, 1)[:, -2:], rays.roll(2, 1), rays.roll(2, 1)[:, :2]],
                                         1).unfold(1, 5, 2)))
    th.testing.assert_close(turned, shifted.roll(1, 1))
    with pytest.raises(ValueError, match="kernel=4 must be an odd number"):
        RayEncoder(12, kernel=4)


def test_a_policy_reads_the_rays_and_trains(tmp_path):
    model = _model()
    extractor = model.policy.extractor
    assert extractor.n_wall_rays == 36 and extractor.wall_nodes is False
    model.learn(64)
    obs = model.get_env().reset()
    path = tmp_path / "rays.zip"
    model.save(path)
    loaded = RecurrentPPO.load(path)
    starts = np.ones(2, dtype=bool)
    a, _ = model.predict(obs, episode_start=starts, deterministic=True)
    b, _ = loaded.predict(obs, episode_start=starts, deterministic=True)
    np.testing.assert_array_equal(a, b)
    # the rays change the action: the wall input is read
    moved = dict(obs, wall_rays=np.zeros_like(obs["wall_rays"]))
    c, _ = model.predict(moved, episode_start=starts, deterministic=True)
    assert not np.array_equal(a, c)
    # the batch-invariant evaluation computes it too
    controller = ModelController(model)
    d, _ = controller._predict(obs, state=None, episode_start=starts)
    np.testing.assert_allclose(d, a, atol=1e-4)


def test_obstacle_nodes_are_hidden_from_the_selector_unless_asked():
    hidden = _model().policy.extractor
    kept = _model(wall_nodes=True).policy.extractor
    obs = {k: th.as_tensor(v) for k, v in sb3_multisoc.make_vec_env("R1H0", n_copies=1, seed=1, **DOORWAY)
           .reset().items()}
    column = hidden._hidden_label
    obstacle = (obs["nodes"][..., column] > 0.5) & (obs["node_mask"] > 0)
    assert bool(obstacle.any())
    assert not bool((hidden._node_mask(obs) * obstacle).any())
    assert th.equal(kept._node_mask(obs), obs["node_mask"])


def test_wall_nodes_false_without_rays_is_refused():
    venv = sb3_multisoc.make_vec_env("R1H0", n_copies=1, seed=0, scenario="doorway")
    with pytest.raises(ValueError, match="wall_nodes=False is not allowed here"):
        RecurrentPPO("MultiSocPolicy", venv, policy_kwargs={"architecture": "compact", "wall_nodes": False})


@pytest.mark.parametrize("n_rays", [1, 3, 4])
def test_fewer_rays_than_the_encoders_window_are_refused_naming_the_env_option(n_rays: int):
    venv = sb3_multisoc.make_vec_env("R1H0", n_copies=1, seed=0, scenario="doorway", robot={"wall_rays": n_rays})
    with pytest.raises(ValueError, match=rf"robot\.wall_rays={n_rays} is too few for MultiSocPolicy.*allowed: 0 "
                                         r"\(no rays\) or >= 5"):
        RecurrentPPO("MultiSocPolicy", venv, policy_kwargs={"architecture": "compact"})
    venv = sb3_multisoc.make_vec_env("R1H0", n_copies=1, seed=0, scenario="doorway", robot={"wall_rays": 5})
    RecurrentPPO("MultiSocPolicy", venv, policy_kwargs={"architecture": "compact"})  # the fewest it takes


def test_a_model_with_rays_is_evaluated_only_where_the_robots_observe_them(tmp_path):
    from sb3_multisoc.evaluation import evaluate

    model = _model()
    path = tmp_path / "rays.zip"
    model.save(path)
    factory = lambda: ModelController(RecurrentPPO.load(path))  # noqa: E731
    with pytest.raises(ValueError, match=r"reads 36 wall rays .* robot.wall_rays=0; evaluate it with "
                                         r"robot.wall_rays=36"):
        evaluate(factory, "R1H0", n_episodes=1, seed=0, scenario="doorway")
    result = evaluate(factory, "R1H0", n_episodes=2, seed=0, **DOORWAY)
    assert len(result.outcomes) == 2
