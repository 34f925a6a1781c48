"""ORCA kernel: RVO2 reference replay, agreement with the ``pyrvo`` wheel (RVO2 2.0.3) and properties.

RVO2 computes in float32 and this kernel in float64. Inputs given to both are rounded to float32 first,
so both start from identical numbers; the remaining differences come from float32 rounding inside RVO2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from multicrowdnav.humans import orca
from multicrowdnav.humans.orca import orca_velocities

from .conftest import require_dev
from .helpers import load_script

#: RVO2's own run of the scenario, shipped with the tests (``tests/data/make_rvo2_reference.py`` remakes it
#: from the pyrvo wheel, bit for bit: ``test_shipped_reference_is_rvo2s_run``)
FIXTURE = Path(__file__).resolve().parent / "data" / "rvo2_circle20.npz"

#: the script that makes the fixture: the parameters of its run are this module's
REFERENCE = load_script(FIXTURE.with_name("make_rvo2_reference.py"), "make_rvo2_reference")
# Parameters of the fixture run (RVO2's time horizon for obstacles and the preferred speed are not used here).
DT, NEIGHBOR_DIST, MAX_NEIGHBORS, TIME_HORIZON, _, RADIUS, MAX_SPEED, _ = REFERENCE.PARAMS


@pytest.fixture(scope="module")
def circle() -> dict[str, np.ndarray]:
    with np.load(FIXTURE) as data:
        return {key: data[key] for key in data.files}


def test_shipped_reference_is_rvo2s_run(circle: dict[str, np.ndarray]) -> None:
    """The shipped reference is what RVO2 (the pyrvo wheel) computes for the scenario today: bit for bit on the
    x86-64 machines it was checked on; within 1e-4 (m, m/s) wherever the wheel's float32 arithmetic is compiled
    otherwise (e.g. with fused multiply-adds), far below the 1e-3 m that the comparisons with our ORCA allow."""
    require_dev("pyrvo")
    fresh = REFERENCE.run()
    assert sorted(fresh) == sorted(circle)
    for key, value in fresh.items():
        if value.dtype.kind == "U":
            assert list(value) == list(circle[key]), key
        elif not np.array_equal(value, circle[key]):
            np.testing.assert_allclose(value, circle[key], rtol=0, atol=1e-4, err_msg=key)


def _f32(a: np.ndarray) -> np.ndarray:
    """Round to float32 and widen back, so RVO2 and this kernel see the same numbers."""
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def _all(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.ones((n, n), dtype=bool), np.ones(n, dtype=bool)


def _circle_step(p: np.ndarray, v: np.ndarray, pv: np.ndarray) -> np.ndarray:
    n = len(p)
    cand, upd = _all(n)
    return orca_velocities(
        p, v, pv, np.full(n, RADIUS), np.full(n, MAX_SPEED), cand, upd,
        NEIGHBOR_DIST, MAX_NEIGHBORS, TIME_HORIZON, DT,
    )  # fmt: skip


def _pref_velocity(goal: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The fixture's preferred velocity: unit speed towards the goal, slowed so as not to overshoot."""
    d = goal - p
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        pv = d * np.minimum(1.0, dist / DT) / dist
    return np.where(dist > 0.0, pv, 0.0)


def _min_pair_distance(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    return float(d[np.triu_indices(len(p), 1)].min())


def _min_gap(p: np.ndarray, r: np.ndarray) -> float:
    """Smallest centre distance minus combined radius over all pairs [m]."""
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1) - (r[:, None] + r[None, :])
    return float(d[np.triu_indices(len(p), 1)].min())


# --------------------------------------------------------------------------------------------------
# Reference fixture
# --------------------------------------------------------------------------------------------------


def test_one_step_replay_matches_rvo2(circle: dict[str, np.ndarray]) -> None:
    pos, vel, pref = circle["positions"], circle["velocities"], circle["pref_velocities"]
    errors = np.empty(len(pref))
    for k in range(len(pref)):
        # RVO2 stored the preferred velocity as float32.
        new_v = _circle_step(pos[k], vel[k], _f32(pref[k]))
        errors[k] = np.abs(new_v - vel[k + 1]).max()
        # Positions follow as RVO2 integrates them (float32 there, hence the rounding allowance).
        new_p = pos[k] + new_v * DT
        assert np.abs(new_p - pos[k + 1]).max() <= 1e-4 * DT + 1e-5, f"step {k}"
    worst = int(errors.argmax())
    assert errors.max() <= 1e-4, f"step {worst}: max |v - v_rvo2| = {errors.max():.2e} m/s"


