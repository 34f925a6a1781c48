"""The classical robots: goal seeking, ORCA (with or without all of the avoidance) and social force, in the
controller interface of :mod:`sb3_multisoc.evaluation` (:mod:`.classical`)."""
