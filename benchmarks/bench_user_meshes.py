#!/usr/bin/env python3
"""User meshes as a new user brings them: does each run, or is it refused with a clear error?

    .venv/bin/python benchmarks/bench_user_meshes.py --out benchmarks/data/user_meshes \
        --report benchmarks/bench_user_meshes_DATE.json
    .venv/bin/python benchmarks/bench_user_meshes.py --meshes-from pybullet-3.2.7.tar.gz \
        --check load --report benchmarks/bench_procedural_load_DATE.json

The meshes are ``mgdrake.objects.scan_shapes.UserMeshSet`` (a can just over the hand's
10 cm in metres and in millimetres, a ring, a bulb with a thin neck, a dense scan, parts
that overlap or lie apart, a surface that crosses itself), written as STL files to
``--out``; ``--meshes-from`` takes instead the ``random_urdfs/*/*.obj`` of a pybullet source
archive (``pip download --no-deps --no-binary :all: pybullet==3.2.7``), read in place.

``--check pipeline`` runs each alone through the pipeline as ``apps/plan_and_lift.py
--objects FILE --no-cameras --arm-trials 1 --rounds 1 --seed 1`` does, with a small DFC
budget (``--scenario_text``); ``--check load`` only loads it (validation, joining,
decimation: ``mgdrake.objects.scan.LoadUserMesh``) and chooses its scale. Each record says
where it stopped and why; an exception that is not one of mgdrake's errors is a crash.
"""

import argparse
import json
import sys
import tarfile
import time
import warnings
from pathlib import Path

from mgdrake.errors import MgdrakeError
from mgdrake.objects.scan import LoadUserMesh, MeshRepairWarning
from mgdrake.objects.scan_shapes import UserMeshSet
from mgdrake.pipeline.run import LoadPipelineScenario, RunPipeline
from mgdrake.pipeline.user_meshes import UserMeshScale
from mgdrake.provenance import RunProvenance

SMALL_BUDGET = "{proposal: {batch_size: 16, steps: 200, refine_steps: 50}}"


def WriteUserMeshSet(out: Path) -> list[Path]:
    """The generated meshes as STL files in ``out`` (in their units)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, (mesh, units) in UserMeshSet().items():
        path = out / f"{name}.stl"
        mesh.copy().apply_scale(units).export(path)
        paths.append(path)
    return paths


def ExtractProcedural(archive: Path, out: Path) -> list[Path]:
    """The ``random_urdfs/*/*.obj`` meshes of a pybullet source archive, extracted to ``out``."""
    with tarfile.open(archive) as tar:
        members = [m for m in tar.getmembers()
                   if "/random_urdfs/" in m.name and m.name.endswith(".obj")]
        tar.extractall(out, members=members, filter="data")
    return sorted(out / m.name for m in members)


def _Check(path: Path, check: str, scenario_text: str) -> dict:
    start = time.perf_counter()
    record = {"mesh": path.name}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MeshRepairWarning)
        try:
            if check == "load":
                LoadUserMesh(path)
                lines = []
                record["scale"] = UserMeshScale(str(path), warn=lines.append)
                record.update(stage="loaded", warnings_scale=lines)
            else:
                scenario = LoadPipelineScenario("Default", text=scenario_text)
                scenario.scene.objects = [str(path)]
                scenario.seed = 1
                scenario.selection.arm_trials, scenario.selection.rounds = 1, 1
                scenario.lift.cameras, scenario.lift.object_poses = False, "privileged"
                lines = []
                report = RunPipeline(scenario.Validate(), progress=lines.append)
                data = report.ToJson()
                record.update(stage=report.stage, success=bool(data["success"]),
                              error=report.error or "", timings_s=data.get("timings_s"),
                              log=[l for l in lines if "warning" in l])
        except MgdrakeError as e:
            record.update(stage="refused", error=f"{type(e).__name__}: {e}")
        except Exception as e:  # noqa: BLE001 - a crash is what this benchmark counts
            record.update(stage="crash", error=f"{type(e).__name__}: {e}")
    record["repairs"] = [str(w.message) for w in caught
                         if issubclass(w.category, MeshRepairWarning)]
    record["seconds"] = time.perf_counter() - start
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/data/user_meshes"),
                        help="where the meshes are written or extracted")
    parser.add_argument("--meshes-from", type=Path,
                        help="a pybullet source archive: check its random_urdfs meshes")
    parser.add_argument("--check", choices=("pipeline", "load"), default="pipeline")
    parser.add_argument("--scenario_text", default=SMALL_BUDGET,
                        help="YAML overrides of the Default scenario")
    parser.add_argument("--report", type=Path, required=True)
    args = parser.parse_args(argv)
    provenance = RunProvenance()
    paths = (ExtractProcedural(args.meshes_from, args.out) if args.meshes_from
             else WriteUserMeshSet(args.out))
    records = []
    for path in paths:
        records.append(_Check(path, args.check, args.scenario_text))
        r = records[-1]
        print(f"{r['mesh']}: {r['stage']}{' ' + r.get('error', '') if r.get('error') else ''}"
              f" ({r['seconds']:.1f} s)", file=sys.stderr)
    counts = {}
    for r in records:
        key = r["stage"] if r["stage"] != "done" else ("lifted" if r["success"] else "dropped")
        counts[key] = counts.get(key, 0) + 1
    report = {"provenance": provenance,
              "protocol": {"check": args.check, "meshes": str(args.meshes_from or "UserMeshSet"),
                           "scenario_text": args.scenario_text},
              "counts": counts, "records": records}
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=1, default=str))
    print(json.dumps(counts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
