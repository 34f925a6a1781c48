"""Humans among static obstacles: ORCA against RVO2 (the ``pyrvo`` wheel, RVO2 2.0.3), non-penetration of ORCA and
social-force humans, the unchanged agents-only path, and argument checks.

RVO2 computes in float32 and this kernel in float64. Agents and polygon vertices are rounded to float32 first, so
both start from the same numbers; what remains are float32 roundings inside RVO2, about 1e-7 relative, hence the
1e-5 tolerance on lines and 1e-4 m/s on velocities, as in ``tests/test_orca.py``. Two float32 effects need more:

* the vertices RVO2 inserts where its obstacle tree cuts an edge come from a float32 line intersection, which is
  ill-conditioned when the cut edge is nearly parallel to the cutting line: they sit up to ~3e-5 m from this
  kernel's (float64, exactly on the edge). Lines built from such a vertex get 1e-4;
* RVO2 sorts obstacle neighbours by float32 distance, so two edges whose distances differ by less than float32
  resolves (the two long sides of a thin wall, seen from afar) may come in either order.

Circles have no RVO2 counterpart: RVO2 is given the same circumscribing polygon (:func:`circle_polygon`), rounded
to float32.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from multicrowdnav.config import HumanConfig
from multicrowdnav.humans import make_human_policy, orca, social_force_velocities
from multicrowdnav.humans.orca import CIRCLE_MAX_EXCESS, circle_polygon, orca_obstacles, orca_velocities
from multicrowdnav.humans.policies import ORCA_RADIUS_EPSILON
from multicrowdnav.obstacles import Circle, Obstacle, ObstacleMap, Polygon, box, wall
from multicrowdnav.world import WorldBatch

from .conftest import require_dev
from .test_orca import _f32, _rvo2_lines

DT = 0.25
TIME_HORIZON = 5.0


def _f32_polygon(polygon: Polygon) -> Polygon:
    return Polygon(vertices=tuple(map(tuple, _f32(polygon.vertices))))


def _shapes(seed: int, extent: float = 5.0) -> list[Obstacle]:
    """Random walls (thin to thick), a box, star-shaped (mostly non-convex) polygons and a circle, overlapping at
    will, in ``[-extent, extent]^2`` (float32-exact)."""
    rng = np.random.default_rng(seed)
    shapes: list[Obstacle] = []
    for _ in range(3):
        start = rng.uniform(-extent, extent, 2)
        angle = rng.uniform(0.0, 2.0 * np.pi)
        end = start + rng.uniform(1.0, 5.0) * np.array([np.cos(angle), np.sin(angle)])
        shapes.append(_f32_polygon(wall(start, end, float(rng.choice([0.02, 0.1, 0.3])))))
    shapes.append(_f32_polygon(box(rng.uniform(-extent, extent, 2), rng.uniform(0.5, 2.0, 2))))
    for _ in range(2):
        k = int(rng.integers(5, 10))
        angle = np.sort(rng.uniform(0.0, 2.0 * np.pi, k))
        reach = rng.uniform(0.3, 1.5, k)
        centre = rng.uniform(-extent, extent, 2)
        try:
            shapes.append(_f32_polygon(Polygon(vertices=tuple(map(tuple, centre + reach[:, None] * np.stack(
                [np.cos(angle), np.sin(angle)], axis=1))))))
        except ValueError:  # two angles too close: degenerate polygon, skip it
            pass
    shapes.append(Circle(center=tuple(_f32(rng.uniform(-extent, extent, 2))), radius=float(_f32(rng.uniform(0.2, 1)))))
    return shapes


def _agents(
    seed: int, obstacles: ObstacleMap, n: int, extent: float = 6.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Random agents outside the obstacles, most of them near a vertex (many touch an obstacle).

    :return: positions, velocities, preferred velocities, radii, max speeds (float32-exact)
    """
    rng = np.random.default_rng(seed + 1000)
    points: list[np.ndarray] = []
    while len(points) < n:
        if rng.random() < 0.6:
            q = obstacles.vertex[rng.integers(obstacles.n_vertices)] + rng.normal(0.0, 0.5, 2)
        else:
            q = rng.uniform(-extent, extent, 2)
        q = _f32(q)
        if obstacles.clearance(q) > 0.01:
            points.append(q)
    p = np.array(points)
    v = _f32(rng.uniform(-1.0, 1.0, (n, 2)))
    pv = _f32(rng.uniform(-1.2, 1.2, (n, 2)))
    r = _f32(rng.uniform(0.2, 0.4, n))
    ms = _f32(rng.uniform(0.5, 1.5, n))
    return p, v, pv, r, ms


