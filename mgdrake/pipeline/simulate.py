"""Reach and lift in one Drake simulation of the UR10e-mounted hand.

The episode is ``systems.lift_episode.BuildLiftEpisode``'s, with the reach as its prefix:
the lifting station (arm variant, optionally with its three RGB-D cameras) is driven by the
played reach trajectory until the reach has settled, and by the lifting controller after
that (``systems.phase_switch.PhaseSwitch`` on the ``arm.desired_state`` and
``hand.desired_state`` ports). The controller's timeline (squeeze, lift, hold) starts at the
switch. A learned lifting policy (``LiftPolicySystem``, with its residual reference
controller if it has one) can take the controller's place; it too starts at the switch.
Object heights are logged at the control rate; with a Meshcat, the whole episode is recorded
for an offline HTML page.
"""

import time
from dataclasses import dataclass

import numpy as np
from pydrake.all import Meshcat, Simulator

from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.pipeline.reach import Reach
from systems.lift_episode import BuildLiftEpisode, ReachPrefix
from systems.lifting_station import LiftingStationConfig, LoadLiftingStationConfig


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
    config = LoadLiftingStationConfig("WithCameras") if cameras else LiftingStationConfig()
    episode = BuildLiftEpisode(
        pregrasp=reach.pregrasp, hand="arm", controller=controller, perturbation=perturbation,
        station_config=config, policy=policy, meshcat=meshcat,
        reach=ReachPrefix(planning=reach.planning, timed=reach.timed, settle_s=settle_s),
        log_period_s=1.0 / controller.rate_hz)
    context, station, plant = episode.context, episode.station, episode.plant
    plant_context = plant.GetMyContextFromRoot(context)
    # Where this trial put the objects (the perturbation moved them from the planned scene).
    X_WO_start = [plant.EvalBodyPoseInWorld(plant_context, b) for b in episode.object_bodies]
    simulator = Simulator(episode.diagram, context)
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=False)
    start = time.perf_counter()
    simulator.AdvanceTo(episode.start_s)
    moved = [np.linalg.norm(plant.EvalBodyPoseInWorld(plant_context, b).translation()
                            - X_WO.translation())
             for b, X_WO in zip(episode.object_bodies, X_WO_start)]
    simulator.AdvanceTo(episode.end_s)
    seconds = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    log = episode.heights_logger.FindLog(context)
    station_context = station.GetMyContextFromRoot(context)
    heights = station.GetOutputPort("lift_heights").Eval(station_context)
    image = None
    if cameras:
        rgb = station.GetOutputPort(f"{config.cameras[0].name}.rgb_image").Eval(station_context)
        image = np.array(rgb.data, copy=True)[..., :3]
    return EpisodeOutcome(
        success=bool(station.GetOutputPort("success").Eval(station_context)[0]),
        object_heights_m=[float(h) for h in heights], times_s=log.sample_times(),
        heights_m=log.data().T, reach_end_s=episode.start_s,
        max_object_displacement_mm=1000.0 * float(max(moved)), camera_image=image,
        seconds=seconds)
