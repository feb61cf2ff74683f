#!/usr/bin/env python3
"""Which transfer trials had an object leave its place before any hand came near it?

    .venv/bin/python benchmarks/bench_resting_drift.py --records benchmarks/data/transfer_eval_v11 \\
        --num-scenes 40 --trials 5 [--tuning] --report benchmarks/bench_resting_drift_DATE.json

For every trial of a transfer benchmark run (``benchmarks/bench_transfer.py``, the same
``--num-scenes``, ``--trials``, ``--seed`` and ``--tuning``: its scenes and perturbations are
drawn again from them) the trial's scene is simulated with the arm held above the table for
as long as that scene's reach took (``mgdrake.evaluation.resting_drift``), and each object's
drift is recorded beside the trial's outcomes from the run's records (``--records``/scenes).
The summary counts the trials in which some object moved more than ``--max-drift-mm`` or
turned more than ``--max-turn-deg`` on its own, what each hand lifted of them, and the
floating hand's lead over the arm with and without them.
"""

import argparse
import json
import sys
from concurrent.futures import as_completed
from pathlib import Path

import numpy as np

from mgdrake.evaluation.resting_drift import ObjectDrift, TransferSceneDrift
from mgdrake.evaluation.transfer import SceneKey, TransferTasks
from mgdrake.provenance import RunProvenance
from mgdrake.worker_pool import SpawnedPool


def Summarize(rows: list[dict], *, max_drift_mm: float, max_turn_deg: float) -> dict:
    """Per hand, lifts of the trials with and without an object that moved on its own."""
    def Moved(row: dict) -> bool:
        return ObjectDrift(row["drift_mm"], row["turn_deg"]).Moved(
            max_drift_mm=max_drift_mm, max_turn_deg=max_turn_deg)

    summary = {"bounds": {"max_drift_mm": max_drift_mm, "max_turn_deg": max_turn_deg}}
    for name, perturbed in (("unperturbed", False), ("protocol", True)):
        trials = [r for r in rows if r["perturbed"] == perturbed]
        moved = [r for r in trials if Moved(r)]
        still = [r for r in trials if not Moved(r)]
        hands = sorted({h for r in trials for h in r["success"]})
        summary[name] = {
            "trials": len(trials), "moved": len(moved),
            "moved_trials": [[r["scene"], r["trial"], r["objects"]] for r in moved],
            "lifted": {h: int(sum(r["success"][h] for r in trials)) for h in hands},
            "lifted_of_moved": {h: int(sum(r["success"][h] for r in moved)) for h in hands},
            "lifted_of_still": {h: int(sum(r["success"][h] for r in still)) for h in hands},
            "median_drift_mm": float(np.median([max(r["drift_mm"]) for r in trials]))
            if trials else None}
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--records", type=Path, required=True,
                        help="a transfer run's --out (its scenes/ records are read)")
    parser.add_argument("--num-scenes", type=int, default=40)
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tuning", action="store_true")
    parser.add_argument("--max-drift-mm", type=float, default=2.0)
    parser.add_argument("--max-turn-deg", type=float, default=5.0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--report", type=Path, required=True)
    args = parser.parse_args(argv)
    provenance = RunProvenance()
    tasks = TransferTasks(num_scenes=args.num_scenes, trials=args.trials, seed=args.seed,
                          cache_dir="", tuning=args.tuning)
    records = {}
    for task in tasks:
        path = args.records / "scenes" / f"{SceneKey(task)}.json"
        if not path.is_file():
            parser.error(f"{path} is missing: --records, --num-scenes, --seed and --tuning "
                         f"must be the transfer run's")
        records[task.index] = json.loads(path.read_text())
        if len(records[task.index]["trials"]) not in (0, args.trials + 1):
            parser.error(f"{path} holds {len(records[task.index]['trials'])} trials, not "
                         f"1 + --trials = {args.trials + 1}")
    rows = []
    with SpawnedPool(max_workers=args.workers) as pool:
        futures = {pool.submit(TransferSceneDrift, task, records[task.index]): task
                   for task in tasks}
        for future in as_completed(futures):
            task = futures[future]
            scene_rows = future.result()
            rows += [{"scene": task.index, "objects": task.objects, **r} for r in scene_rows]
            worst = max((max(r["drift_mm"]) for r in scene_rows), default=0.0)
            print(f"scene {task.index} ({'+'.join(task.objects)}): {len(scene_rows)} trials, "
                  f"largest drift {worst:.1f} mm", file=sys.stderr)
    rows.sort(key=lambda r: (r["scene"], r["trial"]))
    report = {"provenance": provenance, "protocol": {
        "records": str(args.records), "scenes": args.num_scenes, "trials": args.trials,
        "seed": args.seed, "scene_set": "tuning" if args.tuning else "evaluation"},
        "summary": Summarize(rows, max_drift_mm=args.max_drift_mm,
                             max_turn_deg=args.max_turn_deg),
        "trials": rows}
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=1))
    print(json.dumps(report["summary"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
