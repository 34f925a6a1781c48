"""World state of MultiCrowdNav: named arrays for every simulated entity.

Entities are stored robots first, then humans: entity ``i`` is robot ``i`` for ``i < n_robots`` and
human ``i - n_robots`` otherwise. :attr:`World.robots` and :attr:`World.humans` are the two index
ranges; the ``robot_*`` properties are views, so writing through them updates the world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numba
import numpy as np

from .obstacles import ObstacleMap

#: Values of :attr:`World.robot_status`.
ACTIVE, REACHED_GOAL, COLLIDED, TIMED_OUT = 0, 1, 2, 3
STATUS_NAMES = ("active", "reached_goal", "collided", "timed_out")

#: Values of :attr:`World.kind`.
ROBOT, HUMAN = 0, 1


def _state_array(rows: str, *shape: int, dtype: type = np.float64, per_copy: bool = True) -> Any:
    """Declare a state array of :class:`World`: its ``__post_init__`` allocates it (zeros), and :class:`WorldBatch`
    stacks it along a copy axis (:data:`WORLD_ARRAYS`) unless ``per_copy`` is False.

    :param rows: ``"entities"`` (``n`` rows) or ``"robots"`` (``n_robots`` rows)
    :param shape: the dimensions after the rows
    :param dtype: the array's dtype
    :param per_copy: each copy of a batch has its own (False: one array shared by every copy)
    """
    return field(init=False, metadata={"rows": rows, "shape": shape, "dtype": dtype, "per_copy": per_copy})


@dataclass
class World:
    """State of all entities, in SI units, with ``n = n_robots + n_humans`` rows.

    :param n_robots: number of robots (entities ``0 .. n_robots - 1``)
    :param n_humans: number of humans (entities ``n_robots .. n - 1``)
    :param time_step: simulation step dt [s]
    :param obstacles: the static obstacles (none by default); shared by every copy of a batch
    """

    n_robots: int
    n_humans: int
    time_step: float
    obstacles: ObstacleMap = field(default_factory=ObstacleMap, repr=False)
    #: (n, 2) positions [m]
    position: np.ndarray = _state_array("entities", 2)
    #: (n, 2) positions one step earlier [m], for the constant-velocity estimate
    prev_position: np.ndarray = _state_array("entities", 2)
    #: (n, 2) velocities applied during the last step [m/s]
    velocity: np.ndarray = _state_array("entities", 2)
    #: (n, 2) goal positions [m]
    goal: np.ndarray = _state_array("entities", 2)
    #: (n,) radii [m]
    radius: np.ndarray = _state_array("entities")
    #: (n,) preferred (maximum) speeds [m/s]
    v_pref: np.ndarray = _state_array("entities")
    #: (n,) headings [rad]: direction of the last non-zero velocity, else towards the goal; for unicycle robots,
    #: state that their actions turn (see :mod:`multicrowdnav.kinematics`)
    heading: np.ndarray = _state_array("entities")
    #: (n,) int8 entity kind, :data:`ROBOT` or :data:`HUMAN`; the one array a :class:`WorldBatch` shares
    kind: np.ndarray = _state_array("entities", dtype=np.int8, per_copy=False)
    #: (n_robots,) int8 robot status (:data:`ACTIVE`, :data:`REACHED_GOAL`, ...)
    robot_status: np.ndarray = _state_array("robots", dtype=np.int8)
    #: (n_robots, 2) start of each robot's current episode [m]
    robot_start: np.ndarray = _state_array("robots", 2)
    #: (n_robots,) path length travelled in the current robot episode [m]
    robot_path_length: np.ndarray = _state_array("robots")
    #: (n_robots,) steps spent in the current robot episode
    robot_steps: np.ndarray = _state_array("robots", dtype=np.int64)
    #: number of env steps since reset
    step_count: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        rows = {"entities": self.n_robots + self.n_humans, "robots": self.n_robots}
        for f in _STATE_ARRAYS:
            setattr(self, f.name, np.zeros((rows[f.metadata["rows"]], *f.metadata["shape"]), f.metadata["dtype"]))
        self.kind[:] = HUMAN
        self.kind[: self.n_robots] = ROBOT

    @property
    def n_entities(self) -> int:
        return self.n_robots + self.n_humans

    @property
    def robots(self) -> slice:
        """Entity index range of the robots."""
        return slice(0, self.n_robots)

    @property
    def humans(self) -> slice:
        """Entity index range of the humans."""
        return slice(self.n_robots, self.n_robots + self.n_humans)

    @property
    def is_robot(self) -> np.ndarray:
        """(n,) bool mask of robots."""
        return self.kind == ROBOT

    @property
    def time(self) -> float:
        """Simulated time since reset [s]."""
        return self.step_count * self.time_step

    @property
    def estimated_velocity(self) -> np.ndarray:
        """(n, 2) constant-velocity estimate ``(p_t - p_{t-1}) / dt`` [m/s], what robots can measure."""
        return (self.position - self.prev_position) / self.time_step

    def predict(self, n_predictions: int) -> np.ndarray:
        """Constant-velocity prediction ``p_{t+k} = p_t + k dt v_est`` for ``k = 1..n_predictions``.

        :param n_predictions: prediction horizon in steps
        :return: (n, n_predictions, 2) predicted positions [m]
        """
        out = np.empty((1, self.n_entities, n_predictions, 2))
        _predict_batch(self.position[None], self.prev_position[None], out)
        return out[0]

    def face_goals(self, index: np.ndarray | slice) -> None:
        """Point the heading of the given entities towards their goals (used at spawn)."""
        delta = self.goal[index] - self.position[index]
        self.heading[index] = np.arctan2(delta[..., 1], delta[..., 0])


def clip_speed(velocity: np.ndarray, v_pref: np.ndarray) -> None:
    """Scale, in place, each velocity whose norm exceeds its ``v_pref`` down to that norm.

    :param velocity: (m, 2) finite velocities [m/s]
    :param v_pref: (m,) speed limits [m/s]
    """
    _clip_speed(velocity, v_pref)


def goal_velocity(to_goal: np.ndarray, v_pref: np.ndarray, time_step: float) -> np.ndarray:
    """Straight to the goal at ``v_pref``, slower when the goal is less than one step away (no overshoot).

    The one definition of "drive straight to the goal": robots that finished in ``episode`` mode
    (``finished_robot_motion="goal_seeking"``), the ``goal`` controller and the classical robots' preferred
    velocity all use it.

    :param to_goal: (m, 2) goals relative to the positions [m]
    :param v_pref: (m,) preferred speeds [m/s]
    :param time_step: simulation step dt [s]
    :return: (m, 2) float64 velocities [m/s]; zero at the goal
    """
    to_goal = np.asarray(to_goal, dtype=np.float64)
    dist = np.sqrt(np.einsum("ij,ij->i", to_goal, to_goal))
    speed = np.minimum(v_pref, dist / time_step)
    return to_goal * (speed / np.maximum(dist, 1e-12))[:, None]


@numba.njit(cache=True)
def _clip_speed(velocity: np.ndarray, v_pref: np.ndarray) -> None:
    for i in range(velocity.shape[0]):
        # scale by the largest component before the norm, so huge finite velocities do not overflow to inf
        largest = max(abs(velocity[i, 0]), abs(velocity[i, 1]))
        scale = max(largest, 1e-300)
        unit_x, unit_y = velocity[i, 0] / scale, velocity[i, 1] / scale
        norm = math.sqrt(unit_x * unit_x + unit_y * unit_y)
        if largest * norm > v_pref[i]:
            norm = max(norm, 1e-300)
            velocity[i, 0] = unit_x / norm * v_pref[i]
            velocity[i, 1] = unit_y / norm * v_pref[i]


@numba.njit(cache=True)
def _predict(position: np.ndarray, prev_position: np.ndarray, out: np.ndarray) -> None:
    for i in range(position.shape[0]):
        dx = position[i, 0] - prev_position[i, 0]
        dy = position[i, 1] - prev_position[i, 1]
        for k in range(out.shape[1]):
            out[i, k, 0] = position[i, 0] + (k + 1) * dx
            out[i, k, 1] = position[i, 1] + (k + 1) * dy


#: the state arrays of :class:`World`, as their fields (declared with :func:`_state_array`)
_STATE_ARRAYS = tuple(f for f in fields(World) if "rows" in f.metadata)
#: the array fields of :class:`World` that :class:`WorldBatch` stacks along a copy axis (all but ``kind``)
WORLD_ARRAYS = tuple(f.name for f in _STATE_ARRAYS if f.metadata["per_copy"])


class WorldBatch:
    """``n_copies`` worlds of the same size whose arrays are stacked along a leading copy axis.

    Each array of :class:`World` becomes one C-contiguous array with a leading ``(n_copies,)`` axis, e.g.
    :attr:`position` (n_copies, n, 2) [m]; :attr:`kind` is shared, (n,). :attr:`worlds` are ordinary
    :class:`World` objects whose arrays are views of copy ``c``, so per-copy code (spawning, respawns, human
    goal changes) writes straight into the batch, while batched kernels step every copy in one call.
    Step counts stay in the per-copy worlds (:attr:`step_counts` gathers them).

    :param n_copies: number of worlds
    :param n_robots: robots per world
    :param n_humans: humans per world
    :param time_step: simulation step dt [s]
    :param obstacles: the static obstacles of every copy (none by default)
    :param robot_heading_is_state: the robots' headings are state that :meth:`integrate` leaves alone (unicycle
        robots, whose engine sets them), instead of following their velocities
    """

    #: class default, for batches pickled before unicycle robots existed
    robot_heading_is_state: bool = False

    def __init__(self, n_copies: int, n_robots: int, n_humans: int, time_step: float,
                 obstacles: ObstacleMap | None = None, robot_heading_is_state: bool = False) -> None:
        self.n_copies = n_copies
        self.robot_heading_is_state = bool(robot_heading_is_state)
        self.n_robots = n_robots
        self.n_humans = n_humans
        self.time_step = time_step
        #: the static obstacles, the same in every copy
        self.obstacles = ObstacleMap() if obstacles is None else obstacles
        template = World(n_robots=n_robots, n_humans=n_humans, time_step=time_step)
        self.kind = template.kind
        for name in WORLD_ARRAYS:
            one = getattr(template, name)
            setattr(self, name, np.zeros((n_copies, *one.shape), dtype=one.dtype))
        self.worlds = [
            World(n_robots=n_robots, n_humans=n_humans, time_step=time_step, obstacles=self.obstacles)
            for _ in range(n_copies)
        ]
        self._bind_worlds()
        #: (n_copies, n) bool, True on the humans of every copy (C-contiguous, for the kernels)
        self.human_rows = np.ascontiguousarray(np.broadcast_to(self.kind == HUMAN, (n_copies, self.n_entities)))

    def _bind_worlds(self) -> None:
        """Make each world's arrays views of its copy of the batch arrays."""
        for c, world in enumerate(self.worlds):
            for name in WORLD_ARRAYS:
                setattr(world, name, getattr(self, name)[c])
            world.kind = self.kind

    def __setstate__(self, state: dict) -> None:
        # pickling turns the worlds' views into copies: bind them to the batch again (resumable training state)
        self.__dict__.update(state)
        if "obstacles" not in state:  # pickled before obstacles existed
            self.obstacles = ObstacleMap()
        for world in self.worlds:
            world.__dict__.setdefault("obstacles", self.obstacles)
        self._bind_worlds()

    @property
    def n_entities(self) -> int:
        return self.n_robots + self.n_humans

    @property
    def step_counts(self) -> np.ndarray:
        """(n_copies,) env steps since each world's reset."""
        return np.array([world.step_count for world in self.worlds])

    def predict(self, n_predictions: int, out: np.ndarray | None = None, copies: slice = slice(None)) -> np.ndarray:
        """:meth:`World.predict` of some copies.

        :param n_predictions: prediction horizon in steps
        :param out: optional (n_copies, n, n_predictions, 2) array; ``out[copies]`` is filled
        :param copies: the copies to predict
        :return: ``out``, with ``out[copies]`` the predicted positions [m]
        """
        if out is None:
            out = np.empty((self.n_copies, self.n_entities, n_predictions, 2))
        _predict_batch(self.position[copies], self.prev_position[copies], out[copies])
        return out

    def integrate(self, active_robots: np.ndarray) -> None:
        """Advance every copy one step with the current :attr:`velocity`: move, update headings and odometry.

        Headings follow the velocities of moving entities, except the robots' when
        :attr:`robot_heading_is_state` (they are then set before the step).

        :param active_robots: (n_copies, n_robots) bool, robots whose path length and step count advance
        """
        _integrate_batch(
            self.position, self.prev_position, self.velocity, self.heading, self.time_step,
            active_robots, self.robot_path_length, self.robot_steps,
            self.n_robots if self.robot_heading_is_state else 0,
        )
        for world in self.worlds:
            world.step_count += 1


