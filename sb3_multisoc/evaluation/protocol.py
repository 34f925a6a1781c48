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

Batched evaluation (the default of :func:`evaluate`): the episodes run ``batch_size`` at a time as the copies of
one :class:`~multicrowdnav.batched.BatchedMultiCrowdNav` in episode mode, with one controller call per step for
all live robots of all copies (:meth:`BatchController.act_batch`). A copy whose robots all finished takes the next
episode, reseeded with that episode's seed ``s + k``; copy ``c`` reseeded with ``s + k`` runs exactly the episode
a :class:`~multicrowdnav.MultiCrowdNavEnv` reset with ``s + k`` runs, so the outcomes do not depend on the batch
size or the worker count. The built-in controllers give the per-episode path's metrics bit for bit, and so does a
trained model: :class:`~sb3_multisoc.evaluation.ModelController` computes its forward pass batch-invariantly
(:mod:`sb3_multisoc.policies.invariant`), so that a robot's action does not depend on the rows beside it.
Controllers without ``act_batch`` run the per-episode path
(:func:`run_episode`), as does ``batch_size=1``. With a scene distribution (``config.scenes``) the episodes are
grouped by the scene :func:`~multicrowdnav.distribution.draw_scene` draws from their seeds, each group batched
on an engine of its scene (in the obstacle layout, as the env builds it).
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np
import torch as th

from multicrowdnav import MultiCrowdNavConfig, MultiCrowdNavEnv, make_config
from multicrowdnav.batched import BatchedMultiCrowdNav
from multicrowdnav.distribution import check_distribution, draw_scene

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

    A privileged controller may also have ``attach(env)``: :func:`start_episode` then hands it the episode's
    :class:`~multicrowdnav.MultiCrowdNavEnv` after ``configure`` (the clairvoyant ``oracle``,
    :class:`~sb3_multisoc.baselines.oracle.OracleController`, reads the humans' future from it). Such a controller
    runs on the per-episode path only: the batched evaluation has no env to hand over.
    """

    def reset(self, agents: Sequence[str]) -> None:
        """Called at the start of every episode with the env's ``possible_agents``."""

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """Actions for the live agents (the keys of ``observations``)."""


class BatchController(Controller, Protocol):
    """A controller that also acts for the robots of many episodes in one call (the batched evaluation).

    The batched evaluation calls ``configure(config)`` (when the controller has it) once per engine, then
    :meth:`act_batch` every step; it never calls ``reset`` or ``act``.
    """

    def act_batch(self, observations: Mapping[str, np.ndarray], rows: np.ndarray,
                  episode_starts: np.ndarray) -> np.ndarray:
        """Actions for ``m`` live robots of several episodes.

        :param observations: key -> (m, ...) float32 arrays, one row per live robot
        :param rows: (m,) int ids of the robots' slots (``copy * n_robots + robot``, increasing): a slot keeps
            its id while its episode runs; a later episode in the same slot starts with ``episode_starts`` True
        :param episode_starts: (m,) bool, True on a robot's first step of its episode (recurrent state reset)
        :return: (m, 2) actions, in the robots' convention (float32, as ``act`` gives them)
        """


#: the number of episodes :func:`evaluate` runs at a time by default (the copies of its engine)
DEFAULT_BATCH_SIZE = 256


def supports_batch(controller: Any) -> bool:
    """Whether ``controller`` acts for many episodes at once (has a callable ``act_batch``)."""
    return callable(getattr(controller, "act_batch", None))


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
    :param collision: what a collided robot hit (``human``, ``robot`` or ``obstacle``); None otherwise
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
    collision: str | None = None


def start_episode(controller: Controller, env: MultiCrowdNavEnv) -> None:
    """Tell a controller about the episode that ``env`` just reset: its config (if it takes one), the env itself
    (if it has ``attach``: privileged controllers only), its agents."""
    configure = getattr(controller, "configure", None)
    if configure is not None:
        configure(env.config)
    attach = getattr(controller, "attach", None)
    if attach is not None:
        attach(env)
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
            collision=final[j].get("collision"),
        )
        for j in range(n_robots)
    ]


