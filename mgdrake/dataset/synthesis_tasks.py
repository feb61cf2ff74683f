"""Synthesis as independent tasks: one ``(object combination, seed, batch)`` per shard.

Each task samples its own tabletop placement, runs ``Synthesize`` on it, measures the
accepted grasps exactly (``proposals.MeasureAccepted``, as the main job's proposals are)
and returns them (``SynthesisOutcome``); ``SynthesizeDataset``, in the driver, writes each
as one Grasp'Em shard. Tasks share nothing, so any ``mgdrake.executor.Executor`` runs them
(local processes or Ray tasks); since only the driver writes the shards and the manifest,
a task that Ray runs again after its worker died is stored once, and a run killed at any
point resumes by skipping the tasks already in the manifest.
"""

import functools
import itertools
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

from mgdrake.dataset.store import (
    CompletedTasks,
    GraspBatch,
    ReadManifest,
    ShardBuffer,
    TaskKey,
)
from mgdrake.executor import Executor
from mgdrake.grasp.energy import GraspObjects
from mgdrake.grasp.proposals import MAX_EXACT_PN_MM, MeasureAccepted
from mgdrake.grasp.provenance import MakeProvenance
from mgdrake.grasp.synthesis import SynthesisConfig, SynthesisResult, Synthesize
from mgdrake.hand.hand_model import HandModel
from mgdrake.objects import GetObjectSpec, ObjectNames
from mgdrake.scene import SampleTabletopScene, TabletopScene
from mgdrake.torch_threads import UseTorchThreads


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


def AcceptedBatch(hand: HandModel, objects: GraspObjects, scene: TabletopScene,
                  result: SynthesisResult, provenance: dict, *,
                  max_pn_mm: float = MAX_EXACT_PN_MM) -> GraspBatch:
    """The accepted grasps of a synthesis result, measured exactly, as a ``GraspBatch``.

    The arguments are ``proposals.MeasureAccepted``'s; the batch is what ``WriteShard`` stores.

    Raises:
        DatasetError: a grasp is not a valid record (``GraspBatch`` checks every field).
    """
    accepted = MeasureAccepted(hand, objects, scene, result, provenance, max_pn_mm=max_pn_mm,
                               ddg_q1=True)
    return GraspBatch(**vars(accepted))


@dataclass(frozen=True)
class SynthesisOutcome:
    """What one task sends back to the driver: its accepted grasps and its counts.

    Attributes:
        key: the task's key (its shard's name).
        batch: the accepted grasps, measured (possibly empty).
        raw: the chains the synthesis accepted before the exact measurement.
        seconds: the task's wall time.
    """

    key: str
    batch: GraspBatch
    raw: int
    seconds: float

    @property
    def accepted(self) -> int:
        """The records the task's shard holds."""
        return len(self.batch)


def RunSynthesisTask(task: SynthesisTask, *, config: SynthesisConfig) -> SynthesisOutcome:
    """Runs one task; writes nothing (the driver stores the outcome: ``SynthesizeDataset``)."""
    UseTorchThreads()
    start = time.perf_counter()
    hand = _Hand()
    scene = SampleTabletopScene(list(task.objects), seed=task.task_seed)
    objects = GraspObjects(scene.Specs(), [o.X_WO for o in scene.objects])
    result = Synthesize(hand, objects, seed=task.task_seed, config=config)
    batch = AcceptedBatch(hand, objects, scene, result, MakeProvenance(
        "dfc", task.seed, task.key, batch=task.batch, task_seed=task.task_seed,
        raw=int(len(result.accepted))))
    return SynthesisOutcome(key=task.key, batch=batch, raw=int(len(result.accepted)),
                            seconds=time.perf_counter() - start)


def SynthesizeDataset(out_dir, combinations: list[tuple[str, ...]], *, num: int, seed: int,
                      config: SynthesisConfig, executor: Executor, max_batches: int,
                      on_outcome: Callable[[SynthesisOutcome], None] | None = None) -> None:
    """Runs rounds of tasks until every combination has ``num`` grasps or ``max_batches``.

    A round is ``executor.workers`` tasks per combination short of its target
    (``NextTasks``); the driver (this process) writes each outcome's shard as it arrives, so
    the tasks run, and each task's records, depend on ``executor.workers`` and the command
    only, not on where or in which order the tasks ran.

    Args:
        out_dir: the dataset directory (created by the first shard).
        combinations: the object combinations.
        num: accepted grasps wanted per combination.
        seed: the run's seed (each task's seed derives from it and its batch number).
        config: the synthesis settings.
        executor: where the tasks run.
        max_batches: the most tasks per combination.
        on_outcome: called with each outcome once its shard is stored (``ShardBuffer``:
            outcomes that arrive within a second of a write are stored with the next).
    """
    work = functools.partial(RunSynthesisTask, config=config)
    while True:
        tasks = NextTasks(combinations, seed=seed, target=num, out_dir=out_dir,
                          max_batches=max_batches, per_combination=executor.workers)
        if not tasks:
            return
        # Shards in batches, one manifest rewrite each (a cluster's results arrive faster
        # than a rewrite per shard keeps up with); every round ends stored.
        with ShardBuffer(out_dir, on_stored=on_outcome) as shards:
            for outcome in executor.Map(work, tasks):
                shards.Add(outcome.key, outcome.batch, outcome)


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


__all__ = ["AcceptedBatch", "AcceptedPerCombination", "NextTasks", "RunSynthesisTask",
           "SynthesisOutcome", "SynthesisTask", "SynthesizeDataset", "TrainingCombinations"]
