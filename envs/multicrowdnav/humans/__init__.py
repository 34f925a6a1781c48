"""Human motion policies: ORCA, social force, their mix, ORCA limited to each human's field of view, and JuPedSim's
agents (the optional ``jupedsim`` package, imported when such a policy is built)."""

from .jupedsim_policy import JuPedSimPolicy
from .orca import orca_velocities
from .policies import (
    HumanPolicy,
    MixedPolicy,
    ORCAPolicy,
    SocialForcePolicy,
    human_fov_deg,
    make_human_policy,
    preferred_velocity,
)
from .social_force import social_force_velocities

__all__ = [
    "HumanPolicy",
    "JuPedSimPolicy",
    "MixedPolicy",
    "ORCAPolicy",
    "SocialForcePolicy",
    "human_fov_deg",
    "make_human_policy",
    "orca_velocities",
    "preferred_velocity",
    "social_force_velocities",
]
