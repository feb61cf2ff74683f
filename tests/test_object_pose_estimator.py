"""ObjectPoseEstimator: recovers perturbed object poses from the cameras, flags hidden objects.

One station (the cube + cylinder pre-grasp of ``tests/data/pregrasps_small.yaml``, the hand in
view, three 160x120 cameras) serves every test; each test gets its own context.
"""

import dataclasses

import numpy as np
import pytest
from cpu_contention import CpuContention
from pydrake.all import AngleAxis, DiagramBuilder, RigidTransform, RotationMatrix, Simulator

from mgdrake.errors import MgdrakeError
from mgdrake.lifting.perturbation import Perturbation, PerturbScene
from mgdrake.objects.registry import GetObjectSpec
from mgdrake.station import FixDesiredStatesToDefaults
from systems.lift_episode import EpisodeScenario
from systems.lifting_station import (
    LiftingStationConfig,
    LiftingStationPlant,
    LoadLiftingStationConfig,
    MakeLiftingStation,
)
from systems.object_pose_estimator import (
    AddObjectPoseEstimator,
    FitObjectPose,
    FitQuality,
    ObjectModel,
    ObjectNotEstimableWarning,
    ObjectPoseEstimator,
    ObjectPoseEstimatorConfig,
    PoseEstimationError,
    RotationTowardsSeed,
    TurnLikeSeed,
)

# A few millimetres and degrees off the plan, as the lifting protocol's perturbations are.
PERTURBATION = Perturbation(offsets_m=[[0.004, -0.003], [-0.003, 0.0035]], yaws_deg=[4.0, -3.0],
                            friction=None, mass_scale=[1.0, 1.0])


def _Errors(X_est: RigidTransform, X_true: RigidTransform, *, axisymmetric: bool):
    """(position error [mm], rotation error [deg]); for an object symmetric about its z axis,
    the angle between the axes (a turn about the axis changes nothing)."""
    position = 1e3 * np.linalg.norm(X_est.translation() - X_true.translation())
    if axisymmetric:
        z_est, z_true = X_est.rotation().col(2), X_true.rotation().col(2)
        return position, np.degrees(np.arccos(np.clip(z_est @ z_true, -1, 1)))
    R = X_true.rotation().inverse() @ X_est.rotation()
    return position, np.degrees(RotationMatrix(R).ToAngleAxis().angle())


def _Build(pregrasp, config: ObjectPoseEstimatorConfig | None = None):
    """(diagram, station, estimator): the perturbed scene in the station, the plan as seeds."""
    station_config = LoadLiftingStationConfig("WithCameras")
    station_config.station = EpisodeScenario(pregrasp, PERTURBATION, hand="floating")
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("lifting_station", MakeLiftingStation(station_config))
    estimator = AddObjectPoseEstimator(builder, lifting_station=station, config=station_config,
                                       scene=pregrasp.scene, estimator_config=config)
    return builder.Build(), station, estimator


@pytest.fixture(scope="module")
def setup(pregrasp):
    return _Build(pregrasp)


def _SimulatedContext(diagram, station, duration_s: float = 0.03):
    """A context after a short simulation with the hand held at its pre-grasp."""
    context = diagram.CreateDefaultContext()
    inner = station.GetSubsystemByName("station")
    FixDesiredStatesToDefaults(inner, inner.GetMyMutableContextFromRoot(context))
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(duration_s)
    return simulator.get_mutable_context()


def test_recovers_perturbed_poses_with_the_hand_in_view(setup, pregrasp):
    diagram, station, estimator = setup
    context = _SimulatedContext(diagram, station)
    plant = LiftingStationPlant(station)
    plant_context = plant.GetMyContextFromRoot(context)
    estimates = estimator.GetOutputPort("object_pose_estimates").Eval(
        estimator.GetMyContextFromRoot(context))
    poses = estimator.GetOutputPort("object_poses").Eval(estimator.GetMyContextFromRoot(context))
    assert [e.name for e in estimates] == ["cube", "cylinder"] == estimator.object_names()
    for estimate, X_WO, obj in zip(estimates, poses, pregrasp.scene.objects):
        X_true = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName(estimate.name))
        axisymmetric = estimate.name == "cylinder"
        assert estimate.estimable and estimate.num_points >= 30, estimate
        assert estimate.fitness > 0.95 and estimate.rmse_m < 0.5e-3, estimate
        assert X_WO.IsExactlyEqualTo(estimate.X_WO)
        assert estimate.X_WO_seed.IsExactlyEqualTo(obj.X_WO)
        seed_mm, seed_deg = _Errors(obj.X_WO, X_true, axisymmetric=False)
        mm, deg = _Errors(estimate.X_WO, X_true, axisymmetric=axisymmetric)
        assert seed_mm > 3.0 and (axisymmetric or seed_deg > 2.5)  # the seed is well off
        # Noise-free renders: sub-millimetre, and an order of magnitude closer than the seed.
        assert mm < 0.5 and mm < 0.1 * seed_mm, (estimate.name, mm, seed_mm)
        assert deg < 0.5, (estimate.name, deg)


