#!/usr/bin/env python3
"""Benchmark: can a network choose the constant correction for a pre-grasp it has not seen?

    .venv/bin/python benchmarks/predict_correction.py --num 500 --out OUT \
        --unseen-oracle B/oracle.json

``constant_residual_oracle.py`` shows that for almost every pre-grasp some constant finger
correction on the model-based controller lifts both objects. This asks whether that choice
can be learnt. Three stages, each skipped when its output exists in ``OUT`` (so a stopped run
resumes):

1. labels: ``--num`` Grasp'Em pairs (drawn with ``--seed``) lifted once with each of the
   oracle's 13 candidates, at friction 0.7, nominal mass, objects not moved
   (``OUT/labels/NAME.json``: one success per pre-grasp);
2. observations: each pre-grasp's first Table I observation (t = 0), and those of the
   ``--unseen`` pre-grasps (``OUT/obs0_*.npy``);
3. fit: an MLP from that observation to each candidate's success (binary cross-entropy),
   choosing the most likely candidate unless it beats no correction by less than a margin;
   scored by 5-fold cross-validation on the labels and, with ``--unseen-oracle`` (an
   ``oracle.json`` of ``constant_residual_oracle.py`` on the ``--unseen`` pre-grasps with the
   same candidates), on the unseen pre-grasps' episodes there.

Prints one JSON object (also ``OUT/predict.json``).
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

# The sibling script (run from the repository root: benchmarks/ is on sys.path).
from constant_residual_oracle import Candidates, CandidateSuccesses

from mgdrake.dataset.sources import LoadPreGraspsFrom
from mgdrake.evaluation.lift import EvaluationConfig
from mgdrake.learning.ppo import PpoTrainConfig, RolloutConfig
from mgdrake.learning.rollout import RolloutWorker
from mgdrake.lifting.controller_config import TEACHER
from mgdrake.lifting.perturbation import PerturbationConfig
from mgdrake.lifting.policy import PolicyConfig
from mgdrake.torch_threads import UseTorchThreads

MODELS = ((64, 1e-2), (32, 1e-1), (128, 1e-3))  # (hidden width, weight decay)
MARGINS = (0.0, 0.1, 0.2)


def Label(pregrasps: list, out: Path, *, workers: int) -> np.ndarray:
    """(candidates, pre-grasps) successes, evaluated (or read) per candidate."""
    base = EvaluationConfig(trials=1, seed=0, workers=workers, perturbation=PerturbationConfig(
        position_noise_m=0.0, friction_range=[0.7, 0.7], mass_scale_range=[1.0, 1.0]))
    rows = []
    for name, action in Candidates(10, 0).items():
        path = out / "labels" / f"{name}.json"
        if not path.exists():
            success = CandidateSuccesses(pregrasps, action, base,
                                         out / "labels" / "checkpoints" / name)[TEACHER]
            path.write_text(json.dumps(success.tolist()))
        rows.append(json.loads(path.read_text()))
    return np.array(rows, bool)


def FirstObservations(pregrasps: list, path: Path) -> np.ndarray:
    """Each pre-grasp's Table I observation at t = 0 (read from ``path`` when saved)."""
    if not path.exists():
        config = PpoTrainConfig(
            policy=PolicyConfig(variant="teacher", num_objects=2, residual=True),
            rollout=RolloutConfig(episode_s=0.04), num_workers=1)
        worker = RolloutWorker(config, seed=0, pregrasps=pregrasps[:1])
        np.save(path, np.stack([worker.Episode(p, seed=None).observations[0]
                                for p in pregrasps]))
    return np.load(path)


def Fit(X: np.ndarray, Y: np.ndarray, *, hidden: int, weight_decay: float, seed: int = 0,
        epochs: int = 400):
    """An MLP predicting each candidate's success; returns observations -> probabilities."""
    torch.manual_seed(seed)
    mean, std = X.mean(0), X.std(0) + 1e-6
    net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], hidden), torch.nn.Tanh(),
                              torch.nn.Linear(hidden, Y.shape[1]))
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=weight_decay)
    x = torch.as_tensor((X - mean) / std, dtype=torch.float32)
    y = torch.as_tensor(Y, dtype=torch.float32)
    for _ in range(epochs):
        optimizer.zero_grad()
        torch.nn.functional.binary_cross_entropy_with_logits(net(x), y).backward()
        optimizer.step()
    return lambda Z: torch.sigmoid(net(torch.as_tensor((Z - mean) / std,
                                                       dtype=torch.float32))).detach().numpy()


def Choose(p: np.ndarray, margin: float) -> np.ndarray:
    """The most likely candidate, or 0 (no correction) unless it is ``margin`` more likely."""
    best = p.argmax(1)
    return np.where(p[np.arange(len(p)), best] - p[:, 0] > margin, best, 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/graspem"))
    parser.add_argument("--num", type=int, default=500)
    parser.add_argument("--unseen", type=Path,
                        default=Path("benchmarks/data/synpl_unseen_pregrasps"))
    parser.add_argument("--unseen-oracle", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    UseTorchThreads()
    (args.out / "labels").mkdir(parents=True, exist_ok=True)
    pairs = [p for p in LoadPreGraspsFrom(args.data) if len(p.scene.objects) == 2]
    index = np.random.default_rng(args.seed).choice(len(pairs), args.num, replace=False)
    train = [pairs[i] for i in index]
    S = Label(train, args.out, workers=args.workers)
    X = FirstObservations(train, args.out / "obs0_train.npy")
    names = list(Candidates(10, 0))
    out = {"num": args.num, "seed": args.seed,
           "train": {"no_correction": float(S[0].mean()),
                     "best_single": float(S.mean(1).max()),
                     "best_single_name": names[int(S.mean(1).argmax())],
                     "oracle": float(S.max(0).mean())}, "models": []}
    unseen = None
    if args.unseen_oracle:
        episodes = json.loads(args.unseen_oracle.read_text())["episode_successes"]
        unseen = np.array([episodes[n] for n in names], bool)
        Xu = FirstObservations(LoadPreGraspsFrom(args.unseen), args.out / "obs0_unseen.npy")
        out["unseen"] = {"no_correction": float(unseen[0].mean()),
                         "oracle": float(unseen.max(0).mean())}
    folds = np.array_split(np.random.default_rng(args.seed).permutation(S.shape[1]), 5)
    for hidden, weight_decay in MODELS:
        for margin in MARGINS:
            scores = []
            for fold in folds:
                rest = np.setdiff1d(np.arange(S.shape[1]), fold)
                p = Fit(X[rest], S[:, rest].T, hidden=hidden, weight_decay=weight_decay)(X[fold])
                scores.append(S[Choose(p, margin), fold])
            row = {"hidden": hidden, "weight_decay": weight_decay, "margin": margin,
                   "cross_validated": float(np.concatenate(scores).mean())}
            if unseen is not None:
                choice = Choose(Fit(X, S.T, hidden=hidden, weight_decay=weight_decay)(Xu), margin)
                row["unseen"] = float(unseen[choice, np.arange(unseen.shape[1])].mean())
                row["unseen_corrected"] = int((choice != 0).sum())
            out["models"].append(row)
    (args.out / "predict.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
