"""The pre-grasp program over a Grasp'Em dataset: one optimised shard per source shard.

``OptimizeDataset(source, target)`` runs ``program.OptimizePreGrasps`` on every grasp of every
shard of the ``source`` dataset and writes, under the same task key in the ``target``
dataset (by default ``SOURCE/optimized``, a dataset of its own, in the same shard format),
the grasps the program solved. The source is never modified, so its shards, manifest and
summary stay exactly as synthesis wrote them. Each optimised shard holds:

- the refined palm pose, joints and contacts (stored where they touch, as synthesis does);
- metrics ``Q1``, ``Q1_ddg`` (Liu et al.'s Q1), ``PN_mm``, ``contact_ratio`` after the
  program, the same four measured on the warm start as ``Q1_before``, ``Q1_ddg_before``,
  ``PN_mm_before``, ``contact_ratio_before``, and
  ``program_seconds`` (setup and solve, per grasp);
- the program's energies (``force_closure``, ``contact_attraction``, ``total``);
- provenance: the source shard's, with ``method`` "<source method>+program",
  ``program_attempted`` and ``program_solved`` counts and ``program_seconds_all`` (a JSON
  list of every attempt's seconds, failures included).

A re-run skips the task keys already in the target's manifest, so an interrupted run
resumes. The grasps run on local processes or on an ``Executor``'s workers (Ray tasks); the
shards are written here, by the driver, only. ``ProgramSummary`` reduces the target to the figures of ``summary.json``'s
"program" entry.
"""

import json
from pathlib import Path

import numpy as np

from mgdrake.dataset.store import (
    CompletedTasks,
    GraspBatch,
    ReadManifest,
    ReadShard,
    WriteShard,
)
from mgdrake.executor import Executor
from mgdrake.grasp.pregrasp import PreGraspsFromBatch
from mgdrake.grasp.program import OptimizePreGrasps, ProgramConfig, ProgramResult
from mgdrake.hand.hand_model import HandModel

OPTIMIZED_DIR = "optimized"
_METRICS = ("Q1", "Q1_ddg", "PN_mm", "contact_ratio")


def _Pose7(X) -> np.ndarray:
    q = X.rotation().ToQuaternion()
    return np.concatenate([X.translation(), [q.w(), q.x(), q.y(), q.z()]])


def OptimizedBatch(source: GraspBatch, results: list[ProgramResult],
                   link_names: list[str]) -> GraspBatch:
    """The solved grasps of one source batch as a GraspBatch (see the module docstring)."""
    solved = [i for i, r in enumerate(results) if r.success]
    link_index = {name: i for i, name in enumerate(link_names)}
    pregrasps = [results[i].pregrasp for i in solved]
    N, O, K = len(solved), source.num_objects, source.num_contacts
    seconds = [r.seconds.get("setup", 0.0) + r.seconds.get("solve", 0.0) for r in results]
    metrics = {m: np.array([p.metrics[m] for p in pregrasps]) for m in _METRICS}
    metrics.update({f"{m}_before": np.array([results[i].metrics_before[m] for i in solved])
                    for m in _METRICS})
    metrics["program_seconds"] = np.array([seconds[i] for i in solved])
    provenance = dict(source.provenance)
    provenance.update({"method": f"{source.provenance.get('method', 'start')}+program",
                       "program_attempted": len(results), "program_solved": N,
                       "program_seconds_all": json.dumps([round(s, 4) for s in seconds])})
    return GraspBatch(
        object_names=list(source.object_names), object_scales=source.object_scales,
        X_WO=source.X_WO[solved], X_WH=np.array([_Pose7(p.X_WH) for p in pregrasps]).reshape(N, 7),
        q=np.array([p.q for p in pregrasps]).reshape(N, 22),
        contact_link=np.array([[[link_index[l] for l in c.links] for c in p.contacts]
                               for p in pregrasps], dtype=np.int64).reshape(N, O, K),
        contact_p_L=np.array([[c.p_L for c in p.contacts] for p in pregrasps]).reshape(N, O, K, 3),
        contact_candidate=source.contact_candidate[solved],
        energies={k: np.array([p.energies[k] for p in pregrasps])
                  for k in ("force_closure", "contact_attraction", "total")},
        metrics=metrics, provenance=provenance)


