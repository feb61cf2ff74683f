#!/usr/bin/env python3
"""Does the rest of the planned reach meeting the moved objects predict the reach's push, and
where does looking first's correction pay? The gate of ``acquisition.correct_above_m``.

    PYTHONPATH=. .venv/bin/python benchmarks/tail_intrusion_vs_push.py --tuning \\
        --num-scenes 40 --trials 3 --proposals benchmarks/data/transfer_tuning_v27_look_first \\
        --arm benchmarks/data/transfer_tuning_v25 \\
        --look benchmarks/data/transfer_tuning_v27_look_first \\
        --report benchmarks/tail_intrusion_vs_push_tuning_2026-12-25.json

Two transfer runs (``benchmarks/bench_transfer.py``) of the same scenes, trials and proposals
give, per trial, the plain reach's lift and push (``--arm``) and looking first's lift with the
correction on every trial (``--look``). For each scene this plans the same reach again (the
proposals of ``--proposals``, the FirstReachable scenario) and, for each perturbed trial, puts
the objects where the protocol moved them and measures ``TailIntrusion`` from the approach
pose: how much deeper than planned the rest of the reach comes into them. Then, for each
threshold, the lifts of a gated look (the correction where the intrusion is over it, the
plain reach elsewhere: the two runs' trials joined) and how many trials it corrects.

The protocol's moved poses stand in for the cameras' estimates (within 0.05 mm of the truth
at the approach pose, ``benchmarks/RESULTS.md``); an object that rolls between the start and
the approach pose is not seen here.
"""

import argparse
import json
import sys
from concurrent.futures import as_completed
from pathlib import Path

from mgdrake.evaluation.transfer import (
    SceneKey,
    TransferScene,
    TransferTasks,
    TrialPerturbations,
)
from mgdrake.lifting.perturbation import PerturbScene
from mgdrake.pipeline.reach_tail import ApproachPoseTime, LegEndTime
from mgdrake.pipeline.run import RunPipeline
from mgdrake.pipeline.tail_intrusion import TailIntrusions
from mgdrake.provenance import RunProvenance
from mgdrake.torch_threads import UseTorchThreads
from mgdrake.worker_pool import SpawnedPool

THRESHOLDS_MM = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0)  # never: arm_lifts
PUSHED_MM = 8.0  # a reach that moved an object this far pushed it (compare_by_approach_push)


def SceneIntrusions(task) -> dict:
    """{"key", "stage", "reach_s", "intrusion_mm": per trial (None unperturbed),
    "before_contact_mm": the same over the tail before the contact pose}."""
    UseTorchThreads()
    scenario, scene, propose = TransferScene(task, progress=lambda line: None)
    report = RunPipeline(scenario, scene=scene, propose=propose, perturbations=[],
                         progress=lambda line: None)
    out = {"key": SceneKey(task), "stage": report.stage, "intrusion_mm": [],
           "before_contact_mm": []}
    if report.stage != "done":
        return out
    reach = report.executed
    out["reach_s"] = reach.timed.duration
    from_s = ApproachPoseTime(reach.timed)
    # The last leg (contact pose to pre-grasp) moves the palm with the fingers still.
    contact_s = (LegEndTime(reach.timed, 1) if reach.timed.path.get_number_of_segments() > 2
                 else reach.timed.duration)
    for perturbation in TrialPerturbations(task, scenario):
        if perturbation is None:
            out["intrusion_mm"].append(None)
            out["before_contact_mm"].append(None)
            continue
        X_WO = [o.X_WO for o in PerturbScene(reach.pregrasp.scene, perturbation).objects]
        times, intrusions = TailIntrusions(reach, X_WO, from_s=from_s)
        out["intrusion_mm"].append(1000.0 * float(intrusions.max()))
        out["before_contact_mm"].append(1000.0 * float(intrusions[times < contact_s].max(
            initial=0.0)))
    return out


