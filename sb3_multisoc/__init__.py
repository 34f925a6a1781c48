"""sb3-multisoc: Stable-Baselines3 plugin for multi-robot social navigation on MultiCrowdNav.

Importing the package registers ``"MultiSocPolicy"`` and ``"AttnGraphPolicy"`` as RecurrentPPO policy aliases::

    import sb3_multisoc
    from sb3_contrib import RecurrentPPO

    env = sb3_multisoc.make_vec_env("R5H20", n_copies=16)
    model = RecurrentPPO("MultiSocPolicy", env)
    model.learn(1_000_000, callback=[sb3_multisoc.GumbelTemperatureCallback(), sb3_multisoc.BatchedSequencesCallback()])
"""

from sb3_contrib import RecurrentPPO

from .attngraph import AttnGraphExtractor, AttnGraphPolicy
from .buffers import BatchedRecurrentDictRolloutBuffer, BatchedSequencesCallback
from .callbacks import (
    GumbelTemperatureCallback,
    TimeLimitBootstrapCallback,
    TorchThreadsCallback,
    gumbel_temperature,
    terminal_values,
)
from .parallel import ParallelUpdateCallback, UpdateWorkers
from .policies import ARCHITECTURES, MultiSocExtractor, MultiSocPolicy, RecurrentGraphPolicy
from .vec_env import MultiRobotVecEnv, make_vec_env, make_vec_normalize

__version__ = "0.1.0"

RecurrentPPO.policy_aliases["MultiSocPolicy"] = MultiSocPolicy
RecurrentPPO.policy_aliases["AttnGraphPolicy"] = AttnGraphPolicy

__all__ = [
    "ARCHITECTURES",
    "AttnGraphExtractor",
    "AttnGraphPolicy",
    "BatchedRecurrentDictRolloutBuffer",
    "BatchedSequencesCallback",
    "GumbelTemperatureCallback",
    "MultiRobotVecEnv",
    "MultiSocExtractor",
    "MultiSocPolicy",
    "ParallelUpdateCallback",
    "RecurrentGraphPolicy",
    "TimeLimitBootstrapCallback",
    "TorchThreadsCallback",
    "UpdateWorkers",
    "gumbel_temperature",
    "make_vec_env",
    "make_vec_normalize",
    "terminal_values",
]
