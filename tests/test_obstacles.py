"""Static obstacles: shape validation, the ObstacleMap arrays and geometry, the free-space grid, configs holding
obstacles, and robot-obstacle collisions in the reward."""

from __future__ import annotations

import math

import numpy as np
import pytest

from multicrowdnav import MultiCrowdNavEnv, make_config
from multicrowdnav.config import MultiCrowdNavConfig, config_from_dict
from multicrowdnav.obstacles import Circle, FreeSpace, ObstacleMap, Polygon, box, obstacle_from_value, wall

SQUARE_CW = ((0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0))


# ------------------------------------------------------------------------------------------------ shapes
def test_polygon_is_stored_counter_clockwise() -> None:
    polygon = Polygon(vertices=SQUARE_CW)
    assert polygon.area == pytest.approx(1.0)
    assert polygon.vertices == tuple(reversed(SQUARE_CW))
    assert Polygon(vertices=polygon.vertices) == polygon


@pytest.mark.parametrize(
    ("vertices", "message"),
    [
        (((0, 0), (1, 1)), "at least 3 points"),
        (((0, 0), (1, 1), (2, 2)), "area"),
        (((0, 0), (4, 3), (4, 0), (0, 1)), "not a simple polygon"),
        (((0, 0), (1, 0), (1, 0), (0, 1)), "repeat"),
        (((0, 0), (1, 0), (math.nan, 1)), "out of range"),
        (((0, 0), (1, 0), ("a", 1)), "real numbers"),
        ("abc", "at least 3 points"),
    ],
)
def test_degenerate_polygons_are_rejected(vertices, message) -> None:
    with pytest.raises(ValueError, match=message):
        Polygon(vertices=vertices)


def test_circle_and_wall_validation() -> None:
    with pytest.raises(ValueError, match="radius=0"):
        Circle(center=(0, 0), radius=0.0)
    with pytest.raises(ValueError, match="thickness"):
        wall((0, 0), (1, 0), thickness=-1.0)
    with pytest.raises(ValueError, match="must differ"):
        wall((1, 1), (1, 1))
    w = wall((-1.0, 0.0), (1.0, 0.0), thickness=0.2)
    assert w.area == pytest.approx(0.4)
    assert box((0, 0), (2, 1)).area == pytest.approx(2.0)


def test_obstacle_mappings() -> None:
    assert obstacle_from_value({"center": [1, 2], "radius": 0.5}) == Circle(center=(1.0, 2.0), radius=0.5)
    assert obstacle_from_value({"start": [0, 0], "end": [2, 0]}) == wall((0, 0), (2, 0))
    with pytest.raises(ValueError, match=r"obstacle=.*keys"):
        obstacle_from_value({"centre": [0, 0], "radius": 1})
    with pytest.raises(ValueError, match="must be a Polygon"):
        obstacle_from_value(3)


def test_config_holds_obstacles_and_round_trips() -> None:
    config = make_config("R2H5", obstacles=[{"center": [0, 0], "radius": 1.0}, {"start": [-3, 2], "end": [3, 2]}])
    assert isinstance(config.obstacles[0], Circle) and isinstance(config.obstacles[1], Polygon)
    assert config_from_dict(MultiCrowdNavConfig, config.to_dict()) == config
    hash(config)
    assert make_config("R2H5").obstacles == ()
    with pytest.raises(ValueError, match=r"obstacles\[1\]"):
        make_config("R2H5", obstacles=[{"center": [0, 0], "radius": 1.0}, {"vertices": [[0, 0], [1, 1]]}])
    with pytest.raises(ValueError, match="must be a list"):
        make_config("R2H5", obstacles={"center": [0, 0], "radius": 1.0})


# ------------------------------------------------------------------------------------------------ map geometry
def test_map_arrays() -> None:
    concave = Polygon(vertices=((0, 0), (4, 0), (4, 4), (2, 1), (0, 4)))  # the vertex at (2, 1) is reflex
    omap = ObstacleMap([concave, Circle(center=(10, 0), radius=1.0), box((-5, -5), (1, 1))])
    assert omap.n_vertices == 9 and omap.n_polygons == 2 and omap.n_circles == 1
    assert omap.convex.tolist() == [True, True, True, False, True, True, True, True, True]
    # edges chain within each polygon
    assert omap.next_vertex[:5].tolist() == [1, 2, 3, 4, 0]
    assert omap.prev_vertex[5:].tolist() == [8, 5, 6, 7]
    assert np.allclose(np.hypot(*omap.direction.T), 1.0)
    assert ObstacleMap().empty and not omap.empty


def test_clearance_and_line_of_sight() -> None:
    omap = ObstacleMap([box((0, 0), (2, 2)), Circle(center=(5, 0), radius=1.0)])
    clearance = omap.clearance([[0, 0], [0, 3], [5, 0], [5, 2.5], [3, 0]])
    assert clearance == pytest.approx([-1.0, 2.0, -1.0, 1.5, 1.0])
    assert ObstacleMap().clearance([[0, 0]])[0] == np.inf
    blocked = omap.blocked([[-3, 0], [-3, 3], [3, -3], [3, 0]], [[3, 0], [3, 3], [7, 3], [1, 0]])
    assert blocked.tolist() == [True, False, True, False]  # the last one ends on the box's boundary