def JoinTrials(intrusions: list[dict], arm_dir: Path, look_dir: Path, *, arm_hand: str,
               look_hand: str) -> list[dict]:
    """The protocol trials of the scenes every source holds: intrusions, the plain reach's
    push and lift, looking first's lift, the floating hand's lift."""
    trials = []
    for scene in intrusions:
        arm_path = arm_dir / "scenes" / f"{scene['key']}.json"
        look_path = look_dir / "scenes" / f"{scene['key']}.json"
        if scene["stage"] != "done" or not arm_path.is_file() or not look_path.is_file():
            continue
        arm, look = (json.loads(p.read_text()) for p in (arm_path, look_path))
        if abs(arm.get("reach_s", -1.0) - scene["reach_s"]) > 1e-6:
            raise ValueError(f"{scene['key']}: the reach planned here "
                             f"({scene['reach_s']:.4f} s) is not the run's "
                             f"({arm.get('reach_s')}): other proposals or code")
        for k, (a, lk) in enumerate(zip(arm["trials"], look["trials"])):
            if not a["perturbed"]:
                continue
            world = a[arm_hand]["world_mm"]
            trials.append({
                "scene": scene["key"], "trial": k,
                "intrusion_mm": scene["intrusion_mm"][k],
                "before_contact_mm": scene["before_contact_mm"][k],
                "push_mm": max(world.get("settle", world["approach"])),
                "arm": bool(a[arm_hand]["success"]), "look": bool(lk[look_hand]["success"]),
                "floating": bool(a["floating"]["success"])})
    return trials


def GateTable(trials: list[dict], statistic: str) -> list[dict]:
    """Per threshold: trials corrected, and lifts of the gated look."""
    rows = []
    for threshold in THRESHOLDS_MM:
        corrected = [t[statistic] > threshold for t in trials]
        rows.append({
            "above_mm": threshold, "corrected": int(sum(corrected)),
            "pushed_corrected": int(sum(c and t["push_mm"] >= PUSHED_MM
                                        for c, t in zip(corrected, trials))),
            "gated_lifts": int(sum(t["look"] if c else t["arm"]
                                   for c, t in zip(corrected, trials)))})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-scenes", type=int, default=40)
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tuning", action="store_true")
    parser.add_argument("--proposals", type=Path, required=True,
                        help="a transfer run's directory whose pregrasps/ the reaches use")
    parser.add_argument("--arm", type=Path, required=True, help="the plain reach's run")
    parser.add_argument("--arm-hand", default="arm")
    parser.add_argument("--look", type=Path, required=True,
                        help="the run that looked first and corrected every trial")
    parser.add_argument("--look-hand", default="arm_look_first")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--report", type=Path, required=True)
    args = parser.parse_args(argv)
    provenance = RunProvenance()
    tasks = TransferTasks(num_scenes=args.num_scenes, trials=args.trials, seed=args.seed,
                          cache_dir=str(args.proposals / "pregrasps"), tuning=args.tuning)
    scenes = []
    with SpawnedPool(max_workers=args.workers) as pool:
        for future in as_completed([pool.submit(SceneIntrusions, t) for t in tasks]):
            scenes.append(future.result())
            print(f"{scenes[-1]['key']}: {scenes[-1]['stage']}", file=sys.stderr)
    scenes.sort(key=lambda s: s["key"])
    trials = JoinTrials(scenes, args.arm, args.look, arm_hand=args.arm_hand,
                        look_hand=args.look_hand)
    pushed = [t for t in trials if t["push_mm"] >= PUSHED_MM]
    report = {
        "provenance": provenance,
        "protocol": {"scenes": args.num_scenes, "trials": args.trials, "seed": args.seed,
                     "scene_set": "tuning" if args.tuning else "evaluation",
                     "arm": str(args.arm), "look": str(args.look)},
        "summary": {
            "protocol_trials": len(trials), "pushed": len(pushed),
            "arm_lifts": sum(t["arm"] for t in trials),
            "look_lifts": sum(t["look"] for t in trials),
            "floating_lifts": sum(t["floating"] for t in trials),
            "gate_whole_tail": GateTable(trials, "intrusion_mm"),
            "gate_before_contact": GateTable(trials, "before_contact_mm")},
        "trials": trials}
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=1))
    print(json.dumps(report["summary"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
