"""The executed run as timed joint trajectories: ``ExportTrajectory(reach, outcome)``.

The approach is the reach as the simulation played it: the ruckig-timed path of the arm
and the hand (``reach.timed``) sampled at the times the station's reach source samples it
(``mgdrake.planning.execute.PlaybackTimes``), its last point held over the settle. With
closed-loop acquisition (``mgdrake.pipeline.acquire``), the closing leg it planned after the
approach follows, sampled the same way from its start (phase ``closing_leg``). The close
and lift phases are the lifter's commands as the simulation logged them, one per control
period (``mgdrake.pipeline.simulate.IssuedCommands``): the controller's (or the learned
policy's) outputs, not a re-derivation. Both are mapped to the drivers' joints
(``mgdrake.planning.driver_joints``) and checked against their published limits; the format
is ``docs/TRAJECTORY_FORMAT.md``.
"""

import numpy as np

from mgdrake.grasp.provenance import ProcessStamp
from mgdrake.pipeline.reach import Reach
from mgdrake.pipeline.simulate import EpisodeOutcome
from mgdrake.planning.driver_joints import DefaultDriverJoints
from mgdrake.planning.execute import PlaybackTimes
from mgdrake.planning.joint_trajectory import INTERPOLATIONS, JointTrajectory, Phase
from mgdrake.provenance import RunProvenance


def _PlayedPoints(joints, planning, timed, *, start_s: float) -> tuple[np.ndarray, ...]:
    """(times [s], positions, velocities) of a timed path where the reach source sampled it
    (``PlaybackTimes`` from ``start_s``), in driver joints."""
    times = PlaybackTimes(timed.duration, start_time=start_s)
    return (start_s + times,
            joints.FromPlant(planning, np.stack([timed.Position(t) for t in times])),
            joints.FromPlant(planning, np.stack([timed.Velocity(t) for t in times])))


def ExportTrajectory(reach: Reach, outcome: EpisodeOutcome, *,
                     control_rate_hz: float) -> JointTrajectory:
    """The executed reach, closing leg (closed-loop acquisition's, when it ran) and lift as
    one checked joint trajectory.

    Args:
        reach: the executed reach (its timed path and planning plant).
        outcome: its simulation (``SimulateReachAndLift``), with the issued commands.
        control_rate_hz: the lifter's control rate (the simulation's log period).

    Raises:
        JointLimitError: a point exceeds a driver joint's limit (joint, time and limit
            named).
    """
    joints = DefaultDriverJoints()
    ends = outcome.phase_ends_s
    start_s, squeeze_end_s, end_s = ends["settle"], ends["squeeze"], ends["hold"]
    reach_t, reach_q, reach_v = _PlayedPoints(joints, reach.planning, reach.timed,
                                              start_s=0.0)
    spans = {"approach": (0.0, start_s)}
    cubic = [(reach_t, reach_q, reach_v)]
    closing = outcome.closing_leg
    if closing is not None:
        # The second diagram's reach source: the closing leg from where the arm and hand
        # were at the end of the approach's settle, its last point held over its settle.
        spans = {"approach": (0.0, closing.start_s), "closing_leg": (closing.start_s, start_s)}
        cubic.append(_PlayedPoints(joints, closing.planning, closing.timed,
                                   start_s=closing.start_s))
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
    # A leg that ends at the next phase's start hands over to it.
    played = [[x[t < spans[name][1] - 1e-9] for x in (t, q, v)]
              for name, (t, q, v) in zip(spans, cubic)]
    spans.update(close=(start_s, squeeze_end_s), lift=(squeeze_end_s, end_s))
    stamp = RunProvenance()
    trajectory = JointTrajectory(
        joint_names=joints.names, arm_joints=joints.num_arm,
        times_s=np.concatenate([t for t, _, _ in played] + [lift_times]),
        positions=np.concatenate([q for _, q, _ in played] + [lift_q]),
        velocities=np.concatenate([v for _, _, v in played] + [lift_v]),
        phases=[Phase(name, *spans[name], INTERPOLATIONS[name]) for name in spans],
        control_rate_hz=float(control_rate_hz), scene=reach.pregrasp.scene,
        provenance={"commit": stamp["commit"], "dirty": stamp["dirty"],
                    "date": stamp["date"], "code_version": ProcessStamp()[1],
                    "pregrasp": dict(reach.pregrasp.provenance),
                    "simulated_success": bool(outcome.success),
                    "simulated_heights_m": [float(h) for h in outcome.object_heights_m]})
    trajectory.CheckLimits(joints.config)
    return trajectory
