"""The model-based controller on the objects' poses as the cameras estimate them."""

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest
from cpu_contention import CpuContention
from pydrake.all import RigidTransform, Simulator

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.pipeline.run import LoadPipelineScenario
from mgdrake.scene import ScenarioError
from systems.episode_funnel import RecordEpisode
from systems.lift_controller import LiftController
from systems.lift_episode import BuildLiftEpisode, EpisodeConfigError
from systems.lifting_station import LoadLiftingStationConfig
from systems.object_pose_estimator import (
    ObjectNotEstimableWarning,
    ObjectPoseEstimatorConfig,
)

FIXTURE = Path(__file__).parent / "data" / "pregrasps_small.yaml"
CUBE_AND_CYLINDER = 4  # fixture record


@pytest.fixture(scope="module")
def pregrasp():
    return LoadPreGrasps(FIXTURE)[CUBE_AND_CYLINDER]


def _Moved(pregrasp) -> Perturbation:
    """Both objects 4 mm off their planned places and the cube turned by 8 degrees (a
    placement error the plan never saw)."""
    moved = Perturbation.Identity(len(pregrasp.scene.objects))
    return dataclasses.replace(moved, offsets_m=[[0.004, 0.0], [0.0, -0.004]],
                               yaws_deg=[8.0, 0.0])


def _Episode(pregrasp, object_poses: str, estimator=None):
    return BuildLiftEpisode(pregrasp=pregrasp, hand="floating",
                            controller=LiftControllerConfig(object_poses=object_poses),
                            perturbation=_Moved(pregrasp), pose_estimator=estimator,
                            station_config=LoadLiftingStationConfig("WithCameras"))


def test_estimated_poses_track_the_moved_objects_and_lift_like_the_true_ones(pregrasp):
    privileged = RecordEpisode(_Episode(pregrasp, "privileged"), period_s=0.1)
    episode = _Episode(pregrasp, "estimated")
    estimated = RecordEpisode(episode, period_s=0.1)
    assert privileged.success and estimated.success
    # The tracker saw where the objects were at the squeeze's end, its last estimate (what
    # the plan did not know of).
    tracker = episode.diagram.GetSubsystemByName("object_pose_tracker")
    estimates = tracker.GetOutputPort("object_pose_estimates").Eval(
        tracker.GetMyContextFromRoot(episode.context))
    squeezed = int(np.searchsorted(estimated.times_s, LiftControllerConfig().squeeze_s - 1e-9))
    for estimate, X_true in zip(estimates, estimated.X_WO[squeezed]):
        assert estimate.estimable
        assert np.linalg.norm(estimate.X_WO.translation() - X_true.translation()) < 1e-3


def test_a_camera_episode_repeats_bit_for_bit_on_busy_cores(pregrasp):
    """The same estimated-pose lift twice, the second while other threads share the cores:
    the same final state to the last bit. With open3d's ICP on two threads the two differed
    (the order of its correspondences changed a fit's last bits, and the closed loop grew
    that into micrometres: the main job's heights differed in the sixth decimal)."""

    def FinalState():
        episode = _Episode(pregrasp, "estimated")
        Simulator(episode.diagram, episode.context).AdvanceTo(episode.end_s)
        return episode.plant.GetPositionsAndVelocities(
            episode.plant.GetMyContextFromRoot(episode.context))

    first = FinalState()
    with CpuContention(threads=2):
        second = FinalState()
    assert first.tobytes() == second.tobytes(), np.abs(first - second).max()


def test_the_controller_reads_the_estimates(pregrasp):
    """One update of the controller, 0.1 s into the squeeze, at the same plant state: on the
    true poses given as estimates it commands exactly what the privileged controller does;
    on poses 2 cm off, something else."""
    episode = _Episode(pregrasp, "privileged")
    Simulator(episode.diagram, episode.context).AdvanceTo(0.1)
    plant = episode.plant
    x = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(episode.context))
    X_true = [plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(episode.context), b)
              for b in episode.object_bodies]
    q_start = episode.lifter._plant.GetPositions(episode.lifter._context)

    def Targets(object_poses: str, X_WO) -> np.ndarray:
        controller = LiftController(plant, pregrasp=pregrasp, hand_variant="floating",
                                    config=LiftControllerConfig(object_poses=object_poses),
                                    q_start=q_start)
        context = controller.CreateDefaultContext()
        context.SetTime(0.1)
        controller.GetInputPort("state").FixValue(context, x)
        controller.GetInputPort("object_poses").FixValue(context, X_WO)
        return controller.EvalUniquePeriodicDiscreteUpdate(context).get_vector().value()

    privileged = Targets("privileged", X_true)
    np.testing.assert_allclose(Targets("estimated", X_true), privileged, atol=1e-9)
    off = [X.multiply(RigidTransform([0.02, 0.0, 0.0])) for X in X_true]
    assert np.abs(Targets("estimated", off) - privileged).max() > 1e-3
    assert np.abs(Targets("privileged", off) - privileged).max() == 0.0


