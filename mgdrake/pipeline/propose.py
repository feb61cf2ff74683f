"""Pre-grasp proposal for one scene: sample (DFC or diffusion), refine (the Drake program), rank.

This is the first stage of ``apps/plan_and_lift.py``. Candidates come from the annealed
Langevin synthesis (``sampler="dfc"``, slow, needs no model), from the diffusion sampler
(``sampler="diffusion"``, needs ``checkpoints/diffusion``) or from the synthesis started at
diffusion samples (``sampler="diffusion+dfc"``); the pre-grasp program then
refines each one, and failed solves are dropped. The survivors are ranked by exact quality:
highest Q1 first, then the smallest penetration, then the most contacts touching; finally
the best few are lifted once with the floating hand in simulation, and those that hold every
object move to the front.
"""

import time
from dataclasses import dataclass, field

import torch

from mgdrake.diffusion.sampler import DEFAULT_CHECKPOINT_DIR, sample
from mgdrake.diffusion.warm_start import WarmStartedDfcSampler
from mgdrake.errors import MgdrakeError
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.grasp.program import OptimizePreGrasps, ProgramConfig
from mgdrake.grasp.proposals import SynthesizePreGrasps
from mgdrake.grasp.synthesis import SynthesisConfig
from mgdrake.hand.hand_model import HandModel
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.scene import TabletopScene
from systems.lift_episode import EpisodeTask, RunLiftEpisode

SAMPLERS = ("dfc", "diffusion", "diffusion+dfc")
# DFC starts with the fingers pointing away from the UR10e's base (at x = -0.75 m), within
# 60 degrees: free yaws gave palm poses the arm could not reach (3 of the 6 best candidates on
# the default scene, the only candidate of a 3-object scene).
ARM_FINGER_DIRECTION = [1.0, 0.0]
# DFC budgets. Two objects: 500 + 150 steps gave 2 candidates (both lifting) in 72 s on the
# default scene, 1000 + 200 gave 9-14 in 229-452 s (benchmarks/RESULTS.md). Three objects:
# 600 + 150 gave none on a cylinder + cube + mouse scene, 1000 + 200 one.
FEW_STEPS, FEW_REFINE_STEPS = 600, 150
MANY_STEPS, MANY_REFINE_STEPS = 1000, 200


class NoPreGraspError(MgdrakeError, RuntimeError):
    """No candidate pre-grasp survived sampling, the filters and the program."""


@dataclass
class ProposalConfig:
    """How many candidates to make and how.

    Attributes:
        sampler: "dfc" (annealed Langevin synthesis), "diffusion" (the trained sampler) or
            "diffusion+dfc" (the synthesis, one chain started at each diffusion sample).
        num_samples: diffusion samples drawn.
        diffusion_checkpoint: the diffusion checkpoint directory ("": the committed one).
        synthesis: DFC settings (its batch is the number of chains).
        optimize: refine every candidate with the pre-grasp program.
        max_optimized: refine at most this many candidates (the best-ranked first).
        program: the pre-grasp program's settings.
        workers: processes for the program.
        simulate_top_k: lift this many of the best candidates with the floating hand (no
            reach, unperturbed, ``lift_controller``) and rank the ones that lift first: the
            energies barely predict which grasps hold (docs/ARCHITECTURE.md); 0 skips it.
        lift_controller: the controller of those trial lifts.
        attempts: batches drawn (each with a new seed) until ``min_lifting`` candidates
            survive the program and, with ``simulate_top_k``, lift every object in their
            trials; the candidates of all attempts are ranked together.
        min_lifting: how many such candidates end the drawing of batches (1: the first
            one; more gives the arm trials that many to choose from before the round
            runs out, at the cost of a further batch only where the first yields fewer).
    """

    sampler: str = "dfc"
    num_samples: int = 64
    diffusion_checkpoint: str = ""
    synthesis: SynthesisConfig = field(default_factory=lambda: SynthesisConfig(batch_size=64))
    optimize: bool = True
    max_optimized: int = 8
    program: ProgramConfig = field(default_factory=ProgramConfig)
    workers: int = 1
    simulate_top_k: int = 8
    lift_controller: str = "model_based"
    attempts: int = 3
    min_lifting: int = 1


