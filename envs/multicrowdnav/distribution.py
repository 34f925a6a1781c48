"""Scene distributions: one config whose episodes draw their scenes (``MultiCrowdNavConfig.scenes``).

* :func:`draw_scene` turns a config with a :class:`~multicrowdnav.config.SceneDistribution` and a seed into the
  plain config of one episode (scenario, number of humans, their policy, geometry; a new obstacle layout for
  ``random_obstacles``), deterministically;
* :func:`check_distribution` builds the extreme scenes of every kind when a distribution is first used, so that a
  distribution that cannot be spawned (more humans than a floor takes, a door too narrow) fails at once, naming
  the scene;
* :class:`SceneMixtureEngine` is the training vec env's engine for such a config: groups of copies, each group a
  :class:`~multicrowdnav.batched.BatchedMultiCrowdNav` of one scene and one robot count, that draws its next scene
  when its episode ends. It has the engine's ``reset``/``step`` interface.

Every draw has the observation layout of a scene with obstacles (``is_obstacle`` label, obstacle nodes when
there are some), so that the observation space is the same for every scene.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from .batched import BatchedMultiCrowdNav
from .config import MultiCrowdNavConfig, SceneDistribution, SceneSpec
from .world import STATUS_NAMES, TIMED_OUT

#: the stream of the scene draws, kept apart from the episode's own (``SeedSequence([seed, SCENE_STREAM])``)
SCENE_STREAM = 0x5CE0E


def _scene_config(config: MultiCrowdNavConfig, spec: SceneSpec, n_humans: int, policy: str,
                  geometry: dict[str, float]) -> MultiCrowdNavConfig:
    return config.replace(scenes=None, scenario=spec.scenario, n_humans=int(n_humans), human={"policy": policy},
                          geometry=geometry)


def draw_scene(config: MultiCrowdNavConfig, seed: int | None = None,
               rng: np.random.Generator | None = None) -> MultiCrowdNavConfig:
    """The plain config of one episode of ``config``'s scene distribution (``config`` itself without one).

    :param config: a config whose ``scenes`` is a distribution
    :param seed: the episode's seed: the draw comes from ``SeedSequence([seed, SCENE_STREAM])``
    :param rng: draw from this generator instead (when ``seed`` is None)
    :return: a config with ``scenes=None``
    """
    dist = config.scenes
    if dist is None:
        return config
    if rng is None:
        rng = np.random.default_rng(None if seed is None else np.random.SeedSequence([int(seed), SCENE_STREAM]))
    weights = np.array([spec.weight for spec in dist.scenes])
    spec = dist.scenes[int(rng.choice(len(weights), p=weights / weights.sum()))]
    n_humans = int(rng.integers(spec.n_humans[0], spec.n_humans[1] + 1))
    policy = spec.human_policies[int(rng.integers(len(spec.human_policies)))]
    geometry = {name: int(rng.integers(low, high + 1)) if isinstance(low, int) else float(rng.uniform(low, high))
                for name, (low, high) in spec.geometry if name != "layout_seed"}
    if spec.scenario == "random_obstacles":
        seeds = dict(spec.geometry).get("layout_seed")  # a range of layouts (a held-out set: a range of its own)
        geometry["layout_seed"] = (int(rng.integers(2**31 - 1)) if seeds is None
                                   else int(rng.integers(int(seeds[0]), int(seeds[1]) + 1)))
    return _scene_config(config, spec, n_humans, policy, geometry)


@functools.lru_cache(maxsize=16)
def check_distribution(config: MultiCrowdNavConfig, n_robots: int | None = None) -> None:
    """Build the extreme scenes of each kind (the most humans and robots, the geometry at every corner of its
    ranges: each range at either end, in every combination) and raise a ``ValueError`` naming the scene when one
    cannot be built.

    Every constraint between geometry fields is a comparison of sums of them (a door narrower than its room), so a
    box of ranges whose corners all build has only draws that build.

    :param config: a config with a scene distribution
    :param n_robots: the most robots of a copy (default: the largest of ``scenes.robots`` and ``n_robots``)
    """
    from .scenarios import make_scenario

    dist = config.scenes
    if dist is None:
        return
    if n_robots is None:
        n_robots = max((config.n_robots, *dist.robots))
    for i, spec in enumerate(dist.scenes):
        names = [name for name, _ in spec.geometry]
        ends = [sorted(set(bounds)) for _, bounds in spec.geometry]
        for corner in itertools.product(*ends):
            geometry = dict(zip(names, corner, strict=True))
            try:
                for policy in spec.human_policies:
                    scene = _scene_config(config.replace(n_robots=n_robots), spec, spec.n_humans[1], policy,
                                          geometry)
                    make_scenario(scene)
            except ValueError as error:
                at = ", ".join(f"{name}={value:g}" for name, value in geometry.items()) or "default geometry"
                raise ValueError(
                    f"scenes.scenes[{i}] ({spec.scenario}, {n_robots} robots, {spec.n_humans[1]} humans, {at}: a "
                    f"corner of its geometry ranges) cannot be built: {error}"
                ) from None


def scene_engine(config: MultiCrowdNavConfig, n_copies: int, render_mode: str | None = None,
                 auto_reset: bool | None = None) -> BatchedMultiCrowdNav:
    """The engine of one drawn scene, in the layout of a scene with obstacles (the same for every draw)."""
    return BatchedMultiCrowdNav(config, n_copies, render_mode=render_mode, auto_reset=auto_reset,
                                obstacle_layout=True)


class SceneMixtureEngine:
    """The copies of a training vec env over a scene distribution (``respawn`` mode).

    Copy ``c`` has ``robots[c % len(robots)]`` robot slots (``scenes.robots``, else ``n_robots``). Copies with the
    same count are grouped ``copies_per_engine`` at a time; each group is a
    :class:`~multicrowdnav.batched.BatchedMultiCrowdNav` of one drawn scene. Rows are ordered by group, then copy,
    then robot. When a group reaches its time limit, its robots' episodes end as the engine ends them (truncation
    with ``terminal_observation``) and the group draws its next scene from its own stream
    (``SeedSequence([seed, SCENE_STREAM, group])``); its copies are reset from their own streams.

    :param config: the config with a scene distribution (``mode="respawn"``)
    :param n_copies: copies
    :param render_mode: None or ``"rgb_array"`` (renders the first group's first copy)
    """

    def __init__(self, config: MultiCrowdNavConfig, n_copies: int, render_mode: str | None = None) -> None:
        if config.scenes is None:
            raise ValueError("SceneMixtureEngine needs a config with a scene distribution (scenes=...)")
        if config.mode != "respawn":
            raise ValueError(f"mode={config.mode!r}: a SceneMixtureEngine trains in mode='respawn'")
        check_distribution(config)
        dist: SceneDistribution = config.scenes
        self.config = config
        self.n_copies = n_copies
        self.render_mode = render_mode
        counts = dist.robots or (config.n_robots,)
        if isinstance(n_copies, bool) or not isinstance(n_copies, (int, np.integer)) or n_copies < len(counts):
            raise ValueError(f"n_copies={n_copies!r} is not allowed with scenes.robots={list(counts)}: copy c has "
                             f"robots[c % {len(counts)}] robot slots, so fewer copies never run some of the counts; "
                             f"allowed: integers >= {len(counts)}")
        by_count: dict[int, int] = {}
        for c in range(n_copies):
            by_count[counts[c % len(counts)]] = by_count.get(counts[c % len(counts)], 0) + 1
        #: (robot count, copies) of each group
        self.groups: list[tuple[int, int]] = []
        for n_robots, copies in by_count.items():
            for start in range(0, copies, dist.copies_per_engine):
                self.groups.append((n_robots, min(dist.copies_per_engine, copies - start)))
        self._group_rngs = [np.random.default_rng(None) for _ in self.groups]
        self.engines = [
            scene_engine(draw_scene(config.replace(n_robots=n), rng=rng), k, render_mode if g == 0 else None)
            for g, ((n, k), rng) in enumerate(zip(self.groups, self._group_rngs, strict=True))
        ]
        self.n_envs = sum(n * k for n, k in self.groups)
        self.observation_space = self.engines[0].observation_space
        self.action_space = self.engines[0].action_space
        rows = np.cumsum([0] + [n * k for n, k in self.groups])
        self._rows = [slice(int(a), int(b)) for a, b in zip(rows[:-1], rows[1:], strict=True)]
        self._copy_seeds: list[list[int]] = [[] for _ in self.groups]

    # ------------------------------------------------------------------ engine API
    def reset(self, seeds: Sequence[int | None] | None = None) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
        """Reset every group; ``seeds`` holds one seed per copy (ordered as the groups' copies), or None.

        A seeded reset also reseeds each group's scene stream from its first copy's seed, so a seeded vec env
        draws the same scenes.
        """
        parts, infos = [], []
        start = 0
        for g, (_, copies) in enumerate(self.groups):
            group_seeds = None if seeds is None else list(seeds[start : start + copies])
            start += copies
            if group_seeds is not None and group_seeds[0] is not None:
                self._group_rngs[g] = np.random.default_rng(np.random.SeedSequence([int(group_seeds[0]),
                                                                                    SCENE_STREAM, g]))
                self._copy_seeds[g] = [int(s) for s in group_seeds]
            obs, info = self._redraw(g, group_seeds)
            parts.append(obs)
            infos.extend(info)
        return self._concat(parts), infos

    def _redraw(self, g: int, seeds: Sequence[int | None] | None) -> tuple[dict[str, np.ndarray], list[dict]]:
        """Draw group ``g``'s next scene and reset its copies (each from its own stream, or from ``seeds``)."""
        n_robots, copies = self.groups[g]
        old = self.engines[g]
        engine = scene_engine(draw_scene(self.config.replace(n_robots=n_robots), rng=self._group_rngs[g]), copies,
                              old.render_mode)
        engine.rngs = old.rngs  # the copies keep their streams across scenes
        self.engines[g] = engine
        return engine.reset(seeds=seeds)

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray,
                                                 list[dict[str, Any]]]:
        """Step every group (see :meth:`BatchedMultiCrowdNav.step`); a group at its time limit draws a new scene."""
        actions = np.asarray(actions)
        if actions.shape[0] != self.n_envs:
            raise ValueError(f"actions have shape {actions.shape}; expected ({self.n_envs}, 2)")
        parts, rewards, terminations, truncations, infos = [], [], [], [], []
        for g, engine in enumerate(self.engines):
            obs, reward, terminated, truncated, info = engine.step(actions[self._rows[g]])
            if truncated.any():
                # the engine closed its robots' episodes (terminal observations, final statuses) and reset its
                # copies in the old scene: start them in a new scene instead
                new_obs, new_info = self._redraw(g, None)
                for key in obs:
                    obs[key] = new_obs[key]
                for row, reset_info in zip(info, new_info, strict=True):
                    row.setdefault("final_status", STATUS_NAMES[TIMED_OUT])
                    row.update({k: v for k, v in reset_info.items()})
            parts.append(obs)
            rewards.append(reward)
            terminations.append(terminated)
            truncations.append(truncated)
            infos.extend(info)
        return (self._concat(parts), np.concatenate(rewards), np.concatenate(terminations),
                np.concatenate(truncations), infos)

    def stagger(self, max_steps: int) -> None:
        """Start group ``g``'s clock at ``g * max_steps // n_groups``, so that the groups end their episodes (and
        draw their next scenes) at evenly spread steps."""
        for g, engine in enumerate(self.engines):
            for world in engine.batch.worlds:
                world.step_count = g * max_steps // len(self.engines)

    def observe(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Every copy's observations of the current state, in the rows of :meth:`step`.

        :return: ``(obs, n_unobserved)`` as :meth:`BatchedMultiCrowdNav.observe` returns them, group by group
        """
        parts = [engine.observe() for engine in self.engines]
        return self._concat([obs for obs, _ in parts]), np.concatenate([count for _, count in parts])

    @property
    def rows(self) -> list[slice]:
        """The rows of each group's copies in the returned arrays, one slice per engine of :attr:`engines`."""
        return self._rows

    @staticmethod
    def _concat(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}

    @property
    def worlds(self) -> list[Any]:
        """Every copy's :class:`~multicrowdnav.world.World`, group by group."""
        return [world for engine in self.engines for world in engine.batch.worlds]

    def render(self) -> np.ndarray | None:
        return self.engines[0].render()

    def close(self) -> None:
        for engine in self.engines:
            engine.close()
