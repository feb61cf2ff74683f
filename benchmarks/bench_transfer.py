#!/usr/bin/env python3
"""Transfer benchmark: do the pre-grasps that lift on the floating hand lift after the reach?

    .venv/bin/python benchmarks/bench_transfer.py --num-scenes 40 --trials 5 --workers 2 \
        --out benchmarks/data/transfer --report benchmarks/bench_transfer_DATE.json

For each scene (a training pair on a seed of its own: ``--tuning`` draws the tuning scenes,
the default the evaluation scenes, which no fix may be tuned on) the pipeline's
``FirstReachable`` scenario proposes (DFC, the Drake program, the trial-lift ranking) and
plans the reach to the first reachable candidate; that one pre-grasp is then executed on the
floating hand and as the UR10e reach plus the lift, unperturbed and in ``--trials`` trials
under the lifting protocol's perturbations (the same ones for both). Each execution records
the per-phase funnel of ``systems.episode_funnel``.

``--out`` holds the proposals (``pregrasps/``, reused by a later run) and one JSON per scene
(``scenes/``): re-running the same command resumes. ``--report`` gets the summary with every
scene's record and its provenance, and a PNG beside it with the funnel.
"""

import argparse
import json
import sys
from concurrent.futures import as_completed
from pathlib import Path

import numpy as np

from mgdrake.evaluation.transfer import (
    ARM_VARIANTS,
    RunTransferScene,
    SceneKey,
    TransferTasks,
)
from mgdrake.provenance import RunProvenance
from mgdrake.worker_pool import SpawnedPool
from systems.episode_funnel import PHASES

INSIDE_MM = 1.0  # a trial whose hand starts deeper than this inside an object is counted


def _Plain(value):
    """numpy scalars (and arrays) as plain JSON values."""
    return value.tolist() if isinstance(value, (np.generic, np.ndarray)) else str(value)


def _Rate(trials: list[dict], hand: str) -> float | None:
    return float(np.mean([t[hand]["success"] for t in trials])) if trials else None


def _StartPenetration(funnels: list[dict]) -> dict | None:
    """How many trials started with the hand over ``INSIDE_MM`` inside an object, and the
    median of each trial's deepest start penetration; None for records made before the
    funnel measured it."""
    deepest = [max(f["start_penetration_mm"]) for f in funnels
               if f.get("start_penetration_mm")]
    if not deepest or len(deepest) < len(funnels):
        return None
    return {"trials_over_mm": INSIDE_MM, "trials": int(np.sum(np.array(deepest) > INSIDE_MM)),
            "median_deepest_mm": float(np.median(deepest))}


def Summarize(scenes: list[dict]) -> dict:
    """Success rates, where objects were lost, and how far from their planned places in the
    hand they were, per hand and per condition (unperturbed, protocol)."""
    done = [s for s in scenes if s["stage"] == "done"]
    summary = {"scenes": len(scenes), "planned": len(done),
               "failed": {s["stage"]: sum(1 for x in scenes if x["stage"] == s["stage"])
                          for s in scenes if s["stage"] != "done"}}
    for condition, perturbed in (("unperturbed", False), ("protocol", True)):
        trials = [t for s in done for t in s["trials"] if t["perturbed"] == perturbed]
        entry = {"trials": len(trials)}
        hands = ["floating", *[v for v in ARM_VARIANTS if trials and v in trials[0]]]
        for hand in hands:
            objects = [(t[hand], o) for t in trials for o in range(len(t[hand]["lost"]))]
            lost = {p: sum(1 for f, o in objects if f["lost"][o] == p) for p in PHASES}
            in_hand = {p: float(np.median([f["in_hand_mm"][p][o] for f, o in objects]))
                       for p in PHASES if objects and p in objects[0][0]["in_hand_mm"]}
            # Records made before the funnel measured rotations have none.
            turned = {p: float(np.median([f["in_hand_deg"][p][o] for f, o in objects]))
                      for p in PHASES if objects and all(
                          p in f.get("in_hand_deg", {}) for f, _ in objects)}
            entry[hand] = {
                "success_rate": _Rate(trials, hand), "objects": len(objects),
                "objects_lost_by_phase": lost,
                "median_in_hand_mm_at_phase_end": in_hand,
                "median_in_hand_deg_at_phase_end": turned,
                "palm_error_mm_mean": float(np.mean([t[hand]["palm_error_mm"]["mean"]
                                                     for t in trials])) if trials else None,
                "palm_rise_m_median": float(np.median([t[hand]["palm_rise_m"]
                                                       for t in trials])) if trials else None,
                "start_penetration": _StartPenetration([t[hand] for t in trials]),
            }
        summary[condition] = entry
    return summary


