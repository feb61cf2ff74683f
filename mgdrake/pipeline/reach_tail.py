"""The rest of a planned reach after looking at its approach pose: played as planned, shifted
onto a corrected pre-grasp, with its fingers' arrival cleared of moved objects, or planned
again for where the objects are.

Looking first (``mgdrake.pipeline.acquire``) stops the reach at its approach pose, 6 cm back
with the fingers open, where it rests between legs, and sees the objects again. What is
played from there:

- ``ShiftedReachTail``: the plan's own clock and path, with a joint change blended in over its
  closing leg, so that it ends elsewhere: on a corrected pre-grasp (``ReachCorrection``, the
  arm moved by Newton steps, ``ArmConfigurationFor``), or with the fingers' arrival chosen
  again clear of the moved objects (``ClearedArrivalChange``); no change plays the plan;
- ``ReplannedReachTail``: the same palm poses and the cleared arrival, the closing legs
  planned again (``mgdrake.planning.reach.PlanClosingLegs``) in a planning plant with the
  objects where the cameras see them.
"""

import dataclasses

import numpy as np
from pydrake.all import JacobianWrtVariable, MultibodyPlant, RigidTransform

from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.pipeline.arrival import (
    ARRIVAL_GAP_M,
    ArrivalCandidates,
    FreeFingers,
    OpenedFingers,
    RepelledFingers,
    RetractedFingers,
)
from mgdrake.pipeline.reach import TimeReachPath
from mgdrake.pipeline.tail_intrusion import MovedScene
from mgdrake.planning.ik import UnreachableError
from mgdrake.planning.planning_plant import MakePlanningPlant
from mgdrake.planning.reach import PlanClosingLegs
from mgdrake.planning.timing import TimedPath
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE, PALM_LINK, FingerJointNames

# The largest arm joint change a correction may ask of the reach's end [rad]: the program's
# trust region (1 cm, 0.1 rad) needs far less; more is Newton steps that left the arm's
# branch.
MAX_ARM_CORRECTION_RAD = 0.25
FAR_RETRACTS_M = (0.005, 0.008)  # ClearedArrivalChange's last candidates [m]
KEEP_GAP_M = 0.0005  # ClearedArrivalChange: the clearance that keeps a finger's plan [m]


def ArmConfigurationFor(planning: MultibodyPlant, q_planning: np.ndarray,
                        pregrasp: PreGrasp, *, iterations: int = 20,
                        tolerance_m: float = 1e-5) -> np.ndarray:
    """``q_planning`` with the pre-grasp's fingers, and the arm moved to put the palm at its
    pose (Newton steps on the palm's spatial Jacobian, from ``q_planning``).

    A correction is small (the program's trust region), so the arm's joints move little and
    no collision search is needed: the program keeps the hand off the objects.

    Raises:
        UnreachableError: the steps do not reach the palm pose (to ``tolerance_m`` and 1e-4
            rad).
    """
    context = planning.CreateDefaultContext()
    q = np.array(q_planning, dtype=float)
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    for name, value in zip(FingerJointNames(), pregrasp.finger_positions):
        q[planning.GetJointByName(name, hand).position_start()] = value
    arm = [planning.get_joint(i).position_start() for i in
           planning.GetJointIndices(planning.GetModelInstanceByName(ARM_INSTANCE))
           if planning.get_joint(i).num_positions() == 1]
    palm = planning.GetBodyByName(PALM_LINK, hand).body_frame()
    X_target = pregrasp.X_WH
    for _ in range(iterations):
        planning.SetPositions(context, q)
        X = planning.CalcRelativeTransform(context, planning.world_frame(), palm)
        R_error = (X_target.rotation() @ X.rotation().inverse()).ToAngleAxis()
        error = np.concatenate([R_error.angle() * R_error.axis(),
                                X_target.translation() - X.translation()])
        if np.linalg.norm(error[3:]) < tolerance_m and np.linalg.norm(error[:3]) < 1e-4:
            return q
        J = planning.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kQDot, palm, np.zeros(3), planning.world_frame(),
            planning.world_frame())[:, arm]
        q[arm] += np.linalg.lstsq(J, error, rcond=None)[0]
    raise UnreachableError(f"the arm does not reach the corrected palm pose "
                           f"({1000 * np.linalg.norm(error[3:]):.2f} mm, "
                           f"{np.degrees(np.linalg.norm(error[:3])):.2f} deg off)")


def LegEndTime(timed: TimedPath, leg: int) -> float:
    """When a timed reach ends its leg ``leg`` (0: the approach pose, where it rests; 1, of
    a three-leg reach: the contact pose; ``mgdrake.planning.reach.PlanReach``) [s]."""
    s_end = timed.path.segment(leg).end_time()
    return float(timed.t[np.searchsorted(timed.s, s_end - 1e-12)])


def ApproachPoseTime(timed: TimedPath) -> float:
    """When a timed reach is at its approach pose: the end of its first leg, where it rests
    [s]."""
    return LegEndTime(timed, 0)


