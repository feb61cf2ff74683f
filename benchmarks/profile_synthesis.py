#!/usr/bin/env python3
"""Profile: where one DFC synthesis step spends its time on this machine.

    .venv/bin/python benchmarks/profile_synthesis.py --batch-size 8,64,256 --threads 1,2 \
        --steps 100 --refine-steps 30 --report profile.json

On the main job's default scene (the ``Default`` scenario's objects and placement,
``MakePipelineScene``) and with the main job's synthesis settings (``ArmProposalConfig``,
with the step budget reduced to ``--steps`` + ``--refine-steps``), every configuration
(batch size x torch threads) runs ``Synthesize`` once for 2 + 1 steps to warm up, then:

1. untimed by any profiler, its ``progress`` callback stamping each step: the wall time per
   Langevin step and per refinement step (medians, and the process's CPU time per step; the
   set-up before the first step and the tail after the last one are reported apart), then ``MeasureAccepted`` (the exact
   penetration filter the main job runs on the accepted grasps, ``SynthesizePreGrasps``,
   here on ``--measure-grasps`` chains marked accepted);
2. under cProfile: the split of the profiled time between the categories of
   ``CATEGORIES`` (below), and the top functions by cumulative and by self time;
3. each energy term's backward alone, on the final grasps (``BackwardByTerm``: its time and
   its autograd graph's size);
4. if ``--torch-profiler-steps`` > 0, a short run under ``torch.profiler``: the top torch
   ops by self CPU time (the backward ops included, which cProfile sees as one call).

``--repeats N`` times step 1 N times (the median of the runs' medians); ``--no-profile``
leaves out steps 2 and 4, for an A/B timing of two code versions: run this script with
``PYTHONPATH`` set to each version's tree in turn (its ``provenance`` then names that
tree's commit).

How the cProfile time is split (``SplitByCategory``): every function's self time goes to one
category. A function named in ``CATEGORIES`` gives its own category to its self time and to
the builtins (torch ops, tensor methods) it calls; any other function passes on its callers'
categories in proportion to the time each caller spent in it (cProfile records callers, not
whole stacks, so this is exact only where a function costs the same from each of its
callers). The contact switch and the set-up own everything below them (their kinematics
and SDF lookups count as contact switch). A Python function's self time holds the
interpretation of its lines and the tensor arithmetic it writes as operators (``a * b``,
``x[i]``: cProfile sees no call there), so Python's cost is inside each category; only the
self time of torch's own Python wrappers (``Tensor.norm``, ``__rdiv__``, ...) is a category
of its own. What no caller leads to is "other". The batch-independent cost per step
(Python, op dispatch, autograd bookkeeping) shows across batch sizes instead: run a small
batch beside the large ones.
"""

import argparse
import cProfile
import dataclasses
import json
import os
import pstats
import statistics
import time
from pathlib import Path

import torch

from mgdrake.grasp.energy import GraspEnergy, GraspObjects
from mgdrake.grasp.proposals import MeasureAccepted
from mgdrake.grasp.provenance import MakeProvenance
from mgdrake.grasp.synthesis import Synthesize
from mgdrake.hand.hand_model import HandModel
from mgdrake.hand.rotation import MatrixFromRot6d, Rot6dFromMatrix
from mgdrake.pipeline.propose import ArmProposalConfig
from mgdrake.pipeline.run import LoadPipelineScenario, MakePipelineScene
from mgdrake.provenance import RunProvenance

