"""The paper's test protocol and metrics.

Episodes run on the ParallelEnv in ``episode`` mode with deterministic actions: each robot's outcome is the
first of {goal, collision}, else a timeout at ``max_steps``. Episode ``k`` of an evaluation with seed ``s``
is reset with seed ``s + k``, so results do not depend on how episodes are spread over processes.

Metrics, over all robots of all episodes unless said otherwise:

* ``success_rate``, ``collision_rate``, ``timeout_rate``: fraction of robots with that outcome;
* ``intrusion_ratio``: per episode, the fraction of robot-steps (while the robot is active) in which the
  robot is within the discomfort distance of a human or inside a human's predicted path; then the mean
  over episodes (a percentage in the paper's tables; a fraction here);
* ``travel_time`` [s], ``travel_length`` [m]: mean duration and length of each robot's path from its
  start to its goal, or to where it ended when it did not reach it;
* ``reward``: mean undiscounted return per robot;
* extras: ``min_human_distance`` [m] (mean over robots of the smallest surface distance to a human while
  active; robots of human-free episodes are left out), ``spl`` (success weighted by path length,
  ``success * l_straight / max(l, l_straight)``, Anderson et al. 2018).
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np
import torch as th

from multicrowdnav import MultiCrowdNavConfig, MultiCrowdNavEnv, make_config

METRIC_NAMES = (
    "success_rate",
    "collision_rate",
    "timeout_rate",
    "intrusion_ratio",
    "travel_time",
    "travel_length",
    "reward",
    "min_human_distance",
    "spl",
)


class Controller(Protocol):
    """Anything that drives the robots of one episode from their observations.

    A controller may also have ``configure(config)``: :func:`start_episode` then calls it with the env's
    :class:`~multicrowdnav.MultiCrowdNavConfig` before each episode (the built-in controllers take their time
    step from it).
    """

    def reset(self, agents: Sequence[str]) -> None:
        """Called at the start of every episode with the env's ``possible_agents``."""

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """Actions for the live agents (the keys of ``observations``)."""


@dataclass(frozen=True)
class RobotOutcome:
    """One robot in one episode.

    :param episode: episode index within the evaluation
    :param robot: robot index
    :param status: ``reached_goal``, ``collided`` or ``timed_out``
    :param steps: steps while active
    :param travel_time: time while active [s]
    :param path_length: path length while active [m]
    :param straight_distance: start-goal distance [m]
    :param intrusion_steps: active steps with an intrusion
    :param min_human_distance: smallest surface distance to a human while active [m] (None without humans)
    :param episode_return: undiscounted return
    """

    episode: int
    robot: int
    status: str
    steps: int
    travel_time: float
    path_length: float
    straight_distance: float
    intrusion_steps: int
    min_human_distance: float | None
    episode_return: float


def start_episode(controller: Controller, env: MultiCrowdNavEnv) -> None:
    """Tell a controller about the episode that ``env`` just reset: its config (if it takes one), its agents."""
    configure = getattr(controller, "configure", None)
    if configure is not None:
        configure(env.config)
    controller.reset(env.possible_agents)