def test_objects_the_tracker_cannot_see_fall_back_to_their_planned_poses(pregrasp):
    """Not estimable (here: a tracker that needs more points than any camera gives): a
    warning, the planned poses, and the episode runs to its end."""
    episode = BuildLiftEpisode(
        pregrasp=pregrasp, hand="floating",
        controller=LiftControllerConfig(object_poses="estimated"),
        perturbation=_Moved(pregrasp),
        pose_estimator=ObjectPoseEstimatorConfig(min_points=10**9),
        station_config=LoadLiftingStationConfig("WithCameras"))
    with pytest.warns(ObjectNotEstimableWarning, match="not estimable"):
        record = RecordEpisode(episode, period_s=0.1)
    assert record.times_s[-1] == pytest.approx(episode.end_s)
    tracker = episode.diagram.GetSubsystemByName("object_pose_tracker")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        estimates = tracker.GetOutputPort("object_pose_estimates").Eval(
            tracker.GetMyContextFromRoot(episode.context))
    assert not any(e.estimable for e in estimates)
    # The planned poses, moved with the palm over the squeeze (the tracker carries its
    # seeds with the hand): the floating palm settles by about a millimetre there.
    for estimate, planned in zip(estimates, pregrasp.scene.objects):
        assert np.linalg.norm(estimate.X_WO.translation() - planned.X_WO.translation()) < 2e-3


def test_estimated_poses_need_the_cameras(pregrasp):
    with pytest.raises(EpisodeConfigError, match="cameras"):
        BuildLiftEpisode(pregrasp=pregrasp, hand="floating",
                         controller=LiftControllerConfig(object_poses="estimated"))
    with pytest.raises(ScenarioError, match="object_poses"):
        LoadPipelineScenario("Default", text="{lift: {cameras: false}}").Validate()
    assert LoadPipelineScenario("Default").lift.object_poses == "estimated"


def _TrackerAfterLift(pregrasp, track_through_lift: bool):
    """(the tracker's object_poses, its stored estimates, the true poses) at the episode's end."""
    episode = BuildLiftEpisode(
        pregrasp=pregrasp, hand="floating", perturbation=_Moved(pregrasp),
        controller=LiftControllerConfig(object_poses="estimated",
                                        track_through_lift=track_through_lift),
        station_config=LoadLiftingStationConfig("WithCameras"))
    record = RecordEpisode(episode, period_s=0.1)
    assert record.success
    tracker = episode.diagram.GetSubsystemByName("object_pose_tracker")
    context = tracker.GetMyContextFromRoot(episode.context)
    return (tracker.GetOutputPort("object_poses").Eval(context),
            tracker.GetOutputPort("object_pose_estimates").Eval(context), record.X_WO[-1])


def test_the_trackers_poses_rise_with_the_palm_and_tracking_through_the_lift_sees_them():
    """After a 15 cm lift the tracker reports the held objects where the hand took them: the
    squeeze's estimates carried with the palm (within the objects' slip in the hand), or,
    tracking through the lift, a fit at the top (to a millimetre and a half)."""
    pregrasp = LoadPreGrasps(FIXTURE)[CUBE_AND_CYLINDER]
    carried, squeezed, truth = _TrackerAfterLift(pregrasp, track_through_lift=False)
    for X, estimate, X_true in zip(carried, squeezed, truth):
        assert X_true.translation()[2] - estimate.X_WO.translation()[2] > 0.1  # at the table
        assert np.linalg.norm(X.translation() - X_true.translation()) < 0.02  # 1.2 cm slip
    tracked, last, truth = _TrackerAfterLift(pregrasp, track_through_lift=True)
    for X, estimate, X_true in zip(tracked, last, truth):
        assert estimate.estimable
        assert np.linalg.norm(estimate.X_WO.translation() - X_true.translation()) < 1.5e-3
        assert np.linalg.norm(X.translation() - X_true.translation()) < 1.5e-3


def test_the_scenarios_tracking_period_and_fit_settings_reach_the_controllers_tracker(pregrasp):
    """``lift.pose_update_period_s`` sets the controller's tracking period (by default the
    pipeline tracks at the control rate through the lift), and the ``acquisition.estimator``
    settings its tracker's fit."""
    lift = LoadPipelineScenario("Default").lift.ControllerConfig()
    assert (lift.pose_update_period_s, lift.track_through_lift) == (1.0 / lift.rate_hz, True)
    scenario = LoadPipelineScenario("Default", text=(
        "{lift: {pose_update_period_s: 0.05}, acquisition: {estimator: "
        "{revolution_turn: fit, min_points: 40}}}"))
    controller = scenario.lift.ControllerConfig()
    assert controller.pose_update_period_s == 0.05
    episode = BuildLiftEpisode(pregrasp=pregrasp, hand="floating", controller=controller,
                               tracker_estimator=scenario.acquisition.estimator,
                               station_config=LoadLiftingStationConfig("WithCameras"))
    tracker = episode.diagram.GetSubsystemByName("object_pose_tracker").config
    assert (tracker.update_period_s, tracker.revolution_turn, tracker.min_points) == (
        0.05, "fit", 40)
    default = BuildLiftEpisode(pregrasp=pregrasp, hand="floating", controller=dataclasses.replace(
        controller, pose_update_period_s=0.1), station_config=LoadLiftingStationConfig(
        "WithCameras")).diagram.GetSubsystemByName("object_pose_tracker").config
    assert (default.update_period_s, default.revolution_turn, default.min_points) == (
        0.1, "seed", ObjectPoseEstimatorConfig().min_points)