def _rvo2(shapes: list[Obstacle], p: np.ndarray, v: np.ndarray, pv: np.ndarray, r: np.ndarray, ms: np.ndarray,
          neighbor_dist: float, max_neighbors: int, time_horizon_obst: float) -> object:
    """One RVO2 ``doStep`` among the shapes (polygons first, then circles, the order of :class:`ObstacleMap`)."""
    pyrvo = require_dev("pyrvo")
    sim = pyrvo.RVOSimulator(DT, neighbor_dist, max_neighbors, TIME_HORIZON, time_horizon_obst, 0.3, 1.0)
    for shape in shapes:
        if isinstance(shape, Polygon):
            sim.add_obstacle([tuple(q) for q in shape.vertices])
    for shape in shapes:
        if isinstance(shape, Circle):
            sim.add_obstacle([tuple(q) for q in _f32(circle_polygon(np.array(shape.center), shape.radius))])
    sim.process_obstacles()
    for i in range(len(p)):
        sim.add_agent((p[i, 0], p[i, 1]), neighbor_dist, max_neighbors, TIME_HORIZON, time_horizon_obst,
                      float(r[i]), float(ms[i]), (v[i, 0], v[i, 1]))
        sim.set_agent_pref_velocity(i, (pv[i, 0], pv[i, 1]))
    sim.do_step()
    return sim


def _violation(lines: np.ndarray, vel: np.ndarray) -> float:
    """Largest distance by which ``vel`` lies on the forbidden side of any line [m/s] (0 if none)."""
    if len(lines) == 0:
        return 0.0
    return max(0.0, float((lines[:, 2] * (lines[:, 1] - vel[1]) - lines[:, 3] * (lines[:, 0] - vel[0])).max()))


# --------------------------------------------------------------------------------------------------
# Preprocessing and circles
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("radius", [0.05, 0.3, 2.0, 50.0])
def test_circle_polygon_circumscribes_the_circle(radius: float) -> None:
    centre = np.array([1.5, -2.0])
    vertices = circle_polygon(centre, radius)
    polygon = Polygon(vertices=tuple(map(tuple, vertices)))
    assert np.allclose(polygon.vertices, vertices)  # already counter-clockwise
    excess = np.linalg.norm(vertices - centre, axis=1) - radius
    sides = len(vertices)
    assert 8 <= sides <= 64
    assert (excess > 0).all()
    if sides < 64:
        assert excess.max() <= CIRCLE_MAX_EXCESS + 1e-12
    # every edge touches the circle: its line is at exactly one radius from the centre
    nxt = np.roll(vertices, -1, axis=0)
    edge = nxt - vertices
    offset = centre - vertices
    distance = np.abs(edge[:, 0] * offset[:, 1] - edge[:, 1] * offset[:, 0]) / np.linalg.norm(edge, axis=1)
    np.testing.assert_allclose(distance, radius, rtol=1e-12)
    # so the map's clearance of the circle and of its polygon agree on the circle itself
    on_circle = centre + radius * np.stack([np.cos(np.linspace(0, 6, 50)), np.sin(np.linspace(0, 6, 50))], axis=1)
    assert (ObstacleMap([polygon]).clearance(on_circle) <= 1e-12).all()


@pytest.mark.parametrize("seed", range(8))
def test_preprocessing_reproduces_rvo2s_split_edges(seed: int) -> None:
    """Vertices, links and ids after RVO2's obstacle k-d tree construction (which cuts crossing edges)."""
    shapes = _shapes(seed)
    prepared = orca_obstacles(ObstacleMap(shapes))
    sim = _rvo2(shapes, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), 5.0, 10, 5.0)
    n = sim.get_num_obstacle_vertices()
    assert prepared.n_edges == n
    assert prepared.n_edges > prepared.n_input  # the random scenes do make RVO2 cut edges
    rvo2_points = np.array([sim.get_obstacle_vertex(k).to_tuple() for k in range(n)])
    n_polygon = ObstacleMap(shapes).n_vertices
    np.testing.assert_array_equal(prepared.point[:n_polygon], rvo2_points[:n_polygon])  # float32-exact input
    np.testing.assert_allclose(prepared.point[n_polygon:prepared.n_input], rvo2_points[n_polygon:prepared.n_input],
                               atol=1e-6)  # circles' polygons, rounded to float32 for RVO2
    np.testing.assert_allclose(prepared.point[prepared.n_input:], rvo2_points[prepared.n_input:], atol=1e-4)
    np.testing.assert_array_equal(prepared.next, [sim.get_next_obstacle_vertex(k) for k in range(n)])
    np.testing.assert_array_equal(prepared.prev, [sim.get_prev_obstacle_vertex(k) for k in range(n)])
    # the tree holds every edge once
    assert sorted(prepared.tree_edge) == list(range(n))
    om = ObstacleMap(shapes)
    assert orca_obstacles(om) is orca_obstacles(om)  # built once per map


