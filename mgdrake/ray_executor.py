"""The Ray back end of ``executor.Executor``: every chunk of items one Ray task.

Each task reserves ``num_cpus`` CPUs and is retried up to ``max_retries`` times when its
worker process or node dies (``max_retries``; an exception raised by the task itself is not
retried: it is the task's result, raised again in the driver as itself). Results come back
to the driver through Ray's object store, in the order of the items; nothing is written by
the workers, so a retried task cannot leave a record twice.

``ConnectRay`` is the one place that starts or joins Ray: "local" starts an instance in this
process that listens on 127.0.0.1 only (and is shut down with the executor); "auto" or an
address joins a running cluster (``ray start --head --node-ip-address 127.0.0.1``, see the
README); an instance already initialised in this process is used as it is. The rollout
workers' actors (``mgdrake.learning.rollout.RayWorkerPool``) connect through it too.
"""

import os
from collections.abc import Callable, Iterator

from mgdrake.executor import LOCAL_RAY, Executor, ExecutorError

DEFAULT_MAX_RETRIES = 3  # a task is run at most 1 + this many times when workers die


def ImportRay(address: str):
    """The ``ray`` module, set up so that a local instance listens on 127.0.0.1 only.

    Ray uses the loopback address as its node address (and binds its servers to it) when
    clusters are disabled, the path its constant ``ENABLE_RAY_CLUSTER`` names; otherwise it
    binds to the machine's outward address, and a driver joining a cluster that listens on
    127.0.0.1 looks for it there (and waits for ever). So clusters are disabled for "local"
    and for an address (or the "auto" cluster) on the loopback interface. The environment
    variable reaches the processes Ray starts; the constant is also set in case ray was
    imported before.

    Raises:
        ExecutorError: ray is not installed.
    """
    if address == LOCAL_RAY:
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    try:  # deferred: ray is optional (mgdrake[ray]) and slow to import
        import ray
        from ray._private import ray_constants, services
    except ImportError as e:
        raise ExecutorError(f"--ray-address {address} needs ray, which is not installed: "
                            f"pip install 'mgdrake[ray]' (or run without --ray-address for "
                            f"local worker processes)") from e
    resolved = address
    if address == "auto":
        try:  # the cluster `ray start` recorded on this machine (or RAY_ADDRESS)
            resolved = services.get_ray_address_from_environment("auto", None) or address
        except Exception:  # noqa: BLE001  (none found: ray.init says so)
            resolved = address
    if address == LOCAL_RAY or resolved.split(":")[0] in _LOOPBACK_HOSTS:
        ray_constants.ENABLE_RAY_CLUSTER = False
    return ray


_LOOPBACK_HOSTS = ("127.0.0.1", "localhost")


def ConnectRay(address: str, *, num_cpus: int):
    """Starts or joins Ray (see the module docstring).

    Args:
        address: "local", "auto" or a cluster address.
        num_cpus: the CPUs of a "local" instance.

    Returns:
        (the ray module, whether this call started the connection: then the caller shuts
        it down).

    Raises:
        ExecutorError: ray is missing, or the cluster cannot be reached.
    """
    ray = ImportRay(address)
    if ray.is_initialized():
        return ray, False
    try:
        if address == LOCAL_RAY:
            ray.init(num_cpus=num_cpus, include_dashboard=False)
        else:
            ray.init(address=address)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise ExecutorError(f"cannot connect to the Ray cluster at {address!r}: {e} (start "
                            "one with `ray start --head --node-ip-address 127.0.0.1`, or use "
                            "--ray-address local)") from e
    return ray, True


_INITIALIZED: set[str] = set()  # the initializers that already ran in this worker process


def _RunChunk(function: Callable, chunk: list, initializer: Callable | None,
              initargs: tuple) -> list:
    """A Ray task: ``function`` over one chunk, after the worker's initializer (once)."""
    if initializer is not None:
        key = f"{initializer.__module__}.{initializer.__qualname__}{initargs!r}"
        if key not in _INITIALIZED:
            initializer(*initargs)
            _INITIALIZED.add(key)
    return [function(item) for item in chunk]


class RayExecutor(Executor):
    """Ray tasks (see the module docstring).

    Args:
        address: "local", "auto" or a cluster address (``ConnectRay``).
        workers: the CPUs of a "local" instance; and what callers size their rounds by.
        num_cpus: CPUs each task reserves.
        max_retries: how often a task whose worker died is run again.
        initializer: called once per worker process before its first task.
        initargs: its arguments.

    Raises:
        ExecutorError: ray is missing, or the cluster cannot be reached.
    """

    def __init__(self, address: str, *, workers: int = 1, num_cpus: float = 1,
                 max_retries: int = DEFAULT_MAX_RETRIES, initializer: Callable | None = None,
                 initargs: tuple = ()):
        self.workers = max(1, int(workers))
        self._ray, self._started = ConnectRay(address, num_cpus=self.workers)
        self._task = self._ray.remote(num_cpus=num_cpus, max_retries=max_retries,
                                      retry_exceptions=False)(_RunChunk)
        self._initializer, self._initargs = initializer, initargs
        self._max_retries = max_retries
        self._pending: list = []

    def Map(self, function, items, *, chunksize: int = 1) -> Iterator:
        items = list(items)
        size = max(1, chunksize)
        function_ref = self._ray.put(function)  # sent once, shared by every task
        # Every task is submitted now: Ray queues what the cluster cannot run yet.
        self._pending = [self._task.remote(function_ref, items[i:i + size], self._initializer,
                                           self._initargs)
                         for i in range(0, len(items), size)]
        return self._Results(list(self._pending))

    def _Results(self, refs: list) -> Iterator:
        from ray.exceptions import RayError, RayTaskError  # deferred: ray is optional
        for ref in refs:
            try:
                chunk = self._ray.get(ref)
            except RayTaskError as e:
                # The task's own exception, as the local pool would raise it.
                raise (e.cause if isinstance(e.cause, BaseException) else e) from None
            except RayError as e:
                raise ExecutorError(f"a Ray task failed after {self._max_retries} retries: "
                                    f"{type(e).__name__}: {e}") from e
            yield from chunk

    def Terminate(self) -> None:
        for ref in self._pending:
            try:
                self._ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001  (a finished task cannot be cancelled)
                pass
        self.Close()

    def Close(self) -> None:
        self._pending = []
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False


__all__ = ["ConnectRay", "DEFAULT_MAX_RETRIES", "ImportRay", "RayExecutor"]
