"""``ObjectPoseEstimator``: each object's pose from the station's RGB-D cameras (segment + ICP).

For every object of the scene the estimator

1. segments the object's pixels in each camera by its render label (the cameras'
   ``label_image``: MultibodyPlant labels every visual geometry with its body's index, so each
   object body has its own label; ``ObjectRenderLabels`` reads them from SceneGraph);
2. back-projects those pixels of every camera's depth image into world points (the
   intrinsics and world poses come from the cameras' ``CameraConfig``s);
3. registers a point sample of the object's visual mesh (with the mesh's face normals) to
   that segment with open3d's point-to-plane ICP, coarse to fine, seeded by the planned pose
   (the scene's ``SceneObject.X_WO``) or the last estimate.

An object with fewer than ``min_points`` visible points, or whose fit explains fewer than
``min_fitness`` of them, is reported as not estimable: its pose falls back to the seed and an
``ObjectNotEstimableWarning`` is issued; the estimator never raises for what the cameras see.

The label image is the renderer's ground-truth segmentation. A real cell has no such image:
it needs a segmentation model (instance masks from the RGB image) in its place, and its
masks' errors at the object boundaries will cost accuracy that is not measured here.

Ports:

- inputs ``{camera}.depth_image`` (``ImageDepth32F``) and ``{camera}.label_image``
  (``ImageLabel16I``) for each camera (the lifting station's outputs of the same names);
- input ``body_poses`` (the plant's, ``list[RigidTransform]``), only with a ``carrier``;
- output ``object_poses``: a ``list[RigidTransform]``, X_WO of each object in scene order
  (with a ``carrier``: the last estimates moved with it since they were made);
- output ``object_pose_estimates``: a ``list[ObjectPoseEstimate]`` with the same poses, the
  seeds, the ``estimable`` flag, the fit's fitness and residual and the visible point count.

Use: by default (``update_period_s = 0``) the outputs are computed when evaluated, seeded by
the seed poses held in the estimator's state (the planned poses, or whatever
``SetSeedPoses`` wrote), so evaluating them once at one instant (after a reach, say) costs one
estimate; nothing is rendered or fitted unless something evaluates them. With
``update_period_s > 0`` a periodic update estimates, stores the result and seeds the next
update with it (tracking); the outputs then report the last update's estimate. Objects held
in the hand move with it between updates (a lift carries them 3 cm in 0.1 s, too far for ICP
seeded where they were): given a ``carrier`` body (the palm), each update is seeded by the
last estimates moved with the carrier since, and ``object_poses`` reports them moved with it
up to now, so a tracker stopped at ``stop_time_s`` keeps reporting the held objects where
the hand took them.

Determinism: open3d's ICP gathers its correspondences in a parallel loop and appends each
thread's share in whichever order the threads finish, so with more than one open3d thread
the sums of its normal equations run in a varying order and a fit differs in the last bits
from run to run (on a loaded 2-core machine, 3-7 distinct results of 200 fits of the same
frames); in a closed-loop lift the difference grows to micrometres. The fit therefore runs
with one open3d thread (``SingleOpen3dThread``), which costs nothing measurable here.

Cost at 160x120 with three cameras (``benchmarks/bench_pose_estimation.py``, 2-core CPU):
a median 0.05 s per estimate of two objects without the hand in view, 0.22 s with the hand at
a pre-grasp, almost all of it rendering the six images (the hand's meshes); the fit itself
takes 10-13 ms for both objects.
"""

import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np
import open3d as o3d
from pydrake.all import (
    AbstractValue,
    AngleAxis,
    CameraConfig,
    Context,
    Diagram,
    DiagramBuilder,
    EventStatus,
    ImageDepth32F,
    ImageLabel16I,
    LeafSystem,
    RenderLabel,
    RigidTransform,
    RotationMatrix,
    State,
)
from scipy.spatial import cKDTree

from mgdrake.errors import MgdrakeError
from mgdrake.objects import ObjectSpec, SampleSurfacePointsAndNormals
from mgdrake.objects.revolution import RevolutionAxis, TurnAboutAxis, TurnAboutAxisAngle
from mgdrake.scene import TabletopScene
from systems.cameras import CameraPoseInWorld
from systems.lifting_station import LiftingStationConfig, LiftingStationPlant

# Labels the renderer reserves (empty pixels, unlabelled geometry, ...): never an object's.
_RESERVED_LABELS = {int(RenderLabel.kEmpty), int(RenderLabel.kDoNotRender),
                    int(RenderLabel.kDontCare), int(RenderLabel.kUnspecified)}
