#!/usr/bin/env python3
"""Benchmark: synthesis throughput by worker count on the local pool and on Ray (scale curve).

    .venv/bin/python benchmarks/bench_ray_scale.py --local 1,2 --ray 1,2,4 --tasks 8 \\
        --batch-size 16 --steps 100 --out benchmarks/bench_ray_scale_DATE.json

For each back end and worker count it runs ``--tasks`` synthesis tasks of one combination
(``SynthesizeDataset``, rounds of ``workers`` tasks, the driver writing every shard, as
``apps/synthesize.py`` does) after a warm-up round that starts the workers (process spawn,
imports, the hand model), and records the timed part's wall time, tasks and chains per
second, the mean task time inside the workers, and the time to start the back end and warm
it. A Ray run starts its own local instance (``--ray-address local``: ``workers`` CPUs on
127.0.0.1) and stops it.

It also measures what a large cluster would load the driver with, for the projection in
``benchmarks/RESULTS.md``: the pickled size of one task's argument and of its result (what
crosses Ray's object store per task), and the driver's time to store one result
(``WriteShard``: compress, write, fsync, rename, re-read and rewrite the manifest) when the
manifest already lists 0 and ``--manifest-entries`` shards, alone and, as the driver stores
them, all the run's results in one ``WriteShards`` (one manifest rewrite).

The JSON holds the runs, the per-task sizes, the driver costs and ``provenance``
(``mgdrake.provenance``: commit, machine, load average at the start). Each run also records
the load average when it began: on a shared machine a run beside other jobs (load above 1
per core used) times the other jobs too.
"""

import argparse
import functools
import json
import os
import pickle
import tempfile
import time
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed

from mgdrake.dataset.store import MANIFEST_NAME, ReadManifest, WriteShard, WriteShards
from mgdrake.dataset.synthesis_tasks import (
    RunSynthesisTask,
    SynthesisTask,
    SynthesizeDataset,
)
from mgdrake.executor import LOCAL_RAY
from mgdrake.grasp.synthesis import SynthesisConfig
from mgdrake.make_executor import MakeExecutor
from mgdrake.provenance import RunProvenance, Stamped
from mgdrake.run_dir import AtomicWrite


def MeasureRun(backend: str, workers: int, *, objects: tuple[str, ...], tasks: int,
               config: SynthesisConfig, seed: int) -> tuple[dict, list]:
    """One back end at one worker count; returns (its figures, the timed tasks' outcomes)."""
    load = list(os.getloadavg())
    start = time.perf_counter()
    executor = MakeExecutor(workers=workers,
                            ray_address=LOCAL_RAY if backend == "ray" else None)
    started_s = time.perf_counter() - start
    outcomes = []
    try:
        # Warm-up: every worker starts (imports torch, Drake and the hand model) on tasks of
        # another seed, so the timed part measures the steady state.
        warm = [SynthesisTask(objects, seed + 1_000, b) for b in range(workers)]
        start = time.perf_counter()
        list(executor.Map(functools.partial(RunSynthesisTask, config=config), warm))
        warm_s = time.perf_counter() - start
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            SynthesizeDataset(Path(out), [objects], num=10**9, seed=seed, config=config,
                              executor=executor, max_batches=tasks,
                              on_outcome=outcomes.append)
            wall_s = time.perf_counter() - start
    finally:
        executor.Close()
    raw = sum(o.raw for o in outcomes)
    return {"backend": backend, "workers": workers, "tasks": len(outcomes),
            "load_at_start": [round(x, 2) for x in load], "start_s": round(started_s, 2),
            "warm_up_s": round(warm_s, 2), "wall_s": round(wall_s, 2),
            "tasks_per_s": round(len(outcomes) / wall_s, 4),
            "chains_per_s": round(tasks * config.batch_size / wall_s, 2),
            "raw_accepted": raw, "accepted": sum(o.accepted for o in outcomes),
            "task_s_mean": round(float(np.mean([o.seconds for o in outcomes])), 3)}, outcomes


