#!/usr/bin/env python3
"""Benchmark: the three lifting controllers side by side on the same perturbed pre-grasps.

    .venv/bin/python benchmarks/bench_lift.py --pregrasps tests/data/pregrasps_small.yaml \\
        --trials 5 --seed 0 --workers 2

Runs ``mgdrake.evaluation.lift.Evaluate`` (direct, squeeze, model_based; floating hand placed
at each pre-grasp; object pose noise 5 mm, friction [0.7, 1.2], mass x[0.7, 1.3] unless told
otherwise) and prints JSON: per controller the success rate, the any-object rate, the mean
lowest lift height and the seconds per episode, plus the machine and the protocol. With
``--unperturbed`` the same pre-grasps are also run once without perturbation.
"""

import argparse
import json
import os
import platform
import time
from pathlib import Path

from mgdrake.dataset.sources import LoadPreGraspsFrom
from mgdrake.evaluation.lift import Evaluate, EvaluationConfig, WriteReport
from mgdrake.lifting.perturbation import PerturbationConfig


def _Brief(report: dict) -> dict:
    keys = ("episodes", "success_rate", "any_object_lifted_rate", "mean_min_height_m",
            "sim_seconds_per_episode", "build_seconds_per_episode")
    return {s["controller"]: {k: s[k] for k in keys} for s in report["side_by_side"]}


def ByObjectCount(report: dict, pregrasps) -> dict:
    """Success rate per controller and number of objects (single vs dual pre-grasps)."""
    out = {}
    for episode in report["episodes_detail"]:
        n = len(pregrasps[episode["pregrasp_index"]].scene.objects)
        cell = out.setdefault(episode["controller"], {}).setdefault(f"{n}_objects", [0, 0])
        cell[0] += episode["success"]
        cell[1] += 1
    return {c: {k: {"success_rate": s / n, "episodes": n} for k, (s, n) in v.items()}
            for c, v in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pregrasps", type=Path, default=Path("tests/data/pregrasps_small.yaml"))
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--unperturbed", action="store_true",
                        help="also run every pre-grasp once without perturbation")
    parser.add_argument("--out", type=Path, help="also write the full report (lift.json) here")
    args = parser.parse_args()
    pregrasps = LoadPreGraspsFrom(args.pregrasps)
    start = time.perf_counter()
    config = EvaluationConfig(trials=args.trials, seed=args.seed, workers=args.workers)
    report = Evaluate(pregrasps, config)
    result = {"machine": f"{platform.machine()} {os.cpu_count()} CPU cores",
              "date": time.strftime("%Y-%m-%d"), "pregrasps": str(args.pregrasps),
              "num_pregrasps": len(pregrasps),
              "objects": sorted({"+".join(o.name for o in p.scene.objects) for p in pregrasps}),
              "protocol": report["protocol"], "perturbed": _Brief(report),
              "perturbed_by_objects": ByObjectCount(report, pregrasps)}
    if args.out:
        WriteReport(args.out, report)
    if args.unperturbed:
        config = EvaluationConfig(trials=1, seed=args.seed, workers=args.workers,
                                  perturbation=PerturbationConfig(position_noise_m=0.0,
                                                                  friction_range=[],
                                                                  mass_scale_range=[1.0, 1.0]))
        unperturbed = Evaluate(pregrasps, config)
        result["unperturbed"] = _Brief(unperturbed)
        result["unperturbed_by_objects"] = ByObjectCount(unperturbed, pregrasps)
    result["wall_seconds"] = round(time.perf_counter() - start, 1)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
