"""Scenarios: how a MultiCrowdNav world is spawned, rewarded and terminated.

A scenario is a :class:`Scenario` subclass registered under the name configs use (``scenario=...``), as
MPE's and VMAS's ``BaseScenario``: it spawns the world (:meth:`Scenario.reset_world`), respawns a robot
(:meth:`Scenario.respawn_robot`), gives humans new goals (:meth:`Scenario.update_human_goals`), and rewards
and terminates the robots (:meth:`Scenario.reward_batch`, :meth:`Scenario.new_status`; the paper's reward
by default).

:class:`CircleCrossing` is the paper's scenario: humans start on a circle (with noise) and walk to the
antipode, getting a new goal on the circle when they arrive; robots start and aim at random points of a
square. :class:`MultiRobot` is the same with robots only.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, fields

import numba
import numpy as np

from .config import MultiCrowdNavConfig
from .obstacles import Obstacle, ObstacleMap
from .registry import SCENARIO_CLASSES, register_scenario
from .world import ACTIVE, COLLIDED, HUMAN, REACHED_GOAL, World, WorldBatch

#: rejection-sampling tries per entity before the spawn region is widened
_TRIES_BEFORE_WIDENING = 200
#: how much the spawn noise (or robot area) grows each time it is widened [m]
_WIDENING_STEP = 0.5


@dataclass
class RewardTerms:
    """Per-robot reward and events of one step (arrays of shape (n_robots,)).

    :param reward: total reward
    :param collided: surface distance to some entity < 0
    :param collided_with_human: the nearest overlapping entity is a human
    :param reached_goal: distance to the goal below the robot's radius (and no collision)
    :param intrusion: within the discomfort distance of a human or inside a human's predicted path
    :param min_distance: surface distance to the nearest entity [m]
    :param min_human_distance: surface distance to the nearest human [m] (inf without humans)
    :param collided_with_obstacle: the robot overlaps a static obstacle and no entity (all False without obstacles)
    :param min_obstacle_distance: distance from the robot's surface to the nearest obstacle [m] (inf without any)
    """

    reward: np.ndarray
    collided: np.ndarray
    collided_with_human: np.ndarray
    reached_goal: np.ndarray
    intrusion: np.ndarray
    min_distance: np.ndarray
    min_human_distance: np.ndarray
    collided_with_obstacle: np.ndarray
    min_obstacle_distance: np.ndarray


@numba.njit(cache=True)
def _reward_geometry(
    n_robots: int,
    position: np.ndarray,
    radius: np.ndarray,
    goal: np.ndarray,
    kind: np.ndarray,
    predictions: np.ndarray,
    sees: np.ndarray,
    weights: np.ndarray,
    min_distance: np.ndarray,
    nearest: np.ndarray,
    min_human_distance: np.ndarray,
    goal_distance: np.ndarray,
    pred_penalty: np.ndarray,
    in_human_path: np.ndarray,
) -> None:
    """Per-robot distances and prediction hits on the state after the step (outputs filled in place).

    ``min_distance``/``nearest``: surface distance to and index of the nearest other entity (inf/-1 if
    alone); ``min_human_distance``: the same over humans; ``pred_penalty``: min over seen entities ``i`` and
    ``k`` of ``weights[k]`` where robot ``j`` overlaps ``i``'s k-th prediction (0 if none);
    ``in_human_path``: robot overlaps some human's predicted position.
    """
    n = position.shape[0]
    n_pred = predictions.shape[1]
    for j in range(n_robots):
        best = np.inf
        best_k = -1
        best_human = np.inf
        penalty = 0.0
        in_path = False
        pjx = position[j, 0]
        pjy = position[j, 1]
        for i in range(n):
            if i == j:
                continue
            dx = position[i, 0] - pjx
            dy = position[i, 1] - pjy
            gap = math.sqrt(dx * dx + dy * dy) - radius[i] - radius[j]
            if gap < best:
                best = gap
                best_k = i
            is_human = kind[i] == HUMAN
            if is_human and gap < best_human:
                best_human = gap
            reach = radius[i] + radius[j]
            for k in range(n_pred):
                ex = predictions[i, k, 0] - pjx
                ey = predictions[i, k, 1] - pjy
                if ex * ex + ey * ey < reach * reach:
                    if is_human:
                        in_path = True
                    if sees[j, i] and weights[k] < penalty:
                        penalty = weights[k]
        min_distance[j] = best
        nearest[j] = best_k
        min_human_distance[j] = best_human
        gx = goal[j, 0] - pjx
        gy = goal[j, 1] - pjy
        goal_distance[j] = math.sqrt(gx * gx + gy * gy)
        pred_penalty[j] = penalty
        in_human_path[j] = in_path


@numba.njit(cache=True)
def _combine_reward(
    collision_penalty: float,
    potential_factor: float,
    discomfort_dist: float,
    discomfort_factor: float,
    use_prediction_penalty: bool,
    goal_reward: float,
    prev_goal_distance: np.ndarray,
    goal_distance: np.ndarray,
    min_distance: np.ndarray,
    pred_penalty: np.ndarray,
    reached_goal: np.ndarray,
    out: np.ndarray,
) -> None:
    """``r_c`` on collision, else progress + prediction penalty + discomfort (+ goal reward)."""
    for j in range(out.shape[0]):
        if min_distance[j] < 0.0:
            out[j] = collision_penalty
            continue
        r = potential_factor * (prev_goal_distance[j] - goal_distance[j])
        if use_prediction_penalty:
            r += pred_penalty[j]
        if min_distance[j] < discomfort_dist:
            r += (min_distance[j] - discomfort_dist) * discomfort_factor
        if reached_goal[j]:
            r += goal_reward
        out[j] = r


@numba.njit(cache=True)
def _reward_batch(
    n_robots: int,
    position: np.ndarray,
    radius: np.ndarray,
    goal: np.ndarray,
    kind: np.ndarray,
    predictions: np.ndarray,
    sees: np.ndarray,
    weights: np.ndarray,
    collision_penalty: float,
    potential_factor: float,
    discomfort_dist: float,
    discomfort_factor: float,
    use_prediction_penalty: bool,
    goal_reward: float,
    prev_goal_distance: np.ndarray,
    min_distance: np.ndarray,
    nearest: np.ndarray,
    min_human_distance: np.ndarray,
    goal_distance: np.ndarray,
    pred_penalty: np.ndarray,
    in_human_path: np.ndarray,
    collided: np.ndarray,
    reached_goal: np.ndarray,
    reward: np.ndarray,
) -> None:
    """:func:`_reward_geometry` and :func:`_combine_reward` for every copy (leading axis of each array); also
    fills ``collided`` (surface distance < 0) and ``reached_goal`` (closer to the goal than the radius, no
    collision)."""
    for c in range(position.shape[0]):
        _reward_geometry(
            n_robots, position[c], radius[c], goal[c], kind, predictions[c], sees[c], weights,
            min_distance[c], nearest[c], min_human_distance[c], goal_distance[c], pred_penalty[c], in_human_path[c],
        )
        for j in range(n_robots):
            collided[c, j] = min_distance[c, j] < 0.0
            reached_goal[c, j] = goal_distance[c, j] < radius[c, j] and not collided[c, j]
        _combine_reward(
            collision_penalty, potential_factor, discomfort_dist, discomfort_factor, use_prediction_penalty,
            goal_reward, prev_goal_distance[c], goal_distance[c], min_distance[c], pred_penalty[c],
            reached_goal[c], reward[c],
        )


@numba.njit(cache=True)
def _arrived(position: np.ndarray, goal: np.ndarray, radius: np.ndarray, start: int, tolerance: float) -> np.ndarray:
    """Indices ``i >= start`` closer to their goal than ``tolerance`` (their radius if negative)."""
    out = np.empty(position.shape[0] - start, dtype=np.int64)
    count = 0
    for i in range(start, position.shape[0]):
        dx = goal[i, 0] - position[i, 0]
        dy = goal[i, 1] - position[i, 1]
        tol = radius[i] if tolerance < 0.0 else tolerance
        if dx * dx + dy * dy < tol * tol:
            out[count] = i
            count += 1
    return out[:count]


@numba.njit(cache=True)
def _any_arrived(
    position: np.ndarray, goal: np.ndarray, radius: np.ndarray, start: int, tolerance: float
) -> np.ndarray:
    """(n_copies,) bool: some entity ``i >= start`` of the copy is at its goal (as :func:`_arrived`)."""
    out = np.zeros(position.shape[0], dtype=np.bool_)
    for c in range(position.shape[0]):
        out[c] = _arrived(position[c], goal[c], radius[c], start, tolerance).shape[0] > 0
    return out


class Scenario(ABC):
    """How a world is spawned, rewarded and terminated (subclass it and register it with
    :func:`~multicrowdnav.registry.register_scenario`).

    The engine calls the hooks per copy, on events only (a reset, a robot that finished in ``respawn`` mode, a
    human at its goal), and the reward once over every copy. Draw only from the ``rng`` passed in: it is the
    copy's own stream, which keeps episodes reproducible from the seed.

    :param config: environment configuration
    """

    def __init__(self, config: MultiCrowdNavConfig) -> None:
        self.config = config
        #: the scene's static obstacles: the scenario's own (:meth:`build_obstacles`), then ``config.obstacles``
        self.obstacles = ObstacleMap(self.build_obstacles() + tuple(config.obstacles))

    def build_obstacles(self) -> tuple[Obstacle, ...]:
        """The obstacles the scenario itself puts in the scene (walls of a corridor...); none by default."""
        return ()

    # ------------------------------------------------------------------ spawning
    @abstractmethod
    def reset_world(self, world: World, rng: np.random.Generator) -> None:
        """Draw attributes, starts and goals of every entity; zero velocities, step count and robot odometry."""

    @abstractmethod
    def respawn_robot(self, world: World, j: int, rng: np.random.Generator) -> None:
        """Give robot ``j`` a new start and goal (``respawn`` mode), clear of every other entity."""

    def update_human_goals(self, world: World, rng: np.random.Generator) -> np.ndarray:
        """Give new goals to the humans that reached theirs (called for copies where
        :meth:`copies_with_arrivals` is True); by default they keep them.

        :return: indices of the humans (entity indices) that got a new goal
        """
        return np.zeros(0, dtype=np.int64)

    def copies_with_arrivals(self, batch: WorldBatch) -> np.ndarray:
        """(n_copies,) bool: the copies in which :meth:`update_human_goals` has a human to give a new goal."""
        return _any_arrived(batch.position, batch.goal, batch.radius, batch.n_robots, self._goal_tolerance)

    @property
    def _goal_tolerance(self) -> float:
        """Human goal tolerance [m], or -1 for "the human's radius"."""
        tolerance = self.config.human.goal_tolerance
        return -1.0 if tolerance is None else float(tolerance)


    # ------------------------------------------------------------------ reward
    def reward(
        self,
        world: World,
        prev_goal_distance: np.ndarray,
        predictions: np.ndarray,
        sees: np.ndarray,
    ) -> RewardTerms:
        """Reward of every robot on the state after the action (the paper's reward).

        :param world: state after the step
        :param prev_goal_distance: (n_robots,) distance to the goal before the step [m]
        :param predictions: (n, K, 2) constant-velocity predictions from the state after the step [m]
        :param sees: (n, n) visibility after the step; the prediction penalty only uses what a robot sees
        """
        terms = self._reward_terms(
            world.n_robots, world.position[None], world.radius[None], world.goal[None], world.kind,
            prev_goal_distance[None], predictions[None], sees[None],
        )
        return RewardTerms(**{f.name: getattr(terms, f.name)[0] for f in fields(RewardTerms)})

    def reward_batch(
        self,
        batch: WorldBatch,
        prev_goal_distance: np.ndarray,
        predictions: np.ndarray,
        sees: np.ndarray,
    ) -> RewardTerms:
        """:meth:`reward` of every copy of a batch: terms of shape (n_copies, n_robots).

        :param batch: states after the step
        :param prev_goal_distance: (n_copies, n_robots) distances to the goals before the step [m]
        :param predictions: (n_copies, n, K, 2) predictions from the states after the step [m]
        :param sees: (n_copies, n, n) visibility after the step
        """
        return self._reward_terms(
            batch.n_robots, batch.position, batch.radius, batch.goal, batch.kind, prev_goal_distance,
            predictions, sees,
        )

    def _reward_terms(
        self,
        n_robots: int,
        position: np.ndarray,
        radius: np.ndarray,
        goal: np.ndarray,
        kind: np.ndarray,
        prev_goal_distance: np.ndarray,
        predictions: np.ndarray,
        sees: np.ndarray,
    ) -> RewardTerms:
        """Reward terms from arrays with a leading copy axis ((n_copies, n, 2) positions, ...)."""
        rcfg = self.config.reward
        shape = (position.shape[0], n_robots)
        min_distance = np.empty(shape)
        nearest = np.empty(shape, dtype=np.int64)
        min_human_distance = np.empty(shape)
        goal_distance = np.empty(shape)
        pred_penalty = np.empty(shape)
        in_human_path = np.empty(shape, dtype=np.bool_)
        weights = rcfg.collision_penalty / 2.0 ** (np.arange(1, predictions.shape[2] + 1) + 1.0)
        collided = np.empty(shape, dtype=np.bool_)
        reached_goal = np.empty(shape, dtype=np.bool_)
        reward = np.empty(shape)
        _reward_batch(
            n_robots, position, radius, goal, kind, predictions, sees, weights,
            rcfg.collision_penalty, rcfg.potential_factor, rcfg.discomfort_dist, rcfg.discomfort_factor,
            rcfg.prediction_penalty, rcfg.goal_reward, prev_goal_distance,
            min_distance, nearest, min_human_distance, goal_distance, pred_penalty, in_human_path,
            collided, reached_goal, reward,
        )
        collided_with_human = collided & (kind[nearest] == HUMAN)
        collided_with_obstacle = np.zeros(shape, dtype=np.bool_)
        min_obstacle_distance = np.full(shape, np.inf)
        if not self.obstacles.empty:
            # touching a wall or a pillar is a collision like any other: the same penalty, and no goal reached
            min_obstacle_distance = self.obstacles.clearance(position[:, :n_robots]) - radius[:, :n_robots]
            hit = min_obstacle_distance < 0.0
            if np.count_nonzero(hit):
                collided_with_obstacle = hit & ~collided
                collided = collided | hit
                reached_goal = reached_goal & ~hit
                reward = np.where(hit, rcfg.collision_penalty, reward)
        intrusion = (min_human_distance < rcfg.discomfort_dist) | in_human_path
        return RewardTerms(
            reward=reward,
            collided=collided,
            collided_with_human=collided_with_human,
            reached_goal=reached_goal,
            intrusion=intrusion,
            min_distance=min_distance,
            min_human_distance=min_human_distance,
            collided_with_obstacle=collided_with_obstacle,
            min_obstacle_distance=min_obstacle_distance,
        )

    @staticmethod
    def new_status(terms: RewardTerms) -> np.ndarray:
        """(n_robots,) status a robot reaches this step if active: collision first, then the goal."""
        status = np.full(terms.reward.shape, ACTIVE, dtype=np.int8)
        status[terms.reached_goal] = REACHED_GOAL
        status[terms.collided] = COLLIDED
        return status



@register_scenario("circle_crossing")
class CircleCrossing(Scenario):
    """The paper's circle-crossing scenario.

    :param config: environment configuration
    """

    # ------------------------------------------------------------------ spawning
    def reset_world(self, world: World, rng: np.random.Generator) -> None:
        """Draw attributes, starts and goals of every entity; zero velocities."""
        cfg = self.config
        world.step_count = 0
        world.velocity[:] = 0.0
        world.radius[world.robots] = cfg.robot.radius
        world.v_pref[world.robots] = cfg.robot.v_pref
        if cfg.human.randomize_attributes:
            world.radius[world.humans] = rng.uniform(*cfg.human.radius_range, size=world.n_humans)
            world.v_pref[world.humans] = rng.uniform(*cfg.human.v_pref_range, size=world.n_humans)
        else:
            world.radius[world.humans] = cfg.human.radius
            world.v_pref[world.humans] = cfg.human.v_pref
        placed = np.zeros(world.n_entities, dtype=bool)
        for j in range(world.n_robots):
            self._place_robot(world, j, rng, placed)
            placed[j] = True
        for i in range(world.n_robots, world.n_entities):
            self._place_human(world, i, rng, placed)
            placed[i] = True
        world.prev_position[:] = world.position
        world.face_goals(slice(None))
        world.robot_status[:] = ACTIVE
        world.robot_start[:] = world.position[world.robots]
        world.robot_path_length[:] = 0.0
        world.robot_steps[:] = 0

    def _clear(self, world: World, i: int, point: np.ndarray, others: np.ndarray, of: np.ndarray) -> bool:
        """True when ``point`` keeps the spawn margin from the points ``of[others]``."""
        if not others.any():
            return True
        delta = of[others] - point
        gap = np.sqrt(np.einsum("ij,ij->i", delta, delta)) - world.radius[others] - world.radius[i]
        return bool(np.all(gap >= self.config.spawn_margin))

    def _place(self, world: World, i: int, placed: np.ndarray, placed_goals: np.ndarray, spread: float,
               draw: Callable[[float], tuple[np.ndarray, np.ndarray] | None]) -> None:
        """Rejection sampling of entity ``i``'s start and goal, clear of the placed starts and goals.

        :param placed: (n,) bool, entities whose starts the new start must keep clear of
        :param placed_goals: (n,) bool, entities whose goals the new goal must keep clear of
        :param spread: the spread ``draw`` starts with [m]; it grows every ``_TRIES_BEFORE_WIDENING`` tries so that
            a crowded scene always ends
        :param draw: ``spread -> (start, goal)``, or None to reject the draw at once
        """
        for attempt in range(10**6):
            if attempt and attempt % _TRIES_BEFORE_WIDENING == 0:
                spread += _WIDENING_STEP
            drawn = draw(spread)
            if drawn is None:
                continue
            start, goal = drawn
            if self._clear(world, i, start, placed, world.position) and self._clear(
                world, i, goal, placed_goals, world.goal
            ):
                world.position[i] = start
                world.goal[i] = goal
                return
        raise RuntimeError(f"could not place entity {i}")  # unreachable: the spread keeps growing

    def _place_robot(self, world: World, j: int, rng: np.random.Generator, placed: np.ndarray) -> None:
        """Random start and goal in the square, ``robot_min_travel`` apart, clear of placed entities."""
        cfg = self.config
        placed_robots = placed.copy()
        placed_robots[world.humans] = False

        def draw(area: float) -> tuple[np.ndarray, np.ndarray] | None:
            start = rng.uniform(-area, area, size=2)
            goal = rng.uniform(-area, area, size=2)
            return None if np.hypot(*(goal - start)) < cfg.robot_min_travel else (start, goal)

        self._place(world, j, placed, placed_robots, cfg.robot_area, draw)

    def _place_human(self, world: World, i: int, rng: np.random.Generator, placed: np.ndarray) -> None:
        """On the circle at a uniform angle plus noise; the goal is the antipode."""
        cfg = self.config

        def draw(noise: float) -> tuple[np.ndarray, np.ndarray]:
            angle = rng.uniform(0.0, 2.0 * math.pi)
            start = cfg.circle_radius * np.array([math.cos(angle), math.sin(angle)])
            start += rng.uniform(-noise, noise, size=2)
            return start, -start

        self._place(world, i, placed, placed & (world.kind == HUMAN), cfg.spawn_noise, draw)

    def respawn_robot(self, world: World, j: int, rng: np.random.Generator) -> None:
        """Give robot ``j`` a new start and goal (``respawn`` mode), clear of every other entity."""
        placed = np.ones(world.n_entities, dtype=bool)
        placed[j] = False
        self._place_robot(world, j, rng, placed)
        world.prev_position[j] = world.position[j]
        world.velocity[j] = 0.0
        world.face_goals(np.array([j]))
        world.robot_status[j] = ACTIVE
        world.robot_start[j] = world.position[j]
        world.robot_path_length[j] = 0.0
        world.robot_steps[j] = 0

    def update_human_goals(self, world: World, rng: np.random.Generator) -> np.ndarray:
        """Humans that reached their goal get a new one on the circle (random angle plus noise).

        :return: indices of the humans (entity indices) that got a new goal
        """
        cfg = self.config
        arrived = _arrived(world.position, world.goal, world.radius, world.n_robots, self._goal_tolerance)
        for i in arrived:
            angle = rng.uniform(0.0, 2.0 * math.pi)
            goal = cfg.circle_radius * np.array([math.cos(angle), math.sin(angle)])
            world.goal[i] = goal + rng.uniform(-cfg.human.goal_noise, cfg.human.goal_noise, size=2)
        return arrived


@register_scenario("multi_robot")
class MultiRobot(CircleCrossing):
    """Robots only: random starts and goals in the square, no humans."""


def make_scenario(config: MultiCrowdNavConfig) -> Scenario:
    """The scenario named by ``config.scenario``."""
    return SCENARIO_CLASSES[config.scenario](config)
