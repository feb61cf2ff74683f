"""The Grasp'Em dataset store: pre-grasp records written as resumable, checksummed shards.

Synthesis runs as independent ``(object combination, seed, batch)`` tasks
(``synthesis_tasks``). Each task's accepted grasps, a ``GraspBatch`` of PreGrasp records,
go to their own shard and one entry of the dataset manifest, written by the driver that
received them (the workers, local or Ray, return them). A dataset
directory is::

    DIR/
      manifest.json          {"version": 1, "shards": {task_key: entry}}, rewritten atomically
      manifest.lock          fcntl.flock lock: serialises writers across processes
      shards/<task_key>.npz  one task's GraspBatch (np.savez_compressed, no pickles)

Each manifest entry holds ``file`` (relative to DIR), ``records``, ``bytes``, ``sha256``
(of the shard file), ``object_names``, ``object_scales``, ``num_contacts``, ``seed`` and
``method`` (from the provenance, None when absent), ``energy_keys`` and ``metric_keys``.

A shard holds one array per numeric field (``object_scales``, ``X_WO``, ``X_WH``, ``q``,
``contact_link``, ``contact_p_L``, ``contact_candidate``), the energies and metrics as
``energy_000``, ``metric_000``, ... in the order of their names, and ``meta``: a 1-element
unicode array holding a JSON object (format, version, object names, energy and metric names,
provenance). Everything loads with ``allow_pickle=False``.

Crash safety: the shard is written to a temporary file in ``shards/`` (hidden name, ``.tmp``
suffix), fsynced, renamed into place (``mgdrake.run_dir.AtomicWrite``), and only then is the
manifest rewritten the same way.
A crash leaves at worst a stale temporary file or a complete shard without a manifest entry;
``CompletedTasks`` (run by a resuming driver) deletes the former and verifies and adopts the
latter, so a resumed run neither loses nor repeats a task. Writers hold the lock for the
whole write, so several processes (on a shared disk with working flock) may still append to
one dataset, although synthesis and the program write from their driver only.

Poses are ``[x, y, z, qw, qx, qy, qz]`` (metres, unit quaternion), joints in radians.
A batch's provenance is ``mgdrake.grasp.provenance.MakeProvenance``'s; ``python -m
mgdrake.dataset {stats,verify} DIR`` (``mgdrake.dataset.cli``) inspects a directory.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import io
import json
import re
import time
import zipfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mgdrake.errors import MgdrakeError
from mgdrake.grasp.provenance import ProvenanceValue
from mgdrake.run_dir import AtomicWrite, TempPattern

MANIFEST_VERSION = 1
SHARD_FORMAT = "mgdrake.GraspBatch"
SHARD_VERSION = 1
NUM_FINGER_JOINTS = 22
POSE_SIZE = 7
MANIFEST_NAME = "manifest.json"
LOCK_NAME = "manifest.lock"
SHARDS_DIR = "shards"
SHARD_SUFFIX = ".npz"
IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])

# A task key becomes a file name: start with an alphanumeric (no hidden or relative names),
# then only characters that are safe in file names and shells on every platform.
_TASK_KEY_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+=-]{0,199}$")
_SLUG_RE = re.compile(r"[^A-Za-z0-9_.=-]+")
# The tolerance on |q| - 1 catches a wrong layout (e.g. a rotation matrix row) while accepting
# quaternions normalised in float32 by the synthesiser.
_QUATERNION_TOLERANCE = 1e-3

_FLOAT_FIELDS = ("X_WO", "X_WH", "q", "contact_p_L")
_INT_FIELDS = ("contact_link", "contact_candidate")


class DatasetError(MgdrakeError, ValueError):
    """A grasp batch, shard, manifest or dataset directory is malformed, corrupt or in conflict."""


# --------------------------------------------------------------------------------------------
# Provenance (made by mgdrake.grasp.provenance; checked here, where it must survive JSON)
# --------------------------------------------------------------------------------------------


def _CheckProvenance(provenance: dict) -> dict[str, ProvenanceValue]:
    if not isinstance(provenance, dict):
        raise DatasetError(f"provenance must be a dict, got {type(provenance).__name__}")
    clean: dict[str, ProvenanceValue] = {}
    for key, value in provenance.items():
        if not isinstance(key, str):
            raise DatasetError(f"provenance keys must be strings, got {key!r}")
        # numpy scalars are common (a seed from an array); JSON needs the Python type.
        if isinstance(value, np.generic):
            value = value.item()
        if not isinstance(value, (str, int, float, bool)):
            raise DatasetError(f"provenance[{key!r}] = {value!r} is a {type(value).__name__}; "
                               "only str, int, float and bool round-trip through JSON")
        clean[key] = value
    return clean


# --------------------------------------------------------------------------------------------
# GraspBatch
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(eq=False)
class GraspBatch:
    """One task's accepted grasps: N PreGrasp records on the same O objects, K contacts each.

    Arrays are converted on construction: float fields to float64, index fields to int64,
    so batches from different writers concatenate and compare exactly.

    Attributes:
        object_names: (O) registry names or mesh paths, in scene order.
        object_scales: (O,) mesh scale of each object.
        X_WO: (N, O, 7) object poses [x, y, z, qw, qx, qy, qz] in the world [m].
        X_WH: (N, 7) palm pose, same layout.
        q: (N, 22) finger joints [rad], ``HandModel.finger_joints`` order.
        contact_link: (N, O, K) index into ``HandModel.link_names`` of each contact's link.
        contact_p_L: (N, O, K, 3) contact points in their link frame [m].
        contact_candidate: (N, O, K) index of the hand contact candidate of each contact.
        energies: name -> (N,) energy terms (force_closure, ..., total).
        metrics: name -> (N,) metrics (Q1, PN_mm, contact_ratio, ...); NaN means not computed.
        provenance: method, seed, task key, model hash, code version, created time, ...
    """

    object_names: list[str]
    object_scales: np.ndarray
    X_WO: np.ndarray
    X_WH: np.ndarray
    q: np.ndarray
    contact_link: np.ndarray
    contact_p_L: np.ndarray
    contact_candidate: np.ndarray
    energies: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    metrics: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    provenance: dict[str, ProvenanceValue] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.object_names, str) or not all(
                isinstance(n, str) and n for n in self.object_names):
            raise DatasetError(f"object_names must be a list of non-empty strings, got "
                               f"{self.object_names!r}")
        self.object_names = list(self.object_names)
        self.object_scales = _AsArray(self.object_scales, np.float64, "object_scales")
        for name in _FLOAT_FIELDS:
            setattr(self, name, _AsArray(getattr(self, name), np.float64, name))
        for name in _INT_FIELDS:
            setattr(self, name, _AsArray(getattr(self, name), np.int64, name))
        self.energies = _AsArrayDict(self.energies, "energies")
        self.metrics = _AsArrayDict(self.metrics, "metrics")
        self.provenance = _CheckProvenance(self.provenance)
        self._Validate()

    @property
    def num_objects(self) -> int:
        """O, the number of objects."""
        return len(self.object_names)

    @property
    def num_contacts(self) -> int:
        """K, the number of contacts per object."""
        return int(self.contact_link.shape[2])

    @property
    def combination(self) -> tuple[tuple[str, ...], tuple[float, ...]]:
        """The object combination (names, scales): the key batches are grouped by."""
        return tuple(self.object_names), tuple(float(s) for s in self.object_scales)

    def __len__(self) -> int:
        return int(self.X_WH.shape[0])

    def _Validate(self) -> None:
        O = self.num_objects
        if O == 0:
            raise DatasetError("a GraspBatch needs at least one object")
        if self.contact_link.ndim != 3:
            raise DatasetError(
                f"contact_link must be (N, O, K), got shape {self.contact_link.shape}")
        N, K = self.contact_link.shape[0], self.contact_link.shape[2]
        expected = {
            "object_scales": (O,), "X_WO": (N, O, POSE_SIZE), "X_WH": (N, POSE_SIZE),
            "q": (N, NUM_FINGER_JOINTS), "contact_link": (N, O, K),
            "contact_p_L": (N, O, K, 3), "contact_candidate": (N, O, K),
        }
        for name, shape in expected.items():
            actual = getattr(self, name).shape
            if actual != shape:
                raise DatasetError(
                    f"GraspBatch.{name} has shape {actual}, expected {shape} "
                    f"(N={N} records, O={O} objects from object_names, K={K} contacts)")
        for group in ("energies", "metrics"):
            for key, value in getattr(self, group).items():
                if value.shape != (N,):
                    raise DatasetError(f"GraspBatch.{group}[{key!r}] has shape {value.shape}, "
                                       f"expected ({N},)")
        if not np.all(self.object_scales > 0):
            raise DatasetError(f"object_scales must be positive, got {self.object_scales}")
        for name in _FLOAT_FIELDS:
            if not np.all(np.isfinite(getattr(self, name))):
                raise DatasetError(f"GraspBatch.{name} has non-finite values")
        for name in _INT_FIELDS:
            if np.any(getattr(self, name) < 0):
                raise DatasetError(f"GraspBatch.{name} has negative indices")
        for name in ("X_WO", "X_WH"):
            norms = np.linalg.norm(getattr(self, name)[..., 3:], axis=-1)
            if np.any(np.abs(norms - 1.0) > _QUATERNION_TOLERANCE):
                raise DatasetError(f"GraspBatch.{name} quaternions (columns 3:7, w x y z) are "
                                   f"not unit: norms in [{norms.min():.4g}, {norms.max():.4g}]")

    @staticmethod
    def Empty(object_names: Sequence[str], object_scales: Sequence[float] | np.ndarray,
              num_contacts: int, *, energy_keys: Sequence[str] = (),
              metric_keys: Sequence[str] = (),
              provenance: dict[str, ProvenanceValue] | None = None) -> GraspBatch:
        """A batch with no records, for a task that accepted nothing.

        Args:
            object_names: (O) object names.
            object_scales: (O,) their scales.
            num_contacts: K.
            energy_keys: names of the (empty) energy arrays.
            metric_keys: names of the (empty) metric arrays.
            provenance: the task's provenance.

        Returns:
            The empty GraspBatch.
        """
        O, K = len(object_names), int(num_contacts)
        return GraspBatch(
            object_names=list(object_names), object_scales=np.asarray(object_scales),
            X_WO=np.zeros((0, O, POSE_SIZE)), X_WH=np.zeros((0, POSE_SIZE)),
            q=np.zeros((0, NUM_FINGER_JOINTS)), contact_link=np.zeros((0, O, K), np.int64),
            contact_p_L=np.zeros((0, O, K, 3)), contact_candidate=np.zeros((0, O, K), np.int64),
            energies={k: np.zeros(0) for k in energy_keys},
            metrics={k: np.zeros(0) for k in metric_keys}, provenance=dict(provenance or {}))

    def Select(self, indices: Sequence[int] | np.ndarray) -> GraspBatch:
        """The records at ``indices`` (integer indices or a boolean mask of length N), copied.

        Args:
            indices: which records, in the order to return them.

        Returns:
            A new GraspBatch with the same objects and provenance.
        """
        idx = np.asarray(indices)
        if idx.dtype == bool:
            if idx.shape != (len(self),):
                raise DatasetError(
                    f"a boolean mask must have shape ({len(self)},), got {idx.shape}")
            idx = np.flatnonzero(idx)
        elif idx.size == 0:
            idx = idx.astype(np.int64)
        elif not np.issubdtype(idx.dtype, np.integer):
            raise DatasetError(f"Select takes integer indices or a boolean mask, got {idx.dtype}")
        idx = idx.reshape(-1)
        if idx.size and (idx.min() < -len(self) or idx.max() >= len(self)):
            raise DatasetError(f"Select index out of range for a batch of {len(self)} records")
        return dataclasses.replace(
            self, object_names=list(self.object_names), object_scales=self.object_scales.copy(),
            **{f: getattr(self, f)[idx] for f in _FLOAT_FIELDS + _INT_FIELDS},
            energies={k: v[idx] for k, v in self.energies.items()},
            metrics={k: v[idx] for k, v in self.metrics.items()},
            provenance=dict(self.provenance))

    @staticmethod
    def Concatenate(batches: Sequence[GraspBatch]) -> GraspBatch:
        """The records of several batches of the same objects (names, scales) and K.

        Empty batches add no records and are exempt from the energy key check (a task that
        accepted nothing may not know them). A metric that some batches lack (shards written
        before it was measured) is NaN in their records, "not computed". The provenance keeps
        the entries on which all batches agree; per-task provenance stays in each shard.

        Args:
            batches: one or more batches.

        Returns:
            One GraspBatch, records in the order given.
        """
        batches = list(batches)
        if not batches:
            raise DatasetError("Concatenate needs at least one GraspBatch")
        first = batches[0]
        for b in batches[1:]:
            if b.combination != first.combination:
                raise DatasetError(f"cannot concatenate batches of different objects: "
                                   f"{first.combination} vs {b.combination}")
            if b.num_contacts != first.num_contacts:
                raise DatasetError(f"cannot concatenate batches with {first.num_contacts} and "
                                   f"{b.num_contacts} contacts per object")
        full = [b for b in batches if len(b)] or [first]
        energy_names = set(full[0].energies)
        for b in full[1:]:
            if set(b.energies) != energy_names:
                raise DatasetError(f"cannot concatenate batches with different energy names: "
                                   f"{sorted(energy_names)} vs {sorted(b.energies)}")
        metric_names = list(dict.fromkeys(k for b in full for k in b.metrics))
        provenance = {k: v for k, v in first.provenance.items()
                      if all(k in b.provenance and b.provenance[k] == v for b in batches)}
        return GraspBatch(
            object_names=list(first.object_names), object_scales=first.object_scales.copy(),
            **{f: np.concatenate([getattr(b, f) for b in full]) for f in
               _FLOAT_FIELDS + _INT_FIELDS},
            energies={k: np.concatenate([b.energies[k] for b in full]) for k in full[0].energies},
            metrics={k: np.concatenate([b.metrics.get(k, np.full(len(b), np.nan)) for b in full])
                     for k in metric_names},
            provenance=provenance)

    def Equals(self, other: GraspBatch) -> bool:
        """Exact equality of every field (values, shapes, dtypes, names, provenance)."""
        if not isinstance(other, GraspBatch):
            return False
        same = (self.object_names == other.object_names
                and self.provenance == other.provenance
                and list(self.energies) == list(other.energies)
                and list(self.metrics) == list(other.metrics))
        pairs = [(getattr(self, f), getattr(other, f))
                 for f in ("object_scales",) + _FLOAT_FIELDS + _INT_FIELDS]
        pairs += [(v, other.energies[k]) for k, v in self.energies.items() if k in other.energies]
        pairs += [(v, other.metrics[k]) for k, v in self.metrics.items() if k in other.metrics]
        return same and all(a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
                            for a, b in pairs)


def _AsArray(value: Any, dtype: type, name: str) -> np.ndarray:
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as e:
        raise DatasetError(f"GraspBatch.{name} is not an array: {e}") from e
    if array.dtype == object:
        raise DatasetError(f"GraspBatch.{name} must be numeric, got an object array")
    if np.issubdtype(dtype, np.integer) and array.size and not np.issubdtype(array.dtype,
                                                                              np.integer):
        raise DatasetError(f"GraspBatch.{name} must hold integers, got {array.dtype}")
    return np.ascontiguousarray(array, dtype=dtype)


def _AsArrayDict(value: Any, name: str) -> dict[str, np.ndarray]:
    if not isinstance(value, dict):
        raise DatasetError(f"GraspBatch.{name} must be a dict of arrays")
    for key in value:
        if not isinstance(key, str) or not key:
            raise DatasetError(f"GraspBatch.{name} keys must be non-empty strings, got {key!r}")
    return {k: _AsArray(v, np.float64, f"{name}[{k!r}]") for k, v in value.items()}


# --------------------------------------------------------------------------------------------
# Shard files
# --------------------------------------------------------------------------------------------


def TaskKey(object_names: Sequence[str], seed: int, batch: int,
            object_scales: Sequence[float] | None = None) -> str:
    """A filename-safe, deterministic key for an ``(object combination, seed, batch)`` task.

    Args:
        object_names: the combination's object names or mesh paths.
        seed: the task seed.
        batch: the batch number within the seed.
        object_scales: the objects' scales, when they distinguish combinations.

    Returns:
        ``<names>-<hash8>_s<seed>_b<batch>``: readable names (mesh paths reduced to their
        stem) plus 8 hex digits of the full combination, so two mesh paths with the same stem
        get different keys.
    """
    slug = "+".join(_SLUG_RE.sub("-", Path(n).stem) or "obj" for n in object_names)[:120]
    scales = None if object_scales is None else [float(s) for s in object_scales]
    digest = hashlib.sha256(json.dumps([list(object_names), scales]).encode()).hexdigest()[:8]
    return ValidateTaskKey(f"{slug}-{digest}_s{int(seed)}_b{int(batch)}")


def ValidateTaskKey(task_key: str) -> str:
    """Checks that a task key can be a shard file name.

    Args:
        task_key: the key.

    Returns:
        The key, unchanged.

    Raises:
        DatasetError: it is not 1-200 characters of ``A-Z a-z 0-9 _ . + = -`` starting with a
            letter or digit.
    """
    if not isinstance(task_key, str) or not _TASK_KEY_RE.fullmatch(task_key):
        raise DatasetError(f"invalid task key {task_key!r}: use 1-200 characters from "
                           "A-Z a-z 0-9 _ . + = -, starting with a letter or digit")
    return task_key


def _ShardBytes(batch: GraspBatch) -> bytes:
    meta = {"format": SHARD_FORMAT, "version": SHARD_VERSION,
            "object_names": batch.object_names, "energy_keys": list(batch.energies),
            "metric_keys": list(batch.metrics), "provenance": batch.provenance}
    arrays = {f: getattr(batch, f) for f in ("object_scales",) + _FLOAT_FIELDS + _INT_FIELDS}
    # Energy and metric names may hold any character, so they live in meta and the arrays get
    # positional names that are always valid zip member names.
    arrays.update({f"energy_{i:03d}": v for i, v in enumerate(batch.energies.values())})
    arrays.update({f"metric_{i:03d}": v for i, v in enumerate(batch.metrics.values())})
    # A unicode array, not an object array, so loading needs no pickle.
    arrays["meta"] = np.array([json.dumps(meta, sort_keys=True)])
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def _ParseShard(data: bytes, source: Path | str) -> GraspBatch:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        meta = json.loads(str(arrays.pop("meta")[0]))
    except (OSError, ValueError, KeyError, IndexError, EOFError, zipfile.BadZipFile,
            json.JSONDecodeError) as e:
        raise DatasetError(f"shard {source} is unreadable or corrupt: {e}") from e
    if not isinstance(meta, dict) or meta.get("format") != SHARD_FORMAT:
        raise DatasetError(f"{source} is not a {SHARD_FORMAT} shard")
    if meta.get("version") != SHARD_VERSION:
        raise DatasetError(f"shard {source} has format version {meta.get('version')}; this "
                           f"code reads version {SHARD_VERSION}")
    try:
        return GraspBatch(
            object_names=meta["object_names"], object_scales=arrays["object_scales"],
            **{f: arrays[f] for f in _FLOAT_FIELDS + _INT_FIELDS},
            energies={k: arrays[f"energy_{i:03d}"] for i, k in enumerate(meta["energy_keys"])},
            metrics={k: arrays[f"metric_{i:03d}"] for i, k in enumerate(meta["metric_keys"])},
            provenance=meta["provenance"])
    except KeyError as e:
        raise DatasetError(f"shard {source} lacks the entry {e}") from e
    except DatasetError as e:
        raise DatasetError(f"shard {source} holds an invalid batch: {e}") from e


def ReadShard(path: Path) -> GraspBatch:
    """Reads one shard file (no pickles).

    Args:
        path: a ``.npz`` shard.

    Returns:
        Its GraspBatch.

    Raises:
        DatasetError: the file is missing, corrupt or not a shard.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise DatasetError(f"cannot read shard {path}: {e}") from e
    return _ParseShard(data, path)


