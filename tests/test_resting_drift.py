"""``RestingDrift``: how far the objects move on their own, measured from where the trial put
them (a perturbation's offset is not drift; a drop or a roll is); ``RestingPoseRobustness``:
whether a resting pose holds at the protocol's friction and mass."""

import dataclasses

import pytest
from mgdrake.evaluation.resting_drift import ObjectDrift, RestingDrift
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.objects.registry import GetObjectSpec
from mgdrake.objects.resting import RestingPoseRobustness, RestingPoses
from mgdrake.scene import SampleTabletopScene

WAIT_S = 1.0


@pytest.fixture(scope="module")
def scene():
    return SampleTabletopScene(["cube", "cylinder"], seed=3)


def test_objects_at_rest_barely_move(scene):
    drift = RestingDrift(scene, None, duration_s=WAIT_S)
    assert max(drift.drift_mm) < 1.0  # the point contact settling into the table
    assert max(drift.turn_deg) < 1.0
    assert not drift.Moved(max_drift_mm=2.0, max_turn_deg=5.0)


def test_a_perturbation_offset_is_not_drift(scene):
    moved = Perturbation(offsets_m=[[0.005, 0.0], [0.0, -0.005]], yaws_deg=[20.0, 0.0],
                         friction=[0.7, 1.2], mass_scale=[1.3, 0.7])
    drift = RestingDrift(scene, moved, duration_s=WAIT_S)
    assert max(drift.drift_mm) < 1.0


def test_an_object_placed_above_its_rest_falls(scene):
    cube = scene.objects[0]
    raised = dataclasses.replace(cube, translation=[*cube.translation[:2],
                                                    cube.translation[2] + 0.01])
    drift = RestingDrift(dataclasses.replace(scene, objects=[raised, scene.objects[1]]),
                         None, duration_s=WAIT_S)
    assert 9.0 < drift.drift_mm[0] < 11.5
    assert drift.drift_mm[1] < 1.0
    assert drift.Moved(max_drift_mm=2.0, max_turn_deg=5.0)


def test_bounds():
    drift = ObjectDrift(drift_mm=[0.5, 0.6], turn_deg=[0.1, 7.0])
    assert drift.Moved(max_drift_mm=2.0, max_turn_deg=5.0)
    assert not drift.Moved(max_drift_mm=2.0, max_turn_deg=10.0)
    with pytest.raises(ValueError, match="duration_s"):
        RestingDrift(None, None, duration_s=0.0)


def test_a_stable_pose_holds_at_the_protocol_corners():
    pear = GetObjectSpec("pear")
    holds = RestingPoseRobustness(pear, frictions=[0.7, 1.2], mass_scales=[0.7, 1.3])
    assert len(holds) == len(RestingPoses(pear)[0])
    assert all(len(row) == 4 for row in holds)
    assert all(map(all, holds))  # the pear rests on its flat bottom
