"""Executing a timed reach in the arm-variant station and measuring what it disturbed.

The timed path becomes a cubic-Hermite ``PiecewisePolynomial`` played by a
``TrajectorySource``; selector gains route its positions and velocities to the station's
``arm.desired_state`` and ``hand.desired_state`` ports (the PD actuators track them, with
gravity feed-forward). Each commanded position leads the path by its servo's lag
(``mgdrake.station.ServoLagTimes``) times the path's speed, so the joints move on the
planned, collision-checked path rather than behind it. After the motion and a short
settle, ``ExecuteReach`` reports the palm's arrival error and how far each object moved.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.all import (
    Context,
    Diagram,
    DiagramBuilder,
    MatrixGain,
    MultibodyPlant,
    OutputPort,
    PiecewisePolynomial,
    Simulator,
    TrajectorySource,
)

from mgdrake.planning.timing import TimedPath
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE
from mgdrake.station import MakeStation, Scenario, ServoLagTimes

PLAYBACK_RATE_HZ = 100.0  # the played reach's samples (cubic Hermite in between)


@dataclass
class ExecutionResult:
    palm_position_error_m: float
    palm_rotation_error_deg: float
    object_displacement_m: list[float]
    X_WH_reached: object


def _Selector(planning: MultibodyPlant, station_plant: MultibodyPlant, instance) -> np.ndarray:
    """Maps planning [q; v] to the desired state [q_d; v_d] of ``instance``'s actuators,
    with q_d = q + lag v: the position leads by each servo's lag (``ServoLagTimes``)."""
    n = planning.num_positions()
    rows = []
    for index in station_plant.GetJointActuatorIndices(instance):
        joint = station_plant.get_joint_actuator(index).joint()
        rows.append(planning.GetJointByName(joint.name()).position_start())
    S = np.zeros((2 * len(rows), 2 * n))
    for k, (i, lag) in enumerate(zip(rows, ServoLagTimes(station_plant, instance))):
        S[k, i] = 1.0
        S[k, n + i] = lag
        S[len(rows) + k, n + i] = 1.0
    return S


def PlaybackTimes(duration: float, *, rate: float = PLAYBACK_RATE_HZ,
                  start_time: float = 0.0) -> np.ndarray:
    """The times (from the path's start) at which a timed path is sampled to be played.

    Every 1/rate, and the path's end exactly (dropping a sample that rounding puts at the
    end too; a very short path still gets two samples), strictly increasing once shifted to
    the simulation's clock by ``start_time``.
    """
    duration = max(duration, 1e-6)
    times = np.arange(0.0, duration + 1.0 / rate, 1.0 / rate)
    times[-1] = min(times[-1], duration)
    return np.append(times[:-1][start_time + times[:-1] < start_time + times[-1]], times[-1])


def AddReachCommands(builder: DiagramBuilder, *, station_plant: MultibodyPlant,
                     planning: MultibodyPlant, timed: TimedPath,
                     rate: float = PLAYBACK_RATE_HZ, start_time: float = 0.0,
                     times: np.ndarray | None = None) -> dict[str, OutputPort]:
    """Adds the played reach (a TrajectorySource and selector gains) to a diagram.

    Args:
        builder: the diagram being built.
        station_plant: the station's plant (its arm and hand actuators are commanded).
        planning: the planning plant the path was planned with (joint names are matched).
        timed: the timed joint path.
        rate: sampling rate of the played trajectory [Hz].
        start_time: the simulation time at which the path starts (it holds its first
            configuration before) [s].
        times: the sample times from the path's start (increasing); None:
            ``PlaybackTimes(timed.duration, rate=rate, start_time=start_time)``.

    Returns:
        {"arm.desired_state": port, "hand.desired_state": port}: the reach's commands.
    """
    if times is None:
        times = PlaybackTimes(timed.duration, rate=rate, start_time=start_time)
    q = np.stack([timed.Position(t) for t in times], axis=1)
    v = np.stack([timed.Velocity(t) for t in times], axis=1)
    source = builder.AddNamedSystem("reach", TrajectorySource(
        PiecewisePolynomial.CubicHermite(start_time + times, q, v),
        output_derivative_order=1))
    ports = {}
    for port, instance in (("arm.desired_state", ARM_INSTANCE),
                           ("hand.desired_state", HAND_INSTANCE)):
        gain = builder.AddSystem(MatrixGain(_Selector(
            planning, station_plant, station_plant.GetModelInstanceByName(instance))))
        builder.Connect(source.get_output_port(), gain.get_input_port())
        ports[port] = gain.get_output_port()
    return ports


