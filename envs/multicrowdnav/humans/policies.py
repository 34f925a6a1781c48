"""Human motion policies behind one small interface.

A :class:`HumanPolicy` turns the current world state into new velocities for the humans. All humans of an
environment are updated by one batched call, from the state at the start of the step (a new velocity
depends only on the others' current positions and velocities, as in CrowdNav's one-simulator-per-human use
of RVO2).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numba
import numpy as np

from ..config import HumanConfig
from ..world import World, WorldBatch
from .orca import _orca_kernel, orca_velocities
from .social_force import _social_force, social_force_velocities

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
def _orca_batch(
    position: np.ndarray,
    velocity: np.ndarray,
    pref_velocity: np.ndarray,
    radius: np.ndarray,
    max_speed: np.ndarray,
    candidate: np.ndarray,
    update: np.ndarray,
    neighbor_dist: float,
    max_neighbors: int,
    time_horizon: float,
    time_step: float,
    out: np.ndarray,
) -> None:
    """The ORCA kernel on each copy (arrays with a leading copy axis), CrowdNav's responsibility 0.5."""
    for c in range(position.shape[0]):
        out[c] = _orca_kernel(
            position[c], velocity[c], pref_velocity[c], radius[c], max_speed[c], candidate[c], update[c],
            neighbor_dist, max_neighbors, time_horizon, time_step, 0.5,
        )


@numba.njit(cache=True)
def _social_force_batch(
    position: np.ndarray,
    velocity: np.ndarray,
    pref_velocity: np.ndarray,
    radius: np.ndarray,
    max_speed: np.ndarray,
    candidate: np.ndarray,
    update: np.ndarray,
    a: float,
    b: float,
    ki: float,
    time_step: float,
    out: np.ndarray,
) -> None:
    """The social force kernel on each copy (arrays with a leading copy axis)."""
    for c in range(position.shape[0]):
        _social_force(
            position[c], velocity[c], pref_velocity[c], radius[c], max_speed[c], candidate[c], update[c],
            a, b, ki, time_step, out[c],
        )


class HumanPolicy(ABC):
    """Computes the humans' velocities for the next step.

    :param config: human configuration
    """

    def __init__(self, config: HumanConfig) -> None:
        self.config = config

    def reset(self, world: World, rng: np.random.Generator) -> None:  # noqa: B027 - optional hook
        """Called after the world is spawned; stateful or randomised policies draw here."""

    @abstractmethod
    def compute_velocities(self, world: World, candidate: np.ndarray) -> np.ndarray:
        """New velocities of every human.

        :param world: state at the start of the step
        :param candidate: (n, n) bool over all entities, ``[i, k]`` True when human ``i`` may react to
            entity ``k`` (rows of robots are ignored)
        :return: (n_humans, 2) velocities [m/s]
        """

    @classmethod
    def batch_velocities(
        cls, policies: Sequence[HumanPolicy], batch: WorldBatch, candidate: np.ndarray
    ) -> np.ndarray:
        """:meth:`compute_velocities` of every copy of a batch, ``policies[c]`` driving copy ``c``.

        This default calls each policy on its copy; ORCA and social force override it with one kernel call
        over all copies (the same numbers).

        :param policies: one policy of this class per copy
        :param batch: states at the start of the step
        :param candidate: (n_copies, n, n) bool, as in :meth:`compute_velocities`
        :return: (n_copies, n_humans, 2) velocities [m/s]
        """
        pairs = enumerate(zip(policies, batch.worlds, strict=True))
        return np.stack([policy.compute_velocities(world, candidate[c]) for c, (policy, world) in pairs])


class ORCAPolicy(HumanPolicy):
    """Optimal Reciprocal Collision Avoidance with CrowdNav's parameters (see :class:`HumanConfig`)."""

    def compute_velocities(self, world: World, candidate: np.ndarray) -> np.ndarray:
        return self._orca(world, candidate, world.kind == 1)

    def _orca(self, world: World, candidate: np.ndarray, update: np.ndarray) -> np.ndarray:
        cfg = self.config
        pref = np.zeros_like(world.velocity)
        pref[world.humans] = preferred_velocity(world, world.humans)
        velocity = orca_velocities(
            world.position,
            world.velocity,
            pref,
            world.radius + ORCA_RADIUS_EPSILON + cfg.safety_space,
            world.v_pref,
            candidate,
            update,
            cfg.neighbor_dist,
            cfg.max_neighbors,
            cfg.time_horizon,
            world.time_step,
        )
        return velocity[world.humans]

    @classmethod
    def batch_velocities(
        cls, policies: Sequence[HumanPolicy], batch: WorldBatch, candidate: np.ndarray
    ) -> np.ndarray:
        return policies[0]._orca_batch(batch, candidate, batch.human_rows)[:, batch.n_robots :]

    def _orca_batch(self, batch: WorldBatch, candidate: np.ndarray, update: np.ndarray) -> np.ndarray:
        """:meth:`_orca` of every copy: (n_copies, n, 2) velocities, ``update`` (n_copies, n) bool."""
        cfg = self.config
        pref = np.zeros_like(batch.velocity)
        _preferred_velocity_batch(batch.position, batch.goal, batch.v_pref, batch.n_robots, pref)
        out = np.empty_like(batch.velocity)
        _orca_batch(
            batch.position, batch.velocity, pref, batch.radius + ORCA_RADIUS_EPSILON + cfg.safety_space,
            batch.v_pref, candidate, update, float(cfg.neighbor_dist), int(cfg.max_neighbors),
            float(cfg.time_horizon), float(batch.time_step), out,
        )
        return out


