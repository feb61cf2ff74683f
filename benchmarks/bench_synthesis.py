#!/usr/bin/env python3
"""Benchmark: DFC synthesis throughput and quality on this machine.

    .venv/bin/python benchmarks/bench_synthesis.py --pairs duck+cube,mouse+pear --seed 0

For each object pair it samples a placement, runs one synthesis batch with the default
configuration, and measures the accepted grasps exactly (Q1, PN, Div). It prints one JSON
object (accepted grasps per wall second and per CPU second, and the quality figures) and
writes a histogram plot next to ``--plot`` and, with ``--report``, the same JSON with its
provenance (``mgdrake.provenance.Stamped``). With ``--warm-start`` every chain starts from a
diffusion sample (the ``diffusion+dfc`` sampler, ``mgdrake.diffusion.warm_start``; the
sampling is timed with the synthesis, the checkpoint load is not). ``release`` sets the
run beside the released code's throughput measured on the same CPU model
(``benchmarks/data/release_timing.json``), or says it was not measured there.
``machine_probe`` times what the DFC step is bound by on this machine (``MachineProbe``): the
step is about 3000 small tensor ops whose cost does not depend on the batch (RESULTS,
"Profile of one synthesis step"), so a machine's per-op dispatch time, not its arithmetic
throughput, sets our speed; the probe records both, so that throughputs measured on two
machines can be set beside their probes.
"""

import argparse
import json
import platform
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from mgdrake.diffusion.sampler import DiffusionSampler  # noqa: E402
from mgdrake.diffusion.warm_start import InitialGraspsOf  # noqa: E402
from mgdrake.grasp.energy import (
    ContactPoints,  # noqa: E402
    GraspObjects,  # noqa: E402
)
from mgdrake.grasp.metrics import DiversityDeg, GraspMetrics  # noqa: E402
from mgdrake.grasp.synthesis import SynthesisConfig, Synthesize  # noqa: E402
from mgdrake.hand.hand_model import HandModel  # noqa: E402
from mgdrake.provenance import RunProvenance, Stamped  # noqa: E402
from mgdrake.scene import SampleTabletopScene  # noqa: E402


RELEASE_TIMING = Path(__file__).with_name("data") / "release_timing.json"


