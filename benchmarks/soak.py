"""Soak test of the MultiCrowdNav simulator: many env steps over random valid configurations.

Draws configurations at random (1-30 robots, 0-100 humans, every human policy, both modes, robot field of
view 90-360 deg, random time limits, slot counts, prediction horizons, sensor ranges, attribute
randomisation, humans that see robots...) and drives each for a few episodes with a mix of actions:

* ``random``: uniform in the action space;
* ``extreme``: huge magnitudes (1e6, 1e30, 3e38, 1e300), tiny ones (1e-30) and exactly zero (+-0.0);
* ``adversarial``: every robot drives at full speed straight at the nearest entity its observation shows
  (human or robot; towards its goal when it sees nobody);
* ``mixed``: each robot picks one of the three above at every step.

Every step is checked: nothing raises; observations are float32, of the space's shapes, finite, inside the
space (``node_mask``/``visibility`` in [0, 1]) and consistent (padding slots all zero); rewards, infos (numbers
nested anywhere in them, ``terminal_observation`` included) and the world state are finite. The script
also tracks the worst overlap between two humans of plain ``"orca"`` crowds (surface distance, minimum
over pairs), the resident set size (RSS) and the throughput, and counts the env objects that are still
alive after they were dropped (a leak makes memory grow with the number of environments built).

With ``--walled-share`` (default 0.3 on the command line) a share of the configurations is drawn by
:func:`draw_walled_overrides` instead: corridors, doorways, intersections, squares and random obstacle layouts with
random geometry, map waypoints, and scene distributions (``scenes``) whose every episode draws its own scene.

    python benchmarks/soak.py [--steps 1000000] [--seed 0] [--walled-share 0.3] [--json]

Exit status 1 when any check failed. :func:`soak` is the same run as a function (the tests call it).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import resource
import sys
import time
import traceback
import weakref
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from multicrowdnav import HUMAN_POLICIES, MultiCrowdNavEnv, make_config
from multicrowdnav.config import CIRCLE_RADIUS, FINISHED_ROBOT_MOTIONS, MODES
from multicrowdnav.observation import ObservationLayout

#: the human policies the soak draws: JuPedSim's humans (an external simulator, which refuses overlapping humans and
#: robots that humans see) are tested on their own (tests/test_jupedsim.py)
SOAKED_POLICIES = tuple(p for p in HUMAN_POLICIES if p != "jupedsim")

ACTION_KINDS = ("random", "extreme", "adversarial", "mixed")
#: values of the extreme actions, per component (float64 actions may also use the float32-overflowing ones)
EXTREME_VALUES_F32 = (0.0, -0.0, 1e6, -1e6, 1e30, -1e30, 1e-30, -1e-30, 3.0e38, -3.0e38)
EXTREME_VALUES_F64 = (*EXTREME_VALUES_F32, 1e300, -1e300, 1.7e308)
#: failures kept in detail (all are counted)
MAX_FAILURE_DETAILS = 20


def rss_mb() -> float:
    """Current resident set size [MB] (``VmRSS``; peak RSS from getrusage where /proc is missing)."""
    try:
        with open("/proc/self/status") as handle:
            for line in handle:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ---------------------------------------------------------------------- configurations
def draw_overrides(rng: np.random.Generator) -> dict[str, Any]:
    """Keyword overrides of a random *valid* configuration, weighted towards small (fast) ones.

    About 1 draw in 50 is the largest setting (30 robots, 100 humans); 70 % have 1-4 robots.
    """
    if rng.random() < 0.02:
        n_robots, n_humans = 30, 100
    else:
        r = rng.random()
        n_robots = (int(rng.integers(1, 5)) if r < 0.7 else int(rng.integers(5, 13)) if r < 0.95
                    else int(rng.integers(13, 31)))
        h = rng.random()
        n_humans = (0 if h < 0.15 else int(rng.integers(1, 21)) if h < 0.65 else int(rng.integers(21, 51))
                    if h < 0.9 else int(rng.integers(51, 101)))
    policy = str(rng.choice(list(SOAKED_POLICIES)))
    scenario = "multi_robot" if n_humans == 0 and rng.random() < 0.7 else "circle_crossing"
    fov = 360.0 if rng.random() < 0.25 else 90.0 if rng.random() < 0.1 else float(rng.uniform(90.0, 360.0))
    robot: dict[str, Any] = {
        "fov_deg": fov,
        "sensor_range": 0.0 if rng.random() < 0.05 else float(rng.uniform(0.5, 12.0)),
    }
    if rng.random() < 0.3:
        robot["radius"] = float(rng.uniform(0.1, 0.6))
    if rng.random() < 0.3:
        robot["v_pref"] = float(rng.uniform(0.2, 2.5))
    human: dict[str, Any] = {
        "policy": policy,
        "randomize_attributes": bool(rng.random() < 0.3),
        "see_robots": bool(rng.random() < 0.3),
    }
    if policy != "orca":  # plain ORCA crowds keep CrowdNav's sensing, for the overlap figure
        if rng.random() < 0.5:
            human["sensor_range"] = float(rng.uniform(0.0, 10.0))
        if rng.random() < 0.5:
            human["fov_deg"] = float(rng.uniform(30.0, 360.0))
        if rng.random() < 0.5:
            human["limited_fov_deg"] = float(rng.uniform(30.0, 360.0))
        human["mix_orca_probability"] = float(rng.uniform(0.0, 1.0))
    if rng.random() < 0.2:
        human["radius"] = float(rng.uniform(0.15, 0.5))
        human["v_pref"] = float(rng.uniform(0.3, 1.8))
    area = CIRCLE_RADIUS if rng.random() < 0.6 else float(rng.uniform(1.5, 12.0))
    overrides: dict[str, Any] = {
        "n_robots": n_robots,
        "n_humans": n_humans,
        "scenario": scenario,
        "mode": str(rng.choice(list(MODES))),
        "max_steps": int(np.exp(rng.uniform(0.0, math.log(30.0)))) if rng.random() < 0.15 else int(
            rng.integers(40, 301)),
        "max_observed": int(rng.integers(0, 41)) if rng.random() < 0.6 else 20,
        "n_predictions": 5 if rng.random() < 0.5 else int(rng.integers(0, 9)),
        "time_step": 0.25 if rng.random() < 0.7 else float(rng.uniform(0.05, 0.5)),
        "robot_area": area,
        # near the limit (0.95 of the diagonal) spawning needs many tries: only sometimes
        "robot_min_travel": float(rng.uniform(0.0, min(8.0, 2.0 * math.sqrt(2.0) * area * (
            0.94 if rng.random() < 0.01 else 0.6)))),
        "finished_robot_motion": str(rng.choice(list(FINISHED_ROBOT_MOTIONS))),
        "robot": robot,
        "human": human,
    }
    if n_humans > 50:
        overrides["max_steps"] = max(overrides["max_steps"], 100)
    if rng.random() < 0.2:
        overrides["circle_radius"] = float(rng.uniform(3.0, 12.0))
        overrides["spawn_noise"] = float(rng.uniform(0.0, 2.0))
    if rng.random() < 0.1:
        overrides["spawn_margin"] = float(rng.uniform(0.0, 0.6))
    return overrides


#: the walled scenarios (issue: one policy for every scene) and ranges of their geometry in which every draw of
#: :func:`draw_walled_overrides` fits its robots and humans
WALLED_GEOMETRY: dict[str, dict[str, tuple[float, float]]] = {
    "corridor": {"corridor_width": (2.5, 6.0), "corridor_length": (12.0, 20.0)},
    "doorway": {"door_width": (0.9, 2.5), "room_length": (10.0, 14.0), "room_width": (7.0, 10.0)},
    "intersection": {"corridor_width": (2.5, 6.0)},
    "square_crossing": {"square_width": (8.0, 12.0)},
    "random_obstacles": {"arena_size": (9.0, 14.0)},
}


def draw_walled_overrides(rng: np.random.Generator) -> dict[str, Any]:
    """Overrides of a random valid scene with walls or obstacles, or of a random scene distribution.

    Half the draws are one scenario of :data:`WALLED_GEOMETRY` with random geometry (random obstacle layouts with
    a random ``layout_seed``); the other half a distribution (``scenes``) over 1-4 random scenarios, each episode
    drawing its own. Robots follow map waypoints in half of them.
    """
    n_robots = int(rng.choice([1, 2, 3, 5]))
    policies = ["orca", "sf", "orca+sf", "orca+fov"]
    overrides: dict[str, Any] = {
        "n_robots": n_robots,
        "mode": str(rng.choice(list(MODES))),
        "max_steps": int(rng.integers(40, 201)),
        "robot": {"waypoints": bool(rng.random() < 0.5), "fov_deg": float(rng.uniform(90.0, 360.0))},
        "finished_robot_motion": str(rng.choice(list(FINISHED_ROBOT_MOTIONS))),
    }
    if rng.random() < 0.5:
        scenario = str(rng.choice(list(WALLED_GEOMETRY)))
        geometry = {key: float(rng.uniform(*bounds)) for key, bounds in WALLED_GEOMETRY[scenario].items()}
        if scenario == "random_obstacles":
            geometry.update(n_obstacles=int(rng.integers(0, 13)), layout_seed=int(rng.integers(2**31)))
        overrides.update(scenario=scenario, geometry=geometry, n_humans=int(rng.integers(0, 11)),
                         human={"policy": str(rng.choice(policies))})
        return overrides
    names = list(rng.choice(["circle_crossing", "multi_robot", *WALLED_GEOMETRY], size=int(rng.integers(1, 5)),
                            replace=False))
    scenes = []
    for name in names:
        spec: dict[str, Any] = {"scenario": str(name), "weight": float(rng.uniform(0.5, 3.0))}
        if name == "multi_robot":
            spec["n_humans"] = [0, 0]
        else:
            low = int(rng.integers(0, 6))
            spec["n_humans"] = [low, low + int(rng.integers(0, 6))]
            spec["human_policies"] = [str(p) for p in rng.choice(policies, size=int(rng.integers(1, 5)),
                                                                   replace=False)]
        if name in WALLED_GEOMETRY:
            key, bounds = next(iter(WALLED_GEOMETRY[name].items()))
            low = float(rng.uniform(bounds[0], bounds[1]))
            spec["geometry"] = {key: [low, float(rng.uniform(low, bounds[1]))]}
        scenes.append(spec)
    overrides.update(n_humans=max(s["n_humans"][1] for s in scenes), scenes={"scenes": scenes})
    return overrides


# ---------------------------------------------------------------------- actions
def _random_actions(rng: np.random.Generator, agents: list[str], v_pref: float) -> dict[str, Any]:
    values = rng.uniform(-v_pref, v_pref, size=(len(agents), 2)).astype(np.float32)
    return {a: values[i] for i, a in enumerate(agents)}


def _extreme_action(rng: np.random.Generator) -> np.ndarray:
    if rng.random() < 0.3:
        return np.zeros(2, dtype=np.float32)
    if rng.random() < 0.5:
        return np.array(rng.choice(EXTREME_VALUES_F32, size=2), dtype=np.float32)
    return np.array(rng.choice(EXTREME_VALUES_F64, size=2), dtype=np.float64)


def _adversarial_action(obs: dict[str, np.ndarray], v_pref: float, scale: float) -> np.ndarray:
    """Full speed (times ``scale``) at the nearest seen entity, else at the goal."""
    layout = ObservationLayout.from_observation(obs)
    seen = layout.n_nodes > 1 and obs["node_mask"][1] > 0
    target = obs["nodes"][1, layout.node_position(0)] if seen else obs["ego"][layout.EGO_GOAL]
    target = target.astype(np.float64)
    norm = math.hypot(target[0], target[1])
    if norm == 0.0:
        return np.zeros(2)
    return target * (v_pref * scale / norm)


def make_actions(
    kind: str, rng: np.random.Generator, observations: dict[str, dict[str, np.ndarray]], agents: list[str],
    v_pref: float,
) -> dict[str, Any]:
    if kind == "random":
        return _random_actions(rng, agents, v_pref)
    if kind == "extreme":
        return {a: _extreme_action(rng) for a in agents}
    if kind == "adversarial":
        return {a: _adversarial_action(observations[a], v_pref, 1.0) for a in agents}
    out: dict[str, Any] = {}
    for a in agents:
        pick = rng.integers(3)
        if pick == 0:
            out[a] = rng.uniform(-v_pref, v_pref, size=2).astype(np.float32)
        elif pick == 1:
            out[a] = _extreme_action(rng)
        else:
            out[a] = _adversarial_action(observations[a], v_pref, float(rng.choice([1.0, 1e6])))
    return out


# ---------------------------------------------------------------------- checks
_SCALARS = (str, bool, int, type(None))


def _all_finite(value: Any) -> bool:
    """True when every number inside ``value`` (dicts, lists, arrays, scalars) is finite (fast path)."""
    t = type(value)
    if t is float:
        return math.isfinite(value)
    if t in _SCALARS:
        return True
    if t is dict:
        for item in value.values():
            if not _all_finite(item):
                return False
        return True
    if t is np.ndarray:
        return value.dtype.kind not in "fc" or bool(np.isfinite(value.sum(dtype=np.complex128 if value.dtype.kind
                                                                            == "c" else np.float64)))
    return _nonfinite_path(value, "") is None


def _nonfinite_path(value: Any, path: str) -> str | None:
    """Path of the first NaN/inf number inside ``value`` (dicts, lists, arrays, scalars), else None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else path
    if value is None or isinstance(value, (str, bool, int)):
        return None
    if isinstance(value, dict):
        for key, item in value.items():
            bad = _nonfinite_path(item, f"{path}.{key}")
            if bad is not None:
                return bad
        return None
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            bad = _nonfinite_path(item, f"{path}[{i}]")
            if bad is not None:
                return bad
        return None
    if isinstance(value, (np.ndarray, np.generic)):
        if np.issubdtype(np.asarray(value).dtype, np.number) and not np.all(np.isfinite(value)):
            return path
        return None
    return f"{path} (unexpected type {type(value).__name__})"


