"""``synthesis_tasks.AcceptedBatch`` drops accepted grasps whose exact penetration is too deep."""

import math

import torch

from mgdrake.dataset.synthesis_tasks import AcceptedBatch
from mgdrake.grasp.energy import GraspObjects
from mgdrake.grasp.proposals import MAX_EXACT_PN_MM
from mgdrake.grasp.provenance import MakeProvenance
from mgdrake.grasp.synthesis import SynthesisResult
from mgdrake.hand.hand_model import HandModel
from mgdrake.scene import SampleTabletopScene


def test_a_hand_inside_the_object_is_dropped_and_counted():
    hand = HandModel()
    scene = SampleTabletopScene(["cube"], seed=0)
    objects = GraspObjects(scene.Specs(), [o.X_WO for o in scene.objects])
    centre = torch.as_tensor(scene.objects[0].X_WO.translation(), dtype=hand.dtype)
    # Chain 0: the palm at the cube's centre (centimetres deep). Chain 1: half a metre above.
    p_WH = torch.stack([centre, centre + torch.tensor([0.0, 0.0, 0.5], dtype=hand.dtype)])
    result = SynthesisResult(
        R_WH=torch.eye(3, dtype=hand.dtype).repeat(2, 1, 1), p_WH=p_WH,
        q=hand.OpenHand().repeat(2, 1), contact_index=torch.zeros(2, 1, 3, dtype=torch.long),
        energies={"total": torch.zeros(2, dtype=hand.dtype)},
        accepted=torch.ones(2, dtype=torch.bool), seconds=0.0)
    provenance = MakeProvenance("dfc", 0, "test")

    everything = AcceptedBatch(hand, objects, scene, result, provenance, max_pn_mm=math.inf)
    assert len(everything.q) == 2 and everything.metrics["PN_mm"][0] > 10.0
    assert everything.provenance["rejected_exact_pn"] == 0

    batch = AcceptedBatch(hand, objects, scene, result, provenance)
    assert len(batch.q) == len(batch.X_WH) == len(batch.contact_p_L) == 1
    assert len(batch.energies["total"]) == len(batch.metrics["Q1"]) == 1
    assert batch.metrics["PN_mm"][0] <= MAX_EXACT_PN_MM
    assert batch.X_WH[0, 2] == everything.X_WH[1, 2]
    assert batch.provenance["rejected_exact_pn"] == 1
