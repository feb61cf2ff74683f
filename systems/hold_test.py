"""The six-direction hold test: does a pre-grasp keep every object under gravity from any side?

DexGraspNet and BODex judge a grasp by simulation: the object must stay in the hand while
gravity pulls along each of six directions in turn. ``RunHoldTest(task) -> HoldResult`` does
the same in Drake for every object of a multi-object pre-grasp, on the project's one episode
builder (``systems/lift_episode.py``: ``BuildLiftEpisode``, the floating hand held at the
pre-grasp by its base servos):

1. the fingers squeeze for the controller's ``squeeze_s`` as they do before a lift, the
   objects on the table under the usual gravity (by default the ``squeeze`` controller:
   closing offsets along the contact normals, which do not depend on gravity's direction,
   unlike the model-based controller's grasp-force QP, which assumes it points down); the
   lift is set to 0 m, so the palm stays at the pre-grasp;
2. each object's pose in the palm's frame is the reference: the grasp the squeeze made;
3. the table stops touching anything (a collision filter in the context only, so the
   station stays as built) and gravity, at its usual strength, points along +x, -x, +y,
   -y, +z or -z for ``gravity_s``;
4. the direction is held if every object ends within ``max_translation_m`` and
   ``max_rotation_deg`` of its reference. A simulation that diverges (its state stops being
   finite: ``mgdrake.station.RequireFiniteState``) holds nothing, and is named in
   ``diverged``.

Every direction starts from a copy of the state at the end of the squeeze, so they are
independent. The simulation has no random input: the result is a function of the task.
``RunHoldTests`` batches tasks over a spawned worker pool (``mgdrake.worker_pool``).

This module is in ``systems/``, not beside the metrics in ``mgdrake/grasp/``: it builds its
simulation with ``systems.lift_episode``, and ``mgdrake.grasp`` lies below ``systems`` (see
docs/ARCHITECTURE.md, Layers). Here the pipeline may use it as well as the evaluations.
"""

import copy
import time
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.all import CollisionFilterDeclaration, GeometrySet, Simulator

from mgdrake.errors import MgdrakeError, SimulationDivergedError
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.robot import PALM_LINK, TABLE_INSTANCE
from mgdrake.torch_threads import UseTorchThreads
from mgdrake.worker_pool import SpawnedPool
from systems.lift_episode import BuildLiftEpisode

