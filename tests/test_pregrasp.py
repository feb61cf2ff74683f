"""PreGrasp record: YAML round trip, batch conversion and clear errors."""

import numpy as np
import pytest

from mgdrake.dataset.store import GraspBatch
from mgdrake.grasp.pregrasp import (
    LoadPreGrasps,
    PreGrasp,
    PreGraspError,
    PreGraspsFromBatch,
    SavePreGrasps,
)
from mgdrake.hand.hand_model import HandModel


def _Batch(N=2, O=2, K=3):
    rng = np.random.default_rng(0)
    pose = np.zeros((N, O, 7))
    pose[..., 3] = 1.0
    pose[..., :3] = rng.normal(size=(N, O, 3))
    X_WH = np.tile([0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.0], (N, 1))
    return GraspBatch(
        object_names=["duck", "cube"][:O], object_scales=np.ones(O), X_WO=pose, X_WH=X_WH,
        q=rng.uniform(0, 0.5, size=(N, 22)), contact_link=rng.integers(1, 10, size=(N, O, K)),
        contact_p_L=rng.normal(size=(N, O, K, 3)), contact_candidate=np.zeros((N, O, K), int),
        energies={"total": np.arange(N, dtype=float)}, metrics={"Q1": np.full(N, 0.1)},
        provenance={"method": "dfc", "seed": 3})


def test_batch_to_pregrasps_and_yaml_round_trip(tmp_path):
    hand = HandModel()
    batch = _Batch()
    pregrasps = PreGraspsFromBatch(batch, hand.link_names)
    assert len(pregrasps) == 2
    g = pregrasps[1]
    np.testing.assert_allclose(g.finger_positions, batch.q[1])
    np.testing.assert_allclose(g.X_WH.translation(), [0, 0, 0.1])
    assert [o.name for o in g.scene.objects] == ["duck", "cube"]
    np.testing.assert_allclose(g.object_poses[1].translation(), batch.X_WO[1, 1, :3])
    assert g.contacts[0].links[2] == hand.link_names[batch.contact_link[1, 0, 2]]
    assert g.energies["total"] == 1.0 and g.provenance["seed"] == "3"
    again = PreGrasp.from_yaml(g.to_yaml())
    assert again.to_yaml() == g.to_yaml()
    path = tmp_path / "pregrasps.yaml"
    SavePreGrasps(path, pregrasps)
    loaded = LoadPreGrasps(path)
    assert [p.to_yaml() for p in loaded] == [p.to_yaml() for p in pregrasps]
    single = tmp_path / "one.yaml"
    single.write_text(g.to_yaml())
    assert LoadPreGrasps(single)[0].to_yaml() == g.to_yaml()


def test_malformed_pregrasps_raise_clear_errors(tmp_path):
    with pytest.raises(PreGraspError, match="22 finger joints"):
        PreGrasp(q=[0.0] * 5).Validate()
    bad = tmp_path / "bad.yaml"
    bad.write_text("pregrasps: [{q: not-a-list}]\n")
    with pytest.raises(PreGraspError, match="bad.yaml"):
        LoadPreGrasps(bad)
