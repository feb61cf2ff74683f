"""Reach planning: a fixture pre-grasp plan respects every limit on the sampled trajectory."""

import numpy as np
import pytest
from pydrake.all import RigidTransform, RollPitchYaw

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.hand.hand_model import HandModel
from mgdrake.planning.execute import ExecuteReach
from mgdrake.planning import ik as ik_module
from mgdrake.planning.ik import SolveArmIk, UnreachableError
from mgdrake.planning.planning_plant import MakePlanningPlant
from mgdrake.planning.reach import PlanReach, ReachConfig
from mgdrake.planning.timing import TimedPath, TimeLegs
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE
from mgdrake.scene import SampleTabletopScene
from mgdrake.station import Scenario

PALM_DOWN = RollPitchYaw(np.radians([90, 0, 90]))


@pytest.fixture(scope="module")
def planning():
    scene = SampleTabletopScene(["cube"], seed=0)
    diagram, plant = MakePlanningPlant(scene)
    context = plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
    plant.SetPositions(context, plant.GetModelInstanceByName(ARM_INSTANCE),
                       Scenario().arm_positions)
    return plant, context, scene


def _BesideTheCube(scene) -> RigidTransform:
    """A palm-down pre-grasp pose beside and above the fixture's cube."""
    cube = scene.objects[0].translation
    return RigidTransform(PALM_DOWN, [cube[0] - 0.04, cube[1], cube[2] + 0.07])


def _Fingers(hand_model: HandModel, share: float) -> np.ndarray:
    """The 22 finger joints ``share`` of the way to their upper limits, coupled."""
    return hand_model.ApplyCoupling(
        hand_model.ClampToLimits(share * hand_model.upper[None]))[0].double().numpy()


def test_fixture_reach_respects_limits_coupling_and_clearance(planning):
    plant, context, scene = planning
    hand_model = HandModel()
    X_WH = _BesideTheCube(scene)
    fingers = _Fingers(hand_model, 0.2)
    config = ReachConfig()
    plan = PlanReach(plant, context, X_WH, fingers, config=config)
    trajectory = plan.trajectory
    times = np.linspace(trajectory.start_time(), trajectory.end_time(), 200)
    q = np.stack([trajectory.value(t)[:, 0] for t in times])
    v = np.stack([trajectory.EvalDerivative(t, 1)[:, 0] for t in times])
    np.testing.assert_allclose(q[0], plan.q_home, atol=1e-6)
    np.testing.assert_allclose(q[-1], plan.q_goal, atol=1e-6)
    assert (q >= plant.GetPositionLowerLimits() - 1e-6).all()
    assert (q <= plant.GetPositionUpperLimits() + 1e-6).all()
    assert (np.abs(v) <= plant.GetVelocityUpperLimits() + 1e-6).all()
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    index = [plant.GetJointByName(n, hand).position_start() for n in hand_model.finger_joints]
    for follower, leader, ratio, offset in hand_model.couplings:
        np.testing.assert_allclose(q[:, index[follower]], ratio * q[:, index[leader]] + offset,
                                   atol=1e-6)
    # The palm arrives at the pre-grasp, fingers closed to their targets.
    check = plant.CreateDefaultContext()
    plant.SetPositions(check, q[-1])
    X = plant.EvalBodyPoseInWorld(check, plant.GetBodyByName("palm"))
    assert np.linalg.norm(X.translation() - X_WH.translation()) < 1e-3
    np.testing.assert_allclose(q[-1, index], fingers, atol=1e-6)
    # The last leg moves the palm the contact offset straight in, the fingers still.
    plant.SetPositions(check, plan.q_contact)
    X_HC = X_WH.InvertAndCompose(plant.EvalBodyPoseInWorld(check, plant.GetBodyByName("palm")))
    np.testing.assert_allclose(X_HC.translation(), [0.0, config.contact_offset, 0.0], atol=1e-3)
    last = plan.trajectory.segment(2)
    for t in np.linspace(last.start_time(), last.end_time(), 20):
        np.testing.assert_allclose(last.value(t)[index, 0], fingers, atol=1e-4)
    # Collision clearance at samples between the optimiser's (a small allowance for the
    # spline between constrained samples): the approach leg's bound, the closing leg's funnel
    # bound and then the contact pose's, and the last leg's.
    # The fingers arrive clear of the cube, so no leg may touch it.
    assert plan.tail_clearance > 0.0 and plan.contact_clearance > 0.0
    closing = plan.trajectory.segment(1)
    start, duration = closing.start_time(), closing.end_time() - closing.start_time()
    tolerance = config.path_check_tolerance
    for t in times[::5]:
        plant.SetPositions(context, trajectory.value(t)[:, 0])
        query = plant.get_geometry_query_input_port().Eval(context)
        worst = min([np.inf] + [p.distance for p in
                                query.ComputeSignedDistancePairwiseClosestPoints(0.05)])
        if t < start:
            bound = config.clearance
        elif t < start + config.closing_funnel * duration:
            bound = config.closing_clearance
        elif t < last.start_time():
            # Falling linearly to the contact pose's bound at the leg's end.
            rest = (last.start_time() - t) / ((1 - config.closing_funnel) * duration)
            bound = plan.contact_clearance + rest * (config.closing_clearance
                                                     - plan.contact_clearance)
        else:
            bound = plan.tail_clearance
        assert worst > bound - tolerance, (t, worst, bound)
    plant.SetPositions(context, plan.q_home)


