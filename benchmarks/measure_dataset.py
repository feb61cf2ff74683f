#!/usr/bin/env python3
"""Benchmark: the exact quality of a Grasp'Em dataset's grasps, re-measured from the records.

    .venv/bin/python benchmarks/measure_dataset.py --dataset data/graspem --per-combination 16

For each object combination (pairs only unless ``--singles``) it takes the first
``--per-combination`` records, measures them exactly (``metrics.GraspMetrics`` through
``diffusion.evaluate.MeasurePreGrasps``: Q1 on the assigned contacts, Q1 in the paper's
convention, PN) and prints one JSON object with the means per combination and overall, and
Div over the measured grasps.
"""

import argparse
import json
import os
import platform

import numpy as np
import torch

from mgdrake.dataset.store import ReadDataset
from mgdrake.evaluation.pregrasp import MeasurePreGrasps
from mgdrake.grasp.metrics import DiversityDeg
from mgdrake.grasp.pregrasp import PreGraspsFromBatch
from mgdrake.hand.hand_model import HandModel

_KEYS = ("Q1", "Q1_paper", "Q1_ddg", "PN_mm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--per-combination", type=int, default=16)
    parser.add_argument("--singles", action="store_true", help="single objects too")
    args = parser.parse_args()
    torch.set_num_threads(1)
    hand = HandModel()
    per_combination, every, joints = {}, {k: [] for k in _KEYS}, []
    for batch in ReadDataset(args.dataset):
        if len(batch.object_names) < 2 and not args.singles:
            continue
        pregrasps = PreGraspsFromBatch(batch, hand.link_names)[:args.per_combination]
        by_scene: dict[str, list] = {}
        for g in pregrasps:
            by_scene.setdefault(g.scene.to_yaml(), []).append(g)
        measured = [MeasurePreGrasps(hand, group) for group in by_scene.values()]
        values = {k: np.concatenate([m[k] for m in measured]) for k in _KEYS}
        per_combination["+".join(batch.object_names)] = {
            "grasps": len(pregrasps), **{f"{k}_mean": float(v.mean()) for k, v in values.items()}}
        for k in _KEYS:
            every[k].append(values[k])
        joints += [g.finger_positions for g in pregrasps]
    overall = {k: np.concatenate(v) for k, v in every.items()}
    print(json.dumps({
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
        "dataset": args.dataset, "per_combination_cap": args.per_combination,
        "grasps": int(len(overall["Q1"])),
        **{f"{k}_mean": float(v.mean()) for k, v in overall.items()},
        "Q1_paper_median": float(np.median(overall["Q1_paper"])),
        "Q1_paper_p90": float(np.quantile(overall["Q1_paper"], 0.9)),
        "Q1_paper_positive_fraction": float((overall["Q1_paper"] > 0).mean()),
        "div_deg": float(DiversityDeg(np.array(joints))),
        "per_combination": per_combination}, indent=1))


if __name__ == "__main__":
    main()
