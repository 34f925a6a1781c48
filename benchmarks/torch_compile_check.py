"""Does ``torch.compile`` speed up the compact MultiSoc PPO update on the CPU? Eager against compiled, one process.

Builds the benchmark's RecurrentPPO (``train_throughput.py``'s settings: R5H20, 16 copies, compact preset), collects
one rollout and takes one PPO minibatch of it. It then times the forward and backward of three pieces, each
eager and compiled with ``torch.compile(dynamic=True)`` (the node counts of the size buckets and the sequence
counts of the minibatches change from call to call):

* ``node_mlp``: the extractor's node MLP on the minibatch's node rows (about 10,000 x 14 inputs);
* ``heads``: the actor and critic MLPs and their linear outputs on the minibatch's GRU outputs;
* ``evaluate_actions``: the whole ``_evaluate_actions_serial`` (extractor, GRU, heads, log-probabilities). Its
  numba kernels are autograd Functions that dynamo does not trace: the graph breaks around them.

For each it prints the compile time (the first call) and the median ms of a forward plus backward over
``--reps`` calls, alternating eager and compiled rounds, and the ratio. ``--pieces`` picks the pieces.

Usage::

    python benchmarks/torch_compile_check.py [--reps 30] [--rounds 3] [--threads 1]
        [--pieces node_mlp heads evaluate_actions]
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch as th
from sb3_contrib import RecurrentPPO

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train_throughput  # noqa: E402  (the benchmark's PPO settings and callbacks)

PIECES = ("node_mlp", "heads", "evaluate_actions")


def _minibatch(seed: int):
    model = train_throughput.trained_compact_model(seed=seed)
    return model, next(iter(model.rollout_buffer.get(model.batch_size)))


def _pieces(model: RecurrentPPO, data) -> dict[str, tuple[Callable[..., th.Tensor], tuple]]:
    """Each piece as (function of tensors, its inputs)."""
    policy = model.policy
    extractor = policy.features_extractor
    nodes = data.observations["nodes"]
    rows = nodes[data.observations["node_mask"] > 0]  # the real node rows
    with th.no_grad():
        latent, _ = policy._latents(data.observations, data.lstm_states, data.episode_starts)

    def heads(latent: th.Tensor) -> th.Tensor:
        pi = policy.action_net(policy.mlp_extractor.forward_actor(latent))
        return pi.sum() + policy.value_net(policy.mlp_extractor.forward_critic(latent)).sum()

    def evaluate(observations, actions, states, episode_starts) -> th.Tensor:
        values, log_prob, entropy = policy._evaluate_actions_serial(observations, actions, states, episode_starts)
        return values.sum() + log_prob.sum() + entropy.sum()

    return {
        "node_mlp": (lambda x: extractor.node_mlp(x).sum(), (rows,)),
        "heads": (heads, (latent.detach().requires_grad_(False),)),
        "evaluate_actions": (evaluate, (data.observations, data.actions, data.lstm_states, data.episode_starts)),
    }


def _time(fn: Callable[..., th.Tensor], args: tuple, reps: int) -> float:
    """Median ms of ``fn(*args).backward()``."""
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn(*args).backward()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=30, help="timed calls per round")
    parser.add_argument("--rounds", type=int, default=3, help="alternating eager/compiled rounds")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--pieces", nargs="+", choices=PIECES, default=list(PIECES))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    th.set_num_threads(args.threads)
    th._logging.set_logs(dynamo=logging.ERROR)  # each graph break (at the size buckets' int()) is a warning
    model, data = _minibatch(args.seed)
    pieces = _pieces(model, data)
    print(f"torch {th.__version__}, {args.threads} thread(s); median ms of forward + backward over {args.reps} calls")
    print(f"{'piece':18s} {'compile s':>10s} {'eager ms':>10s} {'compiled ms':>12s} {'compiled/eager':>15s}")
    for name in args.pieces:
        fn, inputs = pieces[name]
        compiled = th.compile(fn, dynamic=True)
        start = time.perf_counter()
        compiled(*inputs).backward()
        compile_s = time.perf_counter() - start
        eager, fast = [], []
        for _ in range(args.rounds):
            eager.append(_time(fn, inputs, args.reps))
            fast.append(_time(compiled, inputs, args.reps))
        e, c = statistics.median(eager), statistics.median(fast)
        print(f"{name:18s} {compile_s:10.1f} {e:10.2f} {c:12.2f} {c / e:15.2f}")
        model.policy.optimizer.zero_grad()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