def run_batched(
    controller: BatchController,
    config: MultiCrowdNavConfig,
    episodes: Sequence[int],
    seed: int,
    batch_size: int = DEFAULT_BATCH_SIZE,
    report: Callable[[int, int], None] | None = None,
) -> list[RobotOutcome]:
    """Run ``episodes`` (episode ``k`` reset with ``seed + k``) ``batch_size`` at a time on one engine: the
    outcomes :func:`run_episode` gives for each of them, ordered by episode, then robot.

    A config with a scene distribution groups the episodes by the scene each draws (:func:`draw_scene` of its
    seed); each group runs on an engine of its scene, in the obstacle layout as the env builds it.

    :param controller: a controller with ``act_batch`` (:class:`BatchController`)
    :param config: the config, ``mode="episode"``
    :param episodes: the episode indices
    :param seed: seed of episode 0
    :param batch_size: copies of the engine (at most ``len(episodes)`` are made)
    :param report: called with ``(robots at their goals, robots)`` as each episode ends
    """
    if config.mode != "episode":
        raise ValueError(f"evaluation needs mode='episode', got mode={config.mode!r}")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size={batch_size!r} must be an integer >= 1")
    if not supports_batch(controller):
        raise ValueError(f"controller={controller!r} has no act_batch(); run its episodes with run_episode")
    if config.scenes is None:
        groups: dict[MultiCrowdNavConfig, list[int]] = {config: list(episodes)}
        layout: bool | None = None
    else:
        check_distribution(config)
        groups = {}
        for k in episodes:
            groups.setdefault(draw_scene(config, seed=seed + k), []).append(k)
        layout = True  # every scene of a distribution in the layout with obstacles, as MultiCrowdNavEnv builds it
    outcomes: list[RobotOutcome] = []
    for scene, group in groups.items():
        if group:
            outcomes.extend(_run_scene_batched(controller, scene, group, seed, batch_size, layout, report))
    return sorted(outcomes, key=lambda o: (o.episode, o.robot))


def _reset_copy(engine: BatchedMultiCrowdNav, c: int, seed: int, obs: dict[str, np.ndarray]) -> None:
    """Reset copy ``c`` of ``engine`` alone, reseeded with ``seed``, and write its observations into ``obs``: what
    ``engine.reset`` does for that copy."""
    new, _ = engine.reset_copy(c, seed)
    rows = slice(c * engine.n_robots, (c + 1) * engine.n_robots)
    for key, value in new.items():
        obs[key][rows] = value


def _batch_actions(actions: Any, rows: np.ndarray, n_robots: int, slot_episode: np.ndarray) -> np.ndarray:
    """A controller's ``act_batch`` answer as (m, 2) float64 velocities, checked as the env checks actions."""
    try:
        array = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"act_batch returned actions that are not a numeric ({rows.size}, 2) array: {error}") from None
    if array.shape != (rows.size, 2):
        raise ValueError(f"act_batch returned actions of shape {array.shape}; expected ({rows.size}, 2), one per "
                         "live robot")
    bad = np.flatnonzero(~np.isfinite(array).all(axis=1))
    if bad.size:
        c, j = divmod(int(rows[bad[0]]), n_robots)
        raise ValueError(f"action of robot_{j} in episode {int(slot_episode[c])} is {array[bad[0]].tolist()}; it must "
                         "be finite (no NaN/inf)")
    return array


