"""The fingers kept out of each other: the hand's self-clearance plant, each finger's arrival,
and the reach's legs (``selection.reach.hand_self_clearance``)."""

from pathlib import Path

import numpy as np
import pytest

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.hand.hand_model import HandModel
from mgdrake.pipeline.arrival import FreeFingers
from mgdrake.planning.planning_plant import HandSelfClearance, MakeHandSelfPlant, MakePlanningPlant
from mgdrake.planning.reach import PlanReach, ReachConfig
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE
from mgdrake.scene import TabletopScene
from mgdrake.station import Scenario

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"
MIDDLE = {"mfknuckle", "mfproximal", "mfmiddle", "mfdistal"}


@pytest.fixture(scope="module")
def home():
    """An empty table's planning plant at the home configuration (the open hand in the air)."""
    diagram, planning = MakePlanningPlant(TabletopScene(objects=[]))
    context = planning.GetMyContextFromRoot(diagram.CreateDefaultContext())
    planning.SetPositions(context, planning.GetModelInstanceByName(ARM_INSTANCE),
                          Scenario().arm_positions)
    return planning, context, planning.GetPositions(context)


def _Set(planning, q, **joints):
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    q = np.array(q)
    for name, value in joints.items():
        q[planning.GetJointByName(name, hand).position_start()] = value
    return q


def _Fingers(planning, q):
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    return np.array([q[planning.GetJointByName(n, hand).position_start()]
                     for n in HandModel().finger_joints])


def test_the_self_plant_has_the_planning_plants_positions_and_only_the_hands_pairs(home):
    planning, _, q = home
    diagram, plant = MakeHandSelfPlant()
    assert plant.num_positions() == planning.num_positions()
    context = plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
    plant.SetPositions(context, q)
    query = plant.get_geometry_query_input_port().Eval(context)
    hand = set(plant.GetBodyIndices(plant.GetModelInstanceByName(HAND_INSTANCE)))
    pairs = query.ComputeSignedDistancePairwiseClosestPoints(1.0)
    assert pairs and all(plant.GetBodyFromFrameId(query.inspector().GetFrameId(g)).index()
                         in hand for p in pairs for g in (p.id_A, p.id_B))
    # The open hand's neighbouring fingers are 2 mm apart; the middle finger spread by
    # 0.3 rad goes into its neighbour.
    assert HandSelfClearance(q, horizon=0.01) == pytest.approx(0.002, abs=2e-4)
    spread = _Set(planning, q, MFJ3=0.3)
    assert HandSelfClearance(spread, horizon=0.01) < -0.005
    assert HandSelfClearance(spread, links=MIDDLE) < -0.005
    assert HandSelfClearance(q) == 0.0  # nothing within the default horizon


def test_a_finger_whose_arrival_swings_into_a_neighbour_takes_the_next_candidate(home):
    planning, context, q = home
    own = _Fingers(planning, q)
    swung = _Fingers(planning, _Set(planning, q, MFJ3=0.3))
    flexed = _Fingers(planning, _Set(planning, q, MFJ2=0.1))
    middle = [i for i, n in enumerate(HandModel().finger_joints) if n.startswith("MF")]
    # Nothing near the hand but itself: without the self check the first candidate wins.
    free = FreeFingers(planning, context, q, own, [swung, flexed])
    assert np.allclose(free[middle], swung[middle])
    apart = FreeFingers(planning, context, q, own, [swung, flexed], self_clearance=-0.0005)
    assert np.allclose(apart[middle], flexed[middle])
    with pytest.raises(ValueError, match="own joints"):
        FreeFingers(planning, context, q, np.full(len(own), np.nan), [swung],
                    self_clearance=-0.0005)


def test_a_reach_with_the_bound_keeps_the_fingers_out_of_each_other():
    # A smoke test of the option on the fixture's cube, whose path did not need it; the
    # tuning scene that did is measured in benchmarks/RESULTS.md (5.9 mm -> 0.5 mm).
    cube = LoadPreGrasps(FIXTURE)[0]
    diagram, planning = MakePlanningPlant(cube.scene)
    context = planning.GetMyContextFromRoot(diagram.CreateDefaultContext())
    planning.SetPositions(context, planning.GetModelInstanceByName(ARM_INSTANCE),
                          Scenario().arm_positions)
    config = ReachConfig(hand_self_clearance=-0.0005)
    plan = PlanReach(planning, context, cube.X_WH, cube.finger_positions, config=config)
    trajectory = plan.trajectory
    closest = min(HandSelfClearance(trajectory.value(t)[:, 0], horizon=0.01) for t in
                  np.linspace(trajectory.start_time(), trajectory.end_time(), 200))
    ends = min(HandSelfClearance(q, horizon=0.01) for q in (plan.q_home, plan.q_goal))
    assert closest >= min(config.hand_self_clearance, ends) - config.path_check_tolerance