# --------------------------------------------------------------------------------------------
# Manifest
# --------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _Locked(out_dir: Path, *, shared: bool = False) -> Iterator[None]:
    """Holds the dataset's lock; the kernel releases it if the process dies.

    Args:
        out_dir: the dataset directory.
        shared: a reader's lock: many readers at once, but no writer between a shard's rename
            and its manifest entry. A read-only directory that has no lock file has no writer
            either, so a reader then goes on unlocked.
    """
    path = out_dir / LOCK_NAME
    try:
        f = open(path, "a+b")
    except OSError:
        if not shared or path.exists():
            raise
        yield
        return
    with f:
        fcntl.flock(f.fileno(), fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def ReadManifest(out_dir: Path) -> dict:
    """The dataset manifest, ``{"version": 1, "shards": {}}`` if there is none yet.

    Args:
        out_dir: the dataset directory.

    Returns:
        The parsed manifest.

    Raises:
        DatasetError: the manifest is unreadable or of another version.
    """
    path = Path(out_dir) / MANIFEST_NAME
    if not path.exists():
        return {"version": MANIFEST_VERSION, "shards": {}}
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DatasetError(f"cannot read the manifest {path}: {e}") from e
    if not isinstance(manifest, dict) or not isinstance(manifest.get("shards"), dict):
        raise DatasetError(f"{path} is not a dataset manifest (no 'shards' object)")
    if manifest.get("version") != MANIFEST_VERSION:
        raise DatasetError(f"{path} has version {manifest.get('version')}; this code reads "
                           f"version {MANIFEST_VERSION}")
    return manifest


def _WriteManifest(out_dir: Path, manifest: dict) -> None:
    text = json.dumps(manifest, indent=1, sort_keys=True) + "\n"
    AtomicWrite(out_dir / MANIFEST_NAME, text)


def _Entry(task_key: str, batch: GraspBatch, data: bytes) -> dict:
    return {
        "file": f"{SHARDS_DIR}/{task_key}{SHARD_SUFFIX}", "records": len(batch),
        "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest(),
        "object_names": list(batch.object_names),
        "object_scales": [float(s) for s in batch.object_scales],
        "num_contacts": batch.num_contacts,
        "seed": batch.provenance.get("seed"), "method": batch.provenance.get("method"),
        "energy_keys": list(batch.energies), "metric_keys": list(batch.metrics),
    }


def _ShardPath(out_dir: Path, task_key: str) -> Path:
    return out_dir / SHARDS_DIR / f"{task_key}{SHARD_SUFFIX}"


def _ReadVerified(out_dir: Path, entry: dict) -> tuple[bytes | None, str]:
    """(bytes, "") when the entry's file exists and matches its checksum, else (None, why)."""
    path = out_dir / entry["file"]
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None, f"{path} is missing"
    except OSError as e:
        return None, f"{path} is unreadable: {e}"
    if hashlib.sha256(data).hexdigest() != entry.get("sha256"):
        return None, f"{path} does not match its sha256 in the manifest (corrupt or replaced)"
    return data, ""


def WriteShard(out_dir: Path, task_key: str, batch: GraspBatch) -> Path:
    """Writes one task's batch as a shard and records it in the manifest, crash-safely.

    The shard goes to a temporary file, is fsynced and renamed to
    ``out_dir/shards/<task_key>.npz``; then the manifest is rewritten the same way. Both
    happen under the dataset lock, so parallel worker processes may call this. An empty batch
    is recorded too (``records: 0``), so a resumed run does not redo the task.

    Args:
        out_dir: the dataset directory (created if needed).
        task_key: the task's filename-safe key (``TaskKey``).
        batch: the accepted grasps.

    Returns:
        The shard path.

    Raises:
        DatasetError: the key is invalid, or the task is already stored with other content
            (the store is append-only; writing identical content again is a no-op).
    """
    return WriteShards(out_dir, [(task_key, batch)])[0]


def WriteShards(out_dir: Path, items: Sequence[tuple[str, GraspBatch]]) -> list[Path]:
    """Writes several tasks' batches as ``WriteShard`` does, under one lock and with one
    manifest rewrite for them all (the rewrite is linear in the manifest's size: one per
    shard made the driver of a large run the bottleneck, ``benchmarks/RESULTS.md``).

    Args:
        out_dir: the dataset directory (created if needed).
        items: (task key, batch) pairs, stored in this order.

    Returns:
        The shard paths, in the same order.

    Raises:
        DatasetError: as ``WriteShard``, for the first bad item (the items before it are
            stored).
    """
    out_dir = Path(out_dir)
    for task_key, batch in items:
        ValidateTaskKey(task_key)
        if not isinstance(batch, GraspBatch):
            raise DatasetError(f"WriteShard takes a GraspBatch, got {type(batch).__name__}")
    (out_dir / SHARDS_DIR).mkdir(parents=True, exist_ok=True)
    # Serialise before taking the lock: compression is the slow part and needs no lock.
    serialised = [(task_key, batch, _ShardBytes(batch)) for task_key, batch in items]
    paths = []
    with _Locked(out_dir):
        manifest = ReadManifest(out_dir)
        changed = False
        try:
            for task_key, batch, data in serialised:
                paths.append(_ShardPath(out_dir, task_key))
                if _Stored(out_dir, manifest, task_key, batch):
                    continue
                # An identical orphan is rewritten rather than adopted: its bytes differ from
                # `data` (savez stamps zip members with the time) and the checksum must match
                # the disk.
                AtomicWrite(paths[-1], data)
                manifest["shards"][task_key] = _Entry(task_key, batch, data)
                changed = True
        finally:
            if changed:
                _WriteManifest(out_dir, manifest)
    return paths


def _Stored(out_dir: Path, manifest: dict, task_key: str, batch: GraspBatch) -> bool:
    """Whether the task is already stored with this content (the write is then a no-op).

    Raises:
        DatasetError: it is stored, or left as an orphan shard, with other content.
    """
    path = _ShardPath(out_dir, task_key)
    entry = manifest["shards"].get(task_key)
    if entry is not None:
        existing, _ = _ReadVerified(out_dir, entry)
        # A listed shard that is missing or corrupt is replaced: that is the task's redo.
        if existing is None:
            return False
        if _ParseShard(existing, path).Equals(batch):
            return True
        raise DatasetError(f"task {task_key!r} is already in {out_dir} with other "
                           "content; the dataset is append-only (use a new task key "
                           "or a new directory)")
    if path.exists():
        # A shard without an entry: a writer died between its rename and the manifest.
        try:
            orphan = ReadShard(path)
        except DatasetError:
            orphan = None
        if orphan is not None and not orphan.Equals(batch):
            raise DatasetError(f"{path} already holds other content for task {task_key!r} "
                               "(from an interrupted run); call CompletedTasks to adopt "
                               "it, or use a new task key")
    return False


class ShardBuffer:
    """A driver's shards, written in batches: ``Add`` keeps an outcome and, once the last
    write is ``flush_s`` old, writes every kept one with ``WriteShards`` (one manifest
    rewrite); ``Flush`` and leaving the ``with`` block (an exception or a stop included)
    write the rest. Results that arrive seconds apart are each written at once; a cluster's
    dozens a second are written about once every ``flush_s``. A driver killed outright loses
    at most the kept ones, whose tasks a resumed run does again.

    Args:
        out_dir: the dataset directory.
        flush_s: the least time between two writes [s].
        on_stored: called with each kept item's payload once its shard is stored.
    """

    def __init__(self, out_dir: Path, *, flush_s: float = 1.0,
                 on_stored: Callable[[Any], None] | None = None):
        self._out_dir = Path(out_dir)
        self._flush_s = flush_s
        self._on_stored = on_stored
        self._kept: list[tuple[str, GraspBatch, Any]] = []
        self._last = -float("inf")

    def Add(self, task_key: str, batch: GraspBatch, payload: Any = None) -> None:
        """Keeps one task's batch (``payload`` goes to ``on_stored``), writing if due."""
        self._kept.append((task_key, batch, payload))
        if time.monotonic() - self._last >= self._flush_s:
            self.Flush()

    def Flush(self) -> None:
        """Writes every kept batch now."""
        kept, self._kept = self._kept, []
        if kept:
            WriteShards(self._out_dir, [(key, batch) for key, batch, _ in kept])
            if self._on_stored is not None:
                for *_, payload in kept:
                    self._on_stored(payload)
        self._last = time.monotonic()

    def __enter__(self) -> "ShardBuffer":
        return self

    def __exit__(self, *exc) -> None:
        self.Flush()


def CompletedTasks(out_dir: Path, *, verify: bool = True) -> set[str]:
    """The tasks that are safely stored, repairing what an interrupted run left behind.

    Under the dataset lock: stale temporary files (of shards and the manifest) are deleted; a
    shard that has no manifest entry (a writer died after renaming it) is verified and adopted
    into the manifest, or deleted if it is unreadable. Listed shards count only if their file
    exists and (with ``verify``) matches its checksum; a bad one is left in place for
    ``VerifyDataset`` to report and is replaced when its task is written again.

    Args:
        out_dir: the dataset directory; a missing one has no completed tasks.
        verify: check every listed shard's sha256 (reads all shards); False only checks that
            the file exists with the recorded size.

    Returns:
        The completed task keys.
    """
    out_dir = Path(out_dir)
    shards_dir = out_dir / SHARDS_DIR
    if not out_dir.is_dir():
        return set()
    with _Locked(out_dir):
        manifest = ReadManifest(out_dir)
        changed = False
        # Every writer holds the lock while its temporaries exist, so these are stale. The
        # patterns are AtomicWrite's (hidden names, never task keys), so no other hidden file
        # is touched.
        temps = list(out_dir.glob(TempPattern(MANIFEST_NAME)))
        if shards_dir.is_dir():
            temps += shards_dir.glob(TempPattern("*" + SHARD_SUFFIX))
        for temp in temps:
            temp.unlink(missing_ok=True)
        for path in sorted(shards_dir.glob("*" + SHARD_SUFFIX)) if shards_dir.is_dir() else []:
            task_key = path.name[:-len(SHARD_SUFFIX)]
            if task_key in manifest["shards"] or not _TASK_KEY_RE.fullmatch(task_key):
                continue
            try:
                data = path.read_bytes()
                batch = _ParseShard(data, path)
            except (OSError, DatasetError):
                path.unlink(missing_ok=True)
                continue
            manifest["shards"][task_key] = _Entry(task_key, batch, data)
            changed = True
        if changed:
            _WriteManifest(out_dir, manifest)
    done = set()
    for task_key, entry in manifest["shards"].items():
        if verify:
            ok = _ReadVerified(out_dir, entry)[0] is not None
        else:
            path = out_dir / entry["file"]
            ok = path.is_file() and path.stat().st_size == entry.get("bytes")
        if ok:
            done.add(task_key)
    return done


def VerifyDataset(out_dir: Path) -> dict:
    """Checks every shard of a dataset against the manifest.

    Args:
        out_dir: the dataset directory.

    Returns:
        ``{"tasks", "records", "combinations"}`` counts.

    Raises:
        DatasetError: naming every bad file: missing, checksum mismatch, unreadable, a record
            count or object list that disagrees with the manifest, or a shard without a
            manifest entry.
    """
    out_dir = Path(out_dir)
    if not (out_dir / MANIFEST_NAME).exists():
        raise DatasetError(f"{out_dir} is not a dataset: no {MANIFEST_NAME}")
    # A reader's lock: a running writer renames a shard before it lists it, and that moment is
    # not a damaged dataset.
    with _Locked(out_dir, shared=True):
        return _Verified(out_dir)


def _Verified(out_dir: Path) -> dict:
    """``VerifyDataset``'s check, under the caller's lock."""
    manifest = ReadManifest(out_dir)
    problems, records, combinations = [], 0, set()
    for task_key, entry in sorted(manifest["shards"].items()):
        data, why = _ReadVerified(out_dir, entry)
        if data is None:
            problems.append(why)
            continue
        try:
            batch = _ParseShard(data, out_dir / entry["file"])
        except DatasetError as e:
            problems.append(str(e))
            continue
        if len(batch) != entry["records"] or batch.object_names != entry["object_names"]:
            problems.append(f"{out_dir / entry['file']} has {len(batch)} records of "
                            f"{batch.object_names}; the manifest says {entry['records']} of "
                            f"{entry['object_names']}")
            continue
        records += len(batch)
        combinations.add(batch.combination)
    listed = {out_dir / e["file"] for e in manifest["shards"].values()}
    for path in sorted((out_dir / SHARDS_DIR).glob("*" + SHARD_SUFFIX)):
        if path not in listed:
            problems.append(f"{path} has no manifest entry (an interrupted write); run "
                            "CompletedTasks to adopt or remove it")
    if problems:
        raise DatasetError(f"dataset {out_dir} failed verification:\n  " + "\n  ".join(problems))
    return {"tasks": len(manifest["shards"]), "records": records,
            "combinations": len(combinations)}


def ReadDataset(out_dir: Path, *, object_names: Sequence[str] | None = None,
                verify: bool = True) -> GraspBatch | list[GraspBatch]:
    """Reads the shards listed in the manifest, grouped by object combination.

    Shards without a manifest entry are not read (``CompletedTasks`` adopts them).

    Args:
        out_dir: the dataset directory.
        object_names: one combination (names in scene order) to read; None reads all.
        verify: check each shard's sha256 while reading it.

    Returns:
        With ``object_names``: one GraspBatch of that combination. Without: a list with one
        GraspBatch per combination (names, scales), sorted by combination. Records follow
        the task keys in sorted order.

    Raises:
        DatasetError: a shard is bad, or ``object_names`` matches no or several combinations.
    """
    out_dir = Path(out_dir)
    manifest = ReadManifest(out_dir)
    groups: dict[tuple, list[GraspBatch]] = {}
    for task_key, entry in sorted(manifest["shards"].items()):
        if object_names is not None and entry["object_names"] != list(object_names):
            continue
        if verify:
            data, why = _ReadVerified(out_dir, entry)
            if data is None:
                raise DatasetError(f"cannot read task {task_key!r}: {why}")
            batch = _ParseShard(data, out_dir / entry["file"])
        else:
            batch = ReadShard(out_dir / entry["file"])
        groups.setdefault(batch.combination, []).append(batch)
    merged = [GraspBatch.Concatenate(groups[c]) for c in sorted(groups)]
    if object_names is None:
        return merged
    if len(merged) != 1:
        available = sorted({tuple(e["object_names"]) for e in manifest["shards"].values()})
        raise DatasetError(
            f"{out_dir} has {'no' if not merged else 'several (different scales)'} "
            f"combinations of {list(object_names)}; available: {available}")
    return merged[0]