@pytest.mark.parametrize("seed", range(4))
def test_tree_walk_finds_the_brute_force_neighbour_set(seed: int) -> None:
    prepared = orca_obstacles(ObstacleMap(_shapes(seed)))
    m = prepared.n_edges
    stack = np.empty((2 * m + 2, 2), dtype=np.int64)
    found = np.empty(m, dtype=np.int64)
    dist_sq = np.empty(m)
    a = prepared.point
    b = prepared.point[prepared.next]
    rng = np.random.default_rng(seed)
    for p in rng.uniform(-7.0, 7.0, (200, 2)):
        reach_sq = rng.uniform(0.1, 5.0) ** 2
        count = orca._select_obstacle_neighbors(p[0], p[1], reach_sq, prepared, stack, found, dist_sq)
        outside = (a[:, 0] - p[0]) * (b[:, 1] - a[:, 1]) - (a[:, 1] - p[1]) * (b[:, 0] - a[:, 0]) < 0.0
        t = np.clip(np.einsum("ij,ij->i", p - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0.0, 1.0)
        near = np.einsum("ij,ij->i", p - a - t[:, None] * (b - a), p - a - t[:, None] * (b - a)) < reach_sq
        assert sorted(found[:count]) == list(np.flatnonzero(outside & near))
        assert (np.diff(dist_sq[:count]) >= 0.0).all()  # nearest first


# --------------------------------------------------------------------------------------------------
# One-step replays against RVO2
# --------------------------------------------------------------------------------------------------


def _compare_scene(seed: int, n: int, neighbor_dist: float, max_neighbors: int, time_horizon_obst: float) -> dict:
    """Compare one RVO2 step with this kernel agent by agent: obstacle neighbours, lines and velocities.

    Obstacle neighbours (edge ids, split edges included) must be RVO2's in RVO2's order, the ORCA lines (obstacle
    lines first) must agree to 1e-5, and velocities to 1e-4 m/s wherever the 2-D LP is feasible. Where it is not,
    a difference is accepted only if this kernel's velocity respects the speed limit and violates the obstacle
    (hard) lines no more than RVO2's, and, when RVO2's respects them and its speed limit, the agent lines no more
    than RVO2's (the fallback's objective); see below.

    :return: counts: agents, fallback (2-D LP infeasible), stopped (obstacle lines alone infeasible), differing
        (velocities more than 1e-4 m/s apart), obstacle_lines, reordered (neighbours swapped at float32 ties)
    """
    shapes = _shapes(seed)
    obstacles = ObstacleMap(shapes)
    prepared = orca_obstacles(obstacles)
    p, v, pv, r, ms = _agents(seed, obstacles, n)
    sim = _rvo2(shapes, p, v, pv, r, ms, neighbor_dist, max_neighbors, time_horizon_obst)
    ref = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(n)])
    cand, upd = np.ones((n, n), dtype=bool), np.ones(n, dtype=bool)
    got = orca_velocities(p, v, pv, r, ms, cand, upd, neighbor_dist, max_neighbors, TIME_HORIZON, DT,
                          obstacles=obstacles, time_horizon_obst=time_horizon_obst)
    assert np.isfinite(got).all()
    m_edges, m = prepared.n_edges, min(max_neighbors, n - 1)
    stack = np.empty((2 * m_edges + 2, 2), dtype=np.int64)
    edges, edge_dist = np.empty(m_edges, dtype=np.int64), np.empty(m_edges)
    nb, nb_dist = np.empty(m, dtype=np.int64), np.empty(m)
    lines = np.empty((m + m_edges, 4))
    counts = dict(agents=n, fallback=0, stopped=0, differing=0, obstacle_lines=0, reordered=0)
    for i in range(n):
        where = f"seed {seed} agent {i}"
        reach = time_horizon_obst * ms[i] + r[i]
        n_edges = orca._select_obstacle_neighbors(p[i, 0], p[i, 1], reach * reach, prepared, stack, edges,
                                                  edge_dist)
        ours = list(edges[:n_edges])
        ref_edges = [sim.get_agent_obstacle_neighbor(i, j) for j in range(sim.get_agent_num_obstacle_neighbors(i))]
        assert sorted(ours) == sorted(ref_edges), where
        if ours != ref_edges:
            # only edges at distances float32 cannot tell apart may swap places
            distance = dict(zip(ours, edge_dist[:n_edges], strict=True))
            np.testing.assert_allclose([distance[e] for e in ref_edges], edge_dist[:n_edges], rtol=1e-6, err_msg=where)
            counts["reordered"] += 1
        # RVO2's lines from RVO2's neighbour order (the velocity below is the kernel's, from its own order)
        ref_order = np.array(ref_edges, dtype=np.int64).reshape(-1)
        n_hard = orca._build_obstacle_lines(p[i, 0], p[i, 1], v[i, 0], v[i, 1], r[i], 1.0 / time_horizon_obst,
                                            ref_order, n_edges, prepared, lines)
        count = orca._select_neighbors(i, p, cand, neighbor_dist**2, nb, nb_dist)
        n_lines = n_hard + orca._build_orca_lines(i, p, v, r, nb, count, 1 / TIME_HORIZON, 1 / DT, lines[n_hard:], 0.5)
        ref_lines = _rvo2_lines(sim, i)
        assert len(ref_lines) == n_lines, where
        uses_cut = (ref_order >= prepared.n_input).any() or (prepared.next[ref_order] >= prepared.n_input).any()
        np.testing.assert_allclose(lines[:n_lines], ref_lines, rtol=0, atol=1e-4 if uses_cut else 1e-5, err_msg=where)
        counts["obstacle_lines"] += n_hard
        fail, _, _ = orca._linear_program2(lines, n_lines, ms[i], pv[i, 0], pv[i, 1], False)
        error = np.abs(got[i] - ref[i]).max()
        counts["fallback"] += fail < n_lines
        if fail < n_hard:
            # The obstacle lines alone are infeasible (see the orca module): the agent stands still, which never
            # takes it closer to a static obstacle; RVO2 keeps the velocity of its failed LP, whatever it is.
            assert np.array_equal(got[i], [0.0, 0.0]), where
            counts["stopped"] += 1
            counts["differing"] += error > 1e-4
            continue
        if error <= 1e-4:
            continue
        # A difference must be one where this kernel's velocity is at least as good as RVO2's: within the speed
        # limit, breaking the obstacle (hard) lines no more than RVO2's, and, if RVO2's keeps them and its speed
        # limit, breaking the agent lines no more (the fallback's objective). A feasible program then admits no
        # difference at all, unless RVO2's float32 LP lost it (knife-edge programs whose feasible region is about
        # one point) and RVO2's velocity breaks a line.
        counts["differing"] += 1
        assert np.linalg.norm(got[i]) <= ms[i] + 1e-9, where
        hard, soft = lines[:n_hard], lines[n_hard:n_lines]
        ours_hard, rvo2_hard = _violation(hard, got[i]), _violation(hard, ref[i])
        assert ours_hard <= rvo2_hard + 1e-6, f"{where}: {ours_hard} vs {rvo2_hard}"
        rvo2_fair = rvo2_hard <= 1e-6 and np.linalg.norm(ref[i]) <= ms[i] * (1 + 1e-6)
        if fail == n_lines:
            assert not rvo2_fair or _violation(soft, ref[i]) > 1e-6, f"{where} (feasible LP): {error:.2e}"
        elif rvo2_fair:
            assert _violation(soft, got[i]) <= _violation(soft, ref[i]) + 1e-6, where
    return counts


