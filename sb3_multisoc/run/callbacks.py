"""Callbacks of sb3-multisoc."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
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


def terminal_values(
    policy: Any, observations: list[Any], states: tuple[th.Tensor, th.Tensor] | None, index: list[int]
) -> np.ndarray:
    """Values of several sub-envs' terminal observations from one ``policy.predict_values`` call.

    The batched form of the time-limit bootstrap that SB3 and sb3-contrib run once per sub-env.

    :param policy: an SB3 actor-critic policy (recurrent or not)
    :param observations: the sub-envs' ``info["terminal_observation"]`` (dicts of arrays, or arrays)
    :param states: a recurrent policy's critic states ``(h, c)``, each (n_layers, num_envs, hidden), after the
        step's forward pass (``lstm_states.vf`` in RecurrentPPO's rollout loop); None for a feed-forward policy
    :param index: the sub-env of each observation
    :return: (len(index),) float32 values
    """
    if isinstance(observations[0], dict):
        stacked: Any = {key: np.stack([obs[key] for obs in observations]) for key in observations[0]}
    else:
        stacked = np.stack(observations)
    obs_tensor, _ = policy.obs_to_tensor(stacked)
    with th.no_grad():
        if states is None:
            values = policy.predict_values(obs_tensor)
        else:
            rows = th.as_tensor(index, device=states[0].device)
            sub_states = (states[0][:, rows].contiguous(), states[1][:, rows].contiguous())
            starts = th.zeros(len(index), dtype=th.float32, device=states[0].device)
            values = policy.predict_values(obs_tensor, sub_states, starts)
    return values.reshape(-1).cpu().numpy().astype(np.float32, copy=False)


class TimeLimitBootstrapCallback(BaseCallback):
    """Bootstrap a rollout step's time-limit truncations with one batched value call.

    SB3's ``PPO`` and sb3-contrib's ``RecurrentPPO`` add ``gamma * V(terminal_observation)`` to the reward of
    every sub-env truncated by a time limit, calling the policy once per sub-env on a batch of one. In a
    multi-robot env every robot of a copy hits the time limit in the same step (80 calls at once at R5H20 x
    16 copies, a tenth of the compact MultiSoc's rollout time). This callback runs just before that loop: it
    adds the same bootstrap term for all of them from one ``predict_values`` call, then moves each handled
    ``info["terminal_observation"]`` to ``info["bootstrapped_terminal_observation"]`` (so the loop skips it)
    and stores the value in ``info["terminal_value"]``. A recurrent critic is evaluated from the same state
    the loop would use. Values equal the loop's up to float rounding; with Gumbel edge sampling the noise is
    drawn for the batch instead of per call.

    Place it last in a ``CallbackList``: later callbacks of the step see the moved key.

    :param verbose: verbosity
    """

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        index = [
            int(i) for i in np.flatnonzero(dones)
            if infos[i].get("terminal_observation") is not None and infos[i].get("TimeLimit.truncated", False)
        ]
        if len(index) < 2:  # a single one costs the same either way: leave it to the algorithm
            return True
        lstm_states = self.locals.get("lstm_states")
        states = None if lstm_states is None else lstm_states.vf
        values = terminal_values(self.model.policy, [infos[i]["terminal_observation"] for i in index], states, index)
        self.locals["rewards"][index] += self.model.gamma * values
        for i, value in zip(index, values.tolist(), strict=True):
            infos[i]["bootstrapped_terminal_observation"] = infos[i].pop("terminal_observation")
            infos[i]["terminal_value"] = value
        return True
