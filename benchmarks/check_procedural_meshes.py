#!/usr/bin/env python3
"""Check: every one of pybullet's 1000 procedural meshes runs through ``apps/plan_and_lift.py``
or is refused at load with a clear error; nothing crashes.

    .venv/bin/python benchmarks/check_procedural_meshes.py --archive pybullet-3.2.7.tar.gz \\
        --out DIR --workers 2 [--limit N] [--report benchmarks/check_procedural_meshes_DATE.json]

The archive (``mgdrake.objects.pybullet_archive``: fetched once with pip, sha256 checked) is
extracted to ``DIR/src``. Each mesh is passed by its path, as a user would pass a scan, to
``apps/plan_and_lift.py`` in its own process, with a small synthesis budget (``--steps``,
``--refine-steps``), the first reachable candidate (no arm trials, one round) and no cameras.
The meshes are about 8 mm across in their files (the app refuses them as too small, with a
message that says to rescale), so each gets the ``--scale`` that makes its largest extent
``--size-cm``, as a user would pass it; the app then decomposes it, proposes, plans the
reach and lifts. Each outcome is one of:

- ``lifted`` / ``dropped``: it ran through (exit 0 / 1, with its report);
- ``refused``: a clear error before any proposal (exit 2 at the scene stage: the mesh was
  not loadable, with the app's one-line message);
- ``no_pregrasp`` / ``no_reach``: it loaded, and the pipeline said at which stage it found
  nothing (exit 2);
- ``crash``: anything else (another exit status, a Python traceback, no report), with the
  end of its standard error; ``timeout``: it ran past ``--timeout`` seconds.

Every mesh's record is written to ``DIR/records/NNN.json`` as it finishes, and a rerun skips
the meshes that have one (the check resumes across sessions). The report counts the
outcomes and lists every crash and refusal reason, with ``provenance``.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import trimesh

import mgdrake
from mgdrake.objects.pybullet_archive import SHA256, ExtractMeshes
from mgdrake.provenance import RunProvenance, Stamped
from mgdrake.run_dir import AtomicWrite

OUTCOMES = ("lifted", "dropped", "refused", "no_pregrasp", "no_reach", "crash", "timeout")
APP = mgdrake.REPO_ROOT / "apps" / "plan_and_lift.py"
# The report's stage of an exit-2 run -> its outcome (scenario/scene: refused at load).
_STAGE_OUTCOMES = {"scenario": "refused", "scene": "refused", "propose": "no_pregrasp",
                   "reach": "no_reach"}


def Outcome(exit_status: int | None, report: dict | None, stderr: str) -> str:
    """The outcome of one app run (see the module docstring); None exit status: timed out."""
    if exit_status is None:
        return "timeout"
    if "Traceback (most recent call last)" in stderr or report is None:
        return "crash"
    if exit_status in (0, 1) and report.get("stage", "done") == "done":
        return "lifted" if exit_status == 0 else "dropped"
    if exit_status == 2:
        return _STAGE_OUTCOMES.get(report.get("stage"), "crash")
    return "crash"


def CheckMesh(mesh: Path, *, out_dir: Path, size_m: float, steps: int, refine_steps: int,
              seed: int, timeout_s: float) -> dict:
    """Runs the app on one mesh, rescaled to ``size_m`` across; returns its record."""
    report_path = out_dir / "reports" / f"{mesh.stem}.json"
    report_path.unlink(missing_ok=True)
    # The file's own extent (a mesh trimesh cannot read is the app's to refuse: scale 1).
    try:
        scale = size_m / float(trimesh.load(mesh, force="mesh").extents.max())
    except (ValueError, IndexError, AttributeError):
        scale = 1.0
    command = [sys.executable, str(APP), "--objects", str(mesh), "--scale", f"{scale:.6g}",
               "--seed", str(seed),
               "--arm-trials", "0", "--rounds", "1", "--no-cameras",
               "--scenario_text", f"{{proposal: {{steps: {steps}, refine_steps: "
                                  f"{refine_steps}}}}}", "--report", str(report_path)]
    start = time.perf_counter()
    try:
        # One torch thread: the workers share the cores.
        run = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s,
                             env={**os.environ, "MGDRAKE_TORCH_THREADS": "1"})
        exit_status, stderr = run.returncode, run.stderr
    except subprocess.TimeoutExpired as e:
        stderr = e.stderr.decode(errors="replace") if isinstance(e.stderr, bytes) else ""
        exit_status = None
    report = json.loads(report_path.read_text()) if report_path.exists() else None
    outcome = Outcome(exit_status, report, stderr)
    errors = [line for line in stderr.splitlines() if "plan_and_lift: error:" in line]
    return {
        "mesh": mesh.parent.name, "scale": scale, "outcome": outcome,
        "exit_status": exit_status,
        "seconds": time.perf_counter() - start,
        "stage": (report or {}).get("stage", "done" if report else None),
        "error": errors[-1].split("error: ", 1)[1] if errors else "",
        "heights_m": (report or {}).get("object_heights_m"),
        "stderr_tail": stderr[-2000:] if outcome in ("crash", "timeout") else "",
    }


def Summarise(records: list[dict]) -> dict:
    """Counts per outcome, and the refusal reasons and crashes by mesh."""
    counts = {o: sum(r["outcome"] == o for r in records) for o in OUTCOMES}
    return {"meshes": len(records), "counts": counts,
            "refused": {r["mesh"]: r["error"] for r in records if r["outcome"] == "refused"},
            "crashes": {r["mesh"]: r["stderr_tail"][-500:] for r in records
                        if r["outcome"] in ("crash", "timeout")},
            "seconds_total": sum(r["seconds"] for r in records)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archive", type=Path, required=True,
                        help="the pybullet source archive (mgdrake.objects.pybullet_archive)")
    parser.add_argument("--out", type=Path, required=True,
                        help="extracted meshes, per-mesh records and reports (resumes)")
    parser.add_argument("--workers", type=int, default=2, help="app processes at once")
    parser.add_argument("--limit", type=int, default=0, help="check the first N meshes only")
    parser.add_argument("--size-cm", type=float, default=6.5,
                        help="each mesh's largest extent after its --scale [cm]")
    parser.add_argument("--steps", type=int, default=100, help="DFC Langevin steps")
    parser.add_argument("--refine-steps", type=int, default=25, help="DFC refinement steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=1200.0, help="seconds per mesh")
    parser.add_argument("--report", type=Path, help="the summary JSON")
    args = parser.parse_args(argv)
    started = RunProvenance()
    meshes, _ = ExtractMeshes(args.archive, args.out / "src")
    if args.limit:
        meshes = meshes[:args.limit]
    records_dir = args.out / "records"
    (args.out / "reports").mkdir(parents=True, exist_ok=True)
    records_dir.mkdir(parents=True, exist_ok=True)
    todo = [m for m in meshes if not (records_dir / f"{m.stem}.json").exists()]
    print(f"{len(meshes) - len(todo)} of {len(meshes)} meshes checked before; running "
          f"{len(todo)}", file=sys.stderr)

    def Check(mesh: Path) -> dict:
        record = CheckMesh(mesh, out_dir=args.out, size_m=args.size_cm / 100, steps=args.steps,
                           refine_steps=args.refine_steps, seed=args.seed,
                           timeout_s=args.timeout)
        # Which code made it, as every per-item record here says (a resumed run may span commits).
        record["provenance"] = {k: started[k] for k in ("commit", "dirty", "date")}
        AtomicWrite(records_dir / f"{mesh.stem}.json", json.dumps(record, indent=1))
        print(f"{mesh.stem}: {record['outcome']} ({record['seconds']:.0f} s) "
              f"{record['error'][:120]}", file=sys.stderr, flush=True)
        return record

    with ThreadPoolExecutor(max_workers=max(1, args.workers)) as pool:
        list(pool.map(Check, todo))
    records = [json.loads((records_dir / f"{m.stem}.json").read_text()) for m in meshes]
    summary = Summarise(records)
    print(json.dumps(summary["counts"]))
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        AtomicWrite(args.report, json.dumps(Stamped({
            "protocol": {"size_cm": args.size_cm, "steps": args.steps, "refine_steps": args.refine_steps,
                         "seed": args.seed, "timeout_s": args.timeout, "limit": args.limit,
                         "archive_sha256": SHA256},
            "summary": summary, "records": records}, started=started), indent=1))
        print(f"wrote {args.report}", file=sys.stderr)
    return 1 if summary["counts"]["crash"] or summary["counts"]["timeout"] else 0


if __name__ == "__main__":
    sys.exit(main())