PYTHON_OVERHEAD = "torch's Python wrappers (their self time)"
OTHER = "other"
CONTACT_SWITCH = "contact switch (_NearestCandidates, _SnapContacts)"
SETUP = "set-up (initial states and contacts)"
# Category -> functions, each "path/suffix.py:FunctionName" ("path/fragment/:*" for a whole
# directory). Builtins called from these functions are counted in their category.
CATEGORIES = {
    "force closure (ForceClosureEnergy, wrench margin)": [
        "grasp/energy.py:ForceClosureEnergy", "grasp/energy.py:Wrench",
        "grasp/energy.py:WrenchMarginEnergy", "grasp/energy.py:ConeWrenches",
        "grasp/energy.py:_WeakDirections", "grasp/energy.py:MarginDirections"],
    "contact distance (RolledContacts: SDF distance + normal at the contacts)": [
        "grasp/energy.py:RolledContacts", "grasp/energy.py:_Gather",
        "grasp/energy.py:DistanceAndNormal"],
    "penetration (capsule spheres in the SDF, object points in the boxes)": [
        "grasp/energy.py:SignedDistance", "hand/hand_model.py:Penetration",
        "hand/hand_model.py:_Depth"],
    "self-penetration, table and the weighted sum (GraspEnergy's own ops)": [
        "grasp/energy.py:GraspEnergy", "hand/hand_model.py:LowestPoints"],
    "joint limits": ["hand/hand_model.py:JointLimitViolation"],
    "hand kinematics (LinkPoses, point and box transforms, rot6d)": [
        "hand/hand_model.py:LinkPoses", "hand/hand_model.py:TransformPoints",
        "hand/hand_model.py:Poses", "hand/hand_model.py:ExpandActuated",
        "hand/hand_model.py:Actuated", "hand/rotation.py:MatrixFromRot6d",
        "hand/kinematics.py:*"],
    CONTACT_SWITCH: ["grasp/synthesis.py:_NearestCandidates", "grasp/synthesis.py:_SnapContacts"],
    "MALA proposal and accept/reject (Synthesize's loop)": [
        "grasp/synthesis.py:Synthesize", "grasp/synthesis.py:EnergyAndGrad",
        "grasp/synthesis.py:Accept"],
    "autograd backward": ["torch/autograd/__init__.py:grad", "torch/autograd/__init__.py:backward",
                          "torch/_tensor.py:backward", "torch/autograd/graph.py:*"],
    "refinement's Adam step and schedule": ["torch/optim/:*"],
    SETUP: ["grasp/synthesis.py:_InitialStates", "grasp/synthesis.py:_GivenStates",
            "grasp/synthesis.py:_InitialContacts"],
}
# Categories that own everything called below them.
OWNING = (CONTACT_SWITCH, SETUP)
TOP_FUNCTIONS = 20


def _Category(function: tuple) -> str | None:
    """The category ``CATEGORIES`` names a cProfile function key in, or None."""
    filename, _, name = function
    path = filename.replace(os.sep, "/")
    for category, patterns in CATEGORIES.items():
        for pattern in patterns:
            fragment, wanted = pattern.split(":")
            if (wanted == "*" and fragment in path) or (wanted == name and path.endswith(
                    fragment)):
                return category
    return None


def _IsBuiltin(function: tuple) -> bool:
    return function[0] == "~"


def SplitByCategory(stats: pstats.Stats) -> dict[str, float]:
    """Seconds per category (module docstring); they sum to the profile's total self time."""
    table = stats.stats
    shares: dict[tuple, dict[str, float]] = {}

    def Shares(function, visiting=frozenset()) -> dict[str, float]:
        """Fractions of ``function``'s calls made under each category."""
        if function in shares:
            return shares[function]
        callers = table[function][4]
        own = _Category(function)
        weights = {c: edge[3] for c, edge in callers.items() if c in table and c not in visiting}
        total = sum(weights.values())
        mix: dict[str, float] = {}
        if total <= 0:
            mix = {own or OTHER: 1.0}
        else:
            for caller, weight in weights.items():
                for category, fraction in Shares(caller, visiting | {function}).items():
                    if own is not None and category not in OWNING:
                        category = own
                    mix[category] = mix.get(category, 0.0) + fraction * weight / total
        if not visiting:
            shares[function] = mix
        return mix

    split = {category: 0.0 for category in [*CATEGORIES, PYTHON_OVERHEAD, OTHER]}
    for function, (_, _, self_time, _, callers) in table.items():
        if not _IsBuiltin(function):
            if "/torch/" in function[0].replace(os.sep, "/") and _Category(function) is None:
                split[PYTHON_OVERHEAD] += self_time
            else:
                for category, fraction in Shares(function).items():
                    split[category] += self_time * fraction
            continue
        weights = {c: edge[2] for c, edge in callers.items() if c in table}
        total = sum(weights.values())
        if total <= 0:
            split[OTHER] += self_time
            continue
        for caller, weight in weights.items():
            for category, fraction in Shares(caller).items():
                split[category] += self_time * fraction * weight / total
    return split


