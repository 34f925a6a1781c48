"""The agents' arrays that the human-motion kernels (ORCA, social force) take, bundled as one argument.

From Python the kernels get plain tuples in the order of these NamedTuples and name them on entry
(``AgentArrays(*agents)``): numba types a plain tuple argument on its fast path, a NamedTuple element by element
in Python (about 2 us a call for seven arrays, as much as a whole ORCA step of a small crowd).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np


class AgentArrays(NamedTuple):
    """The state of a scene's agents as the ORCA and social force kernels read it (numba takes it whole).

    The shapes are those of one scene of ``n`` agents; the batched kernels take the same arrays with a leading
    copy axis ``(n_copies, ...)`` and hand the kernels one copy at a time (:func:`copy_arrays`). Kernels take a
    plain tuple in this order, or the NamedTuple itself (see the module docstring).

    :param position: (n, 2) float64 positions [m]
    :param velocity: (n, 2) float64 current velocities [m/s]
    :param pref_velocity: (n, 2) float64 preferred velocities [m/s]
    :param radius: (n,) float64 radii [m] (for ORCA, with any safety margin already added)
    :param max_speed: (n,) float64 speed limits [m/s]
    :param candidate: (n, n) bool; ``candidate[i, k]`` True when agent ``i`` reacts to agent ``k`` (the diagonal
        is ignored)
    :param update: (n,) bool; only these agents get a new velocity, the others keep ``velocity``
    """

    position: np.ndarray
    velocity: np.ndarray
    pref_velocity: np.ndarray
    radius: np.ndarray
    max_speed: np.ndarray
    candidate: np.ndarray
    update: np.ndarray


@numba.njit(cache=True)
def copy_arrays(agents: AgentArrays, c: int) -> tuple[np.ndarray, ...]:
    """The arrays of copy ``c`` of a batch whose arrays have a leading copy axis (views into them).

    :param agents: the batch's arrays, (n_copies, n, ...), a plain tuple in :class:`AgentArrays`' order or one
    :param c: the copy
    :return: a plain tuple in :class:`AgentArrays`' order, of the type that the kernels get from Python (one
        compilation serves both)
    """
    a = AgentArrays(*agents)
    return a.position[c], a.velocity[c], a.pref_velocity[c], a.radius[c], a.max_speed[c], a.candidate[c], a.update[c]
