"""On a machine with a CUDA GPU: MultiSoc trains there, computes what the CPU computes, and how fast.

1. Equivalence: a ``paper``-preset RecurrentPPO collects one rollout on the CPU (R5H20, 16 copies); one PPO
   minibatch of it is evaluated (``evaluate_actions`` with argmax edges: values, log-probabilities, entropy, and
   the gradient of a PPO-like loss) by the same parameters on the CPU (numba kernels) and on CUDA (the PyTorch
   formulation). The largest differences are printed and checked against ``--rtol``/``--atol``.
2. A model trained on CUDA for a few thousand agent-steps saves, loads on the CPU and predicts the same actions.
3. Throughput: agent-steps/s of ``learn`` on CUDA, for the ``compact`` and ``paper`` presets, beside the CPU's
   (``--threads`` torch threads) over the same budget.

Usage (exits 0 with a note on a machine without CUDA)::

    python benchmarks/gpu_check.py [--steps 8000] [--device cuda:0]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch as th
from sb3_contrib import RecurrentPPO

import sb3_multisoc  # noqa: F401  (registers MultiSocPolicy)
from sb3_multisoc.policies.buffers import BatchedSequencesCallback
from sb3_multisoc.vec_env import make_vec_env

PPO = {"n_steps": 50, "batch_size": 2000, "n_epochs": 5, "learning_rate": 4e-5, "max_grad_norm": 0.5}


def _model(architecture: str, device: str, seed: int = 0) -> RecurrentPPO:
    env = make_vec_env("R5H20", n_copies=16, seed=seed)
    return RecurrentPPO("MultiSocPolicy", env, device=device, seed=seed, verbose=0,
                        policy_kwargs={"architecture": architecture}, **PPO)


def _outputs(policy, data, device: str) -> list[th.Tensor]:
    """Values, log-probabilities, entropy and the parameter gradients of one minibatch on ``device``."""
    policy.to(device)
    policy.optimizer.zero_grad()
    move = lambda x: x.to(device)  # noqa: E731
    obs = {k: move(v) for k, v in data.observations.items()}
    states = type(data.lstm_states)(tuple(map(move, data.lstm_states.pi)), tuple(map(move, data.lstm_states.vf)))
    with policy.features_extractor.deterministic_edges():
        values, log_prob, entropy = policy.evaluate_actions(obs, move(data.actions), states,
                                                            move(data.episode_starts))
    (values.sum() + log_prob.sum() + entropy.sum()).backward()
    return [t.detach().cpu() for t in (values, log_prob, entropy)] + [
        p.grad.detach().cpu() for p in policy.parameters() if p.grad is not None]


def check_equivalence(device: str, rtol: float, atol: float) -> bool:
    model = _model("paper", "cpu")
    model.learn(model.n_steps * model.env.num_envs, callback=BatchedSequencesCallback())
    data = next(iter(model.rollout_buffer.get(model.batch_size)))
    cpu = _outputs(model.policy, data, "cpu")
    gpu = _outputs(model.policy, data, device)
    worst = max(float((a - b).abs().max() / (b.abs().max() + 1e-12)) for a, b in zip(cpu, gpu, strict=True))
    close = all(th.allclose(a, b, rtol=rtol, atol=atol) for a, b in zip(cpu, gpu, strict=True))
    print(f"equivalence (paper preset, one minibatch): largest relative difference {worst:.2e} -> "
          f"{'OK' if close else 'FAIL'} (rtol {rtol}, atol {atol})")
    return close


def check_cross_device_load(device: str, steps: int) -> bool:
    model = _model("compact", device)
    model.learn(steps, callback=BatchedSequencesCallback())
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.zip"
        model.save(path)
        on_cpu = RecurrentPPO.load(path, device="cpu")
    obs = model.env.reset()
    starts = np.ones(model.env.num_envs, dtype=bool)
    a, _ = model.predict(obs, episode_start=starts, deterministic=True)
    b, _ = on_cpu.predict(obs, episode_start=starts, deterministic=True)
    same = bool(np.allclose(a, b, atol=1e-4))
    print(f"trained on {device}, loaded on cpu: the same actions -> {'OK' if same else 'FAIL'} "
          f"(largest difference {float(np.abs(a - b).max()):.2e})")
    return same


def throughput(architecture: str, device: str, steps: int) -> float:
    model = _model(architecture, device)
    model.learn(model.n_steps * model.env.num_envs, callback=BatchedSequencesCallback())  # warm-up
    if device.startswith("cuda"):
        th.cuda.synchronize()
    start, before = time.perf_counter(), model.num_timesteps
    model.learn(steps, callback=BatchedSequencesCallback(), reset_num_timesteps=False)
    if device.startswith("cuda"):
        th.cuda.synchronize()
    return (model.num_timesteps - before) / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--steps", type=int, default=8000, help="agent-steps per timed learn (2 rollouts)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads of the CPU runs")
    parser.add_argument("--rtol", type=float, default=1e-3)
    parser.add_argument("--atol", type=float, default=1e-5)
    args = parser.parse_args(argv)
    if not th.cuda.is_available():
        print("gpu_check: no CUDA device on this machine; nothing to check")
        return 0
    print(f"device: {th.cuda.get_device_name(th.device(args.device))}, torch {th.__version__}")
    ok = check_equivalence(args.device, args.rtol, args.atol) and check_cross_device_load(args.device, args.steps)
    th.set_num_threads(args.threads)
    print("| preset | device | agent-steps/s |\n|---|---|---|")
    for architecture in ("compact", "paper"):
        for device in (args.device, "cpu"):
            print(f"| {architecture} | {device} | {throughput(architecture, device, args.steps):,.0f} |", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
