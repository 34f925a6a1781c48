"""sb3-multisoc: Stable-Baselines3 plugin for multi-robot social navigation on MultiCrowdNav.

Importing the package registers ``"MultiSocPolicy"`` and ``"AttnGraphPolicy"`` as RecurrentPPO policy aliases::

    import sb3_multisoc
    import importlib
import importlib.abc
import importlib.util
import sys
from typing import Any

from sb3_contrib import RecurrentPPO

    env = sb3_multisoc.make_vec_env("R5H20", n_copies=16)
    model = RecurrentPPO("MultiSocPolicy", env)
    model.learn(1_000_000, callback=[sb3_multisoc.GumbelTemperatureCallback(), sb3_multisoc.BatchedSequencesCallback()])
"""

import importlib
import importlib.abc
import importlib.util
import sys
from typing import Any

from sb3_contrib import RecurrentPPO

from .policies.attngraph import AttnGraphExtractor, AttnGraphPolicy
from .policies.buffers import BatchedRecurrentDictRolloutBuffer, BatchedSequencesCallback
from .policies.multisoc import ARCHITECTURES, MultiSocExtractor, MultiSocPolicy, RecurrentGraphPolicy
from .policies.parallel import ParallelUpdateCallback, UpdateWorkers
from .run.callbacks import (
    GumbelTemperatureCallback,
    TimeLimitBootstrapCallback,
    TorchThreadsCallback,
    gumbel_temperature,
    terminal_values,
)
from .vec_env import MultiRobotVecEnv, make_vec_env, make_vec_normalize

__version__ = "0.1.0"

#: the modules of the flat layout before the subpackages -> where they are now. SB3 ``.zip`` files pickle class
#: paths (``sb3_multisoc.policies.attngraph.AttnGraphPolicy``), and user code imports them: both keep working.
MOVED_MODULES = {
    f"sb3_multisoc.{old}": f"sb3_multisoc.{new}"
    for old, new in {
        "attngraph": "policies.attngraph", "layers": "policies.layers", "kernels": "policies.kernels",
        "rnn": "policies.rnn", "buffers": "policies.buffers", "parallel": "policies.parallel",
        "controllers": "evaluation.controllers", "shield": "evaluation.shield", "reporting": "evaluation.reporting",
        "tables": "evaluation.tables", "paper": "evaluation.paper", "classical": "baselines.classical",
        "cli": "run.cli", "training": "run.training", "zoo": "run.zoo", "resume": "run.resume",
        "snapshot": "run.snapshot", "tune": "run.tune", "tracking": "run.tracking", "integrity": "run.integrity",
        "callbacks": "run.callbacks", "distributed": "run.distributed",
    }.items()
}


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Import a name of :data:`MOVED_MODULES` as the module it moved to (the same module object)."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if name not in MOVED_MODULES:
            return None
        return importlib.util.spec_from_loader(name, self)

    def __init__(self) -> None:
        self._specs: dict[str, Any] = {}

    def create_module(self, spec: Any) -> Any:
        module = importlib.import_module(MOVED_MODULES[spec.name])
        self._specs[module.__name__] = module.__spec__
        return module

    def exec_module(self, module: Any) -> None:
        # the import system gave the module the alias's spec: give it back its own
        module.__spec__ = self._specs[module.__name__]


if not any(isinstance(finder, _MovedModules) for finder in sys.meta_path):
    sys.meta_path.append(_MovedModules())

RecurrentPPO.policy_aliases["MultiSocPolicy"] = MultiSocPolicy
RecurrentPPO.policy_aliases["AttnGraphPolicy"] = AttnGraphPolicy

__all__ = [
    "ARCHITECTURES",
    "MOVED_MODULES",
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
