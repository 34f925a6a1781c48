"""Properties of every ``random_obstacles`` layout, over many layout seeds and obstacle counts (issue 45).

The scenario promises (``_draw_layout``): the free floor (the cells of its grid whose centres keep
``radius + spawn_margin`` from every obstacle) is one 4-connected piece with at least ``_MIN_FREE_FLOOR`` of the
room, and no two obstacles overlap. Each test recomputes that grid from the finished map alone, with its own flood
fill (not the module's labelling), so that a bug in how the layout keeps its running clearance (a window too small,
a check dropped) shows up as a broken layout. ``tests/test_scenario_random.py`` checks a few seeds in more ways;
these check many seeds in one: 40 seeds x {8, 12} obstacles, and a crowded room near the obstacle limit.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from multicrowdnav import make_config
from multicrowdnav.obstacles import Circle, ObstacleMap
from multicrowdnav.scenarios import make_scenario
from multicrowdnav.scenarios import random_obstacles as module
from multicrowdnav.scenarios.base import _FREE_CELL

SEEDS = range(40)
COUNTS = (8, 12)
#: an extra block over the room's upper 4 m leaves about 35% of the floor free: 8 obstacles then reach the
#: free-floor minimum (the geometry check, which knows only the average obstacle, lets them in)
BLOCK = [{"vertices": [[-5.0, 1.0], [5.0, 1.0], [5.0, 5.0], [-5.0, 5.0]]}]
CROWDED_SEEDS = range(12)


@functools.lru_cache(maxsize=None)
def _scenario(seed: int, n_obstacles: int, blocked: bool = False):
    """The scenario of R3H10 with that layout (R1H0 in the room with :data:`BLOCK`)."""
    return make_scenario(make_config("R1H0" if blocked else "R3H10", scenario="random_obstacles",
                                     obstacles=BLOCK if blocked else [],
                                     geometry={"layout_seed": seed, "n_obstacles": n_obstacles}))


def _grid(scenario) -> tuple[np.ndarray, float]:
    """The layout check's cell centres (n, n, 2) and cell size, as ``_draw_layout`` lays them out."""
    g = scenario.config.geometry
    h = 0.5 * g.arena_size
    cell = max(_FREE_CELL, g.arena_size / module._LAYOUT_CELLS)
    axis = -h + (np.arange(math.ceil(g.arena_size / cell)) + 0.5) * cell
    return np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1), cell


def _free_floor(scenario) -> tuple[np.ndarray, float]:
    """The free cells of the finished map (walls, extra shapes and the layout) and the cell size."""
    centres, cell = _grid(scenario)
    return scenario.obstacles.clearance(centres) >= scenario.layout_clearance, cell


def _pieces(free: np.ndarray) -> int:
    """Number of 4-connected pieces of ``free`` (a flood fill by array shifts, independent of the module's)."""
    left = free.copy()
    pieces = 0
    while left.any():
        pieces += 1
        reach = np.zeros_like(free)
        reach[np.unravel_index(np.argmax(left), free.shape)] = True
        while True:
            grown = reach.copy()
            grown[1:] |= reach[:-1]
            grown[:-1] |= reach[1:]
            grown[:, 1:] |= reach[:, :-1]
            grown[:, :-1] |= reach[:, 1:]
            grown &= free
            if (grown == reach).all():
                break
            reach = grown
        left &= ~reach
    return pieces


def _perimeter(shape, step: float = 0.02) -> np.ndarray:
    """Points on the outline of ``shape`` about ``step`` apart, the vertices included (m, 2)."""
    if isinstance(shape, Circle):
        n = max(16, math.ceil(2.0 * math.pi * shape.radius / step))
        angle = 2.0 * math.pi * np.arange(n) / n
        return np.asarray(shape.center) + shape.radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    v = np.asarray(shape.vertices)
    points = []
    for a, b in zip(v, np.roll(v, -1, axis=0), strict=True):
        n = max(1, math.ceil(np.hypot(*(b - a)) / step))
        points.append(a + (b - a) * (np.arange(n) / n)[:, None])
    return np.concatenate(points)


def _layouts():
    for seed in SEEDS:
        for n in COUNTS:
            yield (seed, n), _scenario(seed, n)


def test_the_free_floor_is_one_piece_in_every_layout() -> None:
    """Over 40 seeds x {8, 12} obstacles, the free cells of the layout's own grid form one 4-connected piece."""
    broken = []
    for key, scenario in _layouts():
        free, _ = _free_floor(scenario)
        if _pieces(free) != 1:
            broken.append(key)
    assert not broken, f"the free floor falls apart in layouts (seed, n_obstacles) {broken}"


def test_the_free_floor_keeps_its_minimum_in_a_crowded_room() -> None:
    """In a room that 8 obstacles nearly fill, every layout leaves ``_MIN_FREE_FLOOR`` of the room free in one
    piece, or is refused naming ``geometry.n_obstacles``."""
    built, short = 0, []
    for seed in CROWDED_SEEDS:
        try:
            scenario = _scenario(seed, 8, blocked=True)
        except ValueError as error:
            assert str(error).startswith("geometry.n_obstacles=8 is too many"), error
            continue
        built += 1
        free, cell = _free_floor(scenario)
        area = scenario.config.geometry.arena_size ** 2
        if np.count_nonzero(free) * cell**2 < module._MIN_FREE_FLOOR * area or _pieces(free) != 1:
            short.append(seed)
    assert built >= 6 and not short, f"layouts of seeds {short} leave too little floor free, or cut it"


def test_no_two_obstacles_overlap_in_any_layout() -> None:
    """No cell centre of the layout's grid lies inside two obstacles, and no point of an obstacle's outline goes
    deeper into another than that grid resolves (one cell): the check runs on the grid, so a sliver between
    cell centres can remain."""
    overlapping = []
    for key, scenario in _layouts():
        centres, cell = _grid(scenario)
        shapes = scenario.layout + tuple(scenario.config.obstacles)
        inside = sum((ObstacleMap([s]).clearance(centres) < 0.0).astype(int) for s in shapes)
        if inside.max() > 1:
            overlapping.append((key, "a cell centre in two shapes"))
            continue
        for k, shape in enumerate(scenario.layout):
            others = ObstacleMap(shapes[:k] + shapes[k + 1:])
            depth = -others.clearance(_perimeter(shape)).min()
            if depth > cell:
                overlapping.append((key, f"obstacle {k} reaches {depth:.3f} m into another"))
                break
    assert not overlapping, overlapping


def test_the_layouts_draw_every_kind_inside_the_room() -> None:
    """The layouts of these seeds are not degenerate: the three kinds occur and every shape is inside the room."""
    kinds = set()
    for _, scenario in _layouts():
        h = 0.5 * scenario.config.geometry.arena_size
        for shape in scenario.layout:
            x0, y0, x1, y1 = ObstacleMap([shape]).bounds()
            assert max(-x0, -y0, x1, y1) <= h + 1e-9
            kinds.add("pillar" if isinstance(shape, Circle) else len(shape.vertices))
    assert kinds == {"pillar", 4}  # boxes and wall segments are both rectangles


@pytest.mark.parametrize("seed", [4, 19, 34])
def test_the_seeds_that_broke_without_the_connectivity_check_are_connected(seed: int) -> None:
    """The seeds whose floor fell apart without the check (issue 45): one piece with 8 and 12 obstacles."""
    for n in COUNTS:
        free, _ = _free_floor(_scenario(seed, n))
        assert _pieces(free) == 1
