"""Open-loop replay of an exported joint trajectory in the simulated station.

``ReplayTrajectory(trajectory)`` rebuilds the run's scene from the file's scene block and
plays the file's points, with no controller and no feedback: the approach (and the closing
leg, where closed-loop acquisition ran) through the same reach source as the pipeline
(``systems.lift_episode.ReachPrefix``, cubic Hermite through the points, each leg's last
point held until the next leg starts), then the close and lift points held one control
period each
(``systems.command_player.CommandPlayer``), as a real cell would play the file. An optional
perturbation (object moves, friction, mass: ``mgdrake.lifting.perturbation``) asks what
open-loop execution does where the world differs from the plan. ``ReplayTrials`` runs the
unperturbed replay and a number of perturbed ones (the lifting protocol's draws), for
``apps/replay.py``.

The tracking error is the palm's distance from where the commanded arm joints put it
(``systems.episode_funnel``'s commanded palm), over the whole replay.
"""

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.all import Meshcat

from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation, PerturbationConfig, SamplePerturbation
from mgdrake.planning.driver_joints import (
    DefaultDriverJoints,
    LoadDriverJointsConfig,
    RobotPlant,
)
from mgdrake.planning.joint_trajectory import JointTrajectory, LoadJointTrajectory
from mgdrake.robot import WRIST_JOINTS, FingerJointNames

# A leg's last target holds until this long before the next leg's first: the step between
# them falls between two of the plant's 10 ms steps, as it did between the run's diagrams.
HOLD_UNTIL_S = 1e-6
from systems.command_player import CommandPlayer
from systems.episode_funnel import RecordEpisode
from systems.lift_episode import BuildLiftEpisode, ReachPrefix
from systems.lifting_station import LiftingStationConfig, LoadLiftingStationConfig


class SampledPath:
    """The approach's points as the timed path they sample (``TimedPath``'s interface):
    at the points' times it returns their values exactly, so the reach source plays the
    same cubic Hermite as the run did. Positions and velocities are the ``RobotPlant()``'s.
    """

    def __init__(self, times_s: np.ndarray, positions: np.ndarray, velocities: np.ndarray):
        self._t = np.asarray(times_s, dtype=float)
        self._q, self._v = np.asarray(positions, float), np.asarray(velocities, float)
        self._joints, self._plant = DefaultDriverJoints(), RobotPlant()
        self._zero = np.zeros(self._plant.num_positions())

    @property
    def duration(self) -> float:
        return float(self._t[-1])

    def _At(self, values: np.ndarray, t: float) -> np.ndarray:
        driver = np.array([np.interp(t, self._t, column) for column in values.T])
        return self._joints.ToPlant(self._plant, driver, self._zero)

    def Position(self, t: float) -> np.ndarray:
        return self._At(self._q, t)

    def Velocity(self, t: float) -> np.ndarray:
        return self._At(self._v, t)


@dataclass
class ReplayOutcome:
    """What one replay did.

    Attributes:
        success: every object rose at least the success height.
        object_heights_m: each object's final rise [m], by instance name.
        palm_tracking_error_mm: the palm's largest and mean (RMS) distance from its
            commanded position over the replay [mm] ({"max", "rms"}).
        perturbation: the perturbation replayed under (None: the file's scene as it is).
        seconds: wall time of the simulation [s].
    """

    success: bool
    object_heights_m: dict[str, float]
    palm_tracking_error_mm: dict[str, float]
    perturbation: dict | None = None
    seconds: float = 0.0


