"""Object surfaces for the denoiser's surface features: nearest surface points of keypoints.

``ObjectSurfaces`` holds the surface points of a batch's (B, O) object slots in the canonical
frame and answers, for (B, K) keypoints, the nearest point of each slot's object. Two exact
searches give the same answer:

- brute force over explicit clouds (``FromClouds``): what training uses (batch 64);
- a k-d tree per object in its own frame (``FromBank(..., trees=True)``): the keypoints are
  moved into each object's frame instead of the object's points into the canonical frame,
  so one tree serves every sample of an object whatever its pose. Sampling uses it: the
  brute-force search over 2 x 2048 points for 31 keypoints of 256 samples at 50 steps took
  8 of a batch's 22 s.
"""

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from mgdrake.diffusion.pointcloud import CloudsInFrame


@dataclass
class ObjectSurfaces:
    """Surface points of (B, O) object slots (construct with ``FromClouds``/``FromBank``).

    Attributes:
        clouds: (B, O, S, 3) points in the canonical frame [m], or None (trees only).
        bank: (N, S, 3) object-frame points of the bank objects (trees only).
        bank_index: (B, O) the bank object of each slot (trees only).
        X_CO: (B, O, 4, 4) slot poses in the canonical frame (trees only).
        trees: per bank object, its k-d tree (trees only).
    """

    clouds: torch.Tensor | None = None
    bank: torch.Tensor | None = None
    bank_index: torch.Tensor | None = None
    X_CO: torch.Tensor | None = None
    trees: dict[int, cKDTree] | None = None

    @staticmethod
    def FromClouds(clouds: torch.Tensor) -> "ObjectSurfaces":
        """Brute-force search over (B, O, S, 3) canonical-frame clouds."""
        return ObjectSurfaces(clouds=clouds)

    @staticmethod
    def FromBank(bank: torch.Tensor, bank_index: torch.Tensor, X_CO: torch.Tensor, *,
                 trees: bool) -> "ObjectSurfaces":
        """Every bank point of each slot: (N, S, 3) banks, (B, O) slots, (B, O, 4, 4) poses.

        Args:
            trees: search with a k-d tree per bank object instead of brute force.
        """
        if not trees:
            every = torch.arange(bank.shape[1]).expand(*bank_index.shape, -1)
            return ObjectSurfaces.FromClouds(CloudsInFrame(bank, bank_index, X_CO, every))
        used = sorted({int(i) for i in bank_index.unique()})
        return ObjectSurfaces(bank=bank, bank_index=bank_index, X_CO=X_CO,
                              trees={i: cKDTree(bank[i].double().numpy()) for i in used})

    def Centroids(self) -> torch.Tensor:
        """(B, O, 3) the centroid of each slot's points [m]."""
        if self.clouds is not None:
            return self.clouds.mean(dim=2)
        mean_O = self.bank.mean(dim=1)[self.bank_index]  # (B, O, 3)
        R, t = self.X_CO[..., :3, :3], self.X_CO[..., :3, 3]
        return torch.einsum("boij,boj->boi", R, mean_O) + t

    def Nearest(self, keypoints: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each slot's nearest surface point to each keypoint.

        Args:
            keypoints: (B, K, 3) canonical-frame points [m].

        Returns:
            ``(distance, point)``: (B, K, O) distances [m] and (B, K, O, 3) the points.
        """
        if self.clouds is not None:
            O = self.clouds.shape[1]
            distance, point = [], []
            for o in range(O):  # one object at a time bounds the (B, K, S) memory
                d, index = torch.cdist(keypoints, self.clouds[:, o]).min(dim=-1)
                distance.append(d)
                point.append(self.clouds[:, o].gather(1, index[..., None].expand(-1, -1, 3)))
            return torch.stack(distance, dim=-1), torch.stack(point, dim=2)
        R, t = self.X_CO[..., :3, :3], self.X_CO[..., :3, 3]
        # p_O = R^T (p_C - t) for every keypoint and slot: (B, O, K, 3).
        p_O = torch.einsum("boji,bokj->boki", R, keypoints[:, None] - t[:, :, None])
        index = np.zeros(p_O.shape[:3], dtype=np.int64)
        p = p_O.double().numpy()
        for bank_row, tree in self.trees.items():
            rows = (self.bank_index == bank_row).numpy()
            index[rows] = tree.query(p[rows])[1]
        index = torch.as_tensor(index)
        point_O = self.bank[self.bank_index[..., None], index]  # (B, O, K, 3)
        point = torch.einsum("boij,bokj->boki", R, point_O) + t[:, :, None]
        distance = (point - keypoints[:, None]).norm(dim=-1)
        return distance.permute(0, 2, 1), point.permute(0, 2, 1, 3)