def _replay(seeds: range, neighbor_dist: float, max_neighbors: int, time_horizon_obst: float) -> dict:
    totals: dict[str, int] = {}
    for seed in seeds:
        for key, value in _compare_scene(seed, 25, neighbor_dist, max_neighbors, time_horizon_obst).items():
            totals[key] = totals.get(key, 0) + value
    return totals


@pytest.mark.parametrize(("neighbor_dist", "max_neighbors", "time_horizon_obst"),
                         [(5.0, 10, 5.0), (10.0, 10, 2.0), (5.0, 0, 5.0)])
def test_one_step_replays_match_rvo2(neighbor_dist: float, max_neighbors: int, time_horizon_obst: float) -> None:
    """25 agents among walls, boxes, non-convex polygons and a circle, in 20 random scenes (500 agents)."""
    totals = _replay(range(20), neighbor_dist, max_neighbors, time_horizon_obst)
    assert totals["obstacle_lines"] > totals["agents"]  # obstacles are really in play
    if max_neighbors:
        assert totals["fallback"] > totals["agents"] // 10  # and so is the fallback LP
    assert totals["differing"] <= 0.02 * totals["agents"], totals


def test_one_step_replays_match_rvo2_on_many_scenes() -> None:
    """As above on 200 more scenes (5000 agents)."""
    totals = _replay(range(100, 300), 5.0, 10, 5.0)
    assert totals["differing"] <= 0.01 * totals["agents"], totals


