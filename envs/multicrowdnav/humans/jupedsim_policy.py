"""Humans driven by JuPedSim, a pedestrian simulator validated against crowd experiments (``human.policy:
jupedsim``).

The humans of each copy are the agents of one ``jupedsim.Simulation`` on the scene's walkable area: a square about
the origin that holds every human's start and goal with a :data:`ARENA_PAD` border, minus the static obstacles
(polygons as they are, circles as circumscribed :data:`CIRCLE_SIDES`-gons, so that JuPedSim's walls hold ours).
``human.jupedsim_model`` picks JuPedSim's operational model (:data:`JUPEDSIM_MODELS`); each human gets its radius
and preferred speed (where the model has them) and JuPedSim's defaults otherwise. Each goal is a waypoint stage of
a journey of its own, so that JuPedSim routes the human round the walls; a new goal (the scenario's, on arrival) is
a new stage the human switches to. Each of our steps runs whole JuPedSim iterations, ``time_step /
human.jupedsim_dt`` of them (by default of the longest step of at most JuPedSim's 0.01 s that divides
``time_step``); the velocity the engine integrates is the step's displacement over ``time_step``, so the world's
positions are JuPedSim's (to a rounding) and sensing, observations, rewards, metrics and rendering are unchanged.

Humans do not see robots (JuPedSim agents react only to each other and to walls): ``see_robots: true`` is refused
with this policy. A human that JuPedSim cannot place (outside the walkable area, or nearer a wall than its model
allows) is an error, never moved. Positions edited by hand between steps (or a policy restored from a pickle,
whose JuPedSim simulations are not kept) restart that copy's simulation from the world's state.

The ``jupedsim`` package is optional and imported on first use; see :data:`INSTALL`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..config import JUPEDSIM_MODELS, HumanConfig, jupedsim_iterations
from ..obstacles import ObstacleMap
from ..registry import register_human_policy
from ..world import World, WorldBatch
from .policies import HumanPolicy

#: the command that installs JuPedSim's simulation core without its viewer (PySide6, VTK)
INSTALL = "pip install --no-deps jupedsim==1.4.2 && pip install shapely deprecated"
#: the JuPedSim version this module was written and tested against
JUPEDSIM_VERSION = "1.4.2"
#: border of the walkable square beyond the farthest start, goal or obstacle from the origin [m]
ARENA_PAD = 10.0
#: sides of the polygon that stands for a circular obstacle in JuPedSim's geometry (circumscribed)
CIRCLE_SIDES = 32
#: distance at which JuPedSim counts a waypoint reached [m]; well inside any goal tolerance, so that the human keeps
#: walking to its goal until the scenario gives it a new one
WAYPOINT_DISTANCE = 0.01


def import_jupedsim() -> Any:
    """The ``jupedsim`` module, or an ``ImportError`` that names the install command."""
    try:
        import jupedsim
    except ImportError as error:
        raise ImportError(f"human.policy='jupedsim' needs the jupedsim package ({JUPEDSIM_VERSION}), which is not "
                          f"installed: {INSTALL} (or `bash scripts/bootstrap.sh`)") from error
    return jupedsim


def walkable_area(obstacles: ObstacleMap, points: np.ndarray, pad: float = ARENA_PAD) -> Any:
    """The walkable area of a scene as a shapely polygon: the square ``[-R - pad, R + pad]^2`` about the origin,
    ``R`` the largest coordinate of ``points`` and of the obstacles, minus the obstacles; where the obstacles cut it
    in pieces, the one piece that holds ``points``.

    :param obstacles: the scene's static obstacles
    :param points: (m, 2) points that must be walkable (the humans' starts and goals) [m]
    :param pad: border beyond the farthest point or obstacle [m]
    :raises ValueError: when ``points`` lie in different pieces (JuPedSim needs one polygon with holes)
    """
    import shapely

    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    extent = float(np.abs(points).max()) if len(points) else 0.0
    if not obstacles.empty:
        extent = max(extent, *(abs(v) for v in obstacles.bounds()))
    half = extent + pad
    area = shapely.box(-half, -half, half, half)
    shapes = []
    for shape in obstacles.shapes:
        if hasattr(shape, "vertices"):
            shapes.append(shapely.Polygon(shape.vertices))
        else:  # circumscribed regular polygon: its edges touch the circle, so it holds the whole disc
            angle = 2.0 * math.pi * np.arange(CIRCLE_SIDES) / CIRCLE_SIDES
            r = shape.radius / math.cos(math.pi / CIRCLE_SIDES)
            shapes.append(shapely.Polygon(np.c_[shape.center[0] + r * np.cos(angle),
                                                shape.center[1] + r * np.sin(angle)]))
    if shapes:
        area = area.difference(shapely.union_all(shapes))
    if isinstance(area, shapely.Polygon):
        return area
    parts = [p for p in getattr(area, "geoms", ()) if isinstance(p, shapely.Polygon)]
    holding = [p for p in parts if any(p.covers(shapely.Point(x, y)) for x, y in points)]
    if len(holding) != 1:
        raise ValueError(f"the humans' starts and goals lie in {len(holding)} separate pieces of the walkable area; "
                         "human.policy='jupedsim' needs them in one (JuPedSim simulates one connected area)")
    return holding[0]


def _towards(position: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    """The unit vector from ``position`` to ``goal`` ((1, 0) at the goal)."""
    delta = goal - position
    norm = math.hypot(delta[0], delta[1])
    return (1.0, 0.0) if norm == 0.0 else (float(delta[0] / norm), float(delta[1] / norm))


#: JuPedSim's class of each operational model of :data:`JUPEDSIM_MODELS`; its agents' parameters are the class of
#: the same name with ``AgentParameters`` appended
_MODEL_CLASSES = {
    "collision_free_speed": "CollisionFreeSpeedModel",
    "collision_free_speed_v2": "CollisionFreeSpeedModelV2",
    "collision_free_speed_v3": "CollisionFreeSpeedModelV3",
    "anticipation_velocity": "AnticipationVelocityModel",
    "generalized_centrifugal_force": "GeneralizedCentrifugalForceModel",
    "social_force": "SocialForceModel",
    "warp_driver": "WarpDriverModel",
}
#: the models whose agents start with an orientation (ours: facing the goal)
_ORIENTED_MODELS = ("generalized_centrifugal_force", "social_force", "warp_driver")


def _model(jps: Any, name: str, seed: int) -> Any:
    """JuPedSim's model ``name`` with its default parameters (the anticipation velocity model seeded)."""
    if name not in _MODEL_CLASSES:
        raise ValueError(f"human.jupedsim_model={name!r} is not allowed; choose one of {list(JUPEDSIM_MODELS)}")
    # the anticipation model's default seed is drawn once per process: the episode's own keeps runs reproducible
    kwargs = {"rng_seed": seed} if name == "anticipation_velocity" else {}
    return getattr(jps, _MODEL_CLASSES[name])(**kwargs)


def _agent_parameters(jps: Any, name: str, position: tuple[float, float], goal: np.ndarray, radius: float,
                      v_pref: float, journey: int, stage: int) -> Any:
    """The agent parameters of model ``name``: our radius and preferred speed where the model has them, JuPedSim's
    defaults for the rest (the generalized centrifugal force model's ellipse included: it has no radius)."""
    params: dict[str, Any] = {"position": position, "journey_id": journey, "stage_id": stage, "desired_speed": v_pref}
    if name != "generalized_centrifugal_force":
        params["radius"] = radius
    if name in _ORIENTED_MODELS:
        params["orientation"] = _towards(np.asarray(position), goal)
    return getattr(jps, _MODEL_CLASSES[name] + "AgentParameters")(**params)


@register_human_policy("jupedsim")
class JuPedSimPolicy(HumanPolicy):
    """Humans as the agents of one JuPedSim simulation per copy (see the module docstring).

    :param config: human configuration (``jupedsim_model``, ``jupedsim_dt``, ``see_robots`` False)
    :param n_copies: number of copies of the batch it drives
    """

    def __init__(self, config: HumanConfig, n_copies: int = 1) -> None:
        super().__init__(config, n_copies)
        if config.see_robots:  # unreachable through a validated config
            raise ValueError("human.see_robots=True is not allowed with human.policy='jupedsim': JuPedSim's agents "
                             "react only to each other and to walls; allowed: see_robots=False")
        if config.jupedsim_model not in JUPEDSIM_MODELS:  # unreachable through a validated config
            raise ValueError(f"human.jupedsim_model={config.jupedsim_model!r} is not allowed; choose one of "
                             f"{list(JUPEDSIM_MODELS)}")
        self._jps = import_jupedsim()  # fails here, when the engine is built, if it is missing
        #: per copy: the ``jupedsim.Simulation`` (None: to be built from the world's state)
        self._sims: list[Any] = [None] * n_copies
        #: per copy: the JuPedSim agent id of each human
        self._agent_ids: list[list[int]] = [[] for _ in range(n_copies)]
        #: per copy: (n_humans, 2) the goal each agent was last sent to [m]
        self._targets: list[np.ndarray] = [np.zeros((0, 2)) for _ in range(n_copies)]
        #: per copy: (n_humans, 2) the positions read back from JuPedSim after the last step [m]
        self._positions: list[np.ndarray] = [np.zeros((0, 2)) for _ in range(n_copies)]
        #: per copy: the walkable area of the current episode (a shapely polygon)
        self._areas: list[Any] = [None] * n_copies
        #: per copy: the seed of the current episode's model (the anticipation velocity model's random stream)
        self._seeds = np.zeros(n_copies, dtype=np.int64)

    def __getstate__(self) -> dict:
        # JuPedSim's simulations do not pickle: plain data only; a restored policy rebuilds them from the world's
        # state (each model's own state, e.g. social force's velocities, starts afresh there)
        return {"config": self.config, "n_copies": self.n_copies, "_seeds": self._seeds}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["config"], state["n_copies"])
        self._seeds[:] = state["_seeds"]

    def reset(self, world: World, copy: int, rng: np.random.Generator) -> None:
        self._seeds[copy] = int(rng.integers(2**63 - 1))
        self._areas[copy] = None
        self._build(world, copy)

    def velocities(self, batch: WorldBatch, candidate: np.ndarray) -> np.ndarray:
        """Advance each copy's simulation one step; the humans' displacements over ``time_step``.

        ``candidate`` is not used: JuPedSim's models choose their own neighbours (every other human, and the
        walls), and never the robots.
        """
        count = jupedsim_iterations(batch.time_step, self.config.jupedsim_dt)
        humans = slice(batch.n_robots, None)
        out = np.empty((batch.n_copies, batch.n_humans, 2))
        for c in range(batch.n_copies):
            position = batch.position[c, humans]
            if self._sims[c] is None or self._positions[c].shape != position.shape or not np.allclose(
                    position, self._positions[c], rtol=0.0, atol=1e-9):
                self._build(batch.worlds[c], c)  # restored from a pickle, or positions edited by hand
            self._send_goals(c, batch.goal[c, humans])
            sim = self._sims[c]
            sim.iterate(count)
            new = np.array([sim.agent(i).position for i in self._agent_ids[c]], dtype=np.float64).reshape(-1, 2)
            out[c] = (new - position) / batch.time_step
            self._positions[c] = new
        return out

    # ------------------------------------------------------------------ internals
    def _build(self, world: World, copy: int) -> None:
        """A new simulation of copy ``copy`` with its humans where ``world`` has them, heading for their goals."""
        jps = self._jps
        humans = world.humans
        position = world.position[humans].copy()
        goal = world.goal[humans].copy()
        if self._areas[copy] is None:
            self._areas[copy] = walkable_area(world.obstacles, np.concatenate([position, goal]))
        name = self.config.jupedsim_model
        dt = world.time_step / jupedsim_iterations(world.time_step, self.config.jupedsim_dt)
        sim = jps.Simulation(model=_model(jps, name, int(self._seeds[copy])), geometry=self._areas[copy], dt=dt)
        ids = []
        for h in range(world.n_humans):
            journey, stage = self._journey(sim, copy, goal[h])
            start = (float(position[h, 0]), float(position[h, 1]))
            params = _agent_parameters(jps, name, start, goal[h], float(world.radius[world.n_robots + h]),
                                       float(world.v_pref[world.n_robots + h]), journey, stage)
            try:
                ids.append(sim.add_agent(params))
            except RuntimeError as error:
                raise RuntimeError(
                    f"JuPedSim cannot place human {h} at {list(np.round(position[h], 4))} (model {name!r}): {error}; "
                    "humans must start inside the walkable area and clear of the walls by their radius (a larger "
                    "spawn_margin keeps them clear)"
                ) from None
        self._sims[copy] = sim
        self._agent_ids[copy] = ids
        self._targets[copy] = goal
        self._positions[copy] = position

    def _journey(self, sim: Any, copy: int, goal: np.ndarray) -> tuple[int, int]:
        """A journey of one waypoint stage at ``goal`` (at the nearest walkable point when it is outside)."""
        import shapely
        from shapely.ops import nearest_points

        area = self._areas[copy]
        point = shapely.Point(float(goal[0]), float(goal[1]))
        if not area.contains(point):  # e.g. goal noise past the walkable square: the nearest point just inside it
            point = nearest_points(area.buffer(-WAYPOINT_DISTANCE), point)[0]
        stage = sim.add_waypoint_stage((point.x, point.y), WAYPOINT_DISTANCE)
        return sim.add_journey(self._jps.JourneyDescription([stage])), stage

    def _send_goals(self, copy: int, goal: np.ndarray) -> None:
        """Switch the humans whose goals changed since the last step to a journey to their new goals."""
        changed = np.flatnonzero((goal != self._targets[copy]).any(axis=1))
        if not changed.size:
            return
        sim = self._sims[copy]
        for h in changed.tolist():
            journey, stage = self._journey(sim, copy, goal[h])
            sim.switch_agent_journey(self._agent_ids[copy][h], journey, stage)
        self._targets[copy] = goal.copy()
