"""Short lift episodes on fixture pre-grasps with the three controllers, and observations."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from pydrake.all import RigidTransform, RotationMatrix, Simulator

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.controller_config import (
    ControllerConfigError,
    LiftControllerConfig,
)
from mgdrake.lifting.observations import (
    ObservationBuilder,
    ObservationGoals,
    ObservationLayout,
)
from mgdrake.lifting.perturbation import Perturbation
from systems.lift_episode import BuildEpisode, EpisodeTask, RunLiftEpisode
from systems.lifting_station import LiftingStationPlant

FIXTURE = Path(__file__).parent / "data" / "pregrasps_small.yaml"
SINGLE_CUBE, CUBE_AND_CYLINDER = 0, 4  # fixture records


@pytest.fixture(scope="module")
def pregrasps():
    return LoadPreGrasps(FIXTURE)


def _Task(pregrasp, controller: str) -> EpisodeTask:
    return EpisodeTask(pregrasp=pregrasp, controller=LiftControllerConfig(controller=controller),
                       perturbation=Perturbation.Identity(len(pregrasp.scene.objects)))


def test_model_based_controller_lifts_a_single_object(pregrasps):
    result = RunLiftEpisode(_Task(pregrasps[SINGLE_CUBE], "model_based"))
    assert result.success
    assert result.lift_heights_m[0] > 0.12  # the palm rose 15 cm


def test_squeeze_lifts_two_objects_and_the_direct_lift_drops_them(pregrasps):
    squeeze = RunLiftEpisode(_Task(pregrasps[CUBE_AND_CYLINDER], "squeeze"))
    assert squeeze.success and squeeze.objects_lifted == 2
    direct = RunLiftEpisode(_Task(pregrasps[CUBE_AND_CYLINDER], "direct"))
    assert not direct.success and direct.min_height_m < 0.01  # DFC contacts sit off the surface


def test_arm_mounted_hand_lifts_by_differential_ik_and_reports_unreachable_grasps(pregrasps):
    task = _Task(pregrasps[SINGLE_CUBE], "squeeze")
    task.hand = "arm"
    result = RunLiftEpisode(task)
    assert result.success and result.error is None
    # The pair's palm pose lifted 2.5 m past the arm's base: beyond its reach.
    pair = pregrasps[CUBE_AND_CYLINDER]
    far = dataclasses.replace(pair, palm_translation=[*pair.palm_translation[:2], 2.5])
    task = _Task(far, "squeeze")
    task.hand = "arm"
    result = RunLiftEpisode(task)
    assert not result.success and result.error.startswith("UnreachableError"), result.error
    assert "beyond its reach" in result.error


def test_controller_is_a_50_hz_discrete_update_and_observations_follow_table_one(pregrasps):
    pregrasp = pregrasps[CUBE_AND_CYLINDER]
    episode = BuildEpisode(_Task(pregrasp, "model_based"))
    diagram, context, duration = episode.diagram, episode.context, episode.end_s
    assert duration == pytest.approx(1.8)
    controller = diagram.GetSubsystemByName("controller")
    for i in range(controller.num_output_ports()):
        assert not controller.HasDirectFeedthrough(i)  # outputs read the discrete state
    assert {controller.get_output_port(i).get_name()
            for i in range(controller.num_output_ports())} == {
        "hand.desired_state", "base.desired_state", "action"}
    Simulator(diagram, context).AdvanceTo(0.3)  # squeezed, not yet lifted

    plant = LiftingStationPlant(diagram.GetSubsystemByName("lifting_station"))
    builder = ObservationBuilder(plant, object_names=pregrasp.scene.InstanceNames(),
                                 goals=ObservationGoals.FromPreGrasp(pregrasp),
                                 variant="teacher")
    obs = builder.Compute(
        plant.GetMyContextFromRoot(context),
        contact_results=diagram.GetOutputPort("contact_results").Eval(context),
        hand_command=controller.GetOutputPort("hand.desired_state").Eval(
            controller.GetMyContextFromRoot(context)),
        last_action=diagram.GetOutputPort("action").Eval(context))
    assert builder.size == 22 * 3 + 30 + 12 + 24 + 44 + 6 + 2 * (12 + 6 + 6) == len(obs["vector"])
    assert np.abs(obs["joint_residues"]).max() < 0.5  # the squeeze moved the fingers a little
    assert np.abs(obs["orientation_residue"]).max() < 0.01  # the palm holds its orientation
    assert np.linalg.norm(obs["fingertip_wrenches"]) > 0.1  # fingertips are pressing
    for i in range(2):  # objects still where the pre-grasp put them, relative to the palm
        assert np.abs(obs[f"object_{i}_residue"][:3]).max() < 0.01
    student = ObservationLayout("student", 2)
    assert sum(size for _, size in student) == builder.size - 2 * 24
    assert not any(name.startswith("object") for name, _ in student)


def test_bad_controller_configs_are_rejected():
    with pytest.raises(ControllerConfigError, match="unknown controller"):
        LiftControllerConfig(controller="grab").Validate()
    with pytest.raises(ControllerConfigError, match="invalid"):
        LiftControllerConfig.from_yaml("controller: squeeze\nno_such_field: 1\n")
    config = LiftControllerConfig.from_yaml("controller: squeeze\nsqueeze_offset_rad: 0.5\n")
    assert config.squeeze_offset_rad == 0.5 and config.lift_height_m == 0.15


def test_surface_normals_match_the_planned_ones_and_ignore_a_turn_about_the_cylinders_axis(
        pregrasps):
    """``contact_normals: surface``: at the pre-grasp the surface normals nearest the contacts
    are the planned ones (to the surface sample's spacing); with the cylinder turned 30
    degrees about its axis the planned normals turn with it and the surface ones do not."""
    pregrasp = pregrasps[CUBE_AND_CYLINDER]
    task = EpisodeTask(pregrasp=pregrasp,
                       controller=LiftControllerConfig(contact_normals="surface"),
                       perturbation=Perturbation.Identity(2))
    episode = BuildEpisode(task)
    lifter, plant = episode.lifter, episode.plant
    context = lifter._context  # the controller's own model, at the pre-grasp
    planned = lifter._NormalsInWorld(context)
    (geometry, body, _, links) = lifter._objects[1]
    assert geometry.body_name == "cylinder"
    X_WO = plant.EvalBodyPoseInWorld(context, plant.get_body(body))
    p_W = np.array([plant.EvalBodyPoseInWorld(context, plant.get_body(link)).multiply(p)
                    for link, p in zip(links, geometry.p_L)])
    surface = lifter._SurfaceNormalsInWorld(1, X_WO, p_W)
    assert np.degrees(np.arccos(np.clip(np.sum(surface * planned[1], axis=1), -1, 1))).max() < 15
    turned = X_WO @ RigidTransform(RotationMatrix.MakeZRotation(np.radians(30.0)))
    turned_planned = (turned.rotation().matrix() @ geometry.n_O.T).T
    turned_surface = lifter._SurfaceNormalsInWorld(1, turned, p_W)
    assert np.degrees(np.arccos(np.clip(np.sum(turned_planned * planned[1], axis=1),
                                        -1, 1))).max() > 20
    assert np.abs(turned_surface - surface).max() < 0.2
    with pytest.raises(ControllerConfigError, match="contact_normals"):
        LiftControllerConfig(contact_normals="guessed").Validate()


def test_link_normals_are_the_planned_ones_at_the_pregrasp_and_turn_with_their_links(
        pregrasps):
    """``contact_normals: link``: at the pre-grasp each contact's normal is the planned one;
    with the object moved and turned 30 degrees they stay put (they do not read the object's
    pose), and with a finger bent they turn with its link."""
    pregrasp = pregrasps[CUBE_AND_CYLINDER]
    task = EpisodeTask(pregrasp=pregrasp, controller=LiftControllerConfig(contact_normals="link"),
                       perturbation=Perturbation.Identity(2))
    lifter = BuildEpisode(task).lifter
    plant = lifter._plant
    context = lifter._context  # the controller's own model, at the pre-grasp
    planned, linked = lifter._NormalsInWorld(context), lifter._LinkNormalsInWorld(context)
    for n_planned, n_linked in zip(planned, linked):
        assert n_linked == pytest.approx(n_planned, abs=1e-12)
    (geometry, body, _, links) = lifter._objects[1]
    moved = context.Clone()
    X_WO = plant.EvalBodyPoseInWorld(moved, plant.get_body(body))
    plant.SetFreeBodyPose(moved, plant.get_body(body), X_WO @ RigidTransform(
        RotationMatrix.MakeZRotation(np.radians(30.0)), [0.01, 0.0, 0.0]))
    assert lifter._LinkNormalsInWorld(moved)[1] == pytest.approx(linked[1], abs=1e-12)
    assert np.abs(lifter._NormalsInWorld(moved)[1] - planned[1]).max() > 0.3
    # A finger joint bent: the normals of that finger's contacts turn with its links, the
    # others stay.
    names = geometry.links
    finger = next(name for name in names if name.startswith(("ff", "mf", "rf", "lf")))
    joint = plant.GetJointByName(finger[:2].upper() + "J3")
    bent = context.Clone()
    joint.set_angle(bent, joint.get_angle(bent) + 0.3)
    turned = lifter._LinkNormalsInWorld(bent)[1]
    for k, name in enumerate(names):
        angle = np.degrees(np.arccos(np.clip(turned[k] @ linked[1][k], -1, 1)))
        assert (angle > 3.0) if name.startswith(finger[:2]) else (angle < 1e-6)