# --------------------------------------------------------------------------------------------------
# Many steps: humans stay out of the obstacles
# --------------------------------------------------------------------------------------------------


def _free_points(rng: np.random.Generator, obstacles: ObstacleMap, n: int, clearance: float, spacing: float,
                 extent: float = 6.0) -> np.ndarray:
    points: list[np.ndarray] = []
    while len(points) < n:
        q = rng.uniform(-extent, extent, 2)
        if obstacles.clearance(q) > clearance and all(np.linalg.norm(q - o) > spacing for o in points):
            points.append(q)
    return np.array(points)


def _walk(policy_name: str, seed: int, steps: int, n_copies: int = 2, n_humans: int = 10,
          radius: float = 0.3) -> tuple[ObstacleMap, np.ndarray, np.ndarray]:
    """Humans of ``n_copies`` copies walk to goals among a random scene's obstacles for ``steps`` steps.

    :return: the obstacles, the (steps + 1, n_copies, n_humans, 2) positions and the goals
    """
    obstacles = ObstacleMap(_shapes(seed))
    batch = WorldBatch(n_copies, 1, n_humans, DT, obstacles)
    policy = make_human_policy(HumanConfig(policy=policy_name), n_copies)
    rng = np.random.default_rng(seed)
    batch.position[:, 0] = batch.goal[:, 0] = 50.0  # the robot, far away and ignored
    batch.radius[:] = radius
    batch.v_pref[:] = 1.0
    for c in range(n_copies):
        batch.position[c, 1:] = _free_points(rng, obstacles, n_humans, radius + 0.3, 2 * radius + 0.3)
        batch.goal[c, 1:] = _free_points(rng, obstacles, n_humans, radius + 0.3, 2 * radius + 0.3)
        policy.reset(batch.worlds[c], c, rng)
    candidate = np.ones((n_copies, n_humans + 1, n_humans + 1), dtype=bool)
    candidate[:, :, 0] = False
    trajectory = [batch.position[:, 1:].copy()]
    for _ in range(steps):
        velocity = policy.velocities(batch, candidate)
        assert np.isfinite(velocity).all()
        assert (np.linalg.norm(velocity, axis=-1) <= 1.0 + 1e-9).all()
        batch.velocity[:, 1:] = velocity
        batch.position[:, 1:] += velocity * DT
        trajectory.append(batch.position[:, 1:].copy())
    return obstacles, np.array(trajectory), batch.goal[:, 1:].copy()


@pytest.mark.parametrize("seed", range(3))
def test_orca_humans_never_touch_obstacles(seed: int) -> None:
    """ORCA's obstacle lines are hard constraints: a human keeps its whole ORCA radius (radius + 0.01 m + the
    safety space) from every obstacle, comes right up to that bound, and the crowd still makes its way."""
    obstacles, trajectory, goals = _walk("orca", seed, 200)
    clearance = obstacles.clearance(trajectory)
    orca_radius = 0.3 + ORCA_RADIUS_EPSILON + HumanConfig().safety_space
    assert clearance.min() >= orca_radius - 1e-9, clearance.min()
    assert clearance.min() <= orca_radius + 0.01  # the constraint is active: humans do walk along the walls
    progress = np.linalg.norm(trajectory[0] - goals, axis=-1) - np.linalg.norm(trajectory[-1] - goals, axis=-1)
    assert (progress > 0.5).mean() >= 0.9


