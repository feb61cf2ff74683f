"""The station builds in both variants, holds poses under PD, and round-trips its YAML."""

import numpy as np
import pytest
from pydrake.all import (
    ExternallyAppliedSpatialForce,
    MultibodyPlantConfig,
    Simulator,
    SpatialForce,
)

from mgdrake.errors import ScenarioError
from mgdrake.hand.hand_model import HandModel
from mgdrake.station import (
    ActuatedPositions,
    FixDesiredStatesToDefaults,
    MakeStation,
    Scenario,
)


def _curled_fingers() -> np.ndarray:
    hand = HandModel()
    q = (0.6 * hand.lower + 0.4 * hand.upper).clamp(min=hand.lower, max=hand.upper)
    return hand.ApplyCoupling(q[None])[0].double().numpy()


def test_floating_hand_holds_its_pose_while_the_fingers_close():
    station = MakeStation(Scenario(hand="floating"))
    context = station.CreateDefaultContext()
    FixDesiredStatesToDefaults(station, context)
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    hand = plant.GetModelInstanceByName("shadow_hand")
    # Command a curled hand: the moving fingers push back on the palm.
    target = plant.CreateDefaultContext()
    q_target = _curled_fingers()
    for name, value in zip(HandModel().finger_joints, q_target):
        plant.GetJointByName(name, hand).set_angle(target, value)
    q_d = ActuatedPositions(plant, target, hand)
    station.GetInputPort("hand.desired_state").FixValue(context, np.concatenate([q_d, 0 * q_d]))
    palm = plant.GetBodyByName("palm")
    X0 = plant.EvalBodyPoseInWorld(plant_context, palm)
    simulator = Simulator(station, context)
    worst_mm, worst_deg = 0.0, 0.0
    for t in np.linspace(0.05, 1.0, 20):
        simulator.AdvanceTo(t)
        X = plant.EvalBodyPoseInWorld(plant_context, palm)
        worst_mm = max(worst_mm, 1000 * np.linalg.norm(X.translation() - X0.translation()))
        worst_deg = max(worst_deg, np.degrees(
            X.rotation().InvertAndCompose(X0.rotation()).ToAngleAxis().angle()))
    assert worst_mm < 1.0 and worst_deg < 0.5
    # The fingers really moved toward the target (the hold was tested under load).
    q_now = np.array([plant.GetJointByName(n, hand).get_angle(plant_context)
                      for n in HandModel().finger_joints])
    assert np.abs(q_now).max() > 0.3
    assert np.abs(q_now - q_target).max() < 0.15


def test_arm_station_holds_home_pose():
    station = MakeStation(Scenario(hand="arm"))
    assert station.HasInputPort("arm.desired_state")
    context = station.CreateDefaultContext()
    FixDesiredStatesToDefaults(station, context)
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    palm = plant.GetBodyByName("palm")
    X0 = plant.EvalBodyPoseInWorld(plant_context, palm)
    # Home: the open hand palm-down 25 cm above the table centre.
    assert X0.translation() == pytest.approx([0, 0, 0.25], abs=2e-3)
    assert X0.rotation().matrix()[:, 1] @ [0, 0, 1] > 0.99  # back of the hand up
    Simulator(station, context).AdvanceTo(0.5)
    X = plant.EvalBodyPoseInWorld(plant_context, palm)
    assert np.linalg.norm(X.translation() - X0.translation()) < 1e-3


def test_station_exports_named_ports():
    station = MakeStation(Scenario())
    for name in ("hand.desired_state", "base.desired_state"):
        assert station.HasInputPort(name)
    for name in ("state", "hand.state", "body_poses", "contact_results", "query_object"):
        assert station.HasOutputPort(name)
    assert station.GetInputPort("hand.desired_state").size() == 40


def test_scenario_yaml_round_trip_and_errors():
    scenario = Scenario(hand="arm", palm_translation=[0.1, 0.0, 0.3])
    scenario.plant_config.time_step = 0.005
    again = Scenario.from_yaml(scenario.to_yaml())
    assert again.hand == "arm" and again.palm_translation == [0.1, 0.0, 0.3]
    assert again.plant_config.time_step == 0.005
    assert again.plant_config.discrete_contact_approximation == "sap"
    with pytest.raises(ScenarioError, match="unknown hand variant"):
        MakeStation(Scenario(hand="left"))
    with pytest.raises(ScenarioError, match="sap"):
        MakeStation(Scenario(plant_config=MultibodyPlantConfig(
            time_step=0.01, discrete_contact_approximation="lagged")))
    with pytest.raises(ScenarioError, match="finger_positions needs 22"):
        MakeStation(Scenario(finger_positions=[0.0] * 3))
    with pytest.raises(ScenarioError, match="invalid scenario YAML"):
        Scenario.from_yaml("hand: floating\nno_such_field: 1\n")


@pytest.mark.parametrize("hand", ["floating", "arm"])
def test_the_palm_yields_under_a_push_as_little_on_the_arm_as_on_the_floating_base(hand):
    # A squeeze whose finger forces do not balance pushes on the palm; a soft arm let it
    # yield millimetres, which moved the objects out of the grasp. 10 N along each axis
    # must move the palm less than 1 mm once it settles, on either variant.
    station = MakeStation(Scenario(hand=hand))
    plant = station.GetSubsystemByName("plant")
    palm = plant.GetBodyByName("palm")
    for axis in np.eye(3):
        context = station.CreateDefaultContext()
        FixDesiredStatesToDefaults(station, context)
        plant_context = plant.GetMyContextFromRoot(context)
        p0 = plant.EvalBodyPoseInWorld(plant_context, palm).translation()
        push = ExternallyAppliedSpatialForce()
        push.body_index = palm.index()
        push.p_BoBq_B = np.zeros(3)
        push.F_Bq_W = SpatialForce(np.zeros(3), 10.0 * axis)
        plant.get_applied_spatial_force_input_port().FixValue(plant_context, [push])
        Simulator(station, context).AdvanceTo(1.0)
        moved = plant.EvalBodyPoseInWorld(plant_context, palm).translation() - p0
        assert moved @ axis > 0  # it was pushed, and yields the way it was pushed
        assert 1000 * np.linalg.norm(moved) < 1.0, (hand, axis, 1000 * moved)
