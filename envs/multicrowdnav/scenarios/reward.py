"""The paper's reward and the arrival tests, as numba kernels over every copy of a batch.

:meth:`~multicrowdnav.scenarios.base.Scenario.reward_batch` fills :class:`RewardTerms` with :func:`_reward_batch`
(the distances and prediction hits of :func:`_reward_geometry`, combined by :func:`_combine_reward`); the scenarios
find the humans at their goals with :func:`_arrived` and :func:`_any_arrived`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..world import HUMAN


@dataclass
class RewardTerms:
    """Per-robot reward and events of one step (arrays of shape (n_robots,)).

    :param reward: total reward
    :param collided: surface distance to some entity < 0
    :param collided_with_human: the nearest overlapping entity is a human
    :param reached_goal: distance to the goal below the robot's radius (and no collision)
    :param intrusion: within the discomfort distance of a human or inside a human's predicted path
    :param min_distance: surface distance to the nearest entity [m]
    :param min_human_distance: surface distance to the nearest human [m] (inf without humans)
    :param collided_with_obstacle: the robot overlaps a static obstacle and no entity (all False without obstacles)
    :param min_obstacle_distance: distance from the robot's surface to the nearest obstacle [m] (inf without any)
    """

    reward: np.ndarray
    collided: np.ndarray
    collided_with_human: np.ndarray
    reached_goal: np.ndarray
    intrusion: np.ndarray
    min_distance: np.ndarray
    min_human_distance: np.ndarray
    collided_with_obstacle: np.ndarray
    min_obstacle_distance: np.ndarray


@numba.njit(cache=True)
def _reward_geometry(
    n_robots: int,
    position: np.ndarray,
    radius: np.ndarray,
    goal: np.ndarray,
    kind: np.ndarray,
    predictions: np.ndarray,
    sees: np.ndarray,
    weights: np.ndarray,
    min_distance: np.ndarray,
    nearest: np.ndarray,
    min_human_distance: np.ndarray,
    goal_distance: np.ndarray,
    pred_penalty: np.ndarray,
    in_human_path: np.ndarray,
) -> None:
    """Per-robot distances and prediction hits on the state after the step (outputs filled in place).

    ``min_distance``/``nearest``: surface distance to and index of the nearest other entity (inf/-1 if
    alone); ``min_human_distance``: the same over humans; ``pred_penalty``: min over seen entities ``i`` and
    ``k`` of ``weights[k]`` where robot ``j`` overlaps ``i``'s k-th prediction (0 if none);
    ``in_human_path``: robot overlaps some human's predicted position.
    """
    n = position.shape[0]
    n_pred = predictions.shape[1]
    for j in range(n_robots):
        best = np.inf
        best_k = -1
        best_human = np.inf
        penalty = 0.0
        in_path = False
        pjx = position[j, 0]
        pjy = position[j, 1]
        for i in range(n):
            if i == j:
                continue
            dx = position[i, 0] - pjx
            dy = position[i, 1] - pjy
            gap = math.sqrt(dx * dx + dy * dy) - radius[i] - radius[j]
            if gap < best:
                best = gap
                best_k = i
            is_human = kind[i] == HUMAN
            if is_human and gap < best_human:
                best_human = gap
            reach = radius[i] + radius[j]
            for k in range(n_pred):
                ex = predictions[i, k, 0] - pjx
                ey = predictions[i, k, 1] - pjy
                if ex * ex + ey * ey < reach * reach:
                    if is_human:
                        in_path = True
                    if sees[j, i] and weights[k] < penalty:
                        penalty = weights[k]
        min_distance[j] = best
        nearest[j] = best_k
        min_human_distance[j] = best_human
        gx = goal[j, 0] - pjx
        gy = goal[j, 1] - pjy
        goal_distance[j] = math.sqrt(gx * gx + gy * gy)
        pred_penalty[j] = penalty
        in_human_path[j] = in_path


@numba.njit(cache=True)
def _combine_reward(
    collision_penalty: float,
    potential_factor: float,
    discomfort_dist: float,
    discomfort_factor: float,
    use_prediction_penalty: bool,
    goal_reward: float,
    prev_goal_distance: np.ndarray,
    goal_distance: np.ndarray,
    min_distance: np.ndarray,
    pred_penalty: np.ndarray,
    reached_goal: np.ndarray,
    out: np.ndarray,
) -> None:
    """``r_c`` on collision, else progress + prediction penalty + discomfort (+ goal reward)."""
    for j in range(out.shape[0]):
        if min_distance[j] < 0.0:
            out[j] = collision_penalty
            continue
        r = potential_factor * (prev_goal_distance[j] - goal_distance[j])
        if use_prediction_penalty:
            r += pred_penalty[j]
        if min_distance[j] < discomfort_dist:
            r += (min_distance[j] - discomfort_dist) * discomfort_factor
        if reached_goal[j]:
            r += goal_reward
        out[j] = r


@numba.njit(cache=True)
def _reward_batch(
    n_robots: int,
    position: np.ndarray,
    radius: np.ndarray,
    goal: np.ndarray,
    kind: np.ndarray,
    predictions: np.ndarray,
    sees: np.ndarray,
    weights: np.ndarray,
    collision_penalty: float,
    potential_factor: float,
    discomfort_dist: float,
    discomfort_factor: float,
    use_prediction_penalty: bool,
    goal_reward: float,
    prev_goal_distance: np.ndarray,
    min_distance: np.ndarray,
    nearest: np.ndarray,
    min_human_distance: np.ndarray,
    goal_distance: np.ndarray,
    pred_penalty: np.ndarray,
    in_human_path: np.ndarray,
    collided: np.ndarray,
    reached_goal: np.ndarray,
    reward: np.ndarray,
) -> None:
    """:func:`_reward_geometry` and :func:`_combine_reward` for every copy (leading axis of each array); also
    fills ``collided`` (surface distance < 0) and ``reached_goal`` (closer to the goal than the radius, no
    collision)."""
    for c in range(position.shape[0]):
        _reward_geometry(
            n_robots, position[c], radius[c], goal[c], kind, predictions[c], sees[c], weights,
            min_distance[c], nearest[c], min_human_distance[c], goal_distance[c], pred_penalty[c], in_human_path[c],
        )
        for j in range(n_robots):
            collided[c, j] = min_distance[c, j] < 0.0
            reached_goal[c, j] = goal_distance[c, j] < radius[c, j] and not collided[c, j]
        _combine_reward(
            collision_penalty, potential_factor, discomfort_dist, discomfort_factor, use_prediction_penalty,
            goal_reward, prev_goal_distance[c], goal_distance[c], min_distance[c], pred_penalty[c],
            reached_goal[c], reward[c],
        )


@numba.njit(cache=True)
def _arrived(position: np.ndarray, goal: np.ndarray, radius: np.ndarray, start: int, tolerance: float) -> np.ndarray:
    """Indices ``i >= start`` closer to their goal than ``tolerance`` (their radius if negative)."""
    out = np.empty(position.shape[0] - start, dtype=np.int64)
    count = 0
    for i in range(start, position.shape[0]):
        dx = goal[i, 0] - position[i, 0]
        dy = goal[i, 1] - position[i, 1]
        tol = radius[i] if tolerance < 0.0 else tolerance
        if dx * dx + dy * dy < tol * tol:
            out[count] = i
            count += 1
    return out[:count]


@numba.njit(cache=True)
def _any_arrived(
    position: np.ndarray, goal: np.ndarray, radius: np.ndarray, start: int, tolerance: float
) -> np.ndarray:
    """(n_copies,) bool: some entity ``i >= start`` of the copy is at its goal (as :func:`_arrived`)."""
    out = np.zeros(position.shape[0], dtype=np.bool_)
    for c in range(position.shape[0]):
        out[c] = _arrived(position[c], goal[c], radius[c], start, tolerance).shape[0] > 0
    return out
