"""The ``sb3-multisoc`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sb3-multisoc", description="Multi-robot social navigation with SB3")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser(
        "demo",
        help="run the built-in default: one R3H20 episode with straight-to-goal robots, printed and rendered",
    )
    demo.add_argument("--out", default="demo_episode.gif", help="where to write the rendered episode")
    demo.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.command == "demo":
        from multicrowdnav.cli import main as simulate_main

        return simulate_main(["simulate", "--env", "R3H20", "--seed", str(args.seed), "--out", args.out])
    return 0


if __name__ == "__main__":
    sys.exit(main())
