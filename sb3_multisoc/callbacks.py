"""Callbacks of sb3-multisoc."""

from __future__ import annotations

import math

import torch as th
from stable_baselines3.common.callbacks import BaseCallback


def gumbel_temperature(progress: float, start: float, base: float, minimum: float, warmup: float = 0.1) -> float:
    """Temperature of the Edge-Selector's Gumbel-softmax after a fraction ``progress`` of training.

    Geometric annealing from ``start`` to ``base`` over the first ``warmup`` fraction of training, then from
    ``base`` to ``minimum`` over the rest (the paper's table gives start 5, base 0.05, min 0.03).

    :param progress: fraction of the training budget done, in [0, 1] (clipped)
    :param start: temperature at the beginning
    :param base: temperature at the end of the warm-up
    :param minimum: temperature at the end of training
    :param warmup: fraction of training spent going from ``start`` to ``base``
    """
    progress = min(max(progress, 0.0), 1.0)
    if warmup > 0 and progress < warmup:
        return start * (base / start) ** (progress / warmup)
    rest = 1.0 - warmup
    fraction = 1.0 if rest <= 0 else (progress - warmup) / rest
    return max(minimum, base * (minimum / base) ** fraction)


class GumbelTemperatureCallback(BaseCallback):
    """Anneal the MultiSoc Edge-Selector's temperature with the policy's own ``gumbel_schedule``.

    The schedule's settings are saved with the model (they are policy arguments), so a resumed run and a
    run from the same config follow the same curve. The progress is that of ``model.learn``'s budget
    (``1 - model._current_progress_remaining``).

    :param warmup: fraction of training spent going from ``start`` to ``base``
    :param verbose: verbosity
    """

    def __init__(self, warmup: float = 0.1, verbose: int = 0) -> None:
        super().__init__(verbose)
        if not (isinstance(warmup, (int, float)) and 0.0 <= warmup <= 1.0 and math.isfinite(warmup)):
            raise ValueError(f"warmup={warmup!r} must be a fraction in [0, 1]")
        self.warmup = float(warmup)

    def _init_callback(self) -> None:
        extractor = getattr(self.model.policy, "features_extractor", None)
        schedule = getattr(self.model.policy, "gumbel_schedule", None)
        if schedule is None or not hasattr(extractor, "temperature"):
            raise ValueError("GumbelTemperatureCallback needs a MultiSocPolicy (policy has no gumbel_schedule)")
        self._apply()

    def _apply(self) -> None:
        schedule = self.model.policy.gumbel_schedule
        progress = 1.0 - float(self.model._current_progress_remaining)
        tau = gumbel_temperature(progress, schedule["start"], schedule["base"], schedule["min"], self.warmup)
        self.model.policy.features_extractor.temperature.fill_(tau)
        self.logger.record("train/gumbel_temperature", tau)

    def _on_rollout_start(self) -> None:
        self._apply()

    def _on_step(self) -> bool:
        return True


def _check_threads(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name}={value!r} must be an integer >= 1 (torch intra-op threads)")
    return value


class TorchThreadsCallback(BaseCallback):
    """Run rollout collection and the PPO update with different numbers of torch intra-op threads.

    Collection calls the policy on one small batch per step (``num_envs`` observations), where more threads
    mostly add synchronisation; the update runs large minibatches, where they pay. On a 2-core CPU the
    compact MultiSoc policy collects fastest with 1 thread and updates fastest with 2. The update's count
    is set at the end of each rollout and stays in force after ``learn`` returns.

    :param rollout_threads: threads while collecting rollouts
    :param update_threads: threads during the PPO update (between rollouts)
    :param verbose: verbosity
    """

    def __init__(self, rollout_threads: int = 1, update_threads: int = 2, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.rollout_threads = _check_threads("rollout_threads", rollout_threads)
        self.update_threads = _check_threads("update_threads", update_threads)

    def _on_rollout_start(self) -> None:
        th.set_num_threads(self.rollout_threads)

    def _on_rollout_end(self) -> None:
        th.set_num_threads(self.update_threads)

    def _on_step(self) -> bool:
        return True
