"""Data-parallel PPO updates: worker processes evaluate part of every minibatch, forward and backward.

A compact MultiSoc minibatch is thousands of small tensor operations; a second torch intra-op thread barely
speeds them up (each operation is too small to split well), a second process does better: on this 2-core
machine two 1-thread processes each run at 0.7-0.85x of one alone. :class:`UpdateWorkers` lets
RecurrentPPO's own ``train()`` use them without forking it:

- the policy's parameters and buffers are moved to shared memory (``share_memory_()``, in place: the
  optimizer keeps its references) and every worker builds the same policy on that memory, so an
  ``optimizer.step()`` in the trainer is seen by the workers at once;
- :meth:`RecurrentGraphPolicy.evaluate_actions <sb3_multisoc.policies.RecurrentGraphPolicy.evaluate_actions>`
  splits the minibatch by whole sequences into parts of equal estimated cost (:func:`balanced_bounds`:
  real samples, plus a little for each sequence step). The workers get the last parts through preallocated
  shared-memory arrays and compute their outputs while the trainer computes its own part;
- the workers' values, log-probabilities and entropies enter the trainer's graph through an autograd
  Function. Its backward hands the output gradients back to the workers, which run their backward while
  the trainer runs its own. At the end of ``loss.backward()`` (an autograd engine callback, as
  ``DistributedDataParallel`` uses) their parameter gradients are added to the trainer's ``.grad``;
  RecurrentPPO then clips and steps as usual.

The result is the serial update up to float rounding (tested: values, log-probabilities and every parameter
gradient against the one-process computation). Gumbel noise is drawn in each process from a seed the trainer
draws from its torch generator, so a seeded run is reproducible (but not equal to a run without workers).
Part of each call's cost does not shrink with its share of the batch (the GRU's 50 sequential steps, one
pass per node-count bucket), so the update gains about 1.1-1.4x, not 2x. Attach with
:class:`ParallelUpdateCallback` (``sb3-multisoc train --update-workers K``).
"""

from __future__ import annotations

import atexit
import signal
import traceback
import weakref
from typing import Any

import torch as th
import torch.multiprocessing as mp
from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["ParallelUpdateCallback", "UpdateWorkers", "attached_workers", "balanced_bounds", "sequence_costs"]

#: policy -> started workers, attached or not, reused by the next ``learn`` on the same policy
_STARTED: weakref.WeakKeyDictionary[th.nn.Module, UpdateWorkers] = weakref.WeakKeyDictionary()

#: minibatches with fewer sequences than this per process are evaluated by the trainer alone
MIN_SEQUENCES_PER_PROCESS = 2

#: shared arrays of a worker's outputs and of their gradients, in the order evaluate_actions returns them
OUTPUT_NAMES = ("out/values", "out/log_prob", "out/entropy")
GRAD_NAMES = ("grad/values", "grad/log_prob", "grad/entropy")


#: cost of one sequence step in the RNN and heads relative to a real sample's forward and backward: RecurrentPPO
#: pads every sequence of a minibatch to the longest one, and the RNN and heads run on every step, padding
#: included, while the graph layers skip the padding (about a tenth, in compact MultiSoc updates)
SEQUENCE_STEP_COST = 0.1


def sequence_costs(node_mask: th.Tensor, n_seq: int) -> th.Tensor:
    """Estimated forward and backward cost of each sequence of a minibatch, in units of one real sample.

    :param node_mask: (n_seq * T, N) node masks, sequence-major; RecurrentPPO's padding has no filled slot
    :param n_seq: number of sequences
    :return: (n_seq,) real samples plus :data:`SEQUENCE_STEP_COST` per step, padded or not
    """
    live = (node_mask.reshape(n_seq, -1, node_mask.shape[-1]) > 0).any(dim=-1)  # (n_seq, T)
    return live.sum(dim=1).to(th.float64) + SEQUENCE_STEP_COST * live.shape[1]


