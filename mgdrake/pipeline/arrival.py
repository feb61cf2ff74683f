"""Where the fingers arrive at the end of a reach: off their contacts, each as far as it can.

The reach ends at the pre-grasp's palm pose; its fingers should end just off their contacts.
A fingertip that touches its object while the palm still moves drags it (a pear 47 mm, a toy
mouse turned by 23 degrees, measured in ``benchmarks/RESULTS.md``); fingers opened too far
close late in the squeeze. Each finger picks, in order, the first of a list of candidate
configurations at which it alone stays ``min_gap`` clear of the objects and the table:

- its contacts backed off their objects' surfaces along the normals (``RetractedFingers``,
  3 mm, then 1.5 mm): the squeeze then closes every finger straight onto its contacts from
  about the same distance, so the fingers arrive together (the joint-space openings below
  also swing the fingers sideways and reach their contacts one after another: on the
  tuning scenes the arm closing from them lost objects it lifts when started at the grasp,
  ``benchmarks/RESULTS.md``);
- the joint-space blend towards the open hand (``OpenedFingers``) by the requested share,
  then a half, a quarter and a tenth of it: a finger whose retract slides along the surface,
  or swings into a neighbour, still leaves its contact this way;
- the finger pushed out of everything it comes near (``RepelledFingers``): a finger that
  lies between two objects, or between an object and the table, is moved along the
  direction that leaves both (the openings and the retracts only look at its own contacts,
  and pushed it into the other side).

A finger clear at none of them keeps the grasp's own joints.
"""

import functools

import numpy as np
import torch
from pydrake.all import JacobianWrtVariable, MultibodyPlant

from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.hand.hand_model import HandModel
from mgdrake.lifting.contacts import CachedHandModel, LinkFinger, PreGraspContactGeometry
from mgdrake.planning.ik import IkConfig, SolveArmIk, UnreachableError
from mgdrake.planning.planning_plant import HandSelfClearance
from mgdrake.robot import HAND_INSTANCE

RETRACTS_M = (0.003, 0.0015)  # normal back-offs, the first candidates tried [m]
ARRIVAL_GAP_M = 0.001  # how far clear a finger must be to count as clear [m]


@functools.lru_cache(maxsize=1)
def _OpenHand() -> np.ndarray:
    """The open hand's 22 finger joints (built once: a HandModel costs about 40 ms)."""
    q_open = HandModel(dtype=torch.float64).OpenHand()[0].numpy()
    q_open.flags.writeable = False
    return q_open


def OpenedFingers(finger_positions: np.ndarray, opening: float) -> np.ndarray:
    """The pre-grasp's finger joints moved ``opening`` of the way to the open hand.

    A linear blend keeps the J0 = J1 couplings.
    """
    return np.asarray(finger_positions) + opening * (_OpenHand() - np.asarray(finger_positions))


def FallbackOpenings(finger_opening: float) -> tuple[float, ...]:
    """The openings a finger tries: the requested one, then half, a quarter and a tenth of
    it (a tenth of 0.2 still lifts a fingertip about a millimetre off its contact)."""
    return (finger_opening, finger_opening / 2, finger_opening / 4, finger_opening / 10)


def RetractedFingers(planning: MultibodyPlant, context, q_pregrasp: np.ndarray,
                     pregrasp: PreGrasp, retract_m: float, *,
                     damping: float = 1e-6) -> np.ndarray:
    """The pre-grasp's fingers moved so that each contact backs off its object's surface by
    ``retract_m`` along the surface normal (damped least squares on the rows n_c^T J_c over
    the finger joints, each coupled J0 moving with its J1; the palm's contacts stay).

    Args:
        planning: the planning plant.
        context: its context (changed: left at ``q_pregrasp``).
        q_pregrasp: the plant's positions at the pre-grasp.
        pregrasp: the pre-grasp (its contacts and object poses).
        retract_m: how far each contact backs off [m].
        damping: the least-squares damping [m^2].
    """
    step, lower, upper = _RetractStep(planning, context, q_pregrasp, pregrasp, damping)
    return np.clip(np.asarray(pregrasp.finger_positions, dtype=float) + retract_m * step,
                   lower, upper)


