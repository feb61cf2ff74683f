"""Closed-loop grasp acquisition on the arm (``mgdrake.pipeline.acquire``): the corrected
pre-grasp follows the objects, and a perturbed reach is corrected from the cameras."""

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest
from pydrake.all import RigidTransform

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.grasp.program import PreGraspProgram
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.pipeline.acquire import (
    AcquireGrasp,
    AcquisitionConfig,
    AcquisitionError,
    AcquisitionTime,
    CorrectPreGrasp,
    FollowedPreGrasp,
)
from mgdrake.pipeline.reach_tail import (
    ApproachPoseTime,
    ArmConfigurationFor,
    ClearedArrivalChange,
    ReachCorrection,
    ReplannedReachTail,
    ShiftedReachTail,
)
from mgdrake.planning.ik import UnreachableError
from mgdrake.planning.planning_plant import MakePlanningPlant
from mgdrake.pipeline.tail_intrusion import MovedScene, Penetrations
from mgdrake.pipeline.arrival import ARRIVAL_GAP_M, _BodiesClearance
from mgdrake.pipeline.reach import PlanFirstReachable
from mgdrake.pipeline.run import SelectionRequest
from mgdrake.pipeline.simulate import SimulateReachAndLift
from mgdrake.robot import HAND_INSTANCE, PALM_LINK, FingerJointNames
from systems.episode_funnel import RecordEpisode
from systems.lift_episode import BuildLiftEpisode, ReachPrefix
from systems.lifting_station import LoadLiftingStationConfig

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"
DEFAULT_PREGRASPS = Path(__file__).with_name("data") / "default_pregrasps.yaml"
SHIFT = np.array([0.004, -0.003, 0.0])  # m: where the cube really is, off the plan


@pytest.fixture(scope="module")
def cube():
    """The fixture's first one-cube pre-grasp (it lifts on the arm)."""
    return LoadPreGrasps(FIXTURE)[0]


@pytest.fixture(scope="module")
def reach(cube):
    """The arm's planned reach to it."""
    return PlanFirstReachable([cube], finger_opening=SelectionRequest().finger_opening,
                              progress=lambda line: None)


def test_the_corrected_pregrasp_moves_with_its_object(cube):
    X_WO = cube.scene.objects[0].X_WO
    moved = RigidTransform(X_WO.rotation(), X_WO.translation() + SHIFT)
    corrected, solved = CorrectPreGrasp(cube, [moved])
    assert solved
    palm_shift = corrected.X_WH.translation() - cube.X_WH.translation()
    # The hand follows the cube: the palm moves by its displacement (to a millimetre), and
    # the fingers keep their shape.
    assert np.linalg.norm(palm_shift - SHIFT) < 1e-3
    assert np.max(np.abs(corrected.finger_positions - cube.finger_positions)) < 0.1
    assert corrected.scene.objects[0].X_WO.translation() == pytest.approx(moved.translation())
    # Measured exactly: the corrected hand does not sink into the moved cube.
    assert PreGraspProgram(corrected.scene).Measure(corrected)["PN_mm"] < 1.0


def _Acquire(cube, reach, mode: str, correction: str = "program", *, shift=SHIFT,
             correct_above_m: float | None = None, expected_shift_mm: float | None = None):
    """The cube's approach, moved by ``shift``, simulated to the acquisition's time, then the
    acquisition (no fallback allowed: the cube is in view); returns (approach, lift, info,
    time)."""
    moved = Perturbation(offsets_m=[list(shift[:2])], yaws_deg=[0.0], friction=[0.9],
                         mass_scale=[1.0])
    controller = LiftControllerConfig(lift_height_m=0.2)
    cameras = LoadLiftingStationConfig("WithCameras")
    config = AcquisitionConfig(mode=mode, correction=correction,
                               correct_above_m=correct_above_m).Validate()
    approach = BuildLiftEpisode(pregrasp=cube, hand="arm", controller=controller,
                                perturbation=moved, station_config=cameras,
                                reach=ReachPrefix(planning=reach.planning, timed=reach.timed),
                                pose_estimator=config.estimator)
    looks_at = AcquisitionTime(approach, config, reach.timed)
    RecordEpisode(approach, until_s=looks_at)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lift, info = AcquireGrasp(approach, reach=reach, controller=controller, config=config,
                                  perturbation=moved, station_config=cameras)
    assert info.estimated == [True] and info.estimation_error_mm[0] < 1.0
    if expected_shift_mm is None:
        expected_shift_mm = 0.0 if correction == "clear" else 1000 * np.linalg.norm(shift)
    assert info.solved and abs(info.palm_shift_mm - expected_shift_mm) < 2.0
    return approach, lift, info, looks_at


