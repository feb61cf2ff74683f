"""What a test needs from the machine (chromium, EGL), and whether its absence skips or fails.

Outside CI a test whose system dependency is missing is skipped, with the reason and the fix.
In CI (``CI`` set, as ``.ci/run`` does) it fails with the same message: CI must run every
test, so a machine without chromium or EGL cannot pass it by skipping.

``conftest.py`` installs the two hooks below, so a test that builds cameras on a machine
without EGL (``systems/cameras.py`` raises ``RenderingUnavailableError``) is handled the same
way wherever the cameras are built, in a fixture or in the test itself.
"""

import os
import shutil

import pytest

from mgdrake.errors import RenderingUnavailableError


def InCi() -> bool:
    """True when the tests run in CI (the ``CI`` environment variable set and not "0")."""
    return os.environ.get("CI", "") not in ("", "0", "false")


def MissingRequirement(reason: str) -> None:
    """Skips the running test with ``reason``, or fails it in CI.

    Args:
        reason: what is missing and how to install it.
    """
    if InCi():
        pytest.fail(f"CI runs every test, and this one cannot run: {reason}", pytrace=False)
    pytest.skip(reason)


def ChromiumPath() -> str:
    """The headless browser's path, or a skip (a failure in CI) when it is not installed."""
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        MissingRequirement("chromium is not installed (./setup.sh installs it)")
    return path


def _SkipOrFailWithoutRendering():
    """The body of both hook wrappers: the wrapped phase, its missing EGL skipped or failed."""
    try:
        return (yield)
    except RenderingUnavailableError as error:
        MissingRequirement(str(error))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    """A fixture that builds cameras without EGL: skipped, or failed in CI."""
    return (yield from _SkipOrFailWithoutRendering())


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    """A test body that builds cameras without EGL: skipped, or failed in CI."""
    return (yield from _SkipOrFailWithoutRendering())
