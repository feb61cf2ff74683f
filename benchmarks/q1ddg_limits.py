#!/usr/bin/env python3
"""Benchmark: what holds Liu et al.'s Q1 (``Q1_ddg``) of a set of pre-grasps down?

    .venv/bin/python benchmarks/q1ddg_limits.py --pregrasps benchmarks/data/synpl_unseen_pregrasps \
        --out FILE

For every object of every pre-grasp it measures ``Q1_ddg`` (``generalized_q1.ContactsQ1``
on the hand's contact candidates, as ``GeneralizedQ1`` does) and the same metric with one
thing changed at a time, to separate the two ways a grasp scores low:

- **distance**: the candidates are too far from the surface. ``near_weigh_one``: every
  candidate within 1 cm weighs 1 instead of exp(-60 |d|); ``assigned``: the record's own
  assigned contacts (within about 1 mm after the program) instead of the candidates;
  ``union``: both sets.
- **coverage**: some wrench direction has no contact pushing along it. ``binding_axis``:
  the dominant world axis of the force part of the direction that sets the object's value;
  ``binding_towards_other``: its horizontal cosine with the direction from the other object
  (near 1 would mean the missing contact is on the side the objects share).

It prints a JSON summary: the means over objects and over grasps (minimum over objects, as
reported), the candidate counts within 1 and 3 mm, and the binding axes' histogram; ``--out``
gets it with the run's provenance and one row per object.
"""

import argparse
import collections
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from mgdrake.dataset.sources import LoadPreGraspsFrom
from mgdrake.evaluation.pregrasp import ContactPointsW
from mgdrake.grasp.generalized_q1 import (
    ConeSupport,
    ContactsQ1,
    GeneralizedQ1Config,
    WrenchDirections,
)
from mgdrake.grasp.penetration import MeshDistanceField
from mgdrake.grasp.pregrasp import HandArrays
from mgdrake.hand.hand_model import HandModel
from mgdrake.provenance import RunProvenance

NEAR_M = 0.01  # "near" for near_weigh_one [m]


def BindingForce(points, inward, distances, com, config: GeneralizedQ1Config) -> np.ndarray:
    """The force part of the grid direction that sets one object's Q1_ddg (its minimum)."""
    s = WrenchDirections(config.grid_levels)
    p = points - com
    r = s[:, None, :3] + config.torque_scale * np.cross(s[:, None, 3:], p[None])
    a = (r * inward[None]).sum(-1)
    b = np.linalg.norm(r - a[..., None] * inward[None], axis=-1)
    support = ConeSupport(a, b, friction=config.friction) * np.exp(
        -config.distance_decay * np.abs(distances))[None]
    return s[support.max(axis=1).argmin(), :3]


def ObjectRows(hand: HandModel, pregrasp, config: GeneralizedQ1Config) -> list[dict]:
    """One row per object of a pre-grasp: its Q1_ddg variants and binding direction."""
    R, p, q = (torch.as_tensor(a) for a in HandArrays([pregrasp]))
    with torch.no_grad():
        candidates = hand.ContactCandidates(R, p, q)[0][0].double().numpy()
    assigned = ContactPointsW(hand, [pregrasp])[0]
    X = [np.asarray(o.X_WO.GetAsMatrix4()) for o in pregrasp.scene.objects]
    rows = []
    for o, spec in enumerate(pregrasp.scene.Specs()):
        field = MeshDistanceField(spec.LoadMesh().apply_transform(X[o]))
        com = X[o][:3, 3]

        def Measured(points):
            d, closest, _ = field.ClosestPoints(points)
            return closest, -field.Normals(closest), d

        c, n, d = Measured(candidates)
        row = {"object": spec.name, "Q1_ddg": ContactsQ1(c, n, d, com, config=config),
               # distance 0 (weight 1) within NEAR_M, the rest as far as max_distance allows
               "near_weigh_one": ContactsQ1(c, n, np.where(np.abs(d) <= NEAR_M, 0.0, d), com,
                                            config=config),
               "assigned": ContactsQ1(*Measured(assigned[o]), com, config=config),
               "union": ContactsQ1(*Measured(np.vstack([candidates, assigned[o]])), com,
                                   config=config),
               "within_1mm": int((np.abs(d) <= 0.001).sum()),
               "within_3mm": int((np.abs(d) <= 0.003).sum())}
        force = BindingForce(c, n, d, com, config)
        axis = int(np.abs(force).argmax())
        row["binding_axis"] = "xyz"[axis] + ("+" if force[axis] > 0 else "-")
        if len(X) == 2:
            away, horizontal = com - X[1 - o][:3, 3], force.copy()
            away[2] = horizontal[2] = 0.0
            row["binding_towards_other"] = float(
                horizontal @ away / (np.linalg.norm(horizontal) * np.linalg.norm(away) + 1e-12))
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pregrasps", type=Path, required=True)
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    provenance = RunProvenance()
    hand, config = HandModel(dtype=torch.float64), GeneralizedQ1Config()
    pregrasps = LoadPreGraspsFrom(args.pregrasps)
    per_grasp = [ObjectRows(hand, g, config) for g in pregrasps]
    rows = [r for grasp in per_grasp for r in grasp]
    variants = ("Q1_ddg", "near_weigh_one", "assigned", "union")
    out = {"provenance": provenance, "pregrasps_dir": str(args.pregrasps),
           "pregrasps": len(pregrasps), "objects": len(rows),
           "per_object_mean": {k: float(np.mean([r[k] for r in rows])) for k in variants},
           "per_grasp_mean": {k: float(np.mean([min(r[k] for r in g) for g in per_grasp]))
                              for k in variants},
           "candidates_within_1mm_mean": float(np.mean([r["within_1mm"] for r in rows])),
           "candidates_within_3mm_mean": float(np.mean([r["within_3mm"] for r in rows])),
           "candidates": len(hand.contact_candidates_L),
           "binding_axis": dict(collections.Counter(r["binding_axis"] for r in rows)),
           "rows": rows}
    towards = [r["binding_towards_other"] for r in rows if "binding_towards_other" in r]
    if towards:
        out["binding_towards_other_mean"] = float(np.mean(towards))
        out["binding_towards_other_above_half"] = int(np.sum(np.array(towards) > 0.5))
    # The summary on stdout; the per-object rows only in the file.
    print(json.dumps({k: v for k, v in out.items() if k != "rows"}, indent=1))
    if args.out:
        args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