def test_acquisition_sees_the_moved_cube_corrects_the_grasp_and_lifts_it(cube, reach):
    approach, lift, info, looks_at = _Acquire(cube, reach, "look_again")
    assert looks_at == approach.start_s
    # The second episode continues the first: same time, the lift after the closing leg.
    assert lift.context.get_time() == pytest.approx(approach.start_s)
    assert lift.start_s == pytest.approx(approach.start_s + info.closing_s
                                         + AcquisitionConfig().settle_s)
    record = RecordEpisode(lift)
    assert record.success and min(record.heights_m) >= 0.10


def test_the_shifted_reach_tail_starts_on_the_plan_and_ends_on_the_correction(reach):
    timed = reach.timed
    t_a = ApproachPoseTime(timed)
    # The reach rests at its approach pose: the end of its first leg.
    assert timed.Velocity(t_a) == pytest.approx(np.zeros(timed.Position(0.0).size), abs=1e-9)
    assert 0.0 < t_a < timed.duration
    delta = np.linspace(-0.01, 0.01, timed.Position(0.0).size)
    tail = ShiftedReachTail(timed, from_s=t_a, delta=delta)
    # Same clock from the approach pose on: it starts where the plan is and ends shifted.
    assert tail.duration == pytest.approx(timed.duration - t_a)
    assert tail.Position(0.0) == pytest.approx(timed.Position(t_a), abs=1e-12)
    assert tail.Position(tail.duration) == pytest.approx(timed.Position(timed.duration) + delta)
    # Its velocity is its position's derivative (the blend's rate included).
    t = 0.4 * tail.duration
    numeric = (tail.Position(t + 1e-5) - tail.Position(t - 1e-5)) / 2e-5
    assert tail.Velocity(t) == pytest.approx(numeric, abs=1e-4)
    assert np.abs(tail.Velocity(t) - timed.Velocity(t + t_a)).max() > 1e-4


def test_looking_first_corrects_the_rest_of_the_reach_for_the_moved_cube(cube, reach):
    approach, lift, info, looks_at = _Acquire(cube, reach, "look_first")
    assert looks_at == pytest.approx(ApproachPoseTime(reach.timed))
    # The rest of the reach keeps the plan's clock and ends with the palm on the corrected
    # pre-grasp.
    assert info.closing_s == pytest.approx(reach.timed.duration - looks_at)
    assert lift.start_s == pytest.approx(approach.start_s)
    plant = reach.planning
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, lift.reach.timed.Position(info.closing_s))
    X_WH = plant.CalcRelativeTransform(context, plant.world_frame(), plant.GetBodyByName(
        PALM_LINK, plant.GetModelInstanceByName(HAND_INSTANCE)).body_frame())
    assert np.linalg.norm(X_WH.translation() - lift.pregrasp.X_WH.translation()) < 1e-4
    record = RecordEpisode(lift)
    assert record.success and min(record.heights_m) >= 0.10


