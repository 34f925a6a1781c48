"""The paper's scenario, ``circle_crossing``, and ``multi_robot``, the same with robots only.

Humans start on a circle of ``circle_radius`` (with ``spawn_noise``) and walk to the antipode, getting a new goal on
the circle when they arrive; robots start and aim at random points of the square ``[-robot_area, robot_area]^2``,
``robot_min_travel`` apart. These scenarios read top-level config fields only (no ``config.geometry``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..registry import register_scenario
from ..world import ACTIVE, HUMAN, World
from .base import (
    GOAL_TRIES,
    TRIES_BEFORE_WIDENING,
    TRIES_WITH_OBSTACLES,
    WIDENING_STEP,
    Scenario,
    SpawnArea,
)
from .reward import arrivals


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
        :param spread: the spread ``draw`` starts with [m]; it grows every ``TRIES_BEFORE_WIDENING`` tries so that
            a crowded scene always ends
        :param draw: ``spread -> (start, goal)``, or None to reject the draw at once
        :raises RuntimeError: with obstacles, when ``TRIES_WITH_OBSTACLES`` draws all fail (walls bound the room)
        """
        obstacle_check = self.spawn_check(world, i)  # None without obstacles: the draws stay the same
        for attempt in range(10**6 if obstacle_check is None else TRIES_WITH_OBSTACLES):
            if attempt and attempt % TRIES_BEFORE_WIDENING == 0:
                spread += WIDENING_STEP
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
        raise self._placement_error(world, i, TRIES_WITH_OBSTACLES)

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
        arrived = arrivals(world.position, world.goal, world.radius, world.n_robots, self._goal_tolerance)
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
        """With obstacles: give each arrived human the first of ``GOAL_TRIES`` draws that :meth:`goal_check`
        accepts; a human whose draws all fail keeps its goal and tries again next step.

        :return: indices of the humans that got a new goal
        """
        changed = []
        for i in arrived.tolist():
            check = self.goal_check(world, i)
            for _ in range(GOAL_TRIES):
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
