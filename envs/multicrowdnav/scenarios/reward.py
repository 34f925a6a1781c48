"""The paper's reward and the arrival tests, as numba kernels over every copy of a batch.

:meth:`~multicrowdnav.scenarios.base.Scenario.reward_batch` fills :class:`RewardTerms` with :func:`reward_kernel`
(the distances and prediction hits of :func:`_reward_geometry`, combined by :func:`_combine_reward`); the scenarios
find the humans at their goals with :func:`arrivals` and :func:`any_arrived`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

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


class RewardScene(NamedTuple):
    """What the reward kernels read of a scene after the step, as one argument.

    From Python the kernels get a plain tuple in this order and name it inside (numba types a plain tuple faster
    than a NamedTuple; see :mod:`multicrowdnav.humans.agents`). The shapes are those of one scene of ``n``
    entities; :func:`reward_kernel` takes them with a leading copy axis ``(n_copies, ...)`` but ``kind`` and
    ``weights``.

    :param position: (n, 2) positions [m]
    :param radius: (n,) radii [m]
    :param goal: (n, 2) goals [m]
    :param kind: (n,) int8 entity kinds (:data:`~multicrowdnav.world.HUMAN`, ...), the same in every copy
    :param predictions: (n, K, 2) constant-velocity predictions [m]
    :param sees: (n, n) bool visibility; the prediction penalty counts only what a robot sees
    :param weights: (K,) prediction penalty of a hit on the k-th prediction (negative)
    """

    position: np.ndarray
    radius: np.ndarray
    goal: np.ndarray
    kind: np.ndarray
    predictions: np.ndarray
    sees: np.ndarray
    weights: np.ndarray


class RewardGeometry(NamedTuple):
    """The per-robot distances and prediction hits :func:`_reward_geometry` fills, as one argument (a plain tuple
    in this order from Python, as :class:`RewardScene`); (n_robots,) arrays, a leading copy axis in
    :func:`reward_kernel`.

    :param min_distance: surface distance to the nearest other entity [m] (inf if alone)
    :param nearest: int64 index of that entity (-1 if alone)
    :param min_human_distance: surface distance to the nearest human [m] (inf without humans)
    :param goal_distance: distance from the centre to the goal [m]
    :param pred_penalty: min over seen entities ``i`` and ``k`` of ``weights[k]`` where the robot overlaps ``i``'s
        k-th prediction (0 if none)
    :param in_human_path: bool, the robot overlaps some human's predicted position
    """

    min_distance: np.ndarray
    nearest: np.ndarray
    min_human_distance: np.ndarray
    goal_distance: np.ndarray
    pred_penalty: np.ndarray
    in_human_path: np.ndarray


class RewardParams(NamedTuple):
    """The reward's coefficients (:class:`~multicrowdnav.config.RewardConfig`), as one argument (a plain tuple in
    this order from Python, as :class:`RewardScene`).

    :param collision_penalty: ``r_c``, the reward of a collision
    :param potential_factor: reward per metre of progress towards the goal [1/m]
    :param discomfort_dist: distance to the nearest entity below which the discomfort penalty starts [m]
    :param discomfort_factor: discomfort penalty per metre inside ``discomfort_dist`` [1/m]
    :param use_prediction_penalty: add the prediction penalty
    :param goal_reward: reward of reaching the goal
    """

    collision_penalty: float
    potential_factor: float
    discomfort_dist: float
    discomfort_factor: float
    use_prediction_penalty: bool
    goal_reward: float


@numba.njit(cache=True)
def _reward_geometry(n_robots: int, scene: RewardScene, geometry: RewardGeometry) -> None:
    """Per-robot distances and prediction hits on the state after the step (outputs filled in place).

    :param n_robots: robots (entities ``0 .. n_robots - 1``)
    :param scene: the scene, a plain tuple in :class:`RewardScene`'s order
    :param geometry: the outputs, (n_robots,) arrays in :class:`RewardGeometry`'s order
    """
    position, radius, goal, kind, predictions, sees, weights = scene
    min_distance, nearest, min_human_distance, goal_distance, pred_penalty, in_human_path = geometry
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
    params: RewardParams,
    prev_goal_distance: np.ndarray,
    geometry: RewardGeometry,
    reached_goal: np.ndarray,
    out: np.ndarray,
) -> None:
    """``r_c`` on collision, else progress + prediction penalty + discomfort (+ goal reward).

    :param params: the coefficients, in :class:`RewardParams`' order
    :param prev_goal_distance: (n_robots,) distances to the goals before the step [m]
    :param geometry: :func:`_reward_geometry`'s outputs, in :class:`RewardGeometry`'s order
    :param reached_goal: (n_robots,) bool
    :param out: (n_robots,) rewards
    """
    params = RewardParams(*params)
    min_distance, _, _, goal_distance, pred_penalty, _ = geometry
    for j in range(out.shape[0]):
        if min_distance[j] < 0.0:
            out[j] = params.collision_penalty
            continue
        r = params.potential_factor * (prev_goal_distance[j] - goal_distance[j])
        if params.use_prediction_penalty:
            r += pred_penalty[j]
        if min_distance[j] < params.discomfort_dist:
            r += (min_distance[j] - params.discomfort_dist) * params.discomfort_factor
        if reached_goal[j]:
            r += params.goal_reward
        out[j] = r


@numba.njit(cache=True)
def reward_kernel(
    n_robots: int,
    scene: RewardScene,
    params: RewardParams,
    prev_goal_distance: np.ndarray,
    geometry: RewardGeometry,
    collided: np.ndarray,
    reached_goal: np.ndarray,
    reward: np.ndarray,
) -> None:
    """:func:`_reward_geometry` and :func:`_combine_reward` for every copy; also fills ``collided`` (surface
    distance < 0) and ``reached_goal`` (closer to the goal than the radius, no collision).

    :param n_robots: robots per copy
    :param scene: the scenes, in :class:`RewardScene`'s order with a leading copy axis (but ``kind``, ``weights``)
    :param params: the coefficients, in :class:`RewardParams`' order
    :param prev_goal_distance: (n_copies, n_robots) distances to the goals before the step [m]
    :param geometry: (n_copies, n_robots) outputs in :class:`RewardGeometry`'s order
    :param collided: (n_copies, n_robots) bool output
    :param reached_goal: (n_copies, n_robots) bool output
    :param reward: (n_copies, n_robots) output
    """
    position, radius, goal, kind, predictions, sees, weights = scene
    min_distance, nearest, min_human_distance, goal_distance, pred_penalty, in_human_path = geometry
    for c in range(position.shape[0]):
        copy_geometry = (min_distance[c], nearest[c], min_human_distance[c], goal_distance[c], pred_penalty[c],
                         in_human_path[c])
        _reward_geometry(n_robots, (position[c], radius[c], goal[c], kind, predictions[c], sees[c], weights),
                         copy_geometry)
        for j in range(n_robots):
            collided[c, j] = min_distance[c, j] < 0.0
            reached_goal[c, j] = goal_distance[c, j] < radius[c, j] and not collided[c, j]
        _combine_reward(params, prev_goal_distance[c], copy_geometry, reached_goal[c], reward[c])


@numba.njit(cache=True)
def arrivals(position: np.ndarray, goal: np.ndarray, radius: np.ndarray, start: int, tolerance: float) -> np.ndarray:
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
def any_arrived(
    position: np.ndarray, goal: np.ndarray, radius: np.ndarray, start: int, tolerance: float
) -> np.ndarray:
    """(n_copies,) bool: some entity ``i >= start`` of the copy is at its goal (as :func:`arrivals`)."""
    out = np.zeros(position.shape[0], dtype=np.bool_)
    for c in range(position.shape[0]):
        out[c] = arrivals(position[c], goal[c], radius[c], start, tolerance).shape[0] > 0
    return out


# the old private names, kept for code that still imports them
_reward_batch = reward_kernel
_arrived = arrivals
_any_arrived = any_arrived