class _ShiftedPath:
    """``path(s) + w(s) * delta``, with ``w`` rising linearly from 0 at ``s_from`` to 1 at
    ``s_to`` and 1 after it: the part of a Drake trajectory that ``TimedPath`` reads."""

    def __init__(self, path, *, s_from: float, s_to: float, delta: np.ndarray):
        self._path, self._s_from, self._s_to = path, s_from, s_to
        self._delta = np.asarray(delta, dtype=float).reshape(-1, 1)

    def start_time(self) -> float:
        return self._path.start_time()

    def end_time(self) -> float:
        return self._path.end_time()

    def _W(self, s: float) -> tuple[float, float]:
        """(w, dw/ds) at ``s``."""
        if s >= self._s_to:
            return 1.0, 0.0
        span = self._s_to - self._s_from
        return max(0.0, (s - self._s_from) / span), (1.0 / span if s >= self._s_from else 0.0)

    def value(self, s: float) -> np.ndarray:
        return self._path.value(s) + self._W(s)[0] * self._delta

    def EvalDerivative(self, s: float, derivative_order: int = 1) -> np.ndarray:
        if derivative_order != 1:
            raise ValueError("a shifted reach path has first derivatives only")
        return self._path.EvalDerivative(s, 1) + self._W(s)[1] * self._delta


def ShiftedReachTail(timed: TimedPath, *, from_s: float, delta: np.ndarray) -> TimedPath:
    """The timed reach from ``from_s`` (its approach pose) on, its own time starting there,
    with the joint change ``delta`` blended in over its second leg (the approach pose to the
    contact pose, or to the pre-grasp) and held over the rest: the same timing, ending on
    the corrected pre-grasp.

    Args:
        timed: the reach's timed path (``mgdrake.pipeline.reach.TimeReach``).
        from_s: where the tail starts on the reach's clock, at or before its second leg [s].
        delta: the change at the reach's end, in the planning plant's coordinates.
    """
    path = timed.path
    start = int(np.searchsorted(timed.t, from_s - 1e-12))
    shifted = _ShiftedPath(path, s_from=path.segment(0).end_time(),
                           s_to=path.segment(1).end_time(), delta=delta)
    return TimedPath(shifted, timed.t[start:] - timed.t[start], timed.s[start:],
                     timed.s_dot[start:])


def PlannedReachTail(timed: TimedPath, *, from_s: float) -> TimedPath:
    """The rest of the timed reach from ``from_s`` as planned (``ShiftedReachTail`` with no
    change)."""
    return ShiftedReachTail(timed, from_s=from_s, delta=np.zeros(timed.Position(0.0).size))


def MovedPlanningPlant(reach, X_WO: list[RigidTransform]) -> tuple:
    """(diagram, plant, context): the reach's planning plant with the objects at ``X_WO``
    (the diagram is returned to keep the plant and its context alive)."""
    diagram, plant = MakePlanningPlant(MovedScene(reach.pregrasp.scene, X_WO))
    return diagram, plant, plant.GetMyMutableContextFromRoot(diagram.CreateDefaultContext())


def ClearedArrivalChange(reach, X_WO: list[RigidTransform], *, moved_plant: tuple | None = None
                         ) -> np.ndarray:
    """The joint change, at the reach's end, that keeps its fingers clear of objects now at
    ``X_WO``: a finger still ``KEEP_GAP_M`` clear where the reach brings it keeps it;
    another takes the first of its arrival candidates (``mgdrake.pipeline.arrival``) clear of
    the moved objects, or, clear at none, stays as planned. The arm and the grasp stay.

    Args:
        reach: the planned reach (``mgdrake.pipeline.reach.Reach``); one whose fingers did
            not arrive per finger (all opened, or the grasp's own) is left as it is.
        X_WO: the objects' poses now (scene order).
        moved_plant: ``MovedPlanningPlant(reach, X_WO)`` when the caller has it already.

    Returns:
        The change in the planning plant's coordinates (zero but at the finger joints).
    """
    q_end = np.asarray(reach.timed.Position(reach.timed.duration), dtype=float)
    delta = np.zeros_like(q_end)
    if reach.arrival != "per finger":
        return delta
    moved = dataclasses.replace(reach.pregrasp,
                                scene=MovedScene(reach.pregrasp.scene, X_WO))
    diagram, planning, context = moved_plant or MovedPlanningPlant(reach, X_WO)
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    fingers = [planning.GetJointByName(n, hand).position_start() for n in FingerJointNames()]
    arrived = q_end[fingers]
    # As ``ArrivalFingers``: the arm at the palm pose, every finger opened.
    q = q_end.copy()
    q[fingers] = OpenedFingers(moved.finger_positions, reach.finger_opening)
    # After the plan's own candidates: the arrival pushed out of the moved objects, and
    # retracts as far as the protocol moves an object (5 mm) plus the plan's 3 mm.
    candidates = (ArrivalCandidates(planning, context, q, moved, reach.finger_opening)
                  + [RepelledFingers(planning, context, q, arrived, min_gap=ARRIVAL_GAP_M)]
                  + [RetractedFingers(planning, context, q, moved, r) for r in FAR_RETRACTS_M])
    # A finger the moved objects leave at least KEEP_GAP_M clear keeps its plan: a finger
    # planned at the gap must not flip to another candidate on an estimate a few hundredths
    # of a millimetre off.
    kept = FreeFingers(planning, context, q, np.full(len(arrived), np.nan), [arrived],
                       min_gap=KEEP_GAP_M)
    cleared = FreeFingers(planning, context, q, arrived, candidates)
    delta[fingers] = np.where(np.isnan(kept), cleared, kept) - arrived
    return delta


