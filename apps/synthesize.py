#!/usr/bin/env python3
"""Synthesises multi-object pre-grasps with DFC annealed Langevin into a Grasp'Em dataset.

    .venv/bin/python apps/synthesize.py --objects duck,cube --num 200 --seed 0 --out data/graspem
    .venv/bin/python apps/synthesize.py --all-combinations --split train --num 200 --out data/graspem

Work is split into independent (combination, seed, batch) tasks, each writing one shard;
re-running the same command after an interruption resumes without repeating or losing a
task. ``DIR/summary.json`` describes everything the directory holds, also after Ctrl-C or
SIGTERM (then with ``"interrupted": true`` and exit status 130), and its ``provenance`` entry
the run that wrote it (``mgdrake.provenance``, taken when that run began: a resumed run
stamps its own commit, machine load and command).

With ``--optimize``, the pre-grasp program (``mgdrake.grasp.program``) then refines every
accepted grasp: the solved ones go to ``DIR/optimized``, a Grasp'Em dataset of its own in
the same shard format (``mgdrake.dataset.program_tasks``), so ``DIR``'s shards are untouched,
and ``summary.json`` gains a "program" entry (solved fraction, PN, Q1 and Liu et al.'s Q1
``Q1_ddg`` before and after,
median seconds per grasp).

    .venv/bin/python apps/synthesize.py --objects duck,cube --num 20 --out data/graspem --optimize

``--ray-address ADDR|local|auto`` runs the tasks (and ``--optimize``'s grasps) as Ray tasks
(see the README); this process still writes every shard, the manifest and the summary, so
the same command stores the same records, and resumes, as on the local pool.

``--config FILE`` reads a ``SynthesisConfig`` YAML (``yaml_load_typed``: fields left out
keep their defaults, also inside ``weights`` and ``refine_weights``), e.g. the
non-default Q1-aligned energy of ``benchmarks/RESULTS.md``.
"""

import argparse
import json
import signal
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from tqdm import tqdm

from mgdrake.dataset.program_tasks import OptimizeDataset, ProgramSummary
from mgdrake.dataset.store import CompletedTasks, ReadDataset, ReadManifest, ReadShard
from mgdrake.dataset.synthesis_tasks import (
    AcceptedPerCombination,
    SynthesizeDataset,
    TrainingCombinations,
)
from mgdrake.errors import MgdrakeError
from mgdrake.executor import Executor
from mgdrake.grasp.metrics import DiversityDeg
from mgdrake.grasp.program import ProgramConfig
from mgdrake.grasp.synthesis import SynthesisConfig, SynthesisError
from mgdrake.provenance import RunProvenance, Stamped
from mgdrake.make_executor import AddRayAddressArgument, MakeExecutor
from mgdrake.typed_yaml import ReadConfigFile


def Summary(out_dir: Path, seconds: float) -> dict:
    """The directory's totals and quality figures (what summary.json holds)."""
    batches = ReadDataset(out_dir) if (out_dir / "manifest.json").exists() else []
    accepted = sum(len(b) for b in batches)
    # Per shard: a combination's merged batch keeps only one shard's provenance.
    raw = sum(int(ReadShard(out_dir / entry["file"]).provenance.get("raw", 0))
              for entry in ReadManifest(out_dir)["shards"].values()) if batches else 0
    q1 = np.concatenate([b.metrics["Q1"] for b in batches]) if batches else np.zeros(0)
    pn = np.concatenate([b.metrics["PN_mm"] for b in batches]) if batches else np.zeros(0)
    # Liu et al.'s Q1, over the grasps measured with it (NaN in shards written before it).
    q1_ddg = np.concatenate([b.metrics.get("Q1_ddg", np.full(len(b), np.nan))
                             for b in batches]) if batches else np.zeros(0)
    q1_ddg = q1_ddg[~np.isnan(q1_ddg)]
    joints = np.concatenate([b.q for b in batches]) if batches else np.zeros((0, 22))

    def Mean(x):
        return float(np.mean(x)) if len(x) else None

    return {"accepted": accepted, "raw": raw, "seconds": round(seconds, 2),
            "accept_rate": accepted / raw if raw else 0.0, "Q1_mean": Mean(q1),
            "Q1_ddg_mean": Mean(q1_ddg), "Q1_ddg_measured": len(q1_ddg),
            "PN_mm_mean": Mean(pn), "PN_mm_max": float(pn.max()) if len(pn) else None,
            "div_deg": DiversityDeg(joints) if len(joints) > 1 else None,
            "combinations": {"+".join(b.object_names): len(b) for b in batches}}