class SocialForcePolicy(HumanPolicy):
    """Social force model with the CrowdNav++ constants A, B, KI (see :class:`HumanConfig`)."""

    def compute_velocities(self, world: World, candidate: np.ndarray) -> np.ndarray:
        return self._social_force(world, candidate, world.kind == 1)

    def _social_force(self, world: World, candidate: np.ndarray, update: np.ndarray) -> np.ndarray:
        cfg = self.config
        # social force pulls at full speed v_pref * e_goal all the way (no slow-down near the goal as in ORCA)
        delta = world.goal - world.position
        dist = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        pref = delta * (world.v_pref / np.maximum(dist, 1e-12))[:, None]
        velocity = social_force_velocities(
            world.position,
            world.velocity,
            pref,
            world.radius,
            world.v_pref,
            candidate,
            update,
            a=cfg.sf_a,
            b=cfg.sf_b,
            ki=cfg.sf_ki,
            time_step=world.time_step,
        )
        return velocity[world.humans]

    @classmethod
    def batch_velocities(
        cls, policies: Sequence[HumanPolicy], batch: WorldBatch, candidate: np.ndarray
    ) -> np.ndarray:
        return policies[0]._social_force_batch(batch, candidate, batch.human_rows)[:, batch.n_robots :]

    def _social_force_batch(self, batch: WorldBatch, candidate: np.ndarray, update: np.ndarray) -> np.ndarray:
        """:meth:`_social_force` of every copy: (n_copies, n, 2) velocities, ``update`` (n_copies, n) bool."""
        cfg = self.config
        delta = batch.goal - batch.position
        dist = np.sqrt(np.einsum("cij,cij->ci", delta, delta))
        pref = delta * (batch.v_pref / np.maximum(dist, 1e-12))[..., None]
        out = np.empty_like(batch.velocity)
        _social_force_batch(
            batch.position, batch.velocity, pref, batch.radius, batch.v_pref, candidate, update,
            float(cfg.sf_a), float(cfg.sf_b), float(cfg.sf_ki), float(batch.time_step), out,
        )
        return out


class MixedPolicy(ORCAPolicy, SocialForcePolicy):
    """Each human runs ORCA with probability ``mix_orca_probability``, else social force (drawn at reset)."""

    def __init__(self, config: HumanConfig) -> None:
        super().__init__(config)
        #: (n_humans,) bool, True for the humans driven by ORCA
        self.uses_orca = np.zeros(0, dtype=bool)

    def reset(self, world: World, rng: np.random.Generator) -> None:
        self.uses_orca = rng.random(world.n_humans) < self.config.mix_orca_probability

    def compute_velocities(self, world: World, candidate: np.ndarray) -> np.ndarray:
        is_orca = np.zeros(world.n_entities, dtype=bool)
        is_orca[world.humans] = self.uses_orca
        is_sf = world.kind == 1
        is_sf &= ~is_orca
        velocity = np.empty((world.n_humans, 2))
        velocity[self.uses_orca] = self._orca(world, candidate, is_orca)[self.uses_orca]
        velocity[~self.uses_orca] = self._social_force(world, candidate, is_sf)[~self.uses_orca]
        return velocity

    @classmethod
    def batch_velocities(
        cls, policies: Sequence[HumanPolicy], batch: WorldBatch, candidate: np.ndarray
    ) -> np.ndarray:
        uses_orca = np.stack([policy.uses_orca for policy in policies])  # (n_copies, n_humans)
        is_orca = np.zeros(batch.radius.shape, dtype=bool)
        is_orca[:, batch.n_robots :] = uses_orca
        is_sf = np.zeros_like(is_orca)
        is_sf[:, batch.n_robots :] = ~uses_orca
        humans = slice(batch.n_robots, None)
        orca = policies[0]._orca_batch(batch, candidate, is_orca)[:, humans]
        social_force = policies[0]._social_force_batch(batch, candidate, is_sf)[:, humans]
        return np.where(uses_orca[..., None], orca, social_force)


def make_human_policy(config: HumanConfig) -> HumanPolicy:
    """The policy named by ``config.policy``; ``"orca+fov"`` is ORCA (the FoV limit is in the candidates)."""
    if config.policy in ("orca", "orca+fov"):
        return ORCAPolicy(config)
    if config.policy == "sf":
        return SocialForcePolicy(config)
    if config.policy == "orca+sf":
        return MixedPolicy(config)
    raise ValueError(f"human.policy={config.policy!r} is not allowed; choose one of orca, sf, orca+sf, orca+fov")


def human_fov_deg(config: HumanConfig) -> float:
    """Field of view of the humans [deg]: ``limited_fov_deg`` for ``"orca+fov"``, else ``fov_deg``."""
    return config.limited_fov_deg if config.policy == "orca+fov" else config.fov_deg
