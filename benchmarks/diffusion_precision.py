#!/usr/bin/env python3
"""How precisely does the diffusion sampler denoise? Partial denoising of Grasp'Em records.

The sampler's hands penetrate the objects by about 15 mm even on the placements it was
trained on. This separates the causes: for records of training pairs, each with its own
conditioning (its objects, in its own canonical frame), it measures the exact PN of

- the records themselves and their encode -> decode round trip (the keypoint IK);
- partial denoising: the record noised to respaced step k - 1 of the sampling schedule, then
  the model's last k reverse steps (``ddpm.Sample(start=...)``), for several k; k equal to
  the number of sampling steps is full sampling (the start is then almost pure noise);

and the mean keypoint distance [mm] from the record after each. Prints JSON; with ``--out``
also writes it and a plot of PN against k.

    MGDRAKE_TORCH_THREADS=1 .venv/bin/python benchmarks/diffusion_precision.py --checkpoint checkpoints/diffusion --num-batches 6 --seed 0
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from mgdrake.dataset.store import ReadDataset
from mgdrake.diffusion.canonical import Canonicalise, PoseMatrices
from mgdrake.diffusion.data import BuildExamples, MakeBatch
from mgdrake.diffusion.ddpm import Sample
from mgdrake.diffusion.pointcloud import ObjectPointBank
from mgdrake.diffusion.sampler import DiffusionSampler
from mgdrake.diffusion.splits import IsTrainingCombination
from mgdrake.grasp.metrics import GraspMetrics
from mgdrake.grasp.pregrasp import PreGraspsFromBatch
from mgdrake.hand.hand_model import HandModel
from mgdrake.torch_threads import UseTorchThreads


def _PenetrationMm(hand, batch, X_WC, decoded) -> np.ndarray:
    """Exact PN [mm] of decoded canonical-frame hands on ``batch``'s scene."""
    X_CH = np.tile(np.eye(4), (len(decoded.q), 1, 1))
    X_CH[:, :3, :3], X_CH[:, :3, 3] = decoded.R_CH.numpy(), decoded.p_CH.numpy()
    X_WH = X_WC @ X_CH
    scene = PreGraspsFromBatch(batch, hand.link_names)[0].scene
    # PN does not use contacts; one dummy point per object keeps GraspMetrics' shapes.
    points = np.broadcast_to(X_WH[:, None, None, :3, 3], (len(X_WH), batch.num_objects, 1, 3))
    m = GraspMetrics(hand, X_WH[:, :3, :3], X_WH[:, :3, 3], decoded.q.numpy(), points,
                     scene.Specs(), [o.X_WO for o in scene.objects], paper_q1=False)
    return np.asarray(m["PN_mm"])


def Measure(sampler: DiffusionSampler, batches, *, starts: list[int], seed: int) -> dict:
    """Mean PN and keypoint error per start step over ``batches`` (see the module docstring)."""
    config, model, schedule = sampler.config, sampler.model, sampler.schedule
    representation, hand = sampler.representation, HandModel(dtype=torch.float64)
    bank = ObjectPointBank(bank_size=config.point_bank_size, seed=config.point_cloud_seed)
    axis = np.asarray(config.palm_direction_axis_H, dtype=np.float64)
    O = config.denoiser.max_objects
    pn = {"data": [], "round_trip": [], **{f"from_{k}": [] for k in starts}}
    keypoint_mm = {f"from_{k}": [] for k in starts}
    generator = torch.Generator().manual_seed(seed)
    for b in batches:
        examples = BuildExamples([b], config=config, representation=representation, bank=bank)
        X_WO = np.tile(np.eye(4), (len(b), O, 1, 1))
        X_WO[:, :b.num_objects] = PoseMatrices(b.X_WO)
        mask = np.zeros((len(b), O), bool)
        mask[:, :b.num_objects] = True
        X_WC, _, _ = Canonicalise(PoseMatrices(b.X_WH), X_WO, axis, mask)
        batch = MakeBatch(examples, torch.arange(len(b)), generator=generator,
                          shuffle_slots=False, surface=config.denoiser.surface_features)
        x0 = batch.x0
        pn["data"].append(np.asarray(b.metrics["PN_mm"]))
        pn["round_trip"].append(_PenetrationMm(hand, b, X_WC, representation.Decode(x0)))
        with torch.no_grad():
            condition = model.EncodeObjects(batch.points, batch.mask, batch.groups,
                                            batch.surface)
            z0 = model.normaliser.Normalise(x0)
            for k in starts:
                noise = torch.randn(z0.shape, generator=generator)
                z_k = schedule.AddNoise(z0, torch.full((len(b),), k - 1), noise)
                z = Sample(lambda x, t: model(x, t, condition), schedule, z0.shape,
                           generator, start=(k, z_k))
                x = model.normaliser.Denormalise(z)
                pn[f"from_{k}"].append(_PenetrationMm(hand, b, X_WC, representation.Decode(x)))
                if config.representation == "keypoints":
                    distance = (x - x0).reshape(len(b), -1, 3).norm(dim=-1).mean(dim=1)
                    keypoint_mm[f"from_{k}"].append(1000 * distance.numpy())
    mean = lambda d: {k: float(np.concatenate(v).mean()) for k, v in d.items() if v}
    return {"PN_mm": mean(pn), "keypoint_error_mm": mean(keypoint_mm),
            "num_grasps": int(sum(len(v) for v in pn["data"])),
            "noise_std_at_start": {f"from_{k}": float(
                (1 - schedule.alpha_bars[k - 1]).sqrt()) for k in starts}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=Path("checkpoints/diffusion"))
    parser.add_argument("--data", type=Path, default=Path("data/graspem"))
    parser.add_argument("--num-batches", type=int, default=6,
                        help="Grasp'Em pair shards drawn (training pairs only)")
    parser.add_argument("--grasps-per-batch", type=int, default=16)
    parser.add_argument("--starts", default="1,5,15,30,50",
                        help="comma-separated k: reverse steps run from the noised record")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="write precision.json and precision.png here")
    args = parser.parse_args(argv)
    UseTorchThreads()
    sampler = DiffusionSampler(args.checkpoint)
    starts = sorted({int(k) for k in args.starts.split(",")})
    starts = [k for k in starts if 1 <= k <= sampler.schedule.num_steps]
    pairs = [b for b in ReadDataset(args.data) if b.num_objects == 2
             and IsTrainingCombination(tuple(b.object_names))]
    if not pairs:
        print(f"diffusion_precision: no training-pair shards in {args.data}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    chosen = [pairs[i].Select(np.arange(min(args.grasps_per_batch, len(pairs[i]))))
              for i in rng.choice(len(pairs), min(args.num_batches, len(pairs)), replace=False)]
    report = {"checkpoint": str(args.checkpoint), "seed": args.seed,
              "combinations": ["+".join(b.object_names) for b in chosen],
              "sampling_steps": sampler.schedule.num_steps,
              **Measure(sampler, chosen, starts=starts, seed=args.seed)}
    print(json.dumps(report, indent=1))
    if args.out:
        # deferred: matplotlib only when a figure is written
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "precision.json").write_text(json.dumps(report, indent=1))
        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.plot(starts, [report["PN_mm"][f"from_{k}"] for k in starts], "o-", label="denoised")
        ax.axhline(report["PN_mm"]["data"], color="gray", ls="--", label="Grasp'Em records")
        ax.set_xlabel(f"reverse steps run (of {sampler.schedule.num_steps})")
        ax.set_ylabel("PN [mm]")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out / "precision.png", dpi=120)
    return 0


if __name__ == "__main__":
    sys.exit(main())