# Where an object of revolution's turn about its axis comes from (ObjectPoseEstimatorConfig).
REVOLUTION_TURNS = ("fit", "seed")


class PoseEstimationError(MgdrakeError, ValueError):
    """The pose estimator cannot be built or seeded as asked (no cameras, wrong seeds...)."""


class ObjectNotEstimableWarning(UserWarning):
    """An object's pose could not be estimated; its seed pose is reported instead."""


@dataclass
class ObjectPoseEstimatorConfig:
    """How the estimator segments, samples and fits.

    Attributes:
        min_points: fewest visible points (all cameras together) an object needs to be
            estimated; fewer: not estimable, the seed pose is reported. A 4 cm object seen
            unoccluded by the three 160x120 cameras gives 250-350 points.
        min_fitness: least share of the visible points that must be inliers of the fitted
            model; less: the fit is not trusted and the seed is reported.
        inlier_distance_m: a point is an inlier when it lies within this distance of the
            fitted model's surface (measured to the tangent plane of its nearest model
            point, so the sample's spacing does not count) [m].
        model_points: points sampled on the object's visual mesh (the ICP target).
        correspondence_distances_m: ICP's largest point-to-model distance at each stage,
            coarse to fine [m]; the first must exceed the seed's surface error (a 5 mm,
            5 deg seed moves a 4 cm object's surface by up to about 7 mm).
        max_iterations: ICP iterations per stage.
        update_period_s: 0: estimate when an output is evaluated; > 0: estimate in a periodic
            update of this period, seeded by the previous estimate [s].
        start_time_s: periodic updates start at this simulation time (before it the outputs
            report the seeds, as not estimated; a tracker for the lift need not render
            during the reach) [s].
        stop_time_s: periodic updates stop at this simulation time (None: never); the
            outputs then keep the last estimate [s].
        sample_seed: seed of the mesh sample (so estimates are repeatable).
        rotation_prior_fitness: a fit's rotation is turned back towards its seed's while it
            explains at most this share fewer points (0: the fit as ICP leaves it); see
            ``FitObjectPose``. Off by default: at 0.02 the estimated-pose lift gained
            nothing on the transfer benchmark's tuning scenes (``benchmarks/RESULTS.md``).
        revolution_turn: for an object shaped by revolution about an axis (a bulb, a pear,
            a cylinder: ``ObjectModel.revolution``), whose turn about that axis no view
            fixes: "fit" takes the turn ICP leaves, "seed" keeps the seed's (the planned
            pose's, carried with the palm when tracking) and takes only the rest of the
            fit's rotation (``TurnLikeSeed``); "seed" by default: with it and tracking at
            the control rate, the lift on the estimates matched the true poses' on the
            transfer benchmark (``benchmarks/RESULTS.md``).
    """

    min_points: int = 30
    min_fitness: float = 0.8
    inlier_distance_m: float = 0.002
    model_points: int = 2000
    correspondence_distances_m: list[float] = field(
        default_factory=lambda: [0.012, 0.006, 0.003, 0.0015])
    max_iterations: int = 30
    update_period_s: float = 0.0
    start_time_s: float = 0.0
    stop_time_s: float | None = None
    sample_seed: int = 0
    rotation_prior_fitness: float = 0.0
    revolution_turn: str = "seed"

    def Validate(self) -> "ObjectPoseEstimatorConfig":
        """Returns self, or raises PoseEstimationError naming the bad field."""
        if self.min_points < 6:
            # Point-to-plane ICP solves for 6 unknowns; fewer points cannot constrain them.
            raise PoseEstimationError(f"min_points must be >= 6, got {self.min_points}")
        if not 0.0 <= self.min_fitness <= 1.0 or self.inlier_distance_m <= 0:
            raise PoseEstimationError(f"min_fitness must be in [0, 1] and inlier_distance_m > 0, "
                                      f"got {self.min_fitness}, {self.inlier_distance_m}")
        if not 0.0 <= self.rotation_prior_fitness <= 1.0:
            raise PoseEstimationError(f"rotation_prior_fitness must be in [0, 1], got "
                                      f"{self.rotation_prior_fitness}")
        if self.revolution_turn not in REVOLUTION_TURNS:
            raise PoseEstimationError(f"revolution_turn must be one of {REVOLUTION_TURNS}, "
                                      f"got '{self.revolution_turn}'")
        if self.model_points < 100:
            raise PoseEstimationError(f"model_points must be >= 100, got {self.model_points}")
        distances = np.asarray(self.correspondence_distances_m, float)
        if len(distances) == 0 or np.any(distances <= 0):
            raise PoseEstimationError("correspondence_distances_m needs at least one positive "
                                      f"distance, got {self.correspondence_distances_m}")
        if self.max_iterations < 1 or self.update_period_s < 0:
            raise PoseEstimationError("max_iterations must be >= 1 and update_period_s >= 0")
        return self