def _Name(function: tuple) -> str:
    filename, line, name = function
    if _IsBuiltin(function):
        return name
    path = filename.replace(os.sep, "/")
    for marker in ("site-packages/", "/mgdrake/", "/benchmarks/"):
        if marker in path:
            path = path.split(marker, 1)[1]
            break
    return f"{path}:{line}({name})"


def TopFunctions(stats: pstats.Stats, *, key: int, count: int = TOP_FUNCTIONS) -> list[dict]:
    """The ``count`` functions with the most time at field ``key`` (2: self, 3: cumulative)."""
    rows = sorted(stats.stats.items(), key=lambda item: -item[1][key])[:count]
    return [{"function": _Name(f), "calls": s[1], "self_s": round(s[2], 4),
             "cumulative_s": round(s[3], 4)} for f, s in rows]


def _StepTimes(stamps: list[float], start: float, end: float, langevin_steps: int) -> dict:
    """Per-step wall times from the ``progress`` stamps (one after every step)."""
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    langevin, refine = gaps[:langevin_steps - 1], gaps[langevin_steps:]
    return {
        "setup_and_first_step_s": stamps[0] - start,
        "langevin_step_s": statistics.median(langevin) if langevin else None,
        "langevin_step_mean_s": statistics.fmean(langevin) if langevin else None,
        "snap_and_first_refine_step_s": (gaps[langevin_steps - 1]
                                         if len(gaps) >= langevin_steps else None),
        "refine_step_s": statistics.median(refine) if refine else None,
        "tail_s": end - stamps[-1],
        "total_s": end - start,
    }


def _GraphNodes(tensor: torch.Tensor) -> int:
    """Autograd nodes behind a tensor (what its backward walks)."""
    seen, stack = set(), [tensor.grad_fn]
    while stack:
        node = stack.pop()
        if node is None or node in seen:
            continue
        seen.add(node)
        stack.extend(next_node for next_node, _ in node.next_functions)
    return len(seen)


def BackwardByTerm(hand: HandModel, objects: GraspObjects, state: list[torch.Tensor],
                   contacts: torch.Tensor, weights, *, repeats: int = 5) -> dict[str, dict]:
    """Each energy term's backward alone, timed (median of ``repeats``), and its graph size.

    Each term's backward includes the kinematics it shares with the others, so the times
    do not add up to the total's.
    """
    state = [x.detach().requires_grad_(True) for x in state]
    p, r6, q18 = state
    terms = GraspEnergy(hand, objects, MatrixFromRot6d(r6), p, hand.ExpandActuated(q18),
                        contacts, weights)
    rows = {}
    for name, value in terms.items():
        if not value.requires_grad:
            continue
        seconds = []
        for _ in range(repeats):
            start = time.perf_counter()
            torch.autograd.grad(value.sum(), state, retain_graph=True, allow_unused=True)
            seconds.append(time.perf_counter() - start)
        rows[name] = {"backward_s": round(statistics.median(seconds), 5),
                      "graph_nodes": _GraphNodes(value)}
    return rows


