"""Hand representations for the diffusion model: Cartesian keypoints or the joint 31-vector.

- ``keypoints`` (the paper's choice): the 31 hand keypoints (``HandModel.Keypoints``) in the
  canonical frame, 93 numbers, as 31 tokens of 3. Decoding runs the keypoint IK.
- ``joints`` (the "Joint Angles" ablation of Table III a): the project's 31-vector
  [p_CH (3), 6D rotation of R_CH (6), q (22)], as one token of 31. Decoding orthonormalises
  the rotation, re-applies the coupling and clamps the joints to their limits.

Both are normalised per dimension with the training data's mean and standard deviation
before diffusion (``Normaliser``).
"""

from dataclasses import dataclass

import torch

from mgdrake.diffusion.keypoint_ik import KeypointIkConfig, SolveKeypointIk
from mgdrake.hand.hand_model import HandModel
from mgdrake.hand.rotation import MatrixFromRot6d, Rot6dFromMatrix

_MIN_STD = 1e-3


@dataclass
class DecodedHands:
    """Hand configurations decoded from samples, in the canonical frame.

    Attributes:
        R_CH: (B, 3, 3) palm orientations.
        p_CH: (B, 3) palm positions [m].
        q: (B, 22) finger joints, coupled and within limits.
        keypoint_error: (B,) largest distance between the sampled keypoints and those of the
            decoded configuration [m] (0 for the joint representation).
    """

    R_CH: torch.Tensor
    p_CH: torch.Tensor
    q: torch.Tensor
    keypoint_error: torch.Tensor


class HandRepresentation:
    """Encodes hand configurations to flat vectors and decodes samples back.

    Args:
        kind: ``keypoints`` or ``joints``.
        hand: the hand model (float64 recommended for IK).
    """

    def __init__(self, kind: str, hand: HandModel):
        self.kind = kind
        self.hand = hand
        num_keypoints = len(hand.keypoints_L)
        self.token_shape = (num_keypoints, 3) if kind == "keypoints" else (
            1, 9 + hand.num_finger_joints)

    @property
    def dim(self) -> int:
        """D, the flat vector size."""
        return self.token_shape[0] * self.token_shape[1]

    def Encode(self, R_CH: torch.Tensor, p_CH: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """(B, 3, 3), (B, 3), (B, 22) -> (B, D) vectors (float64)."""
        dtype = self.hand.dtype
        R_CH, p_CH, q = R_CH.to(dtype), p_CH.to(dtype), q.to(dtype)
        if self.kind == "keypoints":
            return self.hand.Keypoints(R_CH, p_CH, q).reshape(len(q), -1)
        return torch.cat([p_CH, Rot6dFromMatrix(R_CH), q], dim=1)

    def Decode(self, x: torch.Tensor, *, ik: KeypointIkConfig | None = None) -> DecodedHands:
        """(B, D) un-normalised samples -> hand configurations."""
        x = x.to(self.hand.dtype)
        if self.kind == "keypoints":
            result = SolveKeypointIk(self.hand, x.reshape(len(x), -1, 3), config=ik)
            return DecodedHands(R_CH=result.R_WH, p_CH=result.p_WH, q=result.q,
                                keypoint_error=result.max_error)
        q = self.hand.ClampToLimits(self.hand.ApplyCoupling(self.hand.ClampToLimits(x[:, 9:])))
        return DecodedHands(R_CH=MatrixFromRot6d(x[:, 3:9]), p_CH=x[:, :3], q=q,
                            keypoint_error=torch.zeros(len(x), dtype=x.dtype))


class Normaliser(torch.nn.Module):
    """Per-dimension affine normalisation, stored as buffers (saved with the weights).

    Args:
        dim: D.
    """

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def Fit(self, x: torch.Tensor) -> None:
        """Sets mean and std (floored at 1e-3) from (N, D) data."""
        self.mean.copy_(x.mean(0).float())
        self.std.copy_(x.std(0, unbiased=False).clamp_min(_MIN_STD).float()
                       if len(x) > 1 else torch.ones_like(self.std))

    def Normalise(self, x: torch.Tensor) -> torch.Tensor:
        return (x.float() - self.mean) / self.std

    def Denormalise(self, z: torch.Tensor) -> torch.Tensor:
        return z.double() * self.std.double() + self.mean.double()
