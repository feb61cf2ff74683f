"""The executed run as timed joint trajectories: ``ExportTrajectory(reach, outcome)``.

The approach is the reach as the simulation played it: the ruckig-timed path of the arm
and the hand (``reach.timed``) sampled at the times the station's reach source samples it
(``mgdrake.planning.execute.PlaybackTimes``), its last point held over the settle. The close
and lift phases are the lifter's commands as the simulation logged them, one per control
period (``mgdrake.pipeline.simulate.IssuedCommands``): the controller's (or the learned
policy's) outputs, not a re-derivation. Both are mapped to the drivers' joints
(``mgdrake.planning.driver_joints``) and checked against their published limits; the format
is ``docs/TRAJECTORY_FORMAT.md``.
"""

import numpy as np

from mgdrake.errors import MgdrakeError
from mgdrake.grasp.provenance import ProcessStamp
from mgdrake.pipeline.reach import Reach
from mgdrake.pipeline.simulate import EpisodeOutcome
from mgdrake.planning.driver_joints import DefaultDriverJoints
from mgdrake.planning.execute import PlaybackTimes
from mgdrake.planning.joint_trajectory import INTERPOLATIONS, JointTrajectory, Phase
from mgdrake.provenance import RunProvenance


class TrajectoryExportError(MgdrakeError, RuntimeError):
    """The run cannot be exported (e.g. it had a closing leg, which the format lacks)."""


def ExportTrajectory(reach: Reach, outcome: EpisodeOutcome, *,
                     control_rate_hz: float) -> JointTrajectory:
    """The executed reach and lift as one checked joint trajectory.

    Args:
        reach: the executed reach (its timed path and planning plant).
        outcome: its simulation (``SimulateReachAndLift``), with the issued commands.
        control_rate_hz: the lifter's control rate (the simulation's log period).

    Raises:
        TrajectoryExportError: the outcome has no issued commands (a run with closed-loop
            acquisition's closing leg).
        JointLimitError: a point exceeds a driver joint's limit (joint, time and limit
            named).
    """
    if outcome.commands is None:
        raise TrajectoryExportError(
            "the trajectory export covers runs whose lift follows the reach directly "
            "(acquisition.mode: off); this run had a closing leg")
    joints = DefaultDriverJoints()
    ends = outcome.phase_ends_s
    start_s, squeeze_end_s, end_s = ends["settle"], ends["squeeze"], ends["hold"]
    reach_times = PlaybackTimes(reach.timed.duration)
    reach_q = joints.FromPlant(reach.planning,
                               np.stack([reach.timed.Position(t) for t in reach_times]))
    reach_v = joints.FromPlant(reach.planning,
                               np.stack([reach.timed.Velocity(t) for t in reach_times]))
    # The command in force at the switch is the last one issued before it: it starts the
    # close phase at the switch itself.
    period = 1.0 / control_rate_hz
    issued = outcome.commands
    keep = (issued.times_s > start_s - period + 1e-9) & (issued.times_s < end_s - 1e-9)
    lift_times = np.maximum(issued.times_s[keep], start_s)
    arm, hand = issued.arm[keep], issued.hand[keep]
    n_arm, n_hand = arm.shape[1] // 2, hand.shape[1] // 2
    lift_q = joints.FromActuators(arm[:, :n_arm], hand[:, :n_hand])
    lift_v = joints.FromActuators(arm[:, n_arm:], hand[:, n_hand:])
    before = reach_times < start_s - 1e-9  # a reach that ends at the switch hands over
    spans = {"approach": (0.0, start_s), "close": (start_s, squeeze_end_s),
             "lift": (squeeze_end_s, end_s)}
    stamp = RunProvenance()
    trajectory = JointTrajectory(
        joint_names=joints.names, arm_joints=joints.num_arm,
        times_s=np.concatenate([reach_times[before], lift_times]),
        positions=np.concatenate([reach_q[before], lift_q]),
        velocities=np.concatenate([reach_v[before], lift_v]),
        phases=[Phase(name, *spans[name], INTERPOLATIONS[name]) for name in spans],
        control_rate_hz=float(control_rate_hz), scene=reach.pregrasp.scene,
        provenance={"commit": stamp["commit"], "dirty": stamp["dirty"],
                    "date": stamp["date"], "code_version": ProcessStamp()[1],
                    "pregrasp": dict(reach.pregrasp.provenance),
                    "simulated_success": bool(outcome.success),
                    "simulated_heights_m": [float(h) for h in outcome.object_heights_m]})
    trajectory.CheckLimits(joints.config)
    return trajectory