def test_the_fit_repeats_bit_for_bit_on_busy_cores(setup, pregrasp):
    """The same frames, fitted again and again while other threads share the cores, give one
    result: with open3d's ICP on two threads, 2-7 of 200 fits differed this way."""
    diagram, station, estimator = setup
    context = _SimulatedContext(diagram, station)
    station_context = station.GetMyContextFromRoot(context)
    images = [tuple(np.asarray(station.GetOutputPort(f"{camera.name}.{image}").Eval(
        station_context).data)[..., 0] for image in ("depth_image", "label_image"))
        for camera in LoadLiftingStationConfig("WithCameras").cameras]
    seeds = [o.X_WO for o in pregrasp.scene.objects]
    results = set()
    with CpuContention():
        for _ in range(300):
            results.add(np.concatenate([e.X_WO.GetAsMatrix4().ravel()
                                        for e in estimator.Estimate(images, seeds)]).tobytes())
    assert len(results) == 1, f"{len(results)} distinct fits of the same frames"


def test_hidden_object_is_not_estimable_and_falls_back_to_its_seed(setup, pregrasp):
    diagram, station, estimator = setup
    context = diagram.CreateDefaultContext()
    plant = LiftingStationPlant(station)
    # Under the table top: no camera sees the cylinder.
    plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(context),
                          plant.GetBodyByName("cylinder"), RigidTransform([0.0, 0.0, -0.3]))
    seeds = [pregrasp.scene.objects[0].X_WO, RigidTransform([0.0, 0.03, 0.026])]
    estimator_context = estimator.GetMyMutableContextFromRoot(context)
    estimator.SetSeedPoses(estimator_context, seeds)
    with pytest.warns(ObjectNotEstimableWarning, match="'cylinder' is not estimable"):
        cube, cylinder = estimator.GetOutputPort("object_pose_estimates").Eval(estimator_context)
    assert not cylinder.estimable and cylinder.num_points == 0
    assert "visible points" in cylinder.reason
    assert cylinder.X_WO.IsExactlyEqualTo(seeds[1])
    poses = estimator.GetOutputPort("object_poses").Eval(estimator_context)
    assert poses[1].IsExactlyEqualTo(seeds[1])
    # The visible cube is still estimated.
    assert cube.estimable and cube.num_points > 30


def test_periodic_update_tracks_from_the_last_estimate(pregrasp):
    diagram, station, estimator = _Build(pregrasp, ObjectPoseEstimatorConfig(update_period_s=0.02))
    context = _SimulatedContext(diagram, station, duration_s=0.03)
    estimator_context = estimator.GetMyContextFromRoot(context)
    estimates = estimator.GetOutputPort("object_pose_estimates").Eval(estimator_context)
    plant = LiftingStationPlant(station)
    for estimate in estimates:
        X_true = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context),
                                           plant.GetBodyByName(estimate.name))
        assert estimate.estimable
        assert _Errors(estimate.X_WO, X_true, axisymmetric=True)[0] < 0.5
    # Two updates ran (t = 0 and 0.02 s): the second started from the first's estimate, not
    # from the plan.
    assert not estimates[0].X_WO_seed.IsExactlyEqualTo(pregrasp.scene.objects[0].X_WO)


def test_bad_input_raises_a_clear_error(setup, pregrasp):
    _, station, estimator = setup
    with pytest.raises(PoseEstimationError, match="one pose per object"):
        estimator.SetSeedPoses(estimator.CreateDefaultContext(), [RigidTransform()])
    seeds = [o.X_WO for o in pregrasp.scene.objects]
    with pytest.raises(PoseEstimationError, match="must both be"):
        estimator.Estimate([(np.ones((48, 64)), np.zeros((48, 64), np.int16))] * 3, seeds)
    with pytest.raises(PoseEstimationError, match="one per camera"):
        estimator.Estimate([], seeds)
    no_cameras = LiftingStationConfig(station=EpisodeScenario(pregrasp, PERTURBATION,
                                                              hand="floating"))
    builder = DiagramBuilder()
    bare = builder.AddNamedSystem("lifting_station", MakeLiftingStation(no_cameras))
    with pytest.raises(PoseEstimationError, match="at least one camera") as error:
        AddObjectPoseEstimator(builder, lifting_station=bare, config=no_cameras)
    assert isinstance(error.value, MgdrakeError)
    cameras = LoadLiftingStationConfig("WithCameras").cameras
    with pytest.raises(PoseEstimationError, match="one pose per object"):
        ObjectPoseEstimator(cameras=cameras, scene=pregrasp.scene, object_labels=[[34], [35]],
                            seed_poses=[RigidTransform()] * 3)
    with pytest.raises(PoseEstimationError, match="at least one camera"):
        ObjectPoseEstimator(cameras=[], scene=pregrasp.scene, object_labels=[[34], [35]])
    with pytest.raises(PoseEstimationError, match="share"):
        ObjectPoseEstimator(cameras=cameras, scene=pregrasp.scene, object_labels=[[34], [34]])
    with pytest.raises(PoseEstimationError, match="update_period_s > 0"):
        ObjectPoseEstimator(cameras=cameras, scene=pregrasp.scene, object_labels=[[34], [35]],
                            carrier=1)
    moved = PerturbScene(pregrasp.scene, PERTURBATION)
    moved.objects = moved.objects[:1]
    with pytest.raises(PoseEstimationError, match="not the station's"):
        AddObjectPoseEstimator(DiagramBuilder(), lifting_station=station,
                               config=LiftingStationConfig(
                                   station=EpisodeScenario(pregrasp, PERTURBATION,
                                                           hand="floating"),
                                   cameras=cameras), scene=moved)


