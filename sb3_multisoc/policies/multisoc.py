"""MultiSocPolicy: the MultiSoc graph-attention recurrent policy for sb3-contrib's RecurrentPPO.

Pipeline for robot ``j`` (paper Fig. 4): node MLP -> Edge-Selector (multi-head attention + hard
Gumbel-softmax, at most ``n_head`` edges per node) -> Crowd Coordinator (one GAT layer on the sparse graph,
read at the ego node) ; Intrinsic Coordinator (MLP on the ego vector) -> concatenation ``v_const`` -> GRU ->
actor (Gaussian mean, state-independent log-std) and critic heads.

The features extractor (:class:`MultiSocExtractor`) computes ``v_const``; :class:`MultiSocPolicy` extends
:class:`~sb3_contrib.common.recurrent.policies.RecurrentActorCriticPolicy` with a GRU (or LSTM) shared by
actor and critic, trained by both losses, and runs each minibatch's sequences in one RNN call.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from multicrowdnav.observation import ObservationLayout

from .kernels import kernels_enabled
from .layers import RAY_KERNEL, CrowdCoordinator, EdgeSelector, RayEncoder, forward_in_size_buckets, mlp
from .rnn import gru_sequence, gru_sequence_applies

#: Architecture presets. ``paper`` follows the paper's sizes (about 2M parameters); ``compact`` is for CPUs.
ARCHITECTURES: dict[str, dict[str, int]] = {
    "paper": {
        "node_hidden": 128,
        "node_size": 512,
        "n_head": 4,
        "gat_hidden": 128,
        "gat_width": 256,
        "gat_heads": 8,
        "ego_hidden": 256,
        "embed_size": 64,
        "rnn_hidden": 128,
        "head_width": 256,
    },
    # node and GAT layers 48 wide: 10-15% faster CPU training than 64 wide (benchmarks/train_throughput.py
    # --sizes), learning about as well on the demo recipe (4 seeds, docs/benchmarks.md); 32 wide learned worse
    "compact": {
        "node_hidden": 48,
        "node_size": 48,
        "n_head": 4,
        "gat_hidden": 48,
        "gat_width": 48,
        "gat_heads": 4,
        "ego_hidden": 64,
        "embed_size": 32,
        "rnn_hidden": 64,
        "head_width": 64,
    },
}

#: Gumbel temperature schedule of the paper's table: start 5, base 0.05, min 0.03
DEFAULT_GUMBEL_SCHEDULE = {"start": 5.0, "base": 0.05, "min": 0.03}

#: the ego robot's own node slot in the observation
EGO_ROW = slice(0, 1)


def check_node_position_scale(value: object) -> None:
    """ValueError unless ``value`` is None or a finite length > 0 [m] (``node_position_scale``)."""
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"node_position_scale={value!r} is not allowed; allowed: None (positions in metres) or a "
                         "finite length > 0 [m], e.g. the sensor range")


def check_observation_space(observation_space: spaces.Space) -> ObservationLayout:
    """The layout of a MultiCrowdNav observation space; ValueError naming what is wrong for another space."""
    return ObservationLayout.from_space(observation_space)


class MultiSocExtractor(BaseFeaturesExtractor):
    """Edge-Selector + Crowd Coordinator + Intrinsic Coordinator -> ``v_const`` (width ``2 * embed_size``).

    Only the ego row of the graph is computed past the shared node attention (a one-layer GAT read at the
    ego node depends only on the ego's neighbourhood), and samples are processed in groups cut to the node
    slots they fill (:func:`~sb3_multisoc.policies.layers.forward_in_size_buckets`); both shortcuts are exact (see
    the tests).

    Obstacle nodes (the layout of a scene with obstacles) are nodes like the entities: their ``is_obstacle``
    label is one more node input, and the ego's visibility row lets the selector choose them as edges.

    :param observation_space: MultiCrowdNav observation space (either layout)
    :param node_hidden: hidden width of the node MLP
    :param node_size: node embedding width, also the Edge-Selector attention width
    :param n_head: Edge-Selector heads N_head (edges kept per node)
    :param gat_hidden: hidden width of the GAT node MLP
    :param gat_width: GAT width
    :param gat_heads: GAT heads
    :param ego_hidden: hidden width of the Intrinsic Coordinator
    :param embed_size: width of each half of ``v_const``
    :param temperature: initial Gumbel temperature (a callback anneals it)
    :param ego_position: the Intrinsic Coordinator reads the robot's absolute position (``ego[0:2]``, the paper's
        input); False zeroes it there, so that the policy depends only on relative quantities (goal, neighbours,
        walls) and cannot learn where in a scene things happen (a circle-crossing policy learns to detour round
        the centre, which walks it into a corridor's wall)
    :param wall_nodes: with a ``wall_rays`` key in the observations (``robot.wall_rays``), whether the obstacle
        nodes stay candidates of the Edge-Selector; False (the default there): the walls reach the policy through
        the rays only, and the selector and the GAT choose among robots and humans. Without rays: must be True
    :param node_position_scale: a length [m] the node positions (current and predicted, relative to the robot)
        are divided by before the node MLP, e.g. the sensor range, so that they enter the network in about
        [-1, 1]; None (the paper's input): in metres. The labels are not scaled

    Walls as their own input: when the observation space has ``wall_rays`` (the range profile of the static
    obstacles), a :class:`~sb3_multisoc.policies.layers.RayEncoder` (a circular 1-D convolution) turns it into
    features that join the ego vector at the Intrinsic Coordinator's input, so that the nearest wall reaches the
    policy in every step whatever the selector picks. A space without the key builds exactly the paper's network.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        node_hidden: int = 128,
        node_size: int = 512,
        n_head: int = 4,
        gat_hidden: int = 128,
        gat_width: int = 256,
        gat_heads: int = 8,
        ego_hidden: int = 256,
        embed_size: int = 64,
        temperature: float = DEFAULT_GUMBEL_SCHEDULE["start"],
        ego_position: bool = True,
        wall_nodes: bool | None = None,
        node_position_scale: float | None = None,
    ) -> None:
        layout = check_observation_space(observation_space)
        check_node_position_scale(node_position_scale)
        kernels_enabled()  # a bad SB3_MULTISOC_KERNELS value fails here, not in the middle of a rollout
        super().__init__(observation_space, features_dim=2 * embed_size)
        node_features = observation_space["nodes"].shape[-1]
        ego_features = observation_space["ego"].shape[0]
        self.node_mlp = mlp([node_features, node_hidden, node_size])
        self.edge_selector = EdgeSelector(node_size, node_size, n_head)
        self.crowd_coordinator = CrowdCoordinator(node_size, gat_hidden, gat_width, gat_heads)
        self.crowd_embed = nn.Sequential(nn.Linear(gat_width, embed_size), nn.ReLU())
        self.n_wall_rays = layout.n_wall_rays
        if wall_nodes is None:
            wall_nodes = not self.n_wall_rays
        if not isinstance(wall_nodes, bool) or (not wall_nodes and not self.n_wall_rays):
            raise ValueError(f"wall_nodes={wall_nodes!r} is not allowed here: False needs the wall_rays key in the "
                             "observations (robot.wall_rays > 0); allowed: True, or None for the default")
        self.wall_nodes = wall_nodes
        #: the ``is_obstacle`` column of the nodes, whose nodes the selector does not see (-1: it sees every node)
        self._hidden_label = -1 if wall_nodes or not layout.has_obstacles else layout.label_column("is_obstacle")
        ray_features = 0
        if self.n_wall_rays:
            if self.n_wall_rays < RAY_KERNEL:
                raise ValueError(f"robot.wall_rays={self.n_wall_rays} is too few for MultiSocPolicy, whose ray encoder "
                                 f"convolves windows of {RAY_KERNEL} rays; allowed: 0 (no rays) or >= {RAY_KERNEL}")
            self.ray_encoder = RayEncoder(self.n_wall_rays)
            ray_features = self.ray_encoder.out[0].out_features
        self.intrinsic_coordinator = mlp([ego_features + ray_features, ego_hidden, embed_size])
        self.register_buffer("temperature", th.tensor(float(temperature)))
        self.ego_position = bool(ego_position)
        if not self.ego_position:  # not a buffer: models saved before the option keep their state dict
            mask = th.ones(ego_features)
            mask[ObservationLayout.EGO_POSITION] = 0.0
            self._ego_mask = mask
        self.node_position_scale = node_position_scale
        if node_position_scale is not None:  # not a buffer: models saved before the option keep their state dict
            factors = th.ones(node_features)
            factors[layout.columns.trajectory_start:layout.columns.trajectory_stop] = 1.0 / node_position_scale
            self._node_factors = factors
        #: sample edges with Gumbel noise (training and rollouts); False: argmax edges (evaluation)
        self.stochastic_edges = True

    @contextlib.contextmanager
    def deterministic_edges(self, enabled: bool = True) -> Iterator[None]:
        """Within the block, edges are the argmax of the selector's logits (no Gumbel noise)."""
        previous = self.stochastic_edges
        self.stochastic_edges = previous and not enabled
        try:
            yield
        finally:
            self.stochastic_edges = previous

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        # the graph stage per node-count group, the per-sample stage once over all of them
        return forward_in_size_buckets(observations, self._graph_stage, finish=self._sample_stage)

    def forward_ego(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        """``v_const`` of the ego row, (B, 2 * embed_size), computing only what that row depends on.

        Equals ``forward_rows(observations, EGO_ROW, trim=False)[:, 0]`` in value and gradient (tested): past
        the node MLP and the selector's keys and values, only the ego and the nodes it selects are computed
        (:meth:`~sb3_multisoc.policies.layers.EdgeSelector.forward_ego`).
        """
        return self._sample_stage(*self._graph_stage(observations))

    def _graph_stage(self, observations: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """The part that depends on the node slots: the Edge-Selector at the ego row.

        :return: ``(attended, weights, ego)``: (B, 1 + n_head, node_size) attended features of the ego and its
            candidate neighbours, (B, n_head) their edge weights, and the (B, ego) intrinsic inputs. With fewer
            than ``n_head`` slots the candidates are padded with zero features of weight 0, which the GAT masks
            exactly, so that every group has the same shapes.
        """
        node_mask = self._node_mask(observations)
        visibility = observations["visibility"] * node_mask.unsqueeze(1) * node_mask.unsqueeze(2)
        embedded = self.embed_nodes(observations["nodes"])
        attended, weights, _ = self.edge_selector.forward_ego(
            embedded, visibility, self.temperature, self.stochastic_edges
        )
        missing = self.edge_selector.n_heads - weights.shape[1]
        if missing > 0:
            attended = F.pad(attended, (0, 0, 0, missing))
            weights = F.pad(weights, (0, missing))
        return attended, weights, self._intrinsic_inputs(observations)

    def embed_nodes(self, nodes: th.Tensor) -> th.Tensor:
        """The node MLP on (..., N, F) node rows, their positions first divided by ``node_position_scale``."""
        if self.node_position_scale is not None:
            nodes = nodes * self._node_factors.to(nodes.device, nodes.dtype)
        return self.node_mlp(nodes)

    def _node_mask(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        """The node mask, without the obstacle nodes when they are not the selector's candidates (``wall_nodes``)."""
        if self._hidden_label < 0:
            return observations["node_mask"]
        # the label may be normalised (VecNormalize): an obstacle's is above the ego's own (a robot, label 0)
        labels = observations["nodes"][..., self._hidden_label]
        mask = observations["node_mask"] * (labels <= labels[:, :1])
        mask[:, 0] = observations["node_mask"][:, 0]
        return mask

    def _intrinsic_inputs(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        """The Intrinsic Coordinator's input: the ego vector (see :meth:`_ego`) and the wall rays' features."""
        ego = self._ego(observations["ego"])
        if not self.n_wall_rays:
            return ego
        return th.cat([ego, self.ray_encoder(observations["wall_rays"])], dim=-1)

    def _ego(self, ego: th.Tensor) -> th.Tensor:
        """The Intrinsic Coordinator's input: the ego vector, without the absolute position unless ``ego_position``."""
        if self.ego_position:
            return ego
        return ego * self._ego_mask.to(ego.device, ego.dtype)

    def _sample_stage(self, attended: th.Tensor, weights: th.Tensor, ego: th.Tensor) -> th.Tensor:
        """The per-sample part: the GAT read at the ego row, its embedding and the Intrinsic Coordinator."""
        crowd = self.crowd_embed(self.crowd_coordinator.forward_ego(attended, weights))[:, 0]
        return th.cat([crowd, self.intrinsic_coordinator(ego)], dim=-1)

    def forward_rows(self, observations: dict[str, th.Tensor], rows: slice, trim: bool = True) -> th.Tensor:
        """``v_const`` for the given node rows: (B, R, 2 * embed_size). The policy uses the ego row.

        :param observations: batched observation tensors
        :param rows: node rows to compute (``slice(None)`` for the straightforward all-rows computation)
        :param trim: drop the trailing node slots that are padding in the whole batch
        """
        nodes = observations["nodes"]
        node_mask = self._node_mask(observations)
        visibility = observations["visibility"]
        if trim:
            filled = node_mask.amax(dim=0) > 0
            n_keep = int(filled.nonzero().max().item()) + 1 if bool(filled.any()) else 1
            nodes, node_mask, visibility = nodes[:, :n_keep], node_mask[:, :n_keep], visibility[:, :n_keep, :n_keep]
        # padded slots see nothing and are seen by nothing
        visibility = visibility * node_mask.unsqueeze(1) * node_mask.unsqueeze(2)
        embedded = self.embed_nodes(nodes)
        attended, adjacency, _ = self.edge_selector(
            embedded, visibility, rows, self.temperature, self.stochastic_edges
        )
        crowd = self.crowd_embed(self.crowd_coordinator(attended, adjacency, rows))
        ego = self.intrinsic_coordinator(self._intrinsic_inputs(observations)).unsqueeze(1).expand(
            -1, crowd.shape[1], -1)
        return th.cat([crowd, ego], dim=-1)

    def selected_edges(self, observations: dict[str, th.Tensor], rows: slice = EGO_ROW) -> th.Tensor:
        """(B, R, N) 0/1 adjacency the selector samples for ``rows`` (for tests and visualisation)."""
        visibility = observations["visibility"] * observations["node_mask"].unsqueeze(1)
        visibility = visibility * observations["node_mask"].unsqueeze(2)
        embedded = self.embed_nodes(observations["nodes"])
        _, adjacency, _ = self.edge_selector(embedded, visibility, rows, self.temperature, self.stochastic_edges)
        return adjacency.detach()


class RecurrentGraphPolicy(RecurrentActorCriticPolicy):
    """Graph features extractor -> RNN shared by actor and critic -> Gaussian actor and value heads.

    The base of :class:`MultiSocPolicy` and :class:`~sb3_multisoc.policies.attngraph.AttnGraphPolicy`. Subclasses set
    :attr:`extractor_class`, the size presets :attr:`architectures` (the keys passed to the extractor, plus
    ``rnn_hidden`` and ``head_width``), and may add extractor arguments in :meth:`_extra_extractor_kwargs`.
    The RNN is trained by both the actor and the critic losses (one optimizer, as in the paper).

    :param observation_space: MultiCrowdNav Dict observation space
    :param action_space: Box action space (velocity)
    :param lr_schedule: learning-rate schedule
    :param architecture: name of a size preset; any size can also be given as its own keyword
    :param rnn_type: ``"gru"`` (the paper) or ``"lstm"``
    :param activation_fn: activation of the actor and critic heads (Tanh, as in the paper)
    :param kwargs: sizes overriding the preset, then other :class:`RecurrentActorCriticPolicy` arguments
        (``ortho_init``, ``log_std_init``, ``optimizer_class``, ``optimizer_kwargs``, ``net_arch``, ...)
    """

    extractor_class: type[BaseFeaturesExtractor]
    architectures: dict[str, dict[str, int]]

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        architecture: str = "paper",
        rnn_type: str = "gru",
        activation_fn: type[nn.Module] = nn.Tanh,
        **kwargs: Any,
    ) -> None:
        check_observation_space(observation_space)
        preset = self._preset(architecture)
        if rnn_type not in ("gru", "lstm"):
            raise ValueError(f"rnn_type={rnn_type!r} is not allowed; choose 'gru' or 'lstm'")
        sizes = dict(preset)
        for name in list(sizes):
            value = kwargs.pop(name, None)
            if value is not None:
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ValueError(f"{name}={value!r} must be a positive integer")
                sizes[name] = value
        for forbidden in ("features_extractor_class", "shared_lstm", "enable_critic_lstm", "lstm_hidden_size"):
            if forbidden in kwargs:
                raise ValueError(f"{forbidden} is set by {type(self).__name__}; use its own arguments instead")
        self.architecture = architecture
        self.rnn_type = rnn_type
        self.sizes = sizes
        extractor_kwargs = {k: v for k, v in sizes.items() if k not in ("rnn_hidden", "head_width")}
        extractor_kwargs.update(self._extra_extractor_kwargs())
        kwargs.setdefault("net_arch", {"pi": [sizes["head_width"]] * 2, "vf": [sizes["head_width"]] * 2})
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            activation_fn=activation_fn,
            features_extractor_class=self.extractor_class,
            features_extractor_kwargs=extractor_kwargs,
            share_features_extractor=True,
            lstm_hidden_size=sizes["rnn_hidden"],
            n_lstm_layers=1,
            shared_lstm=True,
            enable_critic_lstm=False,
            **kwargs,
        )
        if rnn_type == "gru":
            # RecurrentPPO sizes its state buffers from lstm_actor.num_layers / hidden_size; a GRU has both
            self.lstm_actor = nn.GRU(self.features_dim, sizes["rnn_hidden"], num_layers=1)
        # the parent built the optimizer before the swap: rebuild it so the new RNN is trained
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)
        #: worker processes that share the gradient-enabled evaluate_actions of PPO minibatches
        #: (:class:`~sb3_multisoc.policies.parallel.UpdateWorkers`, set by ParallelUpdateCallback during learn), or None
        self.update_workers: Any = None

    def _extra_extractor_kwargs(self) -> dict[str, Any]:
        return {}

    @classmethod
    def _preset(cls, architecture: str) -> dict[str, int]:
        """The sizes of preset ``architecture``; an unknown name fails, naming the presets."""
        if architecture not in cls.architectures:
            raise ValueError(f"architecture={architecture!r} is not allowed; choose one of {list(cls.architectures)}")
        return cls.architectures[architecture]

    @classmethod
    def explicit_sizes(cls, policy_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
        """``policy_kwargs`` with every size of its preset written out (sizes already given are kept).

        SB3 saves the ``policy_kwargs`` a model was built with, not the sizes they resolved to, so a model saved
        with only ``architecture="compact"`` would load with whatever that preset means at load time.
        ``sb3-multisoc train`` builds its models from the explicit form, which loads the same network whatever
        later versions do to the presets.

        :param policy_kwargs: keyword arguments of the policy (``architecture`` defaults to ``"paper"``)
        :return: a new dict with ``architecture`` and every size of :attr:`architectures` set
        """
        kwargs = dict(policy_kwargs or {})
        for name, value in cls._preset(kwargs.setdefault("architecture", "paper")).items():
            if kwargs.get(name) is None:
                kwargs[name] = value
        return kwargs

    def load_state_dict(self, state_dict: Mapping[str, Any], strict: bool = True, assign: bool = False) -> Any:
        # a model saved with only a preset's name, whose sizes have changed since: say so, not "size mismatch"
        own = self.state_dict()
        mismatched = [
            f"{name} {tuple(tensor.shape)} (this policy: {tuple(own[name].shape)})"
            for name, tensor in state_dict.items()
            if name in own and tuple(tensor.shape) != tuple(own[name].shape)
        ]
        if mismatched:
            raise ValueError(
                f"the saved parameters do not fit this {type(self).__name__} with sizes {self.sizes} "
                f"(architecture={self.architecture!r}): {'; '.join(mismatched[:3])}"
                f"{' ...' if len(mismatched) > 3 else ''}. A model saved with only architecture='compact' before "
                "the compact preset's node and GAT layers became 48 wide loads with RecurrentPPO.load(path, "
                "custom_objects={'policy_kwargs': {'architecture': 'compact', 'node_hidden': 64, 'node_size': 64, "
                "'gat_hidden': 64, 'gat_width': 64}}); otherwise pass the sizes it was trained with"
            )
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    def set_training_mode(self, mode: bool) -> None:
        # SB3 calls this on every predict(); the recursive Module.train() over the graph layers was about a
        # sixth of an evaluation step. The mode only needs setting when it changes.
        if self.training != mode:
            super().set_training_mode(mode)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for key in ("features_extractor_class", "features_extractor_kwargs", "share_features_extractor",
                    "lstm_hidden_size", "n_lstm_layers", "shared_lstm", "enable_critic_lstm", "lstm_kwargs"):
            data.pop(key, None)
        data.update(architecture=self.architecture, rnn_type=self.rnn_type, **self.sizes)
        return data

    @property
    def extractor(self) -> BaseFeaturesExtractor:
        return self.features_extractor

    # ------------------------------------------------------------------ recurrent core
    def _run_rnn(
        self, features: th.Tensor, states: tuple[th.Tensor, th.Tensor], episode_starts: th.Tensor
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        """RNN over the (padded) sequences of a batch, in one call when resets only happen at t = 0.

        RecurrentPPO cuts its minibatch sequences at episode starts, so within a sequence a reset can only
        be at its first step; then resetting the initial state and running the whole sequence at once is
        exactly the step-by-step loop. Other inputs fall back to the loop.

        :param features: (n_seq * T, F) features, sequence-major
        :param states: ``(h, c)`` each (1, n_seq, hidden); ``c`` is unused by a GRU
        :param episode_starts: (n_seq * T,) 1 where a new episode starts
        :return: (n_seq * T, hidden) outputs and the final ``(h, c)``
        """
        rnn = self.lstm_actor
        n_seq = states[0].shape[1]
        sequence = features.reshape(n_seq, -1, rnn.input_size).swapaxes(0, 1)  # (T, n_seq, F)
        starts = episode_starts.reshape(n_seq, -1).swapaxes(0, 1)  # (T, n_seq)
        is_gru = isinstance(rnn, nn.GRU)
        if bool(th.all(starts[1:] == 0.0)):
            keep = (1.0 - starts[0]).view(1, n_seq, 1)
            if is_gru:
                if sequence.shape[0] > 1 and th.is_grad_enabled() and gru_sequence_applies(sequence):
                    # the PPO update: one autograd node for the whole sequence (same values and gradients)
                    output, h = gru_sequence(rnn, sequence, keep * states[0])
                else:
                    output, h = rnn(sequence, keep * states[0])
                new_states = (h, states[1])
            else:
                output, new_states = rnn(sequence, (keep * states[0], keep * states[1]))
        else:
            outputs = []
            h, c = states
            for step, start in zip(sequence, starts, strict=True):
                keep = (1.0 - start).view(1, n_seq, 1)
                if is_gru:
                    out, h = rnn(step.unsqueeze(0), keep * h)
                else:
                    out, (h, c) = rnn(step.unsqueeze(0), (keep * h, keep * c))
                outputs.append(out)
            output = th.cat(outputs)
            new_states = (h, c)
        return th.flatten(output.transpose(0, 1), start_dim=0, end_dim=1), new_states

    def _latents(
        self, obs: th.Tensor, states: RNNStates | tuple[th.Tensor, th.Tensor], episode_starts: th.Tensor
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        features = self.extract_features(obs)
        pi_states = states.pi if isinstance(states, RNNStates) else states
        return self._run_rnn(features, pi_states, episode_starts)

    def forward(
        self, obs: th.Tensor, lstm_states: RNNStates, episode_starts: th.Tensor, deterministic: bool = False
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, RNNStates]:
        latent, states = self._latents(obs, lstm_states, episode_starts)
        distribution = self._get_action_dist_from_latent(self.mlp_extractor.forward_actor(latent))
        values = self.value_net(self.mlp_extractor.forward_critic(latent))
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        actions = actions.reshape((-1, *self.action_space.shape))
        return actions, values, log_prob, RNNStates(states, states)

    def get_distribution(self, obs: th.Tensor, lstm_states: tuple[th.Tensor, th.Tensor], episode_starts: th.Tensor):
        latent, states = self._latents(obs, lstm_states, episode_starts)
        return self._get_action_dist_from_latent(self.mlp_extractor.forward_actor(latent)), states

    def predict_values(
        self, obs: th.Tensor, lstm_states: tuple[th.Tensor, th.Tensor], episode_starts: th.Tensor
    ) -> th.Tensor:
        latent, _ = self._latents(obs, lstm_states, episode_starts)
        return self.value_net(self.mlp_extractor.forward_critic(latent))

    def evaluate_actions(
        self, obs: th.Tensor, actions: th.Tensor, lstm_states: RNNStates, episode_starts: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        workers = self.update_workers
        if workers is not None and th.is_grad_enabled():
            # a PPO minibatch shared with worker processes (ParallelUpdateCallback)
            return workers.evaluate_actions(self, obs, actions, lstm_states, episode_starts)
        return self._evaluate_actions_serial(obs, actions, lstm_states, episode_starts)

    def _evaluate_actions_serial(
        self, obs: th.Tensor, actions: th.Tensor, lstm_states: RNNStates, episode_starts: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        latent, _ = self._latents(obs, lstm_states, episode_starts)
        distribution = self._get_action_dist_from_latent(self.mlp_extractor.forward_actor(latent))
        values = self.value_net(self.mlp_extractor.forward_critic(latent))
        return values, distribution.log_prob(actions), distribution.entropy()



class MultiSocPolicy(RecurrentGraphPolicy):
    """MultiSoc for RecurrentPPO: ``RecurrentPPO("MultiSocPolicy", env)`` once ``sb3_multisoc`` is imported.

    :param observation_space: MultiCrowdNav Dict observation space
    :param action_space: Box action space (velocity)
    :param lr_schedule: learning-rate schedule
    :param architecture: ``"paper"`` or ``"compact"``: default sizes (see :data:`ARCHITECTURES`); any size can
        also be given as its own keyword (``node_size``, ``n_head``, ``gat_width``, ``rnn_hidden``, ...)
    :param rnn_type: ``"gru"`` (the paper) or ``"lstm"``
    :param gumbel_schedule: ``{"start", "base", "min"}`` temperatures followed by
        :class:`~sb3_multisoc.run.callbacks.GumbelTemperatureCallback`; saved with the model
    :param ego_position: the policy reads the robot's absolute position (the paper); False: only relative
        quantities (see :class:`MultiSocExtractor`)
    :param edge_sampling: how the Edge-Selector picks edges while training: ``"gumbel"`` (the paper: a hard
        Gumbel-softmax sample per head) or ``"argmax"`` (the argmax of its logits, as in evaluation; it still learns
        through the straight-through soft sample). With ``"gumbel"`` the graph, and so the action's mean, is drawn
        anew in every forward pass, which PPO's probability ratios do not account for: among nodes the selector
        scores alike (the points of a wall), the rollout's and the update's graphs differ and the ratios with them
        (``approx_kl`` above 30 at a learning rate of 0, in a doorway). Actions with ``deterministic=True`` take
        argmax edges either way
    :param wall_nodes: with ``wall_rays`` observations, whether obstacle nodes stay Edge-Selector candidates
        (default None: False with rays, True without; see :class:`MultiSocExtractor`)
    :param kwargs: sizes and other :class:`RecurrentGraphPolicy` arguments
    """

    #: the accepted values of ``edge_sampling``
    EDGE_SAMPLING = ("gumbel", "argmax")
    extractor_class = MultiSocExtractor
    architectures = ARCHITECTURES

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        architecture: str = "paper",
        rnn_type: str = "gru",
        gumbel_schedule: dict[str, float] | None = None,
        edge_sampling: str = "gumbel",
        ego_position: bool = True,
        wall_nodes: bool | None = None,
        node_position_scale: float | None = None,
        **kwargs: Any,
    ) -> None:
        check_node_position_scale(node_position_scale)
        self.node_position_scale = None if node_position_scale is None else float(node_position_scale)
        if not isinstance(ego_position, bool):
            raise ValueError(f"ego_position={ego_position!r} must be True or False")
        self.ego_position = ego_position
        if wall_nodes is not None and not isinstance(wall_nodes, bool):
            raise ValueError(f"wall_nodes={wall_nodes!r} must be True, False or None")
        self.wall_nodes = wall_nodes
        if edge_sampling not in self.EDGE_SAMPLING:
            raise ValueError(f"edge_sampling={edge_sampling!r} is not allowed; "
                             f"choose one of {list(self.EDGE_SAMPLING)}")
        self.edge_sampling = edge_sampling
        schedule = {**DEFAULT_GUMBEL_SCHEDULE, **(gumbel_schedule or {})}
        unknown = set(schedule) - set(DEFAULT_GUMBEL_SCHEDULE)
        if unknown:
            raise ValueError(f"gumbel_schedule has unknown keys {sorted(unknown)}; allowed: start, base, min")
        if not all(isinstance(v, (int, float)) for v in schedule.values()) or not (
            0 < schedule["min"] <= schedule["base"] <= schedule["start"]
        ):
            raise ValueError(f"gumbel_schedule={schedule} must satisfy 0 < min <= base <= start")
        self.gumbel_schedule = {k: float(v) for k, v in schedule.items()}
        super().__init__(observation_space, action_space, lr_schedule, architecture, rnn_type, **kwargs)
        self.extractor.stochastic_edges = edge_sampling == "gumbel"

    def _extra_extractor_kwargs(self) -> dict[str, Any]:
        return {"temperature": self.gumbel_schedule["start"], "ego_position": self.ego_position,
                "wall_nodes": self.wall_nodes, "node_position_scale": self.node_position_scale}

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["gumbel_schedule"] = dict(self.gumbel_schedule)
        if self.edge_sampling != "gumbel":  # models saved before the option load as they were
            data["edge_sampling"] = self.edge_sampling
        if not self.ego_position:
            data["ego_position"] = False
        if self.wall_nodes is not None:
            data["wall_nodes"] = self.wall_nodes
        if self.node_position_scale is not None:
            data["node_position_scale"] = self.node_position_scale
        return data

    @property
    def extractor(self) -> MultiSocExtractor:
        return self.features_extractor  # type: ignore[return-value]

    def _predict(
        self,
        observation: th.Tensor,
        lstm_states: tuple[th.Tensor, th.Tensor],
        episode_starts: th.Tensor,
        deterministic: bool = False,
    ) -> tuple[th.Tensor, tuple[th.Tensor, ...]]:
        # deterministic actions also take the selector's argmax edges
        with self.extractor.deterministic_edges(deterministic):
            return super()._predict(observation, lstm_states, episode_starts, deterministic)


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return int(sum(np.prod(p.shape) for p in module.parameters() if p.requires_grad))


# the old private names, kept for code that still imports them
_check_observation_space = check_observation_space