def test_looking_first_keeps_the_plan_where_the_moved_cube_stays_out_of_its_way(cube, reach):
    """The cube moved 5 mm away from the fingers (+x): the rest of the reach comes no deeper
    into it than planned, so the gated look plays the plan; moved 5 mm the other way, the
    reach would come 3.5 mm into it, and the gate corrects the grasp."""
    approach, lift, info, looks_at = _Acquire(
        cube, reach, "look_first", shift=np.array([0.005, 0.0, 0.0]), correct_above_m=0.001,
        expected_shift_mm=0.0)
    assert not info.corrected and info.tail_intrusion_mm == pytest.approx(0.0, abs=0.05)
    assert lift.pregrasp is reach.pregrasp
    tail = lift.reach.timed
    assert tail.Position(tail.duration) == pytest.approx(
        reach.timed.Position(reach.timed.duration), abs=1e-12)
    shift = np.array([-0.005, 0.0, 0.0])
    approach, lift, info, looks_at = _Acquire(cube, reach, "look_first", shift=shift,
                                              correct_above_m=0.001)
    assert info.corrected and info.tail_intrusion_mm > 2.0
    assert lift.pregrasp is not reach.pregrasp


def _Deepest(scene, q_samples, obj: str) -> float:
    """The deepest penetration into the object ``obj`` over the samples [m]."""
    return max([0.0] + [d for sample in Penetrations(scene, q_samples)
                        for pair, d in sample.items() if obj in pair])


def test_the_replanned_way_in_keeps_clear_of_the_moved_cube():
    """The default pair's cube moved 5 mm towards the middle finger: the planned rest of the
    reach would come 3.3 mm into it; planned again for the cube where it is (the middle
    finger's arrival cleared of it), the rest of the reach starts where the plan is at the
    approach pose, does not touch the cube, ends on the same palm pose, and keeps the
    cylinder's planned contact (0.9 mm) as it was."""
    pair = LoadPreGrasps(DEFAULT_PREGRASPS)[0]
    reach = PlanFirstReachable([pair], finger_opening=SelectionRequest().finger_opening,
                               progress=lambda line: None)
    X_WO = [o.X_WO for o in pair.scene.objects]
    X_WO[0] = RigidTransform(X_WO[0].rotation(), X_WO[0].translation() + [0.0, -0.005, 0.0])
    moved = MovedScene(pair.scene, X_WO)
    tail = ReplannedReachTail(reach, X_WO)
    t_a = ApproachPoseTime(reach.timed)
    replanned = [tail.Position(t) for t in np.linspace(0.0, tail.duration, 41)]
    planned = [reach.timed.Position(t) for t in np.linspace(t_a, reach.timed.duration, 41)]
    assert _Deepest(moved, planned, "cube") > 0.003
    assert _Deepest(moved, replanned, "cube") < 1e-4
    assert _Deepest(moved, replanned, "cylinder") < 0.0011
    assert tail.Position(0.0) == pytest.approx(reach.timed.Position(t_a), abs=1e-9)
    planning = reach.planning
    context = planning.CreateDefaultContext()
    palm = planning.GetBodyByName(PALM_LINK, planning.GetModelInstanceByName(HAND_INSTANCE))
    poses = []
    for q in (tail.Position(tail.duration), reach.timed.Position(reach.timed.duration)):
        planning.SetPositions(context, q)
        poses.append(planning.CalcRelativeTransform(context, planning.world_frame(),
                                                    palm.body_frame()).translation())
    assert np.linalg.norm(poses[0] - poses[1]) < 1e-9


def test_a_way_in_to_a_finger_no_arrival_clears_is_not_replanned(reach):
    """The fixture's cube moved 5 mm into the thumb, which no arrival candidate clears: its
    end would lie 3.5 mm inside the cube, deeper than the planner's final bound, so no path
    is bent to it (the acquisition then plays the plan)."""
    X = reach.pregrasp.scene.objects[0].X_WO
    X_WO = [RigidTransform(X.rotation(), X.translation() + [-0.005, 0.0, 0.0])]
    with pytest.raises(UnreachableError, match=r"a finger ends 3\.\d mm inside a moved "
                                               r"object and no arrival candidate clears it"):
        ReplannedReachTail(reach, X_WO)


def test_looking_first_and_replanning_the_way_in_keeps_the_grasp_and_lifts(cube, reach):
    approach, lift, info, looks_at = _Acquire(cube, reach, "look_first", correction="replan",
                                              expected_shift_mm=0.0)
    assert lift.pregrasp is reach.pregrasp and info.corrected
    assert lift.reach.timed.Position(0.0) == pytest.approx(
        reach.timed.Position(looks_at), abs=1e-6)
    record = RecordEpisode(lift)
    assert record.success and min(record.heights_m) >= 0.10


