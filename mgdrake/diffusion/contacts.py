"""Contact assignment for sampled pre-grasps: the nearest hand contact candidates per object.

The diffusion model proposes a hand configuration, not contacts. For the PreGrasp record (and
for Q1) each object gets the ``num_contacts`` hand contact candidates
(``HandModel.contact_candidates_L``) nearest its surface (exact signed distance,
``penetration.MeshDistanceField``), each candidate going to at most one object: candidates are
taken greedily in order of increasing distance to their object. These are a starting point:
the pre-grasp program (``mgdrake.grasp.program``) refines hand and contacts together.
"""

import numpy as np
import torch

from mgdrake.grasp.penetration import MeshDistanceField
from mgdrake.hand.hand_model import HandModel


def NearestContacts(hand: HandModel, R_WH: torch.Tensor, p_WH: torch.Tensor, q: torch.Tensor,
                    fields: list[MeshDistanceField], *,
                    num_contacts: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Assigns distinct nearest contact candidates to each object.

    Args:
        hand: the hand model.
        R_WH, p_WH, q: (B, 3, 3), (B, 3), (B, 22) hand configurations.
        fields: one distance field per object, in the world frame.
        num_contacts: K, contacts per object (K * O <= number of candidates).

    Returns:
        ``(index, points_W, distance)``: (B, O, K) candidate indices, (B, O, K, 3) their world
        positions, (B, O, K) their signed distances to their object [m].
    """
    with torch.no_grad():
        x, _ = hand.ContactCandidates(R_WH.to(hand.dtype), p_WH.to(hand.dtype),
                                      q.to(hand.dtype))
    x = x.double().numpy()
    B, C, _ = x.shape
    O, K = len(fields), int(num_contacts)
    if O * K > C:
        raise ValueError(f"{O} objects x {K} contacts exceed the {C} contact candidates")
    d = np.stack([f.SignedDistance(x.reshape(-1, 3)).reshape(B, C) for f in fields], 1)
    index = np.zeros((B, O, K), np.int64)
    for b in range(B):
        taken = np.zeros(C, bool)
        count = np.zeros(O, np.int64)
        for flat in np.argsort(np.abs(d[b]), axis=None):
            o, c = divmod(int(flat), C)
            if taken[c] or count[o] == K:
                continue
            index[b, o, count[o]] = c
            count[o] += 1
            taken[c] = True
            if count.sum() == O * K:
                break
    points = np.take_along_axis(x[:, None], index[..., None], axis=2)
    distance = np.take_along_axis(d, index.reshape(B, O, K), axis=2)
    return index, points, distance