@numba.njit(cache=True)
def _predict_batch(position: np.ndarray, prev_position: np.ndarray, out: np.ndarray) -> None:
    for c in range(position.shape[0]):
        _predict(position[c], prev_position[c], out[c])


@numba.njit(cache=True)
def _integrate_batch(
    position: np.ndarray,
    prev_position: np.ndarray,
    velocity: np.ndarray,
    heading: np.ndarray,
    time_step: float,
    active_robots: np.ndarray,
    robot_path_length: np.ndarray,
    robot_steps: np.ndarray,
    n_steered: int,
) -> None:
    """Move every entity of every copy (arrays with a leading copy axis, :class:`WorldBatch`'s) one step with its
    velocity, in place: positions, previous positions, headings of moving entities but the first ``n_steered``
    (unicycle robots, whose headings are state set already), and the odometry of ``active_robots`` (n_copies,
    n_robots)."""
    for c in range(position.shape[0]):
        for i in range(position.shape[1]):
            vx = velocity[c, i, 0]
            vy = velocity[c, i, 1]
            prev_position[c, i, 0] = position[c, i, 0]
            prev_position[c, i, 1] = position[c, i, 1]
            position[c, i, 0] += vx * time_step
            position[c, i, 1] += vy * time_step
            speed_sq = vx * vx + vy * vy
            # an entity standing still keeps its heading; steered (unicycle) robots' headings are state, set already
            if speed_sq > 1e-12 and i >= n_steered:
                heading[c, i] = math.atan2(vy, vx)
            if i < active_robots.shape[1] and active_robots[c, i]:
                robot_path_length[c, i] += math.sqrt(speed_sq) * time_step
                robot_steps[c, i] += 1