@dataclass
class ObjectPoseEstimate:
    """One object's estimate.

    Attributes:
        name: the object's model-instance name (``TabletopScene.InstanceNames``).
        X_WO: the estimated pose; the seed when not estimable.
        X_WO_seed: the pose the fit started from.
        estimable: whether X_WO is a fit to what the cameras saw.
        num_points: the object's visible points, all cameras together.
        fitness: the share of them that are inliers of the fitted model
            (``ObjectPoseEstimatorConfig.inlier_distance_m``; 0 when not fitted).
        rmse_m: the inliers' root-mean-square distance to the fitted model's surface [m]
            (nan if not fitted).
        reason: why the object is not estimable ("" when it is).
    """

    name: str
    X_WO: RigidTransform
    X_WO_seed: RigidTransform
    estimable: bool
    num_points: int
    fitness: float = 0.0
    rmse_m: float = float("nan")
    reason: str = ""


@dataclass
class _CameraModel:
    """A world-fixed pinhole camera: the world direction of each pixel's ray, and its origin."""

    name: str
    rays_W: np.ndarray  # (H, W, 3): p_W = p_WC + depth * rays_W[v, u]
    p_WC: np.ndarray


def _CameraModelOf(config: CameraConfig) -> _CameraModel:
    _, depth = config.MakeCameras()
    info = depth.core().intrinsics()
    X_WC = CameraPoseInWorld(config).GetAsMatrix4()
    v, u = np.indices((info.height(), info.width()), dtype=float)
    # Drake's VTK renderer samples pixel (u, v) along the ray through (u + 0.5, v + 0.5) with
    # CameraInfo's centre at (W/2 - 0.5, H/2 - 0.5). Measured on the library objects: with the
    # half pixel the back-projected points lie within 0.01 mm of the meshes, without it 1-2 mm
    # off (at 160x120), which is as large as the accuracy we want.
    x = (u + 0.5 - info.center_x()) / info.focal_x()
    y = (v + 0.5 - info.center_y()) / info.focal_y()
    rays_C = np.stack([x, y, np.ones_like(x)], axis=-1)
    return _CameraModel(name=config.name, rays_W=rays_C @ X_WC[:3, :3].T, p_WC=X_WC[:3, 3])


def BackProjectLabel(depth: np.ndarray, labels: np.ndarray, camera_rays_W: np.ndarray,
                     p_WC: np.ndarray, object_labels: list[int]) -> np.ndarray:
    """World points (N, 3) of the pixels whose label is one of ``object_labels``.

    Args:
        depth: (H, W) depth along the camera's +z [m]; inf or 0 where nothing was seen.
        labels: (H, W) render labels.
        camera_rays_W: (H, W, 3) each pixel's ray direction in the world, scaled so that its
            camera-z component is 1 (so a point is p_WC + depth * ray).
        p_WC: (3,) the camera's position in the world [m].
        object_labels: the labels that belong to the object.
    """
    mask = np.isin(labels, object_labels) & np.isfinite(depth) & (depth > 0)
    return p_WC + depth[mask][:, None] * camera_rays_W[mask]


@dataclass
class ObjectModel:
    """An object's surface sample with outward normals, in the object frame: the ICP target.

    Attributes:
        points: (N, 3) points on the visual mesh [m].
        normals: (N, 3) the mesh's face normals there (exact, unlike normals estimated from
            a sparse sample).
        revolution: for a shape of revolution, (a_O, p_OA): its axis's unit direction and a
            point on it, in the object frame (``mgdrake.objects.revolution.RevolutionAxis``);
            None otherwise.
    """

    points: np.ndarray
    normals: np.ndarray
    revolution: tuple[np.ndarray, np.ndarray] | None = None

    def __post_init__(self):
        self.cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        self.cloud.normals = o3d.utility.Vector3dVector(self.normals)
        self.tree = cKDTree(self.points)

    @staticmethod
    def FromSpec(spec: ObjectSpec, *, num_points: int, seed: int) -> "ObjectModel":
        """Samples ``num_points`` evenly over the object's visual mesh."""
        points, normals = SampleSurfacePointsAndNormals(spec, num_points, seed=seed)
        return ObjectModel(points=points, normals=normals,
                           revolution=RevolutionAxis(spec, sample=(points, normals)))

    def SurfaceDistances(self, p_O: np.ndarray, *, max_distance: float) -> np.ndarray:
        """Each point's distance to the surface (points in the object frame [m]).

        Measured to the tangent plane of the point's nearest sample, so the sample's spacing
        does not count; inf where that sample is farther than ``max_distance``.
        """
        d, i = self.tree.query(p_O, distance_upper_bound=max_distance)
        found = np.isfinite(d)
        plane = np.full(len(p_O), np.inf)
        plane[found] = np.abs(np.sum((p_O[found] - self.points[i[found]])
                                     * self.normals[i[found]], axis=1))
        return plane


