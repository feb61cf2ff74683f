"""How many threads torch uses in mgdrake's processes (``MGDRAKE_TORCH_THREADS``, default 1).

mgdrake's torch work on the CPU is many small calls: a batch-1 policy MLP at the 50 Hz control
rate, the synthesis energies of one batch, the program's cost of one grasp. For such calls
torch's intra-op thread pool costs far more than it gains, and on a loaded machine it
collapses: a 3-layer 256-unit MLP forward took 0.03 ms with 1 thread and 29 ms with 2 on the
2-core development machine with two other processes running (2026-12-16). So every mgdrake
entry point (the apps and the worker processes they spawn) sets 1 thread unless the variable
says otherwise; processes that parallelise do it with worker processes instead.
"""

import os

import torch

from mgdrake.errors import MgdrakeError

TORCH_THREADS_ENV = "MGDRAKE_TORCH_THREADS"


class TorchThreadsError(MgdrakeError, ValueError):
    """``MGDRAKE_TORCH_THREADS`` is not a positive integer."""


def TorchThreads() -> int:
    """The thread count asked for by ``MGDRAKE_TORCH_THREADS`` (default 1).

    Raises:
        TorchThreadsError: the variable is set but not a positive integer.
    """
    text = os.environ.get(TORCH_THREADS_ENV, "1")
    try:
        threads = int(text)
    except ValueError:
        threads = 0
    if threads < 1:
        raise TorchThreadsError(f"{TORCH_THREADS_ENV} must be a positive integer, got '{text}'")
    return threads


def UseTorchThreads() -> int:
    """Sets torch's intra-op threads to ``TorchThreads()`` in this process; returns it."""
    threads = TorchThreads()
    torch.set_num_threads(threads)
    return threads
