"""The observed waypoint is in sight over many random layouts, including the rare robot whose planned node is out of
its own sight and which heads for its free point first (issue 45).

``tests/test_waypoints.py`` checks sight lines in the walled scenarios; in those maps a robot within the clearance
of a wall nearly always sees the node it plans for, so the branch that falls back to the robot's free point (the
node in sight of the free point, not of the robot: a gap between two obstacles) never runs there. Here robots are
put within the clearance band of the obstacles of random layouts, and the test asserts that the fallback ran.
"""

from __future__ import annotations

import numpy as np
import pytest

import multicrowdnav
from multicrowdnav.planning import WaypointPlanner
from multicrowdnav.scenarios import make_scenario
from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import make_controller_factory

#: the clearance of the planner (a robot's radius 0.3 plus a margin) [m]
CLEARANCE = 0.5
RADIUS = 0.3
#: layouts where robots in the band meet the fallback (found by search over seeds 0-29 with 12 obstacles)
SEEDS = (9, 13)


def test_waypoints_stay_in_sight_of_robots_in_the_clearance_band_of_random_layouts() -> None:
    rng = np.random.default_rng(0)
    fallbacks = 0
    for seed in SEEDS:
        config = multicrowdnav.make_config("R1H0", scenario="random_obstacles",
                                           geometry={"layout_seed": seed, "n_obstacles": 12})
        obstacles = make_scenario(config).obstacles
        planner = WaypointPlanner(obstacles, CLEARANCE)
        x0, y0, x1, y1 = obstacles.bounds()
        points = rng.uniform([x0, y0], [x1, y1], size=(20000, 2))
        gap = obstacles.clearance(points)
        points = points[(gap > RADIUS) & (gap < CLEARANCE)][:600]
        goals = rng.uniform([x0, y0], [x1, y1], size=(8, 2))
        goals = goals[obstacles.clearance(goals) > CLEARANCE]
        for goal in goals:
            distances = planner.goal_distances(goal)
            waypoint, length, _, ahead = planner.plan(points, np.repeat(goal[None], len(points), axis=0),
                                                      np.repeat(distances[None], len(points), axis=0), 1.5)
            reachable = np.isfinite(length)
            assert not obstacles.blocked(points[reachable], waypoint[reachable]).any()
            assert not obstacles.blocked(points[reachable], ahead[reachable]).any()
            free = np.array([planner.free_point(p) for p in points])
            moved = (free != points).any(axis=1)
            fallbacks += int(((waypoint == free).all(axis=1) & moved & reachable).sum())
    assert fallbacks > 0  # the robots that head for their free point first were among them


@pytest.mark.parametrize("scenario", ["corridor", "doorway", "intersection", "random_obstacles"])
def test_heading_for_the_look_ahead_point_never_touches_a_wall(scenario: str) -> None:
    """A robot that only heads for its look-ahead point (1.5 m along the path) reaches its goal without touching a
    wall: the point keeps the path's clearance, so the straight line to it does not cut a corner (with the robot's
    radius alone as the sight clearance, this controller hit a wall in about half of the intersection episodes)."""
    result = evaluate(make_controller_factory("goal"), "R1H0", n_episodes=12, seed=1_000_000, scenario=scenario,
                      robot={"waypoints": True, "waypoint_look_ahead": 1.5})
    statuses = [outcome.collision if outcome.status == "collided" else outcome.status for outcome in result.outcomes]
    assert statuses.count("obstacle") == 0, statuses
    assert result.metrics["success_rate"] == 1.0
