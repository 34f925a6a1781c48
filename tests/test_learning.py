"""MultiSoc actually learns: on an easy preset the trained policy beats the untrained one."""

from __future__ import annotations

import pytest
from sb3_contrib import RecurrentPPO

from sb3_multisoc.evaluation import evaluate
from sb3_multisoc.evaluation.controllers import ModelController
from sb3_multisoc.run.callbacks import GumbelTemperatureCallback
from sb3_multisoc.vec_env import make_vec_env

#: one robot, no humans, start and goal 3-11 m apart in an 8 x 8 m square, 10 s to get there
EASY = {"robot_area": 4.0, "robot_min_travel": 3.0, "max_steps": 40}


@pytest.mark.slow
def test_trained_policy_beats_untrained() -> None:
    venv = make_vec_env("R1H0", n_copies=16, seed=0, **EASY)
    model = RecurrentPPO("MultiSocPolicy", venv, n_steps=32, batch_size=256, n_epochs=4, learning_rate=3e-3,
                         gamma=0.95, seed=0, policy_kwargs={"architecture": "compact"})

    def success() -> float:
        result = evaluate(lambda: ModelController(model), "R1H0", n_episodes=40, seed=1000, **EASY)
        return result.metrics["success_rate"]

    before = success()
    model.learn(30_000, callback=GumbelTemperatureCallback())
    after = success()
    assert after >= 0.6, f"success after training {after:.2f} (before {before:.2f})"
    assert after >= before + 0.4
