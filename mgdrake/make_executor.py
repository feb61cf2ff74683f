"""The executor an app's ``--workers`` and ``--ray-address`` ask for, and that flag's definition.

``AddRayAddressArgument`` is the one definition of ``--ray-address ADDR|local|auto``
(``apps/synthesize.py``, ``apps/evaluate.py``, ``apps/train_policy.py``); ``MakeExecutor``
turns it into a ``executor.LocalExecutor`` (no flag: exactly what ran before) or a
``ray_executor.RayExecutor``.
"""

import argparse
from collections.abc import Callable

from mgdrake.executor import Executor, LocalExecutor
from mgdrake.ray_executor import RayExecutor


def MakeExecutor(*, workers: int, ray_address: str | None = None,
                 initializer: Callable | None = None, initargs: tuple = (),
                 num_cpus: float = 1) -> Executor:
    """The local executor, or (with ``ray_address``) a ``RayExecutor``.

    Args:
        workers: local worker processes; with Ray, the CPUs of a "local" instance (and what
            callers size their rounds of tasks by).
        ray_address: None or "": local; "local", "auto" or a cluster address: Ray.
        initializer: called once per worker process before its first task.
        initargs: its arguments.
        num_cpus: CPUs each Ray task reserves.

    Returns:
        The executor (a context manager: leaving it releases the workers, and stops a Ray
        instance it started).

    Raises:
        ExecutorError: Ray was asked for but is not installed or cannot be reached.
    """
    if not ray_address:
        return LocalExecutor(workers, initializer=initializer, initargs=initargs)
    return RayExecutor(ray_address, workers=workers, num_cpus=num_cpus,
                       initializer=initializer, initargs=initargs)


def AddRayAddressArgument(parser: argparse.ArgumentParser | argparse._ArgumentGroup, *,
                          what: str = "the tasks") -> None:
    """Adds ``--ray-address ADDR|local|auto`` to an app's parser.

    Args:
        parser: the app's parser (or one of its argument groups).
        what: what runs on Ray, for the help text.
    """
    parser.add_argument(
        "--ray-address", default=None, metavar="ADDR|local|auto",
        help=f"run {what} on Ray: 'local' starts a Ray instance here (--workers CPUs, "
             "listening on 127.0.0.1 only), 'auto' joins the cluster `ray start` runs on this "
             "machine, any other value is a cluster address for ray.init; needs "
             "pip install 'mgdrake[ray]' (default: local worker processes)")


__all__ = ["AddRayAddressArgument", "MakeExecutor"]
