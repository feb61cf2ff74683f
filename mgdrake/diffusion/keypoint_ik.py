"""Keypoint inverse kinematics: palm pose and finger joints from 31 Cartesian keypoints.

The diffusion model outputs the hand as keypoints (paper Sec. II-B); this recovers a hand
configuration ``(R_WH, p_WH, q)`` that reproduces them, in torch, batched:

1. the palm pose in closed form: the Kabsch fit of the 6 palm keypoints to their palm-frame
   positions (as the reference release does), with the fingers open;
2. projected Levenberg-Marquardt on the palm translation, a world-frame rotation increment
   and the 18 independent finger joints, minimising the sum of squared keypoint distances.
   The Jacobian is taken by forward differences in float64 (one batched forward-kinematics
   call per iteration); after every step the joints are projected onto their limits, and a
   step is kept only if it lowers the cost (else the damping grows). The 22 joints are always
   expanded from the 18 by ``HandModel.ExpandActuated``, so the coupling J0 = J1 holds.

Adam on the same cost (the release's choice) needed 500 steps to reach a few millimetres
on random configurations; 30 LM iterations reach micrometres.
"""

from dataclasses import dataclass

import torch

from mgdrake.hand.hand_model import HandModel
from mgdrake.robot import PALM_LINK

_POSE_DOF = 6  # translation, rotation increment


@dataclass
class KeypointIkConfig:
    """Settings of ``SolveKeypointIk``.

    Attributes:
        iterations: Levenberg-Marquardt iterations.
        initial_damping: initial LM damping (relative to the diagonal of J^T J).
        difference_step: forward-difference step of the Jacobian [m, rad].
        tolerance: stop when every sample's largest keypoint error is below this [m].
    """

    iterations: int = 30
    initial_damping: float = 1e-3
    difference_step: float = 1e-6
    tolerance: float = 1e-6


@dataclass
class KeypointIkResult:
    """A batch of IK solutions (in the hand model's dtype).

    Attributes:
        R_WH: (B, 3, 3) palm orientations.
        p_WH: (B, 3) palm positions [m].
        q: (B, 22) finger joints, within limits and coupled.
        max_error: (B,) largest keypoint distance [m].
        rms_error: (B,) root-mean-square keypoint distance [m].
    """

    R_WH: torch.Tensor
    p_WH: torch.Tensor
    q: torch.Tensor
    max_error: torch.Tensor
    rms_error: torch.Tensor


def KabschPalmPose(hand: HandModel, keypoints_W: torch.Tensor) -> tuple[torch.Tensor,
                                                                         torch.Tensor]:
    """The palm pose that best maps the palm keypoints (least squares, proper rotation).

    Args:
        hand: the hand model (its palm keypoints in the palm frame).
        keypoints_W: (B, 31, 3) target keypoints.

    Returns:
        R_WH (B, 3, 3), p_WH (B, 3).
    """
    palm = [i for i, link in enumerate(hand.keypoints_L.link) if link == PALM_LINK]
    p_H = torch.as_tensor(hand.keypoints_L.p_L[palm], dtype=keypoints_W.dtype)
    p_W = keypoints_W[:, palm]
    mean_H, mean_W = p_H.mean(0), p_W.mean(1)
    H = (p_H - mean_H).T[None] @ (p_W - mean_W[:, None])  # (B, 3, 3)
    U, _, Vh = torch.linalg.svd(H)
    d = torch.sign(torch.linalg.det(Vh.transpose(1, 2) @ U.transpose(1, 2)))
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1))
    R = Vh.transpose(1, 2) @ D @ U.transpose(1, 2)
    return R, mean_W - (R @ mean_H[:, None])[..., 0]


