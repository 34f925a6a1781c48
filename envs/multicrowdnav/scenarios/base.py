"""The base of every scenario: :class:`Scenario`, its geometry (:class:`ScenarioGeometry`), and spawning with obstacles.

A scenario is a :class:`Scenario` subclass registered under the name configs use (``scenario=...``), as
MPE's and VMAS's ``BaseScenario``: it spawns the world (:meth:`Scenario.reset_world`), respawns a robot
(:meth:`Scenario.respawn_robot`), gives humans new goals (:meth:`Scenario.update_human_goals`), and rewards
and terminates the robots (:meth:`Scenario.reward_batch`, :meth:`Scenario.new_status`; the paper's reward
by default, from the kernels of :mod:`multicrowdnav.scenarios.reward`).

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
from typing import Any, ClassVar

import numba
import numpy as np

from ..obstacles import FreeSpace, Obstacle, ObstacleMap, point_clearance
from ..schema import validate_fields
from ..world import ACTIVE, COLLIDED, HUMAN, REACHED_GOAL, World, WorldBatch
from .reward import RewardTerms, any_arrived, reward_kernel

#: rejection-sampling tries per entity before the spawn region is widened
TRIES_BEFORE_WIDENING = 200
#: how much the spawn noise (or robot area) grows each time it is widened [m]
WIDENING_STEP = 0.5
#: with obstacles, tries per entity before giving up (walls bound the widening: a full scene must end)
TRIES_WITH_OBSTACLES = 20_000
#: with obstacles, draws of a new human goal before the human keeps its goal until the next step
GOAL_TRIES = 100
#: a spawn area with a smaller free fraction than this (at radius + spawn_margin) is refused at construction
_MIN_FREE_FRACTION = 0.05
#: zone scenarios draw their candidate starts and goals this many at a time
SPAWN_BATCH = 64
#: free-space grid: cell size [m], and the most cells along an axis (larger scenes get coarser cells)
FREE_CELL = 0.1
_MAX_FREE_CELLS = 600
#: a zone scenario refuses more entities than fill this fraction of its floor with discs of radius
#: ``radius + spawn_margin / 2`` (random packing jams near 0.55; the draws get slow well before)
PACKING = 0.4

#: The config a scenario is built from: a :class:`~multicrowdnav.config.MultiCrowdNavConfig`. Named here rather
#: than imported, even for typing: :mod:`multicrowdnav.config` builds its
#: :class:`~multicrowdnav.config.GeometryConfig` from the scenarios' geometry classes, so it imports them, and the
#: package's modules import each other without cycles (``tests/test_imports.py``).
ScenarioConfig = Any


@dataclass(frozen=True, kw_only=True)
class ScenarioGeometry:
    """The fields of ``config.geometry`` a scenario reads [m]: none here; a scenario with sizes of its own declares
    them in a subclass, in its own module, and names it as its :attr:`Scenario.geometry_class`.

    :class:`~multicrowdnav.config.GeometryConfig` (the config's ``geometry``) inherits from every scenario's
    geometry class, so each field is declared once, in the scenario that reads it, with its default and its range
    (the field helpers of :mod:`multicrowdnav.schema`); the checks run when a config is built and name
    ``geometry.<field>``.
    """

    def __post_init__(self) -> None:
        validate_fields(self, "geometry.")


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
    cell = max(FREE_CELL, max(x1 - x0, y1 - y0) / _MAX_FREE_CELLS)
    pad = radius + 2.0 * cell  # a ring of free cells around everything: the outside is one component
    return FreeSpace(obstacles, radius, (x0 - pad, y0 - pad, x1 + pad, y1 + pad), cell)


# The grid cell of a point, and its component label, are looked up here only: :func:`_cell_index` (arrays of points),
# :func:`_grid_label` (one point, from the grid's arrays, also inside the compiled spawning loop) and what is built
# on them.


def _outside_label(space: FreeSpace) -> int:
    """The label :meth:`FreeSpace.label` gives a point outside the grid (the component of its free border)."""
    return int(space._outside)


def _cell_index(space: FreeSpace, points: np.ndarray) -> np.ndarray:
    """(m, 2) int64 grid cells ``(u, v)`` of the points ``(m, 2)`` [m] (outside the grid where out of its shape)."""
    return np.floor((np.asarray(points, dtype=np.float64) - space.origin) / space.cell).astype(np.int64)


def _labels(space: FreeSpace, points: np.ndarray) -> np.ndarray:
    """(m,) :meth:`FreeSpace.label` of many points at once."""
    index = _cell_index(space, points)
    inside = (index >= 0).all(axis=1) & (index[:, 0] < space.shape[0]) & (index[:, 1] < space.shape[1])
    out = np.full(len(index), _outside_label(space), dtype=np.int64)
    out[inside] = space.labels[index[inside, 0], index[inside, 1]]
    return out


def _label_of(space: FreeSpace, x: float, y: float) -> int:
    """:meth:`FreeSpace.label` of the point ``(x, y)`` [m] (it runs once per draw)."""
    return int(_grid_label(space.labels, float(space.origin[0]), float(space.origin[1]), space.cell,
                           _outside_label(space), float(x), float(y)))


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
def first_clear(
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
    index = _cell_index(space, np.asarray(point)[None])[0]
    best, best_distance = -1, math.inf
    for du in range(-reach, reach + 1):
        for dv in range(-reach, reach + 1):
            u, v = int(index[0]) + du, int(index[1]) + dv
            if 0 <= u < space.shape[0] and 0 <= v < space.shape[1] and space.labels[u, v] >= 0:
                if du * du + dv * dv < best_distance:
                    best, best_distance = int(space.labels[u, v]), du * du + dv * dv
    return best


class Scenario(ABC):
    """How a world is spawned, rewarded and terminated (subclass it and register it with
    :func:`~multicrowdnav.registry.register_scenario`).

    The engine calls the hooks per copy, on events only (a reset, a robot that finished in ``respawn`` mode, a
    human at its goal), and the reward once over every copy. Draw only from the ``rng`` passed in: it is the
    copy's own stream, which keeps episodes reproducible from the seed.

    :param config: environment configuration
    """

    #: the fields of ``config.geometry`` the scenario reads (a :class:`ScenarioGeometry` subclass declared in its
    #: module, which :class:`~multicrowdnav.config.GeometryConfig` inherits from)
    geometry_class: ClassVar[type[ScenarioGeometry]] = ScenarioGeometry

    def __init__(self, config: ScenarioConfig) -> None:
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
        """Draw attributes, starts and goals of every entity; zero velocities, step count and robot odometry.

        The engine calls it on every reset of a copy, with the copy's own stream.

        :param world: the copy's world, written in place (entities ``0 .. n_robots - 1`` are the robots)
        :param rng: the copy's random stream: draw from it only

        Examples:
            >>> import numpy as np
            >>> from multicrowdnav import MultiCrowdNavEnv
            >>> env = MultiCrowdNavEnv("R2H3")
            >>> _ = env.reset(seed=0)
            >>> env.scenario.reset_world(env.world, np.random.default_rng(0))
            >>> env.world.position.shape  # 2 robots, then 3 humans
            (5, 2)
        """

    @abstractmethod
    def respawn_robot(self, world: World, j: int, rng: np.random.Generator) -> None:
        """Give robot ``j`` a new start and goal (``respawn`` mode), clear of every other entity.

        :param world: the copy's world, written in place
        :param j: the robot's entity index
        :param rng: the copy's random stream: draw from it only

        Examples:
            >>> import numpy as np
            >>> from multicrowdnav import MultiCrowdNavEnv
            >>> env = MultiCrowdNavEnv("R2H3", mode="respawn")
            >>> _ = env.reset(seed=0)
            >>> others = env.world.position[[0, 2, 3, 4]].copy()
            >>> env.scenario.respawn_robot(env.world, 1, np.random.default_rng(1))
            >>> bool((env.world.position[[0, 2, 3, 4]] == others).all())  # robot 1 only: the others stay
            True
        """

    def update_human_goals(self, world: World, rng: np.random.Generator) -> np.ndarray:
        """Give new goals to the humans that reached theirs (called for copies where
        :meth:`copies_with_arrivals` is True); by default they keep them.

        :return: indices of the humans (entity indices) that got a new goal
        """
        return np.zeros(0, dtype=np.int64)

    def _placement_error(self, world: World, i: int, draws: int) -> RuntimeError:
        """The error of entity ``i`` that found no start and goal clear of the obstacles and of the others in
        ``draws`` draws (a scene too crowded): what the spawning of every scenario with obstacles raises."""
        what = f"robot {i}" if i < world.n_robots else f"human {i - world.n_robots}"
        return RuntimeError(
            f"could not place {what} of scenario {self.config.scenario!r} clear of the obstacles and of the others "
            f"in {draws} draws: the scene is too crowded; use fewer robots or humans, a smaller spawn_margin, or "
            "more room (config.geometry, config.obstacles)"
        )

    def copies_with_arrivals(self, batch: WorldBatch) -> np.ndarray:
        """(n_copies,) bool: the copies in which :meth:`update_human_goals` has a human to give a new goal."""
        return any_arrived(batch.position, batch.goal, batch.radius, batch.n_robots, self._goal_tolerance)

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

        The engine calls :meth:`reward_batch` over every copy at once; override both (or :meth:`_reward_terms`) for
        another reward.

        :param world: state after the step
        :param prev_goal_distance: (n_robots,) distance to the goal before the step [m]
        :param predictions: (n, K, 2) constant-velocity predictions from the state after the step [m]
        :param sees: (n, n) visibility after the step; the prediction penalty only uses what a robot sees
        :return: the terms, each of shape (n_robots,)

        Examples:
            >>> import numpy as np
            >>> from multicrowdnav import MultiCrowdNavEnv
            >>> env = MultiCrowdNavEnv("R5H20")
            >>> observations, infos = env.reset(seed=3)
            >>> world = env.world
            >>> distance = np.hypot(*(world.goal[:2] - world.position[:2]).T)  # no progress: no potential term
            >>> sees = np.ones((world.n_entities, world.n_entities), dtype=bool)
            >>> terms = env.scenario.reward(world, distance, world.predict(env.config.n_predictions), sees)
            >>> terms.reward.shape, env.scenario.new_status(terms).tolist()  # every robot still active
            ((5,), [0, 0, 0, 0, 0])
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
        # plain tuples in the orders of RewardScene, RewardParams and RewardGeometry
        reward_kernel(
            n_robots, (position, radius, goal, kind, predictions, sees, weights),
            (rcfg.collision_penalty, rcfg.potential_factor, rcfg.discomfort_dist, rcfg.discomfort_factor,
             rcfg.prediction_penalty, rcfg.goal_reward),
            prev_goal_distance, (min_distance, nearest, min_human_distance, goal_distance, pred_penalty, in_human_path),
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
            if rcfg.obstacle_discomfort_dist > 0.0:
                # the wall term: the humans' discomfort term with the obstacles' own distance (not on a collision)
                near = ~collided & (min_obstacle_distance < rcfg.obstacle_discomfort_dist)
                reward = np.where(
                    near,
                    reward + (min_obstacle_distance - rcfg.obstacle_discomfort_dist) * rcfg.obstacle_discomfort_factor,
                    reward,
                )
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


# the old private names, kept for code that still imports them
_first_clear = first_clear
_BATCH = SPAWN_BATCH
_FREE_CELL = FREE_CELL
_PACKING = PACKING
_TRIES_WITH_OBSTACLES = TRIES_WITH_OBSTACLES
_WIDENING_STEP = WIDENING_STEP
_GOAL_TRIES = GOAL_TRIES
_TRIES_BEFORE_WIDENING = TRIES_BEFORE_WIDENING
