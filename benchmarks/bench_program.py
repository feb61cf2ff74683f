#!/usr/bin/env python3
"""Benchmark: the pre-grasp program on DFC outputs, before and after.

    .venv/bin/python benchmarks/bench_program.py --dataset DIR --pairs duck+cube,mouse+pear,bulb+knob

It reads the accepted DFC grasps of each object pair from a Grasp'Em dataset (for example
one written by ``apps/synthesize.py``; ``--per-pair`` caps how many), runs
``program.OptimizePreGrasps`` on each and prints one JSON object: per pair and overall, the
solved fraction, PN (exact, mm) before and after with the fraction of solved grasps at or
below 0.5 mm, Q1 and contact ratio before and after, and the seconds per grasp (program
setup and solve; the per-scene plant and SDF grids are built once and reported apart),
with ``provenance`` (commit, dirty flag, date, machine and its load at the start).
"""

import argparse
import json
import os
import platform
import time

import numpy as np
import torch

from mgdrake.dataset.store import ReadDataset
from mgdrake.grasp.pregrasp import PreGraspsFromBatch
from mgdrake.grasp.program import PreGraspProgram, ProgramConfig
from mgdrake.hand.hand_model import HandModel
from mgdrake.provenance import RunProvenance, Stamped


def _Stats(results, before, after) -> dict:
    solved = [r for r in results if r.success]

    def Mean(values):
        return float(np.mean(values)) if len(values) else None

    pn_after = np.array([r.pregrasp.metrics["PN_mm"] for r in solved])
    seconds = [r.seconds.get("setup", 0.0) + r.seconds.get("solve", 0.0) for r in results]
    out = {
        "attempted": len(results), "solved": len(solved),
        "solved_fraction": len(solved) / len(results) if results else None,
        "PN_mm_mean_before": Mean([b["PN_mm"] for b in before]),
        "PN_mm_max_before": float(max(b["PN_mm"] for b in before)) if before else None,
        "PN_mm_mean_after": Mean(pn_after),
        "PN_mm_max_after": float(pn_after.max()) if len(pn_after) else None,
        "PN_le_0.5mm_fraction_of_solved": Mean(pn_after <= 0.5),
        "Q1_mean_before": Mean([b["Q1"] for b in before]),
        "Q1_mean_before_solved": Mean([r.metrics_before["Q1"] for r in solved]),
        "Q1_mean_after": Mean([a["Q1"] for a in after]),
        "Q1_paper_mean_before": Mean([b["Q1_paper"] for b in before]),
        "Q1_paper_mean_after": Mean([a["Q1_paper"] for a in after]),
        "Q1_ddg_mean_before": Mean([b["Q1_ddg"] for b in before]),
        "Q1_ddg_mean_after": Mean([a["Q1_ddg"] for a in after]),
        "Q1_positive_fraction_before": Mean([b["Q1"] > 0 for b in before]),
        "Q1_positive_fraction_after": Mean([a["Q1"] > 0 for a in after]),
        "contact_ratio_mean_before": Mean([b["contact_ratio"] for b in before]),
        "contact_ratio_mean_after": Mean([a["contact_ratio"] for a in after]),
        "seconds_per_grasp_median": float(np.median(seconds)) if seconds else None,
        "seconds_per_grasp_mean": Mean(seconds),
        "seconds_per_grasp_max": float(max(seconds)) if seconds else None,
        "failures": [r.message[:160] for r in results if not r.success],
    }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="Grasp'Em dataset of DFC grasps")
    parser.add_argument("--pairs", default="duck+cube,mouse+pear,bulb+knob")
    parser.add_argument("--per-pair", type=int, default=12, help="grasps per pair (at most)")
    parser.add_argument("--config", help="ProgramConfig YAML file (default: ProgramConfig())")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    started = RunProvenance()
    torch.set_num_threads(args.threads)
    config = (ProgramConfig.from_yaml(open(args.config).read()) if args.config
              else ProgramConfig())
    hand = HandModel(dtype=torch.float64)
    per_pair, every = {}, ([], [], [])
    for pair in args.pairs.split(","):
        names = pair.split("+")
        batch = ReadDataset(args.dataset, object_names=names)
        starts = PreGraspsFromBatch(batch, hand.link_names)[:args.per_pair]
        results, build = [], []
        programs = {}
        for start in starts:
            key = start.scene.to_yaml()
            if key not in programs:
                t = time.perf_counter()
                programs[key] = PreGraspProgram(start.scene, config=config, hand=hand)
                build.append(time.perf_counter() - t)
            results.append(programs[key].Solve(start))
        before = [r.metrics_before for r in results if r.metrics_before]
        after = [r.pregrasp.metrics for r in results if r.success]
        per_pair[pair] = {**_Stats(results, before, after),
                          "scene_build_seconds": [round(b, 2) for b in build]}
        for store, values in zip(every, (results, before, after)):
            store.extend(values)
    out = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
                   f"{args.threads} torch thread(s), load average {os.getloadavg()[0]:.1f}",
        "dataset": args.dataset,
        "config": {k: v for k, v in vars(config).items()},
        "overall": _Stats(*every),
        "per_pair": per_pair,
    }
    print(json.dumps(Stamped(out, started=started), indent=1))


if __name__ == "__main__":
    main()
