#!/usr/bin/env python3
"""Benchmark: do the static quality metrics, the hold test or a trial lift predict which
pre-grasps lift?

    .venv/bin/python benchmarks/quality_vs_lift.py --pregrasps benchmarks/data/synpl_unseen_pregrasps \
        --lift-report benchmarks/lift_unseen_pl_2026-12-16.json [--hold] [--trial-lift] [--out FILE]

It measures every pre-grasp exactly (Q1, Q1 in the lineage's convention, Liu et al.'s Q1
``Q1_ddg``, PN), with ``--hold`` runs the six-direction hold test (``systems/hold_test.py``:
``hold_count`` 0-6 and ``hold``; its fingers' controller ``--hold-controller``), with
``--trial-lift`` the pipeline's unperturbed trial
lift (``pipeline.propose.RankBySimulatedLift``: ``trial_lift_success`` and
``trial_lift_min_m``), takes each controller's per-pre-grasp success rate from a lift report
of ``apps/evaluate.py --lift`` on the same pre-grasps (``episodes_detail``), and prints one
JSON object (written to ``--out`` too, with the run's provenance): the predictors' means,
the paper's Div over the set (``metrics.DiversityDeg``, 22 joints), the wall seconds per
pre-grasp of the two simulations, and per controller and predictor the
Spearman correlation with the success rate (and its p-value; null for a constant predictor),
and the success rates above and below the medians of Q1_paper and Q1_ddg.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from mgdrake.dataset.sources import LoadPreGraspsFrom
from mgdrake.evaluation.pregrasp import MeasurePreGrasps
from mgdrake.grasp.metrics import DiversityDeg
from mgdrake.hand.hand_model import HandModel
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.pipeline.propose import RankBySimulatedLift
from mgdrake.provenance import RunProvenance
from systems.hold_test import HoldTestConfig, RunHoldTests

_METRICS = ("Q1", "Q1_paper", "Q1_ddg", "PN_mm")


def _Simulated(pregrasps, *, hold: bool, hold_controller: str, hold_gravity_scale: float,
               trial_lift: bool, workers: int) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """The simulated predictors of each pre-grasp, and their wall seconds per pre-grasp."""
    values, seconds = {}, {}
    if hold:
        start = time.perf_counter()
        config = HoldTestConfig(controller=LiftControllerConfig(controller=hold_controller),
                                gravity_scale=hold_gravity_scale)
        results = RunHoldTests(pregrasps, config=config, workers=workers)
        seconds["hold_test"] = (time.perf_counter() - start) / len(pregrasps)
        values["hold_count"] = np.array([r.directions_held for r in results], float)
        values["hold"] = np.array([r.hold for r in results], float)
    if trial_lift:
        start = time.perf_counter()
        for g in pregrasps:  # one at a time: the ranking reorders its list
            RankBySimulatedLift([g])
        seconds["trial_lift"] = (time.perf_counter() - start) / len(pregrasps)
        for key in ("trial_lift_success", "trial_lift_min_m"):
            values[key] = np.array([g.metrics[key] for g in pregrasps], float)
    return values, seconds


def _Spearman(x: np.ndarray, y: np.ndarray) -> dict:
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return {"spearman": None, "p": None}
    rho, p = spearmanr(x, y)
    return {"spearman": float(rho), "p": float(p)}


def _Mean(rate: np.ndarray, mask: np.ndarray) -> float | None:
    return float(rate[mask].mean()) if mask.any() else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pregrasps", type=Path, required=True)
    parser.add_argument("--lift-report", type=Path, required=True)
    parser.add_argument("--hold", action="store_true", help="run the six-direction hold test")
    parser.add_argument("--trial-lift", action="store_true",
                        help="run the pipeline's unperturbed trial lift")
    parser.add_argument("--hold-controller", default=HoldTestConfig().controller.controller,
                        help="the hold test's finger controller (squeeze, model_based)")
    parser.add_argument("--hold-gravity-scale", type=float,
                        default=HoldTestConfig().gravity_scale,
                        help="the hold test's gravity as a fraction of the usual (0: a check "
                             "that the hand keeps the objects without the table)")
    parser.add_argument("--workers", type=int, default=1, help="hold-test worker processes")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    provenance = RunProvenance()
    pregrasps = LoadPreGraspsFrom(args.pregrasps)
    hand = HandModel()
    measured = [MeasurePreGrasps(hand, [g]) for g in pregrasps]
    values = {k: np.array([float(m[k][0]) for m in measured]) for k in _METRICS}
    simulated, seconds = _Simulated(pregrasps, hold=args.hold,
                                    hold_controller=args.hold_controller,
                                    hold_gravity_scale=args.hold_gravity_scale,
                                    trial_lift=args.trial_lift, workers=args.workers)
    values.update(simulated)
    report = json.loads(args.lift_report.read_text())
    out = {"provenance": provenance, "pregrasps_dir": str(args.pregrasps),
           "lift_report": str(args.lift_report), "pregrasps": len(pregrasps),
           "hold_controller": args.hold_controller if args.hold else None,
           "hold_gravity_scale": args.hold_gravity_scale if args.hold else None,
           **{f"{k}_mean": float(v.mean()) for k, v in values.items()},
           "div_deg": DiversityDeg(np.array([g.q for g in pregrasps])),
           "seconds_per_pregrasp": seconds}
    for controller in sorted({e["controller"] for e in report["episodes_detail"]}):
        wins, trials = np.zeros(len(pregrasps)), np.zeros(len(pregrasps))
        for e in report["episodes_detail"]:
            if e["controller"] == controller:
                wins[e["pregrasp_index"]] += e["success"]
                trials[e["pregrasp_index"]] += 1
        rate = wins / np.maximum(trials, 1)
        entry = {"success_rate": float(rate.mean())}
        entry.update({k: _Spearman(v, rate) for k, v in values.items()})
        for k in ("Q1_paper", "Q1_ddg"):
            median = np.median(values[k])
            entry[f"success_above_median_{k}"] = _Mean(rate, values[k] > median)
            entry[f"success_at_or_below_median_{k}"] = _Mean(rate, values[k] <= median)
        if "hold" in values:
            entry["success_held"] = _Mean(rate, values["hold"] == 1)
            entry["success_not_held"] = _Mean(rate, values["hold"] == 0)
        out[controller] = entry
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
