"""The transfer benchmark's arm executions (``mgdrake.evaluation.transfer.ArmTrial``) on a
planned reach: the variants' acquisition modes, and a clear error for an unknown one."""

from pathlib import Path

import pytest

from mgdrake.evaluation.transfer import (
    ARM_VARIANTS,
    ArmAtPreGraspTrial,
    ArmTrial,
    FloatingTrial,
    PlannedArrivalFingers,
)
from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.pipeline.acquire import AcquisitionConfig
from mgdrake.pipeline.reach import PlanFirstReachable
from mgdrake.pipeline.run import SelectionRequest
from mgdrake.robot import FingerJointNames

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"


@pytest.fixture(scope="module")
def reach():
    """The arm's planned reach to the fixture's first one-cube pre-grasp."""
    return PlanFirstReachable(LoadPreGrasps(FIXTURE)[:1],
                              finger_opening=SelectionRequest().finger_opening,
                              progress=lambda line: None)


def test_an_unknown_variant_is_a_clear_error(reach):
    with pytest.raises(ValueError, match="unknown arm variant 'arm_peek'"):
        ArmTrial("arm_peek", reach, controller=LiftControllerConfig(), perturbation=None)


def test_looking_first_runs_with_the_scenarios_settings_in_the_variants_mode(reach):
    # The scenario's acquisition says "off": the variant's mode decides what runs; its other
    # settings (here the estimator's) are the scenario's.
    scenario = AcquisitionConfig(mode="off")
    out = ArmTrial("arm_look_first", reach, controller=LiftControllerConfig(lift_height_m=0.2),
                   perturbation=None, acquisition=scenario)
    assert "arm_look_first" in ARM_VARIANTS
    assert out["success"] and out["acquisition"]["estimated"] == [True]
    assert out["acquisition"]["solved"]
    plain = ArmTrial("arm", reach, controller=LiftControllerConfig(lift_height_m=0.2),
                     perturbation=None, acquisition=scenario)
    assert "acquisition" not in plain and plain["success"]


def test_the_arm_at_the_pregrasp_lifts_without_a_reach(reach):
    # The bisection variant starts the arm at its IK solution with the grasp's fingers: no
    # approach, so nothing can be lost in it.
    controller = LiftControllerConfig(lift_height_m=0.2)
    out = ArmTrial("arm_at_pregrasp", reach, controller=controller, perturbation=None)
    assert out["success"] and out["lost"] == [""]
    assert "approach" not in out["world_mm"]  # a zero-length phase, as on the floating hand
    with pytest.raises(ValueError, match="estimated"):
        ArmTrial("arm_at_pregrasp", reach, perturbation=None,
                 controller=LiftControllerConfig(object_poses="estimated"))
    # With a part of the reach's end state put back it starts elsewhere, so the squeeze
    # leaves the cube elsewhere in the hand; the fixture's grasp still lifts from either.
    for variant in ("arm_at_pregrasp_arrival", "arm_at_pregrasp_pushed"):
        spliced = ArmTrial(variant, reach, controller=controller, perturbation=None)
        assert spliced["success"], variant
        assert spliced["in_hand_mm"]["squeeze"] != out["in_hand_mm"]["squeeze"], variant


def test_an_unknown_part_of_the_reach_state_is_a_clear_error(reach):
    with pytest.raises(ValueError, match="unknown parts of the reach's end state: .'palm'"):
        ArmAtPreGraspTrial(reach, controller=LiftControllerConfig(), perturbation=None,
                           from_reach=("palm",))


def test_the_floating_hand_closes_from_the_reachs_arrival_fingers(reach):
    # The floating hand started with the fingers where the reach plans them to arrive: they
    # start off the grasp's joints (the planned arrival is clear of the cube), and the
    # controller closes them onto the grasp, which still lifts the fixture's cube.
    controller = LiftControllerConfig(lift_height_m=0.2)
    arrival = PlannedArrivalFingers(reach)
    grasp = dict(zip(FingerJointNames(), reach.pregrasp.finger_positions))
    assert max(abs(arrival[n] - grasp[n]) for n in grasp) > 0.01
    at_grasp = FloatingTrial(reach.pregrasp, controller=controller, perturbation=None)
    closing = FloatingTrial(reach.pregrasp, controller=controller, perturbation=None,
                            finger_positions=arrival)
    assert at_grasp["success"] and closing["success"]
    assert closing["in_hand_mm"]["squeeze"] != at_grasp["in_hand_mm"]["squeeze"]
    assert max(closing["start_penetration_mm"]) < max(at_grasp["start_penetration_mm"])
    with pytest.raises(ValueError, match="unknown arm variant 'floating_arrival'"):
        ArmTrial("floating_arrival", reach, controller=controller, perturbation=None)