# The six gravity directions, in the order they are tried and reported.
DIRECTIONS = {"+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0), "+y": (0.0, 1.0, 0.0),
              "-y": (0.0, -1.0, 0.0), "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0)}


class HoldTestError(MgdrakeError, ValueError):
    """A hold test is asked with invalid settings."""


def _SqueezeController() -> LiftControllerConfig:
    return LiftControllerConfig(controller="squeeze")


@dataclass
class HoldTestConfig:
    """Settings of the six-direction hold test (see the module docstring).

    Attributes:
        controller: the fingers' controller; its ``squeeze_s`` is the squeeze before gravity
            comes on, and its lift is ignored (the palm stays at the pre-grasp).
        gravity_s: how long gravity pulls along each direction [s].
        max_translation_m: how far an object may move in the palm's frame [m].
        max_rotation_deg: how far it may turn in the palm's frame [deg].
        directions: the directions tried, keys of ``DIRECTIONS`` (all six by default; fewer
            only for quick checks: ``hold`` then means all of these).
        gravity_scale: gravity's strength in the test as a fraction of the plant's (1; 0
            asks only whether the hand keeps the objects once the table is gone, a
            diagnostic).
    """

    controller: LiftControllerConfig = field(default_factory=_SqueezeController)
    gravity_s: float = 1.0
    max_translation_m: float = 0.02
    max_rotation_deg: float = 15.0
    directions: list[str] = field(default_factory=lambda: list(DIRECTIONS))
    gravity_scale: float = 1.0

    def Validate(self) -> "HoldTestConfig":
        """Checks the values; returns self.

        Raises:
            HoldTestError: a non-positive duration or tolerance, or an unknown direction.
        """
        if not (self.gravity_s > 0 and self.max_translation_m > 0 and self.max_rotation_deg > 0
                and self.gravity_scale >= 0):
            raise HoldTestError("gravity_s, max_translation_m and max_rotation_deg must be "
                                "positive and gravity_scale non-negative")
        unknown = [d for d in self.directions if d not in DIRECTIONS]
        if unknown or not self.directions:
            raise HoldTestError(f"directions must be a non-empty list of "
                                f"{', '.join(DIRECTIONS)}; got {self.directions}")
        self.controller.Validate()
        return self


@dataclass
class HoldTask:
    """One pre-grasp's hold test (picklable, for a worker pool).

    Attributes:
        pregrasp: the pre-grasp (its scene, palm pose, joints and contacts).
        config: the test's settings.
        index: the pre-grasp's index in its set (bookkeeping).
    """

    pregrasp: PreGrasp
    config: HoldTestConfig = field(default_factory=HoldTestConfig)
    index: int = 0


@dataclass
class HoldResult:
    """What the hold test found for one pre-grasp.

    Attributes:
        index: as in the task.
        directions_held: how many directions kept every object (0-6).
        hold: all the directions tried held.
        held: per direction, whether it held.
        translation_m: per direction, each object's displacement in the palm's frame from
            its pose at the end of the squeeze [m].
        rotation_deg: per direction, each object's rotation there [deg].
        seconds: wall time of the simulations [s].
        diverged: the simulations whose state stopped being finite ("squeeze" or
            directions): those directions count as not held, with NaN displacements.
    """

    index: int
    directions_held: int
    hold: bool
    held: dict[str, bool]
    translation_m: dict[str, list[float]]
    rotation_deg: dict[str, list[float]]
    seconds: float
    diverged: list[str] = field(default_factory=list)


def RunHoldTest(task: HoldTask) -> HoldResult:
    """Simulates one pre-grasp's hold test; see the module docstring.

    Raises:
        HoldTestError: invalid settings.
        MgdrakeError: the pre-grasp's scene cannot be built (e.g. an unknown object).
    """
    config = copy.deepcopy(task.config).Validate()
    start = time.perf_counter()
    # The squeeze controller's timeline with no lift: the palm's target stays at the
    # pre-grasp for as long as the test runs.
    controller = replace(config.controller, lift_height_m=0.0)
    episode = BuildLiftEpisode(pregrasp=task.pregrasp, hand="floating", controller=controller)
    plant, diagram = episode.plant, episode.diagram
    gravity = config.gravity_scale * float(np.linalg.norm(plant.gravity_field().gravity_vector()))
    palm = plant.GetBodyByName(PALM_LINK)
    scene_graph = episode.station.GetSubsystemByName("station").GetSubsystemByName(
        "scene_graph")

    def InPalm(context):
        plant_context = plant.GetMyContextFromRoot(context)
        X_WH = plant.EvalBodyPoseInWorld(plant_context, palm)
        return [X_WH.InvertAndCompose(plant.EvalBodyPoseInWorld(plant_context, body))
                for body in episode.object_bodies]

    held, translation, rotation, diverged = {}, {}, {}, []
    lost = [float("nan")] * len(episode.object_bodies)

    def Diverged(name: str) -> None:
        diverged.append(name)
        for direction in config.directions if name == "squeeze" else [name]:
            held[direction], translation[direction], rotation[direction] = False, lost, lost

    try:
        Simulator(diagram, episode.context).AdvanceTo(controller.squeeze_s)
    except SimulationDivergedError:
        Diverged("squeeze")
    squeezed = episode.context
    X_HO_squeezed = [] if diverged else InPalm(squeezed)
    for name in [] if diverged else config.directions:
        context = squeezed.Clone()
        _IgnoreTable(plant, scene_graph, context)
        plant.mutable_gravity_field().set_gravity_vector(gravity * np.asarray(DIRECTIONS[name]))
        try:
            Simulator(diagram, context).AdvanceTo(controller.squeeze_s + config.gravity_s)
        except SimulationDivergedError:
            Diverged(name)
            continue
        moves = [X0.InvertAndCompose(X1) for X0, X1 in zip(X_HO_squeezed, InPalm(context))]
        translation[name] = [float(np.linalg.norm(X.translation())) for X in moves]
        rotation[name] = [float(np.degrees(X.rotation().ToAngleAxis().angle())) for X in moves]
        held[name] = bool(all(t <= config.max_translation_m for t in translation[name]) and
                          all(r <= config.max_rotation_deg for r in rotation[name]))
    count = sum(held.values())
    return HoldResult(index=task.index, directions_held=count, hold=count == len(held),
                      held=held, translation_m=translation, rotation_deg=rotation,
                      seconds=time.perf_counter() - start, diverged=diverged)


def _IgnoreTable(plant, scene_graph, context) -> None:
    """Filters every collision with the table, in this context only (the objects rest on it
    at the pre-grasp; under the test nothing but the hand may hold them)."""
    inspector = scene_graph.model_inspector()
    table = plant.GetModelInstanceByName(TABLE_INSTANCE)
    table_ids = [g for b in plant.GetBodyIndices(table)
                 for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    everything = GeometrySet(list(inspector.GetAllGeometryIds()))
    scene_graph.collision_filter_manager(scene_graph.GetMyMutableContextFromRoot(context)).Apply(
        CollisionFilterDeclaration().ExcludeBetween(GeometrySet(table_ids), everything))


def RunHoldTests(pregrasps: list[PreGrasp], *, config: HoldTestConfig | None = None,
                 workers: int = 1) -> list[HoldResult]:
    """The hold test of several pre-grasps, in spawned worker processes when ``workers`` > 1.

    Args:
        pregrasps: the pre-grasps (any scenes).
        config: the test's settings (default: ``HoldTestConfig()``).
        workers: worker processes (1: in this process).

    Returns:
        One ``HoldResult`` per pre-grasp, in order (``index`` is its position).
    """
    config = (config or HoldTestConfig()).Validate()
    tasks = [HoldTask(pregrasp=g, config=config, index=i) for i, g in enumerate(pregrasps)]
    if workers <= 1:
        return [RunHoldTest(task) for task in tasks]
    with SpawnedPool(max_workers=workers, initializer=UseTorchThreads) as pool:
        return list(pool.map(RunHoldTest, tasks))