def TurnLikeSeed(X_WO: RigidTransform, X_WO_seed: RigidTransform,
                 revolution: tuple[np.ndarray, np.ndarray]) -> RigidTransform:
    """``X_WO`` with its turn about the object's axis of revolution replaced by the seed's.

    The fit's rotation relative to the seed, R_SO = R_WS^T R_WO, splits into a swing (which
    tilts the axis, and which the points fix) and a twist about the axis a_O (which they do
    not); the twist is undone about the axis through p_OA, which leaves the shape, and so
    the fit to the points, unchanged.
    """
    twist = TurnAboutAxisAngle((X_WO_seed.rotation().inverse() @ X_WO.rotation()).matrix(),
                               revolution[0])
    return X_WO @ RigidTransform(TurnAboutAxis(-twist, revolution))


@contextmanager
def SingleOpen3dThread() -> Iterator[None]:
    """Runs the enclosed open3d calls on one thread, then restores open3d's thread count.

    One thread makes open3d's ICP repeat bit for bit (see the module docstring).
    """
    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(threads)


def FitObjectPose(p_W: np.ndarray, model: ObjectModel, X_WO_seed: RigidTransform,
                  config: ObjectPoseEstimatorConfig) -> tuple[RigidTransform, float, float]:
    """Registers an object's model to its observed points with point-to-plane ICP.

    The observed points are ICP's source and the model its target, so every observed point
    looks for its match on the whole model: a partial view matches a subset of the model,
    never the reverse. ICP therefore finds X_OW; the pose is its inverse.

    Args:
        p_W: (N, 3) the object's observed points in the world [m].
        model: the object's surface sample with normals.
        X_WO_seed: where the fit starts.
        config: correspondence distances, iterations and the inlier distance.

    Returns:
        (X_WO, fitness, rmse_m): the fitted pose, the share of the points that are inliers
        and the inliers' RMS distance to the model's surface [m] (nan without inliers).
        With ``revolution_turn: seed``, an object of revolution keeps its seed's turn about
        its axis (``TurnLikeSeed``); with ``rotation_prior_fitness``, its rotation is turned
        back towards the seed's where the points do not fix it (``RotationTowardsSeed``).
    """
    p_W = np.asarray(p_W, float)
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p_W))
    registration = o3d.pipelines.registration
    X_OW = X_WO_seed.inverse().GetAsMatrix4()
    with SingleOpen3dThread():
        for distance in config.correspondence_distances_m:
            # Tukey's loss, scaled to the stage, down-weights the few points matched to the
            # wrong face while the seed is still off, instead of letting them drag the fit.
            estimation = registration.TransformationEstimationPointToPlane(
                registration.TukeyLoss(k=distance))
            X_OW = registration.registration_icp(
                source, model.cloud, distance, X_OW, estimation,
                registration.ICPConvergenceCriteria(max_iteration=config.max_iterations)
            ).transformation
    X_WO = RigidTransform(np.asarray(X_OW)).inverse()
    if config.revolution_turn == "seed" and model.revolution is not None:
        X_WO = TurnLikeSeed(X_WO, X_WO_seed, model.revolution)
    fitness, rmse = FitQuality(p_W, model, X_WO, config)
    if config.rotation_prior_fitness > 0:
        X_WO, fitness, rmse = RotationTowardsSeed(p_W, model, X_WO, fitness, rmse, X_WO_seed,
                                                   config)
    return X_WO, fitness, rmse


