"""Synthesis as independent tasks: one ``(object combination, seed, batch)`` per shard.

Each task samples its own tabletop placement, runs ``Synthesize`` on it, measures the
accepted grasps exactly (``metrics.GraspMetrics``) and writes them as one Grasp'Em shard.
Tasks share nothing, so a process pool runs them locally (and the same function can be
shipped to Ray workers); a run killed at any point resumes by skipping the tasks already in
the manifest.
"""

import itertools
import os
import time
from dataclasses import dataclass

import numpy as np
import torch
from pydrake.all import RotationMatrix

from mgdrake.grasp.dataset import (
    CompletedTasks,
    GraspBatch,
    MakeProvenance,
    ReadManifest,
    TaskKey,
    WriteShard,
)
from mgdrake.grasp.energy import GraspObjects, RolledContacts
from mgdrake.grasp.metrics import GraspMetrics
from mgdrake.grasp.pregrasp import PreGrasp, PreGraspsFromBatch
from mgdrake.grasp.synthesis import (
    InitialGrasps,
    SynthesisConfig,
    SynthesisError,
    SynthesisResult,
    Synthesize,
)
from mgdrake.hand.hand_model import HandModel
from mgdrake.objects import GetObjectSpec, ObjectNames
from mgdrake.scene import SampleTabletopScene, TabletopScene
from mgdrake.torch_threads import UseTorchThreads

# mm: the exact penetration above which an accepted grasp is dropped (see AcceptedBatch). Of
# the first 2471 Grasp'Em grasps, 8 exceeded 2 mm and 3 exceeded 3 mm (median 0.50, p99 1.5).
MAX_EXACT_PN_MM = 3.0


@dataclass(frozen=True)
class SynthesisTask:
    """One unit of work: a batch of chains on one sampled placement of ``objects``."""

    objects: tuple[str, ...]
    seed: int
    batch: int

    @property
    def key(self) -> str:
        return TaskKey(list(self.objects), self.seed, self.batch)

    @property
    def task_seed(self) -> int:
        # Distinct, reproducible seeds per (seed, batch); the combination enters via the key.
        return (self.seed * 1_000_003 + self.batch) % (2**31 - 1)


def TrainingCombinations(split: str = "train", *, max_objects: int = 2) -> list[tuple[str, ...]]:
    """Single objects and pairs (same-object pairs included) of a split's objects."""
    names = ObjectNames(split=split)
    combos: list[tuple[str, ...]] = []
    for n in range(1, max_objects + 1):
        combos += list(itertools.combinations_with_replacement(names, n))
    return combos


_HAND: HandModel | None = None


def _Hand() -> HandModel:
    global _HAND
    if _HAND is None:
        _HAND = HandModel()
    return _HAND


