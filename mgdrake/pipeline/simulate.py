"""Reach and lift in a Drake simulation of the UR10e-mounted hand.

The episode is ``systems.lift_episode.BuildLiftEpisode``'s, with the reach as its prefix:
the lifting station (arm variant, optionally with its three RGB-D cameras) is driven by the
played reach trajectory until the reach has settled, and by the lifting controller after
that (``systems.phase_switch.PhaseSwitch`` on the ``arm.desired_state`` and
``hand.desired_state`` ports). The controller's timeline (squeeze, lift, hold) starts at the
switch. A learned lifting policy (``LiftPolicySystem``, with its residual reference
controller if it has one) can take the controller's place; it too starts at the switch.
The palm and the objects are sampled at the control rate (``systems.episode_funnel``), which
gives the heights over time and the per-phase funnel of where an object was lost. With
closed-loop acquisition (``mgdrake.pipeline.acquire``) a second diagram continues the first
after the reach: the closing leg and the lift. With a Meshcat, the whole episode is
recorded for an offline HTML page. The lifter's commands are logged as it issued them
(``IssuedCommands``), and the closing leg kept as it was played, for the exported
trajectory (``mgdrake.pipeline.export``).
"""

import time
from dataclasses import dataclass

import numpy as np
from pydrake.all import Meshcat

from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.pipeline.acquire import (
    AcquireGrasp,
    Acquisition,
    AcquisitionConfig,
    AcquisitionTime,
)
from mgdrake.pipeline.reach import Reach
from systems.episode_funnel import (
    ConcatenateRecords,
    Funnel,
    PhaseFunnel,
    PhaseTimes,
    RecordEpisode,
)
from systems.lift_episode import BuildLiftEpisode, LiftEpisode, ReachPrefix
from systems.lifting_station import LiftingStationConfig, LoadLiftingStationConfig


@dataclass
class IssuedCommands:
    """The lifter's commands, one per control period, as it issued them.

    Attributes:
        times_s: (N,) when each was issued [s].
        arm: (N, 12) the arm's [q_d, v_d] (actuator order).
        hand: (N, 40) the hand's [q_d, v_d] (actuator order).
    """

    times_s: np.ndarray
    arm: np.ndarray
    hand: np.ndarray


def ReadIssuedCommands(episode: LiftEpisode, *, period_s: float) -> IssuedCommands:
    """The commands an episode built with ``command_log_period_s=period_s`` logged.

    A periodic publish at t sees the discrete state before the update at t: each sample is
    the command issued one period earlier (exact for the model-based controllers, whose
    updates fall on the same multiples of the period; a learned policy's updates are
    offset to its start, so its samples may lag by less than a period).
    """
    logs = {name: logger.FindLog(episode.context)
            for name, logger in episode.command_loggers.items()}
    arm, hand = logs["arm.desired_state"], logs["hand.desired_state"]
    times = arm.sample_times() - period_s
    keep = times >= 0.0
    return IssuedCommands(times_s=times[keep], arm=arm.data().T[keep],
                          hand=hand.data().T[keep])


@dataclass
class EpisodeOutcome:
    """What the simulation measured.

    Attributes:
        success: every object rose at least the success height above its start.
        object_heights_m: each object's final rise above its start [m].
        times_s: sample times, at the control rate [s].
        heights_m: (T, O) each object's rise above its start over time [m].
        reach_end_s: when the lift took over [s].
        max_object_displacement_mm: how far the reach moved the objects, at the switch [mm].
        funnel: the per-phase funnel (``systems.episode_funnel.Funnel``): where each
            dropped object was lost, and the phases' ends (``phase_ends_s``).
        phase_ends_s: phase name -> its end [s].
        acquisition: what closed-loop acquisition did (``mgdrake.pipeline.acquire``), or
            None when it did not run.
        camera_image: an RGB frame at the end, from the station's overview camera (the
            first camera if it has none; None without cameras).
        seconds: wall time of the simulation [s].
        commands: the lifter's issued commands (``IssuedCommands``).
        closing_leg: closed-loop acquisition's closing leg as the second diagram played it
            (its timed path, start and settle), or None when the lift followed the reach.
    """

    success: bool
    object_heights_m: list[float]
    times_s: np.ndarray
    heights_m: np.ndarray
    reach_end_s: float
    max_object_displacement_mm: float
    funnel: Funnel
    phase_ends_s: dict[str, float]
    acquisition: Acquisition | None = None
    camera_image: np.ndarray | None = None
    seconds: float = 0.0
    commands: IssuedCommands | None = None
    closing_leg: ReachPrefix | None = None


