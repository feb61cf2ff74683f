"""Reaching: collision-free kinematic trajectory optimisation for the UR10e and hand.

From the home configuration (the open hand flat above the table) the hand moves to an
approach pose, backed off from the pre-grasp along the back of the hand, with its fingers
open; then to a contact pose, ``contact_offset`` short of the pre-grasp along the same axis,
while the fingers close to their arrival joints; and last straight on to the pre-grasp with
the fingers still. The palm's last few millimetres are the only motion that may touch: a
closing leg that let a finger touch over its last fifth dragged a pear 13 mm while the palm
still had 30 mm to go (``benchmarks/RESULTS.md``). Where fingers that wrap an object leave
no contact pose, the closing leg ends at the pre-grasp. Each leg is
a Drake ``KinematicTrajectoryOptimization`` (a B-spline over the 30 arm and hand joints)
with position and velocity limits, the J0 = J1 couplings as linear constraints on the
control points, and ``MinimumDistanceLowerBoundConstraint`` at sample points along the path.
The closing leg keeps ``closing_clearance`` from everything over its first
``closing_funnel``, and after that a bound that falls linearly to the contact pose's own
clearance at its end; the last leg comes no closer than the pre-grasp does (fingers that end
on their contacts may touch; fingers that arrive open may not): the objects can lie a few
millimetres from where they were planned, and diagnoses (``benchmarks/RESULTS.md``) found
fingers that grazed them on the way in pushing them 20-60 mm.
"""

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.all import (
    BsplineBasis,
    BsplineTrajectory,
    CompositeTrajectory,
    KinematicTrajectoryOptimization,
    MinimumDistanceLowerBoundConstraint,
    MultibodyPlant,
    RigidTransform,
    SnoptSolver,
    Solve,
    SolverOptions,
)

from mgdrake.hand.hand_model import HandModel
from mgdrake.planning.ik import IkConfig, SolveArmIk, UnreachableError
from mgdrake.planning.planning_plant import HandSelfClearance, HandSelfPlant
from mgdrake.robot import HAND_INSTANCE


@dataclass
class ReachConfig:
    """Reach planning settings.

    Attributes:
        approach_offset: how far the approach pose backs off along the back of the hand [m].
        contact_offset: how far the contact pose (the closing leg's end, fingers at their
            arrival joints) backs off along the back of the hand; the last leg moves the palm
            this far with the fingers still [m].
        num_control_points: B-spline control points per leg.
        collision_samples: path samples with a collision constraint, per leg.
        clearance: minimum signed distance on the way to the approach pose, and at it [m]
            (the planning plant ignores the hand's contacts with itself, see
            ``MakePlanningPlant``).
        closing_clearance: minimum signed distance over the first ``closing_funnel`` of the
            closing leg's path [m]: the objects may lie a few millimetres from where they
            were planned, and fingers that graze them on the way in push them away.
        closing_funnel: the share of the closing leg held at ``closing_clearance``; over the
            rest the bound falls linearly to the contact pose's (``TailClearance``).
        final_clearance: the lowest minimum signed distance over the rest of the closing
            leg; negative so the fingers may touch their objects within 1 mm at the
            pre-grasp [m]. The rest of the leg comes no closer than its end configuration
            does, less ``goal_margin`` (``TailClearance``): fingers that arrive open do not
            touch on the way in.
        goal_margin: how far below the end configuration's own clearance the rest of the
            closing leg may dip [m].
        min_duration, max_duration: bounds on each leg's duration [s].
        path_check_tolerance: how far below the clearance the densely checked path may dip
            between the optimiser's collision samples [m].
        hand_self_clearance: how close the hand's links may come to each other along a leg
            (``MakeHandSelfPlant``), or as close as the leg's ends come if that is closer:
            grasps whose fingers touch each other keep their reach [m]; None: no bound (the
            fingers may pass through each other).
        ik: the IK settings of the approach and pre-grasp configurations.
    """

    approach_offset: float = 0.06
    contact_offset: float = 0.005
    num_control_points: int = 10
    collision_samples: int = 20
    clearance: float = 0.004
    closing_clearance: float = 0.004
    closing_funnel: float = 0.8
    final_clearance: float = -0.001
    goal_margin: float = 0.0005
    min_duration: float = 0.5
    max_duration: float = 8.0
    path_check_tolerance: float = 0.002
    hand_self_clearance: float | None = None
    ik: IkConfig = field(default_factory=IkConfig)


