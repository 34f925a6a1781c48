"""Sensing: fields of view, the visibility matrix and surface distances.

Entity ``i`` *sees* entity ``k`` when the surface-to-surface distance ``|p_i - p_k| - r_i - r_k`` is at
most ``i``'s sensor range and the direction from ``i`` to ``k``'s centre lies within ``i``'s field of
view, an angle centred on ``i``'s heading. Every entity sees itself. For robot ``j`` the paper's
visibility matrix is ``M^j[i, k] = sees[i, k] and sees[j, i]``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .config import MultiCrowdNavConfig
from .humans import human_fov_deg


@numba.njit(cache=True)
def _visibility_matrix(
    position: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    sensor_range: np.ndarray,
    half_fov: np.ndarray,
    out: np.ndarray,
) -> None:
    n = position.shape[0]
    for i in range(n):
        full_circle = half_fov[i] >= math.pi - 1e-12
        cos_half = math.cos(half_fov[i])
        hx = math.cos(heading[i])
        hy = math.sin(heading[i])
        out[i, i] = True
        for k in range(n):
            if k == i:
                continue
            dx = position[k, 0] - position[i, 0]
            dy = position[k, 1] - position[i, 1]
            dist = math.sqrt(dx * dx + dy * dy)
            if dist - radius[i] - radius[k] > sensor_range[i]:
                out[i, k] = False
            elif full_circle or dist == 0.0:
                out[i, k] = True
            else:
                out[i, k] = (hx * dx + hy * dy) >= cos_half * dist


def visibility_matrix(
    position: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    sensor_range: np.ndarray,
    fov: np.ndarray,
) -> np.ndarray:
    """Who sees whom.

    :param position: (n, 2) positions [m]
    :param heading: (n,) headings [rad]
    :param radius: (n,) radii [m]
    :param sensor_range: (n,) sensing range of each observer, surface to surface [m]
    :param fov: (n,) field-of-view angle of each observer [rad], in (0, 2 pi]
    :return: (n, n) bool, ``[i, k]`` True when ``i`` sees ``k`` (diagonal True)
    """
    return visibility_matrices(position[None], heading[None], radius[None], sensor_range, fov)[0]


def visibility_matrices(
    position: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    sensor_range: np.ndarray,
    fov: np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`visibility_matrix` of many copies at once.

    :param position: (n_copies, n, 2) positions [m]
    :param heading: (n_copies, n) headings [rad]
    :param radius: (n_copies, n) radii [m]
    :param sensor_range: (n,) sensing ranges, the same in every copy [m]
    :param fov: (n,) field-of-view angles, the same in every copy [rad]
    :param out: optional (n_copies, n, n) bool array to fill (C-contiguous)
    :return: (n_copies, n, n) bool, ``[c, i, k]`` True when ``i`` sees ``k`` in copy ``c``
    """
    n_copies, n = position.shape[:2]
    if out is None:
        out = np.empty((n_copies, n, n), dtype=np.bool_)
    _visibility_batch(position, heading, radius, sensor_range, 0.5 * fov, out)
    return out


@numba.njit(cache=True)
def _visibility_batch(
    position: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    sensor_range: np.ndarray,
    half_fov: np.ndarray,
    out: np.ndarray,
) -> None:
    for c in range(position.shape[0]):
        _visibility_matrix(position[c], heading[c], radius[c], sensor_range, half_fov, out[c])


def surface_distances(position: np.ndarray, radius: np.ndarray, rows: slice | np.ndarray) -> np.ndarray:
    """Surface-to-surface distances from some entities to all of them.

    :param position: (n, 2) positions [m]
    :param radius: (n,) radii [m]
    :param rows: the ``m`` entities to measure from
    :return: (m, n) distances ``|p_i - p_k| - r_i - r_k`` [m]; negative means overlap. The entries of an
        entity with itself are ``+inf``.
    """
    index = np.arange(position.shape[0])[rows]
    delta = position[index, None, :] - position[None, :, :]
    dist = np.sqrt(np.einsum("mnk,mnk->mn", delta, delta)) - radius[index, None] - radius[None, :]
    dist[np.arange(index.size), index] = np.inf
    return dist


def sensor_parameters(config: MultiCrowdNavConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-entity sensing of a config (robots first, then humans).

    :return: ``(sensor_range, fov, human_targets)``: (n,) sensor ranges [m], (n,) field-of-view angles [rad]
        and the (n, n) bool matrix of the entities each human may react to (other humans, and robots if
        ``human.see_robots``; rows of robots are False)
    """
    n_robots, n = config.n_robots, config.n_entities
    sensor_range = np.empty(n)
    sensor_range[:n_robots] = config.robot.sensor_range
    sensor_range[n_robots:] = config.human.sensor_range
    fov = np.empty(n)
    fov[:n_robots] = math.radians(config.robot.fov_deg)
    fov[n_robots:] = math.radians(human_fov_deg(config.human))
    human_targets = np.zeros((n, n), dtype=bool)
    human_targets[n_robots:, n_robots:] = True
    if config.human.see_robots:
        human_targets[n_robots:, :n_robots] = True
    np.fill_diagonal(human_targets, False)
    return sensor_range, fov, human_targets