def SaveFunnelPlot(path: Path, summary: dict) -> None:
    """Bars: share of the objects still held at the end of each phase, per hand/condition."""
    import matplotlib  # deferred: plotting only when a report is written
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    for ax, condition in zip(axes, ("unperturbed", "protocol")):
        hands = [h for h in ("floating", *ARM_VARIANTS) if h in summary[condition]]
        width = 0.8 / len(hands)
        for k, hand in enumerate(hands):
            entry = summary[condition][hand]
            n = max(1, entry["objects"])
            held, left = [], n
            for phase in PHASES:
                left -= entry["objects_lost_by_phase"][phase]
                held.append(100.0 * left / n)
            x = np.arange(len(PHASES)) + (k - (len(hands) - 1) / 2) * width
            ax.bar(x, held, width=width, label=f"{hand} ({100 * (entry['success_rate'] or 0):.0f}"
                                              f" % of trials lift both)")
        ax.set_xticks(np.arange(len(PHASES)), PHASES)
        ax.set_title(f"{condition} ({summary[condition]['trials']} trials)")
        ax.set_ylim(0, 105)
        ax.legend(fontsize=8, loc="lower left")
    axes[0].set_ylabel("objects still held at the phase's end [%]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-scenes", type=int, default=40)
    parser.add_argument("--trials", type=int, default=5, help="perturbed trials per scene")
    parser.add_argument("--seed", type=int, default=0, help="seeds the pairs and perturbations")
    parser.add_argument("--tuning", action="store_true",
                        help="the tuning scenes (default: the evaluation scenes)")
    parser.add_argument("--scenario_text", default="",
                        help="YAML overrides of the FirstReachable pipeline scenario")
    parser.add_argument("--variants", default="arm",
                        help="comma-separated arm executions: " + ", ".join(ARM_VARIANTS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, required=True,
                        help="proposal cache and per-scene records (resumable)")
    parser.add_argument("--report", type=Path, required=True, help="summary JSON (and PNG)")
    args = parser.parse_args(argv)
    provenance = RunProvenance()
    tasks = TransferTasks(num_scenes=args.num_scenes, trials=args.trials, seed=args.seed,
                          cache_dir=str(args.out / "pregrasps"), tuning=args.tuning,
                          scenario_text=args.scenario_text,
                          variants=[v for v in args.variants.split(",") if v])
    records = args.out / "scenes"
    records.mkdir(parents=True, exist_ok=True)

    def RecordPath(task) -> Path:
        return records / f"{SceneKey(task)}.json"

    todo = [t for t in tasks if not RecordPath(t).exists()]
    print(f"{len(tasks) - len(todo)} of {len(tasks)} scenes done; running {len(todo)}",
          file=sys.stderr)
    with SpawnedPool(max_workers=args.workers) as pool:
        futures = {pool.submit(RunTransferScene, task): task for task in todo}
        for future in as_completed(futures):
            task = futures[future]
            try:
                scene = future.result()
            except Exception as e:  # noqa: BLE001 - one broken scene must not lose the others
                scene = {"index": task.index, "objects": task.objects,
                         "scene_seed": task.scene_seed, "stage": "crash",
                         "error": f"{type(e).__name__}: {e}", "trials": [], "seconds": 0.0}
            tmp = RecordPath(task).with_suffix(".tmp")
            # Each record says which code made it (a resumed run may span commits).
            scene["provenance"] = {k: provenance[k] for k in ("commit", "dirty", "date")}
            tmp.write_text(json.dumps(scene, indent=1, default=_Plain))
            tmp.replace(RecordPath(task))  # a scene's record is complete or absent
            wins = ", ".join(f"{k} {sum(t[k]['success'] for t in scene['trials'])}/"
                             f"{len(scene['trials'])}" for k in ("floating", *task.variants))
            print(f"scene {task.index} ({'+'.join(task.objects)}): {scene['stage']}, {wins} "
                  f"({scene['seconds']:.0f} s)", file=sys.stderr)
    scenes = [json.loads(RecordPath(t).read_text()) for t in tasks]
    summary = Summarize(scenes)
    report = {"provenance": provenance, "protocol": {
        "scenes": args.num_scenes, "trials": args.trials, "seed": args.seed,
        "scene_set": "tuning" if args.tuning else "evaluation",
        "scenario": "FirstReachable", "scenario_text": args.scenario_text,
        "variants": args.variants},
        "summary": summary, "scenes": scenes}
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=1, default=_Plain))
    SaveFunnelPlot(args.report.with_suffix(".png"), summary)
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