def check_finite(value: Any, name: str) -> str | None:
    """None when every number in ``value`` is finite, else which one is not."""
    if _all_finite(value):
        return None
    return f"{_nonfinite_path(value, name)} is not finite"


def check_infos(infos: dict[str, dict[str, Any]]) -> str | None:
    """:func:`check_finite` for step infos, skipping ``terminal_observation`` (checked as an observation)."""
    for agent, info in infos.items():
        for key, value in info.items():
            t = type(value)
            if t is float:
                if not math.isfinite(value):
                    return f"infos.{agent}.{key}={value} is not finite"
            elif t in _SCALARS or key == "terminal_observation":
                continue
            elif not _all_finite(value):
                return f"{_nonfinite_path(value, f'infos.{agent}.{key}')} is not finite"
    return None


def check_observations(
    observations: dict[str, dict[str, np.ndarray]], space: Any, expected_agents: list[str] | None = None
) -> str | None:
    """Vectorised ``space.contains`` for every agent, plus finiteness and mask consistency.

    :return: a description of the first problem, or None
    """
    if expected_agents is not None and list(observations) != list(expected_agents):
        return f"observations for {sorted(observations)}, expected {sorted(expected_agents)}"
    if not observations:
        return None
    agents = list(observations)
    for a in agents:
        if observations[a].keys() != space.spaces.keys():
            return f"observation keys of {a}: {sorted(observations[a])}, space {sorted(space.spaces)}"
    stacked = {}
    for key, sub in space.spaces.items():
        try:
            arr = np.stack([observations[a][key] for a in agents])
        except ValueError as error:
            return f"observation {key!r}: {error}"
        if arr.dtype != np.float32:
            return f"observation {key!r} has dtype {arr.dtype}"
        if arr.shape[1:] != sub.shape:
            return f"observation {key!r} has shape {arr.shape[1:]}, space {sub.shape}"
        # a float64 sum of float32 values is finite exactly when every value is
        if not math.isfinite(float(arr.sum(dtype=np.float64))):
            bad = agents[int(np.flatnonzero(~np.isfinite(arr.reshape(len(agents), -1)).all(axis=1))[0])]
            return f"observation {key!r} of {bad} is not finite"
        if arr.size and (float(arr.min()) < float(sub.low.min()) or float(arr.max()) > float(sub.high.max())):
            return f"observation {key!r} outside [{sub.low.min()}, {sub.high.max()}]"
        stacked[key] = arr
    mask = stacked["node_mask"]
    filled = mask.astype(bool)
    if not np.array_equal(mask, filled.astype(np.float32)):
        return "node_mask is not 0/1"
    if not filled[:, 0].all():
        return "slot 0 (the robot itself) is not filled"
    if not filled.all() and stacked["nodes"][~filled].any():
        return "padding node rows are not zero"
    vis = stacked["visibility"]
    pair = filled[:, :, None] & filled[:, None, :]
    if vis[~pair].any():
        return "visibility of padding slots is not zero"
    if not np.array_equal(np.diagonal(vis, axis1=1, axis2=2), mask):
        return "visibility diagonal differs from node_mask"
    return None


