"""An ORCA safety shield for any controller: the controller proposes, one ORCA step disposes.

It lives beside the ORCA robot it steps (:mod:`sb3_multisoc.baselines.classical`) and uses only the simulator, so
that the training vec env (:class:`~sb3_multisoc.vec_env.ShieldedVecEnv`) and the evaluation
(:mod:`sb3_multisoc.evaluation.shield`, the same names) both reach it from above.

:class:`ShieldedController` wraps any :class:`~sb3_multisoc.evaluation.Controller` (a trained model, a built-in
controller, one of your own). Every step, for every live robot:

1. the inner controller acts;
2. its action becomes the velocity the robot would drive (below), the **preferred velocity** of one ORCA step
   of that robot (:meth:`ORCARobotController.velocity <sb3_multisoc.baselines.classical.ORCARobotController.velocity>`
   with ``preferred=``), planned against what the robot perceives, exactly as the built-in ``orca`` robot
   plans: the filled nodes of its own observation, the other entities' velocities estimated from their first
   predictions (:func:`~sb3_multisoc.baselines.classical.observed_scene`), and the walls of the scene's static map
   (:func:`~sb3_multisoc.baselines.classical.scene_obstacles`, learnt from ``configure(config)``);
3. the robot executes the shielded velocity. Where ORCA leaves the preferred velocity as it is (nothing near
   enough to matter), the inner action goes to the env unchanged, bit for bit.

The shield takes the share ``responsibility`` of the avoidance of every neighbour (1.0, the default, is all of
it, as ``orca-full`` does: the humans do not yield to robots by default); walls are always avoided in full (RVO2's
obstacle lines). ``responsibility=0`` turns the shield off: the inner actions are returned as they are.

The velocity an action drives (the preferred velocity):

* holonomic robots: the action ``(vx, vy)``, its norm clipped to ``v_pref`` as the env clips it;
* unicycle robots (``robot.kinematics="unicycle"``): the command ``(speed, rotation)`` clipped to its bounds as
  the env clips it, and the mean velocity of the step it drives
  (:func:`multicrowdnav.kinematics.unicycle_motion`, from the heading in the observation). A shielded velocity
  that differs from it goes back to the env as the unicycle command of
  :func:`multicrowdnav.controllers.robot_action` (turn towards it by at most ``robot.max_rotation``, drive when
  facing it), as the classical controllers drive unicycle robots. A unicycle robot cannot drive every velocity in
  one step, so for it the shield is a best effort: the step it takes is the one ORCA chose only when the robot
  already faces the shielded direction.

The ORCA step is the built-in ``orca`` robot's (:class:`~sb3_multisoc.baselines.classical.ORCARobotController`, its
defaults) but for a shorter time horizon, :data:`TIME_HORIZON` (1 s instead of 5 s): a shield should step in for
the conflicts of the next few steps only, and leave the inner controller its own way round the others
(docs/design.md, "The ORCA shield's time horizon", compares horizons). The walls keep the humans' obstacle horizon
(``human.time_horizon_obst``, 5 s).

What the robot does not perceive (outside its field of view or sensor range, beyond ``max_observed`` slots) the
shield does not avoid either. Without ``configure`` (a controller stepped by hand) the shield plans with a 0.25 s
step, holonomic robots and the observed obstacle points instead of the map, as the ORCA robot does.

Use it from Python::

    from sb3_multisoc.evaluation.controllers import make_controller_factory
    factory = make_controller_factory("multisoc_r5h20", shield="orca")    # picklable, for evaluate(...)
    shielded = ShieldedController(GoalSeekingController(), responsibility=0.5)

from the command line (``sb3-multisoc evaluate MODEL --shield orca [--shield-responsibility X]``, ``render``
too), or in a grid as a model entry ``{model: multisoc_r5h20, shield: orca}``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from multicrowdnav.config import MultiCrowdNavConfig
from multicrowdnav.controllers import robot_action
from multicrowdnav.kinematics import clip_unicycle, unicycle_motion
from multicrowdnav.observation import ObservationLayout

from .classical import ORCARobotController, split_rows

__all__ = ["SHIELDS", "TIME_HORIZON", "ShieldedController", "check_shield", "shielded"]

#: the shields ``--shield`` and grid entries (``shield: ...``) accept
SHIELDS = ("orca",)

#: the shield's ORCA time horizon [s] for the other entities (see the module docstring)
TIME_HORIZON = 1.0

#: a shielded velocity this close to the preferred one [m/s] counts as unchanged: the inner action is kept as it is
#: (float rounding of ORCA's projection onto the speed limit must not turn a unicycle command into another one)
UNCHANGED_TOLERANCE = 1e-9


def check_responsibility(value: Any, name: str = "responsibility") -> float:
    """Validate a shield's responsibility share.

    :param value: the share of the avoidance the shield takes
    :param name: the parameter's name, for the message
    :return: the share as a float
    :raises ValueError: unless a real number in [0, 1]
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not (
        0.0 <= value <= 1.0
    ):
        raise ValueError(f"{name}={value!r} is not allowed; expected a number in [0, 1] (0: no shield, 1: the shield "
                         f"takes all of the avoidance)")
    return float(value)


