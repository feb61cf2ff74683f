"""Arm inverse kinematics for a palm pose: the first step of reaching.

Given a palm pose ``X_WH`` and the finger joints of a pre-grasp, find UR10e joints (and the
two wrist joints, which the arm may use) that put the palm there without collision, from
several seeds, keeping the solution closest to the home configuration. Targets the arm
cannot reach fail fast with ``UnreachableError`` naming the reason.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.all import (
    InverseKinematics,
    MultibodyPlant,
    RigidTransform,
    RotationMatrix,
    SnoptSolver,
    Solve,
    SolverOptions,
)

from mgdrake.errors import MgdrakeError
from mgdrake.hand.hand_model import HandModel
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE, WRIST_JOINTS

# The UR10e's published reach (1.3 m) plus the forearm and palm of the hand (0.29 m).
ARM_REACH = 1.3 + 0.29
# How far beyond a joint limit a fixed finger may lie and still count as at it [rad].
LIMIT_TOLERANCE = 1e-6


class UnreachableError(MgdrakeError, RuntimeError):
    """The arm cannot put the palm at the requested pose."""


@dataclass
class IkConfig:
    """Arm IK settings.

    Attributes:
        seeds: IK attempts (the first from the home configuration, the rest perturbed).
        seed_noise: standard deviation of the seed perturbations [rad].
        position_tolerance: allowed palm position error (Euclidean) [m].
        orientation_tolerance: allowed palm orientation error [rad].
        min_distance: signed-distance lower bound between all collision pairs [m]; slightly
            negative so a pre-grasp may touch its objects (within 1 mm).
        influence_distance: pairs farther apart than this are ignored by the constraint [m].
    """

    seeds: int = 6
    seed_noise: float = 0.4
    position_tolerance: float = 5e-4
    orientation_tolerance: float = 0.01
    min_distance: float = -0.001
    influence_distance: float = 0.02


def _CheckWorkspace(plant: MultibodyPlant, context, X_WH: RigidTransform) -> None:
    p = X_WH.translation()
    if not np.all(np.isfinite(p)) or not np.all(np.isfinite(X_WH.rotation().matrix())):
        raise UnreachableError("the target palm pose is not finite")
    if p[2] < 0.0:
        raise UnreachableError(f"the palm target is {-p[2] * 100:.1f} cm under the table top")
    base = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName("ur_base")).translation()
    distance = np.linalg.norm(p - base)
    if distance > ARM_REACH:
        raise UnreachableError(f"the palm target is {distance:.2f} m from the arm's base, beyond "
                               f"its reach of {ARM_REACH:.2f} m (UR10e 1.3 m plus the hand)")


def SolveArmIk(plant: MultibodyPlant, context, X_WH: RigidTransform,
               finger_positions: np.ndarray, *, config: IkConfig = IkConfig(),
               seed: int = 0, q_nominal: np.ndarray | None = None,
               accept_first: bool = False) -> np.ndarray:
    """Joint positions of the whole plant that put the palm at ``X_WH``.

    Args:
        plant: a finalized arm-variant plant connected to its SceneGraph (objects included,
            so that the solution avoids them).
        context: a plant context holding the home configuration and the object poses.
        X_WH: the palm target.
        finger_positions: the 22 finger joints (HandModel order), held fixed.
        config: IK settings.
        seed: seed of the perturbed IK starts.
        q_nominal: the configuration the solution should stay close to (the cost's target and
            the first start); default: ``context``'s positions.
        accept_first: return the first start's solution when it succeeds, without the other
            seeds (for a ``q_nominal`` next to the answer: one solve).

    Returns:
        The plant's full position vector (arm, hand, objects as in ``context``).

    Raises:
        UnreachableError: the target is outside the workspace, a finger lies beyond its
            joint limits, or no seed found a collision-free solution.
    """
    _CheckWorkspace(plant, context, X_WH)
    q_context = plant.GetPositions(context)
    try:
        return _SolveArmIk(plant, context, X_WH, finger_positions, config=config, seed=seed,
                           q_home=q_context if q_nominal is None else np.asarray(q_nominal),
                           accept_first=accept_first)
    finally:
        # Drake's IK writes every configuration it evaluates into ``context``; a caller's
        # next solve would start from (and be drawn towards) the last one of this solve.
        plant.SetPositions(context, q_context)


def _FixedFingers(plant: MultibodyPlant, finger_positions: np.ndarray) -> dict[int, float]:
    """{position index: value} of the finger joints, held within their limits.

    Pre-grasps come from float32 kinematics (DFC, the diffusion sampler) or from a solver
    with a feasibility tolerance, so a finger at its limit may lie 1e-8 rad beyond it; fixed
    there, it would contradict the joint-limit bound and make every solve infeasible.

    Raises:
        UnreachableError: a finger lies further than ``LIMIT_TOLERANCE`` beyond its limits.
    """
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    fixed = {}
    for name, value in zip(HandModel().finger_joints, finger_positions):
        joint = plant.GetJointByName(name, hand)
        low, high = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
        if not low - LIMIT_TOLERANCE <= value <= high + LIMIT_TOLERANCE:
            raise UnreachableError(f"finger joint {name} is at {value:.4f} rad, outside its "
                                   f"limits [{low:.4f}, {high:.4f}]")
        fixed[joint.position_start()] = float(np.clip(value, low, high))
    return fixed


def _SolveArmIk(plant: MultibodyPlant, context, X_WH: RigidTransform,
                finger_positions: np.ndarray, *, config: IkConfig, seed: int,
                q_home: np.ndarray, accept_first: bool) -> np.ndarray:
    """``SolveArmIk`` once the workspace is checked (it changes ``context``)."""
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    arm = plant.GetModelInstanceByName(ARM_INSTANCE)
    q_context = plant.GetPositions(context)
    fixed = _FixedFingers(plant, finger_positions)
    arm_indices = [plant.get_joint(j).position_start() for j in plant.GetJointIndices(arm)
                   if plant.get_joint(j).num_positions() == 1]
    wrist_indices = [plant.GetJointByName(name, hand).position_start() for name in WRIST_JOINTS]
    movable = arm_indices + wrist_indices
    rng = np.random.default_rng(seed)
    options = SolverOptions()
    options.SetOption(SnoptSolver().solver_id(), "Major optimality tolerance", 1e-5)
    options.SetOption(SnoptSolver().solver_id(), "Major feasibility tolerance", 1e-6)
    # One program; only the starting point changes between seeds.
    ik = InverseKinematics(plant, context, with_joint_limits=True)
    q = ik.q()
    prog = ik.prog()
    palm = plant.GetFrameByName("palm", hand)
    box = config.position_tolerance / np.sqrt(3)  # the box's corners stay within tolerance
    ik.AddPositionConstraint(palm, np.zeros(3), plant.world_frame(),
                             X_WH.translation() - box, X_WH.translation() + box)
    ik.AddOrientationConstraint(palm, RotationMatrix(), plant.world_frame(),
                                X_WH.rotation(), config.orientation_tolerance)
    ik.AddMinimumDistanceLowerBoundConstraint(config.min_distance, config.influence_distance)
    for i in range(plant.num_positions()):
        if i in fixed:
            prog.AddBoundingBoxConstraint(fixed[i], fixed[i], q[i])
        elif i not in movable:
            prog.AddBoundingBoxConstraint(q_context[i], q_context[i], q[i])  # objects stay
    prog.AddQuadraticErrorCost(np.eye(len(movable)), q_home[movable], q[movable])
    best, best_cost, failures = None, np.inf, []
    for attempt in range(config.seeds):
        start = q_home.copy()
        for i in fixed:
            start[i] = fixed[i]
        if attempt:
            start[arm_indices] += rng.normal(0.0, config.seed_noise, len(arm_indices))
        result = Solve(prog, start, options)
        if result.is_success():
            cost = result.get_optimal_cost()
            if cost < best_cost:
                best, best_cost = result.GetSolution(q), cost
            if accept_first and attempt == 0:
                break
        else:
            failures += _ViolatedKinds(result.GetInfeasibleConstraintNames(prog)) or [
                str(result.get_solution_result())]
    if best is None:
        violated = ", ".join(dict.fromkeys(failures))  # in order of first appearance, once
        raise UnreachableError(f"no collision-free arm configuration reaches the palm target "
                               f"from {config.seeds} seeds (violated: {violated})")
    return best


# What each of the IK's constraint types means to a user, by the evaluator's class name.
_CONSTRAINT_KINDS = {"PositionConstraint": "palm position",
                     "OrientationConstraint": "palm orientation",
                     "MinimumDistance": "collision clearance",
                     "BoundingBox": "joint limits"}


def _ViolatedKinds(names: list[str]) -> list[str]:
    """Readable kinds of the violated constraints (Drake's names carry every bound)."""
    return [next((label for key, label in _CONSTRAINT_KINDS.items() if key in name),
                 name.split(":")[0]) for name in names]