def CopyJointPositions(*, source: MultibodyPlant, target: MultibodyPlant,
                       q_source: np.ndarray, q_target: np.ndarray) -> np.ndarray:
    """``q_target`` with every one-DoF joint the two plants share (by name) set from
    ``q_source``: a planning-plant configuration into a station's, or back."""
    q = np.array(q_target, dtype=float)
    for j in source.GetJointIndices():
        joint = source.get_joint(j)
        if joint.num_positions() == 1 and target.HasJointNamed(joint.name()):
            q[target.GetJointByName(joint.name()).position_start()] = (
                q_source[joint.position_start()])
    return q


def StationPositions(planning: MultibodyPlant, station_plant: MultibodyPlant,
                     q_planning: np.ndarray, q_station: np.ndarray) -> np.ndarray:
    """``q_station`` with the robot joints set from a planning-plant configuration."""
    return CopyJointPositions(source=planning, target=station_plant, q_source=q_planning,
                              q_target=q_station)


def BuildReachPlayback(scenario: Scenario, *, planning: MultibodyPlant, timed: TimedPath,
                       rate: float = PLAYBACK_RATE_HZ) -> tuple[Diagram, Context, MultibodyPlant]:
    """The station of ``scenario`` playing the timed reach (``AddReachCommands``).

    Returns:
        (the diagram, its context at the path's first configuration, the station's plant).
    """
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    plant = station.GetSubsystemByName("plant")
    for port, output in AddReachCommands(builder, station_plant=plant, planning=planning,
                                         timed=timed, rate=rate).items():
        builder.Connect(output, station.GetInputPort(port))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    # Start exactly at the path's first configuration.
    plant.SetPositions(plant_context, StationPositions(
        planning, plant, timed.Position(0.0), plant.GetPositions(plant_context)))
    return diagram, context, plant


def ExecuteReach(scenario: Scenario, planning: MultibodyPlant, timed: TimedPath,
                 X_WH_target, *, settle: float = 0.5,
                 rate: float = PLAYBACK_RATE_HZ) -> ExecutionResult:
    """Simulates the timed reach from the path's first configuration.

    Args:
        scenario: the arm-variant scenario (its scene holds the objects).
        planning: the planning plant the path was planned with (joint names are matched).
        timed: the timed joint path.
        X_WH_target: the pre-grasp palm pose, for the arrival error.
        settle: simulated time after the motion [s].
        rate: sampling rate of the played trajectory [Hz].
    """
    diagram, context, plant = BuildReachPlayback(scenario, planning=planning, timed=timed,
                                                 rate=rate)
    plant_context = plant.GetMyContextFromRoot(context)
    objects = [plant.GetBodyByName(name) for name in scenario.scene.InstanceNames()]
    before = [plant.EvalBodyPoseInWorld(plant_context, b).translation() for b in objects]
    Simulator(diagram, context).AdvanceTo(timed.duration + settle)
    X = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName("palm"))
    after = [plant.EvalBodyPoseInWorld(plant_context, b).translation() for b in objects]
    return ExecutionResult(
        float(np.linalg.norm(X.translation() - X_WH_target.translation())),
        float(np.degrees(X.rotation().InvertAndCompose(X_WH_target.rotation())
                         .ToAngleAxis().angle())),
        [float(np.linalg.norm(a - b)) for a, b in zip(after, before)], X)