def _Pose7(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 3, 3), (N, 3) -> (N, 7) poses [x, y, z, qw, qx, qy, qz]."""
    quaternions = [RotationMatrix(r).ToQuaternion() for r in R]
    wxyz = np.array([[x.w(), x.x(), x.y(), x.z()] for x in quaternions]).reshape(-1, 4)
    return np.concatenate([np.asarray(p).reshape(-1, 3), wxyz], axis=1)


def AcceptedBatch(hand: HandModel, objects: GraspObjects, scene: TabletopScene,
                  result: SynthesisResult, provenance: dict, *,
                  max_pn_mm: float = MAX_EXACT_PN_MM) -> GraspBatch:
    """The accepted grasps of a synthesis result, measured exactly, as a ``GraspBatch``.

    Contacts are stored where they touch (rolled on their capsules, ``RolledContacts``), in
    the frames of their links. Grasps that pass the energy filters but whose exact
    penetration (``penetration.PN_mm``) exceeds ``max_pn_mm`` are dropped: the energies sample
    the hand's surface, and thin parts of an object can slip between the samples (a bulb
    grasp with an exact PN of 14 mm passed them). The provenance counts them under
    ``"rejected_exact_pn"``.

    Args:
        hand: the hand model synthesis used.
        objects: the scene's objects as synthesis saw them.
        scene: the scene (names, scales, poses).
        result: what ``Synthesize`` returned.
        provenance: the batch's provenance (``MakeProvenance``).
        max_pn_mm: the largest exact penetration kept [mm].
    """
    specs = scene.Specs()
    X_WO = [o.X_WO for o in scene.objects]
    keep = result.accepted.nonzero().flatten()
    R, p, q = (result.R_WH[keep].double().numpy(), result.p_WH[keep].double().numpy(),
               result.q[keep].double().numpy())
    contacts = result.contact_index[keep].numpy()
    N, O, K = contacts.shape
    candidates = hand.contact_candidates_L
    link_index = np.array([hand.kinematics.link_index[l] for l in candidates.link])
    contact_p_L = np.zeros((N, O, K, 3))
    if N:
        with torch.no_grad():
            R_WL, p_WL = hand.LinkPoses(result.R_WH[keep], result.p_WH[keep], result.q[keep])
            x = RolledContacts(hand, objects, R_WL, p_WL, result.contact_index[keep])[0]
            links = torch.as_tensor(link_index[contacts])
            rows = torch.arange(N)[:, None, None]
            contact_p_L = torch.einsum("nokji,nokj->noki", R_WL[rows, links],
                                       x - p_WL[rows, links]).double().numpy()
        # The shards keep Q1, PN and the contact ratio (benchmarks/measure_dataset.py
        # measures Q1 in the paper's convention from the records).
        metrics = GraspMetrics(hand, R, p, q, x.double().numpy(), specs, X_WO, paper_q1=False)
    else:
        metrics = {"Q1": np.zeros(0), "PN_mm": np.zeros(0), "contact_ratio": np.zeros(0)}
    ok = np.asarray(metrics["PN_mm"], float) <= max_pn_mm
    provenance = dict(provenance, rejected_exact_pn=int((~ok).sum()))
    keep, R, p, q, contacts, contact_p_L = keep[torch.as_tensor(ok)], R[ok], p[ok], q[ok], contacts[ok], \
        contact_p_L[ok]
    metrics = {k: np.asarray(metrics[k], float)[ok] for k in ("Q1", "PN_mm", "contact_ratio")}
    N = len(keep)
    object_pose = _Pose7(np.stack([X.rotation().matrix() for X in X_WO]),
                         np.stack([X.translation() for X in X_WO]))
    return GraspBatch(
        object_names=[o.name for o in scene.objects],
        object_scales=np.array([s.scale for s in specs]),
        X_WO=np.broadcast_to(object_pose, (N, O, 7)).copy(),
        X_WH=_Pose7(R, p),
        q=q,
        contact_link=link_index[contacts],
        contact_p_L=contact_p_L,
        contact_candidate=contacts,
        energies={k: v[keep].double().numpy() for k, v in result.energies.items()},
        metrics=metrics,
        provenance=provenance,
    )


def SynthesizePreGrasps(hand: HandModel, scene: TabletopScene, *, seed: int,
                        config: SynthesisConfig, method: str, task_key: str,
                        initial: InitialGrasps | None = None) -> list[PreGrasp]:
    """One synthesis batch on a scene, as the accepted grasps' PreGrasp records.

    Args:
        hand: the hand model.
        scene: the objects and their poses.
        seed: the synthesis seed.
        config: the synthesis settings (``config.batch_size`` chains unless ``initial``).
        method: the provenance's method (e.g. "dfc").
        task_key: the provenance's task key.
        initial: the chains' starting grasps (``Synthesize``), or None to draw them.

    Returns:
        The accepted grasps, measured exactly (``AcceptedBatch``).
    """
    objects = GraspObjects(scene.Specs(), [o.X_WO for o in scene.objects])
    result = Synthesize(hand, objects, seed=seed, config=config, initial=initial)
    batch = AcceptedBatch(hand, objects, scene, result, MakeProvenance(
        method, seed, task_key, raw=int(len(result.accepted))))
    return PreGraspsFromBatch(batch, hand.link_names)


def RunSynthesisTask(task: SynthesisTask, *, out_dir, config: SynthesisConfig) -> dict:
    """Runs one task and writes its shard (accepted grasps only; possibly empty).

    Returns:
        {"key", "raw", "accepted", "seconds"}.
    """
    UseTorchThreads()
    start = time.perf_counter()
    hand = _Hand()
    scene = SampleTabletopScene(list(task.objects), seed=task.task_seed)
    objects = GraspObjects(scene.Specs(), [o.X_WO for o in scene.objects])
    result = Synthesize(hand, objects, seed=task.task_seed, config=config)
    batch = AcceptedBatch(hand, objects, scene, result, MakeProvenance(
        "dfc", task.seed, task.key, batch=task.batch, task_seed=task.task_seed,
        raw=int(len(result.accepted))))
    WriteShard(out_dir, task.key, batch)
    return {"key": task.key, "raw": int(len(result.accepted)), "accepted": len(batch),
            "seconds": time.perf_counter() - start}


def AcceptedPerCombination(out_dir) -> dict[tuple[str, ...], tuple[int, int]]:
    """(accepted records, tasks) per object combination in a dataset directory."""
    counts: dict[tuple[str, ...], tuple[int, int]] = {}
    if not os.path.isdir(out_dir):
        return counts
    done = CompletedTasks(out_dir)
    for key, entry in ReadManifest(out_dir)["shards"].items():
        if key in done:
            combo = tuple(entry["object_names"])
            records, tasks = counts.get(combo, (0, 0))
            counts[combo] = (records + entry["records"], tasks + 1)
    return counts


def NextTasks(combinations: list[tuple[str, ...]], *, seed: int, target: int, out_dir,
              max_batches: int, per_combination: int = 1) -> list[SynthesisTask]:
    """Up to ``per_combination`` more tasks for each combination short of ``target`` grasps.

    Batch numbers continue after the tasks already done, so re-running the same command
    resumes where it stopped and never repeats a task.
    """
    for combo in combinations:
        for name in combo:
            GetObjectSpec(name)  # unknown names fail here, before any work starts
    counts = AcceptedPerCombination(out_dir)
    tasks = []
    for combo in combinations:
        accepted, done = counts.get(tuple(combo), (0, 0))
        if accepted < target:
            tasks += [SynthesisTask(tuple(combo), seed, b)
                      for b in range(done, min(done + per_combination, max_batches))]
    return tasks


__all__ = ["AcceptedBatch", "AcceptedPerCombination", "NextTasks", "RunSynthesisTask", "SynthesisError",
           "SynthesisTask", "SynthesizePreGrasps", "TrainingCombinations"]
