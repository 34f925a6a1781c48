"""The ORCA safety shield, as the evaluation names it: :mod:`sb3_multisoc.baselines.shield`, re-exported.

The shield wraps any :class:`~sb3_multisoc.evaluation.Controller`: the controller proposes, one ORCA step disposes
(see :mod:`sb3_multisoc.baselines.shield` for the step, the kinematics and the options). It lives beside the ORCA
robot it steps, below the training vec env that also uses it; this module keeps its names where the evaluation's
users import them.

Use it from Python::

    from sb3_multisoc.evaluation.controllers import make_controller_factory
    from sb3_multisoc.evaluation.shield import ShieldedController
    factory = make_controller_factory("multisoc_r5h20", shield="orca")    # picklable, for evaluate(...)
    shielded = ShieldedController(GoalSeekingController(), responsibility=0.5)

from the command line (``sb3-multisoc evaluate MODEL --shield orca [--shield-responsibility X]``, ``render``
too), or in a grid as a model entry ``{model: multisoc_r5h20, shield: orca}``.
"""

from __future__ import annotations

from ..baselines.shield import (
    SHIELDS,
    TIME_HORIZON,
    UNCHANGED_TOLERANCE,
    ShieldedController,
    check_responsibility,
    check_shield,
    shielded,
)

__all__ = ["SHIELDS", "TIME_HORIZON", "UNCHANGED_TOLERANCE", "ShieldedController", "check_responsibility",
           "check_shield", "shielded"]
