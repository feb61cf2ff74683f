"""Provenance of synthesised grasps: which hand model and which code made them, and when.

Every DFC grasp, proposed to the main job (``proposals.SynthesizePreGrasps``) or written to a
dataset shard (``mgdrake.dataset.synthesis_tasks``), carries ``MakeProvenance``'s record.
Its model hash and code version are the same for the whole process, and finding the code
version starts ``git``, so ``ProcessStamp`` computes them once per process, not per batch.
"""

import functools
import hashlib
import subprocess
import time

import numpy as np

import mgdrake
from mgdrake.errors import ModelError

ProvenanceValue = str | int | float | bool


def ModelFileHash() -> str:
    """The sha256 of the hand model files a grasp depends on.

    Hashes ``models/shadow_hand_ur10e/urdf/shadow_hand_right.urdf`` and ``hand_points.yaml``
    (their names and contents, in that order), so a dataset records which hand it was made for.

    Returns:
        The hex digest.

    Raises:
        ModelError: a model file is missing.
    """
    package = mgdrake.MODELS_DIR / "shadow_hand_ur10e"
    digest = hashlib.sha256()
    for path in (package / "urdf" / "shadow_hand_right.urdf", package / "hand_points.yaml"):
        try:
            data = path.read_bytes()
        except OSError as e:
            raise ModelError(f"cannot hash the hand model file {path}: {e}") from e
        # The name and length delimit the files, so moving bytes between them changes the hash.
        digest.update(f"{path.name}\0{len(data)}\0".encode())
        digest.update(data)
    return digest.hexdigest()


def CodeVersion() -> str:
    """The code version for provenance; never fails.

    Returns:
        ``git describe --always --dirty --tags`` of ``mgdrake.REPO_ROOT`` when it is a git
        checkout with git installed, else ``mgdrake.__version__``.
    """
    for args in (["describe", "--always", "--dirty", "--tags"], ["rev-parse", "HEAD"]):
        try:
            out = subprocess.run(["git", "-C", str(mgdrake.REPO_ROOT), *args],
                                 capture_output=True, text=True, timeout=10, check=False)
        except (OSError, subprocess.SubprocessError):
            break
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout.strip()
    return str(mgdrake.__version__)


@functools.cache
def ProcessStamp() -> tuple[str, str]:
    """``(ModelFileHash(), CodeVersion())``, computed on the first call of this process.

    The modules a process runs are those it imported, so later edits to the checkout (which
    ``git describe --dirty`` would see) do not change what made its grasps.

    Raises:
        ModelError: a model file is missing (then nothing is cached and the next call retries).
    """
    return ModelFileHash(), CodeVersion()


def MakeProvenance(method: str, seed: int, task_key: str,
                   **extra: ProvenanceValue) -> dict[str, ProvenanceValue]:
    """The standard provenance of a synthesis batch.

    Args:
        method: the synthesis method ("dfc", ...).
        seed: the batch's random seed.
        task_key: the task (a dataset task key, or a label such as "plan_and_lift:cube").
        **extra: further str/int/float/bool entries (e.g. ``batch=3``); the dataset store
            rejects other types when it stores a batch.

    Returns:
        ``method``, ``seed``, ``task_key``, ``model_hash`` and ``code_version``
        (``ProcessStamp``), ``created`` (UTC, ISO 8601) and ``extra``, in that order.
    """
    model_hash, code_version = ProcessStamp()
    provenance: dict[str, ProvenanceValue] = {
        "method": method, "seed": int(seed), "task_key": task_key,
        "model_hash": model_hash, "code_version": code_version,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    # numpy scalars are common (a count from an array); JSON and YAML need the Python type.
    provenance.update({k: v.item() if isinstance(v, np.generic) else v for k, v in extra.items()})
    return provenance
