"""``SigkillWhen``: starts an app as a shell would and kills it with SIGKILL at a chosen point.

The crash-and-resume tests run the real apps: this is ``kill -9 PID`` of the app's process
once something is on disk, and then a wait until every process the app started (spawned
workers end with their parent) is gone, so that nothing of the killed run writes while the
next one runs.
"""

import os
import signal
import subprocess
import time
from collections.abc import Callable

import pytest


def SigkillWhen(command: list[str], ready: Callable[[], bool], *,
                timeout_s: float = 120.0) -> None:
    """Runs ``command``, SIGKILLs its process as soon as ``ready()`` holds, waits for its
    children to end; fails the test if the app ends first or its children outlive it."""
    app = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           start_new_session=True)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and app.poll() is None and not ready():
            time.sleep(0.005)
        assert app.poll() is None, f"the app ended before it was killed: {app.stderr.read()}"
        os.kill(app.pid, signal.SIGKILL)
        assert app.wait(timeout=30) == -signal.SIGKILL
        while time.monotonic() < deadline:
            try:
                os.killpg(app.pid, 0)  # its session: the app and what it started
            except ProcessLookupError:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the killed app's child processes are still running")
    finally:
        try:
            os.killpg(app.pid, signal.SIGKILL)  # only what this test started
        except ProcessLookupError:
            pass
        app.stderr.close()
