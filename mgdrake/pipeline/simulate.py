"""Reach and lift in one Drake simulation of the UR10e-mounted hand.

The lifting station (arm variant, optionally with its three RGB-D cameras) is driven by the
played reach trajectory until the reach has settled, and by the lifting controller after
that (``systems.phase_switch.PhaseSwitch`` on the ``arm.desired_state`` and
``hand.desired_state`` ports). The controller's timeline (squeeze, lift, hold) starts at the
switch. A learned lifting policy (``LiftPolicySystem``, with its residual reference
controller if it has one) can take the controller's place; it too starts at the switch.
Object heights are logged at the control rate; with a Meshcat, the whole episode is recorded
for an offline HTML page.
"""

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from pydrake.all import DiagramBuilder, LogVectorOutput, Meshcat, Simulator

from mgdrake.errors import MgdrakeError
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import ApplyPerturbation, Perturbation, PerturbScene
from mgdrake.pipeline.reach import Reach
from mgdrake.planning.execute import AddReachCommands, StationPositions
from mgdrake.hand.hand_model import HandModel
from mgdrake.station import HAND_INSTANCE, Scenario
from systems.lift_controller import LiftController
from systems.lift_policy import AddLiftPolicy
from systems.lifting_station import (
    LiftingStationConfig,
    LiftingStationPlant,
    LoadLiftingStationConfig,
    MakeLiftingStation,
)
from systems.phase_switch import PhaseSwitch


@dataclass
class EpisodeOutcome:
    """What the simulation measured.

    Attributes:
        success: every object rose at least the success height above its start.
        object_heights_m: each object's final rise above its start [m].
        times_s: logging times [s].
        heights_m: (T, O) each object's rise above its start over time [m].
        reach_end_s: when the controller took over [s].
        max_object_displacement_mm: how far the reach moved the objects, at the switch [mm].
        camera_image: an RGB frame of the first camera at the end (None without cameras).
        seconds: wall time of the simulation [s].
    """

    success: bool
    object_heights_m: list[float]
    times_s: np.ndarray
    heights_m: np.ndarray
    reach_end_s: float
    max_object_displacement_mm: float
    camera_image: np.ndarray | None = None
    seconds: float = 0.0


def SimulateReachAndLift(reach: Reach, *, controller: LiftControllerConfig,
                         cameras: bool = True, meshcat: Meshcat | None = None,
                         settle_s: float = 0.3,
                         perturbation: Perturbation | None = None,
                         policy=None) -> EpisodeOutcome:
    """Simulates the reach to ``reach.pregrasp`` and the lift, in one diagram.

    Args:
        reach: the planned, timed reach (its pre-grasp's scene is simulated).
        controller: the lifting controller's settings (its timeline starts after the reach).
        cameras: add the three RGB-D cameras (and the fused point cloud).
        meshcat: record the episode into this Meshcat.
        settle_s: time between the end of the reach and the controller's start [s].
        perturbation: the trial's perturbation (objects moved from where the pre-grasp and
            the reach were planned, friction, mass); None: the planned scene as it is.
        policy: a ``LiftPolicy`` (``mgdrake.lifting.policy.LoadPolicyCheckpoint``) that lifts
            instead of the controller (``controller`` then sets the episode length and the
            residual reference); a student policy needs ``cameras``.
    """
    pregrasp = reach.pregrasp
    scene = pregrasp.scene if perturbation is None else PerturbScene(pregrasp.scene,
                                                                     perturbation)
    config = LoadLiftingStationConfig("WithCameras") if cameras else LiftingStationConfig()
    config.station = Scenario(hand="arm", scene=scene)
    builder = DiagramBuilder()
    lifting = builder.AddNamedSystem("lifting_station", MakeLiftingStation(config,
                                                                           meshcat=meshcat))
    plant = LiftingStationPlant(lifting)
    q_default = plant.GetPositions(plant.CreateDefaultContext())
    q_start = StationPositions(reach.planning, plant, reach.timed.Position(0.0), q_default)
    q_goal = StationPositions(reach.planning, plant, reach.timed.Position(reach.timed.duration),
                              q_default)
    # The controller starts from the pre-grasp's own fingers (the reach may stop short of them).
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    for name, value in zip(HandModel().finger_joints, pregrasp.finger_positions):
        q_goal[plant.GetJointByName(name, hand).position_start()] = value
    switch_time = reach.timed.duration + settle_s
    duration = controller.duration_s
    if policy is None:
        lift = builder.AddNamedSystem("controller", LiftController(
            plant, pregrasp=pregrasp, config=dataclasses.replace(controller,
                                                                 start_time_s=switch_time),
            q_start=q_goal, hand_variant="arm"))
        builder.Connect(lifting.GetOutputPort("state"), lift.GetInputPort("state"))
    else:
        if policy.config.sees_point_cloud and not cameras:
            raise MgdrakeError("the vision policy needs the cameras' point cloud: simulate "
                               "with cameras")
        lift = AddLiftPolicy(builder, station=lifting, policy=policy, pregrasp=pregrasp,
                             q_start=q_goal, hand_variant="arm", reference=controller,
                             start_time_s=switch_time)
        duration = policy.config.episode_s or duration
    reach_ports = AddReachCommands(builder, station_plant=plant, planning=reach.planning,
                                   timed=reach.timed)
    for name, source in reach_ports.items():
        switch = builder.AddNamedSystem(f"{name}.switch", PhaseSwitch(
            source.size(), switch_time=switch_time))
        builder.Connect(source, switch.GetInputPort("before"))
        builder.Connect(lift.GetOutputPort(name), switch.GetInputPort("after"))
        builder.Connect(switch.GetOutputPort("output"), lifting.GetInputPort(name))
    logger = LogVectorOutput(lifting.GetOutputPort("lift_heights"), builder,
                             publish_period=1.0 / controller.rate_hz)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, q_start)
    bodies = [plant.GetBodyByName(n) for n in scene.InstanceNames()]
    if perturbation is not None:
        ApplyPerturbation(plant, lifting.GetSubsystemByName("station").GetSubsystemByName(
            "scene_graph"), context, bodies, perturbation)

    simulator = Simulator(diagram, context)
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=False)
    start = time.perf_counter()
    simulator.AdvanceTo(switch_time)
    moved = [np.linalg.norm(plant.EvalBodyPoseInWorld(plant_context, b).translation()
                            - o.X_WO.translation()) for b, o in zip(bodies, scene.objects)]
    simulator.AdvanceTo(switch_time + duration)
    seconds = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    log = logger.FindLog(context)
    lifting_context = lifting.GetMyContextFromRoot(context)
    heights = lifting.GetOutputPort("lift_heights").Eval(lifting_context)
    image = None
    if cameras:
        rgb = lifting.GetOutputPort(f"{config.cameras[0].name}.rgb_image").Eval(lifting_context)
        image = np.array(rgb.data, copy=True)[..., :3]
    return EpisodeOutcome(
        success=bool(lifting.GetOutputPort("success").Eval(lifting_context)[0]),
        object_heights_m=[float(h) for h in heights], times_s=log.sample_times(),
        heights_m=log.data().T, reach_end_s=switch_time,
        max_object_displacement_mm=1000.0 * float(max(moved)), camera_image=image,
        seconds=seconds)