@pytest.mark.parametrize("name, turned_back", [("cylinder", True), ("cube", False)])
def test_a_fit_turned_about_an_axis_the_points_do_not_fix_turns_back_to_its_seed(
        name, turned_back):
    """A fit 20 degrees about the object's z axis from its seed (the truth), the points seen
    from all round: for the cylinder (its axis z) the points fix nothing about that axis and
    the fit takes the seed's rotation; the cube's points fix it, and the fit stays."""
    spec = GetObjectSpec(name)
    model = ObjectModel.FromSpec(spec, num_points=2000, seed=0)
    X_true = RigidTransform(RotationMatrix.MakeXRotation(0.3), [0.01, -0.02, 0.05])
    observed = ObjectModel.FromSpec(spec, num_points=400, seed=1).points
    p_W = observed @ X_true.rotation().matrix().T + X_true.translation()
    X_turned = X_true @ RigidTransform(RotationMatrix.MakeZRotation(np.radians(20.0)))
    config = ObjectPoseEstimatorConfig(rotation_prior_fitness=0.02)
    fit, seed = (X_turned, X_true) if turned_back else (X_true, X_turned)
    X, fitness, _ = RotationTowardsSeed(p_W, model, fit, *FitQuality(p_W, model, fit, config),
                                        seed, config)
    assert fitness > 0.95
    _, deg_from_true = _Errors(X, X_true, axisymmetric=False)
    assert deg_from_true < 0.5
    # Without the prior the fit is left as it is.
    plain = dataclasses.replace(config, rotation_prior_fitness=0.0)
    X_plain, _, _ = FitObjectPose(p_W, model, fit, plain)
    assert _Errors(X_plain, fit, axisymmetric=False)[1] < 0.5


@pytest.mark.parametrize("name, of_revolution", [("bulb", True), ("cylinder", True),
                                                 ("cube", False), ("duck", False)])
def test_an_object_of_revolution_is_found_by_its_axis(name, of_revolution):
    """The bulb and the cylinder (axes along z) are shapes of revolution; the cube and the
    duck are not."""
    model = ObjectModel.FromSpec(GetObjectSpec(name), num_points=2000, seed=0)
    assert (model.revolution is not None) == of_revolution
    if of_revolution:
        assert abs(abs(model.revolution[0][2]) - 1.0) < 1e-6


def test_a_fit_of_an_object_of_revolution_keeps_its_seeds_turn_about_the_axis():
    """Seeded 35 degrees about the bulb's axis and 5 mm from the truth, the fit with
    ``revolution_turn: seed`` lands on the truth's axis and position with the seed's turn;
    turning the truth by the same 35 degrees is exactly what ``TurnLikeSeed`` undoes."""
    spec = GetObjectSpec("bulb")
    model = ObjectModel.FromSpec(spec, num_points=2000, seed=0)
    a_O, p_OA = model.revolution
    X_true = RigidTransform(RotationMatrix.MakeXRotation(1.2), [0.01, -0.02, 0.05])
    observed = ObjectModel.FromSpec(spec, num_points=400, seed=1).points
    p_W = observed @ X_true.rotation().matrix().T + X_true.translation()
    X_turn = RigidTransform(RotationMatrix(AngleAxis(np.radians(35.0), a_O)))
    X_seed = RigidTransform(RotationMatrix(), [0.005, 0.0, 0.0]) @ X_true @ X_turn
    config = ObjectPoseEstimatorConfig(revolution_turn="seed")
    X, fitness, _ = FitObjectPose(p_W, model, X_seed, config)
    assert fitness > 0.95
    position_mm, axis_deg = _Errors(X, X_true, axisymmetric=True)
    assert position_mm < 1.0 and axis_deg < 1.0
    # Its turn is the seed's: relative to the seed, nothing about the axis.
    assert _Errors(TurnLikeSeed(X, X_seed, model.revolution), X, axisymmetric=False)[1] < 1e-6
    assert _Errors(TurnLikeSeed(X_true @ X_turn, X_true, model.revolution), X_true,
                   axisymmetric=False)[1] < 1e-6
    assert _Errors(X, X_true @ X_turn, axisymmetric=False)[1] < 2.0
    with pytest.raises(PoseEstimationError, match="revolution_turn"):
        ObjectPoseEstimatorConfig(revolution_turn="axis").Validate()
