"""Training examples for the diffusion model from Grasp'Em shards.

``BuildExamples`` turns ``GraspBatch`` records into canonical-frame training examples once:
each grasp and its objects are rotated about world z (and centred) so the palm direction
points along +x (``canonical.Canonicalise``); the target is the hand in that frame in the
chosen representation; the objects are kept as (bank index, X_CO), so the point clouds are
built per step (``MakeBatch``) without storing N clouds. ``MakeBatch`` picks a seeded random
view (fixed point subset, ``pointcloud.ObjectViews``) of each object and shuffles the object
slots of each example.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from mgdrake.dataset.store import GraspBatch, ReadDataset
from mgdrake.diffusion.canonical import Canonicalise, PoseMatrices
from mgdrake.diffusion.config import DiffusionConfig, DiffusionError
from mgdrake.diffusion.pointcloud import (
    CloudsInFrame,
    Groups,
    MakeObjectViews,
    ObjectKey,
    ObjectPointBank,
    ObjectViews,
    SelectViews,
    SpecFor,
)
from mgdrake.diffusion.representation import HandRepresentation
from mgdrake.diffusion.splits import IsTrainingCombination
from mgdrake.diffusion.surface import ObjectSurfaces


@dataclass
class TrainingExamples:
    """Canonicalised training examples.

    Attributes:
        x0: (N, D) float64 targets in the representation (not normalised).
        X_CO: (N, O, 4, 4) float32 object poses in the canonical frame (identity if padded).
        bank_index: (N, O) int64 index into ``bank`` (0 where padded).
        mask: (N, O) bool, True for real objects.
        bank: (K, S, 3) float32 object-frame surface points of the K objects.
        views: the encoder views of each bank.
        keys: the K object keys (``pointcloud.ObjectKey``).
        combinations: (N) the object names of each record, joined by '+'.
    """

    x0: torch.Tensor
    X_CO: torch.Tensor
    bank_index: torch.Tensor
    mask: torch.Tensor
    bank: torch.Tensor
    views: ObjectViews
    keys: list[str]
    combinations: list[str]

    def __len__(self) -> int:
        return int(self.x0.shape[0])


def LoadTrainingBatches(data_dir: Path, *, exclude_held_out: bool) -> list[GraspBatch]:
    """The non-empty shards of a dataset directory, without the held-out combinations.

    Args:
        data_dir: a Grasp'Em dataset directory.
        exclude_held_out: drop Gen-Com pairs and combinations with non-training objects.

    Raises:
        DiffusionError: no usable record.
    """
    batches = [b for b in ReadDataset(Path(data_dir)) if len(b)]
    if exclude_held_out:
        batches = [b for b in batches if IsTrainingCombination(b.object_names)]
    if not batches:
        raise DiffusionError(
            f"{data_dir} has no training records (after excluding the held-out pairs: "
            f"{exclude_held_out}); synthesise some with apps/synthesize.py")
    return batches


def BuildExamples(batches: list[GraspBatch], *, config: DiffusionConfig,
                  representation: HandRepresentation,
                  bank: ObjectPointBank) -> TrainingExamples:
    """Canonicalises records into training examples (see the module docstring).

    Raises:
        DiffusionError: a record has more objects than the model's slots.
    """
    O = config.denoiser.max_objects
    too_many = [b.object_names for b in batches if b.num_objects > O]
    if too_many:
        raise DiffusionError(f"combinations {too_many[:3]} have more than max_objects={O} "
                             "objects; raise denoiser.max_objects")
    keys: list[str] = []
    specs = []
    parts = {"x0": [], "X_CO": [], "bank_index": [], "mask": []}
    combinations: list[str] = []
    axis = np.asarray(config.palm_direction_axis_H, dtype=np.float64)
    for b in batches:
        index = []
        for name, scale in zip(b.object_names, b.object_scales):
            key = ObjectKey(name, scale)
            if key not in keys:
                keys.append(key)
                specs.append(SpecFor(name, scale))
            index.append(keys.index(key))
        N, n = len(b), b.num_objects
        X_WH = PoseMatrices(b.X_WH)
        X_WO = np.tile(np.eye(4), (N, O, 1, 1))
        X_WO[:, :n] = PoseMatrices(b.X_WO)
        mask = np.zeros((N, O), bool)
        mask[:, :n] = True
        _, X_CH, X_CO = Canonicalise(X_WH, X_WO, axis, mask)
        X_CO[~mask] = np.eye(4)
        x0 = representation.Encode(torch.as_tensor(X_CH[:, :3, :3]),
                                   torch.as_tensor(X_CH[:, :3, 3]), torch.as_tensor(b.q))
        parts["x0"].append(x0.double())
        parts["X_CO"].append(torch.as_tensor(X_CO, dtype=torch.float32))
        bank_index = np.zeros((N, O), np.int64)
        bank_index[:, :n] = index
        parts["bank_index"].append(torch.as_tensor(bank_index))
        parts["mask"].append(torch.as_tensor(mask))
        combinations += ["+".join(b.object_names)] * N
    points = bank.Stack(specs)
    views = MakeObjectViews(points, config=config.encoder, length_scale=config.length_scale,
                            seed=config.point_cloud_seed)
    return TrainingExamples(**{k: torch.cat(v) for k, v in parts.items()}, bank=points,
                            views=views, keys=keys, combinations=combinations)


def SplitIndices(n: int, *, fraction: float, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A seeded (train, validation) split of range(n); validation may be empty."""
    order = torch.randperm(n, generator=torch.Generator().manual_seed(seed))
    num_validation = int(fraction * n) if n > 1 else 0
    return order[num_validation:], order[:num_validation]