def SimulateReachAndLift(reach: Reach, *, controller: LiftControllerConfig,
                         cameras: bool = True, meshcat: Meshcat | None = None,
                         settle_s: float = 0.3,
                         perturbation: Perturbation | None = None,
                         policy=None,
                         acquisition: AcquisitionConfig | None = None) -> EpisodeOutcome:
    """Simulates the reach to ``reach.pregrasp`` and the lift.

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
        acquisition: closed-loop acquisition (``mode`` "close", "look_again" or
            "look_first"; the looking modes render the cameras once, whatever ``cameras``
            says);
            None or "off": the lift follows the reach directly, in one diagram.
    """
    acquisition = (acquisition or AcquisitionConfig()).Validate()
    config = (LoadLiftingStationConfig("WithCameras") if cameras or acquisition.looks_again
              else LiftingStationConfig())
    period = 1.0 / controller.rate_hz
    first = BuildLiftEpisode(
        pregrasp=reach.pregrasp, hand="arm", controller=controller, perturbation=perturbation,
        station_config=config, policy=policy, meshcat=meshcat,
        reach=ReachPrefix(planning=reach.planning, timed=reach.timed, settle_s=settle_s),
        pose_estimator=acquisition.estimator if acquisition.looks_again else None,
        tracker_estimator=acquisition.estimator, command_log_period_s=period)
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=False)
    start = time.perf_counter()
    episode, executed, info = first, reach.pregrasp, None
    if acquisition.closes:
        approach = RecordEpisode(first, period_s=period,
                                 until_s=AcquisitionTime(first, acquisition, reach.timed))
        episode, info = AcquireGrasp(first, reach=reach, controller=controller,
                                     config=acquisition, perturbation=perturbation,
                                     policy=policy, station_config=config, meshcat=meshcat,
                                     command_log_period_s=period)
        record = ConcatenateRecords(approach, RecordEpisode(episode, period_s=period))
        executed = episode.pregrasp
    else:
        record = RecordEpisode(first, period_s=period)
    seconds = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    # Looking first plays the rest of the reach in the second diagram, re-planned perhaps to
    # another duration: the reach ends where that ends.
    approach_end_s = (episode.reach.start_s + episode.reach.timed.duration
                      if acquisition.looks_first else reach.timed.duration)
    phases = PhaseTimes(approach_end_s=approach_end_s, lift_start_s=episode.start_s,
                        squeeze_s=controller.squeeze_s, lift_s=episode.controller.lift_s,
                        end_s=episode.end_s)
    funnel = PhaseFunnel(record, reach.pregrasp, phases, executed=executed)
    image = None
    if cameras:
        station = episode.station
        camera = (config.overview_cameras or config.cameras)[0]
        rgb = station.GetOutputPort(f"{camera.name}.rgb_image").Eval(
            station.GetMyContextFromRoot(episode.context))
        image = np.array(rgb.data, copy=True)[..., :3]
    z0 = np.array([X.translation()[2] for X in record.X_WO[0]])
    return EpisodeOutcome(
        success=record.success, object_heights_m=record.heights_m, times_s=record.times_s,
        heights_m=np.array([[X.translation()[2] for X in poses] for poses in record.X_WO]) - z0,
        reach_end_s=first.start_s,
        # At the switch to the lift: the reach's settle ends (an acquisition's closing leg
        # comes after it).
        max_object_displacement_mm=float(max(funnel.world_mm["settle"])), funnel=funnel,
        phase_ends_s=phases.Ends(), acquisition=info, camera_image=image, seconds=seconds,
        commands=ReadIssuedCommands(episode, period_s=period),
        closing_leg=episode.reach if acquisition.closes else None)