def ArmProposalConfig(num_objects: int, *, sampler: str = "dfc", optimize: bool = True,
                      batch_size: int = 64, steps: int | None = None,
                      refine_steps: int | None = None,
                      diffusion_checkpoint: str = "", min_lifting: int = 1) -> ProposalConfig:
    """The proposal settings of the arm pipeline (``apps/plan_and_lift.py``, its evaluation).

    Args:
        num_objects: objects in the scene; more than two get the larger DFC budget.
        sampler: "dfc", "diffusion" or "diffusion+dfc".
        optimize: refine with the pre-grasp program.
        batch_size: DFC chains.
        steps: DFC Langevin steps (None: 600 for up to two objects, 1000 for more).
        refine_steps: DFC refinement steps (None: 150 for up to two objects, 200 for more).
        diffusion_checkpoint: the diffusion checkpoint directory ("": the committed one).
        min_lifting: candidates that must lift in their trials before batches stop.
    """
    many = num_objects > 2
    return ProposalConfig(
        sampler=sampler, optimize=optimize, diffusion_checkpoint=diffusion_checkpoint,
        min_lifting=min_lifting,
        synthesis=SynthesisConfig(
            batch_size=batch_size, langevin_steps=steps or (MANY_STEPS if many else FEW_STEPS),
            refine_steps=refine_steps or (MANY_REFINE_STEPS if many else FEW_REFINE_STEPS),
            finger_direction=ARM_FINGER_DIRECTION))


def RankKey(pregrasp: PreGrasp) -> tuple[float, float, float]:
    """Sort key: best first (high Q1, low PN, high contact ratio)."""
    m = pregrasp.metrics
    return (-m.get("Q1", 0.0), m.get("PN_mm", float("inf")), -m.get("contact_ratio", 0.0))


def SampleCandidates(scene: TabletopScene, *, config: ProposalConfig, seed: int
                     ) -> list[PreGrasp]:
    """Candidates from the chosen sampler, measured exactly and ranked (no program yet)."""
    if config.sampler not in SAMPLERS:
        raise NoPreGraspError(f"unknown sampler '{config.sampler}': choose one of "
                              f"{', '.join(SAMPLERS)}")
    names = "+".join(o.name for o in scene.objects)
    if config.sampler == "dfc":
        return sorted(SynthesizePreGrasps(HandModel(), scene, seed=seed,
                                          config=config.synthesis, method="dfc",
                                          task_key="plan_and_lift:" + names), key=RankKey)
    checkpoint = config.diffusion_checkpoint or DEFAULT_CHECKPOINT_DIR
    if config.sampler == "diffusion":
        return sorted(sample(scene, config.num_samples, seed=seed, checkpoint_dir=checkpoint),
                      key=RankKey)
    sampler = WarmStartedDfcSampler(checkpoint, config=config.synthesis)
    return sorted(sampler.sample(scene, config.synthesis.batch_size, seed=seed), key=RankKey)


def RankBySimulatedLift(pregrasps: list[PreGrasp], *, controller: str = "model_based"
                        ) -> list[PreGrasp]:
    """Lifts each pre-grasp once with the floating hand and ranks them by the outcome.

    Each gets ``metrics["trial_lift_success"]`` (1 or 0) and ``metrics["trial_lift_min_m"]``
    (its lowest object's rise); those that lift every object come first, then the highest
    lowest rise, then ``RankKey``.
    """
    for pregrasp in pregrasps:
        result = RunLiftEpisode(EpisodeTask(
            pregrasp=pregrasp, controller=LiftControllerConfig(controller=controller),
            perturbation=Perturbation.Identity(len(pregrasp.scene.objects))))
        pregrasp.metrics["trial_lift_success"] = float(result.success)
        pregrasp.metrics["trial_lift_min_m"] = result.min_height_m
    return sorted(pregrasps, key=lambda g: (-g.metrics["trial_lift_success"],
                                            -g.metrics["trial_lift_min_m"], RankKey(g)))


