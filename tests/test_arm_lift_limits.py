"""The arm's lift is stretched until its commanded joint accelerations stay within the
driver's limits (``mgdrake.lifting.base_lift.ArmLiftDuration``,
``systems.lift_episode.ArmLiftWithinLimits``), and left as it is where they already do."""

import numpy as np
import pytest

from mgdrake.lifting.base_lift import (
    LIFT_LIMIT_MARGIN,
    ArmLiftDuration,
    ArmLiftPeaks,
    ArmPalmLift,
)
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.planning.driver_joints import LoadDriverJointsConfig, RobotPlant
from systems.lift_episode import ArmLiftWithinLimits

# The default run's reach end: the UR10e's six joints and the hand's wrist (WRJ1, WRJ0).
ARM_Q = [0.084, -1.4419, 2.4628, -0.6234, 1.9668, 0.2311]
WRIST_Q = {"WRJ1": -0.489, "WRJ0": -0.5405}
HEIGHT_M, PERIOD_S = 0.2, 0.02


@pytest.fixture(scope="module")
def plant_and_q():
    plant = RobotPlant()
    q = np.zeros(plant.num_positions())
    names = [j.model_joints[0] for j in LoadDriverJointsConfig().arm]
    for name, value in [*zip(names, ARM_Q), *WRIST_Q.items()]:
        q[plant.GetJointByName(name).position_start()] = value
    return plant, q


def _ControlPeriodAccelerations(plant, q, duration, offset_s):
    """|dv/dt| between the lift's targets issued every control period from ``offset_s``
    (what the export checks)."""
    lift = ArmPalmLift(plant, q, height=HEIGHT_M, duration=duration)
    v = np.array([lift.Targets(t)[1]
                  for t in np.arange(-offset_s, duration + PERIOD_S, PERIOD_S)])
    return np.abs(np.diff(v, axis=0)).max(axis=0) / PERIOD_S


def test_a_lift_over_the_acceleration_limit_is_stretched_to_the_shortest_within_it(
        plant_and_q):
    plant, q = plant_and_q
    speed, acceleration = ArmLiftPeaks(plant, q, height=HEIGHT_M, duration=1.0)
    # The default run's 1 s rise of 0.2 m: wrist_1 peaks at 3.14 rad/s^2 (the export's
    # figure), under the 5.0 limit: kept.
    assert acceleration[3] == pytest.approx(3.14, abs=0.05)
    unlimited = dict(max_velocity=10 * speed, max_acceleration=10 * acceleration)
    assert ArmLiftDuration(plant, q, height=HEIGHT_M, duration=1.0, period_s=PERIOD_S,
                           **unlimited) == 1.0
    # Half the peak acceleration allowed: the rise lasts about sqrt(2 / 0.98) s.
    limit = acceleration.max() / 2 * np.ones(6)
    fitted = ArmLiftDuration(plant, q, height=HEIGHT_M, duration=1.0, period_s=PERIOD_S,
                             max_velocity=10 * speed, max_acceleration=limit)
    assert fitted == pytest.approx(np.sqrt(2 / LIFT_LIMIT_MARGIN), abs=PERIOD_S + 1e-9)
    assert round(fitted / PERIOD_S, 6).is_integer()
    _, fitted_peak = ArmLiftPeaks(plant, q, height=HEIGHT_M, duration=fitted)
    assert (fitted_peak <= LIFT_LIMIT_MARGIN * limit).all()
    _, shorter_peak = ArmLiftPeaks(plant, q, height=HEIGHT_M, duration=fitted - PERIOD_S)
    assert (shorter_peak > LIFT_LIMIT_MARGIN * limit).any()
    # At the control rate, whatever the updates' phase, the commands stay within it.
    for offset in (0.0, 0.007, 0.013):
        assert (_ControlPeriodAccelerations(plant, q, fitted, offset) <= limit).all()


def test_the_episode_builder_fits_the_lift_to_the_driver_limits(plant_and_q):
    plant, q = plant_and_q
    config = LiftControllerConfig(lift_height_m=HEIGHT_M)
    assert ArmLiftWithinLimits(plant, q_start=q, controller=config) is config
    # The same rise in 0.5 s would command 4x the accelerations (12.6 rad/s^2 at wrist_1).
    fast = LiftControllerConfig(lift_height_m=HEIGHT_M, lift_s=0.5)
    fitted = ArmLiftWithinLimits(plant, q_start=q, controller=fast)
    assert 0.5 < fitted.lift_s < 1.0 and fitted.squeeze_s == fast.squeeze_s
    limits = np.array([j.max_acceleration for j in LoadDriverJointsConfig().arm])
    _, peak = ArmLiftPeaks(plant, q, height=HEIGHT_M, duration=fitted.lift_s)
    assert (peak <= limits).all()
