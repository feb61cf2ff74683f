#!/usr/bin/env python3
"""Benchmark: how much could a residual on the model-based controller gain at most?

    .venv/bin/python benchmarks/constant_residual_oracle.py \
        --pregrasps benchmarks/data/synpl_unseen_pregrasps --friction 0.7,0.7 --out OUT

Each candidate is a constant residual finger action, held for the whole episode on top of
the model-based ``LiftController`` (a residual teacher checkpoint whose network ignores its
observation: last layer zero, bias = the action): zero (the controller itself), every
finger's flexion joints closed by the full and by half the residual range, and
``--num-random`` actions drawn uniformly from [-1, 1]^18 (seeded); with ``--family base``,
zero and constant base rotations instead (``Candidates``). Every candidate lifts
every pre-grasp under the same perturbations. The oracle picks, per episode, the best
candidate after the fact: an upper bound of what choosing one constant correction per
pre-grasp could reach, not a controller (a policy must infer the correction from what it
observes). Prints one JSON object (``OUT/oracle.json`` adds every episode's outcome): each
candidate's success rate, the model-based controller's on the same episodes, the oracle's
rate and how many episodes no candidate lifts. ``--select-from A/oracle.json`` also scores
a choice made on another run: per pre-grasp, the first candidate (in the order above, zero
first) that lifted its first trial in run A, applied to this run's episodes
(``selected_success_rate``): does a correction chosen under one perturbation still work
under another?
"""

import argparse
import json
import tempfile
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from pydrake.all import MultibodyPlant

from mgdrake.dataset.sources import LoadPreGraspsFrom
from mgdrake.evaluation.lift import Evaluate, EvaluationConfig
from mgdrake.lifting.contacts import HandActuation
from mgdrake.lifting.controller_config import TEACHER
from mgdrake.lifting.perturbation import PerturbationConfig
from mgdrake.lifting.policy import (
    ACTION_SIZE,
    LiftPolicy,
    PolicyConfig,
    SavePolicyCheckpoint,
)
from mgdrake.robot import WRIST_JOINTS, AddRobot
from mgdrake.torch_threads import UseTorchThreads

FLEXION = ("J1", "J2", "J3")  # the Shadow Hand's finger flexion joints (not the thumb's)


def FingerJointNames() -> list[str]:
    """The 18 actuated finger joints, in the policy's action order."""
    plant = MultibodyPlant(0.001)
    AddRobot(plant, hand="floating")
    plant.Finalize()
    return [n for n in HandActuation(plant).joint_names if n not in WRIST_JOINTS]


BASE_ROTATIONS = ("yaw", "pitch", "roll")  # the base's revolute joints, actions 21-23
BASE_RATES = (0.3, 0.6)  # of the policy's base angular speed (0.5 rad/s by default)


def Candidates(num_random: int, seed: int, family: str = "fingers") -> dict[str, np.ndarray]:
    """Name -> constant 24-D action (18 finger residuals, then 6 base rates).

    Args:
        num_random: random finger candidates ("fingers" only).
        seed: their seed.
        family: "fingers": zero, flex, flex_half and the random finger corrections, base
            rates zero; "base": zero and each base rotation turning at each of
            ``BASE_RATES`` either way for the whole episode, fingers uncorrected.
    """
    if family == "base":
        base = {"zero": np.zeros(ACTION_SIZE)}
        for k, axis in enumerate(BASE_ROTATIONS):
            for rate in BASE_RATES:
                for sign, label in ((1.0, "+"), (-1.0, "-")):
                    action = np.zeros(ACTION_SIZE)
                    action[ACTION_SIZE - 3 + k] = sign * rate
                    base[f"{axis}{label}{rate}"] = action
        return base
    names = FingerJointNames()
    flex = np.array([float(n[-2:] in FLEXION and not n.startswith("TH")) for n in names])
    rng = np.random.default_rng(seed)
    fingers = {"zero": np.zeros(len(names)), "flex": flex, "flex_half": 0.5 * flex,
               **{f"random_{i}": rng.uniform(-1.0, 1.0, len(names)) for i in range(num_random)}}
    return {k: np.concatenate([v, np.zeros(ACTION_SIZE - len(v))]) for k, v in fingers.items()}


def SaveConstantPolicy(directory: Path, action: np.ndarray, num_objects: int) -> None:
    """A residual teacher checkpoint whose mean action is always ``action``."""
    policy = LiftPolicy(PolicyConfig(variant="teacher", num_objects=num_objects, residual=True))
    with torch.no_grad():
        policy.actor[-1].weight.zero_()
        policy.actor[-1].bias.copy_(torch.as_tensor(action, dtype=torch.float32))
    SavePolicyCheckpoint(directory, policy=policy)