def OptimizeDataset(source_dir: Path, target_dir: Path | None = None, *,
                    config: ProgramConfig = ProgramConfig(), workers: int = 1,
                    progress=None, executor: Executor | None = None) -> Path:
    """Runs the program on every grasp of a dataset; writes the solved ones to ``target_dir``.

    Args:
        source_dir: a Grasp'Em dataset (e.g. written by ``apps/synthesize.py``).
        target_dir: where the optimised dataset goes (default ``source_dir/optimized``).
        config: program settings (``measure`` is forced on: the shards record metrics).
        workers: parallel processes (when no ``executor`` is given).
        progress: optional callable(task_key, attempted, solved) after each shard.
        executor: runs the program's grasps (e.g. as Ray tasks) for every shard; left open.
            Either way this process writes every target shard and the manifest.

    Returns:
        The target directory.
    """
    source_dir = Path(source_dir)
    target_dir = Path(target_dir) if target_dir is not None else source_dir / OPTIMIZED_DIR
    target_dir.mkdir(parents=True, exist_ok=True)
    config = ProgramConfig(**{**vars(config), "measure": True})
    link_names = HandModel().link_names
    done = CompletedTasks(target_dir) if (target_dir / "manifest.json").exists() else set()
    source_done = CompletedTasks(source_dir)
    for key, entry in sorted(ReadManifest(source_dir)["shards"].items()):
        if key in done or key not in source_done:
            continue
        batch = ReadShard(source_dir / entry["file"])
        results = OptimizePreGrasps(PreGraspsFromBatch(batch, link_names), config=config,
                                    workers=workers, executor=executor) if len(batch) else []
        WriteShard(target_dir, key, OptimizedBatch(batch, results, link_names))
        if progress:
            progress(key, len(results), sum(r.success for r in results))
    return target_dir


def ProgramSummary(source_dir: Path, target_dir: Path | None = None) -> dict:
    """summary.json's "program" entry: before over every attempted grasp, after over the
    solved ones.

    Returns:
        {"attempted", "solved_fraction", "PN_mm_mean_before", "PN_mm_mean_after",
        "PN_mm_max_after", "PN_mm_fraction_le_0.5_after", "Q1_mean_before", "Q1_mean_after",
        "Q1_ddg_mean_before", "Q1_ddg_mean_after" (over the grasps measured with it),
        "seconds_per_grasp_median"} (None where there is nothing to average).
    """
    source_dir = Path(source_dir)
    target_dir = Path(target_dir) if target_dir is not None else source_dir / OPTIMIZED_DIR
    before = {m: [] for m in ("Q1", "Q1_ddg", "PN_mm")}
    after = {m: [] for m in ("Q1", "Q1_ddg", "PN_mm")}
    attempted, solved, seconds = 0, 0, []
    source = ReadManifest(source_dir)["shards"]
    target = ReadManifest(target_dir)["shards"] if (target_dir / "manifest.json").exists() else {}
    for key, entry in target.items():
        batch = ReadShard(target_dir / entry["file"])
        original = ReadShard(source_dir / source[key]["file"])
        for m in before:
            # Q1_ddg is NaN (not computed) in shards written before it was measured.
            before[m].append(original.metrics.get(m, np.full(len(original), np.nan)))
            after[m].append(batch.metrics.get(m, np.full(len(batch), np.nan)))
        attempted += int(batch.provenance["program_attempted"])
        solved += int(batch.provenance["program_solved"])
        seconds += json.loads(str(batch.provenance["program_seconds_all"]))

    def Reduce(values, op):
        values = np.concatenate(values) if values else np.zeros(0)
        values = values[~np.isnan(values)]
        return float(op(values)) if len(values) else None

    return {"attempted": attempted, "solved_fraction": solved / attempted if attempted else None,
            "PN_mm_mean_before": Reduce(before["PN_mm"], np.mean),
            "PN_mm_mean_after": Reduce(after["PN_mm"], np.mean),
            "PN_mm_max_after": Reduce(after["PN_mm"], np.max),
            "PN_mm_fraction_le_0.5_after": Reduce(after["PN_mm"], lambda v: np.mean(v <= 0.5)),
            "Q1_mean_before": Reduce(before["Q1"], np.mean),
            "Q1_mean_after": Reduce(after["Q1"], np.mean),
            "Q1_ddg_mean_before": Reduce(before["Q1_ddg"], np.mean),
            "Q1_ddg_mean_after": Reduce(after["Q1_ddg"], np.mean),
            "seconds_per_grasp_median": float(np.median(seconds)) if seconds else None}


__all__ = ["OPTIMIZED_DIR", "OptimizeDataset", "OptimizedBatch", "ProgramSummary"]
