"""Experiments: what runs many trainings or evaluations, above one training run and the evaluation protocol.

* :mod:`.grid`: grids of conditions x models laid out like the paper's tables (``sb3-multisoc grid``), the demo.

Hyperparameter searches (:mod:`sb3_multisoc.run.tune`) are of this layer too; they keep their module path.
"""