def ReplayTrajectory(trajectory: JointTrajectory, *, perturbation: Perturbation | None = None,
                     cameras: bool = False, meshcat: Meshcat | None = None) -> ReplayOutcome:
    """Plays ``trajectory`` open-loop in the station (see the module docstring).

    Args:
        trajectory: the exported run (``mgdrake.planning.joint_trajectory``).
        perturbation: move the objects, change their friction and mass (None: as planned).
        cameras: render the station's cameras (nothing reads them; for the recording).
        meshcat: record the replay into it.
    """
    joints = DefaultDriverJoints()
    close = trajectory.PhaseOf("close")
    legs = trajectory.CubicPhases()
    times, positions, velocities = [], [], []
    for k, (phase, rows) in enumerate(legs):
        times.append(trajectory.times_s[rows])
        positions.append(trajectory.positions[rows])
        velocities.append(trajectory.velocities[rows])
        if k + 1 < len(legs):  # the leg's last point holds until the next leg starts
            times.append([phase.end_s - HOLD_UNTIL_S])
            positions.append(positions[-1][-1:])
            velocities.append(velocities[-1][-1:])
    times = np.concatenate(times)
    path = SampledPath(times, np.concatenate(positions), np.concatenate(velocities))
    lift_rows = trajectory.times_s >= close.start_s - 1e-9
    arm_q, hand_q = joints.ToActuators(trajectory.positions[lift_rows])
    arm_v, hand_v = joints.ToActuators(trajectory.velocities[lift_rows])
    fingers = [k for k, name in enumerate(joints.HandActuatorNames())
               if name not in WRIST_JOINTS]
    period = 1.0 / trajectory.control_rate_hz
    player = CommandPlayer(
        times_s=trajectory.times_s[lift_rows], arm=np.hstack([arm_q, arm_v]),
        hand=np.hstack([hand_q, hand_v]), finger_rows=fingers, period_s=period,
        start_s=close.start_s, end_s=trajectory.duration_s)
    # The station's scenario wants a hand configuration: the close phase's first fingers.
    q_first = path.Position(0.0)
    first_lift = joints.ToPlant(RobotPlant(), trajectory.positions[lift_rows][0], q_first)
    plant = RobotPlant()
    pregrasp = PreGrasp(scene=trajectory.scene, q=[
        float(first_lift[plant.GetJointByName(n).position_start()])
        for n in FingerJointNames()])
    config = (LoadLiftingStationConfig("WithCameras") if cameras else LiftingStationConfig())
    episode = BuildLiftEpisode(
        pregrasp=pregrasp, hand="arm", controller=LiftControllerConfig(
            rate_hz=trajectory.control_rate_hz, object_poses="privileged"),
        perturbation=perturbation, station_config=config, meshcat=meshcat, player=player,
        reach=ReachPrefix(planning=plant, timed=path, settle_s=close.start_s - path.duration,
                          sample_times_s=times))
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=False)
    start = time.perf_counter()
    record = RecordEpisode(episode, period_s=period, commanded_from_s=0.0)
    seconds = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    errors = np.array([1000.0 * np.linalg.norm(X.translation() - C.translation())
                       for X, C in zip(record.X_WH, record.X_WH_commanded) if C is not None])
    return ReplayOutcome(
        success=record.success,
        object_heights_m=dict(zip(trajectory.scene.InstanceNames(), record.heights_m)),
        palm_tracking_error_mm={"max": float(errors.max()),
                                "rms": float(np.sqrt(np.mean(errors ** 2)))},
        perturbation=None if perturbation is None else dataclasses.asdict(perturbation),
        seconds=seconds)


@dataclass
class ReplayReport:
    """The unperturbed replay and the perturbed trials; ``ToJson()`` is ``--report``.

    Attributes:
        unperturbed: the replay in the file's scene.
        trials: the replays under the drawn perturbations.
        perturbation: the ranges they were drawn from.
        seed: the draws' seed.
    """

    unperturbed: ReplayOutcome
    trials: list[ReplayOutcome] = field(default_factory=list)
    perturbation: PerturbationConfig = field(default_factory=PerturbationConfig)
    seed: int = 0

    @property
    def success(self) -> bool:
        return self.unperturbed.success

    def ToJson(self) -> dict:
        first = self.unperturbed
        return {
            "success": first.success, "object_heights_m": first.object_heights_m,
            "palm_tracking_error_mm": first.palm_tracking_error_mm,
            "seconds": first.seconds,
            "trials": [dataclasses.asdict(t) for t in self.trials],
            "trial_success_rate": (sum(t.success for t in self.trials) / len(self.trials)
                                   if self.trials else None),
            "perturbation": dataclasses.asdict(self.perturbation), "seed": self.seed,
        }


def ReplayTrials(trajectory: JointTrajectory, *, trials: int = 0, seed: int = 0,
                 perturbation: PerturbationConfig | None = None, cameras: bool = False,
                 meshcat: Meshcat | None = None) -> ReplayReport:
    """The unperturbed replay (recorded into ``meshcat``), then ``trials`` perturbed ones.

    Trial k's perturbation is ``SamplePerturbation(perturbation, ..., seed=[seed, k])``.
    """
    perturbation = perturbation or PerturbationConfig()
    n = len(trajectory.scene.objects)
    return ReplayReport(
        unperturbed=ReplayTrajectory(trajectory, cameras=cameras, meshcat=meshcat),
        trials=[ReplayTrajectory(trajectory, perturbation=SamplePerturbation(
            perturbation, n, seed=[seed, k])) for k in range(trials)],
        perturbation=perturbation, seed=seed)


def LoadAndReplay(path, **kwargs) -> ReplayReport:
    """``ReplayTrials`` of the trajectory file at ``path`` (``apps/replay.py``), once it is
    checked against the driver joints' limits (a file a real cell would refuse is not
    replayed either).

    Raises:
        TrajectoryFileError: the file is missing, truncated or malformed.
        JointLimitError: a point exceeds a driver joint's limit.
    """
    trajectory = LoadJointTrajectory(path)
    trajectory.CheckLimits(LoadDriverJointsConfig())
    return ReplayTrials(trajectory, **kwargs)
