"""RecurrentPPO training throughput, policy latency, parameters and FLOPs on the CPU, in one run.

For each policy (``MultiSocPolicy`` with ``architecture="compact"`` and ``"paper"``, and sb3-contrib's stock
``MultiInputLstmPolicy`` with its default sizes) the script builds ``RecurrentPPO`` on
``make_vec_env("R5H20", n_copies=16, seed=0)`` (num_envs = 16 copies x 5 robots = 80 sub-envs) with the
paper's PPO settings (its MAPPO table) scaled to the benchmark: rollout length ``n_steps=50`` (a rollout buffer of
50 x 80 = 4000 agent-steps), ``batch_size=2000`` (2 minibatches), 5 epochs, lr 4e-5, gamma 0.99, GAE lambda
0.95, clip 0.2, entropy 0, value coefficient 0.5, max grad norm 0.5. It then measures:

1. end-to-end training throughput: ``model.learn(rollouts * 4000)`` after a warm-up ``learn`` of
   ``--warmup-rollouts`` rollouts (their PPO updates run 1 epoch instead of 5: every code path is warmed at a
   fifth of the cost); agent-steps/s = ``num_timesteps`` delta / wall time (rollouts *and* PPO updates).
   Default: 1 warm-up and 2 timed rollouts (8000 agent-steps) per policy and thread count; the whole run takes
   about 2.5 minutes on an idle 2-core machine (the paper-size PPO updates, 8-15 s each, dominate).
   The wall time is split into rollout collection (a callback timing ``_on_rollout_start`` ->
   ``_on_rollout_end``, bootstrap value and GAE included) and PPO updates (``model.train`` timed by a
   wrapper); the rest of ``learn`` (setup, logging) is ``overhead_s`` in the JSON. The table also gives the
   process CPU time / wall time of the timed ``learn`` (about the thread count when the machine is otherwise idle).
2. policy latency: median ms of ``model.policy.predict(obs, state, episode_start, deterministic=True)`` on a
   batch of 80 observations (one vec-env step) and on a batch of 1, carrying the recurrent state;
3. trainable parameters and FLOPs of one batch-1 ``policy.forward`` (features extractor + RNN + heads), counted
   with ``torch.utils.flop_counter.FlopCounterMode`` (matmul-type ops, 2 FLOPs per multiply-add). That counter
   has no formula for the fused CPU LSTM kernel, so LSTM FLOPs are added analytically (forward hooks); GRUs are
   counted by the counter itself. The MultiSoc extractor cuts padded node slots, so its FLOPs depend on the
   observation: those of robot 0 of copy 0 after ``reset`` (``MFLOP b1``), and the mean per sample of one
   forward on all 80 reset observations (``MFLOP/s b80``).

MultiSoc runs get the callbacks ``sb3-multisoc train`` adds: the Gumbel temperature schedule,
:class:`~sb3_multisoc.BatchedSequencesCallback` (RecurrentPPO's minibatch sequences padded in one gather per
array; the same samples) and :class:`~sb3_multisoc.TimeLimitBootstrapCallback` (the time-limit bootstrap of all
80 sub-envs from one value call instead of 80). The stock LSTM runs plain sb3-contrib. The simulator copies are
stepped by the vec env's default backend (``--backend``: ``batched``, one call of each kernel for all copies,
or ``supersuit``, SuperSuit's per-copy vector envs; the same episodes). The MultiSoc extractor uses the numba
kernels of :mod:`sb3_multisoc.policies.kernels` unless ``SB3_MULTISOC_KERNELS=0``.

Every policy is measured at each torch intra-op thread setting of ``--threads`` (default ``1 2 1/2``). ``N``
runs everything with N threads (SB3 itself leaves torch's default in place, ``sb3-multisoc train --num-threads``
sets it); ``R/U`` collects rollouts with R threads and updates with U
(:class:`~sb3_multisoc.TorchThreadsCallback`, ``sb3-multisoc train --rollout-threads R --num-threads U``): on a
2-core machine the rollouts' batch-80 forward passes are fastest with one thread and the PPO updates with two.
Latencies are measured with R threads. ``--sizes name=N ...`` overrides sizes of both MultiSoc presets (to
measure a variant). Before and after each timed ``learn`` the script times a fixed 1-thread matrix product
(:func:`machine_probe_gflops`, column ``probe``): on a shared machine a slow window shows there as well.
``--num-cpus`` steps the simulator copies in that many worker processes (default 0: in the training process).
The script prints the load average before and after the run, since other processes on the machine distort every
figure.

Usage::

    python benchmarks/train_throughput.py [--rollouts 2] [--warmup-rollouts 1] [--threads 1 2 1/2] [--num-cpus 0]
        [--policies compact paper lstm] [--env R5H20] [--n-copies 16] [--latency-reps 50] [--sizes NAME=N ...]
        [--json]

Targets (2-core CPU): MultiSoc compact >= 3,000 agent-steps/s end to end, MultiSoc paper >= 300 agent-steps/s,
compact >= 8x fewer FLOPs per forward than paper.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

import sb3_multisoc

#: policy key -> (RecurrentPPO policy alias, policy_kwargs, label)
POLICIES: dict[str, tuple[str, dict[str, Any], str]] = {
    "compact": ("MultiSocPolicy", {"architecture": "compact"}, "MultiSoc compact"),
    "paper": ("MultiSocPolicy", {"architecture": "paper"}, "MultiSoc paper"),
    "lstm": ("MultiInputLstmPolicy", {}, "MultiInputLstm (stock)"),
}

#: PPO epochs of the warm-up updates
WARMUP_EPOCHS = 1

#: end-to-end agent-steps/s targets
TARGETS = {"compact": 3000.0, "paper": 300.0}
#: compact must need at least this many times fewer FLOPs per forward than paper
FLOPS_RATIO_TARGET = 8.0

#: PPO settings of the paper's MAPPO table, scaled to the benchmark
PPO_SETTINGS: dict[str, Any] = {
    "n_steps": 50,
    "batch_size": 2000,
    "n_epochs": 5,
    "learning_rate": 4e-5,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
}


class RolloutTimer(BaseCallback):
    """Wall time of each rollout collection (``_on_rollout_start`` -> ``_on_rollout_end``)."""

    def __init__(self) -> None:
        super().__init__()
        self.durations: list[float] = []
        self._start = 0.0

    def _on_rollout_start(self) -> None:
        self._start = time.perf_counter()

    def _on_rollout_end(self) -> None:
        self.durations.append(time.perf_counter() - self._start)

    def _on_step(self) -> bool:
        return True


def _time_train(model: RecurrentPPO) -> list[float]:
    """Wrap ``model.train`` (the PPO update) so that each call's wall time is appended to the returned list."""
    durations: list[float] = []
    train: Callable[[], None] = model.train

    def timed_train() -> None:
        start = time.perf_counter()
        train()
        durations.append(time.perf_counter() - start)

    model.train = timed_train  # type: ignore[method-assign]
    return durations


