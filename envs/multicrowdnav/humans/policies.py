"""Human motion policies behind one small interface.

A :class:`HumanPolicy` turns the current world state into new velocities for the humans. All humans of an
environment are updated by one batched call, from the state at the start of the step (a new velocity
depends only on the others' current positions and velocities, as in CrowdNav's one-simulator-per-human use
of RVO2).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numba
import numpy as np

from ..config import HumanConfig
from ..obstacles import ObstacleArrays
from ..registry import HUMAN_POLICY_CLASSES, register_human_policy
from ..world import World, WorldBatch
from .agents import AgentArrays, copy_arrays
from .orca import OrcaObstacles, OrcaParams, orca_kernel, orca_obstacles
from .social_force import SocialForceParams, social_force_kernel

#: extra radius CrowdNav adds on top of the safety space when it feeds humans to RVO2 [m]
ORCA_RADIUS_EPSILON = 0.01


def preferred_velocity(world: World, index: slice) -> np.ndarray:
    """Velocity towards the goal at v_pref: ``v_pref * d / |d|``, or ``v_pref * d`` within 1 m of the goal.

    :param world: world state
    :param index: contiguous range of entities to compute it for
    :return: (m, 2) preferred velocities [m/s]
    """
    start, stop, _ = index.indices(world.n_entities)
    out = np.empty((stop - start, 2))
    _preferred_velocity(world.position, world.goal, world.v_pref, start, out)
    return out


@numba.njit(cache=True)
def _preferred_velocity(
    position: np.ndarray, goal: np.ndarray, v_pref: np.ndarray, start: int, out: np.ndarray
) -> None:
    for r in range(out.shape[0]):
        i = start + r
        dx = goal[i, 0] - position[i, 0]
        dy = goal[i, 1] - position[i, 1]
        scale = v_pref[i] / max(math.sqrt(dx * dx + dy * dy), 1.0)
        out[r, 0] = dx * scale
        out[r, 1] = dy * scale


@numba.njit(cache=True)
def _preferred_velocity_batch(
    position: np.ndarray, goal: np.ndarray, v_pref: np.ndarray, start: int, out: np.ndarray
) -> None:
    """:func:`_preferred_velocity` of entities ``start..`` of every copy into ``out[c, start:]``."""
    for c in range(position.shape[0]):
        _preferred_velocity(position[c], goal[c], v_pref[c], start, out[c, start:])


@numba.njit(cache=True)
def _orca_batch(agents: AgentArrays, params: OrcaParams, obstacles: OrcaObstacles | None, out: np.ndarray) -> None:
    """The ORCA kernel on each copy among shared static obstacles or none (the kernel's arguments, plain tuples,
    with a leading copy axis on ``agents``), into ``out`` (n_copies, n, 2) [m/s]."""
    for c in range(AgentArrays(*agents).position.shape[0]):
        out[c] = orca_kernel(copy_arrays(agents, c), params, obstacles)


@numba.njit(cache=True)
def _social_force_batch(agents: AgentArrays, params: SocialForceParams, walls: ObstacleArrays, out: np.ndarray) -> None:
    """The social force kernel on each copy among shared static obstacles (the kernel's arguments, plain tuples,
    with a leading copy axis on ``agents``), into ``out`` (n_copies, n, 2) [m/s]."""
    for c in range(AgentArrays(*agents).position.shape[0]):
        social_force_kernel(copy_arrays(agents, c), params, walls, out[c])


class HumanPolicy(ABC):
    """Computes the humans' velocities for the next step, for every copy of a :class:`WorldBatch` at once.

    One policy object drives all the copies of an engine; a policy with per-human state (e.g. which humans
    run ORCA in :class:`MixedPolicy`) keeps it with a leading copy axis and draws it in :meth:`reset`.

    :param config: human configuration
    :param n_copies: number of copies of the batch it drives
    """

    def __init__(self, config: HumanConfig, n_copies: int = 1) -> None:
        self.config = config
        self.n_copies = n_copies

    def reset(self, world: World, copy: int, rng: np.random.Generator) -> None:  # noqa: B027 - optional hook
        """Called after copy ``copy`` (``world``) is spawned; stateful or randomised policies draw here."""

    @abstractmethod
    def velocities(self, batch: WorldBatch, candidate: np.ndarray) -> np.ndarray:
        """New velocities of every human of every copy.

        :param batch: states at the start of the step
        :param candidate: (n_copies, n, n) bool over all entities, ``[c, i, k]`` True when human ``i`` of copy
            ``c`` may react to entity ``k`` (rows of robots are ignored)
        :return: (n_copies, n_humans, 2) velocities [m/s]
        """


@register_human_policy("orca")
class ORCAPolicy(HumanPolicy):
    """Optimal Reciprocal Collision Avoidance with CrowdNav's parameters (see :class:`HumanConfig`).

    Humans avoid the batch's static obstacles as RVO2 agents do (``time_horizon_obst``; see
    :mod:`~multicrowdnav.humans.orca`); without obstacles no obstacle line is built: agents-only ORCA.
    """

    def velocities(self, batch: WorldBatch, candidate: np.ndarray) -> np.ndarray:
        return self._orca(batch, candidate, batch.human_rows)[:, batch.n_robots :]

    def _orca(self, batch: WorldBatch, candidate: np.ndarray, update: np.ndarray) -> np.ndarray:
        """ORCA velocities of the entities marked in ``update`` (n_copies, n) bool: (n_copies, n, 2) [m/s]."""
        cfg = self.config
        pref = np.zeros_like(batch.velocity)
        _preferred_velocity_batch(batch.position, batch.goal, batch.v_pref, batch.n_robots, pref)
        out = np.empty_like(batch.velocity)
        radius = batch.radius + ORCA_RADIUS_EPSILON + cfg.safety_space
        # plain tuples in the order of AgentArrays and OrcaParams (numba types them faster); CrowdNav's
        # responsibility 0.5: every human reacts
        agents = (batch.position, batch.velocity, pref, radius, batch.v_pref, candidate, update)
        params = (float(cfg.neighbor_dist), int(cfg.max_neighbors), float(cfg.time_horizon), float(batch.time_step),
                  0.5, float(cfg.time_horizon_obst))
        obstacles = batch.obstacles
        _orca_batch(agents, params, None if obstacles.empty else orca_obstacles(obstacles).kernel_arrays(), out)
        return out


@register_human_policy("sf")
class SocialForcePolicy(HumanPolicy):
    """Social force model with the CrowdNav++ constants A, B, KI (see :class:`HumanConfig`), plus a repulsion
    ``sf_wall_a exp((r - d) / sf_wall_b)`` from the nearest point of each static obstacle."""

    def velocities(self, batch: WorldBatch, candidate: np.ndarray) -> np.ndarray:
        return self._social_force(batch, candidate, batch.human_rows)[:, batch.n_robots :]

    def _social_force(self, batch: WorldBatch, candidate: np.ndarray, update: np.ndarray) -> np.ndarray:
        """Social force velocities of the entities marked in ``update`` (n_copies, n) bool: (n_copies, n, 2)."""
        cfg = self.config
        # social force pulls at full speed v_pref * e_goal all the way (no slow-down near the goal as in ORCA)
        delta = batch.goal - batch.position
        dist = np.sqrt(np.einsum("cij,cij->ci", delta, delta))
        pref = delta * (batch.v_pref / np.maximum(dist, 1e-12))[..., None]
        out = np.empty_like(batch.velocity)
        # plain tuples in the order of AgentArrays and SocialForceParams (numba types them faster)
        agents = (batch.position, batch.velocity, pref, batch.radius, batch.v_pref, candidate, update)
        params = (float(cfg.sf_a), float(cfg.sf_b), float(cfg.sf_ki), float(batch.time_step), float(cfg.sf_wall_a),
                  float(cfg.sf_wall_b))
        _social_force_batch(agents, params, batch.obstacles.kernel_arrays(), out)
        return out


@register_human_policy("orca+sf")
class MixedPolicy(ORCAPolicy, SocialForcePolicy):
    """Each human runs ORCA with probability ``mix_orca_probability``, else social force (drawn at reset)."""

    def __init__(self, config: HumanConfig, n_copies: int = 1) -> None:
        super().__init__(config, n_copies)
        #: (n_copies, n_humans) bool, True for the humans driven by ORCA
        self.uses_orca = np.zeros((n_copies, 0), dtype=bool)

    def reset(self, world: World, copy: int, rng: np.random.Generator) -> None:
        if self.uses_orca.shape[1] != world.n_humans:
            self.uses_orca = np.zeros((self.n_copies, world.n_humans), dtype=bool)
        self.uses_orca[copy] = rng.random(world.n_humans) < self.config.mix_orca_probability

    def velocities(self, batch: WorldBatch, candidate: np.ndarray) -> np.ndarray:
        is_orca = np.zeros(batch.radius.shape, dtype=bool)
        is_orca[:, batch.n_robots :] = self.uses_orca
        is_sf = np.zeros_like(is_orca)
        is_sf[:, batch.n_robots :] = ~self.uses_orca
        humans = slice(batch.n_robots, None)
        orca = self._orca(batch, candidate, is_orca)[:, humans]
        social_force = self._social_force(batch, candidate, is_sf)[:, humans]
        return np.where(self.uses_orca[..., None], orca, social_force)


# "orca+fov" is ORCA: the field-of-view limit is in the candidates (see human_fov_deg)
register_human_policy("orca+fov")(ORCAPolicy)


def make_human_policy(config: HumanConfig, n_copies: int = 1) -> HumanPolicy:
    """The policy named by ``config.policy``, for a batch of ``n_copies`` worlds."""
    if config.policy not in HUMAN_POLICY_CLASSES:  # unreachable through a validated config
        raise ValueError(f"human.policy={config.policy!r} is not allowed; choose one of {list(HUMAN_POLICY_CLASSES)}")
    return HUMAN_POLICY_CLASSES[config.policy](config, n_copies)


def human_fov_deg(config: HumanConfig) -> float:
    """Field of view of the humans [deg]: ``limited_fov_deg`` for ``"orca+fov"``, else ``fov_deg``."""
    return config.limited_fov_deg if config.policy == "orca+fov" else config.fov_deg
