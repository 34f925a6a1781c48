"""The classical robots: goal seeking, ORCA (with or without all of the avoidance) and social force, in the
controller interface of :mod:`sb3_multisoc.evaluation` (:mod:`.classical`); the ORCA safety shield around any
controller (:mod:`.shield`); the clairvoyant reference planner (:mod:`.oracle`)."""
