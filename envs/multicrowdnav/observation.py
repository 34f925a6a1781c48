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

import numba
import numpy as np
from gymnasium import spaces

EGO_SIZE = 9


def node_feature_size(n_predictions: int) -> int:
    """Width of a node row: current plus predicted relative positions, then the two-way label."""
    return 2 * (n_predictions + 1) + 2


def observation_space(max_observed: int, n_predictions: int) -> spaces.Dict:
    """The Dict space of one robot's observation (see the module docstring for the layout)."""
    n_nodes = 1 + max_observed
    inf = np.float32(np.inf)
    return spaces.Dict(
        {
            "ego": spaces.Box(-inf, inf, shape=(EGO_SIZE,), dtype=np.float32),
            "nodes": spaces.Box(-inf, inf, shape=(n_nodes, node_feature_size(n_predictions)), dtype=np.float32),
            "node_mask": spaces.Box(0.0, 1.0, shape=(n_nodes,), dtype=np.float32),
            "visibility": spaces.Box(0.0, 1.0, shape=(n_nodes, n_nodes), dtype=np.float32),
        }
    )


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


def build_observations(
    robots: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    goal: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    v_pref: np.ndarray,
    predictions: np.ndarray,
    is_robot: np.ndarray,
    sees: np.ndarray,
    max_observed: int,
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Observations of several robots at once.

    :param robots: (m,) int entity indices of the robots to observe for
    :param position: (n, 2) positions [m]
    :param velocity: (n, 2) velocities [m/s]
    :param goal: (n, 2) goals [m]
    :param heading: (n,) headings [rad]
    :param radius: (n,) radii [m]
    :param v_pref: (n,) preferred speeds [m/s]
    :param predictions: (n, K, 2) predicted positions [m]
    :param is_robot: (n,) bool
    :param sees: (n, n) bool visibility (``[i, k]``: i sees k)
    :param max_observed: number of slots for other entities
    :return: ``(obs, slot_entity, n_unobserved)``: a dict of float32 arrays with a leading robot axis
        (``ego`` (m, 9), ``nodes`` (m, N, F), ``node_mask`` (m, N), ``visibility`` (m, N, N)); the (m, N)
        entity index in each slot (-1 for padding); and the (m,) number of seen entities that did not fit
    """
    m = robots.shape[0]
    n_pred = predictions.shape[1]
    n_slots = 1 + max_observed
    nodes = np.zeros((m, n_slots, node_feature_size(n_pred)), dtype=np.float32)
    node_mask = np.zeros((m, n_slots), dtype=np.float32)
    visibility = np.zeros((m, n_slots, n_slots), dtype=np.float32)
    slot_entity = np.empty((m, n_slots), dtype=np.int64)
    n_unobserved = np.zeros(m, dtype=np.int64)
    _build(robots, position, predictions, is_robot, sees, nodes, node_mask, visibility, slot_entity, n_unobserved)
    ego = np.empty((m, EGO_SIZE), dtype=np.float32)
    ego[:, 0:2] = position[robots]
    ego[:, 2:4] = velocity[robots]
    ego[:, 4:6] = goal[robots] - position[robots]
    ego[:, 6] = heading[robots]
    ego[:, 7] = radius[robots]
    ego[:, 8] = v_pref[robots]
    obs = {"ego": ego, "nodes": nodes, "node_mask": node_mask, "visibility": visibility}
    return obs, slot_entity, n_unobserved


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
    """:func:`build_observations` of every robot of many copies: rows ``c * n_robots + j``.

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
    :return: ``(obs, n_unobserved)``: float32 arrays with a leading (n_copies * n_robots,) axis, as
        :func:`build_observations` returns them, and the (n_copies * n_robots,) count of dropped entities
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
    ego = np.empty((n_copies, n_robots, EGO_SIZE), dtype=np.float32)
    ego[..., 0:2] = position[:, robots]
    ego[..., 2:4] = velocity[:, robots]
    ego[..., 4:6] = goal[:, robots] - position[:, robots]
    ego[..., 6] = heading[:, robots]
    ego[..., 7] = radius[:, robots]
    ego[..., 8] = v_pref[:, robots]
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
