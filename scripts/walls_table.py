"""Success / collision / timeout per walled scene without humans, for models and built-in robots (docs/GENERALIST.md,
"Perception"): corridor, doorway (1.2-2.0 m doors), intersection and random obstacles, with 1 and 3 robots,
waypoints on. A model trained with wall rays (or a look-ahead) is evaluated with the robot options of its run
(``--rays``/``--look-ahead`` per model); the built-in robots with waypoints only.

    python scripts/walls_table.py --model rays=logs/.../R3H10.zip:72:1.5 --model nodes=logs/.../R3H10.zip \
        --builtin orca-full goal --episodes 60 --seed 4242 [--json out.json]

``NAME=PATH[:RAYS[:LOOK_AHEAD[:shield]]]`` (``shield``: through the ORCA safety shield); seed 4242 on (the
issue's), disjoint from the validation seeds (1,000,000 on).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import make_controller_factory

#: (label, scenario, geometry) of the walled scenes, as the walls-quick entries draw them
SCENES = (
    ("corridor", "corridor", {"corridor_width": 4.0}),
    ("doorway", "doorway", {"door_width": 1.6}),
    ("intersection", "intersection", {"corridor_width": 4.0}),
    ("random obstacles", "random_obstacles", {}),
)


def parse_model(text: str) -> tuple[str, str, int, float, bool]:
    name, _, rest = text.partition("=")
    path, *options = rest.split(":")
    if not name or not path or len(options) > 3 or (len(options) == 3 and options[2] != "shield"):
        raise SystemExit(f"--model {text!r}: expected NAME=PATH[:RAYS[:LOOK_AHEAD[:shield]]]")
    rays = int(options[0]) if options else 0
    look_ahead = float(options[1]) if len(options) > 1 else 0.0
    return name, path, rays, look_ahead, len(options) == 3


def cell(controller: str, rays: int, look_ahead: float, shield: bool, scenario: str, geometry: dict[str, Any],
         robots: int, episodes: int, seed: int) -> dict[str, float]:
    robot = {"waypoints": True, "wall_rays": rays, "waypoint_look_ahead": look_ahead}
    factory = make_controller_factory(controller, shield="orca" if shield else None)
    result = evaluate(factory, f"R{robots}H0", n_episodes=episodes, seed=seed,
                      scenario=scenario, geometry=geometry, robot=robot)
    statuses = [o.collision if o.status == "collided" else o.status for o in result.outcomes]
    n = len(statuses)
    return {"success": result.metrics["success_rate"], "collision": result.metrics["collision_rate"],
            "timeout": result.metrics["timeout_rate"], "wall_hits": sum(s == "obstacle" for s in statuses) / n,
            "robot_hits": sum(s == "robot" for s in statuses) / n}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", action="append", default=[], help="NAME=PATH[:RAYS[:LOOK_AHEAD[:shield]]]")
    parser.add_argument("--builtin", nargs="*", default=["orca-full", "goal"])
    parser.add_argument("--robots", nargs="+", type=int, default=[1, 3])
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--seed", type=int, default=4242)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    controllers = [parse_model(m) for m in args.model] + [(b, b, 0, 0.0, False) for b in args.builtin]
    rows = []
    for label, scenario, geometry in SCENES:
        for robots in args.robots:
            row: dict[str, Any] = {"scene": label, "robots": robots}
            for name, path, rays, look_ahead, shield in controllers:
                row[name] = cell(path, rays, look_ahead, shield, scenario, geometry, robots, args.episodes, args.seed)
            rows.append(row)
            print(f"{label:17s} R{robots}: " + " | ".join(
                f"{name} {row[name]['success']:.3f}/{row[name]['collision']:.3f}/{row[name]['timeout']:.3f} "
                f"(walls {row[name]['wall_hits']:.3f})" for name, *_ in controllers), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
