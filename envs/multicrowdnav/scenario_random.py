"""Old name of :mod:`multicrowdnav.scenarios.random_obstacles` (the ``random_obstacles`` scenario).

Importing it gives that module itself, not a copy of its names, so that code written for the old layout keeps
working, setting its attributes included (``monkeypatch.setattr(scenario_random, "_LAYOUT_TRIES", 0)``), and
saved states that name ``multicrowdnav.scenario_random:RandomObstacles`` load.
"""

from __future__ import annotations

import sys

from .scenarios import random_obstacles

# the import system returns what sys.modules holds under the name once the module has run
sys.modules[__name__] = random_obstacles
