#!/usr/bin/env python3
"""Benchmark: the main job's proposal budget: how few DFC steps keep the candidates' quality.

    .venv/bin/python benchmarks/bench_proposal_budget.py --budgets 600:150,400:100,300:75 \\
        --samplers dfc,diffusion+dfc --seeds 0-5 --scenes default,random \\
        --out DIR --report benchmarks/bench_proposal_budget_DATE.json

Each run is the main job (``apps/plan_and_lift.py``'s ``Default`` scenario, or
``--scenario_name``) on one scene with one sampler and one DFC budget (Langevin steps :
refinement steps), unperturbed, one process. Scenes: ``default`` places the default cube and
cylinder with the run's seed (seed 0 is the main job's own scene), ``random`` two random
training objects. Per run it records the outcome (success, the stage it stopped at), the
proposal stage's time (sampling, the program, the trial lifts: the wall time inside
``propose``), the batches drawn (a batch with no candidate that lifts in its trial draws
another), the candidates that survived the program and lifted in their trial, and the
executed pre-grasp's quality (Q1_ddg, PN). The summary gives, per sampler and budget, the
success rate, the proposal time (mean and median) and the mean quality.

Runs are written one file each into ``DIR/runs/`` as they finish; a rerun skips those that
exist (the benchmark resumes). The report holds the runs, the summary and ``provenance``
(commit, machine, load average at the start): run it on an idle machine for the times.
"""

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from mgdrake.diffusion.sampler import DEFAULT_CHECKPOINT_DIR
from mgdrake.pipeline.propose import ProposalConfig
from mgdrake.pipeline.run import (
    LoadPipelineScenario,
    MakePipelineScene,
    RunPipeline,
    ScenarioProposer,
)
from mgdrake.provenance import RunProvenance, Stamped
from mgdrake.run_dir import AtomicWrite

SCENE_KINDS = ("default", "random")
# The scene override of each kind (``PipelineScenario.scene``); default: the scenario's own.
_SCENE_TEXT = {"default": "", "random": "scene: {num_objects: 2}"}


def ParseBudgets(text: str) -> list[tuple[int, int]]:
    """``"600:150,300:75"`` -> [(600, 150), (300, 75)] (Langevin : refinement steps)."""
    budgets = []
    for item in text.split(","):
        steps, _, refine = item.partition(":")
        budgets.append((int(steps), int(refine)))
    if any(s <= 0 or r < 0 for s, r in budgets):
        raise ValueError(f"--budgets: steps must be > 0 and refinement steps >= 0: {text}")
    return budgets


def ParseSeeds(text: str) -> list[int]:
    """``"0-5"`` or ``"0,3,7"`` -> the seeds."""
    if "-" in text:
        first, last = (int(v) for v in text.split("-"))
        return list(range(first, last + 1))
    return [int(v) for v in text.split(",")]


def RunOne(*, scenario_name: str, kind: str, seed: int, sampler: str,
           budget: tuple[int, int]) -> dict:
    """One main job; returns its record (see the module docstring)."""
    steps, refine = budget
    text = ", ".join(t for t in (_SCENE_TEXT[kind], f"seed: {seed}",
                                 f"proposal: {{sampler: '{sampler}', steps: {steps}, "
                                 f"refine_steps: {refine}}}") if t)
    scenario = LoadPipelineScenario(scenario_name, text="{" + text + "}")
    scene = MakePipelineScene(scenario.scene, seed=scenario.seed)
    inner = ScenarioProposer(scenario, scene, progress=lambda line: None)
    batches: list[dict] = []

    def Propose(round_: int):
        start = time.perf_counter()
        # A round that proposes nothing raises after drawing every batch it may.
        batch = {"round": round_, "attempts": ProposalConfig().attempts, "candidates": 0,
                 "solved": 0, "lifted": 0}
        batches.append(batch)
        try:
            candidates, info = inner(round_)
        finally:
            batch["wall_s"] = time.perf_counter() - start
        batch.update(
            attempts=info["attempts"], candidates=info["candidates"], solved=info["solved"],
            lifted=sum(c.metrics.get("trial_lift_success", 0.0) > 0 for c in candidates))
        return candidates, info

    start = time.perf_counter()
    report = RunPipeline(scenario, scene=scene, propose=Propose, progress=lambda line: None)
    return {
        "kind": kind, "seed": seed, "sampler": sampler, "steps": steps, "refine_steps": refine,
        "objects": [o.name for o in scene.objects],
        "success": report.success, "stage": report.stage, "error": report.error,
        "proposal_s": sum(b["wall_s"] for b in batches),
        "rounds": report.rounds, "batches": batches,
        "executed": {k: report.pregrasp.get(k) for k in ("Q1", "Q1_ddg", "PN_mm",
                                                         "trial_lift_success")},
        "timings_s": report.timings_s, "wall_s": time.perf_counter() - start,
    }


