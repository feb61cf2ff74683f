"""Spawned worker pools whose workers end with their parent.

Every parallel stage (synthesis, the pre-grasp program, evaluations, rollouts, DAgger) runs
its workers as spawned processes: torch's and Drake's thread pools do not survive a fork.
A ``ProcessPoolExecutor``'s workers outlive a parent killed by a signal (``kill PID``) and
keep running their task; here each worker asks Linux (``PR_SET_PDEATHSIG``) to send it
SIGTERM when its parent dies, so stopping a long run stops all of it. Shards and
checkpoints are written atomically, so a worker stopped mid-task loses only that task.
"""

import ctypes
import os
import signal
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

_PR_SET_PDEATHSIG = 1


def _EndWithParent(parent_pid: int, initializer: Callable | None, initargs: tuple) -> None:
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        # The parent may have died before the request took effect.
        if os.getppid() != parent_pid:
            os.kill(os.getpid(), signal.SIGTERM)
    if initializer is not None:
        initializer(*initargs)


class WorkerPool(ProcessPoolExecutor):
    """A ``ProcessPoolExecutor`` that can also stop its workers at once (``Terminate``)."""

    def Terminate(self) -> None:
        """Ends every worker now (their running tasks are lost) and shuts the pool down.

        ``shutdown(wait=False)`` alone still makes this process wait, when it exits, for the
        tasks that are running.
        """
        for process in list((self._processes or {}).values()):
            process.terminate()
        self.shutdown(wait=True, cancel_futures=True)


def SpawnedPool(*, max_workers: int, initializer: Callable | None = None,
                initargs: tuple = ()) -> WorkerPool:
    """A process pool of spawned workers that end when this process ends.

    Args:
        max_workers: number of worker processes.
        initializer: called once in each worker, with ``initargs`` (as ProcessPoolExecutor's).
        initargs: arguments of ``initializer``.

    Returns:
        The executor (use it as a context manager, or call ``shutdown``).
    """
    return WorkerPool(max_workers=max_workers, mp_context=get_context("spawn"),
                      initializer=_EndWithParent, initargs=(os.getpid(), initializer, initargs))
