"""One interface for running independent tasks: a local process pool, or Ray tasks.

Synthesis ``(combination, seed, batch)``, the pre-grasp program over a dataset and the
evaluations' ``(scene, trial)`` episodes are independent, seeded tasks. They all run through
an ``Executor``:

- ``LocalExecutor``: in this process for one worker, else a ``worker_pool.SpawnedPool``
  (today's behaviour, unchanged);
- ``ray_executor.RayExecutor``: Ray tasks (``num_cpus`` each, retried when a worker dies) on
  a Ray instance started here (``--ray-address local``, listening on 127.0.0.1 only) or on a
  running cluster (``--ray-address auto`` or ``ADDRESS``).

``Executor.Map(function, items)`` returns the results in the order of ``items``, to this
process (the driver): whatever is written to disk from them (dataset shards, manifests,
reports) is written by the driver alone, so a task that Ray runs twice (a worker killed
mid-task) cannot write twice. A task's result depends on its own item only, so the results
are the same on every back end and any number of workers.

``make_executor.MakeExecutor`` picks the back end from ``--workers`` and ``--ray-address``
(``make_executor.AddRayAddressArgument``, the flag's one definition). Ray is an optional
dependency (``pip install 'mgdrake[ray]'``), imported only when it is asked for.
"""

import contextlib
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from mgdrake.errors import MgdrakeError
from mgdrake.worker_pool import SpawnedPool

LOCAL_RAY = "local"  # --ray-address: start a Ray instance on this machine (127.0.0.1 only)


class ExecutorError(MgdrakeError, RuntimeError):
    """Ray was asked for but is missing or unreachable, or a task's workers kept dying."""


class Executor:
    """Runs a function over independent items (see the module docstring).

    Attributes:
        workers: how many tasks run at once at most (callers size their rounds by it).
    """

    workers: int = 1

    def Map(self, function: Callable[[Any], Any], items: Iterable, *,
            chunksize: int = 1) -> Iterator:
        """``function(item)`` for every item, yielded in the items' order.

        Args:
            function: a picklable module-level function (or ``functools.partial`` of one).
            items: its arguments, one task each (``chunksize`` of them per task).
            chunksize: items sent to a worker together (a worker's caches, e.g. one scene's
                program, then serve the whole chunk).
        """
        raise NotImplementedError

    def Terminate(self) -> None:
        """Stops the running tasks now (their results are lost) and releases the workers."""
        self.Close()

    def Close(self) -> None:
        """Releases the workers after the tasks that were submitted."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc) -> None:
        self.Close()


class LocalExecutor(Executor):
    """This process for one worker, else a pool of spawned processes that end with it.

    Args:
        workers: worker processes (1: run in this process, no pool).
        initializer: called once in each worker process (not in this process).
        initargs: its arguments.
    """

    def __init__(self, workers: int = 1, *, initializer: Callable | None = None,
                 initargs: tuple = ()):
        self.workers = max(1, int(workers))
        self._pool = (SpawnedPool(max_workers=self.workers, initializer=initializer,
                                  initargs=initargs) if self.workers > 1 else None)

    def Map(self, function, items, *, chunksize: int = 1) -> Iterator:
        if self._pool is None:
            return map(function, items)
        return self._pool.map(function, items, chunksize=max(1, chunksize))

    def Terminate(self) -> None:
        if self._pool is not None:
            self._pool.Terminate()

    def Close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)


def GivenOrLocal(executor: Executor | None, *, workers: int,
                 initializer: Callable | None = None) -> contextlib.AbstractContextManager:
    """``executor`` (left open: its owner closes it), or a ``LocalExecutor`` closed at the end.

    Args:
        executor: the caller's executor, or None for today's local pool.
        workers: the local pool's processes.
        initializer: called once in each local worker process.

    Returns:
        A context manager giving the executor.
    """
    if executor is not None:
        return contextlib.nullcontext(executor)
    return LocalExecutor(workers, initializer=initializer)


__all__ = ["Executor", "ExecutorError", "GivenOrLocal", "LOCAL_RAY", "LocalExecutor"]