def _RotationIncrement(w: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors -> (..., 3, 3) by Rodrigues' formula."""
    angle = w.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    k = w / angle
    K = torch.zeros(w.shape[:-1] + (3, 3), dtype=w.dtype, device=w.device)
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - K.transpose(-1, -2)
    s, c = torch.sin(angle)[..., None], torch.cos(angle)[..., None]
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(K)
    return eye + s * K + (1 - c) * (K @ K)


def _Apply(R, p, q_act, delta):
    """The configuration moved by ``delta`` (B, 24): translation, rotation vector, joints."""
    return (_RotationIncrement(delta[:, 3:6]) @ R, p + delta[:, :3],
            q_act + delta[:, _POSE_DOF:])


def SolveKeypointIk(hand: HandModel, keypoints_W: torch.Tensor, *,
                    config: KeypointIkConfig | None = None) -> KeypointIkResult:
    """Recovers hand configurations from keypoints (see the module docstring).

    Args:
        hand: the hand model; a float64 model gives the most accurate Jacobian.
        keypoints_W: (B, 31, 3) target keypoints [m].
        config: solver settings.

    Returns:
        The solutions and their keypoint errors.
    """
    config = config or KeypointIkConfig()
    dtype = hand.dtype
    target = keypoints_W.detach().to(dtype).reshape(keypoints_W.shape[0], -1)
    B = target.shape[0]
    lower, upper = hand.Actuated(hand.lower[None])[0], hand.Actuated(hand.upper[None])[0]

    def Residual(R, p, q_act):
        k = hand.Keypoints(R, p, hand.ExpandActuated(q_act))
        return k.reshape(k.shape[0], -1) - target.repeat_interleave(
            k.shape[0] // B, dim=0)

    with torch.no_grad():
        R, p = KabschPalmPose(hand, target.reshape(B, -1, 3))
        q_act = torch.zeros(B, len(lower), dtype=dtype).clamp(lower, upper)
        n = _POSE_DOF + q_act.shape[1]
        steps = config.difference_step * torch.eye(n, dtype=dtype)
        damping = torch.full((B,), config.initial_damping, dtype=dtype)
        r = Residual(R, p, q_act)
        cost = r.square().sum(-1)
        for _ in range(config.iterations):
            if (r.reshape(B, -1, 3).norm(dim=-1).amax(-1) < config.tolerance).all():
                break
            # Forward differences: the base and its n perturbations in one FK call.
            delta = steps[None].expand(B, n, n).reshape(B * n, n)
            moved = _Apply(R.repeat_interleave(n, 0), p.repeat_interleave(n, 0),
                           q_act.repeat_interleave(n, 0), delta)
            J = ((Residual(*moved).reshape(B, n, -1) - r[:, None])
                 / config.difference_step).transpose(1, 2)  # (B, 93, n)
            JtJ = J.transpose(1, 2) @ J
            Jtr = (J.transpose(1, 2) @ r[..., None])[..., 0]
            diagonal = torch.diagonal(JtJ, dim1=1, dim2=2).clamp_min(1e-12)
            A = JtJ + torch.diag_embed(damping[:, None] * diagonal)
            step = -torch.linalg.solve(A, Jtr)
            R_new, p_new, q_new = _Apply(R, p, q_act, step)
            q_new = torch.maximum(torch.minimum(q_new, upper), lower)
            r_new = Residual(R_new, p_new, q_new)
            cost_new = r_new.square().sum(-1)
            better = cost_new < cost
            R = torch.where(better[:, None, None], R_new, R)
            p = torch.where(better[:, None], p_new, p)
            q_act = torch.where(better[:, None], q_new, q_act)
            r = torch.where(better[:, None], r_new, r)
            cost = torch.where(better, cost_new, cost)
            damping = torch.where(better, damping / 3, damping * 4).clamp(1e-9, 1e6)
        distance = r.reshape(B, -1, 3).norm(dim=-1)
        return KeypointIkResult(R_WH=R, p_WH=p, q=hand.ExpandActuated(q_act),
                                max_error=distance.amax(-1),
                                rms_error=distance.square().mean(-1).sqrt())