def FitQuality(p_W: np.ndarray, model: ObjectModel, X_WO: RigidTransform,
               config: ObjectPoseEstimatorConfig) -> tuple[float, float]:
    """(fitness, rmse_m) of the pose ``X_WO`` for the observed points: the share within
    ``inlier_distance_m`` of the model's surface, and their RMS distance (nan without
    inliers).

    open3d's own fitness counts the points within a distance of the nearest model *point*,
    which depends on the sample's spacing (1-2 mm here); the distance to the surface does not.
    """
    X_OW = X_WO.inverse().GetAsMatrix4()
    distances = model.SurfaceDistances(p_W @ X_OW[:3, :3].T + X_OW[:3, 3],
                                       max_distance=max(config.correspondence_distances_m))
    inliers = distances[distances <= config.inlier_distance_m]
    return (len(inliers) / len(p_W),
            float(np.sqrt(np.mean(inliers**2))) if len(inliers) else float("nan"))


def RotationTowardsSeed(p_W: np.ndarray, model: ObjectModel, X_WO: RigidTransform,
                         fitness: float, rmse: float, X_WO_seed: RigidTransform,
                         config: ObjectPoseEstimatorConfig
                         ) -> tuple[RigidTransform, float, float]:
    """The fit with its rotation turned back towards the seed's as far as the points allow.

    A partial view of a round object (a bulb, a pear, a cylinder in the closed hand) does not
    fix its rotation about its axis, and ICP drifts along it (10-30 degrees measured in the
    squeeze): the contact normals that the grasp-force QP takes from the estimate then turn
    with it. Of the rotations on the way back to the seed's (all of it, three quarters,
    half, a quarter), the first whose fit explains no more than ``rotation_prior_fitness``
    fewer points, at an RMS distance at most a tenth larger, is taken (a turn the points do
    fix costs RMS at once: a cube turned 1 degree back of 4).
    """
    R_fit = X_WO.rotation()
    back = (X_WO_seed.rotation() @ R_fit.inverse()).ToAngleAxis()
    if back.angle() < 1e-6:
        return X_WO, fitness, rmse
    for share in (1.0, 0.75, 0.5, 0.25):
        R = RotationMatrix(AngleAxis(share * back.angle(), back.axis())) @ R_fit
        X = RigidTransform(R, X_WO.translation())
        f, e = FitQuality(p_W, model, X, config)
        if f >= fitness - config.rotation_prior_fitness and not e > 1.1 * rmse:
            return X, f, e
    return X_WO, fitness, rmse


