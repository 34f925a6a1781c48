"""Running experiments: the ``sb3-multisoc`` command line and what is behind it.

* :mod:`.cli`: the commands; :mod:`.training`: ``train`` (run directories, checkpoints, periodic evaluations);
  :mod:`.zoo`: rl-baselines3-zoo style YAML entries and overrides; :mod:`.callbacks`: the training callbacks;
* :mod:`.resume` and :mod:`.snapshot`: resumable runs, their state as data; :mod:`.integrity`: digests of shipped
  models; :mod:`.tracking`: Weights & Biases;
* :mod:`.tune`: Optuna searches; :mod:`.distributed`: grid cells on this machine or a Ray cluster.
"""