def balanced_bounds(costs: th.Tensor, n_parts: int, min_per_part: int = 1) -> list[int]:
    """Boundaries cutting consecutive items into ``n_parts`` parts of about equal total cost.

    Sequences differ in length (episodes end inside a rollout), so equal numbers of sequences can differ in
    work by half; the process with the smaller part would then wait for the other.

    :param costs: (n,) non-negative cost of each item, in order
    :param n_parts: number of parts
    :param min_per_part: fewest items in a part (``n >= n_parts * min_per_part`` is required)
    :return: ``n_parts + 1`` increasing boundaries, from 0 to ``n``: part ``p`` is ``bounds[p]:bounds[p + 1]``
    """
    n_items = costs.shape[0]
    if n_parts < 1 or min_per_part < 1 or n_items < n_parts * min_per_part:
        raise ValueError(f"cannot cut {n_items} items into n_parts={n_parts} of at least {min_per_part}")
    cumulative = th.cumsum(costs.to(th.float64), 0)
    total = float(cumulative[-1])
    bounds = [0]
    for part in range(1, n_parts):
        target = total * part / n_parts
        # the item at which the running cost reaches the target goes to the side that leaves the smaller error;
        # then every part keeps its minimum
        cut = int(th.searchsorted(cumulative, target).item())
        before = float(cumulative[cut - 1]) if cut > 0 else 0.0
        if cut < n_items and abs(float(cumulative[cut]) - target) < abs(before - target):
            cut += 1
        cut = min(max(cut, bounds[-1] + min_per_part), n_items - (n_parts - part) * min_per_part)
        bounds.append(cut)
    bounds.append(n_items)
    return bounds


def attached_workers(policy: th.nn.Module) -> UpdateWorkers | None:
    """The :class:`UpdateWorkers` serving ``policy``'s gradient-enabled ``evaluate_actions``, if any (the
    policy's ``update_workers``)."""
    return getattr(policy, "update_workers", None)


def _constant_schedule(_: float) -> float:
    return 0.0


def _shared_tensors(policy: th.nn.Module) -> dict[str, th.Tensor]:
    """Parameters and buffers of ``policy`` by qualified name (the same order in every process)."""
    tensors = {name: p.data for name, p in policy.named_parameters()}
    tensors.update(dict(policy.named_buffers()))
    return tensors


def _adopt_shared(policy: th.nn.Module, shared: dict[str, th.Tensor]) -> None:
    """Make ``policy``'s parameters and buffers use the trainer's shared-memory tensors."""
    for name, param in policy.named_parameters():
        param.data = shared[name]
    for module_name, module in policy.named_modules():
        prefix = f"{module_name}." if module_name else ""
        for name in list(module._buffers):
            if module._buffers[name] is not None:
                module._buffers[name] = shared[prefix + name]


class _SharedArrays:
    """Named shared-memory arrays that grow on demand; a message carries a new array only when it is new.

    Both sides keep the arrays by name; :meth:`put` writes a tensor into the trainer's array (growing it if
    needed) and returns the entry a worker passes to :meth:`view`.
    """

    def __init__(self) -> None:
        self.arrays: dict[str, th.Tensor] = {}

    def put(self, name: str, tensor: th.Tensor) -> tuple[tuple[int, ...], th.Tensor | None]:
        """Copy ``tensor`` into the array ``name``; the entry to pass to :meth:`view`."""
        entry = self.reserve(name, tuple(tensor.shape), tensor.dtype)
        self.arrays[name][: tensor.shape[0]].copy_(tensor)
        return entry

    def reserve(self, name: str, shape: tuple[int, ...], dtype: th.dtype) -> tuple[tuple[int, ...], th.Tensor | None]:
        """Room for ``shape`` in the array ``name`` (grown, as a new array, if needed); the entry for :meth:`view`."""
        array = self.arrays.get(name)
        fresh = None
        if array is None or array.dtype != dtype or tuple(array.shape[1:]) != shape[1:] or array.shape[0] < shape[0]:
            capacity = max(shape[0], 2 * array.shape[0] if array is not None else shape[0])
            array = th.zeros((capacity, *shape[1:]), dtype=dtype).share_memory_()
            self.arrays[name] = array
            fresh = array
        return shape, fresh

    def view(self, name: str, entry: tuple[tuple[int, ...], th.Tensor | None]) -> th.Tensor:
        shape, fresh = entry
        if fresh is not None:
            self.arrays[name] = fresh
        return self.arrays[name][: shape[0]]


