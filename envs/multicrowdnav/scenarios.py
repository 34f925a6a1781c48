"""Scenarios: how a MultiCrowdNav world is spawned, rewarded and terminated.

A scenario is a :class:`Scenario` subclass registered under the name configs use (``scenario=...``), as
MPE's and VMAS's ``BaseScenario``: it spawns the world (:meth:`Scenario.reset_world`), respawns a robot
(:meth:`Scenario.respawn_robot`), gives humans new goals (:meth:`Scenario.update_human_goals`), and rewards
and terminates the robots (:meth:`Scenario.reward_batch`, :meth:`Scenario.new_status`; the paper's reward
by default).

:class:`CircleCrossing` is the paper's scenario: humans start on a circle (with noise) and walk to the
antipode, getting a new goal on the circle when they arrive; robots start and aim at random points of a
square. :class:`MultiRobot` is the same with robots only.

The scenarios of :class:`ZoneScenario` draw starts and goals in named rectangles (zones) along routes:
:class:`Corridor` (two groups crossing in a hallway), :class:`Doorway` (a wall with one door, traffic both ways),
:class:`Intersection` (a cross of two corridors) and :class:`SquareCrossing` (CrowdNav's square crossing, no walls).
Their walls come from :meth:`Scenario.build_obstacles` and their sizes from ``config.geometry``
(:class:`~multicrowdnav.config.GeometryConfig`); ``docs/scenarios.md`` describes each.

With obstacles (a scenario's walls or ``config.obstacles``), every start and goal keeps ``radius + spawn_margin``
from every obstacle and a path joins them on a :class:`~multicrowdnav.obstacles.FreeSpace` grid; a scenario checks
at construction that the obstacles leave room in each of its spawn areas (:meth:`Scenario.check_spawn_areas`).
Without obstacles none of that runs, and the draws are those of the scenarios before obstacles existed.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, fields

import numba
import numpy as np

from .config import MultiCrowdNavConfig
from .obstacles import FreeSpace, Obstacle, ObstacleMap, box, point_clearance
from .registry import SCENARIO_CLASSES, register_scenario
from .world import ACTIVE, COLLIDED, HUMAN, REACHED_GOAL, ROBOT, World, WorldBatch

#: rejection-sampling tries per entity before the spawn region is widened
_TRIES_BEFORE_WIDENING = 200
#: how much the spawn noise (or robot area) grows each time it is widened [m]
_WIDENING_STEP = 0.5
#: with obstacles, tries per entity before giving up (walls bound the widening: a full scene must end)
_TRIES_WITH_OBSTACLES = 20_000
#: with obstacles, draws of a new human goal before the human keeps its goal until the next step
_GOAL_TRIES = 100
#: a spawn area with a smaller free fraction than this (at radius + spawn_margin) is refused at construction
_MIN_FREE_FRACTION = 0.05
#: zone scenarios draw their candidate starts and goals this many at a time
_BATCH = 64
#: free-space grid: cell size [m], and the most cells along an axis (larger scenes get coarser cells)
_FREE_CELL = 0.1
_MAX_FREE_CELLS = 600
#: a zone scenario refuses more entities than fill this fraction of its floor with discs of radius
#: ``radius + spawn_margin / 2`` (random packing jams near 0.55; the draws get slow well before)
_PACKING = 0.4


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


@dataclass(eq=False)
class SpawnArea:
    """A region where a scenario draws starts or goals, sampled for the checks at construction.

    :param name: what it is, in messages (``"west zone (robots)"``)
    :param points: (m, 2) sample points covering it [m]
    :param radius: radius of the largest entity drawn there [m]
    :param parameter: the config parameter that shapes it, named when the scenario's own walls fill it
    :param reaches: names of the areas where the goals of the starts drawn here lie (a path must join them)
    """

    name: str
    points: np.ndarray
    radius: float
    parameter: str
    reaches: tuple[str, ...] = ()


def _free_space(obstacles: ObstacleMap, radius: float) -> FreeSpace:
    """The free-space grid of ``obstacles`` for discs of ``radius`` [m], over their bounds plus a free border."""
    x0, y0, x1, y1 = obstacles.bounds()
    cell = max(_FREE_CELL, max(x1 - x0, y1 - y0) / _MAX_FREE_CELLS)
    pad = radius + 2.0 * cell  # a ring of free cells around everything: the outside is one component
    return FreeSpace(obstacles, radius, (x0 - pad, y0 - pad, x1 + pad, y1 + pad), cell)


def _labels(space: FreeSpace, points: np.ndarray) -> np.ndarray:
    """(m,) :meth:`FreeSpace.label` of many points at once."""
    index = np.floor((np.asarray(points, dtype=np.float64) - space.origin) / space.cell).astype(np.int64)
    inside = (index >= 0).all(axis=1) & (index[:, 0] < space.shape[0]) & (index[:, 1] < space.shape[1])
    out = np.full(len(index), space._outside, dtype=np.int64)
    out[inside] = space.labels[index[inside, 0], index[inside, 1]]
    return out


def _label_of(space: FreeSpace, x: float, y: float) -> int:
    """:meth:`FreeSpace.label` of the point ``(x, y)`` [m], in plain floats (it runs once per draw)."""
    u = math.floor((x - space.origin[0]) / space.cell)
    v = math.floor((y - space.origin[1]) / space.cell)
    if u < 0 or v < 0 or u >= space.shape[0] or v >= space.shape[1]:
        return space._outside
    return int(space.labels[u, v])


@numba.njit(cache=True)
def _keeps_clear(point: np.ndarray, radius: float, others: np.ndarray, of: np.ndarray, radii: np.ndarray,
                 margin: float) -> bool:
    """True when a disc of ``radius`` at ``point`` keeps ``margin`` from the discs ``of[k]`` with ``others[k]``."""
    for k in range(others.shape[0]):
        if others[k]:
            dx = of[k, 0] - point[0]
            dy = of[k, 1] - point[1]
            if math.sqrt(dx * dx + dy * dy) - radii[k] - radius < margin:
                return False
    return True


@numba.njit(cache=True)
def _first_clear(
    start: np.ndarray,
    goal: np.ndarray,
    radius: float,
    need: float,
    margin: float,
    placed: np.ndarray,
    position: np.ndarray,
    placed_goals: np.ndarray,
    goals: np.ndarray,
    radii: np.ndarray,
    check_obstacles: bool,
    vertex: np.ndarray,
    next_vertex: np.ndarray,
    polygon_start: np.ndarray,
    circle_center: np.ndarray,
    circle_radius: np.ndarray,
    labels: np.ndarray,
    origin_x: float,
    origin_y: float,
    cell: float,
    outside: int,
) -> int:
    """Index of the first candidate ``(start[m], goal[m])`` that keeps ``need`` from the obstacles with a free-space
    path between them (if ``check_obstacles``), and ``margin`` from the placed starts and goals; -1 if none."""
    for m in range(start.shape[0]):
        sx, sy, gx, gy = start[m, 0], start[m, 1], goal[m, 0], goal[m, 1]
        if check_obstacles:
            if point_clearance(sx, sy, vertex, next_vertex, polygon_start, circle_center, circle_radius) < need:
                continue
            if point_clearance(gx, gy, vertex, next_vertex, polygon_start, circle_center, circle_radius) < need:
                continue
            a = _grid_label(labels, origin_x, origin_y, cell, outside, sx, sy)
            if a < 0 or a != _grid_label(labels, origin_x, origin_y, cell, outside, gx, gy):
                continue
        if _keeps_clear(start[m], radius, placed, position, radii, margin) and _keeps_clear(
            goal[m], radius, placed_goals, goals, radii, margin
        ):
            return m
    return -1


@numba.njit(cache=True)
def _grid_label(labels: np.ndarray, origin_x: float, origin_y: float, cell: float, outside: int, x: float,
                y: float) -> int:
    """:meth:`FreeSpace.label` of ``(x, y)`` from the grid's arrays."""
    u = math.floor((x - origin_x) / cell)
    v = math.floor((y - origin_y) / cell)
    if u < 0 or v < 0 or u >= labels.shape[0] or v >= labels.shape[1]:
        return outside
    return labels[u, v]


