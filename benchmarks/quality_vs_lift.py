#!/usr/bin/env python3
"""Benchmark: do the static quality metrics predict which pre-grasps lift?

    .venv/bin/python benchmarks/quality_vs_lift.py --pregrasps benchmarks/data/synpl_unseen_pregrasps \
        --lift-report benchmarks/lift_unseen_pl_2026-12-16.json

It measures every pre-grasp exactly (Q1, Q1 in the paper's convention, PN), takes each
controller's per-pre-grasp success rate from a lift report of ``apps/evaluate.py --lift`` on
the same pre-grasps (``episodes_detail``), and prints one JSON object: per controller and
metric the Spearman correlation (and its p-value), and the success rates above and below the
median of the paper-convention Q1.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from mgdrake.dataset.sources import LoadPreGraspsFrom
from mgdrake.evaluation.pregrasp import MeasurePreGrasps
from mgdrake.hand.hand_model import HandModel

_METRICS = ("Q1", "Q1_paper", "PN_mm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pregrasps", type=Path, required=True)
    parser.add_argument("--lift-report", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    pregrasps = LoadPreGraspsFrom(args.pregrasps)
    hand = HandModel()
    measured = [MeasurePreGrasps(hand, [g]) for g in pregrasps]
    values = {k: np.array([float(m[k][0]) for m in measured]) for k in _METRICS}
    report = json.loads(args.lift_report.read_text())
    out = {"pregrasps": len(pregrasps), **{f"{k}_mean": float(v.mean())
                                           for k, v in values.items()}}
    median = np.median(values["Q1_paper"])
    for controller in sorted({e["controller"] for e in report["episodes_detail"]}):
        wins, trials = np.zeros(len(pregrasps)), np.zeros(len(pregrasps))
        for e in report["episodes_detail"]:
            if e["controller"] == controller:
                wins[e["pregrasp_index"]] += e["success"]
                trials[e["pregrasp_index"]] += 1
        rate = wins / np.maximum(trials, 1)
        entry = {}
        for k, v in values.items():
            rho, p = spearmanr(v, rate)
            entry[k] = {"spearman": float(rho), "p": float(p)}
        entry["success_above_median_Q1_paper"] = float(rate[values["Q1_paper"] > median].mean())
        entry["success_at_or_below_median_Q1_paper"] = float(
            rate[values["Q1_paper"] <= median].mean())
        out[controller] = entry
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