def run(*, combinations, num: int, seed: int, out: Path, config: SynthesisConfig,
        workers: int, max_batches: int, program: ProgramConfig | None = None,
        ray_address: str | None = None, executor: Executor | None = None) -> dict:
    """Runs tasks until every combination has ``num`` accepted grasps (or hits max_batches),
    then, when ``program`` is given, the pre-grasp program on every accepted grasp.

    The tasks run on ``executor`` if given (it is closed at the end), else on
    ``MakeExecutor(workers=workers, ray_address=ray_address)``; this process writes every
    shard and the manifest."""
    if num < 1:
        raise SynthesisError(f"--num must be at least 1, got {num}")
    out.mkdir(parents=True, exist_ok=True)
    start, started = time.perf_counter(), RunProvenance()
    # The bar starts at what the directory already holds, so a resumed run shows what is left.
    counts = AcceptedPerCombination(out) if (out / "manifest.json").exists() else {}
    held = sum(min(num, counts.get(tuple(c), (0, 0))[0]) for c in combinations)
    executor = executor or MakeExecutor(workers=workers, ray_address=ray_address)
    progress = tqdm(total=num * len(combinations), initial=held, unit="grasp",
                    desc="accepted")

    def Shown(outcome) -> None:
        progress.update(outcome.accepted)
        progress.set_postfix(last=f"{outcome.accepted}/{outcome.raw}")

    interrupted, sigterm = False, None
    try:
        SynthesizeDataset(out, combinations, num=num, seed=seed, config=config,
                          executor=executor, max_batches=max_batches, on_outcome=Shown)
    except (KeyboardInterrupt, BrokenProcessPool):
        # Ctrl-C or SIGTERM (to this process, or to its group: then the workers end first and
        # the pool breaks): the finished shards are kept; the running tasks are lost and are
        # redone by the next run. A repeated SIGTERM must not stop the summary (the caller's
        # handler comes back once it is written).
        sigterm = signal.signal(signal.SIGTERM, signal.SIG_IGN)
        interrupted = True
    finally:
        if interrupted:
            executor.Terminate()
        progress.close()
    try:
        return _Finish(out, start, started=started, interrupted=interrupted, program=program,
                       executor=executor)
    finally:
        executor.Close()
        if sigterm is not None:
            signal.signal(signal.SIGTERM, sigterm)


def _Finish(out: Path, start: float, *, started: dict, interrupted: bool,
            program: ProgramConfig | None, executor: Executor) -> dict:
    """The pre-grasp program on ``executor`` (unless interrupted), then ``summary.json``,
    stamped with ``started`` (the ``RunProvenance`` taken when this run began); returns it."""
    if interrupted:
        # The signal may have landed inside a shard write (with one worker it runs here):
        # adopt a shard renamed before its manifest entry, so the summary and the directory
        # agree, as a resumed run would.
        CompletedTasks(out)
    if program is not None and not interrupted:
        OptimizeDataset(out, config=program, executor=executor,
                        progress=lambda key, n, solved: print(
                            f"program: {key}: {solved}/{n} solved", file=sys.stderr))
    summary = Summary(out, time.perf_counter() - start)
    summary["interrupted"] = interrupted
    if program is not None and not interrupted:
        summary["program"] = ProgramSummary(out)
    summary = Stamped(summary, started=started)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def _Interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--objects", help="comma-separated registry names or mesh paths")
    group.add_argument("--all-combinations", action="store_true",
                       help="every single object and pair of the --split objects")
    parser.add_argument("--split", default="train", help="object split for --all-combinations")
    parser.add_argument("--num", type=int, default=200, help="accepted grasps per combination")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, help="dataset directory")
    parser.add_argument("--config", type=Path,
                        help="SynthesisConfig YAML (default: SynthesisConfig()); --batch-size, "
                             "--steps and --refine-steps override it when given")
    parser.add_argument("--batch-size", type=int,
                        help=f"parallel chains (default {SynthesisConfig.batch_size})")
    parser.add_argument("--steps", type=int, help="annealed Langevin steps per batch "
                        f"(default {SynthesisConfig.langevin_steps})")
    parser.add_argument("--refine-steps", type=int,
                        help=f"refinement steps (default {SynthesisConfig.refine_steps})")
    parser.add_argument("--workers", type=int, default=1,
                        help="parallel worker processes; with --ray-address, the tasks per "
                             "combination in each round (and a 'local' instance's CPUs)")
    AddRayAddressArgument(parser, what="the synthesis and --optimize tasks")
    parser.add_argument("--max-batches", type=int, default=1000,
                        help="give up on a combination after this many batches")
    parser.add_argument("--optimize", action="store_true",
                        help="refine every accepted grasp with the pre-grasp program "
                             "(solved grasps go to OUT/optimized)")
    parser.add_argument("--program-config", type=Path,
                        help="ProgramConfig YAML for --optimize (default: ProgramConfig())")
    args = parser.parse_args(argv)
    try:
        combinations = (TrainingCombinations(args.split) if args.all_combinations
                        else [tuple(o for o in args.objects.split(",") if o)])
        try:
            config = (yaml_load_typed(schema=SynthesisConfig, data=args.config.read_text())
                      if args.config else SynthesisConfig())
        except (OSError, RuntimeError) as e:
            raise SynthesisError(f"cannot read the synthesis config {args.config}: {e}") from e
        for name, value in (("batch_size", args.batch_size), ("langevin_steps", args.steps),
                            ("refine_steps", args.refine_steps)):
            if value is not None:
                setattr(config, name, value)
        program = None
        if args.optimize:
            program = (ProgramConfig.from_yaml(ReadConfigFile(args.program_config))
                       if args.program_config else ProgramConfig())
        summary = run(combinations=combinations, num=args.num, seed=args.seed, out=args.out,
                      config=config, workers=args.workers, max_batches=args.max_batches,
                      program=program, ray_address=args.ray_address)
    except MgdrakeError as e:
        print(f"synthesize: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # before the first task started: nothing to summarise
        print("synthesize: interrupted before any task ran", file=sys.stderr)
        return 130
    print(json.dumps({k: v for k, v in summary.items()
                      if k not in ("combinations", "provenance")}))
    return 130 if summary["interrupted"] else 0


if __name__ == "__main__":
    # SIGTERM (kill, a job scheduler) stops like Ctrl-C: summary.json still describes the
    # directory, so a background run can be stopped at any time.
    signal.signal(signal.SIGTERM, _Interrupt)
    sys.exit(main())
