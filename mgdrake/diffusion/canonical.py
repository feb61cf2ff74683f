"""Palm-direction (yaw) canonicalisation of scenes and grasps (paper Sec. II-B, Fig. 4).

The *palm direction* of a grasp is the horizontal projection of one palm-frame axis,
``DiffusionConfig.palm_direction_axis_H`` (default +z of the palm frame: wrist to fingers).
The *canonical frame* C of a scene and a palm direction is

    X_WC = translate(c) * Rz(yaw),

where ``c = (mean x, mean y, 0)`` of the object origins (on the table top) and ``yaw`` is the
palm direction's angle from world +x. In C the palm direction points along +x and the objects
sit around the z axis; z (height above the table) is unchanged. Training expresses every grasp
and its objects in C, so the model only learns palm-aligned grasps (one DoF less). Sampling
with a desired palm direction ``d`` builds C from ``d`` instead, samples the hand in C, and
maps it back with X_WH = X_WC X_CH, whose palm direction is then ``d`` (Fig. 4). A palm axis
that is vertical (no horizontal projection) gets yaw 0.

Everything here is numpy float64 on batches of 4x4 homogeneous transforms.
"""

import numpy as np
from pydrake.all import RotationMatrix

_VERTICAL_TOLERANCE = 1e-9


def PoseMatrices(pose7: np.ndarray) -> np.ndarray:
    """(..., 7) poses [x, y, z, qw, qx, qy, qz] -> (..., 4, 4) transforms."""
    pose7 = np.asarray(pose7, dtype=np.float64)
    q = pose7[..., 3:7] / np.linalg.norm(pose7[..., 3:7], axis=-1, keepdims=True)
    w, x, y, z = (q[..., i] for i in range(4))
    R = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)
    X = np.zeros(pose7.shape[:-1] + (4, 4))
    X[..., :3, :3] = R.reshape(pose7.shape[:-1] + (3, 3))
    X[..., :3, 3] = pose7[..., :3]
    X[..., 3, 3] = 1.0
    return X


def Inverse(X: np.ndarray) -> np.ndarray:
    """(..., 4, 4) rigid transforms -> their inverses."""
    R_T = np.swapaxes(X[..., :3, :3], -1, -2)
    out = np.zeros_like(X)
    out[..., :3, :3] = R_T
    out[..., :3, 3] = -(R_T @ X[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def YawRotation(yaw: np.ndarray) -> np.ndarray:
    """(...,) angles -> (..., 3, 3) rotations about world z."""
    c, s = np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros_like(c), np.ones_like(c)
    return np.stack([c, -s, zero, s, c, zero, zero, zero, one], -1).reshape(
        np.shape(yaw) + (3, 3))


def PalmYaw(R_WH: np.ndarray, axis_H: np.ndarray) -> np.ndarray:
    """The palm direction's angle from world +x.

    Args:
        R_WH: (N, 3, 3) palm orientations.
        axis_H: (3,) the palm-frame axis that defines the palm direction.

    Returns:
        (N,) yaw in (-pi, pi]; 0 where the axis is vertical.
    """
    d = np.asarray(R_WH) @ np.asarray(axis_H, dtype=np.float64)
    horizontal = np.hypot(d[:, 0], d[:, 1])
    return np.where(horizontal > _VERTICAL_TOLERANCE, np.arctan2(d[:, 1], d[:, 0]), 0.0)


def DirectionYaw(direction: np.ndarray) -> float:
    """The angle from world +x of a desired palm direction's horizontal projection.

    Raises:
        ValueError: the direction has no horizontal component.
    """
    d = np.asarray(direction, dtype=np.float64).reshape(-1)
    if d.shape != (3,) and d.shape != (2,):
        raise ValueError(f"a palm direction is a 2- or 3-vector, got shape {d.shape}")
    if np.hypot(d[0], d[1]) <= _VERTICAL_TOLERANCE:
        raise ValueError(f"palm direction {d.tolist()} is vertical: give a direction with a "
                         "horizontal component (it is projected on the table)")
    return float(np.arctan2(d[1], d[0]))


def SceneCentre(p_WO: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(N, O, 3) object origins (and an (N, O) validity mask) -> (N, 3) centres on the table."""
    p_WO = np.asarray(p_WO, dtype=np.float64)
    m = np.ones(p_WO.shape[:2]) if mask is None else np.asarray(mask, dtype=np.float64)
    xy = (p_WO[..., :2] * m[..., None]).sum(1) / m.sum(1, keepdims=True)
    return np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)


def CanonicalFrames(centre: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """X_WC = translate(centre) * Rz(yaw): (N, 3), (N,) -> (N, 4, 4)."""
    X = np.zeros((len(yaw), 4, 4))
    X[:, :3, :3] = YawRotation(np.asarray(yaw, dtype=np.float64))
    X[:, :3, 3] = centre
    X[:, 3, 3] = 1.0
    return X


def Canonicalise(X_WH: np.ndarray, X_WO: np.ndarray, axis_H: np.ndarray,
                 mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Expresses grasps and their objects in their palm-aligned canonical frames.

    Args:
        X_WH: (N, 4, 4) palm poses.
        X_WO: (N, O, 4, 4) object poses.
        axis_H: (3,) the palm-direction axis.
        mask: (N, O) valid objects (padded slots are ignored for the centre).

    Returns:
        ``(X_WC, X_CH, X_CO)``: (N, 4, 4), (N, 4, 4), (N, O, 4, 4).
    """
    X_WC = CanonicalFrames(SceneCentre(X_WO[..., :3, 3], mask),
                           PalmYaw(X_WH[:, :3, :3], axis_H))
    X_CW = Inverse(X_WC)
    return X_WC, X_CW @ X_WH, X_CW[:, None] @ X_WO


def PoseVectors(X: np.ndarray) -> np.ndarray:
    """(N, 4, 4) transforms -> (N, 7) poses [x, y, z, qw, qx, qy, qz] (qw >= 0)."""
    X = np.asarray(X, dtype=np.float64)
    wxyz = []
    for R in X[:, :3, :3]:
        q = RotationMatrix(RotationMatrix.ProjectToRotationMatrix(R)).ToQuaternion()
        v = np.array([q.w(), q.x(), q.y(), q.z()])
        wxyz.append(v if v[0] >= 0 else -v)
    return np.concatenate([X[:, :3, 3], np.reshape(wxyz, (-1, 4))], axis=1)