def Summarise(runs: list[dict]) -> list[dict]:
    """Per sampler and budget: success rate, proposal time, batches and executed quality."""
    groups: dict[tuple, list[dict]] = {}
    for run in runs:
        groups.setdefault((run["sampler"], run["steps"], run["refine_steps"]), []).append(run)
    rows = []
    for (sampler, steps, refine), group in sorted(groups.items()):
        done = [r for r in group if r["stage"] == "done"]
        proposal = [r["proposal_s"] for r in group]
        rows.append({
            "sampler": sampler, "steps": steps, "refine_steps": refine, "runs": len(group),
            "success": sum(r["success"] for r in group),
            "success_rate": sum(r["success"] for r in group) / len(group),
            "no_candidate": sum(r["stage"] == "propose" for r in group),
            "proposal_s_mean": float(np.mean(proposal)),
            "proposal_s_median": float(np.median(proposal)),
            "batches_mean": float(np.mean([sum(b["attempts"] for b in r["batches"])
                                           for r in group])),
            "lifted_candidates_mean": float(np.mean([sum(b["lifted"] for b in r["batches"])
                                                     for r in group])),
            "executed_Q1_ddg_mean": (float(np.mean([r["executed"]["Q1_ddg"] for r in done]))
                                     if done else None),
            "executed_PN_mm_mean": (float(np.mean([r["executed"]["PN_mm"] for r in done]))
                                    if done else None),
        })
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--budgets", default="600:150,400:100,300:75",
                        help="DFC budgets, comma-separated LANGEVIN:REFINE steps")
    parser.add_argument("--samplers", default="dfc",
                        help="comma-separated: dfc, diffusion+dfc")
    parser.add_argument("--seeds", default="0-5", help="scene seeds: FIRST-LAST or a list")
    parser.add_argument("--scenes", default="default,random",
                        help=f"comma-separated scene kinds: {', '.join(SCENE_KINDS)}")
    parser.add_argument("--scenario_name", default="Default",
                        help="the pipeline scenario each run starts from")
    parser.add_argument("--out", type=Path, required=True,
                        help="directory of the per-run records (resumes)")
    parser.add_argument("--report", type=Path, required=True, help="the summary JSON")
    args = parser.parse_args()
    kinds = args.scenes.split(",")
    unknown = [k for k in kinds if k not in SCENE_KINDS]
    if unknown:
        parser.error(f"--scenes: unknown kind {unknown}; choose from {', '.join(SCENE_KINDS)}")
    try:
        budgets, seeds = ParseBudgets(args.budgets), ParseSeeds(args.seeds)
    except ValueError as e:
        parser.error(str(e))
    samplers = args.samplers.split(",")

    started = RunProvenance()
    runs_dir = args.out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    runs = []
    for kind in kinds:
        for seed in seeds:
            for sampler in samplers:
                for budget in budgets:
                    path = runs_dir / (f"{kind}_{seed}_{sampler}_{budget[0]}_{budget[1]}"
                                       f".json").replace("+", "-")
                    if path.exists():
                        runs.append(json.loads(path.read_text()))
                        continue
                    load = list(os.getloadavg())
                    run = {**RunOne(scenario_name=args.scenario_name, kind=kind, seed=seed,
                                    sampler=sampler, budget=budget),
                           "load_at_start": load,
                           # Which code made it: a resumed run may span commits.
                           "provenance": {k: started[k] for k in ("commit", "dirty", "date")}}
                    AtomicWrite(path, json.dumps(run, indent=1))
                    runs.append(run)
                    print(f"{path.stem}: {'lifted' if run['success'] else run['stage']}, "
                          f"proposal {run['proposal_s']:.1f} s, load {load[0]:.1f}",
                          flush=True)
    summary = Summarise(runs)
    for row in summary:
        print(json.dumps(row))
    args.report.parent.mkdir(parents=True, exist_ok=True)
    checkpoints = [DEFAULT_CHECKPOINT_DIR] if any("diffusion" in s for s in samplers) else []
    AtomicWrite(args.report, json.dumps(Stamped(
        {"budgets": budgets, "samplers": samplers, "seeds": seeds, "scenes": kinds,
         "scenario_name": args.scenario_name, "summary": summary, "runs": runs},
        started=started, checkpoints=checkpoints), indent=1))
    print(f"wrote {args.report}")


if __name__ == "__main__":
    main()