def _run_scene_batched(
    controller: BatchController,
    cfg: MultiCrowdNavConfig,
    episodes: Sequence[int],
    seed: int,
    batch_size: int,
    obstacle_layout: bool | None,
    report: Callable[[int, int], None] | None,
) -> list[RobotOutcome]:
    """:func:`run_batched` for episodes of one plain config (one engine). The bookkeeping is :func:`run_episode`'s,
    on (copy, robot) arrays."""
    pending = deque(episodes)
    n_copies = min(batch_size, len(pending))
    n_robots = cfg.n_robots
    engine = BatchedMultiCrowdNav(cfg, n_copies, auto_reset=False, obstacle_layout=obstacle_layout)
    configure = getattr(controller, "configure", None)
    if configure is not None:
        configure(cfg)
    shape = (n_copies, n_robots)
    slot_episode = np.array([pending.popleft() for _ in range(n_copies)])
    obs, _ = engine.reset(seeds=[seed + int(k) for k in slot_episode])
    live = np.ones(shape, dtype=bool)  # a copy's env.agents
    starts = np.ones(n_copies * n_robots, dtype=bool)
    returns = np.zeros(shape)
    intrusions = np.zeros(shape, dtype=np.int64)
    min_human = np.full(shape, np.inf)
    straight = np.zeros(shape)
    final: list[dict[int, dict[str, Any]]] = [{} for _ in range(n_copies)]

    def start(c: int) -> None:
        straight[c] = np.linalg.norm(engine.batch.goal[c, :n_robots] - engine.batch.position[c, :n_robots], axis=1)
        live[c] = True
        starts[c * n_robots : (c + 1) * n_robots] = True
        returns[c] = 0.0
        intrusions[c] = 0
        min_human[c] = np.inf
        final[c] = {}

    for c in range(n_copies):
        start(c)
    outcomes: list[RobotOutcome] = []
    velocity = np.zeros((n_copies * n_robots, 2))
    while True:
        rows = np.flatnonzero(live.reshape(-1))
        if rows.size == 0:
            break
        actions = controller.act_batch({key: value[rows] for key, value in obs.items()}, rows, starts[rows])
        velocity[:] = 0.0  # robots that are not live: their rows are ignored, as the env's zeros are
        velocity[rows] = _batch_actions(actions, rows, n_robots, slot_episode)
        starts[rows] = False
        result = engine.advance(velocity.reshape(n_copies, n_robots, 2))
        was_live = live.copy()
        returns[was_live] += result.rewards[was_live]
        infos = result.infos
        for i in rows.tolist():
            info = infos[i]
            c, j = divmod(i, n_robots)
            intrusions[c, j] += bool(info["intrusion"])
            if info["min_human_distance"] is not None:
                min_human[c, j] = min(min_human[c, j], info["min_human_distance"])
        ended = was_live & (result.finished | result.truncated[:, None])
        for i in np.flatnonzero(ended.reshape(-1)).tolist():
            c, j = divmod(i, n_robots)
            final[c][j] = infos[i]
        live &= ~ended
        obs = result.observations
        for c in np.flatnonzero(ended.any(axis=1) & ~live.any(axis=1)).tolist():
            episode = [
                RobotOutcome(
                    episode=int(slot_episode[c]),
                    robot=j,
                    status=final[c][j]["status"],
                    steps=int(round(final[c][j]["travel_time"] / cfg.time_step)),
                    travel_time=float(final[c][j]["travel_time"]),
                    path_length=float(final[c][j]["path_length"]),
                    straight_distance=float(straight[c, j]),
                    intrusion_steps=int(intrusions[c, j]),
                    min_human_distance=None if cfg.n_humans == 0 else float(min_human[c, j]),
                    episode_return=float(returns[c, j]),
                    collision=final[c][j].get("collision"),
                )
                for j in range(n_robots)
            ]
            outcomes.extend(episode)
            if report is not None:
                report(sum(o.status == "reached_goal" for o in episode), len(episode))
            if pending:  # the copy takes the next episode; else it idles (steps on, no robot live) until the end
                slot_episode[c] = pending.popleft()
                _reset_copy(engine, c, seed + int(slot_episode[c]), obs)
                start(c)
    return outcomes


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
    batch_size: int = 1,
) -> list[RobotOutcome]:
    # one torch thread: the workers would oversubscribe the cores, and every worker count then runs the same
    # kernels
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        controller = make_controller()
        if batch_size > 1 and supports_batch(controller):
            return run_batched(controller, config, episodes, seed, batch_size, report)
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
    batch_size: int = DEFAULT_BATCH_SIZE,
    **overrides: Any,
) -> EvaluationResult:
    """Run the test protocol.

    :param make_controller: picklable factory of a fresh controller (one per worker)
    :param config: env id or config; ``mode`` is forced to ``"episode"``
    :param n_episodes: number of episodes (the paper: 1000)
    :param seed: seed of episode 0 (the paper: 1000); episode ``k`` uses ``seed + k``
    :param n_workers: processes; results are identical for any count
    :param progress: draw an :class:`EvaluationProgress` bar on stderr (results are the same either way)
    :param batch_size: episodes each process runs at a time, as the copies of one batched engine (see the module
        docstring; the outcomes do not depend on it); ``1`` runs the per-episode path (:func:`run_episode` on a
        :class:`~multicrowdnav.MultiCrowdNavEnv`, one episode after the other), as do controllers without
        ``act_batch``
    :param overrides: config overrides
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} must be an integer >= 1")
    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
        raise ValueError(f"n_workers={n_workers!r} must be an integer >= 1")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size={batch_size!r} must be an integer >= 1")
    cfg = make_config(config, **{**overrides, "mode": "episode"})
    episodes = list(range(n_episodes))
    bar = EvaluationProgress(n_episodes, f"{cfg.n_robots} robots, {cfg.n_humans} humans") if progress else None
    with bar if bar is not None else contextlib.nullcontext():
        if n_workers == 1:
            outcomes = _run_chunk(make_controller, cfg, episodes, seed, None if bar is None else bar.episode_done,
                                  batch_size)
        else:
            outcomes = _run_in_workers(make_controller, cfg, episodes, seed, n_workers, bar, batch_size)
    return EvaluationResult(metrics=compute_metrics(outcomes), outcomes=outcomes, config=cfg.to_dict())


def _run_in_workers(
    make_controller: Callable[[], Controller], cfg: MultiCrowdNavConfig, episodes: list[int], seed: int,
    n_workers: int, bar: EvaluationProgress | None, batch_size: int = 1,
) -> list[RobotOutcome]:
    """The episodes split over ``n_workers`` processes (episode ``k`` in process ``k % n_workers``), each running
    its share ``batch_size`` at a time."""
    chunks = [episodes[i::n_workers] for i in range(n_workers)]
    with contextlib.ExitStack() as stack:
        pool = stack.enter_context(ProcessPoolExecutor(n_workers))
        report = None
        if bar is not None:
            import multiprocessing

            queue = stack.enter_context(multiprocessing.Manager()).Queue()
            report = functools.partial(_put, queue)
        futures = [pool.submit(_run_chunk, make_controller, cfg, chunk, seed, report, batch_size) for chunk in chunks]
        while bar is not None and not all(f.done() for f in futures):
            try:
                bar.episode_done(*queue.get(timeout=0.2))
            except Exception:  # noqa: BLE001 - queue.Empty from the manager's proxy
                continue
        parts = [f.result() for f in futures]
        while bar is not None:  # the episodes reported while the last futures finished
            try:
                bar.episode_done(*queue.get_nowait())
            except Exception:  # noqa: BLE001 - queue.Empty: every report is counted
                break
    return sorted((o for part in parts for o in part), key=lambda o: (o.episode, o.robot))
