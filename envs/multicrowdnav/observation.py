"""Per-robot observations: the MultiSoc input ``s^j = [w^j, G^j]`` as fixed-size arrays.

Layout of the observation of robot ``j`` (a ``gymnasium.spaces.Dict`` of float32 Boxes; ``N = 1 +
max_observed`` node slots and ``K = n_predictions``), independent of the number of robots and humans:

``ego`` (9,)
    intrinsic vector ``w^j``: ``[p_x, p_y, v_x, v_y, g_x - p_x, g_y - p_y, theta, radius, v_pref]`` with
    position [m], velocity [m/s], goal relative to the position [m], heading [rad] in (-pi, pi], radius [m]
    and preferred speed [m/s].
``nodes`` (N, 2 (K + 1) + 2)
    one row per node slot. Slot 0 is robot ``j`` itself; slots ``1..`` are the other entities robot ``j``
    sees, nearest centre first. Columns ``[2m, 2m + 1]`` hold the entity's position at ``t + m``
    (``m = 0`` now, ``m = 1..K`` constant-velocity predictions) relative to robot ``j``'s current position
    [m]; the last two columns are the one-hot label ``[is_robot, is_human]``. Empty slots are zero.
``node_mask`` (N,)
    1 for a filled slot, 0 for padding.
``visibility`` (N, N)
    the paper's ``M^j`` restricted to the slots: ``[a, b] = 1`` when the entity in slot ``a`` sees the one
    in slot ``b`` (every node in a slot is seen by robot ``j``); diagonal 1 for filled slots; 0 on padding.

Entities that robot ``j`` sees but that do not fit in the slots are dropped (the farthest ones); their count
is returned as ``n_unobserved`` and reported by the environment in the info.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numba
import numpy as np
from gymnasium import spaces


@dataclass(frozen=True)
class ObservationLayout:
    """Where each quantity sits in a robot's observation (the module docstring describes it in words).

    Code that reads observations (policies, the classical controllers, the tools) takes its indices from here,
    never as bare numbers. The class attributes are the same for every config; the rest follows from the
    number of node slots and of predictions.

    :param n_nodes: node slots ``N = 1 + max_observed`` (slot 0 is the robot itself)
    :param n_predictions: predicted positions per node ``K``
    """

    n_nodes: int
    n_predictions: int

    #: the observation's keys
    KEYS: ClassVar[tuple[str, ...]] = ("ego", "nodes", "node_mask", "visibility")
    #: the fields of ``ego``, in order
    EGO_FIELDS: ClassVar[tuple[str, ...]] = (
        "position_x", "position_y", "velocity_x", "velocity_y", "goal_x", "goal_y", "heading", "radius", "v_pref",
    )
    #: ``ego`` columns: position [m], velocity [m/s], goal relative to the position [m], heading [rad],
    #: radius [m] and preferred speed [m/s]
    EGO_POSITION: ClassVar[slice] = slice(0, 2)
    EGO_VELOCITY: ClassVar[slice] = slice(2, 4)
    EGO_GOAL: ClassVar[slice] = slice(4, 6)
    EGO_HEADING: ClassVar[int] = 6
    EGO_RADIUS: ClassVar[int] = 7
    EGO_V_PREF: ClassVar[int] = 8
    EGO_SIZE: ClassVar[int] = 9

    @property
    def node_size(self) -> int:
        """Width of a node row: current plus predicted relative positions, then the two-way label."""
        return 2 * (self.n_predictions + 1) + 2

    def node_position(self, step: int = 0) -> slice:
        """``nodes`` columns of the position at ``t + step`` relative to the robot [m] (``step`` 0 is now)."""
        if not 0 <= step <= self.n_predictions:
            raise ValueError(f"step={step!r} is out of range; allowed: integers in [0, {self.n_predictions}]")
        return slice(2 * step, 2 * step + 2)

    @property
    def trajectory(self) -> slice:
        """``nodes`` columns of the current and predicted positions (everything but the labels)."""
        return slice(0, 2 * (self.n_predictions + 1))

    @property
    def label_robot(self) -> int:
        """``nodes`` column of the ``is_robot`` label."""
        return 2 * (self.n_predictions + 1)

    @property
    def label_human(self) -> int:
        """``nodes`` column of the ``is_human`` label."""
        return 2 * (self.n_predictions + 1) + 1

    def space(self) -> spaces.Dict:
        """The Dict space of one robot's observation."""
        n, inf = self.n_nodes, np.float32(np.inf)
        return spaces.Dict(
            {
                "ego": spaces.Box(-inf, inf, shape=(self.EGO_SIZE,), dtype=np.float32),
                "nodes": spaces.Box(-inf, inf, shape=(n, self.node_size), dtype=np.float32),
                "node_mask": spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32),
                "visibility": spaces.Box(0.0, 1.0, shape=(n, n), dtype=np.float32),
            }
        )

    @classmethod
    def from_observation(cls, observation: dict[str, np.ndarray]) -> ObservationLayout:
        """The layout of one robot's observation (its ``nodes`` array of shape (N, 2 (K + 1) + 2))."""
        n_nodes, width = np.shape(observation["nodes"])
        return cls(n_nodes=int(n_nodes), n_predictions=int(width) // 2 - 2)

    @classmethod
    def from_space(cls, space: spaces.Space) -> ObservationLayout:
        """The layout of an observation space, checked.

        :raises ValueError: when ``space`` is not a MultiCrowdNav observation space
        """
        problem = None
        if not isinstance(space, spaces.Dict) or not set(cls.KEYS) <= set(space.spaces):
            problem = f"it needs a Dict with keys {list(cls.KEYS)}"
        else:
            n_nodes, width = (space["nodes"].shape + (0, 0))[:2]
            if space["ego"].shape != (cls.EGO_SIZE,) or len(space["nodes"].shape) != 2 or width < 4 or width % 2:
                problem = f"it needs ego of shape ({cls.EGO_SIZE},) and nodes of shape (N, 2 (K + 1) + 2)"
        if problem is not None:
            raise ValueError(f"observation_space={space} is not a MultiCrowdNav observation: {problem}")
        return cls(n_nodes=int(n_nodes), n_predictions=int(width) // 2 - 2)


EGO_SIZE = ObservationLayout.EGO_SIZE


def node_feature_size(n_predictions: int) -> int:
    """Width of a node row: current plus predicted relative positions, then the two-way label."""
    return ObservationLayout(1, n_predictions).node_size


def observation_space(max_observed: int, n_predictions: int) -> spaces.Dict:
    """The Dict space of one robot's observation (see the module docstring for the layout)."""
    return ObservationLayout(1 + max_observed, n_predictions).space()


@numba.njit(cache=True)
def _build(
    robots: np.ndarray,
    position: np.ndarray,
    predictions: np.ndarray,
    is_robot: np.ndarray,
    sees: np.ndarray,
    nodes: np.ndarray,
    node_mask: np.ndarray,
    visibility: np.ndarray,
    slot_entity: np.ndarray,
    n_unobserved: np.ndarray,
) -> None:
    n = position.shape[0]
    n_slots = nodes.shape[1]
    n_pred = predictions.shape[1]
    dist_sq = np.empty(n)
    for r in range(robots.shape[0]):
        j = robots[r]
        # entities seen by j, other than j, ordered by centre distance
        n_seen = 0
        for k in range(n):
            if k != j and sees[j, k]:
                dx = position[k, 0] - position[j, 0]
                dy = position[k, 1] - position[j, 1]
                dist_sq[k] = dx * dx + dy * dy
                n_seen += 1
            else:
                dist_sq[k] = np.inf
        order = np.argsort(dist_sq, kind="mergesort")  # stable: ties keep entity order
        n_fit = min(n_seen, n_slots - 1)
        n_unobserved[r] = n_seen - n_fit
        slot_entity[r, :] = -1
        slot_entity[r, 0] = j
        for s in range(n_fit):
            slot_entity[r, s + 1] = order[s]
        px = position[j, 0]
        py = position[j, 1]
        for s in range(n_fit + 1):
            e = slot_entity[r, s]
            nodes[r, s, 0] = position[e, 0] - px
            nodes[r, s, 1] = position[e, 1] - py
            for m in range(n_pred):
                nodes[r, s, 2 + 2 * m] = predictions[e, m, 0] - px
                nodes[r, s, 3 + 2 * m] = predictions[e, m, 1] - py
            if is_robot[e]:
                nodes[r, s, 2 * n_pred + 2] = 1.0
            else:
                nodes[r, s, 2 * n_pred + 3] = 1.0
            node_mask[r, s] = 1.0
            for t in range(n_fit + 1):
                if sees[e, slot_entity[r, t]]:
                    visibility[r, s, t] = 1.0


def build_batch_observations(
    position: np.ndarray,
    velocity: np.ndarray,
    goal: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    v_pref: np.ndarray,
    predictions: np.ndarray,
    is_robot: np.ndarray,
    sees: np.ndarray,
    n_robots: int,
    max_observed: int,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Observations of every robot of many copies: rows ``c * n_robots + j``.

    :param position: (n_copies, n, 2) positions [m]; robots are entities ``0 .. n_robots - 1``
    :param velocity: (n_copies, n, 2) velocities [m/s]
    :param goal: (n_copies, n, 2) goals [m]
    :param heading: (n_copies, n) headings [rad]
    :param radius: (n_copies, n) radii [m]
    :param v_pref: (n_copies, n) preferred speeds [m/s]
    :param predictions: (n_copies, n, K, 2) predicted positions [m]
    :param is_robot: (n,) bool, the same in every copy
    :param sees: (n_copies, n, n) bool visibility
    :param n_robots: robots per copy
    :param max_observed: number of slots for other entities
    :return: ``(obs, n_unobserved)``: a dict of float32 arrays with a leading (m,) = (n_copies * n_robots,)
        robot axis (``ego`` (m, 9), ``nodes`` (m, N, F), ``node_mask`` (m, N), ``visibility`` (m, N, N)), and
        the (m,) number of seen entities that did not fit in the slots
    """
    n_copies = position.shape[0]
    m = n_copies * n_robots
    n_pred = predictions.shape[2]
    n_slots = 1 + max_observed
    nodes = np.zeros((m, n_slots, node_feature_size(n_pred)), dtype=np.float32)
    node_mask = np.zeros((m, n_slots), dtype=np.float32)
    visibility = np.zeros((m, n_slots, n_slots), dtype=np.float32)
    slot_entity = np.empty((m, n_slots), dtype=np.int64)
    n_unobserved = np.zeros(m, dtype=np.int64)
    _build_batch(
        n_robots, position, predictions, is_robot, sees, nodes, node_mask, visibility, slot_entity, n_unobserved
    )
    robots = slice(0, n_robots)
    layout = ObservationLayout
    ego = np.empty((n_copies, n_robots, EGO_SIZE), dtype=np.float32)
    ego[..., layout.EGO_POSITION] = position[:, robots]
    ego[..., layout.EGO_VELOCITY] = velocity[:, robots]
    ego[..., layout.EGO_GOAL] = goal[:, robots] - position[:, robots]
    ego[..., layout.EGO_HEADING] = heading[:, robots]
    ego[..., layout.EGO_RADIUS] = radius[:, robots]
    ego[..., layout.EGO_V_PREF] = v_pref[:, robots]
    obs = {"ego": ego.reshape(m, EGO_SIZE), "nodes": nodes, "node_mask": node_mask, "visibility": visibility}
    return obs, n_unobserved


@numba.njit(cache=True)
def _build_batch(
    n_robots: int,
    position: np.ndarray,
    predictions: np.ndarray,
    is_robot: np.ndarray,
    sees: np.ndarray,
    nodes: np.ndarray,
    node_mask: np.ndarray,
    visibility: np.ndarray,
    slot_entity: np.ndarray,
    n_unobserved: np.ndarray,
) -> None:
    robots = np.arange(n_robots)
    for c in range(position.shape[0]):
        rows = slice(c * n_robots, (c + 1) * n_robots)
        _build(
            robots, position[c], predictions[c], is_robot, sees[c], nodes[rows], node_mask[rows],
            visibility[rows], slot_entity[rows], n_unobserved[rows],
        )
