"""The lift motion: the palm rises straight up on a minimum-jerk profile, orientation held.

Two ways to command it, one per station variant:

- ``FloatingBaseLift`` (floating hand): the base's x, y, z joints are world-aligned prismatic
  joints, so the lift is the base_z target rising by the profile (v_d its derivative); the
  other five base targets stay put.
- ``ArmPalmLift`` (UR10e): the palm's twist (0, 0, dz/dt) is integrated into arm joint targets
  by differential inverse kinematics on the *commanded* configuration (a damped
  least-squares step per control period, with a pose-error correction), so the command is
  smooth and independent of tracking errors.

Both take the commanded start positions of the driven joints (the ``base.desired_state`` or
``arm.desired_state`` order: actuator order) and return (q_d, v_d) at time ``t`` of the lift.

``ArmLiftDuration`` stretches the arm's lift until its commanded joint speeds and
accelerations stay within given limits: the commanded profile is a function of the start
configuration only, so it is checked before it is executed.
"""

import math

import numpy as np
from pydrake.all import JacobianWrtVariable, MultibodyPlant, RigidTransform

from mgdrake.robot import ARM_INSTANCE, BASE_INSTANCE, HAND_INSTANCE


def MinimumJerk(t: float, duration: float) -> tuple[float, float, float]:
    """(s, ds/dt, d2s/dt2) of the minimum-jerk ramp from 0 at t <= 0 to 1 at t >= duration."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= duration:
        return 1.0, 0.0, 0.0
    x = t / duration
    s = 10 * x**3 - 15 * x**4 + 6 * x**5
    ds = (30 * x**2 - 60 * x**3 + 30 * x**4) / duration
    dds = (60 * x - 180 * x**2 + 120 * x**3) / duration**2
    return s, ds, dds


class FloatingBaseLift:
    """Lift targets for the floating base's 6 actuated joints.

    Args:
        plant: the floating-variant station plant.
        q_start: the 6 base targets at the start of the lift (actuator order).
        height: the lift height [m].
        duration: the lift's duration [s].
    """

    def __init__(self, plant: MultibodyPlant, q_start: np.ndarray, *, height: float,
                 duration: float):
        base = plant.GetModelInstanceByName(BASE_INSTANCE)
        names = [plant.get_joint_actuator(i).joint().name()
                 for i in plant.GetJointActuatorIndices(base)]
        self._z = names.index("base_z")
        self._q_start = np.asarray(q_start, float).copy()
        self._height = height
        self._duration = duration

    def Targets(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        s, ds, _ = MinimumJerk(t, self._duration)
        q, v = self._q_start.copy(), np.zeros_like(self._q_start)
        q[self._z] += self._height * s
        v[self._z] = self._height * ds
        return q, v


class ArmPalmLift:
    """Lift targets for the UR10e's 6 joints by differential IK of the palm's straight rise.

    Args:
        plant: the arm-variant station plant.
        q_start: the plant's full position vector at the start of the lift (arm at its
            pre-grasp configuration); only the arm joints are moved.
        height: the lift height [m].
        duration: the lift's duration [s].
        damping: damped least-squares regularisation of the IK step.
    """

    def __init__(self, plant: MultibodyPlant, q_start: np.ndarray, *, height: float,
                 duration: float, damping: float = 1e-4):
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        plant.SetPositions(self._context, q_start)
        arm = plant.GetModelInstanceByName(ARM_INSTANCE)
        self._arm_v = [plant.get_joint_actuator(i).joint().velocity_start()
                       for i in plant.GetJointActuatorIndices(arm)]
        self._arm_q = [plant.get_joint_actuator(i).joint().position_start()
                       for i in plant.GetJointActuatorIndices(arm)]
        # An index, not the frame (see ``mgdrake.lifting.contacts.HandActuation.actuators``).
        self._palm_index = plant.GetFrameByName(
            "palm", plant.GetModelInstanceByName(HAND_INSTANCE)).index()
        self._X_WH0 = plant.CalcRelativeTransform(self._context, plant.world_frame(), self._palm)
        self._height, self._duration, self._damping = height, duration, damping
        self._q = np.asarray(q_start, float)[self._arm_q].copy()

    @property
    def _palm(self):
        return self._plant.get_frame(self._palm_index)

    def Targets(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        s, ds, _ = MinimumJerk(t, self._duration)
        X_WHd = RigidTransform(self._X_WH0.rotation(),
                               self._X_WH0.translation() + [0.0, 0.0, self._height * s])
        V_d = np.array([0, 0, 0, 0, 0, self._height * ds])
        self._plant.SetPositions(self._context, self._ArmPositions(self._q))
        X_WH = self._plant.CalcRelativeTransform(self._context, self._plant.world_frame(),
                                                 self._palm)
        J = self._plant.CalcJacobianSpatialVelocity(
            self._context, JacobianWrtVariable.kV, self._palm, np.zeros(3),
            self._plant.world_frame(), self._plant.world_frame())[:, self._arm_v]
        error = np.concatenate([
            (X_WHd.rotation() @ X_WH.rotation().inverse()).ToAngleAxis().angle()
            * (X_WHd.rotation() @ X_WH.rotation().inverse()).ToAngleAxis().axis(),
            X_WHd.translation() - X_WH.translation()])
        JJt = J @ J.T + self._damping * np.eye(6)
        self._q = self._q + J.T @ np.linalg.solve(JJt, error)  # reach X_WHd now
        v = J.T @ np.linalg.solve(JJt, V_d)
        return self._q.copy(), v

    def _ArmPositions(self, q_arm: np.ndarray) -> np.ndarray:
        q = self._plant.GetPositions(self._context)
        q[self._arm_q] = q_arm
        return q


# The commanded profile is checked every 5 ms (its 20 ms control-period differences are
# means over four of these steps) and fitted 2 % under the limits (the differential IK's
# per-period corrections make the profile only nearly a time scaling of one path).
LIFT_CHECK_STEP_S = 0.005
LIFT_LIMIT_MARGIN = 0.98


def ArmLiftPeaks(plant: MultibodyPlant, q_start: np.ndarray, *, height: float,
                 duration: float, step_s: float = LIFT_CHECK_STEP_S
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Each arm joint's largest commanded speed [rad/s] and acceleration [rad/s^2] over an
    ``ArmPalmLift`` (actuator order), its targets sampled every ``step_s``."""
    lift = ArmPalmLift(plant, q_start, height=height, duration=duration)
    v = np.array([lift.Targets(t)[1] for t in np.arange(0.0, duration + step_s, step_s)])
    return np.abs(v).max(axis=0), (np.abs(np.diff(v, axis=0)) / step_s).max(axis=0)