@dataclass
class ReachPlan:
    """A planned reach: the joint path (timed by the optimiser) and its key configurations."""

    trajectory: CompositeTrajectory  # q(t) over the plant's positions
    q_home: np.ndarray
    q_approach: np.ndarray
    q_contact: np.ndarray | None  # None: no contact pose (the closing leg ends at q_goal)
    q_goal: np.ndarray
    plan_time_s: float
    contact_clearance: float  # the closing leg's bound after its funnel [m]
    tail_clearance: float  # the bound over the last leg, from the contact pose on [m]


def _Leg(plant: MultibodyPlant, context, q_start: np.ndarray, q_end: np.ndarray,
         clearance: float, config: ReachConfig, couplings: list[tuple[int, int, float]],
         funnel: tuple[float, float] | None = None):
    """One B-spline leg; ``funnel`` (share, bound): a different bound over its first share,
    falling to ``clearance`` over the rest (``_SampleBound``). With a
    ``hand_self_clearance`` the hand's links keep it from each other at the same samples
    (or as close as the leg's ends come)."""
    nq = plant.num_positions()
    trajopt = KinematicTrajectoryOptimization(nq, config.num_control_points)
    prog = trajopt.get_mutable_prog()
    trajopt.AddDurationCost(1.0)
    trajopt.AddPathLengthCost(1.0)
    trajopt.AddPositionBounds(plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits())
    trajopt.AddVelocityBounds(plant.GetVelocityLowerLimits(), plant.GetVelocityUpperLimits())
    trajopt.AddDurationConstraint(config.min_duration, config.max_duration)
    trajopt.AddPathPositionConstraint(q_start, q_start, 0)
    trajopt.AddPathPositionConstraint(q_end, q_end, 1)
    # Rest at both ends.
    trajopt.AddPathVelocityConstraint(np.zeros(nq), np.zeros(nq), 0)
    trajopt.AddPathVelocityConstraint(np.zeros(nq), np.zeros(nq), 1)
    control = trajopt.control_points()
    for follower, leader, ratio in couplings:
        # Linear in the control points, so it holds along the whole spline.
        for k in range(control.shape[1]):
            prog.AddLinearEqualityConstraint(control[follower, k] - ratio * control[leader, k], 0)
    constraints = {}  # one per distinct bound: the funnel's samples share theirs
    apart = None
    if config.hand_self_clearance is not None:
        _, self_plant, self_context = HandSelfPlant()
        horizon = max(config.hand_self_clearance, 0.0)
        self_bound = min(config.hand_self_clearance,
                         *(HandSelfClearance(q, horizon=horizon) for q in (q_start, q_end)))
        apart = MinimumDistanceLowerBoundConstraint(self_plant, self_bound, self_context,
                                                    None, 0.01)
    for s in np.linspace(0, 1, config.collision_samples)[1:-1]:
        bound = _SampleBound(s, clearance, funnel)
        if bound not in constraints:
            constraints[bound] = MinimumDistanceLowerBoundConstraint(plant, bound, context,
                                                                     None, 0.02)
        trajopt.AddPathPositionConstraint(constraints[bound], s)
        if apart is not None:
            trajopt.AddPathPositionConstraint(apart, s)
    bounds = [clearance] if funnel is None else [clearance, funnel[1]]
    guess = BsplineTrajectory(trajopt.basis(),
                              np.linspace(q_start, q_end, config.num_control_points).T)
    trajopt.SetInitialGuess(guess)
    options = SolverOptions()
    options.SetOption(SnoptSolver().solver_id(), "Major optimality tolerance", 1e-3)
    options.SetOption(SnoptSolver().solver_id(), "Major feasibility tolerance", 1e-5)
    result = Solve(prog, None, options)
    if not result.is_success():
        names = result.GetInfeasibleConstraintNames(prog, 1e-4)
        if names:
            raise UnreachableError(f"no collision-free path within the joint limits "
                                   f"({result.get_solution_result()}: {', '.join(names[:3])})")
        # SNOPT often reports failure on a feasible point (docs/ARCHITECTURE.md); it was checked above.
    trajectory = trajopt.ReconstructTrajectory(result)
    # Collisions are constrained at samples only: check the whole path densely.
    worst = _MinimumDistanceAlong(plant, context, trajectory, 5 * config.collision_samples)
    if worst < min(bounds) - config.path_check_tolerance:
        raise UnreachableError(f"the optimised path passes {-worst * 1000:.1f} mm into an "
                               f"obstacle between its collision samples")
    if apart is None:
        return trajectory
    closest = _MinimumDistanceAlong(self_plant, self_context, trajectory,
                                    5 * config.collision_samples)
    if closest < self_bound - config.path_check_tolerance:
        raise UnreachableError(f"the optimised path passes the fingers {-closest * 1000:.1f} "
                               f"mm into each other between its collision samples")
    return trajectory


