"""Choosing the pre-grasp to execute by a trial of the whole reach and lift with the arm.

The floating-hand trial lift of ``mgdrake.pipeline.propose`` says whether a grasp holds once
the hand is there; it cannot say whether the UR10e's reach gets it there without pushing the
objects, nor whether the arm's lift holds it. The end-to-end evaluation measured both
failures (``benchmarks/RESULTS.md``, end to end: grasps that lifted in their floating trial
held one object after the reach). So the ranked candidates that the arm can reach are each
simulated once, reach and lift together, on the planned (unperturbed) scene, and the first
that lifts every object is chosen; if none does, the one whose lowest object rose most.
Each trial's outcome is written into the candidate's ``metrics`` (``arm_trial_success``,
``arm_trial_min_m``), so reports show why it was chosen. ``ProposeAndChoose`` draws new
proposals when no trial of a batch lifts every object.
"""

import time
from collections.abc import Callable

from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.pipeline.propose import NoPreGraspError
from mgdrake.pipeline.reach import NoReachError, Reach, ReachableCandidates
from mgdrake.pipeline.simulate import SimulateReachAndLift


def _Key(reach: Reach) -> tuple[float, float]:
    """Trial outcome order: lifted every object, then the highest lowest rise."""
    m = reach.pregrasp.metrics
    return (m.get("arm_trial_success", 0.0), m.get("arm_trial_min_m", float("-inf")))


def PlanByArmTrial(pregrasps: list, *, controller: LiftControllerConfig, max_trials: int = 3,
                   max_attempts: int = 5, seed: int = 0, progress=print,
                   policy=None) -> Reach:
    """Plans reaches to the ranked candidates and keeps the one whose trial lifts best.

    Args:
        pregrasps: candidates, best first (all of one scene).
        controller: the lifting controller of the trials (the one that will execute).
        max_trials: reachable candidates simulated at most (1: the first reachable one,
            simulated for its metrics only).
        max_attempts: candidates whose reach is planned at most.
        seed: IK seed.
        progress: called with one line of text per stage.
        policy: a learned lifting policy to run instead of ``controller`` (see
            ``SimulateReachAndLift``).

    Returns:
        The chosen reach (``plan_time_s``: planning and trials together).

    Raises:
        NoReachError: no candidate could be reached.
    """
    if not pregrasps:
        raise NoReachError("no pre-grasp to reach")
    start = time.perf_counter()
    best = None
    reasons: list[str] = []
    for trial, reach in enumerate(ReachableCandidates(
            pregrasps, max_attempts=max_attempts, seed=seed, progress=progress,
            reasons=reasons), start=1):
        outcome = SimulateReachAndLift(reach, controller=controller, cameras=False,
                                       policy=policy)
        lowest = min(outcome.object_heights_m)
        reach.pregrasp.metrics["arm_trial_success"] = float(outcome.success)
        reach.pregrasp.metrics["arm_trial_min_m"] = float(lowest)
        progress(f"arm trial {trial}: candidate {reach.attempts} "
                 f"{'lifts every object' if outcome.success else 'drops an object'} "
                 f"(lowest rise {100 * lowest:.1f} cm, objects moved "
                 f"{outcome.max_object_displacement_mm:.1f} mm by the reach)")
        if best is None or _Key(reach) > _Key(best):
            best = reach
        if outcome.success or trial >= max_trials:
            break
    if best is None:
        raise NoReachError(f"none of the {min(len(pregrasps), max_attempts)} best pre-grasps "
                           f"is reachable by the UR10e: " + "; ".join(reasons))
    best.plan_time_s = time.perf_counter() - start
    return best


def RoundSeed(seed: int, round_: int) -> int:
    """The proposal seed of a scene's round (round 0: the scene's own seed)."""
    return seed + 104_729 * round_


def ProposeAndChoose(propose: Callable[[int], list], *, rounds: int,
                     controller: LiftControllerConfig, max_trials: int = 3, seed: int = 0,
                     progress=print, policy=None) -> Reach:
    """Rounds of proposals and arm trials, until a trial lifts every object.

    A scene whose ranked candidates all drop an object in their arm trials gets a new batch
    of proposals (``propose(round)``, with its own seed), up to ``rounds`` batches; the best
    trial over all rounds is kept.

    Args:
        propose: ``propose(round) -> ranked candidates`` (raises ``NoPreGraspError`` when a
            round yields none).
        rounds: proposal batches at most.
        controller, max_trials, seed, progress, policy: as for ``PlanByArmTrial``.

    Raises:
        NoPreGraspError: no round proposed anything.
        NoReachError: candidates were proposed, but none could be reached.
    """
    best, error = None, None
    for round_ in range(max(1, rounds)):
        if round_:
            progress(f"round {round_ + 1} of {rounds}: no arm trial lifted every object; "
                     f"proposing again")
        try:
            reach = PlanByArmTrial(propose(round_), controller=controller,
                                   max_trials=max_trials, seed=seed, progress=progress,
                                   policy=policy)
        except (NoPreGraspError, NoReachError) as e:
            # A reach failure outranks "nothing proposed" as the reason to report.
            if error is None or isinstance(e, NoReachError):
                error = e
            continue
        if best is None or _Key(reach) > _Key(best):
            best = reach
        if reach.pregrasp.metrics["arm_trial_success"] > 0:
            break
    if best is None:
        raise error
    return best
