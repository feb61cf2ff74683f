"""The pipeline's reach stage: every candidate's reach starts from the same home configuration."""

from pathlib import Path

import numpy as np

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.pipeline.reach import ReachableCandidates
from mgdrake.pipeline.run import SelectionRequest
from mgdrake.planning.planning_plant import MakePlanningPlant
from mgdrake.robot import ARM_INSTANCE
from mgdrake.station import Scenario

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"


def test_each_reach_starts_at_home_with_the_hand_at_its_default_joints():
    pairs = [p for p in LoadPreGrasps(FIXTURE) if len(p.scene.objects) == 2]
    scene = pairs[0].scene
    diagram, planning = MakePlanningPlant(scene)
    context = planning.GetMyContextFromRoot(diagram.CreateDefaultContext())
    planning.SetPositions(context, planning.GetModelInstanceByName(ARM_INSTANCE),
                          Scenario().arm_positions)
    q_home = planning.GetPositions(context)
    reaches = []
    for reach in ReachableCandidates(pairs, finger_opening=SelectionRequest().finger_opening,
                                     max_attempts=4, progress=lambda line: None):
        reaches.append(reach)
        if len(reaches) == 2:
            break
    assert len(reaches) == 2
    # The planners of a try (the arrival fingers' IK, the legs' trajectory optimisation)
    # write into the shared context; the next try's reach used to start with the hand where
    # they left it.
    for reach in reaches:
        assert np.allclose(reach.plan.q_home, q_home)
        assert np.allclose(reach.plan.trajectory.value(reach.plan.trajectory.start_time())[:, 0],
                           q_home, atol=1e-6)
