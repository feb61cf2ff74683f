"""The floating base's six coordinates emulated by the UR10e (``mgdrake.lifting.arm_twist``)."""

import numpy as np
import pytest
from pydrake.all import MultibodyPlant, RigidTransform, RollPitchYaw

from mgdrake.lifting.arm_twist import (
    FLOATING_DRIVEN,
    ArmBaseEmulation,
    BaseCoordinates,
    BasePose,
)
from mgdrake.planning.ik import SolveArmIk
from mgdrake.robot import BASE_JOINTS, HAND_INSTANCE, AddRobot
from mgdrake.station import PalmPoseToBasePositions, Scenario
from systems.lifting_station import (
    LiftingStationConfig,
    LiftingStationPlant,
    MakeLiftingStation,
)

# The default palm-down pose, tilted and yawed a little and lowered (a generic reachable pose).
X_WH = RigidTransform([0.02, -0.03, -0.08]) @ Scenario().X_WH @ RigidTransform(
    RollPitchYaw(np.radians([8.0, -5.0, 15.0])), np.zeros(3))


@pytest.fixture(scope="module")
def arm():
    """The arm plant and a configuration near X_WH with the wrist at zero (as the policy)."""
    config = LiftingStationConfig()
    config.station = Scenario(hand="arm")
    station = MakeLiftingStation(config)
    plant = LiftingStationPlant(station)
    context = plant.GetMyContextFromRoot(station.CreateDefaultContext())
    q = SolveArmIk(plant, context, X_WH, np.zeros(22))
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    for name in ("WRJ1", "WRJ0"):
        q[plant.GetJointByName(name, hand).position_start()] = 0.0
    return plant, q


def _ArmJoints(plant, q):
    emulation = ArmBaseEmulation(plant, q)
    return emulation, q[emulation._arm_q]


def test_the_arm_gives_the_floating_base_coordinates_of_the_same_palm_pose(arm):
    plant, q = arm
    emulation, q_arm = _ArmJoints(plant, q)
    floating = MultibodyPlant(0.0)
    AddRobot(floating, hand="floating")
    floating.Finalize()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    X_WH_arm = plant.CalcRelativeTransform(context, plant.world_frame(), plant.GetFrameByName(
        "palm", plant.GetModelInstanceByName(HAND_INSTANCE)))
    by_name = dict(zip(BASE_JOINTS, PalmPoseToBasePositions(floating, X_WH_arm)))
    expected = np.array([by_name[n] for n in FLOATING_DRIVEN])
    np.testing.assert_allclose(BaseCoordinates(emulation.BasePoseAt(q_arm)), expected,
                               atol=1e-5)
    np.testing.assert_allclose(BaseCoordinates(BasePose(expected)), expected, atol=1e-12)


def test_arm_targets_move_the_base_frame_where_asked(arm):
    plant, q = arm
    emulation, q_arm = _ArmJoints(plant, q)
    base = BaseCoordinates(emulation.BasePoseAt(q_arm))
    goal = base + [0.004, -0.003, 0.006, 0.02, -0.01, 0.015]  # one period's worth, and more
    q_new = emulation.ArmTargets(q_arm, BasePose(goal))
    np.testing.assert_allclose(BaseCoordinates(emulation.BasePoseAt(q_new)), goal, atol=1e-5)


def test_arm_velocities_move_the_base_coordinates_at_the_asked_rates(arm):
    plant, q = arm
    emulation, q_arm = _ArmJoints(plant, q)
    rates = np.array([0.1, -0.05, 0.2, 0.3, -0.2, 0.4])
    v = emulation.ArmVelocities(q_arm, rates)
    dt = 1e-5
    moved = (BaseCoordinates(emulation.BasePoseAt(q_arm + dt * v))
             - BaseCoordinates(emulation.BasePoseAt(q_arm))) / dt
    np.testing.assert_allclose(moved, rates, atol=1e-3)


def test_the_floating_station_is_refused():
    plant = MultibodyPlant(0.0)
    AddRobot(plant, hand="floating")
    plant.Finalize()
    with pytest.raises(Exception, match="arm-variant"):
        ArmBaseEmulation(plant, np.zeros(plant.num_positions()))