def run_episode(controller: Controller, env: MultiCrowdNavEnv, seed: int, episode: int = 0) -> list[RobotOutcome]:
    """Run one ``episode``-mode episode and return the outcome of every robot."""
    if env.config.mode != "episode":
        raise ValueError(f"evaluation needs mode='episode', got mode={env.config.mode!r}")
    observations, _ = env.reset(seed=seed)
    start_episode(controller, env)
    n_robots = env.config.n_robots
    straight = np.linalg.norm(env.world.goal[:n_robots] - env.world.position[:n_robots], axis=1)
    returns = np.zeros(n_robots)
    intrusions = np.zeros(n_robots, dtype=np.int64)
    min_human = np.full(n_robots, np.inf)
    final: dict[int, dict[str, Any]] = {}
    while env.agents:
        # a step returns observations of the robots that just finished too: only live ones act
        actions = controller.act({agent: observations[agent] for agent in env.agents})
        observations, rewards, terminations, truncations, infos = env.step(actions)
        for agent, info in infos.items():
            j = env.robot_index(agent)
            returns[j] += rewards[agent]
            intrusions[j] += bool(info["intrusion"])
            if info["min_human_distance"] is not None:
                min_human[j] = min(min_human[j], info["min_human_distance"])
            if terminations[agent] or truncations[agent]:
                final[j] = info
    return [
        RobotOutcome(
            episode=episode,
            robot=j,
            status=final[j]["status"],
            steps=int(round(final[j]["travel_time"] / env.config.time_step)),
            travel_time=float(final[j]["travel_time"]),
            path_length=float(final[j]["path_length"]),
            straight_distance=float(straight[j]),
            intrusion_steps=int(intrusions[j]),
            min_human_distance=None if env.config.n_humans == 0 else float(min_human[j]),
            episode_return=float(returns[j]),
        )
        for j in range(n_robots)
    ]


def compute_metrics(outcomes: Sequence[RobotOutcome]) -> dict[str, float]:
    """The paper's metrics (see the module docstring) from per-robot outcomes."""
    if not outcomes:
        raise ValueError("compute_metrics needs at least one robot outcome")
    status = np.array([o.status for o in outcomes])
    success = status == "reached_goal"
    by_episode: dict[int, list[RobotOutcome]] = {}
    for o in outcomes:
        by_episode.setdefault(o.episode, []).append(o)
    intrusion = [
        sum(o.intrusion_steps for o in group) / max(1, sum(o.steps for o in group)) for group in by_episode.values()
    ]
    lengths = np.array([o.path_length for o in outcomes])
    straight = np.array([o.straight_distance for o in outcomes])
    spl = np.where(success, straight / np.maximum(np.maximum(lengths, straight), 1e-12), 0.0)
    human = [o.min_human_distance for o in outcomes if o.min_human_distance is not None]
    return {
        "success_rate": float(success.mean()),
        "collision_rate": float((status == "collided").mean()),
        "timeout_rate": float((status == "timed_out").mean()),
        "intrusion_ratio": float(np.mean(intrusion)),
        "travel_time": float(np.mean([o.travel_time for o in outcomes])),
        "travel_length": float(lengths.mean()),
        "reward": float(np.mean([o.episode_return for o in outcomes])),
        "min_human_distance": float(np.mean(human)) if human else math.nan,
        "spl": float(spl.mean()),
        "n_episodes": float(len(by_episode)),
        "n_robots": float(len(outcomes) / len(by_episode)),
    }


@dataclass
class EvaluationResult:
    """Metrics and per-robot outcomes of an evaluation."""

    metrics: dict[str, float]
    outcomes: list[RobotOutcome]
    config: dict[str, Any]

    def to_json(self) -> str:
        metrics = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in self.metrics.items()}
        return json.dumps({"metrics": metrics, "config": self.config}, indent=2, default=str)

    def outcome_rows(self) -> list[dict[str, Any]]:
        return [asdict(o) for o in self.outcomes]


class EvaluationProgress:
    """A progress bar of an evaluation on the terminal (stderr): episodes done, success so far, time left.

    Drawn with rich, as SB3 draws ``learn(progress_bar=True)``, and on stderr, so that it never mixes into what
    a command prints on stdout (``--format json``).

    :param n_episodes: episodes of the evaluation
    :param description: the line's label
    """

    def __init__(self, n_episodes: int, description: str = "evaluating") -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.n_robots = 0
        self.n_success = 0
        self._progress = Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("episodes"),
            TextColumn("success {task.fields[success]}"), TimeRemainingColumn(), console=Console(stderr=True),
            transient=True,
        )
        self._task = self._progress.add_task(description, total=n_episodes, success="-")

    def __enter__(self) -> EvaluationProgress:
        self._progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._progress.stop()

    def episode_done(self, n_success: int, n_robots: int) -> None:
        """Count one finished episode with ``n_success`` of its ``n_robots`` robots at their goals."""
        self.n_success += n_success
        self.n_robots += n_robots
        self._progress.update(self._task, advance=1, success=f"{self.n_success / max(self.n_robots, 1):.1%}")