def test_the_planning_plant_ignores_the_hands_contacts_with_itself(planning):
    plant, context, _ = planning
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    inspector = plant.get_geometry_query_input_port().Eval(context).inspector()
    pairs = inspector.GetCollisionCandidates()

    def Instance(geometry):
        return plant.GetBodyFromFrameId(inspector.GetFrameId(geometry)).model_instance()

    assert pairs and not any(Instance(a) == hand and Instance(b) == hand for a, b in pairs)
    assert any(hand in (Instance(a), Instance(b)) for a, b in pairs)  # hand vs the rest


def test_timed_reach_is_jerk_limited_and_arrives_in_simulation(planning):
    plant, context, scene = planning
    X_WH = _BesideTheCube(scene)
    plan = PlanReach(plant, context, X_WH, np.zeros(22))
    nq = plant.num_positions()
    limits = dict(max_velocity=plant.GetVelocityUpperLimits(),
                  max_acceleration=np.full(nq, 3.0), max_jerk=np.full(nq, 30.0))
    timed = TimeLegs(plan.trajectory, **limits)
    # Each leg on its own profile: the last (the palm's few millimetres) takes a fraction of
    # the first (one profile over the whole path gave every leg the same time).
    ends = [plan.trajectory.segment(i).end_time() for i in range(3)]
    t_ends = [float(np.interp(s, timed.s, timed.t)) for s in ends[:2]] + [timed.duration]
    assert t_ends[2] - t_ends[1] < 0.5 * t_ends[0], t_ends
    times = np.linspace(0.0, timed.duration, 3000)
    dt = times[1] - times[0]
    q = np.stack([timed.Position(t) for t in times])
    v = np.stack([timed.Velocity(t) for t in times])
    a = np.gradient(v, dt, axis=0)
    np.testing.assert_allclose(q[0], plan.q_home, atol=1e-9)
    np.testing.assert_allclose(q[-1], plan.q_goal, atol=1e-9)
    assert np.abs(v[[0, -1]]).max() < 1e-6  # rest to rest
    assert (np.abs(v) <= limits["max_velocity"] * (1 + 1e-6)).all()
    assert (np.abs(a) <= limits["max_acceleration"] * 1.02).all()  # finite differences
    result = ExecuteReach(Scenario(hand="arm", scene=scene), plant, timed, X_WH)
    assert result.palm_position_error_m < 0.002
    assert result.palm_rotation_error_deg < 1.0
    # The approach from above does not push the cube (SAP settles it by about 0.6 mm).
    assert max(result.object_displacement_m) < 0.002


def test_unreachable_pregrasp_raises(planning):
    plant, context, _ = planning
    with pytest.raises(UnreachableError):
        PlanReach(plant, context, RigidTransform(PALM_DOWN, [0.0, 0.0, -0.05]), np.zeros(22))


def test_a_played_path_is_strictly_increasing_on_any_clock(planning):
    # Short legs that start late (a closing leg after a 10 s reach) once crashed Drake's
    # CubicHermite: a sample that rounding put next to the end coincided with it when
    # shifted to the simulation clock.
    from pydrake.all import DiagramBuilder, PiecewisePolynomial

    from mgdrake.planning.execute import AddReachCommands
    from mgdrake.station import MakeStation

    plant, context, scene = planning
    station_plant = MakeStation(Scenario(hand="arm", scene=scene)).GetSubsystemByName("plant")
    q = plant.GetPositions(context)
    path = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.stack([q, q], axis=1))
    # Timed legs last a whole number of the timing's 10 ms steps plus rounding (0.83 s came
    # out as 0.8300000000000006): within a clock tick of 10.8 s of the sample before.
    for duration in [0.0] + [k * 0.01 + 6e-16 for k in range(1, 120)]:
        timed = TimedPath(path=path, t=np.array([0.0, duration]), s=np.array([0.0, 1.0]),
                          s_dot=np.zeros(2))
        ports = AddReachCommands(DiagramBuilder(), station_plant=station_plant, planning=plant,
                                 timed=timed, start_time=10.818)
        assert set(ports) == {"arm.desired_state", "hand.desired_state"}