def MachineProbe(*, ops: int = 20_000, repeats: int = 5) -> dict:
    """The per-op cost of small tensor work and the arithmetic throughput of this machine.

    Returns:
        {"small_op_us": median microseconds of one elementwise multiply of two (64, 3)
        tensors, no autograd; "small_op_autograd_us": the same with autograd recording it
        and its backward, per op; "matmul_gflops": one 512 x 512 float32 matrix product's
        rate; "torch_threads"}: medians over ``repeats`` timed runs.
    """
    a, b = torch.rand(64, 3), torch.rand(64, 3)

    def Timed(function, count: int) -> float:
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            function(count)
            times.append((time.perf_counter() - start) / count)
        return float(np.median(times))

    def Plain(count: int) -> None:
        with torch.no_grad():
            for _ in range(count):
                torch.mul(a, b)

    def Recorded(count: int) -> None:
        x = a.clone().requires_grad_(True)
        y = x
        for _ in range(count):
            y = y * b
        y.sum().backward()

    m = torch.rand(512, 512)

    def Matmul(count: int) -> None:
        for _ in range(count):
            torch.mm(m, m)

    return {"small_op_us": 1e6 * Timed(Plain, ops),
            "small_op_autograd_us": 1e6 * Timed(Recorded, ops // 10),
            "matmul_gflops": 2 * 512 ** 3 / Timed(Matmul, 50) / 1e9,
            "torch_threads": torch.get_num_threads()}


def ReleaseComparison(cpu_model: str, accepted_per_s: float) -> dict:
    """This run beside the released code's best measured throughput on the same CPU model
    (``benchmarks/data/release_timing.json``: its full schedule, one process on both cores),
    or a note that the release was not timed on this model.

    The ratio is this one process's accepted grasps per wall second over the release's; two
    processes of this benchmark, one a core, make the machine's figure.
    """
    measured = [m for m in json.loads(RELEASE_TIMING.read_text())["measurements"]
                if m["cpu_model"].split(" (")[0] == cpu_model]
    if not measured:
        return {"cpu_model": cpu_model,
                "note": "the released code was not timed on this CPU model"}
    best = max(measured, key=lambda m: m["accepted_per_s_full_schedule"])
    release = best["accepted_per_s_full_schedule"]
    return {"cpu_model": cpu_model, "release_accepted_per_s": release,
            "release_batch": best["batch"], "release_date": best["date"],
            "ratio_per_process": accepted_per_s / release}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", default="duck+cube,mouse+pear,bulb+knob")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch-size", type=int, default=SynthesisConfig.batch_size)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--plot", default="benchmarks/bench_synthesis.png")
    parser.add_argument("--warm-start", action="store_true",
                        help="start the chains from diffusion samples (--checkpoint)")
    parser.add_argument("--checkpoint", default="checkpoints/diffusion")
    parser.add_argument("--surface-points", type=int, default=None,
                        help="object surface points of the box penetration (GraspObjects)")
    parser.add_argument("--report", type=Path, default=None,
                        help="also write the JSON here, with its provenance")
    args = parser.parse_args()
    started = RunProvenance()
    torch.set_num_threads(args.threads)
    hand = HandModel()
    config = SynthesisConfig(batch_size=args.batch_size)
    diffusion = None
    if args.warm_start:
        diffusion = DiffusionSampler(args.checkpoint)
    rows, q1, q1_paper, q1_ddg, pn, joints = [], [], [], [], [], []
    wall = cpu = accepted = raw = 0.0
    for pair in args.pairs.split(","):
        names = pair.split("+")
        scene = SampleTabletopScene(names, seed=args.seed)
        specs, X_WO = scene.Specs(), [o.X_WO for o in scene.objects]
        objects = GraspObjects(specs, X_WO, **({} if args.surface_points is None else
                                               {"surface_points": args.surface_points}))
        t0, c0 = time.perf_counter(), time.process_time()
        initial = (None if diffusion is None else InitialGraspsOf(
            diffusion.sample(scene, args.batch_size, seed=args.seed)))
        result = Synthesize(hand, objects, seed=args.seed, config=config, initial=initial)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        keep = result.accepted
        n = int(keep.sum())
        if n:
            R_WL, p_WL = hand.LinkPoses(result.R_WH[keep], result.p_WH[keep], result.q[keep])
            x = ContactPoints(hand, R_WL, p_WL, result.contact_index[keep])
            m = GraspMetrics(hand, result.R_WH[keep], result.p_WH[keep], result.q[keep],
                             x.detach().double().numpy(), specs, X_WO)
            q1.append(m["Q1"])
            q1_paper.append(m["Q1_paper"])
            q1_ddg.append(m["Q1_ddg"])
            pn.append(m["PN_mm"])
            joints.append(result.q[keep].numpy())
        rows.append({"pair": pair, "accepted": n, "raw": len(keep), "seconds": round(dt, 1),
                     "cpu_seconds": round(dc, 1)})
        wall, cpu, accepted, raw = wall + dt, cpu + dc, accepted + n, raw + len(keep)
    q1 = np.concatenate(q1) if q1 else np.zeros(0)
    q1_paper = np.concatenate(q1_paper) if q1_paper else np.zeros(0)
    q1_ddg = np.concatenate(q1_ddg) if q1_ddg else np.zeros(0)
    pn = np.concatenate(pn) if pn else np.zeros(0)
    out = {
        "machine": f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} torch threads",
        "config": {"batch_size": config.batch_size, "langevin_steps": config.langevin_steps,
                   "refine_steps": config.refine_steps,
                   "warm_start": args.checkpoint if args.warm_start else None,
                   "surface_points": args.surface_points},
        "per_pair": rows,
        "accepted": int(accepted), "raw": int(raw), "accept_rate": accepted / raw,
        "accepted_per_wall_second": accepted / wall, "accepted_per_cpu_second": accepted / cpu,
        "Q1_mean": float(q1.mean()) if len(q1) else None,
        "Q1_paper_mean": float(q1_paper.mean()) if len(q1_paper) else None,
        "Q1_ddg_mean": float(q1_ddg.mean()) if len(q1_ddg) else None,
        "PN_mm_mean": float(pn.mean()) if len(pn) else None,
        "PN_mm_max": float(pn.max()) if len(pn) else None,
        "PN_mm_fraction_below_1": float((pn <= 1.0).mean()) if len(pn) else None,
        "div_deg": DiversityDeg(np.concatenate(joints)) if joints else None,
    }
    out["release"] = ReleaseComparison(started["machine"]["cpu"], accepted / wall)
    out["machine_probe"] = MachineProbe()
    print(json.dumps(out, indent=1))
    if args.report is not None:
        args.report.write_text(json.dumps(Stamped(out, started=started, checkpoints=[
            args.checkpoint if args.warm_start else None]), indent=1) + "\n")
    fig, axes = plt.subplots(1, 2, figsize=(8, 3))
    axes[0].hist(q1, bins=30)
    axes[0].set_xlabel("Q1 (friction 0.5)")
    axes[1].hist(pn, bins=30)
    axes[1].set_xlabel("PN [mm]")
    fig.suptitle(f"{accepted:.0f} accepted grasps, {args.pairs}")
    fig.tight_layout()
    fig.savefig(args.plot, dpi=100)


if __name__ == "__main__":
    main()
