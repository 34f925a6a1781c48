"""An AttnGraph-style baseline policy (Liu et al., 2023), the paper's single-robot reference.

AttnGraph treats the robot apart from the crowd: every other entity (other robots included, seen as humans,
as in the paper's comparison) is embedded from its current and predicted positions, the entities attend to
each other (human-human self-attention over the observed set), then the robot's embedding attends to them
(robot-crowd attention). The result, concatenated with the robot's own embedding, feeds the same recurrent
core and heads as MultiSoc (:class:`~sb3_multisoc.policies.RecurrentGraphPolicy`).
"""

from __future__ import annotations

import math

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from .layers import MASKED_LOGIT, forward_in_size_buckets, mlp
from .multisoc import RecurrentGraphPolicy, check_observation_space

#: size presets; ``paper`` follows CrowdNav++'s AttnGraph (embeddings 64, attention 64, GRU 128, heads 256)
ATTNGRAPH_ARCHITECTURES: dict[str, dict[str, int]] = {
    "paper": {"node_hidden": 128, "node_size": 64, "hh_heads": 8, "ego_hidden": 256, "embed_size": 64,
              "rnn_hidden": 128, "head_width": 256},
    "compact": {"node_hidden": 64, "node_size": 32, "hh_heads": 4, "ego_hidden": 64, "embed_size": 32,
                "rnn_hidden": 64, "head_width": 64},
}


class AttnGraphExtractor(BaseFeaturesExtractor):
    """Entity embedding -> entity self-attention -> robot-to-crowd attention; concatenated with the robot.

    Only the trajectory columns of the node features are used (the robot/human label is dropped), and the
    robot's own slot is excluded from the crowd. With nobody observed the crowd feature is zero. In the layout
    of a scene with obstacles the ``is_obstacle`` label is kept too, after the trajectory (a static wall point
    is then not taken for a standing human); obstacle nodes enter the same attention as the entities.

    :param observation_space: MultiCrowdNav observation space
    :param node_hidden: hidden width of the entity MLP
    :param node_size: entity embedding width, also the attention width
    :param hh_heads: heads of the entity self-attention
    :param ego_hidden: hidden width of the robot MLP
    :param embed_size: width of the robot embedding and of the crowd feature
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        node_hidden: int = 128,
        node_size: int = 64,
        hh_heads: int = 8,
        ego_hidden: int = 256,
        embed_size: int = 64,
    ) -> None:
        layout = check_observation_space(observation_space)
        super().__init__(observation_space, features_dim=2 * embed_size)
        if node_size % hh_heads:
            raise ValueError(f"node_size={node_size} must be divisible by hh_heads={hh_heads}")
        self.n_trajectory = layout.trajectory.stop  # the positions, without the labels
        #: the ``is_obstacle`` column, kept as an input in the layout with obstacles (else None)
        self.obstacle_column = layout.label_obstacle if layout.has_obstacles else None
        n_inputs = self.n_trajectory + (self.obstacle_column is not None)
        self.hh_heads = hh_heads
        self.node_mlp = mlp([n_inputs, node_hidden, node_size])
        self.hh_qkv = nn.Linear(node_size, 3 * node_size)
        self.hh_out = nn.Linear(node_size, node_size)
        self.robot_mlp = mlp([layout.EGO_SIZE, ego_hidden, embed_size])
        self.query = nn.Linear(embed_size, node_size, bias=False)
        self.key_value = nn.Linear(node_size, node_size + embed_size, bias=False)
        self.embed_size = embed_size

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return forward_in_size_buckets(observations, self._forward)

    def _forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        robot = self.robot_mlp(observations["ego"])
        mask = observations["node_mask"][:, 1:]  # the crowd: every slot but the robot's own
        if mask.shape[1] == 0:  # nobody observed in the whole group
            return th.cat([robot.new_zeros(robot.shape[0], self.embed_size), robot], dim=-1)
        crowd = observations["nodes"][:, 1:, : self.n_trajectory]
        if self.obstacle_column is not None:
            column = self.obstacle_column
            crowd = th.cat([crowd, observations["nodes"][:, 1:, column : column + 1]], dim=-1)
        batch, n_nodes, _ = crowd.shape
        valid = mask > 0
        pair = valid.unsqueeze(1) & valid.unsqueeze(2)  # (B, N, N)
        h = self.node_mlp(crowd)
        head = h.shape[-1] // self.hh_heads
        q, k, v = self.hh_qkv(h).view(batch, n_nodes, 3, self.hh_heads, head).permute(2, 0, 3, 1, 4)
        scores = (q @ k.transpose(-1, -2) / math.sqrt(head)).masked_fill(~pair.unsqueeze(1), MASKED_LOGIT)
        attended = self.hh_out((th.softmax(scores, dim=-1) @ v).transpose(1, 2).reshape(batch, n_nodes, -1))
        attended = attended + h  # residual: an entity that sees nobody keeps its own embedding
        query = self.query(robot).unsqueeze(1)  # (B, 1, node_size)
        keys, values = self.key_value(attended).split([attended.shape[-1], self.embed_size], dim=-1)
        logits = (query @ keys.transpose(1, 2)).squeeze(1) / math.sqrt(keys.shape[-1])
        weights = th.softmax(logits.masked_fill(~valid, MASKED_LOGIT), dim=-1) * valid
        crowd_feature = (weights.unsqueeze(1) @ values).squeeze(1)  # zero when nobody is observed
        return th.cat([crowd_feature, robot], dim=-1)


class AttnGraphPolicy(RecurrentGraphPolicy):
    """AttnGraph-style recurrent policy for RecurrentPPO: ``RecurrentPPO("AttnGraphPolicy", env)``.

    :param architecture: ``"paper"`` or ``"compact"`` (see :data:`ATTNGRAPH_ARCHITECTURES`); sizes can be
        given as keywords (``node_size``, ``hh_heads``, ``embed_size``, ``rnn_hidden``, ``head_width``, ...)
    """

    extractor_class = AttnGraphExtractor
    architectures = ATTNGRAPH_ARCHITECTURES