def test_a_replanned_reach_of_another_duration_ends_the_approach_where_it_ends():
    """The default pair's cube moved (4, -3) mm: the rest of the reach, planned again, is
    shorter than the plan's, and the episode's phases follow it: the settle between the
    reach's end and the lift is there, and the approach ends with the re-planned reach."""
    pair = LoadPreGrasps(DEFAULT_PREGRASPS)[0]
    reach = PlanFirstReachable([pair], finger_opening=SelectionRequest().finger_opening,
                               progress=lambda line: None)
    moved = Perturbation(offsets_m=[SHIFT[:2].tolist(), [0.0, 0.0]], yaws_deg=[0.0, 0.0],
                         friction=[0.9, 0.9], mass_scale=[1.0, 1.0])
    outcome = SimulateReachAndLift(
        reach, controller=LiftControllerConfig(lift_height_m=0.05, lift_s=0.5, hold_s=0.1),
        cameras=False, perturbation=moved,
        acquisition=AcquisitionConfig(mode="look_first", correction="replan"))
    tail = outcome.closing_leg
    assert outcome.acquisition.solved and tail.timed.duration < (
        reach.timed.duration - ApproachPoseTime(reach.timed) - 0.05)
    assert outcome.phase_ends_s["approach"] == pytest.approx(
        tail.start_s + tail.timed.duration)
    assert outcome.phase_ends_s["settle"] > outcome.phase_ends_s["approach"]
    assert "settle" in outcome.funnel.world_mm


def test_a_negative_correction_gate_is_a_clear_error():
    with pytest.raises(AcquisitionError, match="correct_above_m must be a non-negative "
                                               "depth, got -0.001"):
        AcquisitionConfig(mode="look_first", correct_above_m=-0.001).Validate()


def _FingerClearances(planning, context, q) -> dict[str, float]:
    """Each finger's clearance at ``q`` (10 mm and more count as 10 mm) [m]."""
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    return {prefix: _BodiesClearance(planning, context, q, {
        planning.GetJointByName(n, hand).child_body().index() for n in FingerJointNames()
        if n.startswith(prefix)}, 0.01) for prefix in ("FF", "MF", "RF", "LF", "TH")}


def test_the_cleared_arrival_moves_only_the_fingers_the_moved_object_reached():
    """The cube moved 5 mm towards the middle finger, which the reach brings 2.7 mm into it:
    that finger arrives clear instead; fingers still clear keep the plan, and objects where
    they were planned change nothing."""
    pair = LoadPreGrasps(DEFAULT_PREGRASPS)[0]
    reach = PlanFirstReachable([pair], finger_opening=SelectionRequest().finger_opening,
                               progress=lambda line: None)
    assert reach.arrival == "per finger"
    planned = [o.X_WO for o in pair.scene.objects]
    assert not ClearedArrivalChange(reach, planned).any()
    X_cube = planned[0]
    X_WO = [RigidTransform(X_cube.rotation(), X_cube.translation() + [0.0, -0.005, 0.0]),
            planned[1]]
    delta = ClearedArrivalChange(reach, X_WO)
    planning = reach.planning
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    fingers = [planning.GetJointByName(n, hand).position_start() for n in FingerJointNames()]
    assert not np.delete(delta, fingers).any()  # the arm stays
    diagram, moved = MakePlanningPlant(MovedScene(pair.scene, X_WO))
    context = moved.GetMyContextFromRoot(diagram.CreateDefaultContext())
    q_end = reach.timed.Position(reach.timed.duration)
    before = _FingerClearances(moved, context, q_end)
    after = _FingerClearances(moved, context, q_end + delta)
    assert before["MF"] < 0.0 and after["MF"] >= ARRIVAL_GAP_M
    changed = {prefix for prefix in before if before[prefix] != after[prefix]}
    assert changed == {"MF"}