def _put(queue: Any, n_success: int, n_robots: int) -> None:
    queue.put((n_success, n_robots))


def _run_chunk(
    make_controller: Callable[[], Controller],
    config: MultiCrowdNavConfig,
    episodes: Sequence[int],
    seed: int,
    report: Callable[[int, int], None] | None = None,
) -> list[RobotOutcome]:
    # one torch thread: evaluation batches (the robots of one scene) are too small to gain from more, the
    # workers would oversubscribe the cores, and every worker count then runs the same kernels
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        controller = make_controller()
        env = MultiCrowdNavEnv(config)
        outcomes: list[RobotOutcome] = []
        for k in episodes:
            episode = run_episode(controller, env, seed + k, episode=k)
            outcomes.extend(episode)
            if report is not None:
                report(sum(o.status == "reached_goal" for o in episode), len(episode))
    finally:
        th.set_num_threads(threads)
    return outcomes


def evaluate(
    make_controller: Callable[[], Controller],
    config: str | MultiCrowdNavConfig,
    n_episodes: int = 1000,
    seed: int = 1000,
    n_workers: int = 1,
    progress: bool = False,
    **overrides: Any,
) -> EvaluationResult:
    """Run the test protocol.

    :param make_controller: picklable factory of a fresh controller (one per worker)
    :param config: env id or config; ``mode`` is forced to ``"episode"``
    :param n_episodes: number of episodes (the paper: 1000)
    :param seed: seed of episode 0 (the paper: 1000); episode ``k`` uses ``seed + k``
    :param n_workers: processes; results are identical for any count
    :param progress: draw an :class:`EvaluationProgress` bar on stderr (results are the same either way)
    :param overrides: config overrides
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} must be an integer >= 1")
    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
        raise ValueError(f"n_workers={n_workers!r} must be an integer >= 1")
    cfg = make_config(config, **{**overrides, "mode": "episode"})
    episodes = list(range(n_episodes))
    bar = EvaluationProgress(n_episodes, f"{cfg.n_robots} robots, {cfg.n_humans} humans") if progress else None
    with bar if bar is not None else contextlib.nullcontext():
        if n_workers == 1:
            outcomes = _run_chunk(make_controller, cfg, episodes, seed, None if bar is None else bar.episode_done)
        else:
            outcomes = _run_in_workers(make_controller, cfg, episodes, seed, n_workers, bar)
    return EvaluationResult(metrics=compute_metrics(outcomes), outcomes=outcomes, config=cfg.to_dict())


def _run_in_workers(
    make_controller: Callable[[], Controller], cfg: MultiCrowdNavConfig, episodes: list[int], seed: int,
    n_workers: int, bar: EvaluationProgress | None,
) -> list[RobotOutcome]:
    """The episodes split over ``n_workers`` processes (episode ``k`` in process ``k % n_workers``)."""
    chunks = [episodes[i::n_workers] for i in range(n_workers)]
    with contextlib.ExitStack() as stack:
        pool = stack.enter_context(ProcessPoolExecutor(n_workers))
        report = None
        if bar is not None:
            import multiprocessing

            queue = stack.enter_context(multiprocessing.Manager()).Queue()
            report = functools.partial(_put, queue)
        futures = [pool.submit(_run_chunk, make_controller, cfg, chunk, seed, report) for chunk in chunks]
        while bar is not None and not all(f.done() for f in futures):
            try:
                bar.episode_done(*queue.get(timeout=0.2))
            except Exception:  # noqa: BLE001 - queue.Empty from the manager's proxy
                continue
        parts = [f.result() for f in futures]
    return sorted((o for part in parts for o in part), key=lambda o: (o.episode, o.robot))