@pytest.mark.parametrize("policy_name", ["sf", "orca+sf"])
@pytest.mark.parametrize("seed", range(3))
def test_social_force_humans_never_enter_obstacles(policy_name: str, seed: int) -> None:
    """The wall term keeps social-force humans out of obstacles: in these sparse scenes not even their discs touch."""
    obstacles, trajectory, goals = _walk(policy_name, seed, 200)
    clearance = obstacles.clearance(trajectory)
    assert clearance.min() > 0.3, clearance.min()
    progress = np.linalg.norm(trajectory[0] - goals, axis=-1) - np.linalg.norm(trajectory[-1] - goals, axis=-1)
    assert (progress > 0.5).mean() >= 0.9


@pytest.mark.parametrize("policy_name", ["orca", "orca+fov", "sf"])
def test_policies_read_the_batch_obstacles(policy_name: str) -> None:
    """The policies pass ``batch.obstacles`` and the config's obstacle parameters to the kernels (ORCA with
    CrowdNav's radius margin, ``time_horizon_obst``; social force with ``sf_wall_a``, ``sf_wall_b``)."""
    cfg = HumanConfig(policy=policy_name, time_horizon_obst=3.0, sf_wall_a=7.0, sf_wall_b=0.3)
    obstacles = ObstacleMap(_shapes(4))
    n_copies, n_humans = 2, 8
    batch = WorldBatch(n_copies, 1, n_humans, DT, obstacles)
    rng = np.random.default_rng(0)
    for c in range(n_copies):
        batch.position[c] = _free_points(rng, obstacles, n_humans + 1, 0.4, 0.7)
        batch.goal[c] = _free_points(rng, obstacles, n_humans + 1, 0.4, 0.7)
    batch.velocity[:] = rng.uniform(-0.5, 0.5, batch.velocity.shape)
    batch.radius[:] = 0.3
    batch.v_pref[:] = rng.uniform(0.5, 1.5, batch.v_pref.shape)
    candidate = rng.random((n_copies, n_humans + 1, n_humans + 1)) < 0.8
    got = make_human_policy(cfg, n_copies).velocities(batch, candidate)
    update = np.arange(n_humans + 1) >= 1
    for c in range(n_copies):
        d = batch.goal[c] - batch.position[c]
        if policy_name == "sf":
            pref = d * (batch.v_pref[c] / np.linalg.norm(d, axis=1))[:, None]
            want = social_force_velocities(batch.position[c], batch.velocity[c], pref, batch.radius[c], batch.v_pref[c],
                                           candidate[c], update, a=cfg.sf_a, b=cfg.sf_b, ki=cfg.sf_ki, time_step=DT,
                                           obstacles=obstacles, wall_a=7.0, wall_b=0.3)
        else:
            pref = d * (batch.v_pref[c] / np.maximum(np.linalg.norm(d, axis=1), 1.0))[:, None]
            pref[0] = 0.0
            want = orca_velocities(batch.position[c], batch.velocity[c], pref,
                                   batch.radius[c] + ORCA_RADIUS_EPSILON + cfg.safety_space, batch.v_pref[c],
                                   candidate[c], update, cfg.neighbor_dist, cfg.max_neighbors, cfg.time_horizon, DT,
                                   obstacles=obstacles, time_horizon_obst=3.0)
        np.testing.assert_allclose(got[c], want[1:], rtol=0, atol=1e-12)


@pytest.mark.parametrize("obstacle", [wall((-5.0, 0.0), (5.0, 0.0), 0.02), Circle(center=(0.0, 0.0), radius=0.5)])
@pytest.mark.parametrize("v_pref", [1.0, 3.0])
def test_social_force_human_driven_at_an_obstacle_stays_out(obstacle: Obstacle, v_pref: float) -> None:
    """A social-force human whose goal lies straight behind a thin wall (or a pillar) never gets its centre in,
    even at 3 m/s; at 1 m/s its disc does not even touch."""
    obstacles = ObstacleMap([obstacle])
    p, v, goal = np.array([[0.05, 3.0]]), np.zeros((1, 2)), np.array([0.05, -3.0])
    lowest = np.inf
    for _ in range(200):
        d = goal - p
        v = social_force_velocities(p, v, v_pref * d / np.linalg.norm(d), np.array([0.3]), np.array([v_pref]),
                                    np.ones((1, 1), bool), np.ones(1, bool), a=2.0, b=1.0, ki=1.0, time_step=DT,
                                    obstacles=obstacles)
        p = p + v * DT
        lowest = min(lowest, obstacles.clearance(p)[0])
    assert lowest > (0.3 if v_pref == 1.0 else 0.0), lowest