def _callbacks(model: RecurrentPPO, timer: RolloutTimer, threads: tuple[int, int, int]) -> BaseCallback:
    callbacks: list[BaseCallback] = []
    if hasattr(model.policy, "gumbel_schedule"):  # what a MultiSoc training run (sb3-multisoc train) uses
        callbacks.append(sb3_multisoc.GumbelTemperatureCallback())
        callbacks.append(sb3_multisoc.BatchedSequencesCallback())
        callbacks.append(sb3_multisoc.TimeLimitBootstrapCallback())
    if threads[0] != threads[1]:  # what sb3-multisoc train --rollout-threads adds
        callbacks.append(sb3_multisoc.TorchThreadsCallback(threads[0], threads[1]))
    if threads[2]:  # what sb3-multisoc train --update-workers adds
        callbacks.append(sb3_multisoc.ParallelUpdateCallback(threads[2]))
    return CallbackList([*callbacks, timer])


def trained_compact_model(env_id: str = "R5H20", n_copies: int = 16, seed: int = 0, rollouts: int = 1,
                          workers: int = 0) -> RecurrentPPO:
    """The benchmark's compact RecurrentPPO (its PPO settings and ``sb3-multisoc train``'s callbacks) after
    ``rollouts`` rollouts and their updates, for the scripts that study one update (``update_profile.py``,
    ``torch_compile_check.py``). With ``workers``, the update workers stay attached."""
    env = sb3_multisoc.make_vec_env(env_id, n_copies=n_copies, seed=seed)
    model = RecurrentPPO("MultiSocPolicy", env, policy_kwargs={"architecture": "compact"}, seed=seed, device="cpu",
                         verbose=0, **PPO_SETTINGS)
    model.learn(rollouts * model.n_steps * env.num_envs, callback=_callbacks(model, RolloutTimer(), (1, 1, workers)))
    if workers:  # learn() detached them at its end
        from sb3_multisoc.policies import parallel

        model.policy.update_workers = parallel._STARTED[model.policy]
    return model


