"""The six-direction hold test on committed pre-grasps: one that holds, one that drops, the
worker pool, and bad input."""

import copy
from dataclasses import asdict

import pytest
from conftest import PREGRASPS_SMALL

from mgdrake.errors import UnknownObjectError
from mgdrake.grasp.pregrasp import LoadPreGrasps
from systems.hold_test import (
    DIRECTIONS,
    HoldTask,
    HoldTestConfig,
    HoldTestError,
    RunHoldTest,
    RunHoldTests,
)

# In tests/data/pregrasps_small.yaml: a single-cube grasp that the squeeze keeps within 2 mm
# and 3 deg from every side, and a cube + cylinder grasp that loses its cube.
HOLDS, DROPS = 0, 5


@pytest.fixture(scope="module")
def pregrasps():
    return LoadPreGrasps(PREGRASPS_SMALL)


def test_a_firm_grasp_holds_from_all_six_sides_deterministically(pregrasps):
    result = RunHoldTest(HoldTask(pregrasp=pregrasps[HOLDS], index=HOLDS))
    assert result.hold and result.directions_held == 6 and list(result.held) == list(DIRECTIONS)
    assert max(max(t) for t in result.translation_m.values()) < 0.01
    assert max(max(r) for r in result.rotation_deg.values()) < 10.0
    again = RunHoldTest(HoldTask(pregrasp=pregrasps[HOLDS], index=HOLDS))
    assert asdict(again) == {**asdict(result), "seconds": again.seconds}


def test_a_grasp_that_drops_its_cube_holds_from_no_side(pregrasps):
    result = RunHoldTest(HoldTask(pregrasp=pregrasps[DROPS]))
    assert not result.hold and result.directions_held == 0
    # Each direction reports both objects: the cube slips or turns out of tolerance from
    # every side, and falls away (metres) from most.
    assert all(len(t) == 2 for t in result.translation_m.values())
    assert all(t[0] > 0.02 or r[0] > 15.0 for t, r in zip(result.translation_m.values(),
                                                          result.rotation_deg.values()))
    assert sum(t[0] > 1.0 for t in result.translation_m.values()) >= 3
    # Without gravity the squeeze alone still pushes the cube out once the table is gone,
    # but it stays within a metre: the falls above are gravity's.
    weightless = RunHoldTest(HoldTask(pregrasp=pregrasps[DROPS], config=HoldTestConfig(
        directions=["-z"], gravity_scale=0.0)))
    assert not weightless.hold and 0.02 < weightless.translation_m["-z"][0] < 1.0


def test_batched_in_a_worker_pool_like_in_process(pregrasps):
    config = HoldTestConfig(directions=["-z"])
    [pooled] = RunHoldTests([pregrasps[HOLDS]], config=config, workers=2)
    [local] = RunHoldTests([pregrasps[HOLDS]], config=config)
    assert pooled.held == local.held == {"-z": True}
    assert pooled.translation_m == local.translation_m


def test_bad_settings_and_unknown_objects_are_clear_errors(pregrasps):
    with pytest.raises(HoldTestError, match="directions must be"):
        HoldTestConfig(directions=["up"]).Validate()
    with pytest.raises(HoldTestError, match="must be positive"):
        RunHoldTests(pregrasps[:1], config=HoldTestConfig(gravity_s=0.0))
    with pytest.raises(HoldTestError, match="gravity_scale non-negative"):
        HoldTestConfig(gravity_scale=-1.0).Validate()
    unknown = copy.deepcopy(pregrasps[HOLDS])
    unknown.scene.objects[0].name = "teapot_that_is_not_there"
    with pytest.raises(UnknownObjectError, match="teapot_that_is_not_there"):
        RunHoldTest(HoldTask(pregrasp=unknown))


def test_a_diverging_simulation_holds_nothing_and_is_named(pregrasps, monkeypatch):
    """A simulation whose state stops being finite raises (Drake would abort the process on
    it), and the hold test counts that direction as lost instead of crashing the batch."""
    import numpy as np
    from pydrake.all import Simulator

    import systems.hold_test as hold_test
    from mgdrake.errors import SimulationDivergedError
    from mgdrake.station import RequireFiniteState

    with pytest.raises(SimulationDivergedError, match="diverged at t = 1.250 s"):
        RequireFiniteState(np.array([0.0, np.nan]), 1.25)
    calls = []

    class DivergesOnPlusX(Simulator):
        def AdvanceTo(self, t):
            calls.append(t)
            if len(calls) == 2:  # the squeeze, then "+x"
                raise SimulationDivergedError("blew up")
            return super().AdvanceTo(t)

    monkeypatch.setattr(hold_test, "Simulator", DivergesOnPlusX)
    result = RunHoldTest(HoldTask(pregrasp=pregrasps[HOLDS],
                                  config=HoldTestConfig(directions=["+x", "-z"])))
    assert result.diverged == ["+x"] and result.held == {"+x": False, "-z": True}
    assert np.isnan(result.translation_m["+x"]).all() and result.directions_held == 1