def _worker_main(conn: Any, policy_class: type, constructor: dict[str, Any], shared: dict[str, th.Tensor],
                 grads: th.Tensor) -> None:
    """Worker loop: ``("forward", ...)`` evaluates a part of a minibatch, ``("backward", ...)`` its gradient."""
    # Ctrl-C and a scheduler's SIGTERM to the process group are the trainer's to handle (it saves
    # interrupted.zip, which a dead worker must not pre-empt); it stops us, and EOF on the pipe ends us if it dies
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    th.set_num_threads(1)
    try:
        policy = policy_class(**constructor)
        _adopt_shared(policy, shared)
        params = list(policy.parameters())
        grad_views = _flat_views(grads, params)
    except Exception:  # the trainer reports it
        conn.send(("error", traceback.format_exc()))
        return
    conn.send(("ready", None))
    arrays = _SharedArrays()
    outputs: tuple[th.Tensor, ...] = ()
    while True:
        try:
            message = conn.recv()
        except EOFError:
            return
        if message is None:
            return
        try:
            kind, payload = message
            if kind == "forward":
                entries, seed, stochastic, training = payload
                inputs = {name: arrays.view(name, entry) for name, entry in entries.items()}
                for param in params:
                    param.grad = None
                policy.set_training_mode(training)
                if stochastic is not None:
                    policy.features_extractor.stochastic_edges = stochastic
                th.manual_seed(seed)
                obs = {key[4:]: value for key, value in inputs.items() if key.startswith("obs/")}
                with th.enable_grad():
                    values, log_prob, entropy = policy._evaluate_actions_serial(
                        obs, inputs["actions"], (inputs["h"].transpose(0, 1), inputs["c"].transpose(0, 1)),
                        inputs["episode_starts"],
                    )
                # some distributions have no entropy; the trainer's policy is the same class and knows it too
                outputs = (values, log_prob) if entropy is None else (values, log_prob, entropy)
                for name, output in zip(OUTPUT_NAMES, outputs, strict=False):
                    inputs[name].copy_(output.detach())
                conn.send(("ok", None))
            elif kind == "backward":
                grad_outputs = [arrays.view(name, entry) for name, entry in payload]
                th.autograd.backward(list(outputs), grad_outputs)
                for view, param in zip(grad_views, params, strict=True):
                    if param.grad is None:
                        view.zero_()
                    else:
                        view.copy_(param.grad)
                outputs = ()
                conn.send(("ok", None))
            else:
                raise ValueError(f"unknown message {kind!r}")
        except Exception:
            conn.send(("error", traceback.format_exc()))


def _flat_views(flat: th.Tensor, params: list[th.Tensor]) -> list[th.Tensor]:
    """Views of ``flat`` shaped like each of ``params``, back to back."""
    views, offset = [], 0
    for param in params:
        views.append(flat[offset : offset + param.numel()].view_as(param))
        offset += param.numel()
    return views


class _RemoteOutputs(th.autograd.Function):
    """The workers' outputs as a node of the trainer's graph; its backward starts theirs."""

    @staticmethod
    def forward(ctx: Any, anchor: th.Tensor, workers: UpdateWorkers, *outputs: th.Tensor) -> tuple[th.Tensor, ...]:
        ctx.workers = workers
        ctx.generation = workers._generation
        return tuple(output.clone() for output in outputs)

    @staticmethod
    def backward(ctx: Any, *grad_outputs: th.Tensor) -> tuple[None, ...]:
        if ctx.generation != ctx.workers._generation:
            # the workers keep the graph of their latest forward only
            raise RuntimeError(
                "with update workers only the latest evaluate_actions call can be backpropagated; this one was "
                "followed by another"
            )
        ctx.workers._start_backward(grad_outputs)
        # runs when the whole backward pass is done, before RecurrentPPO clips and steps
        th.autograd.Variable._execution_engine.queue_callback(ctx.workers._finish_backward)
        return (None, None, *([None] * len(grad_outputs)))