def parse_threads(text: str) -> tuple[int, int, int]:
    """``"N"`` -> (N, N, 0); ``"R/U"`` -> R threads while collecting rollouts, U during updates; a suffix ``+W``
    adds W update worker processes (:class:`~sb3_multisoc.ParallelUpdateCallback`)."""
    head, plus, tail = text.partition("+")
    parts = head.split("/")
    try:
        values = tuple(int(p) for p in parts)
        workers = int(tail) if plus else 0
    except ValueError:
        values, workers = (), 0
    if len(values) not in (1, 2) or min(values, default=0) < 1 or (plus and workers < 1):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected N, R/U, N+W or R/U+W with integers >= 1 (e.g. 2, 1/2 or 1+1)"
        )
    return (values[0], values[-1], workers)


def threads_label(threads: tuple[int, int, int]) -> str:
    label = str(threads[0]) if threads[0] == threads[1] else f"{threads[0]}/{threads[1]}"
    return f"{label}+{threads[2]}" if threads[2] else label


def measure_training(
    model: RecurrentPPO, rollouts: int, warmup_rollouts: int, threads: tuple[int, int, int]
) -> dict[str, float]:
    rollout_size = model.n_steps * model.env.num_envs
    updates = _time_train(model)
    if warmup_rollouts > 0:
        n_epochs, model.n_epochs = model.n_epochs, WARMUP_EPOCHS
        try:
            model.learn(warmup_rollouts * rollout_size, callback=_callbacks(model, RolloutTimer(), threads))
        finally:
            model.n_epochs = n_epochs
    updates.clear()
    timer = RolloutTimer()
    before = model.num_timesteps
    cpu_start = time.process_time()
    start = time.perf_counter()
    model.learn(
        rollouts * rollout_size, callback=_callbacks(model, timer, threads), reset_num_timesteps=warmup_rollouts == 0
    )
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu_start
    steps = model.num_timesteps - before
    rollout_s = sum(timer.durations)
    update_s = sum(updates)
    return {
        "rollouts": rollouts,
        "agent_steps": int(steps),
        "wall_s": wall,
        "agent_steps_per_s": steps / wall,
        "cpu_s": cpu,
        "rollout_s": rollout_s,
        "rollout_agent_steps_per_s": steps / rollout_s if rollout_s > 0 else float("nan"),
        "update_s": update_s,
        "update_s_per_rollout": update_s / max(1, len(updates)),
        "n_updates": len(updates),
        "overhead_s": wall - rollout_s - update_s,
    }


def machine_probe_gflops(n_bursts: int = 9, burst_s: float = 0.03) -> float:
    """Speed of this machine now: 1-thread float32 GFLOP/s of products shaped like the compact policy's layers.

    The figures of a shared (virtual) machine drift with its neighbours' load, by up to about 1.7x within an
    hour here; the probe, taken before and after each measurement, tells a slow window from a slow change.

    :param n_bursts: timed bursts; the median burst is reported
    :param burst_s: length of one burst [s]
    :return: median GFLOP/s of repeated (2000, 64) @ (64, 64) products
    """
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        generator = th.Generator().manual_seed(0)
        a = th.randn(2000, 64, generator=generator)
        b = th.randn(64, 64, generator=generator)
        out = th.empty(2000, 64)
        for _ in range(20):  # warm-up
            th.mm(a, b, out=out)
        speeds = []
        for _ in range(n_bursts):
            n_products, start = 0, time.perf_counter()
            while (elapsed := time.perf_counter() - start) < burst_s:
                for _ in range(10):
                    th.mm(a, b, out=out)
                n_products += 10
            speeds.append(n_products * 2 * 2000 * 64 * 64 / elapsed / 1e9)
        return statistics.median(speeds)
    finally:
        th.set_num_threads(threads)