def human_overlap(world: Any) -> float:
    """Deepest overlap between two humans [m] (0 when none overlap)."""
    if world.n_humans < 2:
        return 0.0
    p = world.position[world.humans]
    r = world.radius[world.humans]
    d = p[:, None, :] - p[None, :, :]
    gap = np.sqrt(np.einsum("ijk,ijk->ij", d, d)) - r[:, None] - r[None, :]
    np.fill_diagonal(gap, np.inf)
    return max(0.0, -float(gap.min()))


# ---------------------------------------------------------------------- the soak
@dataclass
class SoakResult:
    steps: int = 0
    agent_steps: int = 0
    configs: int = 0
    episodes: int = 0
    failures: int = 0
    failure_details: list[dict[str, Any]] = field(default_factory=list)
    action_kind_steps: dict[str, int] = field(default_factory=lambda: dict.fromkeys(ACTION_KINDS, 0))
    mode_steps: dict[str, int] = field(default_factory=lambda: {"episode": 0, "respawn": 0})
    policy_steps: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SOAKED_POLICIES, 0))
    #: env steps by the scenario of the episode (a distribution's draw counts as the scenario it drew)
    scenario_steps: dict[str, int] = field(default_factory=dict)
    #: configurations with a scene distribution
    distributions: int = 0
    max_robots: int = 0
    max_humans: int = 0
    min_fov_deg: float = 360.0
    max_fov_deg: float = 0.0
    collisions: int = 0
    goals: int = 0
    orca_steps: int = 0
    orca_worst_overlap: float = 0.0
    orca_worst_where: str = ""
    orca_worst_overrides: dict[str, Any] = field(default_factory=dict)
    orca_steps_overlap_over_1cm: int = 0
    rss_start_mb: float = 0.0
    rss_end_mb: float = 0.0
    rss_trace_mb: list[float] = field(default_factory=list)
    peak_rss_mb: float = 0.0
    envs_alive_after_release: int = 0
    seconds: float = 0.0
    #: the slowest configurations: (seconds, steps, "R..H.." and mode)
    slowest: list[tuple[float, int, str]] = field(default_factory=list)
    #: overrides of the slowest configuration (to reproduce it)
    slowest_overrides: dict[str, Any] = field(default_factory=dict)

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.seconds if self.seconds > 0 else 0.0

    def summary(self) -> str:
        lines = [
            f"steps soaked:                 {self.steps:,} env steps ({self.agent_steps:,} robot-steps)",
            f"configurations drawn:         {self.configs:,} (R up to {self.max_robots}, H up to {self.max_humans}, "
            f"robot FoV {self.min_fov_deg:.0f}-{self.max_fov_deg:.0f} deg)",
            f"episodes:                     {self.episodes:,} ({self.collisions:,} robot collisions, "
            f"{self.goals:,} goals reached)",
            "steps by action kind:         " + ", ".join(f"{k} {v:,}" for k, v in self.action_kind_steps.items()),
            "steps by mode:                " + ", ".join(f"{k} {v:,}" for k, v in self.mode_steps.items()),
            "steps by human policy:        " + ", ".join(f"{k} {v:,}" for k, v in self.policy_steps.items()),
            "steps by scenario:            " + ", ".join(f"{k} {v:,}" for k, v in sorted(self.scenario_steps.items()))
            + f" ({self.distributions:,} configurations were scene distributions)",
            f"worst ORCA human overlap [m]: {self.orca_worst_overlap:.4f} over {self.orca_steps:,} ORCA-crowd steps "
            f"({self.orca_steps_overlap_over_1cm:,} steps with an overlap > 1 cm){self.orca_worst_where}",
            f"RSS start/end [MB]:           {self.rss_start_mb:.1f} / {self.rss_end_mb:.1f} "
            f"(growth {self.rss_end_mb - self.rss_start_mb:+.1f}; peak {self.peak_rss_mb:.1f}; trace "
            + " ".join(f"{v:.0f}" for v in self.rss_trace_mb) + ")",
            f"envs alive after release:     {self.envs_alive_after_release:,} of {self.configs:,}",
            f"throughput:                   {self.steps_per_second:,.0f} env steps/s ({self.seconds:.1f} s)",
            "slowest configurations:       " + ", ".join(f"{name} {steps} steps in {sec:.1f} s"
                                                         for sec, steps, name in self.slowest[:3]),
            f"slowest configuration:        {self.slowest_overrides}",
            f"failures:                     {self.failures}",
        ]
        for detail in self.failure_details:
            lines.append(f"  - {detail['message']} [config {detail['config']}, episode {detail['episode']}, "
                         f"step {detail['step']}] overrides={detail['overrides']}")
        return "\n".join(lines)