# --------------------------------------------------------------------------------------------------
# Without obstacles nothing changes
# --------------------------------------------------------------------------------------------------


def test_no_obstacles_gives_the_agents_only_result_bit_for_bit() -> None:
    n = 30
    rng = np.random.default_rng(5)
    p = rng.uniform(-3.0, 3.0, (n, 2))
    v, pv = rng.uniform(-1.0, 1.0, (n, 2)), rng.uniform(-1.2, 1.2, (n, 2))
    r, ms = rng.uniform(0.2, 0.4, n), rng.uniform(0.5, 1.5, n)
    args = (p, v, pv, r, ms, np.ones((n, n), dtype=bool), np.ones(n, dtype=bool), 10.0, 10, TIME_HORIZON, DT)
    plain = orca_velocities(*args)
    assert np.array_equal(orca_velocities(*args, obstacles=None), plain)
    assert np.array_equal(orca_velocities(*args, obstacles=ObstacleMap()), plain)
    assert np.array_equal(orca_velocities(*args, obstacles=ObstacleMap(), time_horizon_obst=1.0), plain)
    # obstacles out of everyone's range (5 s * 1.5 m/s + 0.4 m) add no line: same numbers, through the other kernel
    far = ObstacleMap([box((40.0, 0.0), (1.0, 1.0)), Circle(center=(0.0, -40.0), radius=1.0)])
    assert np.array_equal(orca_velocities(*args, obstacles=far), plain)


def test_social_force_without_obstacles_is_unchanged() -> None:
    n = 12
    rng = np.random.default_rng(2)
    p = rng.uniform(-2.0, 2.0, (n, 2))
    v, pv = rng.uniform(-1.0, 1.0, (n, 2)), rng.uniform(-1.0, 1.0, (n, 2))
    r, ms = np.full(n, 0.3), np.ones(n)
    args = (p, v, pv, r, ms, np.ones((n, n), dtype=bool), np.ones(n, dtype=bool))
    kw = dict(a=2.0, b=1.0, ki=1.0, time_step=DT)
    plain = social_force_velocities(*args, **kw)
    assert np.array_equal(social_force_velocities(*args, **kw, obstacles=None), plain)
    assert np.array_equal(social_force_velocities(*args, **kw, obstacles=ObstacleMap(), wall_a=99.0), plain)
    # the CrowdNav++ formula, written out
    delta = p[:, None, :] - p[None, :, :]
    dist = np.linalg.norm(delta, axis=-1)
    np.fill_diagonal(dist, np.inf)
    push = (2.0 * np.exp((0.6 - dist) / 1.0) / dist)[..., None] * delta
    new = v + (1.0 * (pv - v) + push.sum(axis=1)) * DT
    new *= np.minimum(1.0, 1.0 / np.linalg.norm(new, axis=1))[:, None]
    np.testing.assert_allclose(plain, new, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# Social force wall term
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("obstacle", "position", "normal", "distance"),
    [
        (box((0.0, -1.0), (4.0, 2.0)), (0.5, 0.4), (0.0, 1.0), 0.4),  # above the box's top edge
        (box((0.0, -1.0), (4.0, 2.0)), (2.3, 0.4), (0.6, 0.8), 0.5),  # beyond its corner (2, 0)
        (box((0.0, -1.0), (4.0, 2.0)), (0.5, -0.1), (0.0, 1.0), -0.1),  # just inside: pushed out
        (Circle(center=(0.0, 0.0), radius=1.0), (0.0, -1.5), (0.0, -1.0), 0.5),
    ],
)
def test_social_force_wall_term(obstacle: Obstacle, position: tuple, normal: tuple, distance: float) -> None:
    """A human at rest whose goal is where it stands feels only the wall: ``A_w exp((r - d) / B_w)`` along the
    normal from the nearest point to the human."""
    p = np.array([position])
    zero = np.zeros((1, 2))
    got = social_force_velocities(p, zero, zero, np.array([0.3]), np.array([100.0]), np.ones((1, 1), bool),
                                  np.ones(1, bool), a=2.0, b=1.0, ki=1.0, time_step=DT,
                                  obstacles=ObstacleMap([obstacle]), wall_a=10.0, wall_b=0.2)
    expected = 10.0 * math.exp((0.3 - distance) / 0.2) * DT * np.array(normal)
    np.testing.assert_allclose(got[0], expected, rtol=1e-9, atol=1e-12)