def _SampleBound(s: float, clearance: float, funnel: tuple[float, float] | None) -> float:
    """A leg's clearance bound at path parameter ``s`` in [0, 1].

    Over the funnel's share the funnel's bound; after it the bound falls linearly to
    ``clearance`` at the leg's end, so the leg comes near its objects only as it arrives (a
    bound that fell at once let a finger touch a pear over the palm's last 30 mm).
    """
    if funnel is None:
        return clearance
    share, funnel_bound = funnel
    if s < share:
        return funnel_bound
    return clearance + (funnel_bound - clearance) * (1.0 - s) / (1.0 - share)


def _MinimumDistanceAlong(plant: MultibodyPlant, context, trajectory, samples: int) -> float:
    worst = np.inf
    for t in np.linspace(trajectory.start_time(), trajectory.end_time(), samples):
        plant.SetPositions(context, trajectory.value(t)[:, 0])
        query = plant.get_geometry_query_input_port().Eval(context)
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(0.02):
            worst = min(worst, pair.distance)
    return worst


def PlanReach(plant: MultibodyPlant, context, X_WH: RigidTransform,
              finger_positions: np.ndarray, *, config: ReachConfig = ReachConfig(),
              seed: int = 0, goal_start: np.ndarray | None = None) -> ReachPlan:
    """Plans home -> approach -> pre-grasp for a planning plant (objects welded).

    Args:
        plant: ``MakePlanningPlant``'s plant (positions: arm and hand joints only).
        context: its context at the home configuration.
        X_WH: the pre-grasp palm pose.
        finger_positions: the pre-grasp's 22 finger joints (HandModel order).
        config: planner settings.
        seed: IK seed.
        goal_start: an arm configuration already found at ``X_WH`` (another hand's IK):
            the pre-grasp's IK starts there, and solves from home only if that fails. From
            home, the seeds that succeed may all lie on another branch of the arm (one
            measured 3.2 rad from home at the shoulder), whose path then fails.

    Returns:
        The plan.

    Raises:
        UnreachableError: the pre-grasp or its approach is out of reach or in collision, or
            no collision-free path was found.
    """
    start = time.perf_counter()
    q_home = plant.GetPositions(context)
    q_goal = None
    if goal_start is not None:
        try:
            q_goal = SolveArmIk(plant, context, X_WH, finger_positions, config=config.ik,
                                seed=seed, q_nominal=goal_start, accept_first=True)
        except UnreachableError:
            pass
    if q_goal is None:
        q_goal = SolveArmIk(plant, context, X_WH, finger_positions, config=config.ik,
                            seed=seed)
    # Back off along the back of the hand (+y of the palm frame; the palm faces -y).
    X_WA = X_WH @ RigidTransform([0.0, config.approach_offset, 0.0])
    X_WC = X_WH @ RigidTransform([0.0, config.contact_offset, 0.0])
    approach_ik = IkConfig(**{**config.ik.__dict__, "min_distance": config.clearance})
    # Started from the pre-grasp's solution: the same arm configuration branch, one solve.
    q_approach = SolveArmIk(plant, context, X_WA, np.zeros(len(finger_positions)),
                            config=approach_ik, seed=seed, q_nominal=q_goal, accept_first=True)
    tail = TailClearance(plant, context, q_goal, config)
    try:
        q_contact = SolveArmIk(plant, context, X_WC, finger_positions, config=config.ik,
                               seed=seed, q_nominal=q_goal, accept_first=True)
        contact_bound = TailClearance(plant, context, q_contact, config)
    except UnreachableError:
        # Fingers that wrap an object cannot back off with the palm: close onto the
        # pre-grasp itself.
        q_contact, contact_bound = None, tail
    plant.SetPositions(context, q_home)
    legs = [_Leg(plant, context, q_home, q_approach, config.clearance, config,
                 _Couplings(plant))]
    closing = _ClosingLegs(plant, context, q_approach, q_contact, q_goal,
                           bounds=(contact_bound, tail), config=config)
    plant.SetPositions(context, q_home)
    trajectory = CompositeTrajectory(_Consecutive(legs + closing))
    return ReachPlan(trajectory, q_home, q_approach, q_contact, q_goal,
                     time.perf_counter() - start, contact_bound, tail)