class ObjectPoseEstimator(LeafSystem):
    """Estimates each scene object's pose from depth and label images; see the module docstring.

    Args:
        cameras: the world-fixed cameras (their intrinsics and poses); at least one.
        scene: the planned scene (objects in order; their X_WO are the default seeds).
        object_labels: per object (scene order), the render labels of its visual geometry
            (``ObjectRenderLabels``).
        config: segmentation and fit settings.
        seed_poses: per object, the pose to start the fit from; None: the scene's X_WO.
        carrier: the index of the body (in the ``body_poses`` input) whose motion carries
            the objects between periodic updates (the palm); None: they stay where the last
            update saw them.

    Raises:
        PoseEstimationError: no cameras, repeated camera names, no objects, a label list or
            seed list whose length is not the number of objects, a label shared by two
            objects or reserved by the renderer, an invalid config, or a carrier without
            periodic updates.
    """

    def __init__(self, *, cameras: list[CameraConfig], scene: TabletopScene,
                 object_labels: list[list[int]],
                 config: ObjectPoseEstimatorConfig | None = None,
                 seed_poses: list[RigidTransform] | None = None,
                 carrier: int | None = None):
        super().__init__()
        self._config = (config or ObjectPoseEstimatorConfig()).Validate()
        if carrier is not None and self._config.update_period_s <= 0:
            raise PoseEstimationError("a carrier moves the estimates between periodic "
                                      "updates: set update_period_s > 0")
        self._carrier = carrier
        if not cameras:
            raise PoseEstimationError(
                "the pose estimator needs at least one camera; build the station with cameras "
                "(e.g. LoadLiftingStationConfig('WithCameras'))")
        names = [c.name for c in cameras]
        if len(set(names)) != len(names):
            raise PoseEstimationError(f"camera names must be unique, got {names}")
        if not scene.objects:
            raise PoseEstimationError("the scene has no objects to estimate")
        self._names = scene.InstanceNames()
        self._labels = self._CheckLabels(object_labels)
        self._default_seeds = self._CheckSeeds(
            seed_poses if seed_poses is not None else [o.X_WO for o in scene.objects])
        self._models = [ObjectModel.FromSpec(spec, num_points=self._config.model_points,
                                             seed=self._config.sample_seed)
                        for spec in scene.Specs()]
        self._cameras = [_CameraModelOf(c) for c in cameras]

        self._depth_ports = [self.DeclareAbstractInputPort(
            f"{c.name}.depth_image", AbstractValue.Make(ImageDepth32F())) for c in cameras]
        self._label_ports = [self.DeclareAbstractInputPort(
            f"{c.name}.label_image", AbstractValue.Make(ImageLabel16I())) for c in cameras]
        self._seeds = self.DeclareAbstractState(AbstractValue.Make(list(self._default_seeds)))
        periodic = self._config.update_period_s > 0
        if periodic:
            self._stored = self.DeclareAbstractState(AbstractValue.Make(
                [self._Fallback(k, X, "not estimated yet") for k, X in
                 enumerate(self._default_seeds)]))
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                period_sec=self._config.update_period_s, offset_sec=0.0, update=self._Update)
            # The outputs only read the stored estimate, so they have no direct feedthrough.
            prerequisites = {self.abstract_state_ticket(self._stored)}
            calc_estimates = self._CalcStoredEstimates
            if carrier is not None:
                self._body_poses = self.DeclareAbstractInputPort(
                    "body_poses", AbstractValue.Make([RigidTransform()]))
                # The carrier's pose at the last update (empty before the first).
                self._carried_from = self.DeclareAbstractState(AbstractValue.Make([]))
        else:
            prerequisites = {self.all_input_ports_ticket(),
                             self.abstract_state_ticket(self._seeds)}
            calc_estimates = self._CalcEstimates
        self._estimates_port = self.DeclareAbstractOutputPort(
            "object_pose_estimates", lambda: AbstractValue.Make(
                [self._Fallback(k, X, "") for k, X in enumerate(self._default_seeds)]),
            calc_estimates, prerequisites_of_calc=prerequisites)
        self.DeclareAbstractOutputPort(
            "object_poses", lambda: AbstractValue.Make(list(self._default_seeds)),
            self._CalcPoses, prerequisites_of_calc=(
                prerequisites if carrier is None else
                prerequisites | {self.abstract_state_ticket(self._carried_from),
                                 self._body_poses.ticket()}))

    @property
    def config(self) -> ObjectPoseEstimatorConfig:
        """The estimator's settings."""
        return self._config

    def object_names(self) -> list[str]:
        """The objects' model-instance names, in output order."""
        return list(self._names)

    def SetSeedPoses(self, context: Context, seed_poses: list[RigidTransform]) -> None:
        """Seeds the next estimate (e.g. with the last one) in this system's context.

        Raises:
            PoseEstimationError: not one pose per object.
        """
        self._CheckSeeds(seed_poses)
        context.get_mutable_abstract_state(self._seeds).set_value(list(seed_poses))

    def Estimate(self, images: list[tuple[np.ndarray, np.ndarray]],
                 seed_poses: list[RigidTransform]) -> list[ObjectPoseEstimate]:
        """The estimates from one (depth, label) image pair per camera, without a context.

        Args:
            images: per camera (constructor order), the (H, W) depth [m] and label images.
            seed_poses: per object, the pose to start from.

        Returns:
            One estimate per object, in scene order.

        Raises:
            PoseEstimationError: not one image pair per camera, images of the wrong size, or
                not one seed per object.
        """
        self._CheckSeeds(seed_poses)
        if len(images) != len(self._cameras):
            raise PoseEstimationError(f"expected {len(self._cameras)} image pairs (one per "
                                      f"camera), got {len(images)}")
        for camera, (depth, labels) in zip(self._cameras, images):
            if not np.shape(depth) == np.shape(labels) == camera.rays_W.shape[:2]:
                raise PoseEstimationError(
                    f"camera '{camera.name}': the depth {np.shape(depth)} and label "
                    f"{np.shape(labels)} images must both be {camera.rays_W.shape[:2]}")
        estimates = []
        for k, X_WO_seed in enumerate(seed_poses):
            p_W = np.concatenate([
                BackProjectLabel(depth, labels, camera.rays_W, camera.p_WC, self._labels[k])
                for camera, (depth, labels) in zip(self._cameras, images)])
            estimates.append(self._EstimateOne(k, p_W, X_WO_seed))
        return estimates

    def _EstimateOne(self, k: int, p_W: np.ndarray, X_WO_seed: RigidTransform
                     ) -> ObjectPoseEstimate:
        if len(p_W) < self._config.min_points:
            return self._NotEstimable(k, X_WO_seed, len(p_W), f"only {len(p_W)} visible points "
                                      f"(min_points {self._config.min_points})")
        X_WO, fitness, rmse = FitObjectPose(p_W, self._models[k], X_WO_seed, self._config)
        if fitness < self._config.min_fitness:
            return self._NotEstimable(
                k, X_WO_seed, len(p_W), f"the fit explains only {fitness:.0%} of its "
                f"{len(p_W)} points (min_fitness {self._config.min_fitness:.0%})",
                fitness=fitness, rmse=rmse)
        return ObjectPoseEstimate(name=self._names[k], X_WO=X_WO, X_WO_seed=X_WO_seed,
                                  estimable=True, num_points=len(p_W), fitness=fitness,
                                  rmse_m=rmse)

    def _NotEstimable(self, k: int, X_WO_seed: RigidTransform, num_points: int, reason: str,
                      **fit) -> ObjectPoseEstimate:
        warnings.warn(f"object '{self._names[k]}' is not estimable: {reason}; reporting its "
                      f"seed pose", ObjectNotEstimableWarning, stacklevel=3)
        return replace(self._Fallback(k, X_WO_seed, reason), num_points=num_points,
                       fitness=fit.get("fitness", 0.0), rmse_m=fit.get("rmse", np.nan))

    def _Fallback(self, k: int, X_WO_seed: RigidTransform, reason: str) -> ObjectPoseEstimate:
        return ObjectPoseEstimate(name=self._names[k], X_WO=X_WO_seed, X_WO_seed=X_WO_seed,
                                  estimable=False, num_points=0, reason=reason)

    def _ReadImages(self, context: Context) -> list[tuple[np.ndarray, np.ndarray]]:
        return [(np.asarray(depth.Eval(context).data)[..., 0],
                 np.asarray(label.Eval(context).data)[..., 0])
                for depth, label in zip(self._depth_ports, self._label_ports)]

    def _CalcEstimates(self, context: Context, output: AbstractValue) -> None:
        seeds = context.get_abstract_state(self._seeds).get_value()
        output.set_value(self.Estimate(self._ReadImages(context), seeds))

    def _CalcStoredEstimates(self, context: Context, output: AbstractValue) -> None:
        output.set_value(list(context.get_abstract_state(self._stored).get_value()))

    def _CalcPoses(self, context: Context, output: AbstractValue) -> None:
        X_move = self._CarriedSince(context)
        output.set_value([X_move @ e.X_WO for e in self._estimates_port.Eval(context)])

    def _CarriedSince(self, context: Context) -> RigidTransform:
        """The carrier's motion since the last update (identity without a carrier, or
        before the first update)."""
        if self._carrier is None:
            return RigidTransform()
        carried_from = context.get_abstract_state(self._carried_from).get_value()
        if not carried_from:
            return RigidTransform()
        return self._body_poses.Eval(context)[self._carrier] @ carried_from[0].inverse()

    def _Update(self, context: Context, state: State) -> EventStatus:
        t, stop = context.get_time(), self._config.stop_time_s
        if t < self._config.start_time_s - 1e-9 or (stop is not None and t > stop + 1e-9):
            return EventStatus.DidNothing()
        X_move = self._CarriedSince(context)
        seeds = [X_move @ X for X in context.get_abstract_state(self._seeds).get_value()]
        estimates = self.Estimate(self._ReadImages(context), seeds)
        state.get_mutable_abstract_state(self._stored).set_value(estimates)
        # Track: the next update starts from this one (the seed where it was not estimable).
        state.get_mutable_abstract_state(self._seeds).set_value([e.X_WO for e in estimates])
        if self._carrier is not None:
            state.get_mutable_abstract_state(self._carried_from).set_value(
                [self._body_poses.Eval(context)[self._carrier]])
        return EventStatus.Succeeded()

    def _CheckLabels(self, object_labels: list[list[int]]) -> list[list[int]]:
        if len(object_labels) != len(self._names):
            raise PoseEstimationError(f"object_labels needs one label list per object "
                                      f"({len(self._names)}: {self._names}), got "
                                      f"{len(object_labels)}")
        labels = [sorted({int(x) for x in ls}) for ls in object_labels]
        owner: dict[int, str] = {}
        for name, ls in zip(self._names, labels):
            if not ls:
                raise PoseEstimationError(f"object '{name}' has no render label")
            for label in ls:
                if label in _RESERVED_LABELS:
                    raise PoseEstimationError(
                        f"object '{name}' carries the reserved render label {label} "
                        f"(kDontCare or similar), so it cannot be segmented; give its visual "
                        f"geometry its own ('label', 'id') perception property")
                if label in owner:
                    raise PoseEstimationError(f"objects '{owner[label]}' and '{name}' share "
                                              f"the render label {label}")
                owner[label] = name
        return labels

    def _CheckSeeds(self, seed_poses: list[RigidTransform]) -> list[RigidTransform]:
        if len(seed_poses) != len(self._names):
            raise PoseEstimationError(f"seed_poses needs one pose per object "
                                      f"({len(self._names)}: {self._names}), got "
                                      f"{len(seed_poses)}")
        if not all(isinstance(X, RigidTransform) for X in seed_poses):
            raise PoseEstimationError("seed_poses must be RigidTransforms")
        return list(seed_poses)


