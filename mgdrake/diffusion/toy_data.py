"""Proxy grasp data for testing the diffusion machinery before Grasp'Em exists.

NOT grasps: ``ToyGraspBatch`` places the palm above the objects, palm down, with a random
palm direction, and flexes the fingers by an amount that depends on the objects' height, with
a few millimetres of noise. The hand pose is therefore a simple function of the object
geometry plus noise, which is what a conditional model must learn; whether the result holds
anything is not checked. Records carry ``provenance.method = "proxy"`` so they cannot be
mistaken for synthesised grasps. Use them only for tests and smoke runs.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from mgdrake.dataset.store import GraspBatch, TaskKey, WriteShard
from mgdrake.diffusion.canonical import DirectionYaw, PalmYaw, PoseVectors, YawRotation
from mgdrake.diffusion.sampler import DiffusionSampler
from mgdrake.grasp.pregrasp import PreGraspsFromBatch
from mgdrake.hand.hand_model import HandModel
from mgdrake.objects import GetObjectSpec

METHOD = "proxy"
_FORWARD_OFFSET = 0.07  # m from the palm origin to the point above the objects' centre
_CLEARANCE = 0.03  # m from the highest object point to the palm


def _RestingObjectPoses(names, rng) -> np.ndarray:
    """(O, 4, 4): each object upright (mesh frame), random yaw, side by side on the table."""
    O = len(names)
    centre = rng.uniform(-0.03, 0.03, 2)
    angle = rng.uniform(-np.pi, np.pi)
    direction = np.array([np.cos(angle), np.sin(angle)])
    X = np.tile(np.eye(4), (O, 1, 1))
    for o, name in enumerate(names):
        mesh = GetObjectSpec(name).LoadMesh()
        X[o, :3, :3] = YawRotation(np.array(rng.uniform(-np.pi, np.pi)))
        X[o, :2, 3] = centre + (o - (O - 1) / 2) * 0.075 * direction
        X[o, 2, 3] = -mesh.bounds[0, 2]
    return X


def ToyGraspBatch(object_names: list[str], num: int, *, seed: int,
                  hand: HandModel | None = None) -> GraspBatch:
    """``num`` proxy grasps of one random placement of ``object_names`` (see the docstring).

    Args:
        object_names: registry names.
        num: records.
        seed: the random seed (same seed, same batch).
        hand: the hand model (its limits and coupling); default a new one.

    Returns:
        A GraspBatch with empty contacts (K = 0) and method "proxy".
    """
    hand = hand or HandModel()
    rng = np.random.default_rng(seed)
    X_WO = _RestingObjectPoses(object_names, rng)
    extents = [GetObjectSpec(n).LoadMesh().extents for n in object_names]
    top = max(e[2] for e in extents)
    centre = np.array([*X_WO[:, :2, 3].mean(0), 0.0])
    yaw = rng.uniform(-np.pi, np.pi, num)
    forward = np.stack([np.cos(yaw), np.sin(yaw), np.zeros(num)], -1)  # palm +z
    up = np.tile([0.0, 0.0, 1.0], (num, 1))  # palm +y (the palm faces -y: down)
    R = np.stack([np.cross(up, forward), up, forward], axis=-1)
    p = (centre + [0.0, 0.0, top + _CLEARANCE] - _FORWARD_OFFSET * forward
         + rng.normal(0.0, 0.003, (num, 3)))
    X_WH = np.tile(np.eye(4), (num, 1, 1))
    X_WH[:, :3, :3], X_WH[:, :3, 3] = R, p
    lower, upper = hand.lower.double().numpy(), hand.upper.double().numpy()
    flexion = np.clip(0.9 - 6.0 * top, 0.1, 0.9)  # lower objects: fingers curl more
    q = np.clip(flexion * upper + rng.normal(0.0, 0.05, (num, len(upper))), lower, upper)
    q = hand.ApplyCoupling(torch.as_tensor(q, dtype=hand.dtype)).double().numpy()
    O = len(object_names)
    return GraspBatch(
        object_names=list(object_names),
        object_scales=np.array([GetObjectSpec(n).scale for n in object_names]),
        X_WO=np.broadcast_to(PoseVectors(X_WO), (num, O, 7)).copy(),
        X_WH=PoseVectors(X_WH), q=q,
        contact_link=np.zeros((num, O, 0), np.int64), contact_p_L=np.zeros((num, O, 0, 3)),
        contact_candidate=np.zeros((num, O, 0), np.int64),
        provenance={"method": METHOD, "seed": int(seed)})


def WriteToyDataset(out_dir: Path, combinations: list[tuple[str, ...]], *, placements: int,
                    grasps_per_placement: int, seed: int) -> int:
    """Writes a proxy Grasp'Em directory; returns the number of records.

    Args:
        out_dir: the dataset directory.
        combinations: object combinations.
        placements: random placements per combination (one shard each).
        grasps_per_placement: records per placement.
        seed: base seed.
    """
    hand = HandModel()
    total = 0
    for c, combination in enumerate(combinations):
        for k in range(placements):
            batch_seed = seed * 100_003 + c * 1_009 + k
            batch = ToyGraspBatch(list(combination), grasps_per_placement, seed=batch_seed,
                                  hand=hand)
            WriteShard(Path(out_dir), TaskKey(list(combination), seed, k), batch)
            total += len(batch)
    return total


def CheckProxySampler(sampler, *, palm_direction=(0.3, -1.0, 0.0)) -> dict:
    """How well a sampler trained on proxy data reproduces the proxy rule on new placements.

    For three new placements (seeds 101-103, not used by ``WriteToyDataset`` with small
    seeds) it samples (256 on the first, 32 on the others) and reports the time, the keypoint
    IK error, the palm position's distance to the proxy rule, and, for 32 samples with a
    desired palm direction, the palm-direction error.

    Args:
        sampler: a ``DiffusionSampler``.
        palm_direction: the desired direction of the direction check.

    Returns:
        {combination: {measure: value}}.
    """
    axis = np.asarray(sampler.config.palm_direction_axis_H, dtype=np.float64)
    out = {}
    for combination, seed, n in ((("duck", "cube"), 101, 256), (("mouse", "pear"), 102, 32),
                                 (("cylinder", "knob"), 103, 32)):
        batch = ToyGraspBatch(list(combination), 1, seed=seed, hand=sampler.hand)
        scene = PreGraspsFromBatch(batch, sampler.hand.link_names)[0].scene
        start = time.perf_counter()
        grasps = sampler.sample(scene, n, seed=0)
        seconds = time.perf_counter() - start
        directed = sampler.sample(scene, 32, palm_direction=palm_direction, seed=1)
        R = np.stack([g.X_WH.rotation().matrix() for g in directed])
        error = np.degrees(np.abs(np.angle(np.exp(1j * (PalmYaw(R, axis)
                                                        - DirectionYaw(palm_direction))))))
        top = max(GetObjectSpec(name).LoadMesh().extents[2] for name in combination)
        centre = np.array([*np.mean([o.translation[:2] for o in scene.objects], 0), 0.0])
        distance = []
        for g in grasps:
            forward = g.X_WH.rotation().matrix()[:, 2] * [1.0, 1.0, 0.0]
            forward /= np.linalg.norm(forward)
            rule = centre + [0.0, 0.0, top + _CLEARANCE] - _FORWARD_OFFSET * forward
            distance.append(np.linalg.norm(g.X_WH.translation() - rule))
        ik = [g.metrics["ik_keypoint_error_mm"] for g in grasps]
        out["+".join(combination)] = {
            "samples": n, "seconds": seconds, "seconds_per_256": 256 * seconds / n,
            "ik_error_mm_median": float(np.median(ik)),
            "ik_error_mm_p90": float(np.percentile(ik, 90)),
            "palm_to_rule_mm_median": float(1000 * np.median(distance)),
            "palm_direction_error_deg_median": float(np.median(error)),
            "palm_direction_error_deg_max": float(np.max(error))}
    return out


if __name__ == "__main__":
    torch.set_num_threads(1)
    print(json.dumps(CheckProxySampler(DiffusionSampler(Path(sys.argv[1]))), indent=1))
