"""Validation of a general-policy checkpoint: success over the ``generalist-cpu`` scene distribution, and per scene.

The episodes are those of the periodic evaluations of ``train --eval-seed`` (seed 1,000,000 and on: validation,
never a test set), with 3 robots, in episode mode, deterministic actions. Episode ``k``'s scene is the draw of seed
``seed + k``, so every controller sees the same scenes.

    python scripts/validate_generalist.py MODEL [MODEL ...] [--shield orca] [--episodes 100] [--seed 1000000]

MODEL is a ``.zip`` (its VecNormalize statistics beside it), a shipped model's name or a built-in controller
(``orca-full``); ``--waypoints`` is always on, as in the entry.
"""

from __future__ import annotations

import argparse
from collections import Counter, defaultdict

from multicrowdnav import make_config
from multicrowdnav.distribution import draw_scene
from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import make_controller_factory
from sb3_multisoc.run.training import _run_params

SCENES = ("circle_crossing", "square_crossing", "multi_robot", "corridor", "doorway", "intersection",
          "random_obstacles")


def validate(model: str, episodes: int, seed: int, n_robots: int, shield: str | None, entry: str) -> str:
    env_id, params = _run_params("recurrent_ppo", entry, None, None, None, None)
    overrides = {**params["env_kwargs"], "mode": "episode", "n_robots": n_robots}
    config = make_config(env_id, **overrides)
    result = evaluate(make_controller_factory(model, shield=shield), config, n_episodes=episodes, seed=seed)
    by_scene: dict[str, list[bool]] = defaultdict(list)
    for outcome in result.outcomes:
        by_scene[draw_scene(config, seed=seed + outcome.episode).scenario].append(outcome.status == "reached_goal")
    m = result.metrics
    cells = [f"{100 * sum(v) / len(v):.0f}% ({len(v) // n_robots})" if (v := by_scene.get(s)) else "-" for s in SCENES]
    label = model + (f" + --shield {shield}" if shield else "")
    hits = Counter(outcome.collision for outcome in result.outcomes if outcome.status == "collided")
    label += " (collisions: " + ", ".join(f"{kind} {hits[kind]}" for kind in ("human", "robot", "obstacle")) + ")"
    return (f"| {label} | {100 * m['success_rate']:.1f}% / {100 * m['collision_rate']:.1f}% / "
            f"{100 * m['timeout_rate']:.1f}% | " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1_000_000)
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--shield", choices=("orca",), default=None)
    parser.add_argument("--entry", default="generalist-cpu")
    args = parser.parse_args()
    print("| controller | success / collision / timeout | " + " | ".join(SCENES) + " |")
    print("|---|---|" + "---|" * len(SCENES))
    for model in args.models:
        print(validate(model, args.episodes, args.seed, args.robots, args.shield, args.entry), flush=True)


if __name__ == "__main__":
    main()
