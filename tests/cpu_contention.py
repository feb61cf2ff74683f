"""``CpuContention``: busy threads beside a test, so that races between threads show.

A result that depends on which of a library's threads finishes first (open3d's ICP, say)
repeats on an idle machine most of the time and varies when the cores are shared; the busy
threads make the sharing happen in a test. They multiply matrices in numpy, which releases
the GIL, so they take cores from native threads without stopping the test's own code.
"""

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np


@contextmanager
def CpuContention(*, threads: int = 4) -> Iterator[None]:
    """Runs ``threads`` busy threads while the enclosed code runs; stops and joins them."""
    stop = threading.Event()

    def Busy():
        a = np.random.default_rng(0).random((300, 300))
        while not stop.is_set():
            a @ a

    workers = [threading.Thread(target=Busy, daemon=True) for _ in range(threads)]
    for worker in workers:
        worker.start()
    try:
        yield
    finally:
        stop.set()
        for worker in workers:
            worker.join()
