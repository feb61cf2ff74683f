"""Arm IK for a palm pose: reaches a fixture pre-grasp, rejects unreachable targets fast."""

import numpy as np
import pytest
from pydrake.all import RigidTransform, RollPitchYaw

from mgdrake.hand.hand_model import HandModel
from mgdrake.planning.ik import SolveArmIk, UnreachableError
from mgdrake.scene import SampleTabletopScene
from mgdrake.station import MakeStation, Scenario

PALM_DOWN = RollPitchYaw(np.radians([90, 0, 90]))


@pytest.fixture(scope="module")
def arm():
    scene = SampleTabletopScene(["cube"], seed=0)
    station = MakeStation(Scenario(hand="arm", scene=scene))
    plant = station.GetSubsystemByName("plant")
    context = plant.GetMyContextFromRoot(station.CreateDefaultContext())
    return plant, context, scene


def test_ik_reaches_a_fixture_palm_pose_without_collision(arm):
    plant, context, scene = arm
    cube = scene.objects[0].translation
    # Palm down, 6 cm above the cube's centre, fingers open.
    X_WH = RigidTransform(PALM_DOWN, [cube[0] - 0.04, cube[1], cube[2] + 0.07])
    q = SolveArmIk(plant, context, X_WH, np.zeros(22))
    check = plant.CreateDefaultContext()
    plant.SetPositions(check, q)
    X = plant.EvalBodyPoseInWorld(check, plant.GetBodyByName("palm"))
    assert np.linalg.norm(X.translation() - X_WH.translation()) < 1e-3
    assert X.rotation().InvertAndCompose(X_WH.rotation()).ToAngleAxis().angle() < np.radians(1)
    hand = plant.GetModelInstanceByName("shadow_hand")
    fingers = [plant.GetJointByName(n, hand).get_angle(check) for n in HandModel().finger_joints]
    assert np.allclose(fingers, 0.0)
    # The cube did not move in the solution.
    assert np.allclose(plant.GetPositions(check)[-7:], plant.GetPositions(context)[-7:])


@pytest.mark.parametrize("target,reason", [
    ([3.0, 0.0, 0.2], "beyond its reach"),
    ([0.0, 0.0, -0.1], "under the table"),
])
def test_unreachable_targets_raise_before_any_solve(arm, target, reason, monkeypatch):
    plant, context, _ = arm
    # Workspace violations are reported from the geometry alone, without running IK.
    monkeypatch.setattr("mgdrake.planning.ik.Solve", lambda *a, **k: pytest.fail("IK ran"))
    with pytest.raises(UnreachableError, match=reason):
        SolveArmIk(plant, context, RigidTransform(PALM_DOWN, target), np.zeros(22))


def test_a_target_inside_an_object_has_no_collision_free_solution(arm):
    plant, context, scene = arm
    inside = RigidTransform(PALM_DOWN, scene.objects[0].translation)
    with pytest.raises(UnreachableError, match="no collision-free") as error:
        SolveArmIk(plant, context, inside, np.zeros(22))
    # The reason names what was violated in words, not Drake's constraint names and bounds.
    violated = str(error.value).split("violated: ")[1].rstrip(")").split(", ")
    assert "collision clearance" in violated
    assert not any("drake::" in v or "<=" in v for v in violated)


def _AboveTheCube(scene) -> RigidTransform:
    cube = scene.objects[0].translation
    return RigidTransform(PALM_DOWN, [cube[0] - 0.04, cube[1], cube[2] + 0.07])


def test_a_solve_leaves_the_context_as_it_was(arm):
    plant, context, scene = arm
    q_before = plant.GetPositions(context).copy()
    # Drake's IK writes the configurations it evaluates into the context; a failed solve
    # used to leave its last one there, and the next solve (the pipeline's fallback with
    # the grasp's own fingers) started from it and failed too.
    with pytest.raises(UnreachableError):
        SolveArmIk(plant, context, RigidTransform(PALM_DOWN, scene.objects[0].translation),
                   np.zeros(22))
    assert np.array_equal(plant.GetPositions(context), q_before)
    q = SolveArmIk(plant, context, _AboveTheCube(scene), np.zeros(22))
    assert np.array_equal(plant.GetPositions(context), q_before)
    assert not np.allclose(q, q_before)


def _FingerAtLimit(plant) -> tuple[int, str, float]:
    """(index in HandModel order, name, lower limit) of the thumb's middle joint, which
    can sit at its lower limit with the other fingers straight."""
    name = "THJ2"
    low = plant.GetJointByName(name, plant.GetModelInstanceByName("shadow_hand")
                               ).position_lower_limits()[0]
    assert low < 0.0
    return HandModel().finger_joints.index(name), name, low


def test_a_finger_a_rounding_error_beyond_its_limit_is_held_at_it(arm):
    plant, context, scene = arm
    i, name, low = _FingerAtLimit(plant)
    fingers = np.zeros(22)
    # float32 kinematics (DFC) and SNOPT's feasibility tolerance leave fingers 1e-8 rad
    # beyond their limits; fixed there, they made every solve infeasible.
    fingers[i] = low - 1e-8
    q = SolveArmIk(plant, context, _AboveTheCube(scene), fingers)
    hand = plant.GetModelInstanceByName("shadow_hand")
    assert q[plant.GetJointByName(name, hand).position_start()] == low
    fingers[i] = low - 0.1
    with pytest.raises(UnreachableError, match=f"finger joint {name} .* outside its limits"):
        SolveArmIk(plant, context, _AboveTheCube(scene), fingers)