def DriverCosts(outcomes: list, *, manifest_entries: int) -> dict:
    """Per-task object sizes and the driver's time to store a result (see the docstring)."""
    task = SynthesisTask(("cube",), 0, 0)
    result_bytes = [len(pickle.dumps(o)) for o in outcomes]
    costs = {"task_argument_bytes": len(pickle.dumps(task)),
             "result_bytes_mean": int(np.mean(result_bytes)),
             "result_bytes_max": int(np.max(result_bytes)),
             "records_per_result_mean": float(np.mean([o.accepted for o in outcomes]))}
    for entries in (0, manifest_entries):
        with tempfile.TemporaryDirectory() as out:
            out = Path(out)
            if entries:
                # A manifest that already lists `entries` shards (entries only: WriteShard
                # reads and rewrites the whole manifest, it opens only its own shard).
                WriteShard(out, "seed_entry", outcomes[0].batch)
                manifest = ReadManifest(out)
                entry = manifest["shards"].pop("seed_entry")
                manifest["shards"] = {f"fake_{i:07d}": entry for i in range(entries)}
                AtomicWrite(out / MANIFEST_NAME, json.dumps(manifest, indent=1,
                                                            sort_keys=True) + "\n")
            seconds = []
            for i, outcome in enumerate(outcomes):
                start = time.perf_counter()
                WriteShard(out, f"timed_{i:04d}", outcome.batch)
                seconds.append(time.perf_counter() - start)
            costs[f"driver_store_s_at_{entries}_entries"] = round(float(np.median(seconds)), 5)
            # The driver's way (SynthesizeDataset's ShardBuffer): every result that arrived
            # since the last write stored together, one manifest rewrite.
            start = time.perf_counter()
            WriteShards(out, [(f"batched_{i:04d}", o.batch) for i, o in enumerate(outcomes)])
            costs[f"driver_store_s_per_result_batched_{len(outcomes)}_at_{entries}_entries"] = (
                round((time.perf_counter() - start) / len(outcomes), 5))
            costs[f"manifest_bytes_at_{entries}_entries"] = (out / MANIFEST_NAME).stat().st_size
    return costs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--local", default="1,2", help="local pool worker counts")
    parser.add_argument("--ray", default="1,2,4", help="Ray worker counts (local instance)")
    parser.add_argument("--tasks", type=int, default=8,
                        help="timed tasks per run (a multiple of every worker count)")
    parser.add_argument("--objects", default="cube", help="the combination (comma-separated)")
    parser.add_argument("--config", type=Path,
                        help="SynthesisConfig YAML (e.g. looser acceptance filters, so that a "
                             "tiny budget stores records); --batch-size etc. override it")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--steps", type=int, default=100, help="Langevin steps per task")
    parser.add_argument("--refine-steps", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--manifest-entries", type=int, default=10_000,
                        help="manifest size at which the driver's store time is measured")
    parser.add_argument("--out", type=Path, required=True, help="the JSON report")
    args = parser.parse_args()
    started = RunProvenance()
    config = (yaml_load_typed(schema=SynthesisConfig, data=args.config.read_text())
              if args.config else SynthesisConfig())
    config.batch_size, config.langevin_steps = args.batch_size, args.steps
    config.refine_steps = args.refine_steps
    objects = tuple(o for o in args.objects.split(",") if o)
    runs, outcomes = [], []
    plan = ([("local", int(w)) for w in args.local.split(",") if w]
            + [("ray", int(w)) for w in args.ray.split(",") if w])
    for backend, workers in plan:
        run, outcomes = MeasureRun(backend, workers, objects=objects, tasks=args.tasks,
                                   config=config, seed=args.seed)
        print(json.dumps(run), flush=True)
        runs.append(run)
    report = Stamped({
        "budget": {"objects": list(objects), "tasks": args.tasks,
                   "config": str(args.config) if args.config else None,
                   "batch_size": args.batch_size, "langevin_steps": args.steps,
                   "refine_steps": args.refine_steps, "seed": args.seed},
        "runs": runs,
        "per_task": DriverCosts(outcomes, manifest_entries=args.manifest_entries),
        "note": "a timing taken beside other jobs (load above 1 per core used) is not a "
                "timing of this code alone",
    }, started=started)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps(report["per_task"], indent=1))


if __name__ == "__main__":
    main()