def test_fingers_that_wrap_their_object_close_onto_the_pregrasp_itself():
    # This cube grasp's fingers cannot back off 5 mm with the palm: no contact pose.
    pregrasp = LoadPreGrasps("tests/data/pregrasps_small.yaml")[0]
    diagram, plant = MakePlanningPlant(pregrasp.scene)
    context = plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
    plant.SetPositions(context, plant.GetModelInstanceByName(ARM_INSTANCE),
                       Scenario().arm_positions)
    plan = PlanReach(plant, context, pregrasp.X_WH, pregrasp.finger_positions)
    assert plan.q_contact is None
    assert plan.trajectory.get_number_of_segments() == 2
    assert plan.contact_clearance == plan.tail_clearance
    np.testing.assert_allclose(plan.trajectory.value(plan.trajectory.end_time())[:, 0],
                               plan.q_goal, atol=1e-6)


def test_the_pregrasp_ik_starts_from_a_given_arm_configuration(planning, monkeypatch):
    """``goal_start`` (the arrival's own IK solution) is where the pre-grasp's IK starts and
    what it stays near: one solve, on that arm branch, not six from home."""
    plant, context, scene = planning
    X_WH = _BesideTheCube(scene)
    fingers = _Fingers(HandModel(), 0.2)
    goal_start = SolveArmIk(plant, context, X_WH, np.zeros(22))
    starts = []
    solve = ik_module.Solve

    def Recorded(prog, start, options):
        starts.append(np.array(start))
        return solve(prog, start, options)

    monkeypatch.setattr(ik_module, "Solve", Recorded)
    plan = PlanReach(plant, context, X_WH, fingers, goal_start=goal_start)
    arm = [plant.get_joint(j).position_start()
           for j in plant.GetJointIndices(plant.GetModelInstanceByName(ARM_INSTANCE))
           if plant.get_joint(j).num_positions() == 1]
    np.testing.assert_allclose(starts[0][arm], goal_start[arm])
    assert np.abs(plan.q_goal[arm] - goal_start[arm]).max() < 0.1


def test_the_fingers_follow_a_moving_command_on_the_path_not_behind_it(planning):
    # The finger servos (kp 1 N m/rad against 0.1-0.2 N m s/rad of joint damping) trail a
    # moving command by 0.1-0.2 s of travel: a closing leg's 30 deg/s left the ring finger
    # 6 deg behind its collision-checked path, into an object. The played command leads by
    # that lag (ServoLagTimes), so the joints stay on the path.
    from pydrake.all import PiecewisePolynomial, Simulator

    from mgdrake.planning.execute import BuildReachPlayback
    from mgdrake.station import ServoLagTimes

    plant, context, scene = planning
    # Every finger closes half its range in 1 s (up to 45 deg/s), the arm held still.
    q0 = plant.GetPositions(context)
    q1 = q0.copy()
    joints = [plant.GetJointByName(n) for n in ("RFJ2", "RFJ1", "RFJ0", "FFJ2", "THJ3")]
    for joint in joints:
        q1[joint.position_start()] = 0.5 * joint.position_upper_limits()[0]
    path = PiecewisePolynomial.CubicShapePreserving(
        [0.0, 1.0], np.stack([q0, q1], axis=1), zero_end_point_derivatives=True)
    times = np.linspace(0.0, 1.0, 101)
    timed = TimedPath(path=path, t=times, s=times, s_dot=np.ones_like(times))
    diagram, root, station_plant = BuildReachPlayback(Scenario(hand="arm", scene=scene),
                                                      planning=plant, timed=timed)
    plant_context = station_plant.GetMyContextFromRoot(root)
    hand = station_plant.GetModelInstanceByName(HAND_INSTANCE)
    lags = dict(zip([station_plant.get_joint_actuator(a).name()
                     for a in station_plant.GetJointActuatorIndices(hand)],
                    ServoLagTimes(station_plant, hand)))
    # The coupled J1 carries its distal joint's damping too: twice the lag of J2.
    assert lags["RFJ1"] == pytest.approx(0.2) and lags["RFJ2"] == pytest.approx(0.1)
    assert lags["WRJ0"] < 0.01
    simulator = Simulator(diagram, root)
    worst = 0.0
    for t in np.arange(0.05, 1.2, 0.05):
        simulator.AdvanceTo(t)
        planned = timed.Position(t)
        worst = max(worst, max(
            abs(station_plant.GetJointByName(j.name(), hand).get_angle(plant_context)
                - planned[j.position_start()]) for j in joints))
    # Without the lead the fingers trail by 12 deg here (measured).
    assert np.degrees(worst) < 1.5, np.degrees(worst)