def _circle_free_run(p0: np.ndarray, goals: np.ndarray, steps: int = 100) -> np.ndarray:
    """Run the fixture's scenario with this kernel; returns the (steps + 1, n, 2) trajectory [m]."""
    p = p0.copy()
    v = np.zeros_like(p)
    traj = [p.copy()]
    for _ in range(steps):
        v = _circle_step(p, v, _pref_velocity(goals, p))
        p = p + v * DT
        traj.append(p.copy())
    return np.array(traj)


def test_free_run_first_steps_match_rvo2(circle: dict[str, np.ndarray]) -> None:
    traj = _circle_free_run(circle["positions"][0], circle["goals"], steps=5)
    assert np.abs(traj - circle["positions"][:6]).max() <= 1e-3


@pytest.mark.parametrize("seed", range(3))
def test_free_run_statistics_match_rvo2(circle: dict[str, np.ndarray], seed: int) -> None:
    """Aggregate statistics of 100 free-run steps.

    The start is moved by N(0, 1e-6) m. From the exact, nearly symmetric start the crowd can lock up in
    the centre for good, and whether it does depends on rounding noise: RVO2 (float32) escapes from the
    fixture's start but locks up from the same circle rotated by 0.2 or 0.3 rad, this float64 kernel
    locks up at 0 and 0.3 rad and escapes at 0.2 rad. With the 1e-6 m perturbation both escape; RVO2
    runs perturbed so arrive between steps 52 and 91 with mean arrival steps 67-76 (the fixture's own
    run, 61-95 with mean 77.5, escaped late).
    """
    goals = circle["goals"]
    rng = np.random.default_rng(seed)
    traj = _circle_free_run(circle["positions"][0] + rng.normal(0.0, 1e-6, goals.shape), goals)
    assert np.isfinite(traj).all()
    dist_to_goal = np.linalg.norm(traj - goals, axis=2)
    assert dist_to_goal[-1].max() <= 1e-2
    min_dist = min(_min_pair_distance(q) for q in traj)
    assert 0.5 <= min_dist <= 0.6, min_dist
    arrival = np.argmax(dist_to_goal < 1e-3, axis=0)
    assert (arrival > 40).all()
    assert 60 <= arrival.mean() <= 80, arrival


def test_circle_crowd_stays_nearly_collision_free(circle: dict[str, np.ndarray]) -> None:
    goals = circle["goals"]
    p = circle["init_positions_float64"].copy()
    v = np.zeros_like(p)
    r = np.full(len(p), RADIUS)
    for _ in range(100):
        v = _circle_step(p, v, _pref_velocity(goals, p))
        assert np.linalg.norm(v, axis=1).max() <= MAX_SPEED + 1e-9
        p = p + v * DT
        assert _min_gap(p, r) > -0.05


# --------------------------------------------------------------------------------------------------
# Live oracle: the pyrvo wheel (RVO2 2.0.3)
# --------------------------------------------------------------------------------------------------


def _rvo2(
    p: np.ndarray,
    v: np.ndarray,
    pv: np.ndarray,
    r: np.ndarray,
    ms: np.ndarray,
    neighbor_dist: float,
    max_neighbors: int,
    time_horizon: float = TIME_HORIZON,
    dt: float = DT,
) -> object:
    """One RVO2 ``doStep`` from the given state; returns the simulator (for velocities, lines...)."""
    pyrvo = require_dev("pyrvo")
    sim = pyrvo.RVOSimulator(dt, neighbor_dist, max_neighbors, time_horizon, time_horizon, 0.3, 1.0)
    for i in range(len(p)):
        sim.add_agent(
            (p[i, 0], p[i, 1]), neighbor_dist, max_neighbors, time_horizon, time_horizon,
            float(r[i]), float(ms[i]), (v[i, 0], v[i, 1]),
        )  # fmt: skip
        sim.set_agent_pref_velocity(i, (pv[i, 0], pv[i, 1]))
    sim.do_step()
    return sim


def _rvo2_velocities(sim: object) -> np.ndarray:
    return np.array([sim.get_agent_velocity(i).to_tuple() for i in range(sim.get_num_agents())])


def _rvo2_lines(sim: object, i: int) -> np.ndarray:
    """RVO2's ORCA lines of agent ``i`` as (m, 4) ``(point, direction)`` rows."""
    rows = []
    for j in range(sim.get_agent_num_orca_lines(i)):
        direction, point = sim.get_agent_orca_line(i, j)
        rows.append((point[0], point[1], direction[0], direction[1]))
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