def _ProposeOnce(scene: TabletopScene, config: ProposalConfig, seed: int, progress
                 ) -> tuple[list[PreGrasp], dict]:
    """One batch: sample, refine, and trial-lift the best; returns (candidates, timings)."""
    torch.manual_seed(seed)
    start = time.perf_counter()
    candidates = SampleCandidates(scene, config=config, seed=seed)
    sampled = time.perf_counter()
    progress(f"{config.sampler}: {len(candidates)} candidate pre-grasps in "
             f"{sampled - start:.1f} s")
    info = {"sample": sampled - start, "optimize": 0.0, "simulate_rank": 0.0,
            "candidates": len(candidates), "optimized": 0, "solved": 0}
    if config.optimize and candidates:
        chosen = candidates[:config.max_optimized]
        results = OptimizePreGrasps(chosen, config=config.program, workers=config.workers)
        candidates = sorted([r.pregrasp for r in results if r.success], key=RankKey)
        info.update(optimize=time.perf_counter() - sampled, optimized=len(chosen),
                    solved=len(candidates))
        progress(f"program: {len(candidates)} of {len(chosen)} solved in "
                 f"{info['optimize']:.1f} s")
    if config.simulate_top_k > 0 and candidates:
        start = time.perf_counter()
        candidates = RankBySimulatedLift(candidates[:config.simulate_top_k],
                                         controller=config.lift_controller)
        info["simulate_rank"] = time.perf_counter() - start
        lifted = sum(c.metrics.get("trial_lift_success", 0.0) > 0 for c in candidates)
        progress(f"trial lifts: {lifted} of {len(candidates)} candidates lift every object "
                 f"({info['simulate_rank']:.1f} s)")
    return candidates, info


def _Lifts(pregrasp: PreGrasp, config: ProposalConfig) -> bool:
    return config.simulate_top_k <= 0 or pregrasp.metrics.get("trial_lift_success", 0.0) > 0


def ProposePreGrasps(scene: TabletopScene, *, config: ProposalConfig = ProposalConfig(),
                     seed: int = 0, progress=print) -> tuple[list[PreGrasp], dict]:
    """Samples, refines and ranks pre-grasps for a scene.

    A batch that leaves fewer than ``config.min_lifting`` candidates that survive the
    program and lift every object in their trial lifts is followed by another with a new
    seed, up to ``config.attempts`` batches.

    Args:
        scene: the objects on the table.
        config: sampler, program and budgets.
        seed: the random seed (the same seed gives the same candidates on this machine).
        progress: called with one line of text per stage.

    Returns:
        (ranked pre-grasps, {"sample": s, "optimize": s, "simulate_rank": s, "candidates": n,
        "optimized": n, "solved": n, "attempts": n}), times and counts summed over attempts.

    Raises:
        NoPreGraspError: nothing survived.
    """
    candidates: list[PreGrasp] = []
    info: dict = {}
    lifting = 0  # candidates so far that survive the program and lift in their trial
    for attempt in range(max(1, config.attempts)):
        if attempt:
            progress(f"attempt {attempt + 1} of {config.attempts}: {lifting} of the "
                     f"{config.min_lifting} candidates needed lift every object; sampling "
                     f"another batch")
        found, more = _ProposeOnce(scene, config, seed + 7919 * attempt, progress)
        info = {k: info.get(k, 0) + v for k, v in more.items()}
        info["attempts"] = attempt + 1
        candidates += found
        lifting += sum(_Lifts(c, config) for c in found)
        if lifting >= config.min_lifting:
            break
    if not candidates:
        raise NoPreGraspError(
            f"no feasible pre-grasp for {[o.name for o in scene.objects]} (sampler "
            f"{config.sampler}, seed {seed}, {info['attempts']} batches): try another --seed, "
            f"more synthesis steps or a closer placement")
    if config.simulate_top_k > 0:
        candidates.sort(key=lambda g: (-g.metrics["trial_lift_success"],
                                       -g.metrics["trial_lift_min_m"], RankKey(g)))
    else:
        candidates.sort(key=RankKey)
    return candidates, info