def CandidateSuccesses(pregrasps: list, action: np.ndarray, config: EvaluationConfig,
                       directory: Path, *, with_model_based: bool = False
                       ) -> dict[str, np.ndarray]:
    """Episode successes of one constant candidate (key ``TEACHER``), saved in ``directory``.

    Args:
        pregrasps: the pre-grasps to lift.
        action: the candidate's constant 24-D action.
        config: the evaluation (trials, seed, perturbations, workers).
        directory: where the candidate's checkpoint is written.
        with_model_based: also run the model-based controller (key "model_based") on the
            same episodes.
    """
    SaveConstantPolicy(directory, action, len(pregrasps[0].scene.objects))
    controllers = ["model_based", TEACHER] if with_model_based else [TEACHER]
    report = Evaluate(pregrasps, replace(config, controllers=controllers,
                                         teacher_checkpoint=str(directory)))
    return {label: np.array([e["success"] for e in report["episodes_detail"]
                             if e["controller"] == label], bool) for label in controllers}


def SelectedRate(chosen_on: dict, successes: dict, *, trials: int) -> float:
    """This run's success rate when each pre-grasp uses the candidate picked on another run.

    Args:
        chosen_on: the other run's ``episode_successes`` (its first trial per pre-grasp
            decides: episodes are ordered pre-grasp by pre-grasp, trial by trial).
        successes: this run's per-candidate episode successes.
        trials: this run's trials per pre-grasp.
    """
    names = [k for k in successes if k != "model_based"]
    other = np.array([chosen_on[k] for k in names], bool)
    other_trials = other.shape[1] // (len(successes[names[0]]) // trials)
    first = other[:, ::other_trials]  # (candidates, pre-grasps)
    pick = np.where(first.any(axis=0), first.argmax(axis=0), 0)
    mine = np.stack([successes[k] for k in names]).reshape(len(names), -1, trials)
    return float(mine[pick, np.arange(mine.shape[1])].mean())


def Range(text: str) -> list[float]:
    low, high = (float(x) for x in text.split(","))
    return [low, high]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pregrasps", type=Path, required=True)
    parser.add_argument("--friction", type=Range, default=[0.7, 1.2])
    parser.add_argument("--mass-scale", type=Range, default=[1.0, 1.0])
    parser.add_argument("--pose-noise-mm", type=float, default=0.0)
    parser.add_argument("--num-objects", type=int, default=2,
                        help="use the pre-grasps with this many objects (the candidates' "
                             "teacher is built for one object count)")
    parser.add_argument("--trials", type=int, default=1)
    parser.add_argument("--num-random", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="seed of the perturbations")
    parser.add_argument("--candidate-seed", type=int, default=0,
                        help="seed of the random candidates (keep it to compare runs)")
    parser.add_argument("--family", choices=("fingers", "base"), default="fingers",
                        help="the candidates: finger corrections or base rotations")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--select-from", type=Path,
                        help="an oracle.json of another run (same pre-grasps and candidates)")
    args = parser.parse_args()
    UseTorchThreads()
    pregrasps = [p for p in LoadPreGraspsFrom(args.pregrasps)
                 if len(p.scene.objects) == args.num_objects]
    if not pregrasps:
        raise SystemExit(f"no pre-grasp with {args.num_objects} objects in {args.pregrasps}")
    perturbation = PerturbationConfig(position_noise_m=args.pose_noise_mm / 1000.0,
                                      friction_range=args.friction,
                                      mass_scale_range=args.mass_scale)
    base = EvaluationConfig(trials=args.trials, seed=args.seed, perturbation=perturbation,
                            workers=args.workers)
    successes = {}
    with tempfile.TemporaryDirectory() as tmp:
        candidates = Candidates(args.num_random, args.candidate_seed, args.family)
        for k, (name, action) in enumerate(candidates.items()):
            result = CandidateSuccesses(pregrasps, action, base, Path(tmp) / name,
                                        with_model_based=k == 0)
            if k == 0:
                successes["model_based"] = result["model_based"]
            successes[name] = result[TEACHER]
            print(json.dumps({name: float(successes[name].mean())}), flush=True)
    rates = {k: float(v.mean()) for k, v in successes.items()}
    candidates = np.stack([v for k, v in successes.items() if k != "model_based"])
    out = {"pregrasps": len(pregrasps), "trials": args.trials, "seed": args.seed,
           "candidate_seed": args.candidate_seed, "family": args.family,
           "perturbation": asdict(perturbation), "success_rate": rates,
           "oracle_success_rate": float(candidates.any(axis=0).mean()),
           "episodes_no_candidate_lifts": int((~candidates.any(axis=0)).sum()),
           "episodes": int(candidates.shape[1]),
           "episode_successes": {k: v.tolist() for k, v in successes.items()}}
    if args.select_from:
        out["selected_success_rate"] = SelectedRate(
            json.loads(args.select_from.read_text())["episode_successes"], successes,
            trials=args.trials)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "oracle.json").write_text(json.dumps(out, indent=1))
    print(json.dumps({k: v for k, v in out.items() if k != "episode_successes"}))


if __name__ == "__main__":
    main()
