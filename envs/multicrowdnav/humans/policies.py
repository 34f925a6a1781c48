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
from ..world import World
from .orca import orca_velocities
from .social_force import social_force_velocities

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