def _scene(
    seed: int, n: int, box: float, min_sep: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Random agents in a ``box`` x ``box`` square (float32-exact values).

    :return: positions, velocities, preferred velocities, radii, max speeds
    """
    rng = np.random.default_rng(seed)
    pts: list[np.ndarray] = []
    while len(pts) < n:
        q = rng.uniform(-box / 2, box / 2, 2)
        if all(np.linalg.norm(q - o) > min_sep for o in pts):
            pts.append(q)
    p = _f32(np.array(pts))
    v = _f32(rng.uniform(-1.0, 1.0, (n, 2)))
    pv = _f32(rng.uniform(-1.2, 1.2, (n, 2)))
    r = _f32(rng.uniform(0.2, 0.4, n))
    ms = _f32(rng.uniform(0.5, 1.5, n))
    return p, v, pv, r, ms


def _max_violation(lines: np.ndarray, vel: np.ndarray) -> float:
    """Largest signed distance by which ``vel`` lies on the forbidden side of any line [m/s]."""
    if len(lines) == 0:
        return 0.0
    viol = lines[:, 2] * (lines[:, 1] - vel[1]) - lines[:, 3] * (lines[:, 0] - vel[0])
    return max(0.0, float(viol.max()))


def _compare_scene(
    p: np.ndarray, v: np.ndarray, pv: np.ndarray, r: np.ndarray, ms: np.ndarray, nd: float, mn: int
) -> tuple[int, int, int]:
    """Compare neighbours, lines and velocities with RVO2 for every agent of a scene.

    Neighbour lists and ORCA lines must agree (1e-5). Velocities must agree to 1e-4 wherever the 2-D
    linear program is feasible. Where it is not, RVO2's float32 fallback LP (which intersects nearly
    parallel lines far from the origin and then loses most digits) may differ; every such difference must
    be one where our velocity respects the speed limit and is at least as good as RVO2's by the fallback's
    own objective (the largest violation), or RVO2's velocity breaks its speed limit.

    :return: (agents, agents needing the fallback LP, agents differing by more than 1e-4)
    """
    n = len(p)
    sim = _rvo2(p, v, pv, r, ms, nd, mn)
    ref = _rvo2_velocities(sim)
    cand, upd = _all(n)
    got = orca_velocities(p, v, pv, r, ms, cand, upd, nd, mn, TIME_HORIZON, DT)
    assert np.isfinite(got).all()
    m = min(mn, n - 1)
    nb_index = np.empty(m, dtype=np.int64)
    nb_dist = np.empty(m)
    lines = np.empty((m, 4))
    n_fallback = n_diff = 0
    for i in range(n):
        count = orca._select_neighbors(i, p, cand, nd * nd, nb_index, nb_dist)
        ref_nb = [sim.get_agent_agent_neighbor(i, j) for j in range(sim.get_agent_num_agent_neighbors(i))]
        assert list(nb_index[:count]) == ref_nb, f"agent {i}"
        n_lines = orca._build_orca_lines(i, p, v, r, nb_index, count, 1 / TIME_HORIZON, 1 / DT, lines, 0.5)
        ref_lines = _rvo2_lines(sim, i)
        np.testing.assert_allclose(lines[:n_lines], ref_lines, rtol=0, atol=1e-5, err_msg=f"agent {i}")
        fail, _, _ = orca._linear_program2(lines, n_lines, ms[i], pv[i, 0], pv[i, 1], False)
        error = np.abs(got[i] - ref[i]).max()
        if fail == n_lines:
            assert error <= 1e-4, f"agent {i} (feasible LP): {error:.2e}"
            continue
        n_fallback += 1
        if error > 1e-4:
            n_diff += 1
            assert np.linalg.norm(got[i]) <= ms[i] + 1e-9
            ours, theirs = _max_violation(lines[:n_lines], got[i]), _max_violation(lines[:n_lines], ref[i])
            rvo2_too_fast = np.linalg.norm(ref[i]) > ms[i] * (1 + 1e-6)
            assert ours <= theirs + 1e-6 or rvo2_too_fast, f"agent {i}: {ours} vs {theirs}"
    return n, n_fallback, n_diff


@pytest.mark.parametrize("seed", range(8))
def test_sparse_random_scenes_match_rvo2(seed: int) -> None:
    p, v, pv, r, ms = _scene(seed, 20, 20.0)
    n, n_fallback, n_diff = _compare_scene(p, v, pv, r, ms, 5.0, 10)
    assert n_diff == 0


def test_dense_random_scenes_match_rvo2() -> None:
    """30 agents in 4 m x 4 m, random velocities: many overlaps and infeasible programs."""
    totals = np.zeros(3, dtype=int)
    for seed in range(12):
        for min_sep in (0.0, 0.62):
            totals += _compare_scene(*_scene(seed, 30, 4.0, min_sep), 10.0, 10)
    n, n_fallback, n_diff = totals
    assert n_fallback > n // 4  # the fallback LP is really exercised
    assert n_diff <= 0.02 * n_fallback, totals


@pytest.mark.parametrize("max_neighbors", [0, 1, 3])
def test_max_neighbors_truncation_matches_rvo2(max_neighbors: int) -> None:
    for seed in range(3):
        _, _, n_diff = _compare_scene(*_scene(100 + seed, 30, 6.0, 0.62), 3.0, max_neighbors)
        assert n_diff == 0


def test_no_neighbours_gives_clipped_preferred_velocity() -> None:
    p, v, pv, r, ms = _scene(7, 10, 4.0)
    cand, upd = _all(10)
    got = orca_velocities(p, v, pv, r, ms, cand, upd, 5.0, 0, TIME_HORIZON, DT)
    speed = np.linalg.norm(pv, axis=1, keepdims=True)
    np.testing.assert_allclose(got, pv * np.minimum(1.0, ms[:, None] / speed), atol=1e-12)


def test_candidate_mask_equals_rvo2_without_the_masked_agents() -> None:
    n = 25
    p, v, pv, r, ms = _scene(11, n, 5.0, 0.62)
    rng = np.random.default_rng(0)
    cand = rng.random((n, n)) < 0.6
    got = orca_velocities(p, v, pv, r, ms, cand, np.ones(n, dtype=bool), 10.0, 5, TIME_HORIZON, DT)
    for i in range(n):
        keep = np.flatnonzero(cand[i] | (np.arange(n) == i))
        sim = _rvo2(p[keep], v[keep], pv[keep], r[keep], ms[keep], 10.0, 5)
        ref = _rvo2_velocities(sim)[int(np.flatnonzero(keep == i)[0])]
        np.testing.assert_allclose(got[i], ref, rtol=0, atol=1e-4, err_msg=f"agent {i}")
    # The diagonal is ignored.
    cand_diag = cand.copy()
    np.fill_diagonal(cand_diag, True)
    again = orca_velocities(p, v, pv, r, ms, cand_diag, np.ones(n, dtype=bool), 10.0, 5, TIME_HORIZON, DT)
    np.testing.assert_array_equal(again, got)


def test_update_mask() -> None:
    n = 20
    p, v, pv, r, ms = _scene(3, n, 5.0)
    cand, upd = _all(n)
    full = orca_velocities(p, v, pv, r, ms, cand, upd, 10.0, 10, TIME_HORIZON, DT)
    mask = np.arange(n) % 3 == 0
    part = orca_velocities(p, v, pv, r, ms, cand, mask, 10.0, 10, TIME_HORIZON, DT)
    np.testing.assert_array_equal(part[mask], full[mask])
    np.testing.assert_array_equal(part[~mask], v[~mask])
    none = orca_velocities(p, v, pv, r, ms, cand, np.zeros(n, dtype=bool), 10.0, 10, TIME_HORIZON, DT)
    np.testing.assert_array_equal(none, v)
    assert none is not v


def test_coincident_agents_give_finite_velocities() -> None:
    n = 6
    p = np.zeros((n, 2))
    p[3:] = [[1.0, 0.0], [1.0, 0.0], [1.0, 0.2]]
    v = np.zeros((n, 2))
    v[1] = [0.5, 0.0]  # at the same spot as 0 and 2 but moving: its pairs keep a defined line
    pv = np.tile([1.0, 0.5], (n, 1))
    r, ms = np.full(n, 0.3), np.ones(n)
    cand, upd = _all(n)
    got = orca_velocities(p, v, pv, r, ms, cand, upd, 10.0, 10, TIME_HORIZON, DT)
    assert np.isfinite(got).all()
    assert (np.linalg.norm(got, axis=1) <= 1.0 + 1e-12).all()
    # RVO2 builds NaN lines for the undefined pairs, which its comparisons ignore: same velocities.
    ref = _rvo2_velocities(_rvo2(p, v, pv, r, ms, 10.0, 10))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-5)
    # A lone coincident pair at rest: no usable line, both keep their preferred velocity.
    two = orca_velocities(
        np.zeros((2, 2)), np.zeros((2, 2)), pv[:2], r[:2], ms[:2], *_all(2), 10.0, 10, TIME_HORIZON, DT
    )
    np.testing.assert_allclose(two, pv[:2] / np.linalg.norm(pv[:2], axis=1, keepdims=True))


@pytest.mark.parametrize("seed", range(3))
def test_random_crowd_stays_nearly_collision_free(seed: int) -> None:
    n = 20
    rng = np.random.default_rng(seed)
    p, _, _, r, ms = _scene(seed, n, 8.0, 0.85)
    goals = rng.uniform(-4.0, 4.0, (n, 2))
    v = np.zeros((n, 2))
    cand, upd = _all(n)
    for _ in range(100):
        pv = _pref_velocity(goals, p) * ms[:, None]
        v = orca_velocities(p, v, pv, r, ms, cand, upd, 10.0, 10, TIME_HORIZON, DT)
        assert np.isfinite(v).all()
        p = p + v * DT
        assert _min_gap(p, r) > -0.05


def test_input_validation() -> None:
    p, v, pv, r, ms = _scene(0, 4, 4.0)
    cand, upd = _all(4)
    args = [p, v, pv, r, ms, cand, upd, 10.0, 10, TIME_HORIZON, DT]
    names = ["position", "velocity", "pref_velocity", "radius", "max_speed", "candidate", "update"]
    for index, name in enumerate(names):
        bad = list(args)
        bad[index] = np.zeros((3, 3))
        with pytest.raises(ValueError, match=name):
            orca_velocities(*bad)
    for index, name, value in [
        (7, "neighbor_dist", -1.0),
        (8, "max_neighbors", -1),
        (8, "max_neighbors", 2.5),
        (9, "time_horizon", 0.0),
        (10, "time_step", float("nan")),
    ]:
        bad = list(args)
        bad[index] = value
        with pytest.raises(ValueError, match=name):
            orca_velocities(*bad)
    # Other dtypes and layouts are converted.
    got = orca_velocities(p.astype(np.float32), v.T.copy().T, pv, r, ms, cand.astype(int), upd, 10.0, 10, 5, 0.25)
    np.testing.assert_allclose(got, orca_velocities(*args))


@pytest.mark.parametrize("responsibility", [0.5, 1.0])
def test_full_responsibility_clears_a_neighbour_that_does_not_react(responsibility: float) -> None:
    """Only agent 0 is updated, agent 1 keeps its velocity: with responsibility 1 the new relative velocity
    leaves the truncated velocity obstacle (no contact within the horizon); with ORCA's 0.5 it only goes half way."""
    position = np.array([[0.0, 0.0], [4.0, 0.3]])
    velocity = np.array([[1.0, 0.0], [-1.0, 0.0]])  # head-on, offset less than the combined radius
    radius = np.array([0.5, 0.5])
    new = orca_velocities(position, velocity, velocity.copy(), radius, np.array([2.0, 2.0]), np.ones((2, 2), bool),
                          np.array([True, False]), 10.0, 10, 5.0, 0.25, responsibility=responsibility)
    assert np.array_equal(new[1], velocity[1])
    times = np.linspace(0.0, 5.0, 2001)[:, None]
    gap = np.linalg.norm((position[1] + times * new[1]) - (position[0] + times * new[0]), axis=1).min()
    if responsibility == 1.0:
        assert gap >= 1.0 - 1e-6
    else:
        assert gap < 0.99
    if responsibility == 0.5:  # the default is ORCA's half
        default = orca_velocities(position, velocity, velocity.copy(), radius, np.array([2.0, 2.0]),
                                  np.ones((2, 2), bool), np.array([True, False]), 10.0, 10, 5.0, 0.25)
        assert np.array_equal(default, new)


@pytest.mark.parametrize("value", [0.0, -0.5, 1.01, float("nan")])
def test_bad_responsibility(value: float) -> None:
    with pytest.raises(ValueError, match="responsibility"):
        orca_velocities(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), np.ones(1), np.ones(1),
                        np.ones((1, 1), bool), np.ones(1, bool), 1.0, 1, 1.0, 0.25, responsibility=value)


#: compared bit for bit (or against a committed fixture): rerun under other CPU kernels by .ci/run
pytestmark = pytest.mark.exact