def _zero_state(policy: Any, batch: int) -> tuple[np.ndarray, np.ndarray]:
    n_layers, _, hidden = policy.lstm_hidden_state_shape
    return np.zeros((n_layers, batch, hidden), np.float32), np.zeros((n_layers, batch, hidden), np.float32)


def predict_latency_ms(policy: Any, obs: dict[str, np.ndarray], reps: int, warmup: int = 5) -> float:
    """Median ms of one deterministic ``policy.predict`` call, carrying the recurrent state between calls."""
    batch = next(iter(obs.values())).shape[0]
    state = _zero_state(policy, batch)
    episode_start = np.zeros(batch, dtype=bool)
    times = []
    with th.no_grad():
        for i in range(warmup + reps):
            start = time.perf_counter()
            _, state = policy.predict(obs, state, episode_start, deterministic=True)
            if i >= warmup:
                times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def _lstm_flops(module: nn.LSTM, inputs: tuple[Any, ...]) -> int:
    x = inputs[0]
    steps = x.shape[0] * x.shape[1] if x.dim() == 3 else x.shape[0]
    hidden = module.hidden_size
    total = 0
    for layer in range(module.num_layers):
        width = module.input_size if layer == 0 else hidden * (2 if module.bidirectional else 1)
        total += 2 * 4 * hidden * (width + hidden)
    return total * steps * (2 if module.bidirectional else 1)


def forward_flops(policy: Any, obs: dict[str, np.ndarray]) -> int:
    """FLOPs of one ``policy.forward`` on ``obs`` (matmul-type ops; LSTMs analytically, see the docstring)."""
    obs_tensor, _ = policy.obs_to_tensor(obs)
    batch = next(iter(obs.values())).shape[0]
    h, c = (th.as_tensor(s, device=policy.device) for s in _zero_state(policy, batch))
    states = RNNStates((h, c), (h.clone(), c.clone()))
    episode_starts = th.zeros(batch, device=policy.device)
    lstm_flops = [0]
    hooks = [
        m.register_forward_hook(lambda m, inp, out: lstm_flops.__setitem__(0, lstm_flops[0] + _lstm_flops(m, inp)))
        for m in policy.modules()
        if isinstance(m, nn.LSTM)
    ]
    policy.set_training_mode(False)
    try:
        with th.no_grad(), FlopCounterMode(display=False) as counter:
            policy.forward(obs_tensor, states, episode_starts, deterministic=True)
    finally:
        for hook in hooks:
            hook.remove()
    return int(counter.get_total_flops()) + lstm_flops[0]


def count_parameters(module: nn.Module) -> int:
    return int(sum(p.numel() for p in module.parameters() if p.requires_grad))


def parse_size(text: str) -> tuple[str, int]:
    """``name=value`` -> ``(name, value)`` for ``--sizes``."""
    name, sep, value = text.partition("=")
    allowed = sorted(sb3_multisoc.ARCHITECTURES["compact"])
    if not sep or name not in allowed or not value.isdigit() or int(value) < 1:
        raise argparse.ArgumentTypeError(f"--sizes entry {text!r} must be name=positive_int with name in {allowed}")
    return name, int(value)


def run_policy(key: str, args: argparse.Namespace, threads: tuple[int, int, int]) -> dict[str, Any]:
    alias, policy_kwargs, label = POLICIES[key]
    if alias == "MultiSocPolicy" and args.sizes:
        policy_kwargs = {**policy_kwargs, **dict(args.sizes)}
    env = sb3_multisoc.make_vec_env(
        args.env, n_copies=args.n_copies, seed=args.seed, num_cpus=args.num_cpus, backend=args.backend
    )
    try:
        model = RecurrentPPO(
            alias, env, policy_kwargs=policy_kwargs or None, seed=args.seed, device="cpu", verbose=0, **PPO_SETTINGS
        )
        result: dict[str, Any] = {"policy": key, "label": label, "num_envs": env.num_envs}
        result["backend"] = env.get_attr("backend")[0]
        result["parameters"] = count_parameters(model.policy)
        obs80 = {k: np.asarray(v) for k, v in env.reset().items()}
        obs1 = {k: v[:1] for k, v in obs80.items()}
        env.seed(args.seed)  # the probe reset above used the seed: give it back to learn()'s first reset
        result["flops_b1"] = forward_flops(model.policy, obs1)
        result["flops_per_sample_b80"] = forward_flops(model.policy, obs80) / env.num_envs
        th.set_num_threads(threads[0])  # latencies at the rollouts' thread count
        result["latency_b80_ms"] = predict_latency_ms(model.policy, obs80, args.latency_reps)
        result["latency_b1_ms"] = predict_latency_ms(model.policy, obs1, args.latency_reps)
        th.set_num_threads(threads[1])
        probe_before = machine_probe_gflops()
        result.update(measure_training(model, args.rollouts, args.warmup_rollouts, threads))
        result["probe_gflops"] = (probe_before, machine_probe_gflops())
    finally:
        env.close()
    return result


