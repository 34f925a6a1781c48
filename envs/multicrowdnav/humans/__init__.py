"""Human motion policies: ORCA, social force, their mix, and ORCA limited to each human's field of view."""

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
    "MixedPolicy",
    "ORCAPolicy",
    "SocialForcePolicy",
    "human_fov_deg",
    "make_human_policy",
    "orca_velocities",
    "preferred_velocity",
    "social_force_velocities",
]
