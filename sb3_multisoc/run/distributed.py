"""Where the cells of a grid run: one after the other in this process (``local``) or as tasks on a Ray cluster.

A *cell* is one unit of work of ``sb3-multisoc grid`` (training a model, or evaluating one model on one test
condition). :func:`run_cells` runs a list of them on either backend and hands each :class:`CellOutcome` to a
callback as soon as that cell is done, so that the caller can write a partial table. Both backends follow the
same rules:

* a cell that raises is reported (which cell, which error) and run once more; a cell that fails twice is
  recorded as failed and the other cells go on;
* a cell runs only after the cells named in its ``after`` finished, and receives their results;
* a cell whose prerequisite failed is not run (it is recorded as failed, with the reason).

Ray is optional (``pip install 'sb3-multisoc[ray]'``) and only imported for ``backend="ray"``.
"""

from __future__ import annotations

import copy
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

#: the backends of :func:`run_cells`
BACKENDS = ("local", "ray")
#: runs of a cell before it counts as failed: a failing cell is retried once
MAX_ATTEMPTS = 2


@dataclass(frozen=True)
class Cell:
    """One unit of work.

    :param name: unique name, used in reports (e.g. ``evaluate 'goal' on 'R1H20'``)
    :param fn: called as ``fn(args, *results of the cells in after)``; a module-level function of an installed
        package, so that Ray workers can import it
    :param args: plain picklable arguments (paths, numbers, dicts); each run gets its own copy
    :param num_cpus: CPU cores the cell keeps busy; the Ray backend reserves that many for its task
    :param after: names of earlier cells whose results this one needs; it starts once they are done
    """

    name: str
    fn: Callable[..., Any]
    args: Mapping[str, Any] = field(default_factory=dict)
    num_cpus: int = 1
    after: tuple[str, ...] = ()


@dataclass
class CellOutcome:
    """What became of a cell.

    :param cell: the cell
    :param result: what ``cell.fn`` returned (None if it failed)
    :param error: ``"<ExceptionType>: <message>"`` of its last failure, or why it was not run; None on success
    :param attempts: runs (0 for a cell that was not run because a prerequisite failed)
    """

    cell: Cell
    result: Any = None
    error: str | None = None
    attempts: int = 0

    @property
    def ok(self) -> bool:
        """Whether the cell succeeded."""
        return self.error is None