class UpdateWorkers:
    """Worker processes that evaluate a share of each gradient-enabled ``evaluate_actions`` call.

    Prefer :class:`ParallelUpdateCallback`, which starts, attaches and detaches them around ``learn``.

    :param policy: a :class:`~sb3_multisoc.policies.RecurrentGraphPolicy` (its parameters and buffers are
        moved to shared memory, in place)
    :param n_workers: worker processes; the trainer evaluates one share itself, so a minibatch is split
        ``n_workers + 1`` ways by sequences
    """

    def __init__(self, policy: th.nn.Module, n_workers: int = 1) -> None:
        from .multisoc import RecurrentGraphPolicy

        if not isinstance(policy, RecurrentGraphPolicy):
            raise ValueError(
                f"policy={type(policy).__name__} is not supported by UpdateWorkers; it needs a "
                "RecurrentGraphPolicy (MultiSocPolicy or AttnGraphPolicy)"
            )
        if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
            raise ValueError(f"n_workers={n_workers!r} must be an integer >= 1")
        if any(p.device.type != "cpu" for p in policy.parameters()):
            raise ValueError("UpdateWorkers runs CPU policies only (device='cpu')")
        self.n_workers = n_workers
        self._policy_ref = weakref.ref(policy)
        policy.share_memory()
        shared = _shared_tensors(policy)
        self._pointers = {name: t.data_ptr() for name, t in shared.items()}
        params = list(policy.parameters())
        constructor = dict(policy._get_constructor_parameters())
        constructor["lr_schedule"] = _constant_schedule
        # fork where there is one: no re-import of the user's __main__ (spawn needs an ``if __name__`` guard),
        # and a start in milliseconds. The child runs only 1-thread torch code (as DataLoader workers do).
        context = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        self._connections, self._processes, self._arrays, self._grads = [], [], [], []
        for _ in range(n_workers):
            grads = th.zeros(sum(p.numel() for p in params)).share_memory_()
            parent, child = context.Pipe()
            process = context.Process(
                target=_worker_main, args=(child, type(policy), constructor, shared, grads), daemon=True
            )
            process.start()
            child.close()
            self._connections.append(parent)
            self._processes.append(process)
            self._arrays.append(_SharedArrays())
            self._grads.append(_flat_views(grads, params))
        for connection in self._connections:
            self._receive(connection)
        self._generation = 0  # counts the forwards the workers ran; they keep only the latest one's graph
        self._finalizer = weakref.finalize(self, _close, self._connections, self._processes)
        # at exit, stop them before multiprocessing's own exit hook (registered earlier, so run later) would
        # SIGTERM and join them: they ignore SIGTERM
        atexit.register(self._finalizer)

    # ------------------------------------------------------------------ lifecycle
    @property
    def alive(self) -> bool:
        return all(process.is_alive() for process in self._processes)

    def serves(self, policy: th.nn.Module) -> bool:
        """Whether these workers still share ``policy``'s current parameter and buffer memory."""
        if self._policy_ref() is not policy or not self.alive:
            return False
        current = _shared_tensors(policy)
        return current.keys() == self._pointers.keys() and all(
            t.data_ptr() == self._pointers[name] for name, t in current.items()
        )

    def close(self) -> None:
        """Stop the worker processes."""
        self._finalizer()

    # ------------------------------------------------------------------ evaluation
    @staticmethod
    def _send(connection: Any, message: Any) -> None:
        try:
            connection.send(message)
        except (BrokenPipeError, ConnectionResetError):
            raise RuntimeError("an update worker process died; see its output above") from None

    def _receive(self, connection: Any) -> Any:
        try:
            status, payload = connection.recv()
        except EOFError:
            raise RuntimeError("an update worker process died; see its output above") from None
        if status == "error":
            raise RuntimeError(f"an update worker failed:\n{payload}")
        return payload

    def evaluate_actions(
        self, policy: th.nn.Module, obs: dict[str, th.Tensor], actions: th.Tensor,
        lstm_states: Any, episode_starts: th.Tensor,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        """``policy.evaluate_actions`` with the last sequences of the minibatch evaluated by the workers.

        :param policy: the policy these workers serve
        :param obs: (n_seq * T, ...) observation tensors, sequence-major (RecurrentPPO's minibatch layout)
        :param actions: (n_seq * T, action_dim)
        :param lstm_states: :class:`~sb3_contrib.common.recurrent.type_aliases.RNNStates` or ``(h, c)``, each
            (1, n_seq, hidden)
        :param episode_starts: (n_seq * T,)
        :return: values (n_seq * T, 1), log-probabilities and entropies (n_seq * T,)
        """
        states = lstm_states.pi if hasattr(lstm_states, "pi") else lstm_states
        n_seq = states[0].shape[1]
        n_samples = actions.shape[0]
        n_parts = self.n_workers + 1
        if n_seq < n_parts * MIN_SEQUENCES_PER_PROCESS or n_samples % n_seq:
            return policy._evaluate_actions_serial(obs, actions, states, episode_starts)
        length = n_samples // n_seq
        # the trainer takes the first part, worker w the (w + 1)-th; parts of equal estimated cost
        bounds = balanced_bounds(sequence_costs(obs["node_mask"], n_seq), n_parts, MIN_SEQUENCES_PER_PROCESS)
        stochastic = getattr(policy.features_extractor, "stochastic_edges", None)  # MultiSoc's edge sampling
        for w, connection in enumerate(self._connections):
            first, last = bounds[w + 1], bounds[w + 2]
            rows = slice(first * length, last * length)
            arrays = self._arrays[w]
            entries = {f"obs/{key}": arrays.put(f"obs/{key}", value[rows]) for key, value in obs.items()}
            entries["actions"] = arrays.put("actions", actions[rows])
            entries["h"] = arrays.put("h", states[0][:, first:last].transpose(0, 1))
            entries["c"] = arrays.put("c", states[1][:, first:last].transpose(0, 1))
            entries["episode_starts"] = arrays.put("episode_starts", episode_starts[rows])
            n_rows = (last - first) * length
            for name, shape in zip(OUTPUT_NAMES, ((n_rows, 1), (n_rows,), (n_rows,)), strict=True):
                entries[name] = arrays.reserve(name, shape, actions.dtype)
            seed = int(th.randint(0, 2**62, (1,)).item())
            self._send(connection, ("forward", (entries, seed, stochastic, policy.training)))
        local = slice(0, bounds[1] * length)
        values, log_prob, entropy = policy._evaluate_actions_serial(
            {key: value[local] for key, value in obs.items()}, actions[local],
            (states[0][:, : bounds[1]], states[1][:, : bounds[1]]), episode_starts[local],
        )
        has_entropy = entropy is not None
        names = OUTPUT_NAMES if has_entropy else OUTPUT_NAMES[:2]
        remote: list[tuple[th.Tensor, ...]] = []
        for w, connection in enumerate(self._connections):
            self._receive(connection)
            n_rows = (bounds[w + 2] - bounds[w + 1]) * length
            remote.append(tuple(self._arrays[w].arrays[name][:n_rows] for name in names))
        self._generation += 1
        # any parameter that requires grad anchors the Function in the graph
        anchor = next(p for p in policy.parameters() if p.requires_grad)
        joined = _RemoteOutputs.apply(anchor, self, *[t for part in remote for t in part])
        per_part = len(names)
        parts = [joined[i * per_part : (i + 1) * per_part] for i in range(self.n_workers)]
        values = th.cat([values, *(part[0] for part in parts)])
        log_prob = th.cat([log_prob, *(part[1] for part in parts)])
        entropy = th.cat([entropy, *(part[2] for part in parts)]) if has_entropy else None
        return values, log_prob, entropy

    def _start_backward(self, grad_outputs: tuple[th.Tensor, ...]) -> None:
        per_part = len(grad_outputs) // self.n_workers  # 2 or 3 outputs per worker (entropy or not)
        names = GRAD_NAMES[:per_part]
        for w, connection in enumerate(self._connections):
            grads = grad_outputs[w * per_part : (w + 1) * per_part]
            arrays = self._arrays[w]
            payload = [(name, arrays.put(name, grad.contiguous())) for name, grad in zip(names, grads, strict=True)]
            self._send(connection, ("backward", payload))

    def _finish_backward(self) -> None:
        policy = self._policy_ref()
        for w, connection in enumerate(self._connections):
            self._receive(connection)
            for param, grad in zip(policy.parameters(), self._grads[w], strict=True):
                if param.grad is None:
                    param.grad = grad.clone()
                else:
                    param.grad.add_(grad)


def _close(connections: list[Any], processes: list[Any]) -> None:
    for connection in connections:
        try:
            connection.send(None)
        except (BrokenPipeError, OSError):
            pass
    for process in processes:
        process.join(timeout=5)
        if process.is_alive():
            process.kill()  # it ignores SIGTERM


class ParallelUpdateCallback(BaseCallback):
    """Evaluate each PPO minibatch in ``n_workers + 1`` processes (:class:`UpdateWorkers`) during ``learn``.

    The workers start at the first ``learn`` (a few seconds: each imports torch and builds the policy), stay
    alive for later ``learn`` calls on the same policy, and stop when the policy is garbage-collected or the
    program exits. They use one torch thread each; give the trainer one too (``th.set_num_threads(1)``,
    ``sb3-multisoc train --num-threads 1``): on 2 cores, one worker and a 1-thread trainer is the fast setting.

    :param n_workers: worker processes (>= 1)
    :param verbose: verbosity
    """

    def __init__(self, n_workers: int = 1, verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
            raise ValueError(f"n_workers={n_workers!r} must be an integer >= 1")
        self.n_workers = n_workers

    def _init_callback(self) -> None:
        policy = self.model.policy
        workers = _STARTED.get(policy)
        if workers is None or workers.n_workers != self.n_workers or not workers.serves(policy):
            if workers is not None:
                workers.close()
            workers = UpdateWorkers(policy, self.n_workers)
            _STARTED[policy] = workers
        policy.update_workers = workers

    def _on_training_end(self) -> None:
        self.model.policy.update_workers = None

    def _on_step(self) -> bool:
        return True
