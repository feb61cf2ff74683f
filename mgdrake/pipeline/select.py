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

A candidate that lifts on the planned scene may still drop an object when the objects are a
few millimetres from where they were planned (the end-to-end evaluation of 2026-12-16 lost
14 of the 45 perturbed trials of such candidates). With ``robust_trials`` = R > 0, a
candidate whose unperturbed trial lifts is simulated R more times, each with its own random
perturbation drawn from the lifting protocol's ranges (objects moved after planning,
friction, mass; seeds of their own, so they are not the evaluation's draws), and candidates
are ranked by the share of their 1 + R trials that lift every object (``arm_trial_rate``).
The search stops at the first candidate that lifts in all of them.
"""

import time
from collections.abc import Callable

from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import PerturbationConfig, SamplePerturbation
from mgdrake.pipeline.acquire import AcquisitionConfig
from mgdrake.pipeline.propose import NoPreGraspError
from mgdrake.pipeline.reach import NoReachError, Reach, ReachableCandidates
from mgdrake.planning.reach import ReachConfig
from mgdrake.pipeline.simulate import SimulateReachAndLift

# The candidate metrics that reports show: the proposal's and the selection's.
REPORTED_METRICS = ("Q1", "Q1_paper", "Q1_ddg", "PN_mm", "contact_ratio", "trial_lift_success",
                    "arm_trial_success", "arm_trial_rate")

# Tags the robustness trials' perturbation seeds apart from the evaluation's.
_ROBUST_SEED_TAG = 7919


def _Key(reach: Reach) -> tuple[float, float, float]:
    """Trial outcome order: share of trials that lifted every object, then the unperturbed
    trial's outcome, then its lowest rise."""
    m = reach.pregrasp.metrics
    return (m.get("arm_trial_rate", 0.0), m.get("arm_trial_success", 0.0),
            m.get("arm_trial_min_m", float("-inf")))


def _Sees(policy, controller: LiftControllerConfig) -> bool:
    """Trials render the cameras only for what looks: a vision policy (every step: 10x the
    simulation) or a controller on estimated poses (its tracker, 10 times a second)."""
    if policy is not None:
        return policy.config.sees_point_cloud
    return controller.needs_cameras


def _LiftsAlways(reach: Reach) -> bool:
    return reach.pregrasp.metrics.get("arm_trial_rate", 0.0) >= 1.0


def PlanByArmTrial(pregrasps: list, *, controller: LiftControllerConfig, max_trials: int,
                   finger_opening: float, max_attempts: int = 5, seed: int = 0,
                   progress=print, policy=None, robust_trials: int = 0,
                   perturbation: PerturbationConfig | None = None,
                   acquisition: AcquisitionConfig | None = None,
                   reach_config: ReachConfig | None = None) -> Reach:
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
        robust_trials: perturbed trials of each candidate whose unperturbed trial lifts.
        perturbation: their ranges (None: the lifting protocol's defaults).
        finger_opening: how far open the fingers arrive (``ReachableCandidates``).
        acquisition: the closed-loop acquisition the trials run, as the execution will.
        reach_config: the reach planner's settings (None: ``ReachConfig()``).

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
            reasons=reasons, finger_opening=finger_opening,
            config=reach_config or ReachConfig()), start=1):
        cameras = _Sees(policy, controller)
        outcome = SimulateReachAndLift(reach, controller=controller, cameras=cameras,
                                       policy=policy, acquisition=acquisition)
        reach.trial_outcome, reach.trial_cameras = outcome, cameras
        lowest = min(outcome.object_heights_m)
        metrics = reach.pregrasp.metrics
        metrics["arm_trial_success"] = float(outcome.success)
        metrics["arm_trial_min_m"] = float(lowest)
        progress(f"arm trial {trial}: candidate {reach.attempts} "
                 f"{'lifts every object' if outcome.success else 'drops an object'} "
                 f"(lowest rise {100 * lowest:.1f} cm, objects moved "
                 f"{outcome.max_object_displacement_mm:.1f} mm by the reach)")
        lifted = [outcome.success]
        if outcome.success and robust_trials > 0:
            lifted += _RobustTrials(reach, count=robust_trials, controller=controller,
                                    perturbation=perturbation or PerturbationConfig(),
                                    seed=[seed, _ROBUST_SEED_TAG, reach.attempts],
                                    policy=policy, acquisition=acquisition)
            progress(f"arm trial {trial}: {sum(lifted[1:])} of {robust_trials} perturbed "
                     f"trials lift every object")
        metrics["arm_trial_rate"] = sum(lifted) / (1 + robust_trials)
        if best is None or _Key(reach) > _Key(best):
            best = reach
        if _LiftsAlways(reach) or trial >= max_trials:
            break
    if best is None:
        raise NoReachError(f"none of the {min(len(pregrasps), max_attempts)} best pre-grasps "
                           f"is reachable by the UR10e: " + "; ".join(reasons))
    best.plan_time_s = time.perf_counter() - start
    return best