def test_free_space_separates_rooms() -> None:
    # a closed ring of walls: inside and outside are different components
    ring = [wall((-2, -2), (2, -2)), wall((2, -2), (2, 2)), wall((2, 2), (-2, 2)), wall((-2, 2), (-2, -2))]
    space = FreeSpace(ObstacleMap([Polygon(vertices=w.vertices) for w in ring]), clearance=0.3,
                      bounds=(-5, -5, 5, 5))
    assert space.connected([0, 0], [1, 1])
    assert space.connected([4, 4], [-4, -4])
    assert not space.connected([0, 0], [4, 4])
    assert not space.connected([2, 0], [4, 4])  # inside the wall
    # a door opens it
    opened = ring[:3] + [wall((-2, 2), (-2, 0.5)), wall((-2, -0.5), (-2, -2))]
    assert FreeSpace(ObstacleMap(opened), clearance=0.3, bounds=(-5, -5, 5, 5)).connected([0, 0], [4, 4])


# ------------------------------------------------------------------------------------------------ collisions
def _drive_into(config, start, goal, velocity, n_steps=8):
    env = MultiCrowdNavEnv(config)
    env.reset(seed=0)
    env.world.position[0] = start
    env.world.prev_position[0] = start
    env.world.goal[0] = goal
    env.engine.sense()
    for _ in range(n_steps):
        _, rewards, terminations, _, infos = env.step({"robot_0": np.asarray(velocity, dtype=np.float32)})
        if terminations["robot_0"]:
            return rewards["robot_0"], infos["robot_0"]
    return None, infos["robot_0"]


@pytest.mark.parametrize("obstacle", [{"center": [0, 0], "radius": 1.0}, {"start": [0, -2], "end": [0, 2]}])
def test_robot_hitting_an_obstacle_collides(obstacle) -> None:
    config = make_config("R1H0", mode="episode", obstacles=[obstacle])
    reward, info = _drive_into(config, [2.0, 0.0], [-3.0, 0.0], [-1.0, 0.0])
    assert reward == config.reward.collision_penalty
    assert info["status"] == "collided" and info["collision"] == "obstacle"


def test_obstacle_between_start_and_goal_does_not_collide_when_passed_by() -> None:
    config = make_config("R1H0", mode="episode", obstacles=[{"center": [0, 0], "radius": 1.0}])
    reward, info = _drive_into(config, [2.0, 2.0], [-2.0, 2.0], [-1.0, 0.0], n_steps=30)
    assert info["status"] == "reached_goal" and info["collision"] is None


# ------------------------------------------------------------------------------------------------ the wall term
def _terms_beside_a_pillar(gap: float, **reward):
    """Reward terms of robot 0 standing still ``gap`` [m] (surface to surface) east of a 1 m pillar at the origin."""
    config = make_config("R1H0", mode="episode", obstacles=[{"center": [0, 0], "radius": 1.0}], reward=reward)
    env = MultiCrowdNavEnv(config)
    env.reset(seed=0)
    w = env.world
    w.position[0] = w.prev_position[0] = [1.0 + w.radius[0] + gap, 0.0]
    w.goal[0] = w.position[0] + [0.0, 5.0]
    goal_distance = np.hypot(*(w.goal[w.robots] - w.position[w.robots]).T)
    sees = np.ones((w.n_entities, w.n_entities), dtype=bool)
    return env.scenario.reward(w, goal_distance, w.predict(config.n_predictions), sees)


@pytest.mark.parametrize("gap", [0.0625, 0.125, 0.1875])
def test_wall_term_below_its_distance(gap) -> None:
    terms = _terms_beside_a_pillar(gap, obstacle_discomfort_dist=0.25, obstacle_discomfort_factor=4.0)
    assert terms.min_obstacle_distance[0] == pytest.approx(gap)
    assert terms.reward[0] == pytest.approx((gap - 0.25) * 4.0)
    assert not terms.collided[0]


def test_wall_term_off_by_default_and_beyond_its_distance() -> None:
    assert _terms_beside_a_pillar(0.0625).reward[0] == 0.0  # the paper's reward: no wall term
    assert _terms_beside_a_pillar(0.5, obstacle_discomfort_dist=0.25).reward[0] == 0.0


def test_wall_term_not_added_to_a_collision() -> None:
    terms = _terms_beside_a_pillar(-0.125, obstacle_discomfort_dist=0.25, obstacle_discomfort_factor=4.0)
    assert terms.collided[0] and terms.reward[0] == -20.0


def test_wall_term_distance_is_checked() -> None:
    with pytest.raises(ValueError, match="obstacle_discomfort_dist"):
        make_config("R1H0", reward={"obstacle_discomfort_dist": -1.0})