def ShuffleSlots(mask: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """(B, O) per-example permutations of the real object slots (padded slots stay last)."""
    keys = torch.rand(mask.shape, generator=generator) + (~mask).float() * 2
    return keys.argsort(dim=1)


class TrainingBatch(NamedTuple):
    """One batch (``MakeBatch``).

    Attributes:
        x0: (B, D) float64 un-normalised targets.
        points: (B, O, P, 3) float32 object clouds in the canonical frame [m].
        mask: (B, O) bool, True for real objects.
        groups: the clouds' encoder groups.
        surface: the slots' surfaces (every bank point, brute-force search) or None.
    """

    x0: torch.Tensor
    points: torch.Tensor
    mask: torch.Tensor
    groups: Groups
    surface: ObjectSurfaces | None


def MakeBatch(examples: TrainingExamples, indices: torch.Tensor, *,
              generator: torch.Generator, shuffle_slots: bool = True,
              surface: bool = False) -> TrainingBatch:
    """One batch: targets, object clouds in the canonical frame, object mask, grouping.

    Args:
        examples: the examples.
        indices: (B,) which examples.
        generator: seeds the view choice and the slot shuffles.
        shuffle_slots: permute the objects of each example.
        surface: also the slots' surfaces, for a model with surface features.

    Returns:
        The batch.
    """
    mask = examples.mask[indices]
    bank_index, X_CO = examples.bank_index[indices], examples.X_CO[indices]
    if shuffle_slots:
        order = ShuffleSlots(mask, generator)
        mask = mask.gather(1, order)
        bank_index = bank_index.gather(1, order)
        X_CO = X_CO.gather(1, order[..., None, None].expand(-1, -1, 4, 4))
    view = torch.randint(0, examples.views.num_views, mask.shape, generator=generator)
    subset, groups = SelectViews(examples.views, bank_index, view)
    points = CloudsInFrame(examples.bank, bank_index, X_CO, subset)
    surfaces = (ObjectSurfaces.FromBank(examples.bank, bank_index, X_CO, trees=False)
                if surface else None)
    return TrainingBatch(examples.x0[indices], points, mask, groups, surfaces)
