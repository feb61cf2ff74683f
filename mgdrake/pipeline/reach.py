"""Reach stage of the pipeline: the first ranked pre-grasp the UR10e can reach, planned and timed.

Candidates are tried best first; a candidate is skipped when the arm cannot reach it
(``UnreachableError``: out of reach, in collision, or no collision-free path).
"""

import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from pydrake.all import MultibodyPlant

from mgdrake.errors import MgdrakeError
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.pipeline.arrival import ArrivalFingers, OpenedFingers
from mgdrake.planning.ik import UnreachableError
from mgdrake.planning.planning_plant import MakePlanningPlant
from mgdrake.planning.reach import PlanReach, ReachConfig, ReachPlan
from mgdrake.planning.timing import TimedPath, TimeLegs
from mgdrake.robot import ARM_INSTANCE
from mgdrake.station import Scenario

# Our choice; the UR10e's data sheet gives speeds only (see benchmarks/RESULTS.md, reach).
MAX_ACCELERATION = 3.0  # rad/s^2, every joint
MAX_JERK = 30.0  # rad/s^3


class NoReachError(MgdrakeError, RuntimeError):
    """None of the candidate pre-grasps can be reached."""


@dataclass
class Reach:
    """A planned, timed reach to one pre-grasp."""

    pregrasp: PreGrasp
    planning: MultibodyPlant  # the planning plant (objects welded)
    plan: ReachPlan
    timed: TimedPath
    attempts: int
    plan_time_s: float
    # The unperturbed arm trial's ``EpisodeOutcome`` (mgdrake.pipeline.simulate), and whether
    # it rendered the cameras: an execution with the same settings is that simulation again.
    trial_outcome: object | None = None
    trial_cameras: bool = False
    # How the reach's fingers arrive ("per finger", "all fingers" or "own fingers",
    # ``ReachableCandidates``) and the opening it was planned with.
    arrival: str = "own fingers"
    finger_opening: float = 0.0
    config: ReachConfig = field(default_factory=ReachConfig)  # the planner's settings


def TimeReach(planning: MultibodyPlant, plan: ReachPlan) -> TimedPath:
    """Jerk-limited timing of a planned path, leg by leg, within the plant's velocity limits."""
    return TimeReachPath(planning, plan.trajectory)


def TimeReachPath(planning: MultibodyPlant, path) -> TimedPath:
    """``TimeReach`` of any path of legs in the planning plant's coordinates."""
    nq = planning.num_positions()
    return TimeLegs(path, max_velocity=planning.GetVelocityUpperLimits(),
                    max_acceleration=np.full(nq, MAX_ACCELERATION),
                    max_jerk=np.full(nq, MAX_JERK))