def _print_report(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def check_backend(backend: str, address: str | None = None) -> None:
    """Raise a ``ValueError`` naming the parameter, its value and what is allowed for a bad backend choice.

    :param backend: ``"local"`` or ``"ray"``
    :param address: Ray cluster address (``HOST:PORT``); only for ``backend="ray"``
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is not a backend; allowed: {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ValueError(f"address={address!r} is for backend='ray' only (it is the Ray cluster to join); "
                         f"with backend={backend!r} leave it out")
    if address is not None and (not isinstance(address, str) or not address.strip()):
        raise ValueError(f"address={address!r} must be a Ray cluster address such as 'HOST:PORT' or 'auto'")


def _check_cells(cells: Sequence[Cell]) -> None:
    seen: set[str] = set()
    for cell in cells:
        if cell.name in seen:
            raise ValueError(f"cell name {cell.name!r} is used twice; cell names must be unique")
        if isinstance(cell.num_cpus, bool) or not isinstance(cell.num_cpus, int) or cell.num_cpus < 1:
            raise ValueError(f"cell {cell.name!r}: num_cpus={cell.num_cpus!r} must be an integer >= 1")
        missing = [name for name in cell.after if name not in seen]
        if missing:
            # requiring prerequisites to come first rules out cycles and gives the local backend its order
            raise ValueError(f"cell {cell.name!r}: after={list(cell.after)} names {missing}, which are not "
                             "earlier cells")
        seen.add(cell.name)


def _describe(error: BaseException) -> str:
    """``Type: message`` of the cell's own exception (Ray wraps it in a ``RayTaskError`` with a traceback)."""
    cause = getattr(error, "cause", None)
    if isinstance(cause, BaseException):
        error = cause
    text = " ".join(str(error).split())  # one line, for the report and the summary
    if len(text) > 500:
        text = text[:500] + " ..."
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def run_cells(
    cells: Sequence[Cell],
    backend: str = "local",
    address: str | None = None,
    on_result: Callable[[CellOutcome], None] | None = None,
    report: Callable[[str], None] | None = None,
) -> dict[str, CellOutcome]:
    """Run every cell and return the outcomes by cell name (in the order of ``cells``).

    :param cells: the cells; a cell's ``after`` must name earlier cells
    :param backend: ``"local"``: one after the other in this process, in the given order; ``"ray"``: each cell
        a Ray task that reserves ``cell.num_cpus`` CPUs, as many at once as the cluster has room for
    :param address: the Ray cluster to join (``HOST:PORT``, ``auto``); None: the ``RAY_ADDRESS`` environment
        variable, else a Ray instance started on this machine. An existing ``ray.init()`` connection is used
        as it is. Only for ``backend="ray"``
    :param on_result: called on this process with each outcome as soon as the cell is done (failed, too)
    :param report: where failure reports go (default: a line on stderr)
    :return: the outcome of every cell
    """
    check_backend(backend, address)
    _check_cells(cells)
    report = report or _print_report
    if backend == "local":
        outcomes = _run_local(cells, on_result, report)
    else:
        outcomes = _run_ray(cells, address, on_result, report)
    return {cell.name: outcomes[cell.name] for cell in cells}


def _failure_message(cell: Cell, attempt: int, error: str) -> str:
    then = "retrying" if attempt < MAX_ATTEMPTS else "giving up"
    return f"cell {cell.name} failed (attempt {attempt} of {MAX_ATTEMPTS}): {error}; {then}"


def _blocked(cell: Cell, outcomes: Mapping[str, CellOutcome]) -> CellOutcome | None:
    """The outcome of a cell that cannot run because a prerequisite failed, else None."""
    failed = [name for name in cell.after if name in outcomes and not outcomes[name].ok]
    if not failed:
        return None
    return CellOutcome(cell, error=f"not run: {failed[0]} failed")


def _run_local(cells: Sequence[Cell], on_result: Callable[[CellOutcome], None] | None,
               report: Callable[[str], None]) -> dict[str, CellOutcome]:
    outcomes: dict[str, CellOutcome] = {}
    for cell in cells:
        outcome = _blocked(cell, outcomes)
        if outcome is None:
            inputs = [outcomes[name].result for name in cell.after]
            for attempt in range(1, MAX_ATTEMPTS + 1):
                try:
                    # a fresh copy per run, as a Ray task gets: a retry never sees what a failed run changed
                    result = cell.fn(copy.deepcopy(dict(cell.args)), *inputs)
                except Exception as error:  # noqa: BLE001 - any failure of a cell is reported, and retried once
                    message = _describe(error)
                    report(_failure_message(cell, attempt, message))
                    outcome = CellOutcome(cell, error=message, attempts=attempt)
                else:
                    outcome = CellOutcome(cell, result=result, attempts=attempt)
                    break
        outcomes[cell.name] = outcome
        if on_result is not None:
            on_result(outcome)
    return outcomes


def import_ray() -> Any:
    """The ``ray`` module, or a ``ValueError`` that says how to install it."""
    try:
        import ray
    except ImportError as error:
        raise ValueError("backend='ray' needs Ray, which is not installed: pip install 'sb3-multisoc[ray]'") from error
    return ray


def connect_ray(address: str | None = None) -> bool:
    """Join the Ray cluster at ``address`` (or start one here, see :func:`run_cells`) unless connected already.

    :return: whether this call connected (the caller then calls ``ray.shutdown()`` when done)
    :raises ValueError: when Ray cannot connect (no cluster at the address, a missing authentication token, ...),
        in one line with Ray's own explanation
    """
    ray = import_ray()
    if ray.is_initialized():
        return False
    try:
        ray.init(address=address)
    except Exception as error:  # noqa: BLE001 - ConnectionError, AuthenticationError, RuntimeError, ...
        where = f"the Ray cluster at address={address!r}" if address else "Ray (no --address: $RAY_ADDRESS or here)"
        message = " ".join(str(error).split()) or type(error).__name__
        raise ValueError(f"could not connect to {where}: {type(error).__name__}: {message}") from None
    return True


def _largest_node_cpus(ray: Any) -> float:
    return max((float(node["Resources"].get("CPU", 0)) for node in ray.nodes() if node.get("Alive")), default=0.0)


def _run_ray(cells: Sequence[Cell], address: str | None, on_result: Callable[[CellOutcome], None] | None,
             report: Callable[[str], None]) -> dict[str, CellOutcome]:
    ray = import_ray()
    started_here = connect_ray(address)
    pending: dict[Any, tuple[Cell, int]] = {}  # ObjectRef -> (cell, attempt)
    try:
        largest = _largest_node_cpus(ray)
        for cell in cells:
            # Ray would queue such a task forever, waiting for a node that never comes
            if cell.num_cpus > largest:
                raise ValueError(f"cell {cell.name} needs num_cpus={cell.num_cpus}, but the largest node of the "
                                 f"Ray cluster has {largest:g} CPUs; ask for fewer (e.g. a lower --n-workers) "
                                 "or add a bigger node")
        remote_fns: dict[Any, Any] = {}
        refs: dict[str, Any] = {}  # name -> ObjectRef of the successful run, passed on to the cells after it
        outcomes: dict[str, CellOutcome] = {}
        waiting = list(cells)

        def submit(cell: Cell, attempt: int) -> None:
            if cell.fn not in remote_fns:
                remote_fns[cell.fn] = ray.remote(cell.fn)
            # no Ray-level retries: this loop retries every failure (an exception or a lost worker) once, so
            # that each failure is reported and a cell runs at most MAX_ATTEMPTS times
            task = remote_fns[cell.fn].options(num_cpus=cell.num_cpus, max_retries=0, retry_exceptions=False,
                                               name=cell.name)
            # ObjectRefs as top-level arguments: Ray hands the task the results themselves, node to node
            ref = task.remote(dict(cell.args), *[refs[name] for name in cell.after])
            pending[ref] = (cell, attempt)

        def finish(outcome: CellOutcome) -> None:
            outcomes[outcome.cell.name] = outcome
            if on_result is not None:
                on_result(outcome)

        while waiting or pending:
            for cell in list(waiting):
                blocked = _blocked(cell, outcomes)
                if blocked is not None:
                    waiting.remove(cell)
                    finish(blocked)
                elif all(name in refs for name in cell.after):
                    waiting.remove(cell)
                    submit(cell, 1)
            if not pending:
                continue
            # a timeout keeps Ctrl-C responsive while tasks run
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in ready:
                cell, attempt = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as error:  # noqa: BLE001 - RayTaskError, WorkerCrashedError, NodeDiedError, ...
                    message = _describe(error)
                    report(_failure_message(cell, attempt, message))
                    if attempt < MAX_ATTEMPTS:
                        submit(cell, attempt + 1)
                    else:
                        finish(CellOutcome(cell, error=message, attempts=attempt))
                    continue
                refs[cell.name] = ref
                finish(CellOutcome(cell, result=result, attempts=attempt))
        return outcomes
    except BaseException:
        # stopped (Ctrl-C) or a callback failed: do not leave tasks running on the cluster
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - the task may have finished meanwhile
                pass
        raise
    finally:
        if started_here:
            ray.shutdown()