def _fmt(value: float, digits: int = 0) -> str:
    return "n/a" if value is None or value != value else f"{value:,.{digits}f}"


def print_table(results: list[dict[str, Any]], meta: dict[str, Any]) -> None:
    print(
        f"torch {meta['torch']} on {meta['machine']}: intra-op threads {meta['threads_requested']} (column thr), "
        f"{meta['torch_interop_threads']} inter-op; simulator worker processes (--num-cpus): {meta['num_cpus']}, "
        f"backend {meta['backend']}"
    )
    print(
        f"env {meta['env']} x {meta['n_copies']} copies = {meta['num_envs']} sub-envs; rollout "
        f"{meta['n_steps']} x {meta['num_envs']} = {meta['rollout_size']} agent-steps; batch {meta['batch_size']}, "
        f"{meta['n_epochs']} epochs; {meta['warmup_rollouts']} warm-up rollout(s) ({meta['warmup_epochs']}-epoch "
        f"update) then {meta['rollouts']} timed rollout(s)"
    )
    print(
        "load average (1/5/15 min) before: " + "/".join(f"{x:.2f}" for x in meta["load_average_before"])
        + ", after: " + "/".join(f"{x:.2f}" for x in meta["load_average_after"])
        + f"; whole run {meta['total_s']:.0f} s"
    )
    if meta["sizes"]:
        print("MultiSoc sizes overridden (--sizes): " + ", ".join(f"{k}={v}" for k, v in meta["sizes"].items()))
    header = (
        f"{'policy':<24}{'thr':>4}{'params':>11}{'MFLOP b1':>10}{'MFLOP/s b80':>12}{'b80 ms':>9}{'b1 ms':>8}"
        f"{'train a-s/s':>13}{'rollout a-s/s':>15}{'update s/roll':>15}{'cpu/wall':>9}{'probe':>10}  target"
    )
    print(header)
    print("-" * len(header))
    for r in results:
        target = TARGETS.get(r["policy"])
        if target is None:
            verdict = "-"
        else:
            verdict = f">= {target:,.0f} {'PASS' if r['agent_steps_per_s'] >= target else 'FAIL'}"
        print(
            f"{r['label']:<24}{r['threads']:>4}{r['parameters']:>11,}{r['flops_b1'] / 1e6:>10.2f}"
            f"{r['flops_per_sample_b80'] / 1e6:>12.2f}{r['latency_b80_ms']:>9.2f}"
            f"{r['latency_b1_ms']:>8.2f}{_fmt(r['agent_steps_per_s']):>13}{_fmt(r['rollout_agent_steps_per_s']):>15}"
            f"{_fmt(r['update_s_per_rollout'], 2):>15}{r['cpu_s'] / r['wall_s']:>9.2f}"
            f"{'/'.join(f'{x:.0f}' for x in r['probe_gflops']):>10}  {verdict}"
        )
    ratio = meta.get("flops_ratio_paper_over_compact")
    if ratio is not None:
        verdict = "PASS" if ratio >= FLOPS_RATIO_TARGET else "FAIL"
        ratio80 = meta["flops_ratio_paper_over_compact_b80"]
        print(f"FLOPs per batch-1 forward, paper / compact: {ratio:.1f}x (target >= {FLOPS_RATIO_TARGET:.0f}x) "
              f"{verdict}; per sample in a batch of 80: {ratio80:.1f}x")
    print(
        "train a-s/s: agent-steps/s of learn() end to end (rollouts + PPO updates); rollout a-s/s: collection "
        "only; update s/roll: one PPO update (5 epochs over a rollout); cpu/wall: process CPU time / wall time of "
        "the timed learn() (well below --threads: the process waited for the CPU, e.g. other load); probe: 1-thread "
        "GFLOP/s of a fixed matrix product before/after the timed learn() (machine_probe_gflops; lower: a slow "
        "window of a shared machine)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rollouts", type=int, default=2, help="timed rollouts (each followed by its update)")
    parser.add_argument("--warmup-rollouts", type=int, default=1, help="rollouts of the untimed warm-up learn")
    parser.add_argument(
        "--threads", type=parse_threads, nargs="+", default=[(1, 1, 0), (2, 2, 0), (1, 2, 0), (1, 1, 1)],
        help="torch intra-op thread counts to measure: N, or R/U for R while collecting and U during updates "
        "(sb3-multisoc train --rollout-threads R --num-threads U); a suffix +W adds W update worker processes "
        "(--update-workers W; MultiSoc only); default 1 2 1/2 1+1",
    )
    parser.add_argument(
        "--num-cpus", type=int, default=0, help="simulator worker processes (make_vec_env num_cpus; 0: in process)"
    )
    parser.add_argument("--policies", nargs="+", choices=list(POLICIES), default=list(POLICIES))
    parser.add_argument("--env", default="R5H20", help="MultiCrowdNav env id")
    parser.add_argument("--backend", choices=["batched", "supersuit"], default=None,
                        help="how the vec env steps its copies (default: batched, or supersuit with --num-cpus > 1)")
    parser.add_argument("--n-copies", type=int, default=16, help="simulator copies (num_envs = copies x robots)")
    parser.add_argument("--latency-reps", type=int, default=50, help="timed predict calls per latency figure")
    parser.add_argument(
        "--sizes", type=parse_size, nargs="+", default=[],
        help="MultiSoc sizes overriding both presets, e.g. --sizes node_size=32 gat_width=32",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print the results as JSON instead of a table")
    args = parser.parse_args(argv)
    if args.rollouts < 1 or args.warmup_rollouts < 0 or args.latency_reps < 1:
        parser.error("--rollouts and --latency-reps must be >= 1, --warmup-rollouts >= 0")
    if args.num_cpus < 0:
        parser.error(f"--num-cpus={args.num_cpus} must be >= 0")

    load_before = os.getloadavg()
    start = time.perf_counter()
    results = []
    for threads in args.threads:
        for key in args.policies:
            if threads[2] and POLICIES[key][0] != "MultiSocPolicy":
                continue  # update workers serve the graph policies only
            th.set_num_threads(threads[1])
            results.append({**run_policy(key, args, threads), "threads": threads_label(threads)})
    num_envs = results[0]["num_envs"]
    meta: dict[str, Any] = {
        "torch": th.__version__,
        "machine": f"{platform.machine()} ({platform.processor() or platform.system()})",
        "threads_requested": [threads_label(t) for t in args.threads],
        "num_cpus": args.num_cpus,
        "backend": results[0]["backend"],
        "sizes": dict(args.sizes),
        "torch_interop_threads": th.get_num_interop_threads(),
        "env": args.env,
        "n_copies": args.n_copies,
        "num_envs": num_envs,
        "rollout_size": PPO_SETTINGS["n_steps"] * num_envs,
        "rollouts": args.rollouts,
        "warmup_rollouts": args.warmup_rollouts,
        "warmup_epochs": WARMUP_EPOCHS,
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "total_s": time.perf_counter() - start,
        **PPO_SETTINGS,
    }
    by_key = {r["policy"]: r for r in results if r["threads"] == results[0]["threads"]}
    if "compact" in by_key and "paper" in by_key:
        meta["flops_ratio_paper_over_compact"] = by_key["paper"]["flops_b1"] / by_key["compact"]["flops_b1"]
        meta["flops_ratio_paper_over_compact_b80"] = (
            by_key["paper"]["flops_per_sample_b80"] / by_key["compact"]["flops_per_sample_b80"]
        )
    for r in results:
        if r["policy"] in TARGETS:
            r["target_agent_steps_per_s"] = TARGETS[r["policy"]]
            r["meets_target"] = r["agent_steps_per_s"] >= TARGETS[r["policy"]]
    if args.json:
        print(json.dumps({"meta": meta, "results": results}, indent=2))
    else:
        print_table(results, meta)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
