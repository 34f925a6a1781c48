"""MultiCrowdNav throughput: full env steps/s and the human-update cost next to RVO2's C++ doStep.

For each setting the script runs the PettingZoo env in ``respawn`` mode with random actions (what training
does: observations, rewards and infos of every robot included, resets when the time limit hits), then
times the human update alone (``HumanPolicy.velocities`` on mid-episode states) and RVO2's
``doStep`` (the ``pyrvo`` wheel) for the same humans, in the same run. It also runs the batched engine that
the training vec env uses (:class:`~multicrowdnav.batched.BatchedMultiCrowdNav`, ``--copies`` worlds stepped
by one call of each kernel, the same episodes) and reports its env steps/s per world: copy-steps per second,
comparable with the single env's figure. Figures are medians over repeats.

    python benchmarks/sim_throughput.py [--steps 3000] [--repeats 5] [--copies 16] [--clock wall|cpu] [--json]
                                        [--settings R5H20 R3H10:corridor ...] [--wall-rays 72]

A setting is an env id, or ``<env id>:<scenario>`` for another scenario than the id's default: the rows after the
paper's settings run the scenarios with walls and the square crossing (``docs/scenarios.md``). RVO2 has no
counterpart there (its humans would need the walls too), so those rows report no RVO2 time. ``--wall-rays N`` turns
on the ``wall_rays`` observation key (``robot.wall_rays = N``) in every setting, to measure its cost against a run
without it.

Targets (one core): R1H20 >= 5,000 env steps/s, R5H20 >= 3,000, ORCA update of 20 humans within 3x of
RVO2's doStep.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

import multicrowdnav
from multicrowdnav.batched import BatchedMultiCrowdNav

#: the clock of every measurement: wall time by default; ``--clock cpu`` (this process's CPU time) compares code
#: on a machine shared with other work, where the wall clock mostly measures the others
CLOCK = time.perf_counter

SETTINGS = ("R1H20", "R5H20", "R10H20", "R3H0", "R20H0", "R5H50")
#: the other scenarios, ``<env id>:<scenario>``
SCENARIO_SETTINGS = ("R5H20:corridor", "R5H20:doorway", "R5H20:intersection", "R5H20:square_crossing")


def parse_setting(setting: str) -> tuple[str, dict]:
    """``"R5H20:corridor"`` -> ``("R5H20", {"scenario": "corridor"})``; a plain id has no overrides."""
    env_id, _, scenario = setting.partition(":")
    return env_id, ({"scenario": scenario} if scenario else {})


def env_steps_per_second(env_id: str, n_steps: int, repeats: int, seed: int = 0, **overrides) -> float:
    env = multicrowdnav.parallel_env(env_id, mode="respawn", **overrides)
    rng = np.random.default_rng(seed)
    actions_pool = rng.uniform(-1.0, 1.0, size=(256, env.config.n_robots, 2)).astype(np.float32)
    env.reset(seed=seed)
    rates = []
    step = 0
    for repeat in range(repeats + 1):  # the first repeat warms up (numba dispatch, caches)
        start = CLOCK()
        for _ in range(n_steps):
            if not env.agents:
                env.reset()
            pool = actions_pool[step % 256]
            env.step({agent: pool[j] for j, agent in enumerate(env.agents)})
            step += 1
        if repeat:
            rates.append(n_steps / (CLOCK() - start))
    return statistics.median(rates)


def batched_copy_steps_per_second(env_id: str, n_copies: int, n_steps: int, repeats: int, seed: int = 0,
                                  **overrides) -> float:
    """Copy-steps/s of ``n_copies`` worlds stepped together (respawn mode, random actions, automatic resets)."""
    engine = BatchedMultiCrowdNav(multicrowdnav.make_config(env_id, mode="respawn", **overrides), n_copies)
    rng = np.random.default_rng(seed)
    actions_pool = rng.uniform(-1.0, 1.0, size=(256, engine.n_envs, 2)).astype(np.float32)
    engine.reset(seeds=list(range(seed, seed + n_copies)))
    n_calls = max(n_steps // n_copies, 20)  # about as many copy-steps as the single env's repeat
    rates = []
    for repeat in range(repeats + 1):
        start = CLOCK()
        for step in range(n_calls):
            engine.step(actions_pool[step % 256])
        if repeat:
            rates.append(n_calls * n_copies / (CLOCK() - start))
    return statistics.median(rates)


def human_update_us(env_id: str, n_calls: int, repeats: int, seed: int = 0, **overrides) -> tuple[float, float | None]:
    """Median microseconds of one human update: ours, and RVO2's doStep for the same humans (or None; always None
    for another scenario than the id's default)."""
    env = multicrowdnav.parallel_env(env_id, mode="respawn", **overrides)
    env.reset(seed=seed)
    for _ in range(40):  # reach a mid-episode state where humans interact
        env.step({agent: np.zeros(2, dtype=np.float32) for agent in env.agents})
    world = env.world
    if world.n_humans == 0:
        return 0.0, None
    candidate = env.engine.visibility & env.engine.human_targets
    ours = []
    for _ in range(repeats + 1):
        start = CLOCK()
        for _ in range(n_calls):
            env.human_policy.velocities(env.engine.batch, candidate)
        ours.append((CLOCK() - start) / n_calls * 1e6)
    try:
        import pyrvo
    except ImportError:
        return statistics.median(ours[1:]), None
    if overrides:
        return statistics.median(ours[1:]), None
    hc = env.config.human
    sim = pyrvo.RVOSimulator(
        env.config.time_step, hc.neighbor_dist, hc.max_neighbors, hc.time_horizon, hc.time_horizon,
        hc.radius + 0.01 + hc.safety_space, hc.v_pref,
    )
    humans = list(range(world.n_robots, world.n_entities))
    positions = [tuple(world.position[i]) for i in humans]
    velocities = [tuple(world.velocity[i]) for i in humans]
    for i, p, v in zip(humans, positions, velocities, strict=True):
        agent = sim.add_agent(p)
        sim.set_agent_velocity(agent, v)
        delta = world.goal[i] - world.position[i]
        sim.set_agent_pref_velocity(agent, tuple(delta / max(1.0, float(np.hypot(*delta)))))

    def restore() -> None:
        # doStep moves the agents: put them back so that every call solves the same dense scene
        for agent, (p, v) in enumerate(zip(positions, velocities, strict=True)):
            sim.set_agent_position(agent, p)
            sim.set_agent_velocity(agent, v)

    theirs = []
    for _ in range(repeats + 1):
        start = CLOCK()
        for _ in range(n_calls):
            restore()
            sim.do_step()
        with_step = CLOCK() - start
        start = CLOCK()
        for _ in range(n_calls):
            restore()
        theirs.append((with_step - (CLOCK() - start)) / n_calls * 1e6)
    return statistics.median(ours[1:]), statistics.median(theirs[1:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="env steps per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--settings", nargs="*", default=list(SETTINGS + SCENARIO_SETTINGS),
                        help="env ids, or <env id>:<scenario> (default: the paper's settings, then the scenarios)")
    parser.add_argument("--copies", type=int, default=16, help="worlds of the batched engine")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--wall-rays", type=int, default=0,
                        help="robot.wall_rays of every setting (the wall_rays observation key); 0: off")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="wall: elapsed time; cpu: this process's CPU time (for a machine busy with other work)")
    args = parser.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    rows = []
    for setting in args.settings:
        env_id, overrides = parse_setting(setting)
        if args.wall_rays:
            overrides["robot"] = {"wall_rays": args.wall_rays}
        rate = env_steps_per_second(env_id, args.steps, args.repeats, **overrides)
        batched = batched_copy_steps_per_second(env_id, args.copies, args.steps, args.repeats, **overrides)
        ours, rvo2 = human_update_us(env_id, max(args.steps // 3, 200), args.repeats, **overrides)
        n_robots, _ = multicrowdnav.parse_env_id(env_id)
        rows.append(
            {
                "setting": setting,
                "env_steps_per_s": rate,
                "agent_steps_per_s": rate * n_robots,
                "batched_copies": args.copies,
                "batched_env_steps_per_s": batched,
                "batched_agent_steps_per_s": batched * n_robots,
                "human_update_us": ours,
                "rvo2_do_step_us": rvo2,
                "ratio_to_rvo2": None if not rvo2 else ours / rvo2,
            }
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    batched = f"x{args.copies} steps/s"
    width = max([8, *(len(row["setting"]) for row in rows)])  # 8 as before for the plain ids
    header = f"{'setting':<{width}} {'env steps/s':>12} {'agent steps/s':>14} {batched:>15} {'agent steps/s':>14}"
    print(f"{header} {'humans [us]':>12} {'RVO2 [us]':>10} {'ratio':>6}")
    for row in rows:
        rvo2 = "-" if row["rvo2_do_step_us"] is None else f"{row['rvo2_do_step_us']:.1f}"
        ratio = "-" if row["ratio_to_rvo2"] is None else f"{row['ratio_to_rvo2']:.2f}"
        print(
            f"{row['setting']:<{width}} {row['env_steps_per_s']:>12,.0f} {row['agent_steps_per_s']:>14,.0f} "
            f"{row['batched_env_steps_per_s']:>15,.0f} {row['batched_agent_steps_per_s']:>14,.0f} "
            f"{row['human_update_us']:>12.1f} {rvo2:>10} {ratio:>6}"
        )
    print(f"x{args.copies}: the batched engine of the training vec env, per world (copy-steps/s)")


if __name__ == "__main__":
    main()