def ObjectRenderLabels(lifting_station: Diagram, scene: TabletopScene) -> list[list[int]]:
    """Per object (scene order), the render labels of its visual geometry in the station.

    Args:
        lifting_station: a lifting station (``MakeLiftingStation``) holding the scene's
            objects.
        scene: the scene (its instance names pick the bodies).

    Raises:
        PoseEstimationError: an object of the scene is not in the station.
    """
    plant = LiftingStationPlant(lifting_station)
    inspector = lifting_station.GetSubsystemByName("station").GetSubsystemByName(
        "scene_graph").model_inspector()
    labels = []
    for name in scene.InstanceNames():
        if not plant.HasBodyNamed(name):
            raise PoseEstimationError(f"the station has no object body '{name}'")
        ids = plant.GetVisualGeometriesForBody(plant.GetBodyByName(name))
        labels.append([int(inspector.GetPerceptionProperties(g).GetProperty("label", "id"))
                       for g in ids if inspector.GetPerceptionProperties(g) is not None])
    return labels


def AddObjectPoseEstimator(builder: DiagramBuilder, *, lifting_station: Diagram,
                           config: LiftingStationConfig, scene: TabletopScene | None = None,
                           estimator_config: ObjectPoseEstimatorConfig | None = None,
                           seed_poses: list[RigidTransform] | None = None,
                           carrier: int | None = None,
                           name: str = "object_pose_estimator") -> ObjectPoseEstimator:
    """Adds an ``ObjectPoseEstimator`` for a lifting station and connects its camera inputs.

    Args:
        builder: the diagram builder that holds ``lifting_station``.
        lifting_station: a lifting station built with cameras (``MakeLiftingStation``).
        config: the station's configuration (its cameras, and its scene's objects).
        scene: the planned scene, whose poses seed the fit; None: ``config.station.scene``.
            It must hold the station's objects in the same order (only the poses may differ).
        estimator_config: segmentation and fit settings.
        seed_poses: per object, the seed; None: the planned scene's X_WO.
        carrier: the body whose motion carries the estimates between updates (its index in
            the station's ``body_poses``, which is connected; ``ObjectPoseEstimator``).
        name: the estimator's name.

    Returns:
        The added estimator; the caller reads its ``object_poses`` (and
        ``object_pose_estimates``) outputs.

    Raises:
        PoseEstimationError: the station has no cameras (or exports no label images), or
            ``scene`` holds other objects than the station.
    """
    scene = scene if scene is not None else config.station.scene
    if not config.cameras:
        raise PoseEstimationError(
            "the pose estimator needs at least one camera; build the station with cameras "
            "(e.g. LoadLiftingStationConfig('WithCameras'))")
    if scene.InstanceNames() != config.station.scene.InstanceNames():
        raise PoseEstimationError(f"the planned scene's objects {scene.InstanceNames()} are not "
                                  f"the station's {config.station.scene.InstanceNames()}")
    estimator = builder.AddNamedSystem(name, ObjectPoseEstimator(
        cameras=config.cameras, scene=scene,
        object_labels=ObjectRenderLabels(lifting_station, scene), config=estimator_config,
        seed_poses=seed_poses, carrier=carrier))
    if carrier is not None:
        builder.Connect(lifting_station.GetOutputPort("body_poses"),
                        estimator.GetInputPort("body_poses"))
    for camera in config.cameras:
        for image in ("depth_image", "label_image"):
            port = f"{camera.name}.{image}"
            if not lifting_station.HasOutputPort(port):
                raise PoseEstimationError(f"the lifting station exports no '{port}' output")
            builder.Connect(lifting_station.GetOutputPort(port), estimator.GetInputPort(port))
    return estimator