def _warm_up() -> None:
    """Compile/load every numba kernel once so that RSS at start is not JIT memory."""
    for policy in SOAKED_POLICIES:
        env = MultiCrowdNavEnv("R2H4", human={"policy": policy}, mode="respawn", max_steps=5)
        env.reset(seed=0)
        while env.agents:
            env.step({a: np.zeros(2) for a in env.agents})


def soak(
    steps: int = 1_000_000,
    seed: int = 0,
    max_config_steps: int = 600,
    progress_every: float = 0.0,
    verbose: bool = False,
    walled_share: float = 0.0,
) -> SoakResult:
    """Run the soak for at least ``steps`` env steps and return its figures.

    :param steps: env steps (``env.step`` calls) to run
    :param seed: seed of the configuration draw, the env seeds and the actions
    :param max_config_steps: at most this many steps per drawn configuration (a few episodes)
    :param walled_share: share of the configurations drawn by :func:`draw_walled_overrides` (walls, random
        obstacles, waypoints, scene distributions) instead of :func:`draw_overrides` (open scenes)
    :param progress_every: print a progress line every this many seconds (0: never)
    :param verbose: print every failure as it happens
    """
    rng = np.random.default_rng(seed)
    result = SoakResult()
    _warm_up()
    gc.collect()
    result.rss_start_mb = rss_mb()
    result.rss_trace_mb.append(result.rss_start_mb)
    envs: list[weakref.ref] = []
    trace_marks = [steps * k // 10 for k in range(1, 10)]
    start = time.perf_counter()
    last_print = start

    def fail(message: str, overrides: dict, episode: int, step: int) -> None:
        result.failures += 1
        if verbose:
            print(f"FAIL: {message} (config {result.configs}, episode {episode}, step {step}) {overrides}",
                  file=sys.stderr)
        if len(result.failure_details) < MAX_FAILURE_DETAILS:
            result.failure_details.append({"message": message, "config": result.configs, "episode": episode,
                                           "step": step, "overrides": overrides})

    if not 0.0 <= walled_share <= 1.0:
        raise ValueError(f"walled_share={walled_share!r} must be in [0, 1]")
    while result.steps < steps:
        overrides = draw_walled_overrides(rng) if walled_share and rng.random() < walled_share else draw_overrides(rng)
        result.configs += 1
        try:
            config = make_config(None, **overrides)
            env = MultiCrowdNavEnv(config)
        except Exception as error:  # noqa: BLE001 - a valid draw must build
            fail(f"building the env raised {type(error).__name__}: {error}", overrides, -1, -1)
            continue
        envs.append(weakref.ref(env))
        result.max_robots = max(result.max_robots, config.n_robots)
        result.max_humans = max(result.max_humans, config.n_humans)
        result.min_fov_deg = min(result.min_fov_deg, config.robot.fov_deg)
        result.max_fov_deg = max(result.max_fov_deg, config.robot.fov_deg)
        space = env.observation_space(env.possible_agents[0])
        v_pref = float(config.robot.v_pref)
        # the overlap figure is that of open ORCA crowds (walls push humans into each other)
        is_orca = (config.human.policy == "orca" and config.n_humans >= 2 and config.scenes is None
                   and config.scenario == "circle_crossing")
        result.distributions += config.scenes is not None
        # spawning 50+ humans is slow (rejection sampling): fewer, longer episodes there
        n_episodes = 1 if config.n_humans > 50 else int(rng.integers(1, 4))
        budget = min(max_config_steps, steps - result.steps)
        config_steps = 0
        config_start = time.perf_counter()
        for episode in range(n_episodes):
            if config_steps >= budget:
                break
            kind = str(rng.choice(ACTION_KINDS))
            step_index = -1
            try:
                # the first reset is always seeded (an env starts from OS entropy); later ones sometimes continue
                # the env's own stream, which keeps the whole soak reproducible from --seed
                reset_seed = int(rng.integers(2**31)) if episode == 0 or rng.random() < 0.7 else None
                observations, infos = env.reset(seed=reset_seed)
                result.episodes += 1
                problem = check_observations(observations, space, env.possible_agents)
                problem = problem or check_finite(infos, "reset infos")
                if problem:
                    fail(problem, overrides, episode, step_index)
                    break
                while env.agents and config_steps < budget:
                    step_index += 1
                    agents = list(env.agents)
                    actions = make_actions(kind, rng, observations, agents, v_pref)
                    observations, rewards, terminations, truncations, infos = env.step(actions)
                    result.steps += 1
                    config_steps += 1
                    result.agent_steps += len(agents)
                    result.action_kind_steps[kind] += 1
                    result.mode_steps[config.mode] += 1
                    drawn = env.config  # the episode's scene (a distribution's draw)
                    result.policy_steps[drawn.human.policy] = result.policy_steps.get(drawn.human.policy, 0) + 1
                    result.scenario_steps[drawn.scenario] = result.scenario_steps.get(drawn.scenario, 0) + 1
                    problem = check_observations(observations, space, agents)
                    if problem is None:
                        reward_values = np.fromiter(rewards.values(), dtype=np.float64, count=len(rewards))
                        if list(rewards) != agents or not np.isfinite(reward_values).all():
                            problem = f"rewards {rewards} are not finite for every live agent"
                    if problem is None and not (set(terminations) == set(truncations) == set(agents)):
                        problem = "terminations/truncations do not cover the live agents"
                    if problem is None:
                        problem = check_infos(infos)
                    if problem is None:
                        terminal = {}
                        for a, info in infos.items():
                            if "terminal_observation" in info:
                                terminal[a] = info["terminal_observation"]
                            if info.get("collision") is not None and (
                                terminations.get(a) or info.get("robot_episode_done")
                            ):
                                result.collisions += 1
                            if info.get("reached_goal") and (terminations.get(a) or info.get("robot_episode_done")):
                                result.goals += 1
                        if terminal:
                            problem = check_observations(terminal, space)
                            if problem:
                                problem = f"terminal_observation: {problem}"
                    world = env.world
                    if problem is None and not (np.isfinite(world.position).all() and np.isfinite(
                            world.velocity).all() and np.isfinite(world.heading).all()):
                        problem = "world state is not finite"
                    if problem is None and result.steps % 10 == 0 and agents:
                        a = agents[int(rng.integers(len(agents)))]
                        if not space.contains(observations[a]):
                            problem = f"space.contains is False for {a}"
                    if problem:
                        fail(problem, overrides, episode, step_index)
                        break
                    if is_orca:
                        result.orca_steps += 1
                        overlap = human_overlap(world)
                        if overlap > 0.01:
                            result.orca_steps_overlap_over_1cm += 1
                        if overlap > result.orca_worst_overlap:
                            result.orca_worst_overlap = overlap
                            result.orca_worst_where = (
                                f"; worst in config {result.configs} (R{config.n_robots}H{config.n_humans}, "
                                f"randomize_attributes={config.human.randomize_attributes}, step {step_index})"
                            )
                            result.orca_worst_overrides = overrides
                    if result.steps in trace_marks:
                        result.rss_trace_mb.append(rss_mb())
                else:
                    continue
                break  # a failure: leave this configuration
            except Exception as error:  # noqa: BLE001 - anything raised is a failure
                tb = traceback.format_exc(limit=4).strip().splitlines()
                fail(f"{type(error).__name__}: {error} | {' / '.join(line.strip() for line in tb[-3:])}", overrides,
                     episode, step_index)
                break
        del env
        name = f"R{config.n_robots}H{config.n_humans} {config.mode} {config.human.policy}"
        elapsed = time.perf_counter() - config_start
        if not result.slowest or elapsed > result.slowest[0][0]:
            result.slowest_overrides = overrides
        result.slowest.append((elapsed, config_steps, name))
        result.slowest = sorted(result.slowest, reverse=True)[:10]
        if progress_every and time.perf_counter() - last_print > progress_every:
            last_print = time.perf_counter()
            rate = result.steps / (last_print - start)
            print(f"{result.steps:,} steps, {result.configs:,} configs, {rate:,.0f} steps/s, RSS {rss_mb():.1f} MB, "
                  f"{result.failures} failures", flush=True)
    result.seconds = time.perf_counter() - start
    gc.collect()
    result.rss_end_mb = rss_mb()
    result.rss_trace_mb.append(result.rss_end_mb)
    result.peak_rss_mb = peak_rss_mb()
    result.envs_alive_after_release = sum(ref() is not None for ref in envs)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1_000_000, help="env steps to soak (default 1,000,000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-config-steps", type=int, default=600, help="steps per drawn configuration at most")
    parser.add_argument("--progress", type=float, default=30.0, help="seconds between progress lines (0: none)")
    parser.add_argument("--walled-share", type=float, default=0.3,
                        help="share of configurations with walls, random obstacles, waypoints or a scene "
                             "distribution (default 0.3; 1: only those)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    result = soak(args.steps, args.seed, args.max_config_steps, progress_every=args.progress, verbose=True,
                  walled_share=args.walled_share)
    if args.json:
        print(json.dumps({**asdict(result), "steps_per_second": result.steps_per_second}, indent=2, default=str))
    else:
        print(result.summary())
    return 1 if result.failures else 0


if __name__ == "__main__":
    sys.exit(main())