def ReachableCandidates(pregrasps: list[PreGrasp], *, finger_opening: float,
                        arm_positions: list[float] | None = None,
                        max_attempts: int = 5, config: ReachConfig = ReachConfig(),
                        seed: int = 0, progress=print,
                        reasons: list[str] | None = None) -> Iterator[Reach]:
    """Plans reaches to the ranked pre-grasps in order, yielding each one the arm can reach.

    The reach ends at the pre-grasp's palm pose with each finger just clear of its contacts
    (``mgdrake.pipeline.arrival``: backed off along the normals, else opened up to
    ``finger_opening`` of the way open, else pushed out of what it touches): pre-grasp
    contacts sit on the surfaces, and fingers that touch while the palm still moves push
    the objects; the lifting controller closes them from there. Where no such reach is
    found, every finger opened and then the grasp's own fingers are tried before the next
    candidate.

    Args:
        pregrasps: candidates, best first (all of one scene).
        finger_opening: fraction of the way from the pre-grasp's fingers to the open hand
            (``mgdrake.pipeline.run.SelectionRequest.finger_opening``).
        arm_positions: the UR10e's home joints (default: ``Scenario().arm_positions``).
        max_attempts: candidates tried in all.
        config: reach planner settings.
        seed: IK seed.
        progress: called with one line of text per attempt.
        reasons: if given, each unreachable candidate's reason is appended to it.

    Yields:
        Each reachable candidate's ``Reach`` (``plan_time_s`` counts from the first attempt).
    """
    if not pregrasps:
        return
    start = time.perf_counter()
    diagram, planning = MakePlanningPlant(pregrasps[0].scene)
    context = planning.GetMyContextFromRoot(diagram.CreateDefaultContext())
    planning.SetPositions(context, planning.GetModelInstanceByName(ARM_INSTANCE),
                          Scenario().arm_positions if arm_positions is None else arm_positions)
    # The whole home configuration (the hand at its default joints too): every try starts
    # from it, not from what the previous try's planners left in the context.
    q_home = planning.GetPositions(context)
    reasons = [] if reasons is None else reasons
    for attempt, pregrasp in enumerate(pregrasps[:max_attempts], start=1):
        # Each finger is put clear on its own (``ArrivalFingers``): an opened finger can swing
        # into a neighbouring object or the table, and one that opens along its contact's
        # surface stays on it. Then every finger opened (where a finger penetrates at the grasp's
        # own joints, the per-finger arm configuration may not exist), and last the grasp's
        # own fingers. A reach that ends in contact drags a fingertip over the object while
        # the palm still moves.
        tries = (("per finger", "all fingers", "own fingers") if finger_opening
                 else ("own fingers",))
        all_opened = OpenedFingers(pregrasp.finger_positions, finger_opening)
        for label in tries:
            planning.SetPositions(context, q_home)
            goal_start = None
            try:
                fingers = {"all fingers": all_opened,
                           "own fingers": np.asarray(pregrasp.finger_positions)}.get(label)
                if label == "per finger":
                    try:
                        fingers, goal_start = ArrivalFingers(
                            planning, context, pregrasp, finger_opening, ik=config.ik,
                            seed=seed, self_clearance=config.hand_self_clearance)
                    except UnreachableError as e:
                        # Neither hand has an arm configuration: the others' IK would fail too.
                        reasons.append(str(e))
                        progress(f"reach: candidate {attempt}: unreachable ({str(e)[:200]})")
                        break
                    planning.SetPositions(context, q_home)
                plan = PlanReach(planning, context, pregrasp.X_WH, fingers, config=config,
                                 seed=seed, goal_start=goal_start)
            except UnreachableError as e:
                reasons.append(str(e))
                progress(f"reach: candidate {attempt}, {label}: unreachable "
                         f"({str(e)[:200]})")
                continue
            progress(f"reach: candidate {attempt}, {label}: planned in "
                     f"{plan.plan_time_s:.2f} s")
            yield Reach(pregrasp, planning, plan, TimeReach(planning, plan), attempt,
                        time.perf_counter() - start, arrival=label,
                        finger_opening=finger_opening, config=config)
            break


def PlanFirstReachable(pregrasps: list[PreGrasp], *, finger_opening: float,
                       max_attempts: int = 5, **kwargs) -> Reach:
    """Plans the reach to the best-ranked pre-grasp that the arm can reach.

    Args:
        pregrasps: candidates, best first (all of one scene).
        finger_opening: how far open the fingers arrive (``ReachableCandidates``).
        max_attempts: candidates tried before giving up.
        **kwargs: ``ReachableCandidates``' other options (arm_positions, config, seed,
            progress).

    Raises:
        NoReachError: no candidate could be reached.
    """
    if not pregrasps:
        raise NoReachError("no pre-grasp to reach")
    reasons: list[str] = []
    for reach in ReachableCandidates(pregrasps, finger_opening=finger_opening,
                                     max_attempts=max_attempts, reasons=reasons, **kwargs):
        return reach
    raise NoReachError(f"none of the {min(len(pregrasps), max_attempts)} best pre-grasps is "
                       f"reachable by the UR10e: " + "; ".join(reasons))