def test_looking_first_and_clearing_the_arrival_keeps_the_grasp_and_lifts(cube, reach):
    approach, lift, info, looks_at = _Acquire(cube, reach, "look_first", correction="clear")
    assert lift.pregrasp is reach.pregrasp  # the planned grasp, not a new solution
    assert info.closing_s == pytest.approx(reach.timed.duration - looks_at)
    record = RecordEpisode(lift)
    assert record.success and min(record.heights_m) >= 0.10


@pytest.mark.parametrize("offset_m", [0.12, 0.2])
def test_a_correction_that_moves_the_arm_far_is_refused(cube, reach, offset_m):
    """A palm pose 12 cm off asks an arm joint for 0.55 rad, beyond what a correction may
    (20 cm: the Newton steps do not converge): the reach is not shifted there (the
    acquisition then plays the rest of the plan)."""
    far = dataclasses.replace(cube, palm_translation=(
        np.asarray(cube.palm_translation) + [offset_m, 0.0, 0.0]).tolist())
    q_end = reach.timed.Position(reach.timed.duration)
    with pytest.raises(UnreachableError):
        ReachCorrection(reach.planning, q_end, cube, far)
    # The plan's own pre-grasp needs next to no change: the reach's IK ends within its
    # tolerance of the palm pose (8 mrad at most here), and the fingers keep theirs.
    unchanged = ReachCorrection(reach.planning, q_end, cube, cube)
    assert np.abs(unchanged).max() < 0.02 and not unchanged[6:].any()


def test_the_followed_pregrasp_moves_each_fingers_contacts_with_its_own_object():
    """Only the cube moves: each contact ends where its own object took it (the cube's 5 mm
    on, the cylinder's where they were), the palm moving as far as that needs."""
    pair = LoadPreGrasps(DEFAULT_PREGRASPS)[0]
    reach = PlanFirstReachable([pair], finger_opening=SelectionRequest().finger_opening,
                               progress=lambda line: None)
    planning, hand = reach.planning, reach.planning.GetModelInstanceByName(HAND_INSTANCE)
    q_planned = ArmConfigurationFor(planning, reach.timed.Position(reach.timed.duration), pair)
    X_cube = pair.scene.objects[0].X_WO
    X_WO = [RigidTransform(X_cube.rotation(), X_cube.translation() + SHIFT),
            pair.scene.objects[1].X_WO]
    followed = FollowedPreGrasp(planning, q_planned, pair, X_WO)
    palm_shift = followed.X_WH.translation() - pair.X_WH.translation()
    assert 0.0 < np.linalg.norm(palm_shift) < np.linalg.norm(SHIFT)
    q_followed = ArmConfigurationFor(planning, q_planned, followed)
    context = planning.CreateDefaultContext()

    def ContactPoints(q, contacts):
        planning.SetPositions(context, q)
        return np.array([planning.CalcPointsPositions(
            context, planning.GetBodyByName(link, hand).body_frame(),
            np.reshape(p_L, (3, 1)), planning.world_frame())[:, 0]
            for link, p_L in zip(contacts.links, contacts.p_L)])

    errors, tips = [], []
    for contacts, move in zip(pair.contacts, [SHIFT, np.zeros(3)]):
        moved = ContactPoints(q_followed, contacts) - ContactPoints(q_planned, contacts)
        error = np.linalg.norm(moved - move, axis=1)
        errors += list(error)
        tips += [e for link, e in zip(contacts.links, error) if link.endswith(("distal", "middle"))]
    # The finger tips follow their own object to a millimetre (measured 0.05-0.6 mm); links
    # at the palm cannot all (a proximal phalanx 3.2 mm), but together the contacts end
    # nearer their objects than the hand moved rigidly by the mean move (2.5 mm each).
    assert len(tips) == 3 and max(tips) < 1e-3
    assert np.sum(np.square(errors)) < 0.5 * len(errors) * np.sum(np.square(SHIFT / 2))


def test_an_unknown_correction_is_a_clear_error():
    with pytest.raises(AcquisitionError, match="acquisition.correction must be one of "
                                               "program, follow, clear, replan, got "
                                               "'guess'"):
        AcquisitionConfig(correction="guess").Validate()