def test_social_force_walls_add_up_and_respect_update() -> None:
    """Between two parallel walls at equal distance the pushes cancel; rows not updated are copied."""
    walls = ObstacleMap([wall((-5.0, 1.0), (5.0, 1.0), 0.2), wall((-5.0, -1.0), (5.0, -1.0), 0.2)])
    p = np.array([[0.0, 0.0], [0.0, 0.5]])
    v = np.array([[0.3, 0.0], [0.0, 0.0]])
    got = social_force_velocities(p, v, v.copy(), np.full(2, 0.3), np.ones(2), np.zeros((2, 2), bool),
                                  np.array([True, False]), a=2.0, b=1.0, ki=1.0, time_step=DT, obstacles=walls)
    np.testing.assert_allclose(got[0], [0.3, 0.0], atol=1e-12)
    assert np.array_equal(got[1], v[1])


def test_orca_human_slides_along_a_wall_it_walks_into() -> None:
    """A lone human aimed obliquely at a wall neither touches it nor stops: it slides along it."""
    obstacles = ObstacleMap([wall((-10.0, 0.0), (10.0, 0.0), 0.2)])
    p = np.array([[0.0, 2.0]])
    v = np.zeros((1, 2))
    goal = np.array([6.0, -3.0])  # behind the wall
    for _ in range(60):
        d = goal - p
        pv = d / np.linalg.norm(d, axis=1, keepdims=True)
        v = orca_velocities(p, v, pv, np.array([0.3]), np.array([1.0]), np.ones((1, 1), bool), np.ones(1, bool),
                            10.0, 10, TIME_HORIZON, DT, obstacles=obstacles)
        p = p + v * DT
        assert obstacles.clearance(p)[0] >= 0.3 - 1e-9
    assert p[0, 0] > 4.0  # it moved along the wall towards the goal's side
    assert 0.3 <= obstacles.clearance(p)[0] <= 0.5


# --------------------------------------------------------------------------------------------------
# Arguments
# --------------------------------------------------------------------------------------------------


def _one_agent() -> tuple:
    return (np.zeros((1, 2)), np.zeros((1, 2)), np.ones((1, 2)), np.full(1, 0.3), np.ones(1), np.ones((1, 1), bool),
            np.ones(1, bool))


@pytest.mark.parametrize("value", [[box((0, 0), (1, 1))], "walls", 3])
def test_bad_obstacles(value: object) -> None:
    with pytest.raises(ValueError, match="obstacles"):
        orca_velocities(*_one_agent(), 1.0, 1, 1.0, 0.25, obstacles=value)
    with pytest.raises(ValueError, match="obstacles"):
        social_force_velocities(*_one_agent(), a=2.0, b=1.0, ki=1.0, time_step=DT, obstacles=value)


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf"), True, "5"])
def test_bad_time_horizon_obst(value: object) -> None:
    obstacles = ObstacleMap([box((3.0, 0.0), (1.0, 1.0))])
    for maybe in (obstacles, None):
        with pytest.raises(ValueError, match="time_horizon_obst"):
            orca_velocities(*_one_agent(), 1.0, 1, 1.0, 0.25, obstacles=maybe, time_horizon_obst=value)


@pytest.mark.parametrize(("name", "value"), [("wall_a", -1.0), ("wall_a", float("inf")), ("wall_b", 0.0),
                                             ("wall_b", float("nan"))])
def test_bad_wall_parameters(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        social_force_velocities(*_one_agent(), a=2.0, b=1.0, ki=1.0, time_step=DT, **{name: value})


@pytest.mark.parametrize(("name", "value"), [("time_horizon_obst", 0.0), ("time_horizon_obst", 2e3),
                                             ("sf_wall_a", -1.0), ("sf_wall_b", 0.0)])
def test_bad_human_config_fields(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"human.{name}"):
        HumanConfig(**{name: value})


def test_human_config_obstacle_defaults() -> None:
    cfg = HumanConfig()
    assert (cfg.time_horizon_obst, cfg.sf_wall_a, cfg.sf_wall_b) == (5.0, 10.0, 0.2)
