"""Give a model trained without obstacles the observation layout of scenes with obstacles, to fine-tune it there.

A model trained in scenes without obstacles reads node rows with two labels (``is_robot``, ``is_human``); scenes
with obstacles, and every scene of a distribution (``scenes=...``), have a third (``is_obstacle``) column. This
writes a copy of the model whose node embedding takes the third column with the weights of the ``is_human`` column:
it computes exactly what the original computes on every node that is not an obstacle point (their third column is
0), and sees an obstacle point as a pedestrian standing still, a prior that its Edge-Selector and avoidance already
handle (with zero weights instead, an obstacle point is a node kind it never saw: the sampled edges, and so its
actions, jump from one forward pass to the next, and PPO's ratios with them). Its VecNormalize statistics carry the
new observation space. The optimizer starts afresh (its moments had the old shapes).

    python scripts/add_obstacle_label.py sb3_multisoc/pretrained/multisoc_r5h20/multisoc_r5h20.zip OUT_DIR \
        [--edge-sampling argmax]

writes ``OUT_DIR/<name>_obstacles.zip`` and, when the model has one, ``OUT_DIR/<name>_obstacles_vecnormalize.pkl``
(found by ``-i`` as the model's statistics).
"""

from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

import torch as th


def widen(model_path: Path, out_dir: Path, edge_sampling: str | None = None) -> Path:
    """Write the widened model (and statistics) into ``out_dir``; return the new ``.zip``.

    :param edge_sampling: the new model's ``edge_sampling`` (MultiSocPolicy), or None to keep the model's
    """
    import sb3_multisoc
    from multicrowdnav.observation import ObservationLayout, observation_space
    from sb3_multisoc.evaluation.controllers import load_model, normalization_path

    model = load_model(model_path)
    old = ObservationLayout.from_space(model.observation_space)
    if old.has_obstacles:
        raise SystemExit(f"{model_path} already has the obstacle label")
    space = observation_space(old.n_nodes - 1, old.n_predictions, obstacles=True)
    venv = sb3_multisoc.make_vec_env("R1H0", n_copies=1, scenario="doorway", monitor=False,
                                     max_observed=old.n_nodes - 1, n_predictions=old.n_predictions)
    assert venv.observation_space == space
    policy_kwargs = dict(model.policy_kwargs)
    if edge_sampling is not None:
        policy_kwargs["edge_sampling"] = edge_sampling
    widened = type(model)(type(model.policy), venv, policy_kwargs=policy_kwargs, learning_rate=model.learning_rate,
                          n_steps=model.n_steps, batch_size=model.batch_size, n_epochs=model.n_epochs,
                          gamma=model.gamma, gae_lambda=model.gae_lambda, clip_range=model.clip_range,
                          ent_coef=model.ent_coef, vf_coef=model.vf_coef, max_grad_norm=model.max_grad_norm,
                          device="cpu")
    state = model.policy.state_dict()
    target = widened.policy.state_dict()
    for key, value in state.items():
        if target[key].shape != value.shape:
            # the node embedding's first layer: the new last input column (is_obstacle) starts as is_human's
            assert target[key].shape[:-1] == value.shape[:-1] and target[key].shape[-1] == value.shape[-1] + 1, key
            value = th.cat([value, value[..., old.label_human : old.label_human + 1]], dim=-1)
        target[key] = value
    widened.policy.load_state_dict(target)
    widened.num_timesteps = model.num_timesteps
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / f"{model_path.stem}_obstacles.zip"
    widened.save(out)
    stats = normalization_path(model_path)
    if stats.is_file():
        with open(stats, "rb") as handle:
            normalizer = pickle.load(handle)
        normalizer.observation_space = space
        normalizer.set_venv(venv)
        normalizer.save(str(out_dir / f"{out.stem}_vecnormalize.pkl"))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path, help="a .zip trained without obstacles")
    parser.add_argument("out_dir", type=Path, help="folder of the widened model")
    parser.add_argument("--edge-sampling", choices=("gumbel", "argmax"), default=None,
                        help="the new model's edge sampling while training (default: the model's)")
    args = parser.parse_args(argv)
    print(widen(args.model, args.out_dir, args.edge_sampling))
    return 0


if __name__ == "__main__":
    sys.exit(main())