def _RobustTrials(reach: Reach, *, count: int, controller: LiftControllerConfig,
                  perturbation: PerturbationConfig, seed: list[int], policy,
                  acquisition: AcquisitionConfig | None) -> list[bool]:
    """Whether each of ``count`` perturbed reach-and-lift simulations lifts every object."""
    n = len(reach.pregrasp.scene.objects)
    return [SimulateReachAndLift(
        reach, controller=controller, cameras=_Sees(policy, controller), policy=policy,
        perturbation=SamplePerturbation(perturbation, n, seed=[*seed, k]),
        acquisition=acquisition).success
        for k in range(count)]


class ProposalClock:
    """``propose(round) -> (candidates, info)`` as ``ProposeAndChoose`` calls it, timed.

    Selection interleaves proposing with planning and arm trials; the clock keeps the
    proposals' share (``info``'s sampling and optimising seconds, and their wall time) so
    that a report can give the selection's own time as the rest.

    Attributes:
        sample_s, optimize_s: the proposals' sampling and program time [s].
        wall_s: wall time inside ``propose`` [s].
        rounds: rounds asked for so far.
        candidates: every round's candidates, in order.
    """

    def __init__(self, propose: Callable[[int], tuple[list, dict]]):
        self._propose = propose
        self.sample_s = self.optimize_s = self.wall_s = 0.0
        self.rounds = 0
        self.candidates: list = []

    def __call__(self, round_: int) -> list:
        start = time.perf_counter()
        self.rounds = round_ + 1
        try:
            candidates, info = self._propose(round_)
        finally:
            self.wall_s += time.perf_counter() - start
        self.sample_s += info["sample"]
        self.optimize_s += info["optimize"]
        self.candidates.extend(candidates)
        return candidates


def RoundSeed(seed: int, round_: int) -> int:
    """The proposal seed of a scene's round (round 0: the scene's own seed)."""
    return seed + 104_729 * round_


def ProposeAndChoose(propose: Callable[[int], list], *, rounds: int,
                     controller: LiftControllerConfig, max_trials: int, finger_opening: float,
                     seed: int = 0, progress=print, policy=None, robust_trials: int = 0,
                     perturbation: PerturbationConfig | None = None,
                     acquisition: AcquisitionConfig | None = None,
                     reach_config: ReachConfig | None = None) -> Reach:
    """Rounds of proposals and arm trials, until a candidate lifts in all its trials.

    A scene whose ranked candidates all drop an object in some arm trial gets a new batch
    of proposals (``propose(round)``, with its own seed), up to ``rounds`` batches; the best
    candidate over all rounds is kept.

    Args:
        propose: ``propose(round) -> ranked candidates`` (raises ``NoPreGraspError`` when a
            round yields none).
        rounds: proposal batches at most.
        controller, max_trials, seed, progress, policy, robust_trials, perturbation,
            finger_opening, acquisition, reach_config: as for ``PlanByArmTrial``.

    Raises:
        NoPreGraspError: no round proposed anything.
        NoReachError: candidates were proposed, but none could be reached.
    """
    best, error = None, None
    for round_ in range(max(1, rounds)):
        if round_:
            progress(f"round {round_ + 1} of {rounds}: no candidate lifted every object in "
                     f"all its arm trials; proposing again")
        try:
            reach = PlanByArmTrial(propose(round_), controller=controller,
                                   max_trials=max_trials, seed=seed, progress=progress,
                                   policy=policy, robust_trials=robust_trials,
                                   perturbation=perturbation, finger_opening=finger_opening,
                                   acquisition=acquisition, reach_config=reach_config)
        except (NoPreGraspError, NoReachError) as e:
            # A reach failure outranks "nothing proposed" as the reason to report.
            if error is None or isinstance(e, NoReachError):
                error = e
            continue
        if best is None or _Key(reach) > _Key(best):
            best = reach
        if _LiftsAlways(reach):
            break
    if best is None:
        raise error
    return best