def _label_near(space: FreeSpace, point: np.ndarray, reach: int = 3) -> int:
    """Component of ``point``, or of the nearest free cell within ``reach`` cells when its own cell is occupied (an
    entity pressed against a wall); -1 when there is none."""
    label = space.label(point)
    if label >= 0:
        return label
    index = np.floor((np.asarray(point, dtype=np.float64) - space.origin) / space.cell).astype(np.int64)
    best, best_distance = -1, math.inf
    for du in range(-reach, reach + 1):
        for dv in range(-reach, reach + 1):
            u, v = int(index[0]) + du, int(index[1]) + dv
            if 0 <= u < space.shape[0] and 0 <= v < space.shape[1] and space.labels[u, v] >= 0:
                if du * du + dv * dv < best_distance:
                    best, best_distance = int(space.labels[u, v]), du * du + dv * dv
    return best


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
        self._free_spaces: dict[float, FreeSpace] = {}
        if not self.obstacles.empty:
            self.check_spawn_areas()

    def build_obstacles(self) -> tuple[Obstacle, ...]:
        """The obstacles the scenario itself puts in the scene (walls of a corridor...); none by default."""
        return ()

    # ------------------------------------------------------------------ obstacles and spawning
    def spawn_areas(self) -> tuple[SpawnArea, ...]:
        """Where the scenario draws starts and goals, for :meth:`check_spawn_areas`; none by default."""
        return ()

    @property
    def largest_human_radius(self) -> float:
        """The radius of the largest human the config can draw [m] (free-space grids of humans use it)."""
        human = self.config.human
        return float(human.radius_range[1]) if human.randomize_attributes else float(human.radius)

    def free_space(self, radius: float) -> FreeSpace:
        """The :class:`~multicrowdnav.obstacles.FreeSpace` grid of the obstacles for discs of ``radius`` [m], built
        once per radius."""
        spaces = self.__dict__.setdefault("_free_spaces", {})  # scenarios pickled before obstacles lack it
        key = float(radius)
        if key not in spaces:
            spaces[key] = _free_space(self.obstacles, key)
        return spaces[key]

    def _grid_radius(self, world: World, i: int) -> float:
        """The radius of entity ``i``'s free-space grid: its own for a robot, the largest human's for a human."""
        return self.largest_human_radius if world.kind[i] == HUMAN else float(world.radius[i])

    def spawn_check(self, world: World, i: int) -> Callable[[np.ndarray, np.ndarray], bool] | None:
        """None without obstacles; else ``(start, goal) -> bool``: both keep ``radius + spawn_margin`` from every
        obstacle and a path for entity ``i`` joins them on the free-space grid."""
        if self.obstacles.empty:
            return None
        need = float(world.radius[i]) + self.config.spawn_margin
        space = self.free_space(self._grid_radius(world, i))
        arrays = self.obstacles.kernel_arrays()

        def check(start: np.ndarray, goal: np.ndarray) -> bool:
            if point_clearance(start[0], start[1], *arrays) < need or point_clearance(goal[0], goal[1], *arrays) < need:
                return False
            label = _label_of(space, start[0], start[1])
            return label >= 0 and label == _label_of(space, goal[0], goal[1])

        return check

    def goal_check(self, world: World, i: int) -> Callable[[np.ndarray], bool] | None:
        """None without obstacles; else ``goal -> bool``: a new goal of entity ``i`` keeps ``radius +
        spawn_margin`` from every obstacle and a path joins it to where the entity stands."""
        if self.obstacles.empty:
            return None
        need = float(world.radius[i]) + self.config.spawn_margin
        space = self.free_space(self._grid_radius(world, i))
        arrays = self.obstacles.kernel_arrays()
        here = _label_near(space, world.position[i])  # -1 deep inside an obstacle: then clearance only

        def check(goal: np.ndarray) -> bool:
            if point_clearance(goal[0], goal[1], *arrays) < need:
                return False
            return here < 0 or space.label(goal) == here

        return check

    def check_spawn_areas(self) -> None:
        """Refuse obstacles that leave (nearly) no room in a spawn area, or that cut its starts off from their goals.

        :raises ValueError: naming ``obstacles[k]`` (the shape of ``config.obstacles`` to blame) or the scenario's
            parameter, and what is allowed
        """
        areas = {area.name: area for area in self.spawn_areas()}
        margin = self.config.spawn_margin
        n_own = len(self.obstacles) - len(self.config.obstacles)
        for area in areas.values():
            need = area.radius + margin
            free = self.obstacles.clearance(area.points) >= need
            if free.mean() >= _MIN_FREE_FRACTION:
                continue
            own = ObstacleMap(self.obstacles.shapes[:n_own]).clearance(area.points) >= need
            if own.mean() < _MIN_FREE_FRACTION or not self.config.obstacles:
                raise ValueError(
                    f"{area.parameter} leaves no room in the {area.name} of scenario {self.config.scenario!r} for an "
                    f"entity of radius {area.radius:g} m plus spawn_margin={margin:g} m; allowed: a geometry whose "
                    f"free part of it is at least {_MIN_FREE_FRACTION:.0%}"
                )
            covered = [
                int(np.count_nonzero(own & (ObstacleMap([shape]).clearance(area.points) < need)))
                for shape in self.config.obstacles
            ]
            k = int(np.argmax(covered))
            raise ValueError(
                f"obstacles[{k}]={self.config.obstacles[k]!r} covers the {area.name} of scenario "
                f"{self.config.scenario!r}: {1.0 - free.mean():.0%} of it is within radius + spawn_margin = {need:g} m "
                f"of an obstacle; allowed: obstacles that leave at least {_MIN_FREE_FRACTION:.0%} of it free"
            )
        for area in areas.values():
            for name in area.reaches:
                if not self._reachable(self.obstacles, area, areas[name]):
                    raise ValueError(self._cut_message(area, areas[name], n_own))

    def _reachable(self, obstacles: ObstacleMap, area: SpawnArea, target: SpawnArea) -> bool:
        """Whether some free start of ``area`` and some free goal of ``target`` share a free-space component."""
        margin = self.config.spawn_margin
        space = self.free_space(area.radius) if obstacles is self.obstacles else _free_space(obstacles, area.radius)
        labels = []
        for a in (area, target):
            free = obstacles.clearance(a.points) >= a.radius + margin
            found = _labels(space, a.points[free])
            labels.append(set(found[found >= 0].tolist()))
        return bool(labels[0] & labels[1])

    def _cut_message(self, area: SpawnArea, target: SpawnArea, n_own: int) -> str:
        """What to say when no path joins ``area`` to ``target``: the one shape of ``config.obstacles`` whose removal
        opens one, else the obstacles together, else the scenario's parameter."""
        where = f"the {area.name} off from the {target.name} of scenario {self.config.scenario!r}"
        shapes = self.obstacles.shapes
        extra = self.config.obstacles
        for k in range(min(len(extra), 16)):  # one map per candidate: a few shapes at most in practice
            rest = ObstacleMap(shapes[:n_own + k] + shapes[n_own + k + 1:])
            if self._reachable(rest, area, target):
                return (f"obstacles[{k}]={extra[k]!r} cuts {where}: no path for an entity of radius "
                        f"{area.radius:g} m; allowed: obstacles that leave a way between them")
        if extra:
            return (f"obstacles cut {where}: no path for an entity of radius {area.radius:g} m; allowed: "
                    "obstacles that leave a way between them")
        return f"{area.parameter} cuts {where}: no path for an entity of radius {area.radius:g} m"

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
        :raises RuntimeError: with obstacles, when ``_TRIES_WITH_OBSTACLES`` draws all fail (walls bound the room)
        """
        obstacle_check = self.spawn_check(world, i)  # None without obstacles: the draws stay the same
        for attempt in range(10**6 if obstacle_check is None else _TRIES_WITH_OBSTACLES):
            if attempt and attempt % _TRIES_BEFORE_WIDENING == 0:
                spread += _WIDENING_STEP
            drawn = draw(spread)
            if drawn is None:
                continue
            start, goal = drawn
            if obstacle_check is not None and not obstacle_check(start, goal):
                continue
            if self._clear(world, i, start, placed, world.position) and self._clear(
                world, i, goal, placed_goals, world.goal
            ):
                world.position[i] = start
                world.goal[i] = goal
                return
        if obstacle_check is None:
            raise RuntimeError(f"could not place entity {i}")  # unreachable: the spread keeps growing
        what = f"robot {i}" if i < world.n_robots else f"human {i - world.n_robots}"
        raise RuntimeError(
            f"could not place {what} of scenario {self.config.scenario!r} clear of the obstacles and of the others "
            f"in {_TRIES_WITH_OBSTACLES} draws: the scene is too crowded; use fewer robots or humans, a smaller "
            "spawn_margin, or more room (config.geometry, config.obstacles)"
        )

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
        if self.obstacles.empty:
            for i in arrived:
                angle = rng.uniform(0.0, 2.0 * math.pi)
                goal = cfg.circle_radius * np.array([math.cos(angle), math.sin(angle)])
                world.goal[i] = goal + rng.uniform(-cfg.human.goal_noise, cfg.human.goal_noise, size=2)
            return arrived

        def draw() -> np.ndarray:
            angle = rng.uniform(0.0, 2.0 * math.pi)
            goal = cfg.circle_radius * np.array([math.cos(angle), math.sin(angle)])
            return goal + rng.uniform(-cfg.human.goal_noise, cfg.human.goal_noise, size=2)

        return self._new_goals(world, arrived, draw)

    def _new_goals(self, world: World, arrived: np.ndarray, draw: Callable[[], np.ndarray]) -> np.ndarray:
        """With obstacles: give each arrived human the first of ``_GOAL_TRIES`` draws that :meth:`goal_check`
        accepts; a human whose draws all fail keeps its goal and tries again next step.

        :return: indices of the humans that got a new goal
        """
        changed = []
        for i in arrived.tolist():
            check = self.goal_check(world, i)
            for _ in range(_GOAL_TRIES):
                goal = draw()
                if check is None or check(goal):
                    world.goal[i] = goal
                    changed.append(i)
                    break
        return np.array(changed, dtype=np.int64)

    def spawn_areas(self) -> tuple[SpawnArea, ...]:
        """The robots' square and the humans' circle (with its noise band)."""
        cfg = self.config
        side = np.linspace(-cfg.robot_area, cfg.robot_area, 41)
        square = np.stack(np.meshgrid(side, side), axis=-1).reshape(-1, 2)
        areas = [SpawnArea("robot area [-robot_area, robot_area]^2", square, cfg.robot.radius, "robot_area")]
        if cfg.n_humans:
            angle = np.linspace(0.0, 2.0 * math.pi, 180, endpoint=False)
            circle = cfg.circle_radius * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
            noise = np.linspace(-cfg.spawn_noise, cfg.spawn_noise, 5)
            offsets = np.stack(np.meshgrid(noise, noise), axis=-1).reshape(-1, 2)
            ring = (circle[:, None, :] + offsets[None]).reshape(-1, 2)
            areas.append(SpawnArea("human circle (circle_radius, spawn_noise)", ring, self.largest_human_radius,
                                   "circle_radius"))
        return tuple(areas)


@register_scenario("multi_robot")
class MultiRobot(CircleCrossing):
    """Robots only: random starts and goals in the square, no humans."""


@dataclass(frozen=True)
class Zone:
    """An axis-aligned rectangle where a :class:`ZoneScenario` draws starts or goals.

    When a crowded scene needs room, the zone grows along ``grow`` by the spread of the rejection sampling (up to
    ``max_grow``), as the circle's spawn noise does in :class:`CircleCrossing`.

    :param low: (x, y) lower corner [m]
    :param high: (x, y) upper corner [m]
    :param grow: (dx, dy) unit direction it grows in (towards the inside of the scene)
    :param max_grow: how far it may grow [m] (inf: without bound)
    """

    low: tuple[float, float]
    high: tuple[float, float]
    grow: tuple[float, float] = (0.0, 0.0)
    max_grow: float = 0.0

    def bounds(self, inset: float = 0.0, spread: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Corners (low, high) [m] after growing by ``spread`` and moving every side in by ``inset`` [m] (a side
        with no room left collapses onto the middle)."""
        step = np.array(self.grow) * min(spread, self.max_grow)
        low = np.array(self.low) + np.minimum(step, 0.0) + inset
        high = np.array(self.high) + np.maximum(step, 0.0) - inset
        middle = 0.5 * (low + high)
        return np.minimum(low, middle), np.maximum(high, middle)

    def sample(self, rng: np.random.Generator, inset: float = 0.0, spread: float = 0.0) -> np.ndarray:
        """A uniform point of :meth:`bounds` [m], shape (2,) (plain floats: it runs once per draw)."""
        step = min(spread, self.max_grow)
        out = np.empty(2)
        u = rng.random(2)
        for k in range(2):
            low = self.low[k] + min(self.grow[k] * step, 0.0) + inset
            high = self.high[k] + max(self.grow[k] * step, 0.0) - inset
            if low > high:
                low = high = 0.5 * (low + high)
            out[k] = low + (high - low) * u[k]
        return out

    def grid(self, inset: float = 0.0, n: int = 24) -> np.ndarray:
        """(n * n, 2) cell centres of an ``n`` x ``n`` grid over :meth:`bounds` [m] (for the checks)."""
        low, high = self.bounds(inset)
        axes = [low[k] + (np.arange(n) + 0.5) / n * (high[k] - low[k]) for k in range(2)]
        return np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 2)

    def distance(self, point: np.ndarray) -> float:
        """Distance from ``point`` to the rectangle [m] (0 inside)."""
        gap = np.maximum(np.maximum(np.array(self.low) - point, point - np.array(self.high)), 0.0)
        return float(np.hypot(gap[0], gap[1]))