def ProfileConfiguration(*, batch_size: int, threads: int, steps: int, refine_steps: int,
                         torch_profiler_steps: int, measure_grasps: int, seed: int,
                         repeats: int = 1, profile: bool = True) -> dict:
    """One configuration's step times, category split and top functions (module docstring).

    ``repeats`` timed runs give the step times (each run's median, then their median, and
    every run's in ``unprofiled_runs``); ``profile=False`` leaves out the cProfile and
    torch.profiler runs (a timing alone, as the A/B of two code versions needs).
    """
    torch.set_num_threads(threads)
    scenario = LoadPipelineScenario("Default")
    scene = MakePipelineScene(scenario.scene, seed=scenario.seed, warn=lambda _: None)
    config = ArmProposalConfig(len(scene.objects), batch_size=batch_size, steps=steps,
                               refine_steps=refine_steps).synthesis
    hand = HandModel()
    objects = GraspObjects(scene.Specs(), [o.X_WO for o in scene.objects])

    # Warm-up: the process's first synthesis costs about a second more (once, at the start
    # of its refinement); timed here, apart from the steps.
    warmup_start = time.perf_counter()
    Synthesize(hand, objects, seed=seed, config=dataclasses.replace(
        config, langevin_steps=2, refine_steps=1))
    warmup_s = time.perf_counter() - warmup_start

    runs = []
    for _ in range(repeats):
        stamps: list[float] = []
        cpu_stamps: list[float] = []

        def Stamp(step, energy):
            stamps.append(time.perf_counter())
            cpu_stamps.append(time.process_time())

        start, cpu_start = time.perf_counter(), time.process_time()
        result = Synthesize(hand, objects, seed=seed, config=config, progress=Stamp)
        end, cpu_end = time.perf_counter(), time.process_time()
        # The process's CPU time per step too: on a shared machine it counts less of the
        # time the process waited for a core.
        cpu = _StepTimes(cpu_stamps, cpu_start, cpu_end, config.langevin_steps)
        runs.append({**_StepTimes(stamps, start, end, config.langevin_steps),
                     "langevin_step_cpu_s": cpu["langevin_step_s"],
                     "refine_step_cpu_s": cpu["refine_step_s"]})
    step_times = {key: statistics.median(run[key] for run in runs) if runs[0][key] is not None
                  else None for key in runs[0]}
    accepted = int(result.accepted.sum())
    # The exact filter's cost grows with the accepted grasps, which the reduced budget
    # rarely yields: it measures ``measure_grasps`` chains marked accepted instead.
    marked = torch.zeros_like(result.accepted)
    marked[:measure_grasps] = True
    measure_start = time.perf_counter()
    measured = MeasureAccepted(hand, objects, scene, dataclasses.replace(
        result, accepted=marked), MakeProvenance("dfc", seed, "profile_synthesis",
                                                 raw=len(result.accepted)))
    measure_s = time.perf_counter() - measure_start

    report = {
        "batch_size": batch_size, "torch_threads": torch.get_num_threads(),
        "langevin_steps": config.langevin_steps, "refine_steps": config.refine_steps,
        "seed": seed, "objects": [o.name for o in scene.objects],
        "unprofiled": {**{k: (round(v, 4) if v is not None else None)
                          for k, v in step_times.items()},
                       "first_call_warmup_s": round(warmup_s, 4),
                       "accepted": accepted,
                       "measure_accepted_grasps": int(marked.sum()),
                       "measure_accepted_s": round(measure_s, 4),
                       "kept_after_exact_pn": len(measured)},
        "unprofiled_runs": [{k: (round(v, 5) if v is not None else None)
                             for k, v in run.items()} for run in runs],
    }
    report["backward_by_term"] = BackwardByTerm(
        hand, objects, [result.p_WH, Rot6dFromMatrix(result.R_WH), hand.Actuated(result.q)],
        result.contact_index, config.weights)
    if not profile:
        return report
    profiler = cProfile.Profile()
    profiled_start = time.perf_counter()
    profiler.enable()
    Synthesize(hand, objects, seed=seed, config=config)
    profiler.disable()
    profiled_wall = time.perf_counter() - profiled_start
    stats = pstats.Stats(profiler)
    split = SplitByCategory(stats)
    profiled_total = sum(s[2] for s in stats.stats.values())
    report.update({
        "profiled_wall_s": round(profiled_wall, 3),
        "profiled_total_s": round(profiled_total, 3),
        "profiler_inflation": round(profiled_wall / step_times["total_s"], 3),
        "split_s": {k: round(v, 4) for k, v in split.items()},
        "split_fraction": {k: round(v / profiled_total, 4) for k, v in split.items()},
        "top_cumulative": TopFunctions(stats, key=3),
        "top_self": TopFunctions(stats, key=2),
    })
    if torch_profiler_steps > 0:
        short = ArmProposalConfig(len(scene.objects), batch_size=batch_size,
                                  steps=torch_profiler_steps,
                                  refine_steps=max(torch_profiler_steps // 3, 1)).synthesis
        with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
            Synthesize(hand, objects, seed=seed, config=short)
        events = sorted(prof.key_averages(), key=lambda e: -e.self_cpu_time_total)
        total_us = sum(e.self_cpu_time_total for e in events)
        report["torch_profiler"] = {
            "langevin_steps": short.langevin_steps, "refine_steps": short.refine_steps,
            "self_cpu_total_s": round(total_us * 1e-6, 3),
            "top_ops_by_self_cpu": [{"op": e.key, "calls": e.count,
                                     "self_cpu_s": round(e.self_cpu_time_total * 1e-6, 4)}
                                    for e in events[:TOP_FUNCTIONS]]}
    return report


def main(argv: list[str] | None = None) -> dict:
    """Profiles every configuration and writes the report; returns it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-size", default=str(LoadPipelineScenario("Default").proposal
                                                   .batch_size),
                        help="comma-separated batch sizes (default: the main job's)")
    parser.add_argument("--threads", default=str(torch.get_num_threads()),
                        help="comma-separated torch thread counts")
    parser.add_argument("--steps", type=int, default=100, help="Langevin steps")
    parser.add_argument("--refine-steps", type=int, default=30, help="refinement steps")
    parser.add_argument("--torch-profiler-steps", type=int, default=10,
                        help="Langevin steps of the torch.profiler run (0: none)")
    parser.add_argument("--measure-grasps", type=int, default=8,
                        help="chains MeasureAccepted measures (the main job keeps about 10)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=1,
                        help="timed runs per configuration (their median)")
    parser.add_argument("--no-profile", action="store_true",
                        help="time only: no cProfile or torch.profiler run")
    parser.add_argument("--report", type=Path, required=True, help="the JSON report")
    args = parser.parse_args(argv)
    provenance = RunProvenance()
    initial_threads = torch.get_num_threads()
    configurations = []
    for batch_size in (int(b) for b in args.batch_size.split(",")):
        for threads in (int(t) for t in args.threads.split(",")):
            configurations.append(ProfileConfiguration(
                batch_size=batch_size, threads=threads, steps=args.steps,
                refine_steps=args.refine_steps, torch_profiler_steps=args.torch_profiler_steps,
                measure_grasps=args.measure_grasps, seed=args.seed, repeats=args.repeats,
                profile=not args.no_profile))
            print(json.dumps({k: configurations[-1].get(k) for k in
                              ("batch_size", "torch_threads", "unprofiled", "split_fraction")},
                             indent=1), flush=True)
    torch.set_num_threads(initial_threads)
    report = {"provenance": provenance, "cpu": provenance["machine"]["cpu"],
              "torch_threads_at_start": initial_threads,
              "categories": {**CATEGORIES, PYTHON_OVERHEAD: [], OTHER: []},
              "configurations": configurations}
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=1) + "\n")
    return report


if __name__ == "__main__":
    main()