def check_shield(shield: Any, responsibility: Any = 1.0) -> tuple[str | None, float]:
    """Validate the shield options of :func:`~sb3_multisoc.evaluation.controllers.make_controller_factory` (and of the
    command line and grid entries).

    :param shield: None (no shield) or one of :data:`SHIELDS`
    :param responsibility: the shield's responsibility share, in [0, 1]; only with a shield
    :return: ``(shield, responsibility)``
    :raises ValueError: for an unknown shield, a share out of range, or a share without a shield
    """
    if shield is not None and shield not in SHIELDS:
        raise ValueError(f"shield={shield!r} is not allowed; expected one of {list(SHIELDS)} (or none)")
    share = check_responsibility(responsibility, "shield_responsibility")
    if shield is None and share != 1.0:
        raise ValueError(f"shield_responsibility={responsibility!r} needs a shield (shield='orca')")
    return shield, share


class ShieldedController:
    """A controller whose actions pass through one ORCA step each (see the module docstring).

    :param inner: the controller to shield (``reset(agents)``, ``act(observations)``, optional
        ``configure(config)``)
    :param responsibility: the share of the avoidance of each neighbour the shield takes, in [0, 1]; 0 returns the
        inner actions unchanged
    :param time_horizon: the ORCA time horizon for the other entities [s] (:data:`TIME_HORIZON`)
    :param orca_options: other parameters of the shield's :class:`~sb3_multisoc.baselines.classical.ORCARobotController`
        (``safety_space``, ``other_radius``, ``max_neighbors``, ``time_horizon_obst``, ...; its defaults otherwise)
    """

    def __init__(self, inner: Any, responsibility: float = 1.0, time_horizon: float = TIME_HORIZON,
                 **orca_options: Any) -> None:
        for method in ("reset", "act"):
            if not callable(getattr(inner, method, None)):
                raise ValueError(f"inner={inner!r} is not a controller: it has no {method}() method")
        self.responsibility = check_responsibility(responsibility)
        self.inner = inner
        # the share of a switched-off shield is never used: 1.0 keeps ORCARobotController's (0, 1] check happy
        self.orca = ORCARobotController(responsibility=self.responsibility or 1.0, time_horizon=time_horizon,
                                        **orca_options)

    @property
    def holonomic(self) -> bool:
        """Whether the robots drive ``(vx, vy)`` actions (also before :meth:`configure`, as the ORCA robot plans)."""
        robot = self.orca.robot
        return robot is None or robot.kinematics == "holonomic"

    def configure(self, config: MultiCrowdNavConfig) -> None:
        """Configure the inner controller (when it takes a config) and the shield's ORCA step: the env's time step,
        the robots' kinematics and the scene's static map (called by the evaluation before each episode)."""
        configure = getattr(self.inner, "configure", None)
        if configure is not None:
            configure(config)
        self.orca.configure(config)

    def reset(self, agents: Sequence[str]) -> None:
        """Start an episode: resets the inner controller."""
        self.inner.reset(agents)
        self.orca.reset(agents)

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """The inner controller's actions, each shielded by one ORCA step of its robot.

        :param observations: agent name -> observation, for the live robots
        :return: agent name -> action in the robot's convention (float32 ``(vx, vy)``, or unicycle
            ``(speed, rotation)``)
        """
        actions = self.inner.act(observations)
        if self.responsibility == 0.0:
            return actions
        return {agent: self.shield(observations[agent], actions[agent]) for agent in observations}

    @property
    def act_batch(self) -> Callable[[Mapping[str, np.ndarray], np.ndarray, np.ndarray], np.ndarray]:
        """:meth:`act` for ``m`` robots of several episodes (the batched evaluation): the inner controller's
        ``act_batch``, then :meth:`shield` row by row. Only when the inner controller has ``act_batch``: otherwise
        reading it raises ``AttributeError`` (the evaluation then runs the per-episode path)."""
        inner = getattr(self.inner, "act_batch", None)
        if not callable(inner):
            raise AttributeError(f"act_batch: the inner controller {type(self.inner).__name__} has none")
        return self._act_batch

    def _act_batch(self, observations: Mapping[str, np.ndarray], rows: np.ndarray,
                   episode_starts: np.ndarray) -> np.ndarray:
        actions = self.inner.act_batch(observations, rows, episode_starts)
        if self.responsibility == 0.0:
            return actions
        return self.shield_batch(observations, actions)

    def shield_batch(self, observations: Mapping[str, np.ndarray], actions: np.ndarray) -> np.ndarray:
        """:meth:`shield` of ``m`` robots, every ORCA step in one compiled call
        (:meth:`~sb3_multisoc.baselines.classical.ORCARobotController.plan_velocities`):
        the same actions as row by row, bit for bit.

        :param observations: key -> (m, ...) arrays, one row per robot
        :param actions: (m, 2) the actions to shield
        :return: (m, 2) shielded actions: ``actions`` itself where no row changed, else a copy
        """
        if self.responsibility == 0.0 or len(actions) == 0:
            return actions
        holonomic = self.holonomic
        if holonomic:
            preferred = self.driven_velocities(observations["ego"], actions)
        else:  # the unicycle's arc per row, as shield() computes it (numpy's vector loops may round differently)
            preferred = np.stack([self.driven_velocity(obs, action)
                                  for obs, action in zip(split_rows(observations), actions, strict=True)])
        velocities = self.orca.plan_velocities(observations, preferred)
        changed = np.max(np.abs(velocities - preferred), axis=1) > UNCHANGED_TOLERANCE
        if not changed.any():
            return actions
        shielded = np.array(actions, copy=True)
        if holonomic:
            shielded[changed] = velocities[changed].astype(np.float32)  # as robot_action rounds it
        else:
            split = split_rows(observations)
            for i in np.flatnonzero(changed):
                shielded[i] = robot_action(velocities[i], split[i], self.orca.robot)
        return shielded

    def shield(self, observation: Mapping[str, np.ndarray], action: np.ndarray) -> np.ndarray:
        """One robot's shielded action.

        :param observation: that robot's observation
        :param action: the inner controller's action for it
        :return: ``action`` itself when ORCA keeps the velocity it drives, else the action that drives the shielded
            velocity (float32)
        """
        if self.responsibility == 0.0:
            return action
        preferred = self.driven_velocity(observation, action)
        velocity = self.orca.plan_velocity(observation, preferred)
        if float(np.max(np.abs(velocity - preferred))) <= UNCHANGED_TOLERANCE:
            return action
        return robot_action(velocity, observation, self.orca.robot)

    def driven_velocities(self, ego: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """:meth:`driven_velocity` of ``m`` holonomic robots at once (the same values).

        :param ego: (m, EGO_SIZE) the robots' ``ego`` rows (``v_pref``)
        :param actions: (m, 2) their ``(vx, vy)`` actions
        :return: (m, 2) float64 velocities [m/s]
        """
        v_pref = np.asarray(ego, dtype=np.float64)[:, ObservationLayout.EGO_V_PREF]
        command = np.array(actions, dtype=np.float64).reshape(-1, 2)
        speed = np.hypot(command[:, 0], command[:, 1])
        fast = speed > v_pref
        command[fast] *= (v_pref[fast] / speed[fast])[:, None]
        return command

    def driven_velocity(self, observation: Mapping[str, np.ndarray], action: np.ndarray) -> np.ndarray:
        """The velocity an action drives the robot at over the next step, as the env clips and moves it.

        :param observation: the robot's observation (its ``ego`` holds ``v_pref`` and the heading)
        :param action: holonomic ``(vx, vy)`` or unicycle ``(speed, rotation)``
        :return: (2,) float64 velocity [m/s]
        """
        ego = np.asarray(observation["ego"], dtype=np.float64)
        if self.holonomic:
            return self.driven_velocities(ego[None], np.asarray(action)[None])[0]
        robot = self.orca.robot
        v_pref = float(ego[ObservationLayout.EGO_V_PREF])
        command = np.array(action, dtype=np.float64).reshape(1, 2)
        clip_unicycle(command, np.array([v_pref]), robot.max_rotation)
        heading = np.array([ego[ObservationLayout.EGO_HEADING]])
        velocity, _ = unicycle_motion(heading, command, self.orca.time_step)
        return velocity[0]


def shielded(make_inner: Callable[[], Any], shield: str = "orca", responsibility: float = 1.0,
             **orca_options: Any) -> ShieldedController:
    """A fresh shielded controller around a fresh inner controller: wrap it in :func:`functools.partial` for a
    picklable factory (as :func:`~sb3_multisoc.evaluation.controllers.make_controller_factory` does).

    :param make_inner: factory of the inner controller
    :param shield: one of :data:`SHIELDS`
    :param responsibility: the shield's share of the avoidance, in [0, 1]
    :param orca_options: see :class:`ShieldedController`
    """
    check_shield(shield, responsibility)
    return ShieldedController(make_inner(), responsibility=responsibility, **orca_options)
