"""Observation adapters: a batch of observations put in another layout, or relabelled, as a model expects it.

Each adapter is a pure function of a batch, the observations of ``m`` robots stacked on a leading axis (``ego``
(m, 9), ``nodes`` (m, N, 2 (K + 1) + L), ``node_mask`` (m, N), ``visibility`` (m, N, N), as
:attr:`~multicrowdnav.MultiCrowdNavEnv.observation_batch` and :class:`~multicrowdnav.BatchedMultiCrowdNav` give
them; the layout is :class:`~multicrowdnav.observation.ObservationLayout`'s). It returns a new dict and never
writes its input. An adapter takes the batch's layout as ``layout`` where the caller knows it (an env declares
it: :attr:`~multicrowdnav.BatchedMultiCrowdNav.layout`); without it, the layout is read from the node width,
checked (:meth:`ObservationLayout.from_width`).

* :func:`drop_obstacle_nodes`: a scene with obstacles in the layout without (the walls are dropped);
* :func:`add_obstacle_label`: a scene without obstacles in the layout with them (an all-zero ``is_obstacle``);
* :func:`robots_as_humans`: the other robots labelled as humans.

:class:`AdaptedObservations` applies one to every observation of a PettingZoo ``ParallelEnv``.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseParallelWrapper

from .observation import ObservationLayout

#: a batch of observations: key -> (m, ...) array
Batch = Mapping[str, np.ndarray]
#: an adapter: a batch -> the adapted batch (a new dict)
Adapter = Callable[[Batch], dict[str, np.ndarray]]


def batch_layout(batch: Batch, layout: ObservationLayout | None = None) -> ObservationLayout:
    """The layout of a batch: ``layout`` checked against its ``nodes``, or, without it, read from the node width.

    :param batch: observations stacked on a leading robot axis (``nodes`` (m, N, 2 (K + 1) + L))
    :param layout: the batch's declared layout, or None
    :raises ValueError: when ``nodes`` does not have ``layout``, or (without it) has a width no layout has
    """
    nodes = np.asarray(batch["nodes"])
    if layout is None:
        return ObservationLayout.from_width(nodes.shape[-2], nodes.shape[-1])
    layout.check_nodes(nodes)
    return layout


def drop_obstacle_nodes(batch: Batch, layout: ObservationLayout | None = None) -> dict[str, np.ndarray]:
    """A batch of observations of a scene with obstacles in the layout of a scene without: the obstacle nodes and
    the ``is_obstacle`` column are dropped, and every robot's remaining slots are packed to the front, nearest first
    as they were, with ``node_mask`` and ``visibility`` following them (padding zero).

    Entities that the obstacle points pushed out of the slots stay out: the result holds what the robot observed,
    without its walls. A batch without obstacle columns is returned as it is (a new dict of the same arrays).

    :param batch: observations stacked on a leading robot axis (``nodes`` (m, N, 2 (K + 1) + 3), ...)
    :param layout: the batch's layout (None: read from the node width)
    :return: the same keys, ``nodes`` (m, N, 2 (K + 1) + 2)
    """
    layout = batch_layout(batch, layout)
    if not layout.has_obstacles:
        return dict(batch)
    nodes = np.asarray(batch["nodes"])
    obstacle = layout.label_obstacle
    keep = (np.asarray(batch["node_mask"]) > 0.5) & (nodes[:, :, obstacle] < 0.5)
    order = np.argsort(~keep, axis=1, kind="stable")  # kept slots first, in their order (nearest first)
    filled = np.arange(nodes.shape[1])[None, :] < keep.sum(axis=1)[:, None]
    packed = np.take_along_axis(np.delete(nodes, obstacle, axis=2), order[:, :, None], axis=1)
    visibility = np.take_along_axis(np.asarray(batch["visibility"]), order[:, :, None], axis=1)  # rows, then columns
    visibility = np.take_along_axis(visibility, order[:, None, :], axis=2)
    out = dict(batch)
    out["nodes"] = np.where(filled[:, :, None], packed, 0.0).astype(nodes.dtype)
    out["node_mask"] = filled.astype(np.asarray(batch["node_mask"]).dtype)
    out["visibility"] = np.where(filled[:, :, None] & filled[:, None, :], visibility, 0.0).astype(visibility.dtype)
    return out


def add_obstacle_label(batch: Batch, layout: ObservationLayout | None = None) -> dict[str, np.ndarray]:
    """A batch of observations of a scene without obstacles in the layout of a scene with obstacles: an all-zero
    ``is_obstacle`` column after the two labels (no node is an obstacle point). A batch with it is returned as it is
    (a new dict of the same arrays).

    :param batch: observations stacked on a leading robot axis (``nodes`` (m, N, 2 (K + 1) + 2), ...)
    :param layout: the batch's layout (None: read from the node width)
    :return: the same keys, ``nodes`` (m, N, 2 (K + 1) + 3)
    """
    layout = batch_layout(batch, layout)
    if layout.has_obstacles:
        return dict(batch)
    column = ObservationLayout.for_scene(layout.n_nodes, layout.n_predictions, obstacles=True).label_obstacle
    return {**batch, "nodes": np.insert(np.asarray(batch["nodes"]), column, 0.0, axis=2)}


def robots_as_humans(batch: Batch, layout: ObservationLayout | None = None) -> dict[str, np.ndarray]:
    """A batch of observations with every other robot labelled as a human: the nodes in slots ``1..`` that carry
    the ``is_robot`` label get ``is_human`` instead. Slot 0 (the robot itself), humans, obstacle points and
    padding are unchanged, and so are the positions, the mask and the visibility.

    A model trained with a single robot has seen the ``is_robot`` label only on its own node; in a scene with
    other robots, this lets it treat them as the pedestrians it was trained among (docs/RESULTS.md, Table I).

    :param batch: observations stacked on a leading robot axis (``nodes`` (m, N, 2 (K + 1) + L), ...)
    :param layout: the batch's layout (None: read from the node width)
    :return: the same keys, with a relabelled copy of ``nodes``
    """
    layout = batch_layout(batch, layout)
    nodes = np.array(batch["nodes"], copy=True)
    others = nodes[:, 1:]  # a view: writing it writes nodes
    robot = others[..., layout.label_robot] > 0.5
    others[..., layout.label_human] = np.where(robot, 1.0, others[..., layout.label_human])
    others[..., layout.label_robot] = np.where(robot, 0.0, others[..., layout.label_robot])
    return {**batch, "nodes": nodes}


def adapted_layout(adapter: Adapter, layout: ObservationLayout) -> ObservationLayout:
    """The layout of what ``adapter`` makes of a batch in ``layout`` (it runs on one all-zero observation).

    :param adapter: a function of a batch, such as the ones of this module
    :param layout: the input layout
    :raises ValueError: when the adapter changes anything but the label columns of the layout
    """
    zeros = {key: np.zeros((1,) + box.shape, dtype=box.dtype) for key, box in layout.space().spaces.items()}
    nodes = np.asarray(adapter(zeros)["nodes"])
    # the number of predictions is declared by the input: only the labels may change
    out = ObservationLayout.from_width(nodes.shape[-2], nodes.shape[-1], n_predictions=layout.n_predictions)
    if out.n_nodes != layout.n_nodes:
        raise ValueError(f"the adapter {adapter!r} changes the node slots ({layout.n_nodes} -> {out.n_nodes})")
    return out


class AdaptedObservations(BaseParallelWrapper):
    """A PettingZoo ``ParallelEnv`` whose observations go through an adapter (e.g. :func:`robots_as_humans`).

    Every observation it returns (``reset``, ``step``, the ``terminal_observation`` of an info and
    :attr:`observation_batch`) is adapted, each step's agents as one batch, and :meth:`observation_space` is the
    adapted layout's space.

    >>> env = AdaptedObservations(multicrowdnav.parallel_env("R3H5", scenario="doorway"), drop_obstacle_nodes)

    :param env: a MultiCrowdNav ``ParallelEnv`` (or another with its observation space)
    :param adapter: a function of a batch (:data:`Adapter`); called with the env's declared layout as ``layout``
        when the env declares one (:attr:`~multicrowdnav.MultiCrowdNavEnv.observation_layout`)
    """

    def __init__(self, env: Any, adapter: Adapter) -> None:
        super().__init__(env)
        declared = getattr(env.unwrapped, "observation_layout", None)
        if declared is None:  # an env that declares no layout: its space's, checked
            declared = ObservationLayout.from_space(env.observation_space(env.possible_agents[0]))
        #: the layout of the env's observations (before the adapter)
        self.input_layout: ObservationLayout = declared
        self.adapter = adapter
        self._takes_layout = "layout" in inspect.signature(adapter).parameters
        #: the layout of the observations this wrapper returns
        self.layout = adapted_layout(self._adapt, self.input_layout)
        self._space = self.layout.space()

    def _adapt(self, batch: Batch) -> dict[str, np.ndarray]:
        if self._takes_layout:
            return self.adapter(batch, layout=self.input_layout)
        return self.adapter(batch)

    def _adapt_dict(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, dict[str, np.ndarray]]:
        """Per-agent observations adapted as one batch."""
        agents = list(observations)
        if not agents:
            return {}
        batch = self._adapt({key: np.stack([observations[a][key] for a in agents]) for key in observations[agents[0]]})
        return {a: {key: value[i] for key, value in batch.items()} for i, a in enumerate(agents)}

    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        observations, infos = self.env.reset(seed=seed, options=options)
        return self._adapt_dict(observations), infos

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict[str, Any], dict[str, float], dict[str, bool],
                                                            dict[str, bool], dict[str, dict[str, Any]]]:
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        terminal = {a: info["terminal_observation"] for a, info in infos.items() if "terminal_observation" in info}
        for a, observation in self._adapt_dict(terminal).items():
            infos[a] = {**infos[a], "terminal_observation": observation}
        return self._adapt_dict(observations), rewards, terminations, truncations, infos

    def observation_space(self, agent: str) -> spaces.Dict:
        return self._space

    @property
    def observation_batch(self) -> tuple[list[str], dict[str, np.ndarray]]:
        """The env's :attr:`~multicrowdnav.MultiCrowdNavEnv.observation_batch`, adapted."""
        agents, batch = self.env.observation_batch
        return agents, self._adapt(batch)


__all__ = [
    "Adapter",
    "AdaptedObservations",
    "Batch",
    "adapted_layout",
    "add_obstacle_label",
    "batch_layout",
    "drop_obstacle_nodes",
    "robots_as_humans",
]