def ReplannedReachTail(reach, X_WO: list[RigidTransform]) -> TimedPath:
    """The rest of the reach from its approach pose, planned again for objects now at
    ``X_WO``, to the same palm poses: the fingers' arrival cleared of the moved objects
    (``ClearedArrivalChange``), and the closing leg's funnel and the last leg's bounds
    (``mgdrake.planning.reach.PlanClosingLegs``, the reach's own settings) kept from where the
    objects are now. Its clock starts at the approach pose.

    The floating hand at the planned palm pose with the fingers where the reach plans them to
    arrive lifts 25 of the 27 evaluation trials that the plain reach pushed 8 mm or more on
    the way in (the plain reach 14, ``benchmarks/RESULTS.md``): the planned grasp holds the
    moved objects; it is the way in that must change.

    Raises:
        UnreachableError: no such path (e.g. the approach pose is now too near an object),
            or a finger would end deeper in a moved object than the planner's
            ``final_clearance`` allows, no arrival candidate clearing it.
    """
    moved_plant = MovedPlanningPlant(reach, X_WO)
    diagram, moved, context = moved_plant
    delta = ClearedArrivalChange(reach, X_WO, moved_plant=moved_plant)
    plan = reach.plan
    q_goal = np.asarray(reach.timed.Position(reach.timed.duration), dtype=float) + delta
    q_contact = None if plan.q_contact is None else np.asarray(plan.q_contact) + delta
    # A finger that no arrival candidate clears stays inside a moved object at the end. A
    # path bent to reach that end may come as deep over the whole of the closing leg's last
    # fifth (tuning scene 6 pushed a duck 24 mm, ``benchmarks/RESULTS.md``): refuse instead.
    deepest = min(_Closest(moved, context, q) for q in (q_contact, q_goal) if q is not None)
    if deepest < reach.config.final_clearance:
        raise UnreachableError(f"a finger ends {-1000 * deepest:.1f} mm inside a moved object "
                               f"and no arrival candidate clears it")
    path = PlanClosingLegs(moved, context, np.asarray(plan.q_approach), q_contact, q_goal,
                           config=reach.config)
    return TimeReachPath(reach.planning, path)


def _Closest(plant: MultibodyPlant, context, q: np.ndarray) -> float:
    """The smallest signed distance of the planning plant at ``q`` (0 when nothing
    touches) [m]."""
    plant.SetPositions(context, q)
    query = plant.get_geometry_query_input_port().Eval(context)
    return min([0.0] + [p.distance for p in query.ComputeSignedDistancePairwiseClosestPoints(0.0)])


def ReachCorrection(planning: MultibodyPlant, q_end: np.ndarray, pregrasp: PreGrasp,
                    corrected: PreGrasp) -> np.ndarray:
    """The joint change that moves a reach's end ``q_end`` onto the corrected pre-grasp: the
    arm's (``ArmConfigurationFor``) and the grasp's own finger changes (arrival fingers
    keep their offsets from the grasp's joints).

    Raises:
        UnreachableError: the arm does not reach the corrected palm pose, or only by more
            than ``MAX_ARM_CORRECTION_RAD`` at some joint.
    """
    delta = ArmConfigurationFor(planning, q_end, corrected) - q_end
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    fingers = [planning.GetJointByName(name, hand).position_start()
               for name in FingerJointNames()]
    delta[fingers] = np.subtract(corrected.finger_positions, pregrasp.finger_positions)
    # A finger that arrives at its limit stays there: the grasp's change would carry it
    # past (1.7e-5 rad past the thumb's on the default scene, which the export refuses).
    delta = np.clip(q_end + delta, planning.GetPositionLowerLimits(),
                    planning.GetPositionUpperLimits()) - q_end
    arm_change = np.abs(np.delete(delta, fingers)).max()
    if arm_change > MAX_ARM_CORRECTION_RAD:
        raise UnreachableError(f"the corrected palm pose needs an arm joint to move "
                               f"{arm_change:.2f} rad (more than {MAX_ARM_CORRECTION_RAD})")
    return delta
