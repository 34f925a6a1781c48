"""MultiCrowdNav: a fast multi-robot crowd navigation simulator (PettingZoo ParallelEnv).

>>> import multicrowdnav
>>> env = multicrowdnav.parallel_env("R5H20", render_mode="rgb_array")
>>> observations, infos = env.reset(seed=0)
"""

from .batched import BatchedMultiCrowdNav
from .config import (
    HUMAN_POLICIES,
    MODES,
    SCENARIOS,
    GeometryConfig,
    HumanConfig,
    MultiCrowdNavConfig,
    RewardConfig,
    RobotConfig,
    config_from_dict,
    make_config,
    parse_env_id,
)
from .env import MultiCrowdNavEnv, parallel_env
from .observation import ObservationLayout
from .scenarios import RandomObstacles
from .world import ACTIVE, COLLIDED, REACHED_GOAL, STATUS_NAMES, TIMED_OUT, World, WorldBatch

__version__ = "0.1.0"

__all__ = [
    "ACTIVE",
    "BatchedMultiCrowdNav",
    "COLLIDED",
    "HUMAN_POLICIES",
    "MODES",
    "REACHED_GOAL",
    "SCENARIOS",
    "STATUS_NAMES",
    "TIMED_OUT",
    "GeometryConfig",
    "HumanConfig",
    "MultiCrowdNavConfig",
    "MultiCrowdNavEnv",
    "ObservationLayout",
    "RandomObstacles",
    "RewardConfig",
    "RobotConfig",
    "World",
    "WorldBatch",
    "config_from_dict",
    "make_config",
    "parallel_env",
    "parse_env_id",
]