def ArmLiftDuration(plant: MultibodyPlant, q_start: np.ndarray, *, height: float,
                    duration: float, max_velocity: np.ndarray, max_acceleration: np.ndarray,
                    period_s: float) -> float:
    """The lift's duration: ``duration``, or the shortest multiple of ``period_s`` above it
    whose commanded arm joint speeds and accelerations stay ``LIFT_LIMIT_MARGIN`` under
    ``max_velocity`` and ``max_acceleration`` (actuator order).

    The rise's path is the same at any duration: its speeds scale with 1/duration and its
    accelerations with 1/duration^2 (the fitted duration is checked again).
    """
    max_velocity = LIFT_LIMIT_MARGIN * np.asarray(max_velocity, float)
    max_acceleration = LIFT_LIMIT_MARGIN * np.asarray(max_acceleration, float)
    fitted = duration
    for _ in range(5):
        speed, acceleration = ArmLiftPeaks(plant, q_start, height=height, duration=fitted)
        scale = max(float(np.max(speed / max_velocity)),
                    math.sqrt(float(np.max(acceleration / max_acceleration))))
        if scale <= 1.0:
            return fitted
        fitted = max(math.ceil(fitted * scale / period_s - 1e-9) * period_s,
                     fitted + period_s)
    return fitted