class ZoneScenario(CircleCrossing):
    """A scenario whose starts and goals are drawn in named zones, along routes.

    A robot or human draws one of its routes, a ``(start zone, goal zone)`` pair (uniformly), then a uniform point
    in each zone, clear of the placed entities (and of the obstacles, with a path between them). A human at its goal
    gets a new one in one of :meth:`next_zones` of the zone it is in; a robot respawns along a new route. Subclasses
    give :meth:`zones`, :attr:`robot_routes`, :attr:`human_routes`, :meth:`next_zones`, their walls
    (:meth:`~Scenario.build_obstacles`) and :meth:`check_geometry`. ``robot_area``, ``robot_min_travel``,
    ``circle_radius``, ``spawn_noise`` and ``human.goal_noise`` do not apply.

    :param config: environment configuration
    """

    #: draw starts and goals ``radius + spawn_margin`` inside the zone's sides (zones bounded by walls)
    inset_zones = True
    #: routes as (start zone, goal zone) names
    robot_routes: tuple[tuple[str, str], ...] = ()
    human_routes: tuple[tuple[str, str], ...] = ()
    #: what the scene is called in messages
    place_name = "scene"

    def __init__(self, config: MultiCrowdNavConfig) -> None:
        self.config = config
        self.check_geometry()
        #: the named zones (:meth:`zones`)
        self.zone = self.zones()
        # the zones as arrays, for the batched draws: corners, growth, and the routes as zone indices
        names = list(self.zone)
        self._zone_low = np.array([self.zone[n].low for n in names], dtype=np.float64)
        self._zone_high = np.array([self.zone[n].high for n in names], dtype=np.float64)
        self._zone_grow = np.array([self.zone[n].grow for n in names], dtype=np.float64)
        self._zone_max_grow = np.array([self.zone[n].max_grow for n in names], dtype=np.float64)
        self._routes = {
            kind: np.array([[names.index(a), names.index(b)] for a, b in routes], dtype=np.int64).reshape(-1, 2)
            for kind, routes in ((ROBOT, self.robot_routes), (HUMAN, self.human_routes))
        }
        super().__init__(config)

    @abstractmethod
    def zones(self) -> dict[str, Zone]:
        """The zones, by name."""

    @abstractmethod
    def next_zones(self, zone: str) -> tuple[str, ...]:
        """The zones a human arriving at a goal in ``zone`` heads to next (one drawn uniformly)."""

    def floor_area(self) -> float:
        """Area inside the walls [m^2], for the check that the entities fit (:meth:`_check_capacity`, which only
        scenarios with walls call); unbounded without walls."""
        return math.inf

    def check_geometry(self) -> None:
        """Raise ``ValueError`` naming the geometry parameter that leaves no room for the entities."""

    # ------------------------------------------------------------------ checks
    @property
    def _largest_radius(self) -> float:
        """The largest entity radius of the scene [m]."""
        radius = self.config.robot.radius
        return max(radius, self.largest_human_radius) if self.config.n_humans else radius

    def _require(self, name: str, value: float, low: float, why: str) -> None:
        """Raise ``ValueError`` unless ``geometry.<name> = value`` is above ``low`` [m]."""
        if value > low:
            return
        raise ValueError(f"geometry.{name}={value!r} is too small for scenario {self.config.scenario!r}: {why}; "
                         f"allowed: > {low:.4g} m")

    def _require_fit(self, name: str, limit_text: str, limit: float, why: str) -> None:
        """Raise ``ValueError`` unless ``geometry.zone_depth`` is at most ``limit`` [m] (``limit_text`` names it)."""
        depth = self.config.geometry.zone_depth
        if depth <= limit:
            return
        value = getattr(self.config.geometry, name)
        raise ValueError(f"geometry.zone_depth={depth!r} does not fit in geometry.{name}={value!r} of scenario "
                         f"{self.config.scenario!r}: {why}; allowed: zone_depth <= {limit_text} = {limit:.4g} m "
                         f"(or a larger {name})")

    def _check_capacity(self) -> None:
        """Refuse more entities than fill ``_PACKING`` of the floor (a scene that full would spawn forever)."""
        cfg = self.config
        disc = math.pi * (self._largest_radius + 0.5 * cfg.spawn_margin) ** 2
        capacity = int(_PACKING * self.floor_area() / disc)
        if cfg.n_entities > capacity:
            name = "n_humans" if cfg.n_humans else "n_robots"
            raise ValueError(
                f"{name}={getattr(cfg, name)} is too many for the {self.place_name} of scenario {cfg.scenario!r} "
                f"({cfg.n_robots} robots and {cfg.n_humans} humans on {self.floor_area():.3g} m^2 inside the walls); "
                f"allowed: n_robots + n_humans <= {capacity} with radius {self._largest_radius:g} m and spawn_margin "
                f"{cfg.spawn_margin:g} m, or a larger geometry"
            )

    def _inset(self, radius: float) -> float:
        return radius + self.config.spawn_margin if self.inset_zones else 0.0

    def spawn_areas(self) -> tuple[SpawnArea, ...]:
        """Each zone of a route, once for the robots and once for the humans (with the largest human radius)."""
        areas = []
        kinds = [("robots", self.robot_routes, self.config.robot.radius)]
        if self.config.n_humans:
            kinds.append(("humans", self.human_routes, self.largest_human_radius))
        for who, routes, radius in kinds:
            for name in dict.fromkeys(zone for route in routes for zone in route):
                reaches = tuple(dict.fromkeys(f"{b} zone ({who})" for a, b in routes if a == name))
                areas.append(SpawnArea(f"{name} zone ({who})", self.zone[name].grid(self._inset(radius)), radius,
                                       "geometry.zone_depth", reaches))
        return tuple(areas)

    # ------------------------------------------------------------------ spawning
    def _zone_bounds(self, zones: np.ndarray, inset: float, spread: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`Zone.bounds` of the zones of indices ``zones`` (m,): corners (m, 2), (m, 2) [m]."""
        step = self._zone_grow[zones] * np.minimum(spread, self._zone_max_grow[zones])[:, None]
        low = self._zone_low[zones] + np.minimum(step, 0.0) + inset
        high = self._zone_high[zones] + np.maximum(step, 0.0) - inset
        middle = 0.5 * (low + high)
        return np.minimum(low, middle), np.maximum(high, middle)

    def _route_bounds(self, kind: int, inset: float, spread: float) -> tuple[np.ndarray, ...]:
        """``(start low, start size, goal low, goal size)``, each (n_routes, 2) [m]: the zones of the routes of
        ``kind``, cached (the first batch at spread 0 mostly succeeds: the same few keys come back)."""
        cache = self.__dict__.setdefault("_route_bounds_cache", {})
        key = (kind, inset, spread)
        if key not in cache:
            if len(cache) > 256:  # random human radii: one key per human
                cache.clear()
            routes = self._routes[kind]
            start_low, start_high = self._zone_bounds(routes[:, 0], inset, spread)
            goal_low, goal_high = self._zone_bounds(routes[:, 1], inset, spread)
            cache[key] = (start_low, start_high - start_low, goal_low, goal_high - goal_low)
        return cache[key]

    def _place_on_route(self, world: World, i: int, rng: np.random.Generator, placed: np.ndarray) -> None:
        """Entity ``i`` along a random route of its kind: its start clear of every placed start, its goal of the
        placed goals of its own kind (as in :class:`CircleCrossing`: robots' goals of robots', humans' of humans').

        Candidates are drawn ``_BATCH`` at a time and tested in one compiled call, the first that passes wins; the
        zones grow by ``_WIDENING_STEP`` after each batch.

        :raises RuntimeError: when ``_TRIES_WITH_OBSTACLES`` candidates all fail (a scene too crowded)
        """
        cfg = self.config
        radius = float(world.radius[i])
        inset = self._inset(radius)
        routes = self._routes[int(world.kind[i])]
        placed_goals = placed & (world.kind == world.kind[i])
        if self.obstacles.empty:
            arrays = ObstacleMap().kernel_arrays()
            labels, origin, cell, outside = np.zeros((1, 1), dtype=np.int64), (0.0, 0.0), 1.0, 0
        else:
            arrays = self.obstacles.kernel_arrays()
            space = self.free_space(self._grid_radius(world, i))
            labels, origin, cell, outside = space.labels, space.origin, space.cell, space._outside
        spread = 0.0
        n_batches = (10**6 if self.obstacles.empty else _TRIES_WITH_OBSTACLES) // _BATCH
        for _ in range(n_batches):
            k = rng.integers(len(routes), size=_BATCH)
            u = rng.random((_BATCH, 4))
            start_low, start_size, goal_low, goal_size = self._route_bounds(int(world.kind[i]), inset, spread)
            start = start_low[k] + start_size[k] * u[:, :2]
            goal = goal_low[k] + goal_size[k] * u[:, 2:]
            m = _first_clear(
                start, goal, radius, radius + cfg.spawn_margin, cfg.spawn_margin, placed, world.position,
                placed_goals, world.goal, world.radius, not self.obstacles.empty, *arrays,
                labels, float(origin[0]), float(origin[1]), float(cell), int(outside),
            )
            if m >= 0:
                world.position[i] = start[m]
                world.goal[i] = goal[m]
                return
            spread += _WIDENING_STEP
        what = f"robot {i}" if i < world.n_robots else f"human {i - world.n_robots}"
        raise RuntimeError(
            f"could not place {what} of scenario {cfg.scenario!r} clear of the obstacles and of the others in "
            f"{n_batches * _BATCH} draws: the scene is too crowded; use fewer robots or humans, a smaller "
            "spawn_margin, or more room (config.geometry, config.obstacles)"
        )

    def _place_robot(self, world: World, j: int, rng: np.random.Generator, placed: np.ndarray) -> None:
        self._place_on_route(world, j, rng, placed)

    def _place_human(self, world: World, i: int, rng: np.random.Generator, placed: np.ndarray) -> None:
        self._place_on_route(world, i, rng, placed)

    def _zone_of(self, point: np.ndarray) -> str:
        """The humans' zone nearest to ``point`` (the one holding it, if any)."""
        names = dict.fromkeys(zone for route in self.human_routes for zone in route)
        return min(names, key=lambda name: self.zone[name].distance(point))

    def update_human_goals(self, world: World, rng: np.random.Generator) -> np.ndarray:
        """Humans at their goal get a new one in a zone :meth:`next_zones` names for the zone they reached.

        :return: indices of the humans (entity indices) that got a new goal
        """
        arrived = _arrived(world.position, world.goal, world.radius, world.n_robots, self._goal_tolerance)
        changed = []
        for i in arrived.tolist():
            options = self.next_zones(self._zone_of(world.goal[i]))
            inset = self._inset(float(world.radius[i]))

            def draw(options: tuple[str, ...] = options, inset: float = inset) -> np.ndarray:
                return self.zone[options[rng.integers(len(options))]].sample(rng, inset)

            changed.extend(self._new_goals(world, np.array([i]), draw).tolist())
        return np.array(changed, dtype=np.int64)


def _walls_around(length: float, width: float, thickness: float) -> tuple[Obstacle, ...]:
    """Four walls of ``thickness`` [m] outside the rectangle ``[-length/2, length/2] x [-width/2, width/2]`` [m]: the
    long ones run past the corners, the end caps fit between them."""
    t = thickness
    return (
        box((0.0, -0.5 * (width + t)), (length + 2.0 * t, t)),
        box((0.0, 0.5 * (width + t)), (length + 2.0 * t, t)),
        box((-0.5 * (length + t), 0.0), (t, width)),
        box((0.5 * (length + t), 0.0), (t, width)),
    )


class _EndToEnd(ZoneScenario):
    """A :class:`ZoneScenario` along x with a zone at either end, ``geometry.zone_depth`` deep: every route runs from
    one end to the other, and a human at its goal heads back to the other end.

    :param config: environment configuration
    """

    robot_routes = human_routes = (("west", "east"), ("east", "west"))

    def _end_zones(self, x: float, y: float, grow: float) -> dict[str, Zone]:
        """The end zones of the place ``[-x, x] x [-y, y]`` [m], growing inwards by up to ``grow`` [m]."""
        d = self.config.geometry.zone_depth
        return {
            "west": Zone((-x, -y), (-x + d, y), (1.0, 0.0), grow),
            "east": Zone((x - d, -y), (x, y), (-1.0, 0.0), grow),
        }

    def next_zones(self, zone: str) -> tuple[str, ...]:
        return ("east",) if zone == "west" else ("west",)


@register_scenario("corridor")
class Corridor(_EndToEnd):
    """Two groups crossing in a hallway: a closed corridor along x, ``geometry.corridor_length`` by
    ``geometry.corridor_width`` inside its walls, centred on the origin.

    Robots and humans start in the zone at one end (``geometry.zone_depth`` deep, either end at random) and aim at
    the zone at the other end; a human at its goal heads back to the other end, a respawned robot draws a new end.

    :param config: environment configuration
    """

    place_name = "corridor"

    def zones(self) -> dict[str, Zone]:
        g = self.config.geometry
        # a crowded end may fill the whole corridor
        return self._end_zones(0.5 * g.corridor_length, 0.5 * g.corridor_width, g.corridor_length - g.zone_depth)

    def build_obstacles(self) -> tuple[Obstacle, ...]:
        g = self.config.geometry
        return _walls_around(g.corridor_length, g.corridor_width, g.wall_thickness)

    def floor_area(self) -> float:
        g = self.config.geometry
        return g.corridor_length * g.corridor_width

    def check_geometry(self) -> None:
        g = self.config.geometry
        need = 2.0 * (self._largest_radius + self.config.spawn_margin)
        self._require("corridor_width", g.corridor_width, need, "an entity and its spawn_margin must fit across")
        self._require("zone_depth", g.zone_depth, need, "an entity and its spawn_margin must fit in an end zone")
        self._require_fit("corridor_length", "corridor_length / 2", 0.5 * g.corridor_length,
                          "the two end zones must fit along the corridor")
        self._check_capacity()


@register_scenario("doorway")
class Doorway(_EndToEnd):
    """A wall with one door, traffic both ways: a closed room of ``geometry.room_length`` (along x) by
    ``geometry.room_width`` inside its walls, centred on the origin and cut in two halves by a wall across x = 0
    with a door of ``geometry.door_width`` in its middle.

    Robots and humans start in the zone at the far side of one half (``geometry.zone_depth`` deep, either half at
    random) and aim at the zone at the far side of the other half, so every route goes through the door; a human
    at its goal heads back to the other side, a respawned robot draws a new side.

    :param config: environment configuration
    """

    place_name = "room"

    def zones(self) -> dict[str, Zone]:
        g = self.config.geometry
        x = 0.5 * g.room_length
        return self._end_zones(x, 0.5 * g.room_width, x - 0.5 * g.wall_thickness - g.zone_depth)  # to the middle wall

    def build_obstacles(self) -> tuple[Obstacle, ...]:
        g = self.config.geometry
        t, y, door = g.wall_thickness, 0.5 * g.room_width, 0.5 * g.door_width
        side = y - door  # length of the wall on either side of the door
        return _walls_around(g.room_length, g.room_width, t) + (
            box((0.0, -0.5 * (y + door)), (t, side)),
            box((0.0, 0.5 * (y + door)), (t, side)),
        )

    def floor_area(self) -> float:
        g = self.config.geometry
        return (g.room_length - g.wall_thickness) * g.room_width

    def check_geometry(self) -> None:
        g = self.config.geometry
        need = 2.0 * (self._largest_radius + self.config.spawn_margin)
        self._require("room_width", g.room_width, need, "an entity and its spawn_margin must fit across")
        self._require("zone_depth", g.zone_depth, need, "an entity and its spawn_margin must fit in a zone")
        self._require_fit("room_length", "(room_length - wall_thickness) / 2", 0.5 * (g.room_length - g.wall_thickness),
                          "a zone must fit in each half of the room, beside the middle wall")
        # more than one free-space cell (0.1 m) beside the largest entity: a row of free cells runs through the door
        self._require("door_width", g.door_width, 2.0 * self._largest_radius + _FREE_CELL,
                      "the largest entity must fit through the door")
        if g.door_width >= g.room_width:
            raise ValueError(f"geometry.door_width={g.door_width!r} is too large for scenario 'doorway': the door "
                             f"must be narrower than the room; allowed: < room_width={g.room_width!r}")
        self._check_capacity()


@register_scenario("intersection")
class Intersection(ZoneScenario):
    """A cross of two corridors, traffic along both: corridors of ``geometry.corridor_length`` (end to end) by
    ``geometry.corridor_width``, one along x and one along y, crossing at the origin, with closed ends.

    Robots and humans start in the zone at the end of one arm (``geometry.zone_depth`` deep, ``east``, ``north``,
    ``west`` or ``south`` at random) and aim at the end of another arm (one of the three others at random: straight
    on, or turning); a human at its goal heads to one of the three other arms, a respawned robot draws a new route.

    :param config: environment configuration
    """

    robot_routes = human_routes = tuple(
        (a, b) for a in ("east", "north", "west", "south") for b in ("east", "north", "west", "south") if a != b
    )
    place_name = "intersection"

    def zones(self) -> dict[str, Zone]:
        g = self.config.geometry
        x, y, d = 0.5 * g.corridor_length, 0.5 * g.corridor_width, g.zone_depth
        grow = x - y - d  # up to the square where the corridors cross
        return {
            "east": Zone((x - d, -y), (x, y), (-1.0, 0.0), grow),
            "north": Zone((-y, x - d), (y, x), (0.0, -1.0), grow),
            "west": Zone((-x, -y), (-x + d, y), (1.0, 0.0), grow),
            "south": Zone((-y, -x), (y, -x + d), (0.0, 1.0), grow),
        }

    def next_zones(self, zone: str) -> tuple[str, ...]:
        return tuple(name for name in ("east", "north", "west", "south") if name != zone)

    def build_obstacles(self) -> tuple[Obstacle, ...]:
        g = self.config.geometry
        t, x, y = g.wall_thickness, 0.5 * g.corridor_length, 0.5 * g.corridor_width
        block = x + t - y  # a solid corner block fills each quadrant outside the corridors, walls included
        centre = 0.5 * (x + t + y)
        corners = tuple(box((sx * centre, sy * centre), (block, block)) for sx in (1.0, -1.0) for sy in (1.0, -1.0))
        caps = (
            box((x + 0.5 * t, 0.0), (t, 2.0 * y)),
            box((-x - 0.5 * t, 0.0), (t, 2.0 * y)),
            box((0.0, x + 0.5 * t), (2.0 * y, t)),
            box((0.0, -x - 0.5 * t), (2.0 * y, t)),
        )
        return corners + caps

    def floor_area(self) -> float:
        g = self.config.geometry
        return 2.0 * g.corridor_length * g.corridor_width - g.corridor_width**2

    def check_geometry(self) -> None:
        g = self.config.geometry
        need = 2.0 * (self._largest_radius + self.config.spawn_margin)
        self._require("corridor_width", g.corridor_width, need, "an entity and its spawn_margin must fit across")
        self._require("zone_depth", g.zone_depth, need, "an entity and its spawn_margin must fit in an arm's zone")
        self._require_fit("corridor_length", "(corridor_length - corridor_width) / 2",
                          0.5 * (g.corridor_length - g.corridor_width),
                          "each arm must hold a zone beyond the square where the corridors cross")
        self._check_capacity()


@register_scenario("square_crossing")
class SquareCrossing(ZoneScenario):
    """CrowdNav's square crossing, no walls: a square of side ``geometry.square_width`` centred on the origin.

    As in CrowdNav, a human starts at a uniform point of the west or the east half of the square (either at
    random) and aims at a uniform point of the other half; at its goal it heads back to the other half. Robots
    cross the humans' flow: from a uniform point of the south or the north half to one of the other half (CrowdNav's
    robot goes from (0, -4) to (0, 4)). A crowded half grows outwards.

    :param config: environment configuration
    """

    inset_zones = False
    robot_routes = (("south", "north"), ("north", "south"))
    human_routes = (("west", "east"), ("east", "west"))
    place_name = "square"

    def zones(self) -> dict[str, Zone]:
        h = 0.5 * self.config.geometry.square_width
        return {
            "west": Zone((-h, -h), (0.0, h), (-1.0, 0.0), math.inf),
            "east": Zone((0.0, -h), (h, h), (1.0, 0.0), math.inf),
            "south": Zone((-h, -h), (h, 0.0), (0.0, -1.0), math.inf),
            "north": Zone((-h, 0.0), (h, h), (0.0, 1.0), math.inf),
        }

    def next_zones(self, zone: str) -> tuple[str, ...]:
        return ("east",) if zone == "west" else ("west",)

    def spawn_areas(self) -> tuple[SpawnArea, ...]:
        return tuple(SpawnArea(area.name, area.points, area.radius, "geometry.square_width", area.reaches)
                     for area in super().spawn_areas())


def make_scenario(config: MultiCrowdNavConfig) -> Scenario:
    """The scenario named by ``config.scenario``."""
    return SCENARIO_CLASSES[config.scenario](config)
