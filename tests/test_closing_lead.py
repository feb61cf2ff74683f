"""The squeeze's closing lead: fingers started off the pre-grasp close onto it in
``closing_lead_s``; a hand started at the pre-grasp gets no lead."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.all import Simulator

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.contacts import CachedHandModel
from mgdrake.lifting.controller_config import ControllerConfigError, LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.pipeline.arrival import OpenedFingers
from mgdrake.robot import HAND_INSTANCE, WRIST_JOINTS
from mgdrake.station import ServoLagTimes
from systems.lift_controller import LEAD_DEADBAND_RAD, ClosingLeadGains
from systems.lift_episode import BuildEpisode, EpisodeTask

FIXTURE = Path(__file__).parent / "data" / "pregrasps_small.yaml"
CUBE_AND_CYLINDER = 4  # fixture record
OPENING = 0.15  # of the way to the open hand: the fingers start 0.02-0.1 rad off


def test_the_lead_brings_a_first_order_servo_to_its_goal_in_the_lead_time():
    lags, lead = np.array([0.1, 0.2]), 0.06
    q0, q_goal = np.array([0.3, -0.2]), np.array([0.5, 0.1])
    target = q_goal + ClosingLeadGains(lags, lead) * (q_goal - q0)
    reached = target + (q0 - target) * np.exp(-lead / lags)  # the servo's step response
    np.testing.assert_allclose(reached, q_goal, atol=1e-12)
    assert not ClosingLeadGains(lags, 0.0).any()
    with pytest.raises(ValueError, match="positive"):
        ClosingLeadGains(np.array([0.1, 0.0]), lead)
    with pytest.raises(ControllerConfigError, match="closing_lead_s"):
        LiftControllerConfig(closing_lead_s=0.5).Validate()  # longer than the squeeze


def _FingerCommands(lead_s: float, opening: float, until_s: float):
    """(the commanded hand joints at ``until_s``, the joints there, the pre-grasp's, the
    rows of the finger actuators, the servos' lags, the joints' (lower, upper) limits), all
    in actuator order, of the model-based controller on the floating hand, its fingers
    started ``opening`` of the way to the open hand."""
    pregrasp = LoadPreGrasps(FIXTURE)[CUBE_AND_CYLINDER]
    task = EpisodeTask(pregrasp=pregrasp,
                       controller=LiftControllerConfig(closing_lead_s=lead_s),
                       perturbation=Perturbation.Identity(len(pregrasp.scene.objects)))
    episode = BuildEpisode(task)
    plant = episode.plant
    context = plant.GetMyMutableContextFromRoot(episode.context)
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    actuators = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices(hand)]
    rows = [k for k, a in enumerate(actuators) if a.joint().name() not in WRIST_JOINTS]
    starts = [a.joint().position_start() for a in actuators]
    q_pre = plant.GetPositions(context)[starts]
    names = CachedHandModel().finger_joints
    opened = OpenedFingers(pregrasp.finger_positions, opening)
    for name, angle in zip(names, opened):
        plant.GetJointByName(name, hand).set_angle(context, angle)
    Simulator(episode.diagram, episode.context).AdvanceTo(until_s)
    command = episode.lifter.GetOutputPort("hand.desired_state").Eval(
        episode.lifter.GetMyContextFromRoot(episode.context))[:len(actuators)]
    limits = (np.array([a.joint().position_lower_limits()[0] for a in actuators]),
              np.array([a.joint().position_upper_limits()[0] for a in actuators]))
    return command, plant.GetPositions(context)[starts], q_pre, rows, (
        ServoLagTimes(plant, hand)), limits


def test_a_hand_at_the_pre_grasp_gets_no_lead():
    with_lead, *_ = _FingerCommands(LiftControllerConfig().closing_lead_s, 0.0, 0.04)
    without, *_ = _FingerCommands(0.0, 0.0, 0.04)
    np.testing.assert_array_equal(with_lead, without)


def test_fingers_started_open_lead_their_targets_and_close_faster():
    lead_s = LiftControllerConfig().closing_lead_s  # the default
    command, _, q_pre, rows, lags, (lower, upper) = _FingerCommands(lead_s, OPENING, 0.02)
    plain, *_ = _FingerCommands(0.0, OPENING, 0.02)
    opened_by = q_pre - _FingerCommands(0.0, OPENING, 0.0)[1]
    moved = [k for k in rows if abs(opened_by[k]) > 1e-3]
    assert moved  # the opening moved fingers off the pre-grasp
    inside = [k for k in moved if lower[k] + 1e-9 < command[k] < upper[k] - 1e-9]
    assert len(inside) >= len(moved) // 2  # the rest are clipped at a joint limit
    lead = command - plain  # the lead alone, from the squeeze's start
    beyond = np.sign(opened_by) * np.maximum(np.abs(opened_by) - LEAD_DEADBAND_RAD, 0.0)
    # (The servos read the joints up to 0.001 rad off where they were set.)
    np.testing.assert_allclose(lead[inside], (ClosingLeadGains(lags, lead_s) * beyond)[inside],
                               rtol=0.05, atol=0.003)
    # Where the fingers are when a short lead ends: nearer the pre-grasp than without it
    # (the servos are not quite first order, and some fingers meet their objects first; by
    # the default's 0.15 s most fingers have met them either way).
    short_s = 0.06
    _, q_led, *_ = _FingerCommands(short_s, OPENING, short_s)
    _, q_plain, *_ = _FingerCommands(0.0, OPENING, short_s)
    left_led = np.abs(q_pre - q_led)[moved].mean()
    left_plain = np.abs(q_pre - q_plain)[moved].mean()
    assert left_led < 0.75 * left_plain, (left_led, left_plain)  # measured: 0.028 against 0.044
