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
from mgdrake.pipeline.tail_intrusion import Penetrations, TailIntrusion, TailIntrusions

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"
DEFAULT_PREGRASPS = Path(__file__).with_name("data") / "default_pregrasps.yaml"


@pytest.fixture(scope="module")
def reach():
    """The arm's planned reach to the fixture's first one-cube pre-grasp."""
    cube = LoadPreGrasps(FIXTURE)[0]
    return PlanFirstReachable([cube], finger_opening=SelectionRequest().finger_opening,
                              progress=lambda line: None)


def _Moved(reach, shift) -> list[RigidTransform]:
    X = reach.pregrasp.scene.objects[0].X_WO
    return [RigidTransform(X.rotation(), X.translation() + np.asarray(shift))]


def test_the_planned_objects_add_nothing_though_a_finger_touches_them():
    """On the default pair's reach the first finger ends 0.9 mm into the cylinder, as
    planned (the program's contacts): with the objects where they were planned, nothing
    comes in deeper."""
    pair = LoadPreGrasps(DEFAULT_PREGRASPS)[0]
    reach = PlanFirstReachable([pair], finger_opening=SelectionRequest().finger_opening,
                               progress=lambda line: None)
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