def _RetractStep(planning: MultibodyPlant, context, q_pregrasp: np.ndarray,
                 pregrasp: PreGrasp, damping: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the finger-joint step per metre of back-off, the finger joints' lower and upper
    limits); the damped least-squares step is linear in the back-off, so one solve serves
    every distance."""
    hand_model = CachedHandModel()
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    columns = [planning.GetJointByName(n, hand).position_start()
               for n in hand_model.finger_joints]
    lower = planning.GetPositionLowerLimits()[columns]
    upper = planning.GetPositionUpperLimits()[columns]
    planning.SetPositions(context, q_pregrasp)
    world = planning.world_frame()
    rows = []
    for geometry, obj in zip(PreGraspContactGeometry(planning, pregrasp),
                             pregrasp.scene.objects):
        R_WO = obj.X_WO.rotation()
        for link, p_L, n_O in zip(geometry.links, geometry.p_L, geometry.n_O):
            if LinkFinger(link) is None:
                continue  # the palm's contacts do not move with the fingers
            frame = planning.GetBodyByName(link, hand).body_frame()
            J = planning.CalcJacobianTranslationalVelocity(
                context, JacobianWrtVariable.kQDot, frame, p_L, world, world)[:, columns]
            rows.append(-(R_WO @ n_O) @ J)  # along the outward normal
    if not rows:
        return np.zeros(len(columns)), lower, upper
    couplings = [(follower, leader, ratio) for follower, leader, ratio, _ in hand_model.couplings]
    return (CoupledLeastSquaresStep(rows, np.ones(len(rows)), couplings, damping),
            lower, upper)


def CoupledLeastSquaresStep(A: list[np.ndarray], b: np.ndarray,
                             couplings: list[tuple[int, int, float]],
                             damping: float) -> np.ndarray:
    """The damped least-squares joint step with ``A @ step = b``, each coupled joint moving
    with its leader (``couplings``: (follower column, leader column, ratio))."""
    A = np.array(A)
    for follower, leader, ratio in couplings:
        A[:, leader] += ratio * A[:, follower]
        A[:, follower] = 0.0
    step = A.T @ np.linalg.solve(A @ A.T + damping * np.eye(len(b)), np.asarray(b))
    for follower, leader, ratio in couplings:
        step[follower] = ratio * step[leader]
    return step


# Step shares tried, largest first, until one leaves a repelled finger clearer.
BACKTRACKING = (1.0, 0.5, 0.25)


def RepelledFingers(planning: MultibodyPlant, context, q_pregrasp: np.ndarray,
                    finger_positions: np.ndarray, *, min_gap: float,
                    iterations: int = 20, max_step_rad: float = 0.1,
                    damping: float = 1e-6) -> np.ndarray:
    """Each finger moved, on its own, out of everything within ``min_gap`` of it.

    Every iteration takes, for each of the finger's near pairs (an object or the table
    closer than ``min_gap`` plus a margin), the row n^T J of its witness point (n the unit
    normal away from the other geometry, J the point's Jacobian over the finger's joints,
    each coupled J0 moving with its J1) and the distance still missing, and takes the
    damped least-squares step that closes them all at once (at most ``max_step_rad`` per
    joint), so a finger between two surfaces moves along what leaves both. It stops when
    the finger is clear, or after ``iterations``.

    Args:
        planning: the planning plant.
        context: its context (changed: left at ``q_pregrasp``).
        q_pregrasp: the plant's positions at the pre-grasp (arm and fingers).
        finger_positions: the 22 finger joints (HandModel order) to start from.
        min_gap: the clearance each finger should reach [m].
        iterations: the most steps per finger.
        max_step_rad: the largest joint change per step [rad].
        damping: the least-squares damping [m^2].

    Returns:
        The 22 finger joints, each finger repelled as far as the iterations took it.
    """
    hand_model = CachedHandModel()
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    names = hand_model.finger_joints
    columns = np.array([planning.GetJointByName(n, hand).position_start() for n in names])
    lower = planning.GetPositionLowerLimits()[columns]
    upper = planning.GetPositionUpperLimits()[columns]
    fingers = np.array(finger_positions, dtype=float)
    world = planning.world_frame()
    margin = 0.0005  # aim a little past min_gap, so the last step does not stop short
    for prefix in dict.fromkeys(name[:2] for name in names):
        rows = [i for i, name in enumerate(names) if name.startswith(prefix)]
        bodies = {planning.GetJointByName(names[i], hand).child_body().index() for i in rows}
        local = {i: k for k, i in enumerate(rows)}  # joint -> column of this finger's step
        couplings = [(local[f], local[l], r) for f, l, r, _ in hand_model.couplings
                     if f in local]
        q = np.array(q_pregrasp, dtype=float)
        q[columns] = fingers
        horizon = min_gap + margin
        # The finger keeps its clearest iterate: a linearised step can overshoot into
        # another surface.
        best, best_clearance = q[columns[rows]].copy(), -np.inf
        for _ in range(iterations):
            planning.SetPositions(context, q)
            A, b = [], []
            for body, p_B, n_W, distance in _NearPairs(planning, context, bodies, horizon):
                J = planning.CalcJacobianTranslationalVelocity(
                    context, JacobianWrtVariable.kQDot, planning.get_body(body).body_frame(),
                    p_B, world, world)[:, columns[rows]]
                A.append(n_W @ J)
                b.append(horizon - distance)
            clearance = horizon - max(b, default=0.0)
            if clearance > best_clearance:
                best, best_clearance = q[columns[rows]].copy(), clearance
            if not A or max(b) <= margin:
                break
            step = CoupledLeastSquaresStep(A, np.array(b), couplings, damping)
            step *= min(1.0, max_step_rad / max(np.abs(step).max(), 1e-12))
            # Halve a step that leaves the finger less clear; where none helps, take the
            # first try, the whole step (the next linearisation may find the way out).
            tries = []
            for scale in BACKTRACKING:
                tries.append(q.copy())
                tries[-1][columns[rows]] = np.clip(q[columns[rows]] + scale * step,
                                                   lower[rows], upper[rows])
            q = next((q_try for q_try in tries if _BodiesClearance(
                planning, context, q_try, bodies, horizon) > clearance), tries[0])
        planning.SetPositions(context, q)
        if _BodiesClearance(planning, context, q, bodies, horizon) > best_clearance:
            best = q[columns[rows]].copy()
        fingers[rows] = best
    planning.SetPositions(context, q_pregrasp)
    return fingers


def _NearPairs(planning: MultibodyPlant, context, bodies: set, horizon: float) -> list:
    """(finger body index, witness point in its body frame, unit normal pointing away from
    the other geometry, signed distance) of each pair within ``horizon`` of ``bodies``."""
    query = planning.get_geometry_query_input_port().Eval(context)
    inspector = query.inspector()
    near = []
    for pair in query.ComputeSignedDistancePairwiseClosestPoints(horizon):
        a, b = (planning.GetBodyFromFrameId(inspector.GetFrameId(g)).index()
                for g in (pair.id_A, pair.id_B))
        if a in bodies and b not in bodies:  # nhat_BA_W points from B towards A
            geometry, p_G, n_W, body = pair.id_A, pair.p_ACa, pair.nhat_BA_W, a
        elif b in bodies and a not in bodies:
            geometry, p_G, n_W, body = pair.id_B, pair.p_BCb, -pair.nhat_BA_W, b
        else:
            continue
        if not np.all(np.isfinite(n_W)):
            # Drake leaves the normal NaN where it is not defined (touching geometries whose
            # witness points coincide): such a pair gives no direction to move along.
            continue
        p_B = inspector.GetPoseInFrame(geometry) @ p_G
        near.append((body, p_B, n_W, pair.distance))
    return near


def ArrivalCandidates(planning: MultibodyPlant, context, q_pregrasp: np.ndarray,
                      pregrasp: PreGrasp, finger_opening: float, *,
                      damping: float = 1e-6, min_gap: float = ARRIVAL_GAP_M) -> list[np.ndarray]:
    """The finger configurations each finger tries, in order (see the module docstring)."""
    step, lower, upper = _RetractStep(planning, context, q_pregrasp, pregrasp, damping)
    fingers = np.asarray(pregrasp.finger_positions, dtype=float)
    return ([np.clip(fingers + r * step, lower, upper) for r in RETRACTS_M]
            + [OpenedFingers(fingers, s) for s in FallbackOpenings(finger_opening)]
            + [RepelledFingers(planning, context, q_pregrasp, fingers, min_gap=min_gap)])


def FreeFingers(planning: MultibodyPlant, context, q_pregrasp: np.ndarray,
                finger_positions: np.ndarray, candidates: list[np.ndarray], *,
                min_gap: float = ARRIVAL_GAP_M,
                self_clearance: float | None = None) -> np.ndarray:
    """The pre-grasp's fingers, each taken from the first of ``candidates`` at which that
    finger alone stays ``min_gap`` clear of the objects and the table; a finger clear at
    none of them keeps the pre-grasp's joints.

    With a ``self_clearance`` a candidate must also keep the finger that far from the rest
    of the hand (the fingers chosen before it where they were put), or no closer than its
    own grasp joints come: a finger moved clear of its object on its own can swing into a
    neighbour (tuning scene 33's ring finger went 2.7 mm into the middle one,
    ``benchmarks/RESULTS.md``).

    Args:
        planning: the planning plant.
        context: its context (changed: left at ``q_pregrasp``).
        q_pregrasp: the plant's positions at the pre-grasp (any fingers).
        finger_positions: the pre-grasp's 22 finger joints (HandModel order).
        candidates: 22-joint finger configurations, preferred first.
        min_gap: the clearance a finger needs to count as clear [m].
        self_clearance: the finger's clearance from the rest of the hand [m]; None: none
            asked (the fingers may end inside each other).
    """
    hand_model = CachedHandModel()
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    fingers = np.array(finger_positions, dtype=float)
    all_joints = [planning.GetJointByName(name, hand) for name in hand_model.finger_joints]
    if self_clearance is not None and not np.all(np.isfinite(fingers)):
        raise ValueError("FreeFingers: a self clearance needs every finger's own joints")
    for prefix in dict.fromkeys(name[:2] for name in hand_model.finger_joints):
        rows = [i for i, name in enumerate(hand_model.finger_joints) if name.startswith(prefix)]
        joints = [planning.GetJointByName(hand_model.finger_joints[i], hand) for i in rows]
        bodies = {joint.child_body().index() for joint in joints}
        links = {planning.get_body(b).name() for b in bodies}

        def At(finger: np.ndarray) -> np.ndarray:
            # This finger at ``finger``; for the self check, the others where chosen so far.
            q = np.array(q_pregrasp, dtype=float)
            if self_clearance is not None:
                for i, joint in enumerate(all_joints):
                    q[joint.position_start()] = fingers[i]
            for i, joint in zip(rows, joints):
                q[joint.position_start()] = finger[i]
            return q

        horizon = max(self_clearance or 0.0, 0.0)
        apart = (None if self_clearance is None else min(
            self_clearance, HandSelfClearance(At(fingers), links=links, horizon=horizon)))
        for candidate in candidates:
            q = At(candidate)
            if _BodiesClearance(planning, context, q, bodies, min_gap) >= min_gap and (
                    apart is None
                    or HandSelfClearance(q, links=links, horizon=horizon) >= apart):
                fingers[rows] = candidate[rows]
                break
    planning.SetPositions(context, q_pregrasp)
    return fingers


def ArrivalFingers(planning: MultibodyPlant, context, pregrasp: PreGrasp,
                   finger_opening: float, *, ik: IkConfig, seed: int,
                   self_clearance: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Where a reach to ``pregrasp`` leaves the fingers: ``FreeFingers`` over
    ``ArrivalCandidates``, at an arm configuration that puts the palm at the pre-grasp
    (solved with every finger opened, or else with the grasp's own). ``self_clearance``:
    ``FreeFingers``'.

    Returns:
        (the 22 finger joints, the plant's positions they were chosen at): the planner's
        IK for the arrival may start from the latter (``PlanReach``'s ``goal_start``).

    Raises:
        UnreachableError: no arm configuration puts the palm there with either hand.
    """
    opened = OpenedFingers(pregrasp.finger_positions, finger_opening)
    try:
        q = SolveArmIk(planning, context, pregrasp.X_WH, opened, config=ik, seed=seed)
    except UnreachableError:
        q = SolveArmIk(planning, context, pregrasp.X_WH, pregrasp.finger_positions,
                       config=ik, seed=seed)
    return FreeFingers(planning, context, q, pregrasp.finger_positions,
                       ArrivalCandidates(planning, context, q, pregrasp, finger_opening),
                       self_clearance=self_clearance), q


def _BodiesClearance(planning: MultibodyPlant, context, q: np.ndarray, bodies: set,
                     horizon: float) -> float:
    """The smallest signed distance from ``bodies`` to anything at ``q`` (``horizon`` and
    above count as ``horizon``) [m]."""
    planning.SetPositions(context, q)
    return min([horizon] + [distance for *_, distance in
                            _NearPairs(planning, context, bodies, horizon)])
