"""A clairvoyant reference planner: it reads the humans' future from the simulator (**privileged**).

:class:`OracleController` (the built-in controller ``oracle``) gives each cell of an evaluation its limit: in the
paper's protocol the humans ignore the robots (``human.see_robots=False``), so their trajectories in an episode are
fixed by its seed, whatever the robots do. The oracle reads them ahead
(:meth:`multicrowdnav.MultiCrowdNavEnv.human_future`, a copy of the engine stepped forward) and plans every robot's
whole episode before its first step. Where it fails, a policy that perceives the same scene can hardly succeed.
It is never a policy for a real robot: it knows what no sensor can.

The search (:func:`plan_robot`) is an A* over ``(x, y, t)``: the env's time step, a fixed set of velocities
(``directions`` headings at each fraction ``speeds`` of the robot's ``v_pref``, plus standing still), a collision
check of every move against every human and every robot planned before (surface distance >= 0 at the end of the
step, the env's rule, and by default along the whole step too: no passing through anyone between two steps) and
against the walls (the env's ``clearance - radius >= 0``). It minimises the number of steps to the goal (the
env's rule: closer to it than the robot's radius), then, as a tie-break, the steps with an intrusion (the env's:
within ``reward.discomfort_dist`` of a human or inside a human's constant-velocity prediction). States are merged
per ``cell`` and step (the first one expanded keeps the cell), so it is optimal over its moves up to that
resolution, not over every continuous path.

Several robots: prioritised planning in index order (``robot_0`` first, each later robot avoiding the humans and
the trajectories of the robots before it, their motion after their goal included, as ``finished_robot_motion``
moves them). This is a strong reference, not a proof of optimality: another order, or a joint search, can do
better, and a robot that the order leaves without a collision-free path is not re-planned jointly.

Where no collision-free path reaches the goal within ``max_steps``, the robot follows the collision-free plan that
lasts longest (then ends nearest to the goal), then stands still.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numba
import numpy as np

from multicrowdnav.config import MultiCrowdNavConfig
from multicrowdnav.obstacles import point_clearance
from multicrowdnav.world import goal_velocity

#: the 8-connected grid's largest overestimate of a Euclidean distance (at 22.5 degrees): the field's distances
#: are divided by it to stay a lower bound
_OCTILE_OVERESTIMATE = math.sqrt(4.0 - 2.0 * math.sqrt(2.0))
#: A* stops after this many expansions per robot (then it keeps its best partial plan)
MAX_EXPANSIONS = 1_000_000


def move_set(v_pref: float, directions: int = 16, speeds: Sequence[float] = (1.0, 0.5)) -> np.ndarray:
    """The oracle's velocities: standing still, then ``directions`` headings (from +x, counter-clockwise) at each
    fraction of ``v_pref`` in ``speeds``.

    Each velocity is float32-representable and a hair under ``v_pref`` (factor 1 - 1e-6), so that the env's
    speed clip leaves it bit for bit as planned, whether it arrives as float32 or float64.

    :param v_pref: the robot's speed limit [m/s]
    :param directions: number of headings, >= 4
    :param speeds: fractions of ``v_pref``, each in (0, 1]
    :return: (1 + directions * len(speeds), 2) float64 velocities [m/s]
    """
    if isinstance(directions, bool) or not isinstance(directions, int) or directions < 4:
        raise ValueError(f"directions={directions!r} must be an integer >= 4")
    if not speeds or any(not (0.0 < float(s) <= 1.0) for s in speeds):
        raise ValueError(f"speeds={tuple(speeds)!r} must be fractions of v_pref in (0, 1], at least one")
    angles = 2.0 * np.pi * np.arange(directions) / directions
    unit = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    unit[np.abs(unit) < 1e-12] = 0.0  # exact axes: a 4-direction set stays on a lattice
    rows = [np.zeros((1, 2))] + [unit * (float(s) * v_pref * (1.0 - 1e-6)) for s in speeds]
    return np.concatenate(rows).astype(np.float32).astype(np.float64)


# ---------------------------------------------------------------------- the search (numba)
@numba.njit(cache=True)
def _distance_field(free: np.ndarray, goal_x: int, goal_y: int, cell: float) -> np.ndarray:
    """8-connected Dijkstra distances [m] from the goal cell over the free cells (inf elsewhere)."""
    nx, ny = free.shape
    dist = np.full((nx, ny), np.inf)
    if goal_x < 0 or goal_y < 0 or goal_x >= nx or goal_y >= ny:
        return dist
    dist[goal_x, goal_y] = 0.0
    heap = [(0.0, goal_x, goal_y)]
    diagonal = cell * math.sqrt(2.0)
    while len(heap) > 0:
        d, x, y = heapq.heappop(heap)
        if d > dist[x, y]:
            continue
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                if dx == 0 and dy == 0:
                    continue
                u = x + dx
                v = y + dy
                if u < 0 or v < 0 or u >= nx or v >= ny or not free[u, v]:
                    continue
                nd = d + (diagonal if dx != 0 and dy != 0 else cell)
                if nd < dist[u, v]:
                    dist[u, v] = nd
                    heapq.heappush(heap, (nd, u, v))
    return dist


@numba.njit(cache=True)
def _closest_approach(ax: float, ay: float, bx: float, by: float) -> float:
    """Smallest norm of ``a + s (b - a)`` over ``s`` in [0, 1] (the gap of two entities moving straight)."""
    dx = bx - ax
    dy = by - ay
    dd = dx * dx + dy * dy
    s = 0.0
    if dd > 0.0:
        s = min(1.0, max(0.0, -(ax * dx + ay * dy) / dd))
    px = ax + s * dx
    py = ay + s * dy
    return math.sqrt(px * px + py * py)


@numba.njit(cache=True)
def _heuristic(x: float, y: float, goal: np.ndarray, radius: float, step_length: float, field: np.ndarray,
               field_origin: np.ndarray, field_cell: float) -> float:
    """A lower bound on the steps from ``(x, y)`` to the goal: the straight line, or the wall-aware field."""
    d = math.sqrt((x - goal[0]) ** 2 + (y - goal[1]) ** 2)
    if field.shape[0] > 0:
        i = int(math.floor((x - field_origin[0]) / field_cell))
        j = int(math.floor((y - field_origin[1]) / field_cell))
        if 0 <= i < field.shape[0] and 0 <= j < field.shape[1] and np.isfinite(field[i, j]):
            around = field[i, j] / _OCTILE_OVERESTIMATE - 2.0 * field_cell  # centre offsets of both cells
            d = max(d, around)
    return max(0.0, math.ceil((d - radius) / step_length - 1e-9))


@numba.njit(cache=True)
def _search(start: np.ndarray, goal: np.ndarray, radius: float, moves: np.ndarray, dt: float,
            mover_position: np.ndarray, mover_radius: np.ndarray, n_humans: int, predictions: np.ndarray,
            discomfort: float, walls: tuple, has_walls: bool, field: np.ndarray, field_origin: np.ndarray,
            field_cell: float, box_origin: np.ndarray, cell: float, nx: int, ny: int, continuous: bool,
            max_expansions: int) -> tuple:
    """A* over (x, y, t) (see :func:`plan_robot` for the arguments). Returns ``(moves, reached, expansions)``."""
    vertex, next_vertex, polygon_start, circle_center, circle_radius = walls
    n_steps = mover_position.shape[0] - 1
    n_movers = mover_radius.shape[0]
    n_pred = predictions.shape[2]
    step_length = 0.0
    for m in range(moves.shape[0]):
        step_length = max(step_length, math.sqrt(moves[m, 0] ** 2 + moves[m, 1] ** 2) * dt)
    capacity = 1 << 16
    node_x = np.empty(capacity)
    node_y = np.empty(capacity)
    node_t = np.empty(capacity, dtype=np.int64)
    node_parent = np.empty(capacity, dtype=np.int64)
    node_move = np.empty(capacity, dtype=np.int64)
    node_intrusion = np.empty(capacity, dtype=np.int64)
    closed = np.zeros((n_steps + 1, nx, ny), dtype=np.bool_)
    node_x[0] = start[0]
    node_y[0] = start[1]
    node_t[0] = 0
    node_parent[0] = -1
    node_move[0] = -1
    node_intrusion[0] = 0
    n_nodes = 1
    h0 = _heuristic(start[0], start[1], goal, radius, step_length, field, field_origin, field_cell)
    heap = [(h0, np.int64(0), h0, np.int64(0))]
    best = 0
    best_t = 0
    best_h = h0
    expansions = 0
    while len(heap) > 0 and expansions < max_expansions:
        _, intrusion, h, node = heapq.heappop(heap)
        x = node_x[node]
        y = node_y[node]
        t = node_t[node]
        i = int(math.floor((x - box_origin[0]) / cell))
        j = int(math.floor((y - box_origin[1]) / cell))
        if closed[t, i, j]:
            continue
        closed[t, i, j] = True
        expansions += 1
        if t > 0 and (x - goal[0]) ** 2 + (y - goal[1]) ** 2 < radius * radius:
            return _trace(node, node_parent, node_move), True, expansions
        if t > best_t or (t == best_t and h < best_h):
            best_t = t
            best_h = h
            best = node
        if t == n_steps:
            continue
        for m in range(moves.shape[0]):
            nx_ = x + moves[m, 0] * dt  # the env's integration, bit for bit
            ny_ = y + moves[m, 1] * dt
            ci = int(math.floor((nx_ - box_origin[0]) / cell))
            cj = int(math.floor((ny_ - box_origin[1]) / cell))
            if ci < 0 or cj < 0 or ci >= nx or cj >= ny or closed[t + 1, ci, cj]:
                continue
            if has_walls:
                gap = point_clearance(nx_, ny_, vertex, next_vertex, polygon_start, circle_center, circle_radius)
                if gap - radius < 0.0:
                    continue
                if continuous:
                    mid = point_clearance(0.5 * (x + nx_), 0.5 * (y + ny_), vertex, next_vertex, polygon_start,
                                          circle_center, circle_radius)
                    if mid - radius < 0.0:
                        continue
            hit = False
            intrudes = False
            for k in range(n_movers):
                ex = mover_position[t + 1, k, 0] - nx_
                ey = mover_position[t + 1, k, 1] - ny_
                end_gap = math.sqrt(ex * ex + ey * ey) - mover_radius[k] - radius
                if end_gap < 0.0:
                    hit = True
                    break
                if continuous:
                    sx = mover_position[t, k, 0] - x
                    sy = mover_position[t, k, 1] - y
                    jump = ((mover_position[t + 1, k, 0] - mover_position[t, k, 0]) ** 2
                            + (mover_position[t + 1, k, 1] - mover_position[t, k, 1]) ** 2)
                    # a human given a new start (a jump, not a step) is only checked where it lands
                    if jump < 1.0 and _closest_approach(sx, sy, ex, ey) < mover_radius[k] + radius:
                        hit = True
                        break
                if k < n_humans and not intrudes:
                    if end_gap < discomfort:
                        intrudes = True
                    else:
                        reach = mover_radius[k] + radius
                        for p in range(n_pred):
                            px = predictions[t + 1, k, p, 0] - nx_
                            py = predictions[t + 1, k, p, 1] - ny_
                            if px * px + py * py < reach * reach:
                                intrudes = True
                                break
            if hit:
                continue
            if n_nodes == capacity:
                capacity *= 2
                node_x = _grow(node_x, capacity)
                node_y = _grow(node_y, capacity)
                node_t = _grow(node_t, capacity)
                node_parent = _grow(node_parent, capacity)
                node_move = _grow(node_move, capacity)
                node_intrusion = _grow(node_intrusion, capacity)
            child = n_nodes
            n_nodes += 1
            node_x[child] = nx_
            node_y[child] = ny_
            node_t[child] = t + 1
            node_parent[child] = node
            node_move[child] = m
            node_intrusion[child] = intrusion + (1 if intrudes else 0)
            hc = _heuristic(nx_, ny_, goal, radius, step_length, field, field_origin, field_cell)
            heapq.heappush(heap, (t + 1 + hc, node_intrusion[child], hc, np.int64(child)))
    return _trace(best, node_parent, node_move), False, expansions


@numba.njit(cache=True)
def _grow(array: np.ndarray, capacity: int) -> np.ndarray:
    out = np.empty(capacity, dtype=array.dtype)
    out[: array.shape[0]] = array
    return out


@numba.njit(cache=True)
def _trace(node: int, parent: np.ndarray, move: np.ndarray) -> np.ndarray:
    length = 0
    n = node
    while parent[n] >= 0:
        length += 1
        n = parent[n]
    out = np.empty(length, dtype=np.int64)
    n = node
    for k in range(length - 1, -1, -1):
        out[k] = move[n]
        n = parent[n]
    return out


# ---------------------------------------------------------------------- one robot
def plan_robot(
    start: np.ndarray,
    goal: np.ndarray,
    radius: float,
    moves: np.ndarray,
    time_step: float,
    mover_position: np.ndarray,
    mover_radius: np.ndarray,
    n_humans: int,
    predictions: np.ndarray | None = None,
    discomfort_dist: float = 0.2,
    obstacles: Any = None,
    cell: float = 0.1,
    continuous: bool = True,
    max_expansions: int = MAX_EXPANSIONS,
) -> tuple[np.ndarray, bool, int]:
    """The fastest collision-free plan of one robot among known moving discs and walls (A* over (x, y, t)).

    :param start: (2,) the robot's position at step 0 [m]
    :param goal: (2,) its goal [m]; reached closer than ``radius`` (the env's rule)
    :param radius: the robot's radius [m]
    :param moves: (M, 2) the velocities it may take each step [m/s] (:func:`move_set`)
    :param time_step: the env's step [s]
    :param mover_position: (S + 1, N, 2) the positions of the discs to avoid at steps 0..S [m], humans first;
        S is the horizon in steps
    :param mover_radius: (N,) their radii [m]
    :param n_humans: how many of the first movers are humans (they count for intrusion)
    :param predictions: (S + 1, n_humans, K, 2) the humans' constant-velocity predictions at each step [m] (the
        env's ``in_human_path``); None: none
    :param discomfort_dist: ``reward.discomfort_dist`` [m]
    :param obstacles: the scene's :class:`~multicrowdnav.obstacles.ObstacleMap` (None or empty: no walls)
    :param cell: states closer than this in both axes at the same step are merged [m]
    :param continuous: also check every move along the whole step (no passing through a disc between two steps,
        no cutting a wall's corner), not only where it ends
    :param max_expansions: search budget; when spent, the best partial plan is returned
    :return: ``(plan, reached, expansions)``: the (L,) move indices, whether the plan ends at the goal (else it is
        the collision-free plan that lasts longest, then ends nearest to the goal), the states expanded
    """
    start = np.asarray(start, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    mover_position = np.ascontiguousarray(mover_position, dtype=np.float64)
    n_steps = mover_position.shape[0] - 1
    if predictions is None or n_humans == 0:
        predictions = np.zeros((n_steps + 1, max(n_humans, 0), 0, 2))
    has_walls = obstacles is not None and not obstacles.empty
    if has_walls:
        walls = obstacles.kernel_arrays()
        x0, y0, x1, y1 = obstacles.bounds()
    else:
        walls = (np.zeros((0, 2)), np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros((0, 2)),
                 np.zeros(0))
        x0, y0, x1, y1 = math.inf, math.inf, -math.inf, -math.inf
    reach = float(np.max(np.linalg.norm(moves, axis=1))) * time_step * n_steps
    pad = min(max(3.0, 0.5 * float(np.linalg.norm(goal - start))), reach + 1.0)
    low = np.minimum(start, goal) - pad
    high = np.maximum(start, goal) + pad
    if has_walls:  # the whole walled area, as far as the robot could go
        low = np.maximum(np.minimum(low, [x0, y0]), np.minimum(start, goal) - reach - 1.0)
        high = np.minimum(np.maximum(high, [x1, y1]), np.maximum(start, goal) + reach + 1.0)
    # merge coarser in a huge box, so that the closed set stays under ~60 MB
    while True:
        nx, ny = (int(math.ceil((high[k] - low[k]) / cell)) + 1 for k in range(2))
        if nx * ny * (n_steps + 1) <= 60_000_000:
            break
        cell *= 1.25
    field = np.zeros((0, 0))
    field_cell = 0.1
    if has_walls:
        shape = (int(math.ceil((high[0] - low[0]) / field_cell)), int(math.ceil((high[1] - low[1]) / field_cell)))
        ix, iy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        centres = low + (np.stack([ix, iy], axis=-1) + 0.5) * field_cell
        free = obstacles.clearance(centres) >= radius - field_cell  # a lower bound: no cell of a real path is lost
        gx, gy = (int(math.floor((goal[k] - low[k]) / field_cell)) for k in range(2))
        field = _distance_field(free, gx, gy, field_cell)
    plan, reached, expansions = _search(
        start, goal, float(radius), np.ascontiguousarray(moves, dtype=np.float64), float(time_step),
        mover_position, np.ascontiguousarray(mover_radius, dtype=np.float64), int(n_humans),
        np.ascontiguousarray(predictions, dtype=np.float64), float(discomfort_dist), walls, has_walls, field,
        np.asarray(low, dtype=np.float64), field_cell, np.asarray(low, dtype=np.float64), float(cell), nx, ny,
        bool(continuous), int(max_expansions),
    )
    return plan, bool(reached), int(expansions)


def rollout(start: np.ndarray, moves: np.ndarray, plan: np.ndarray, time_step: float) -> np.ndarray:
    """The positions a plan visits, integrated as the env integrates them: (len(plan) + 1, 2) [m]."""
    out = np.empty((len(plan) + 1, 2))
    out[0] = start
    x, y = float(start[0]), float(start[1])
    for k, m in enumerate(plan.tolist()):
        x = x + moves[m, 0] * time_step
        y = y + moves[m, 1] * time_step
        out[k + 1] = (x, y)
    return out


def human_predictions(position: np.ndarray, prev_position: np.ndarray, n_predictions: int) -> np.ndarray:
    """The env's constant-velocity predictions ``p + (k + 1)(p - p_prev)`` at every step: (S + 1, H, K, 2)."""
    delta = position - prev_position
    k = np.arange(1, n_predictions + 1, dtype=np.float64)[None, None, :, None]
    return position[:, :, None, :] + k * delta[:, :, None, :]


# ---------------------------------------------------------------------- the controller
class OracleController:
    """The clairvoyant reference planner, **privileged**: it reads the humans' future from the simulator (see the
    module docstring); never a policy for a real robot.

    It needs the env itself: the evaluation (:func:`~sb3_multisoc.evaluation.protocol.start_episode`) hands it
    over through :meth:`attach` before each episode, so it runs on the per-episode path only (no ``act_batch``:
    ``evaluate`` runs it episode by episode, as it does any controller without one). Holonomic robots only;
    refused when humans see the robots (their future then depends on the robots).

    At the first :meth:`act` of an episode it plans every robot's whole episode (prioritised in index order), then
    plays the plans back. Should a robot ever be off its plan (it cannot, with the env's own arithmetic), that
    robot is planned again from where it is (:attr:`replans` counts it).

    :param directions: headings of the move set (:func:`move_set`)
    :param speeds: fractions of ``v_pref`` of the move set
    :param cell: resolution of the search's state merging [m]
    :param continuous: check each move along the whole step, not only where it ends (see :func:`plan_robot`)
    :param max_expansions: search budget per robot
    """

    def __init__(self, directions: int = 16, speeds: Sequence[float] = (1.0, 0.5), cell: float = 0.1,
                 continuous: bool = True, max_expansions: int = MAX_EXPANSIONS) -> None:
        move_set(1.0, directions, speeds)  # checks both
        if not (isinstance(cell, (int, float)) and 0.0 < cell <= 1.0):
            raise ValueError(f"cell={cell!r} must be a resolution in (0, 1] m")
        if isinstance(max_expansions, bool) or not isinstance(max_expansions, int) or max_expansions < 1:
            raise ValueError(f"max_expansions={max_expansions!r} must be an integer >= 1")
        self.directions = directions
        self.speeds = tuple(float(s) for s in speeds)
        self.cell = float(cell)
        self.continuous = bool(continuous)
        self.max_expansions = max_expansions
        self.config: MultiCrowdNavConfig | None = None
        #: the env's time step [s] (from :meth:`configure`), the step of its plans
        self.time_step: float | None = None
        self.env: Any = None
        #: per robot: (positions at steps t0.., velocities) of its plan, from :meth:`_plan`
        self._plans: dict[int, tuple[np.ndarray, np.ndarray]] | None = None
        self._t0 = 0
        #: robots planned again because they were off their plan (0 in every episode of the env)
        self.replans = 0
        #: the states each robot's search expanded in the last episode, and whether its plan reaches the goal
        self.last_expansions: list[int] = []
        self.last_reached: list[bool] = []

    def configure(self, config: MultiCrowdNavConfig) -> None:
        """Check the scene (called by the evaluation before each episode).

        :raises ValueError: when humans see robots, or for unicycle robots
        """
        if config.human.see_robots:
            raise ValueError("the oracle needs humans that ignore the robots (human.see_robots=False): with "
                             "human.see_robots=True their future depends on the robots and cannot be read ahead")
        if config.robot.kinematics != "holonomic":
            raise ValueError(f"the oracle plans holonomic velocities; robot.kinematics={config.robot.kinematics!r} "
                             "is not supported; allowed: 'holonomic'")
        self.config = config
        self.time_step = config.time_step

    def attach(self, env: Any) -> None:
        """Take the episode's env, whose future it reads (called by the evaluation after each reset)."""
        self.env = env
        self._plans = None

    def reset(self, agents: Sequence[str]) -> None:
        self._plans = None

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        env = self.env
        if env is None or not callable(getattr(env, "human_future", None)):
            raise RuntimeError("the oracle reads the humans' future from the env: run it through the evaluation "
                               "(start_episode calls attach(env)), not on observations alone")
        if self.config is None:
            self.configure(env.config)
        world = env.world
        step = world.step_count
        if self._plans is None:
            self._plan(env)
        assert self._plans is not None
        actions = {}
        for agent in observations:
            j = env.robot_index(agent)
            positions, velocities = self._plans[j]
            k = step - self._t0
            expected = positions[min(k, len(positions) - 1)]  # after a plan that ends short, standing still
            if k < 0 or not np.array_equal(expected, world.position[j]):
                self.replans += 1
                self._replan(env, j)
                positions, velocities = self._plans[j]
                k = step - self._t0
            velocity = velocities[k] if k < len(velocities) else np.zeros(2)
            actions[agent] = velocity.astype(np.float32)
        return actions

    # ------------------------------------------------------------------ planning
    def _scene(self, env: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """The humans' future from now to ``max_steps``: positions, predictions, radii, horizon."""
        cfg = env.config
        world = env.world
        horizon = max(cfg.max_steps - world.step_count, 0)
        position, prev_position = env.human_future(horizon)
        predictions = human_predictions(position, prev_position, cfg.n_predictions)
        return position, predictions, world.radius[world.humans].copy(), horizon

    def _plan(self, env: Any) -> None:
        """Plan every robot, in index order, each avoiding the humans and the robots before it."""
        world = env.world
        self._t0 = world.step_count
        humans, predictions, human_radius, horizon = self._scene(env)
        self._future = (humans, predictions, human_radius, horizon)
        self._plans = {}
        self._trajectories: dict[int, np.ndarray] = {}
        self.last_expansions = [0] * env.config.n_robots
        self.last_reached = [False] * env.config.n_robots
        for j in range(env.config.n_robots):
            self._plan_one(env, j, list(range(j)))

    def _replan(self, env: Any, j: int) -> None:
        """Plan robot ``j`` again from the current state, avoiding every other robot's trajectory."""
        shift = env.world.step_count - self._t0
        others = [i for i in range(env.config.n_robots) if i != j]
        self._plan_one(env, j, others, shift)

    def _plan_one(self, env: Any, j: int, others: list[int], shift: int = 0) -> None:
        cfg = env.config
        world = env.world
        humans, predictions, human_radius, horizon = self._future
        humans, predictions = humans[shift:], predictions[shift:]
        n_steps = horizon - shift
        robots = [self._trajectories[i][shift:] for i in others if i in self._trajectories]
        movers = humans if not robots else np.concatenate([humans, np.stack(robots, axis=1)], axis=1)
        radii = np.concatenate([human_radius, world.radius[[i for i in others if i in self._trajectories]]])
        moves = move_set(float(world.v_pref[j]), self.directions, self.speeds)
        start = world.position[j].copy()
        goal = world.goal[j].copy()
        plan, reached, expansions = plan_robot(
            start, goal, float(world.radius[j]), moves, cfg.time_step, movers, radii, cfg.n_humans, predictions,
            cfg.reward.discomfort_dist, world.obstacles, self.cell, self.continuous, self.max_expansions,
        )
        self.last_expansions[j] += expansions
        self.last_reached[j] = reached
        positions = rollout(start, moves, plan, cfg.time_step)
        velocities = moves[plan]
        # the whole horizon of this robot, as the others must avoid it: its motion once it finished, or standing
        trajectory = np.empty((n_steps + 1, 2))
        trajectory[: len(positions)] = positions
        here = positions[-1].copy()
        velocity = velocities[-1] if len(velocities) else np.zeros(2)
        for k in range(len(positions), n_steps + 1):
            if reached and cfg.finished_robot_motion == "goal_seeking":
                velocity = goal_velocity((goal - here)[None], np.array([world.v_pref[j]]), cfg.time_step)[0]
            elif not reached or cfg.finished_robot_motion == "stop":
                velocity = np.zeros(2)
            here = here + velocity * cfg.time_step
            trajectory[k] = here
        if shift:
            full = self._trajectories[j].copy()
            full[shift:] = trajectory
            trajectory = full
            old_positions, old_velocities = self._plans[j]
            positions = np.concatenate([old_positions[:shift], positions])
            velocities = np.concatenate([old_velocities[:shift], velocities])
        self._trajectories[j] = trajectory
        self._plans[j] = (positions, velocities)
