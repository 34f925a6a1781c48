"""``multicrowdnav simulate``: run one episode with a built-in controller, print outcomes, write a video."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .config import HUMAN_POLICIES, MODES, SCENARIOS
from .controllers import goal_seeking_action
from .env import MultiCrowdNavEnv


def simulate(
    env_id: str = "R3H20",
    *,
    seed: int = 0,
    out: str | Path | None = "episode.gif",
    human_policy: str = "orca",
    max_steps: int = 150,
    mode: str = "episode",
    fps: float = 8.0,
    scenario: str | None = None,
) -> dict[str, dict]:
    """Run one episode with straight-to-goal robots and return each robot's final info.

    :param env_id: ``R<robots>H<humans>`` id
    :param seed: reset seed
    :param out: ``.gif``/``.mp4`` path for the rendered episode, or None for no video
    :param human_policy: one of :data:`~multicrowdnav.config.HUMAN_POLICIES`
    :param max_steps: time limit in steps
    :param mode: ``"episode"`` or ``"respawn"``
    :param fps: frames per second of the video
    :param scenario: one of :data:`~multicrowdnav.config.SCENARIOS`, or None for the id's default
        (``circle_crossing``, ``multi_robot`` without humans)
    """
    extra = {} if scenario is None else {"scenario": scenario}
    env = MultiCrowdNavEnv(
        env_id,
        render_mode="rgb_array" if out else None,
        max_steps=max_steps,
        mode=mode,
        human={"policy": human_policy},
        **extra,
    )
    observations, _ = env.reset(seed=seed)
    frames = [env.render()] if out else []
    final: dict[str, dict] = {}
    returns = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        actions = {agent: goal_seeking_action(observations[agent], env.config.time_step, env.config.robot)
                   for agent in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)
        for agent, info in infos.items():
            returns[agent] += rewards[agent]
            final[agent] = {**info, "return": returns[agent], "steps": env.world.step_count}
        if out:
            frames.append(env.render())
    if out:
        from .rendering import write_video

        write_video(frames, out, fps=fps)
    return final


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="multicrowdnav", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run one episode with straight-to-goal robots")
    sim.add_argument("--env", default="R3H20", help="R<robots>H<humans> id (default R3H20)")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--out", default="episode.gif", help="video path (.gif or .mp4); '' for none")
    sim.add_argument("--human-policy", default="orca", choices=HUMAN_POLICIES)
    sim.add_argument("--max-steps", type=int, default=150)
    sim.add_argument("--mode", default="episode", choices=MODES)
    sim.add_argument("--scenario", default=None, choices=tuple(SCENARIOS),
                     help="scene (default: circle_crossing, multi_robot without humans); see docs/scenarios.md")
    sim.add_argument("--json", action="store_true", help="print the outcomes as JSON")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        final = simulate(
            args.env,
            seed=args.seed,
            out=args.out or None,
            human_policy=args.human_policy,
            max_steps=args.max_steps,
            mode=args.mode,
            scenario=args.scenario,
        )
    except ValueError as error:
        parser.error(str(error))
    elapsed = time.perf_counter() - start
    if args.json:
        print(json.dumps(final, indent=2, default=str))
    else:
        print(f"{'robot':<10} {'status':<13} {'steps':>5} {'time [s]':>8} {'path [m]':>8} {'return':>8}")
        for agent, info in final.items():
            print(
                f"{agent:<10} {info['status']:<13} {info['steps']:>5} {info['travel_time']:>8.2f} "
                f"{info['path_length']:>8.2f} {info['return']:>8.2f}"
            )
        if args.out:
            print(f"wrote {args.out} ({elapsed:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
