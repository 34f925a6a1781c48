"""The policies: MultiSoc and the AttnGraph-style baseline for RecurrentPPO, and what they are made of.

* :mod:`.multisoc`: :class:`MultiSocPolicy`, its features extractor and :class:`RecurrentGraphPolicy`, the base
  of both policies (graph extractor -> one RNN shared by actor and critic -> Gaussian actor and value heads);
* :mod:`.attngraph`: :class:`AttnGraphPolicy`;
* :mod:`.layers`: the Edge-Selector, the GAT coordinator and the MLPs; :mod:`.kernels` their numba kernels;
  :mod:`.rnn` the GRU over whole sequences of the PPO update;
* :mod:`.buffers`: the rollout buffer that pads minibatch sequences in one gather; :mod:`.parallel`: the update
  workers that share each PPO minibatch.

SB3 ``.zip`` files saved before this package had subpackages name ``sb3_multisoc.policies.MultiSocPolicy``:
the names below keep them loading.
"""

from .attngraph import AttnGraphExtractor, AttnGraphPolicy
from .multisoc import (
    ARCHITECTURES,
    DEFAULT_GUMBEL_SCHEDULE,
    EGO_ROW,
    MultiSocExtractor,
    MultiSocPolicy,
    RecurrentGraphPolicy,
    count_parameters,
)

__all__ = [
    "ARCHITECTURES",
    "DEFAULT_GUMBEL_SCHEDULE",
    "EGO_ROW",
    "AttnGraphExtractor",
    "AttnGraphPolicy",
    "MultiSocExtractor",
    "MultiSocPolicy",
    "RecurrentGraphPolicy",
    "count_parameters",
]