def _Couplings(plant: MultibodyPlant) -> list[tuple[int, int, float]]:
    """The hand's coupled finger joints as (follower, leader, ratio) position indices."""
    hand_model = HandModel()
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    index = {n: plant.GetJointByName(n, hand).position_start() for n in hand_model.finger_joints}
    return [(index[hand_model.finger_joints[f]], index[hand_model.finger_joints[l]], r)
            for f, l, r, _ in hand_model.couplings]


def _ClosingLegs(plant: MultibodyPlant, context, q_approach: np.ndarray,
                 q_contact: np.ndarray | None, q_goal: np.ndarray, *,
                 bounds: tuple[float, float], config: ReachConfig) -> list[BsplineTrajectory]:
    """The closing leg from the approach pose (in the funnel) to the contact pose, and the
    last leg to the pre-grasp; without a contact pose one closing leg to the pre-grasp.
    ``bounds``: (the closing leg's bound after its funnel, the last leg's bound)."""
    couplings = _Couplings(plant)
    contact_bound, tail = bounds
    funnel = (config.closing_funnel, config.closing_clearance)
    if q_contact is None:
        return [_Leg(plant, context, q_approach, q_goal, tail, config, couplings,
                     funnel=funnel)]
    return [_Leg(plant, context, q_approach, q_contact, contact_bound, config, couplings,
                 funnel=funnel),
            _Leg(plant, context, q_contact, q_goal, tail, config, couplings)]


def PlanClosingLegs(plant: MultibodyPlant, context, q_approach: np.ndarray,
                    q_contact: np.ndarray | None, q_goal: np.ndarray, *,
                    config: ReachConfig = ReachConfig()) -> CompositeTrajectory:
    """The legs of a reach from its approach pose on, planned again in ``plant`` (e.g. with
    the objects where the cameras see them now) between the same kind of configurations:
    the closing leg in its funnel, then the last leg (``PlanReach``'s).

    Raises:
        UnreachableError: no path within the bounds (for instance an end configuration
            inside an object).
    """
    tail = TailClearance(plant, context, q_goal, config)
    contact_bound = tail if q_contact is None else TailClearance(plant, context, q_contact,
                                                                  config)
    return CompositeTrajectory(_Consecutive(_ClosingLegs(
        plant, context, q_approach, q_contact, q_goal, bounds=(contact_bound, tail),
        config=config)))


def _Consecutive(legs: list[BsplineTrajectory]) -> list[BsplineTrajectory]:
    """The legs shifted in time so that each starts where the one before ends."""
    shifted, end = [], 0.0
    for leg in legs:
        basis = leg.basis()
        shifted.append(BsplineTrajectory(
            BsplineBasis(basis.order(), np.asarray(basis.knots()) - leg.start_time() + end),
            leg.control_points()))
        end = shifted[-1].end_time()
    return shifted


def TailClearance(plant: MultibodyPlant, context, q_end: np.ndarray,
                  config: ReachConfig) -> float:
    """A closing leg's bound after its funnel: as close as its end configuration comes (less
    ``goal_margin``), between ``final_clearance`` and ``closing_clearance`` [m].

    A fingertip that the path lets touch an object while the palm still moves drags it
    (20-60 mm measured, ``benchmarks/RESULTS.md``); only fingers that end on their contacts
    need to come that close. Leaves ``context`` at ``q_end``.
    """
    plant.SetPositions(context, q_end)
    query = plant.get_geometry_query_input_port().Eval(context)
    reach = config.closing_clearance + config.goal_margin
    closest = min([reach] + [p.distance for p in
                             query.ComputeSignedDistancePairwiseClosestPoints(reach)])
    return float(np.clip(closest - config.goal_margin, config.final_clearance,
                         config.closing_clearance))
