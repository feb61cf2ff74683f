"""``GraspDataset``: every record of a Grasp'Em directory as padded torch tensors, for learning.

Kept apart from ``mgdrake.dataset.store`` because torch takes seconds to import and the shard
writers, the resume check and the verify command need only numpy.
"""

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.utils.data

from mgdrake.dataset.store import (
    IDENTITY_POSE,
    MANIFEST_NAME,
    NUM_FINGER_JOINTS,
    POSE_SIZE,
    DatasetError,
    ReadDataset,
    ReadManifest,
)


class GraspDataset(torch.utils.data.Dataset):
    """Every record of a dataset directory as padded torch tensors, for learning.

    All shards are read into memory once. Scenes have different object counts O and contact
    counts K, so each item is padded to ``O_max`` objects and ``K_max`` contacts:

    - ``X_WH`` (7,), ``q`` (22,): the hand.
    - ``X_WO`` (O_max, 7): object poses; padded slots hold the identity pose
      [0, 0, 0, 1, 0, 0, 0] (a valid quaternion, so normalising it is safe).
    - ``object_mask`` (O_max,) bool: True for a real object.
    - ``object_index`` (O_max,) int64: index into ``vocabulary``; -1 in padded slots (mask
      it, or clamp before an embedding lookup).
    - ``object_scale`` (O_max,): 0 in padded slots. ``num_objects`` () int64: O.
    - ``contact_link``, ``contact_candidate`` (O_max, K_max) int64: -1 where padded.
    - ``contact_p_L`` (O_max, K_max, 3): 0 where padded. ``contact_mask`` (O_max, K_max) bool.
    - ``combination`` () int64: index into ``combinations``.
    - ``metrics`` and ``energies``: dicts name -> () tensor over the union of names in the
      selected shards; NaN for a record whose shard lacks that name.

    The default vocabulary is the sorted object names of the whole directory, not only of the
    selected combinations, so train and validation splits of one directory share indices.

    Args:
        out_dir: the dataset directory.
        combinations: keep only shards whose object names (in scene order) equal one of
            these lists, e.g. a split's combinations; None keeps all.
        max_objects: O_max; None uses the largest O among the selected shards. Pass the
            same value to every split so their shapes agree.
        max_contacts: K_max; None uses the largest K among the selected shards.
        vocabulary: object names for ``object_index``; None as described above.
        dtype: the float dtype of the tensors.
        verify: check each shard's sha256 while reading.
    """

    def __init__(self, out_dir: Path, *, combinations: Sequence[Sequence[str]] | None = None,
                 max_objects: int | None = None, max_contacts: int | None = None,
                 vocabulary: Sequence[str] | None = None, dtype: torch.dtype = torch.float32,
                 verify: bool = True):
        out_dir = Path(out_dir)
        manifest = ReadManifest(out_dir)
        if not manifest["shards"] and not (out_dir / MANIFEST_NAME).exists():
            raise DatasetError(f"{out_dir} is not a dataset: no {MANIFEST_NAME}")
        wanted = None if combinations is None else {tuple(c) for c in combinations}
        batches = [b for b in ReadDataset(out_dir, verify=verify)
                   if wanted is None or tuple(b.object_names) in wanted]
        self.batches = [b for b in batches if len(b)]
        self.combinations = [b.object_names for b in self.batches]
        names = vocabulary if vocabulary is not None else sorted(
            {n for e in manifest["shards"].values() for n in e["object_names"]})
        self.vocabulary = list(names)
        index = {n: i for i, n in enumerate(self.vocabulary)}
        missing = sorted({n for b in self.batches for n in b.object_names} - set(index))
        if missing:
            raise DatasetError(f"object names {missing} are not in the vocabulary")
        O = max([b.num_objects for b in self.batches], default=1)
        K = max([b.num_contacts for b in self.batches], default=0)
        self.max_objects = O if max_objects is None else int(max_objects)
        self.max_contacts = K if max_contacts is None else int(max_contacts)
        if self.max_objects < O or self.max_contacts < K:
            raise DatasetError(f"the data has up to {O} objects and {K} contacts, more than "
                               f"max_objects={max_objects}, max_contacts={max_contacts}")
        O, K = self.max_objects, self.max_contacts
        N = sum(len(b) for b in self.batches)
        self.metric_names = sorted({k for b in self.batches for k in b.metrics})
        self.energy_names = sorted({k for b in self.batches for k in b.energies})
        a = {
            "X_WH": np.zeros((N, POSE_SIZE)), "q": np.zeros((N, NUM_FINGER_JOINTS)),
            "X_WO": np.tile(IDENTITY_POSE, (N, O, 1)), "object_mask": np.zeros((N, O), bool),
            "object_index": np.full((N, O), -1, np.int64), "object_scale": np.zeros((N, O)),
            "num_objects": np.zeros(N, np.int64),
            "contact_link": np.full((N, O, K), -1, np.int64),
            "contact_candidate": np.full((N, O, K), -1, np.int64),
            "contact_p_L": np.zeros((N, O, K, 3)), "contact_mask": np.zeros((N, O, K), bool),
            "combination": np.zeros(N, np.int64),
        }
        metrics = {k: np.full(N, np.nan) for k in self.metric_names}
        energies = {k: np.full(N, np.nan) for k in self.energy_names}
        start = 0
        for c, b in enumerate(self.batches):
            r, o, k = slice(start, start + len(b)), b.num_objects, b.num_contacts
            a["X_WH"][r], a["q"][r], a["X_WO"][r, :o] = b.X_WH, b.q, b.X_WO
            a["object_mask"][r, :o] = True
            a["object_index"][r, :o] = [index[n] for n in b.object_names]
            a["object_scale"][r, :o] = b.object_scales
            a["num_objects"][r] = o
            a["contact_link"][r, :o, :k] = b.contact_link
            a["contact_candidate"][r, :o, :k] = b.contact_candidate
            a["contact_p_L"][r, :o, :k] = b.contact_p_L
            a["contact_mask"][r, :o, :k] = True
            a["combination"][r] = c
            for name, v in b.metrics.items():
                metrics[name][r] = v
            for name, v in b.energies.items():
                energies[name][r] = v
            start += len(b)

        def Tensor(x: np.ndarray) -> torch.Tensor:
            t = torch.from_numpy(x)
            return t.to(dtype) if t.is_floating_point() else t

        self._tensors = {k: Tensor(v) for k, v in a.items()}
        self._metrics = {k: Tensor(v) for k, v in metrics.items()}
        self._energies = {k: Tensor(v) for k, v in energies.items()}
        self._length = N

    def __len__(self) -> int:
        return self._length

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not -self._length <= i < self._length:
            raise IndexError(f"index {i} out of range for a GraspDataset of {self._length}")
        item: dict[str, Any] = {k: v[i] for k, v in self._tensors.items()}
        item["metrics"] = {k: v[i] for k, v in self._metrics.items()}
        item["energies"] = {k: v[i] for k, v in self._energies.items()}
        return item

