"""What a MultiSoc policy attends to: per Edge-Selector head, how often it selects the nearest human, robot and wall
node, how many distinct nodes the heads select per step, the mean distance of the selected nodes, and the same in
the last steps before each collision.

    python scripts/attention_diagnostic.py MODEL.zip [--env-id R1H0] [--scenario doorway] [--waypoints]
                                           [--episodes 20] [--seed 4242] [--last 4] [--json]

The model runs deterministically (argmax edges, the mean action) in ``episode`` mode; the heads' choices are the
selector's own (``MultiSocExtractor.edge_selector``, as ``selected_edges`` computes them, per head). A node is the
*nearest* human / robot / wall when it is the first slot with that label (slots are ordered by distance); a rate
counts only the steps that have such a node. Distances are from the robot's centre to the node's current position.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from multicrowdnav.observation import ObservationLayout

#: the label columns a "nearest" rate is reported for, and its name
KINDS = (("human", "is_human"), ("robot", "is_robot"), ("wall", "is_obstacle"))


def attention_statistics(nodes: np.ndarray, node_mask: np.ndarray, selected: np.ndarray, layout: ObservationLayout,
                         steps: np.ndarray | None = None) -> dict[str, Any]:
    """The statistics of the heads' choices over the given steps (the core of the script).

    :param nodes: (T, N, F) node rows of T robot-steps (slot 0 the robot itself)
    :param node_mask: (T, N) 1 on filled slots
    :param selected: (T, H, N) bool, the slot each head selected (one per head and step, or none)
    :param layout: the observations' layout
    :param steps: the robot-steps to count (an index or bool array); None: all
    :return: ``{"steps": T', "distinct_nodes": mean over steps of the slots the heads select together, "heads":
        [per head: {"nearest_human", "nearest_robot", "nearest_wall": rate in [0, 1] or None (no step has one),
        "mean_distance": [m] or None}]}``
    """
    if steps is not None:
        nodes, node_mask, selected = nodes[steps], node_mask[steps], selected[steps]
    n_steps, n_heads = selected.shape[0], selected.shape[1]
    distance = np.linalg.norm(nodes[..., layout.node_position(0)], axis=-1)  # (T, N)
    filled = node_mask > 0
    filled[:, 0] = False  # the robot itself is not a neighbour
    nearest: dict[str, np.ndarray] = {}
    for kind, column in KINDS:
        if column not in layout.label_names:
            continue
        is_kind = filled & (nodes[..., layout.label_column(column)] > 0.5)
        has = is_kind.any(axis=1)
        nearest[kind] = np.where(has, np.argmax(is_kind, axis=1), -1)  # the first such slot, -1: none
    heads = []
    for h in range(n_heads):
        chosen = selected[:, h]
        row: dict[str, Any] = {}
        for kind, _ in KINDS:
            if kind not in nearest or not (nearest[kind] >= 0).any():
                row[f"nearest_{kind}"] = None
                continue
            has = nearest[kind] >= 0
            hit = chosen[np.flatnonzero(has), nearest[kind][has]]
            row[f"nearest_{kind}"] = float(hit.mean())
        picked = chosen & filled
        row["mean_distance"] = float(distance[picked].mean()) if picked.any() else None
        heads.append(row)
    distinct = float((selected & filled[:, None]).any(axis=1).sum(axis=1).mean()) if n_steps else 0.0
    return {"steps": int(n_steps), "distinct_nodes": distinct, "heads": heads}


def head_selections(extractor: Any, observations: dict[str, Any]) -> np.ndarray:
    """(B, H, N) bool: the slot each Edge-Selector head of a ``MultiSocExtractor`` selects at the ego row, computed
    as its ``selected_edges`` does, but per head (the selector's hard one-hot choices)."""
    import torch as th

    with th.no_grad(), extractor.deterministic_edges():
        mask = observations["node_mask"]
        visibility = observations["visibility"] * mask.unsqueeze(1) * mask.unsqueeze(2)
        embedded = extractor.embed_nodes(observations["nodes"])
        _, _, hard = extractor.edge_selector(embedded, visibility, slice(0, 1), extractor.temperature,
                                             extractor.stochastic_edges)
    return (hard[:, 0] > 0.5).cpu().numpy()


def collect(model: Any, env_id: str, n_episodes: int, seed: int, **overrides: Any) -> dict[str, np.ndarray]:
    """Run ``model`` for ``n_episodes`` and return every live robot-step's ``nodes``, ``node_mask``, ``selected``
    (T, H, N), and ``collided_in`` (T,): steps until that robot's collision (0 on the collision step's observation,
    -1 when the episode did not end in one)."""
    import torch as th
    from stable_baselines3.common.utils import obs_as_tensor

    import multicrowdnav

    env = multicrowdnav.parallel_env(env_id, mode="episode", **overrides)
    extractor = model.policy.features_extractor
    records: dict[str, list] = {"nodes": [], "node_mask": [], "selected": [], "collided_in": []}
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        agents = list(env.agents)
        state = None
        starts = np.ones(len(agents), dtype=bool)
        history: dict[str, list[int]] = {agent: [] for agent in agents}
        while env.agents:
            batch = {key: np.stack([obs[a][key] for a in agents]) for key in obs[agents[0]]}
            actions, state = model.predict(batch, state=state, episode_start=starts, deterministic=True)
            starts[:] = False
            tensors = obs_as_tensor(batch, model.device)
            selected = head_selections(extractor, {k: v.to(th.float32) for k, v in tensors.items()})
            for i, agent in enumerate(agents):
                if agent in env.agents:
                    history[agent].append(len(records["nodes"]))
                    records["nodes"].append(batch["nodes"][i])
                    records["node_mask"].append(batch["node_mask"][i])
                    records["selected"].append(selected[i])
                    records["collided_in"].append(-1)
            previous = obs
            obs, _, terminations, _, infos = env.step(
                {agent: actions[i] for i, agent in enumerate(agents) if agent in env.agents})
            for agent, info in infos.items():
                if terminations.get(agent) and info.get("collision"):
                    for back, row in enumerate(reversed(history[agent])):
                        records["collided_in"][row] = back
            # a finished robot keeps its last observation in the batch (the recurrent state has a row per robot)
            obs = {agent: obs.get(agent, previous[agent]) for agent in agents}
    return {key: np.array(value) for key, value in records.items()}


def report(stats: dict[str, Any], title: str) -> str:
    """A printable table of :func:`attention_statistics`."""
    def cell(value: float | None, percent: bool = True) -> str:
        if value is None:
            return "-"
        return f"{100 * value:.1f}%" if percent else f"{value:.2f}"

    lines = [f"{title}: {stats['steps']} robot-steps, {stats['distinct_nodes']:.2f} distinct nodes per step",
             f"{'head':>5} {'nearest human':>14} {'nearest robot':>14} {'nearest wall':>13} {'mean dist [m]':>14}"]
    for h, row in enumerate(stats["heads"]):
        lines.append(f"{h:>5} {cell(row['nearest_human']):>14} {cell(row['nearest_robot']):>14} "
                     f"{cell(row['nearest_wall']):>13} {cell(row['mean_distance'], False):>14}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help="a MultiSoc .zip")
    parser.add_argument("--env-id", default="R1H0")
    parser.add_argument("--scenario", default="doorway")
    parser.add_argument("--waypoints", action="store_true", help="robot.waypoints=True")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=4242)
    parser.add_argument("--last", type=int, default=4, help="steps before a collision counted as 'before'")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    from sb3_multisoc.evaluation.controllers import load_model

    model = load_model(args.model)
    overrides: dict[str, Any] = {"scenario": args.scenario}
    if args.waypoints:
        overrides["robot"] = {"waypoints": True}
    data = collect(model, args.env_id, args.episodes, args.seed, **overrides)
    layout = ObservationLayout.from_space(model.observation_space)
    before = (data["collided_in"] >= 0) & (data["collided_in"] < args.last)
    every = attention_statistics(data["nodes"], data["node_mask"], data["selected"], layout)
    last = attention_statistics(data["nodes"], data["node_mask"], data["selected"], layout, before)
    if args.json:
        print(json.dumps({"all_steps": every, f"last_{args.last}_before_collision": last}, indent=2))
        return
    print(report(every, "every step"))
    print()
    print(report(last, f"the last {args.last} steps before each collision"))


if __name__ == "__main__":
    main()
