"""The model package parses offline and matches the Shadow Hand and UR10e references."""

import math

import numpy as np
import pytest
from pydrake.all import (
    AddMultibodyPlant,
    DiagramBuilder,
    LoadModelDirectives,
    MultibodyPlant,
    MultibodyPlantConfig,
    ProcessModelDirectives,
)

from mgdrake.robot import PACKAGE_DIR, AddRobot, MakeParser

# Joint limits [rad] and effort limits [N m] from the Shadow Hand's published tables (read off the OpenAI MJCF)
# (None: the coupled distal joints have no actuator).
HAND_JOINTS = {
    "WRJ1": (-0.489, 0.14, 4.785), "WRJ0": (-0.698, 0.489, 2.175),
    **{f"{f}J3": (-0.349, 0.349, 0.9) for f in ("FF", "MF", "RF", "LF")},
    **{f"{f}J2": (0.0, 1.571, 0.9) for f in ("FF", "MF", "RF", "LF")},
    **{f"{f}J1": (0.0, 1.571, 0.7245) for f in ("FF", "MF", "RF", "LF")},
    **{f"{f}J0": (0.0, 1.571, None) for f in ("FF", "MF", "RF", "LF")},
    "LFJ4": (0.0, 0.785, 0.9), "THJ4": (-1.047, 1.047, 2.3722), "THJ3": (0.0, 1.222, 1.45),
    "THJ2": (-0.209, 0.209, 0.99), "THJ1": (-0.524, 0.524, 0.99), "THJ0": (-1.571, 0.0, 0.81),
}


def _sap_plant() -> MultibodyPlant:
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=0.01, discrete_contact_approximation="sap", contact_model="point"), builder)
    return plant


@pytest.mark.parametrize("urdf", sorted((PACKAGE_DIR / "urdf").glob("*.urdf")), ids=lambda p: p.name)
def test_every_model_file_parses(urdf):
    plant = _sap_plant()
    instances = MakeParser(plant).AddModels(str(urdf))
    plant.Finalize()
    assert len(instances) == 1 and plant.num_bodies() > 1


@pytest.mark.parametrize("directive", sorted(PACKAGE_DIR.glob("*.dmd.yaml")), ids=lambda p: p.name)
def test_every_directive_parses(directive):
    plant = _sap_plant()
    parser = MakeParser(plant)
    added = ProcessModelDirectives(LoadModelDirectives(str(directive)), parser)
    plant.Finalize()
    assert added


def test_hand_joints_limits_couplers_and_actuators(floating_diagram):
    _, plant = floating_diagram
    hand = plant.GetModelInstanceByName("shadow_hand")
    joints = [plant.get_joint(i) for i in plant.GetJointIndices(hand)]
    revolute = [j for j in joints if j.type_name() == "revolute"]
    assert sorted(j.name() for j in revolute) == sorted(HAND_JOINTS)
    actuated = {plant.get_joint_actuator(i).joint().name(): plant.get_joint_actuator(i)
                for i in plant.GetJointActuatorIndices(hand)}
    assert len(actuated) == 20
    for j in revolute:
        lower, upper, effort = HAND_JOINTS[j.name()]
        assert j.position_lower_limits()[0] == pytest.approx(lower)
        assert j.position_upper_limits()[0] == pytest.approx(upper)
        if effort is None:
            assert j.name() not in actuated
        else:
            actuator = actuated[j.name()]
            assert actuator.effort_limit() == pytest.approx(effort)
            assert actuator.has_controller()
            assert actuator.default_rotor_inertia() == pytest.approx(
                0.005 if j.name().startswith("WR") else 0.001)
        assert j.default_damping() == pytest.approx(0.5 if j.name().startswith("WR") else 0.1)
    # The only constraints are the four J0 = J1 couplers (from URDF <mimic>).
    assert plant.num_constraints() == 4
    for f in ("FF", "MF", "RF", "LF"):
        assert plant.HasFrameNamed(f"{f.lower()}tip", hand)
    assert plant.HasFrameNamed("thtip", hand)
    # The hand below the mount weighs 4.91 kg in the reference.
    mass = sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(hand))
    assert mass == pytest.approx(4.91, abs=0.02)


def test_ur10e_joints_and_speeds():
    plant = _sap_plant()
    AddRobot(plant, hand="arm")
    plant.Finalize()
    arm = plant.GetModelInstanceByName("ur10e")
    joints = [plant.get_joint(i) for i in plant.GetJointIndices(arm)
              if plant.get_joint(i).num_positions() == 1]
    assert len(joints) == 6 and plant.num_actuators(arm) == 6
    speeds = np.array([j.velocity_upper_limits()[0] for j in joints])
    np.testing.assert_allclose(np.degrees(speeds), [120, 120, 180, 180, 180, 180])
    assert joints[2].position_upper_limits()[0] == pytest.approx(math.pi)
    # Reach: the flange at the DH zero pose lies 0.6127 + 0.57155 + 0.11655 m from the pan axis
    # in the horizontal plane (standard DH), i.e. within the UR10e's 1.3 m reach.
    context = plant.CreateDefaultContext()
    X = plant.CalcRelativeTransform(context, plant.GetFrameByName("ur_base"),
                                    plant.GetFrameByName("flange"))
    assert np.hypot(*X.translation()[:2]) == pytest.approx(
        math.hypot(0.6127 + 0.57155, 0.17415 + 0.11655), abs=1e-6)


def test_open_hand_rest_pose_has_no_self_contact(floating_diagram):
    diagram, plant = floating_diagram
    context = plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
    query = plant.get_geometry_query_input_port().Eval(context)
    inspector = query.inspector()
    hand = plant.GetModelInstanceByName("shadow_hand")
    hand_geometries = set()
    for b in plant.GetBodyIndices(hand):
        hand_geometries.update(plant.GetCollisionGeometriesForBody(plant.get_body(b)))
    candidates = [(a, b) for a, b in inspector.GetCollisionCandidates()
                  if a in hand_geometries and b in hand_geometries]
    # The 18 distinct MJCF pairs; the palm pair covers both palm boxes.
    assert len(candidates) == 19
    for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance=0.05):
        if pair.id_A in hand_geometries and pair.id_B in hand_geometries:
            assert pair.distance > 0.0005, (inspector.GetName(pair.id_A), inspector.GetName(pair.id_B))
