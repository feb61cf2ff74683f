#!/usr/bin/env python3
"""Replay benchmark: does the exported trajectory, played open-loop, lift what the closed loop lifted?

    PYTHONPATH=. .venv/bin/python benchmarks/bench_replay.py --num-scenes 8 --trials 5 \
        --pregrasp-cache benchmarks/data/transfer_eval_v2/pregrasps \
        --out benchmarks/data/replay --report benchmarks/bench_replay_DATE.json

For each of the transfer benchmark's evaluation scenes (training pairs on seeds no fix was
tuned on; ``mgdrake.evaluation.transfer``), the ``FirstReachable`` pipeline plans the reach
and runs the closed-loop lift unperturbed and in ``--trials`` trials under the lifting
protocol; the unperturbed run is exported and replayed open-loop on the same perturbations
(``mgdrake.evaluation.replay``). Scenes run one after another (one process).

``--pregrasp-cache`` holds the scenes' proposals (reused; new ones are saved there);
``--out`` one JSON per scene (``scenes/``): re-running the same command resumes.
``--report`` gets the summary, every scene's record and the provenance.
"""

import argparse
import json
import sys
from pathlib import Path

from mgdrake.evaluation.replay import RunReplayScene
from mgdrake.evaluation.transfer import SceneKey, TransferTasks
from mgdrake.provenance import RunProvenance
from mgdrake.run_dir import AtomicWrite


def _Count(trials: list[dict], key: str) -> str:
    played = [t for t in trials if t[key] is not None]
    return f"{sum(t[key]['success'] for t in played)} / {len(played)}"


def Summarize(scenes: list[dict]) -> dict:
    """Closed loop against replay, unperturbed and under the protocol; and the replay of the
    runs the closed loop lifted unperturbed (the export of a successful run)."""
    done = [s for s in scenes if s["stage"] == "done"]
    summary = {"scenes": len(scenes), "exported": len(done),
               "not_run": {s["stage"]: sum(1 for x in scenes if x["stage"] == s["stage"])
                           for s in scenes if s["stage"] != "done"}}
    for condition, perturbed in (("unperturbed", False), ("protocol", True)):
        trials = [t for s in done for t in s["trials"] if t["perturbed"] == perturbed]
        summary[condition] = {"closed_loop": _Count(trials, "closed_loop"),
                              "replay": _Count(trials, "replay")}
    # A run whose export was refused (a joint past its limit) has closed-loop trials only.
    refused = [s for s in scenes if s["stage"] == "export"]
    summary["export_refused"] = {
        "scenes": [s["index"] for s in refused], "errors": [s["error"] for s in refused],
        **{condition: _Count([t for s in refused for t in s["trials"]
                              if t["perturbed"] == perturbed], "closed_loop")
           for condition, perturbed in (("closed_loop_unperturbed", False),
                                        ("closed_loop_protocol", True))}}
    successful = [s for s in done if s["trials"][0]["closed_loop"]["success"]]
    summary["successful_runs"] = {
        "scenes": len(successful),
        "replay_unperturbed": _Count([s["trials"][0] for s in successful], "replay"),
        "closed_loop_protocol": _Count([t for s in successful for t in s["trials"][1:]],
                                       "closed_loop"),
        "replay_protocol": _Count([t for s in successful for t in s["trials"][1:]], "replay"),
        "palm_tracking_error_mm_max": max(
            (s["trials"][0]["replay"]["palm_tracking_error_mm"]["max"] for s in successful),
            default=None)}
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-scenes", type=int, default=8)
    parser.add_argument("--trials", type=int, default=5, help="perturbed trials per scene")
    parser.add_argument("--seed", type=int, default=0, help="seeds the pairs and perturbations")
    parser.add_argument("--scenario_text", default="",
                        help="YAML overrides of the FirstReachable pipeline scenario")
    parser.add_argument("--pregrasp-cache", type=Path, required=True,
                        help="the scenes' proposals (reused, and new ones saved)")
    parser.add_argument("--out", type=Path, required=True, help="per-scene records (resumable)")
    parser.add_argument("--report", type=Path, required=True, help="summary JSON")
    args = parser.parse_args(argv)
    provenance = RunProvenance()
    tasks = TransferTasks(num_scenes=args.num_scenes, trials=args.trials, seed=args.seed,
                          cache_dir=str(args.pregrasp_cache),
                          scenario_text=args.scenario_text)
    records = args.out / "scenes"
    records.mkdir(parents=True, exist_ok=True)
    for task in tasks:
        path = records / f"{SceneKey(task)}.json"
        if path.exists():
            continue
        scene = RunReplayScene(task)
        # Each record says which code made it (a resumed run may span commits).
        scene["provenance"] = {k: provenance[k] for k in ("commit", "dirty", "date")}
        AtomicWrite(path, json.dumps(scene, indent=1))  # a scene's record: complete or absent
        print(f"scene {task.index} ({'+'.join(task.objects)}): {scene['stage']}, closed loop "
              f"{_Count(scene['trials'], 'closed_loop')}, replay "
              f"{_Count(scene['trials'], 'replay')} ({scene['seconds']:.0f} s)",
              file=sys.stderr)
    scenes = [json.loads((records / f"{SceneKey(t)}.json").read_text()) for t in tasks]
    summary = Summarize(scenes)
    report = {"provenance": provenance, "protocol": {
        "scenes": args.num_scenes, "trials": args.trials, "seed": args.seed,
        "scene_set": "evaluation", "scenario": "FirstReachable",
        "scenario_text": args.scenario_text},
        "summary": summary, "scenes": scenes}
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=1))
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
