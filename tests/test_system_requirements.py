"""A missing chromium or EGL skips a test with its reason, and fails it in CI."""

import pytest
from pydrake.all import DiagramBuilder

import systems.cameras as cameras
from mgdrake.errors import RenderingUnavailableError
from mgdrake.scene import SampleTabletopScene
from mgdrake.station import MakeStation, Scenario
from system_requirements import ChromiumPath, MissingRequirement

pytest_plugins = ["pytester"]
OUTCOMES = (pytest.fail.Exception, pytest.skip.Exception)

# A test that builds cameras in its body and one that builds them in a fixture, run by an
# inner pytest with this project's hooks.
CAMERA_TEST = """
import pytest
from mgdrake.errors import RenderingUnavailableError

def BuildCameras():
    raise RenderingUnavailableError("libEGL.so.1 cannot be loaded; run ./setup.sh")

@pytest.fixture
def station():
    BuildCameras()

def test_cameras_in_the_body():
    BuildCameras()

def test_cameras_in_a_fixture(station):
    pass
"""


@pytest.mark.parametrize("ci, outcome", [("1", pytest.fail.Exception),
                                         ("", pytest.skip.Exception)])
def test_a_missing_requirement_fails_in_ci_and_skips_elsewhere(monkeypatch, ci, outcome):
    monkeypatch.setenv("CI", ci)
    with pytest.raises(OUTCOMES) as raised:  # both, so that the wrong one fails this test
        MissingRequirement("chromium is not installed (./setup.sh installs it)")
    assert raised.type is outcome and "chromium is not installed" in str(raised.value)


def test_a_missing_chromium_is_a_failure_in_ci(monkeypatch):
    monkeypatch.setenv("PATH", "")
    monkeypatch.setenv("CI", "1")
    with pytest.raises(OUTCOMES) as raised:
        ChromiumPath()
    assert raised.type is pytest.fail.Exception
    assert "CI runs every test" in str(raised.value) and "chromium" in str(raised.value)


def test_cameras_without_egl_are_a_clear_error(monkeypatch):
    monkeypatch.setattr(cameras, "EGL_LIBRARY", "libEGL-not-installed.so.1")
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeStation(
        Scenario(hand="floating", scene=SampleTabletopScene(["cube"], seed=0))))
    with pytest.raises(RenderingUnavailableError, match="libEGL-not-installed.*setup.sh"):
        cameras.AddRgbdCameras(builder, station=station, cameras=cameras.DefaultCameras())


@pytest.mark.parametrize("ci, expected", [("1", {"failed": 1, "errors": 1}),
                                          ("", {"skipped": 2})])
def test_a_test_whose_cameras_cannot_render_fails_in_ci_and_skips_elsewhere(
        pytester, monkeypatch, ci, expected):
    monkeypatch.setenv("CI", ci)
    pytester.makeconftest(
        "from system_requirements import pytest_runtest_call, pytest_runtest_setup  # noqa")
    pytester.makepyfile(CAMERA_TEST)
    result = pytester.runpytest_inprocess("-rs", "-p", "no:cacheprovider")
    result.assert_outcomes(**expected)
    result.stdout.fnmatch_lines(["*libEGL.so.1 cannot be loaded; run ./setup.sh*"])
