"""How far the rest of a planned reach comes into moved objects
(``mgdrake.pipeline.tail_intrusion``), on the one-cube fixture's planned reach."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.all import RigidTransform

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.pipeline.reach import PlanFirstReachable
from mgdrake.pipeline.reach_tail import ApproachPoseTime
from mgdrake.pipeline.run import SelectionRequest
from mgdrake.pipeline.acquire import AcquisitionConfig, AcquisitionError, GraspCorrectionPoses
from mgdrake.pipeline.tail_intrusion import (
    ObjectTailIntrusions,
    Penetrations,
    TailIntrusion,
    TailIntrusions,
)

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"
DEFAULT_PREGRASPS = Path(__file__).with_name("data") / "default_pregrasps.yaml"


@pytest.fixture(scope="module")
def reach():
    """The arm's planned reach to the fixture's first one-cube pre-grasp."""
    cube = LoadPreGrasps(FIXTURE)[0]
    return PlanFirstReachable([cube], finger_opening=SelectionRequest().finger_opening,
                              progress=lambda line: None)


@pytest.fixture(scope="module")
def pair_reach():
    """The arm's planned reach to the default pair (cube, cylinder)."""
    pair = LoadPreGrasps(DEFAULT_PREGRASPS)[0]
    return PlanFirstReachable([pair], finger_opening=SelectionRequest().finger_opening,
                              progress=lambda line: None)


def _Moved(reach, shift) -> list[RigidTransform]:
    X = reach.pregrasp.scene.objects[0].X_WO
    return [RigidTransform(X.rotation(), X.translation() + np.asarray(shift))]


def test_the_planned_objects_add_nothing_though_a_finger_touches_them(pair_reach):
    """On the default pair's reach the first finger ends 0.9 mm into the cylinder, as
    planned (the program's contacts): with the objects where they were planned, nothing
    comes in deeper."""
    reach, pair = pair_reach, pair_reach.pregrasp
    t_a = ApproachPoseTime(reach.timed)
    planned = [o.X_WO for o in pair.scene.objects]
    end = Penetrations(pair.scene, [reach.timed.Position(reach.timed.duration)])[0]
    assert end[("cylinder", "ffdistal")] > 0.0005
    times, intrusions = TailIntrusions(reach, planned, from_s=t_a)
    assert times[0] == pytest.approx(t_a) and times[-1] == pytest.approx(reach.timed.duration)
    assert not intrusions.any()


def test_a_cube_moved_into_the_fingers_way_is_met_and_one_moved_away_is_not(reach):
    t_a = ApproachPoseTime(reach.timed)
    toward = TailIntrusions(reach, _Moved(reach, [-0.005, 0.0, 0.0]), from_s=t_a)[1]
    # Measured 3.5 mm at the reach's end (where the fingers arrive); most of the way in the
    # palm is far enough for nothing to be met.
    assert 0.003 < toward.max() < 0.005
    assert toward[0] == 0.0 and toward[-1] == toward.max()
    assert TailIntrusion(reach, _Moved(reach, [0.005, 0.0, 0.0]), from_s=t_a) == 0.0
    # Deeper with a larger move: the measure is a depth, not a flag.
    assert (TailIntrusion(reach, _Moved(reach, [-0.002, 0.0, 0.0]), from_s=t_a)
            < toward.max())


def _PairMoved(reach, index: int, shift) -> list[RigidTransform]:
    X_WO = [o.X_WO for o in reach.pregrasp.scene.objects]
    X_WO[index] = RigidTransform(X_WO[index].rotation(),
                                 X_WO[index].translation() + np.asarray(shift))
    return X_WO


def test_each_objects_intrusion_says_which_object_the_reach_would_meet(pair_reach):
    """The default pair's cylinder moved 5 mm in -y comes into the fingers' way (measured
    4.9 mm) and the cube, left where it was planned, is met no deeper than planned; the
    other way round with the cube moved 5 mm in -y (3.3 mm). The deepest of them is the
    whole reach's intrusion."""
    reach = pair_reach
    t_a = ApproachPoseTime(reach.timed)
    for index in (0, 1):
        X_WO = _PairMoved(reach, index, [0.0, -0.005, 0.0])
        per_object = ObjectTailIntrusions(reach, X_WO, from_s=t_a)
        assert per_object[index] > 0.003 and per_object[1 - index] == 0.0
        assert per_object.max() == pytest.approx(TailIntrusion(reach, X_WO, from_s=t_a))
    # Moved out of the fingers' way (the cylinder +y), neither is met.
    assert not ObjectTailIntrusions(reach, _PairMoved(reach, 1, [0.0, 0.005, 0.0]),
                                    from_s=t_a).any()


def test_the_grasp_is_corrected_for_the_intruding_objects_alone(pair_reach):
    pregrasp = pair_reach.pregrasp
    X_WO = [_PairMoved(pair_reach, 0, [0.002, 0.0, 0.0])[0],
            _PairMoved(pair_reach, 1, [0.0, -0.005, 0.0])[1]]
    intrusions = np.array([0.0002, 0.0049])
    gate = dict(mode="look_first", correct_above_m=0.0005)
    intruding = GraspCorrectionPoses(pregrasp, X_WO, intrusions, AcquisitionConfig(
        **gate, correct_objects="intruding").Validate())
    # The cube moved 2 mm but stays out of the way: the grasp keeps its planned pose.
    assert intruding[0].IsExactlyEqualTo(pregrasp.scene.objects[0].X_WO)
    assert intruding[1].IsExactlyEqualTo(X_WO[1])
    every = GraspCorrectionPoses(pregrasp, X_WO, intrusions, AcquisitionConfig(**gate))
    assert all(a.IsExactlyEqualTo(b) for a, b in zip(every, X_WO))


def test_correcting_the_intruding_objects_without_a_gate_is_a_clear_error():
    with pytest.raises(AcquisitionError, match="intruding needs correct_above_m"):
        AcquisitionConfig(mode="look_first", correct_objects="intruding").Validate()
    with pytest.raises(AcquisitionError, match="correct_objects must be one of all, "
                                               "intruding, got 'some'"):
        AcquisitionConfig(mode="look_first", correct_objects="some").Validate()
