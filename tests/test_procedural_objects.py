"""The ``ood_procedural`` split: committed, hand-sized, with its provenance, and usable by name.

The objects were made once by ``objects/make_procedural.py`` from pybullet's source archive;
these tests read only the committed files (nothing is fetched).
"""

import json

import numpy as np
import pytest

import mgdrake
from mgdrake.objects import LoadRegistry, ObjectNames
from mgdrake.grasp.synthesis import SynthesisConfig
from mgdrake.pipeline.propose import NoPreGraspError, ProposalConfig, ProposePreGrasps
from mgdrake.scene import SampleTabletopScene

FOLDER = mgdrake.OBJECTS_DIR / "ood_procedural"
NAMES = ObjectNames(split="ood_procedural")


def test_the_split_holds_hand_sized_objects_with_provenance():
    assert len(NAMES) >= 100
    provenance = json.loads((FOLDER / "provenance.json").read_text())
    assert len(provenance["sha256"]) == 64 and provenance["archive"] == "pybullet-3.2.7.tar.gz"
    assert "zlib" in (FOLDER / "LICENSE-pybullet.txt").read_text()
    assert [o["name"] for o in provenance["objects"]] == NAMES
    low, high = provenance["size_range_m"]
    registry = LoadRegistry()
    extents = np.array([registry[n].extent for n in NAMES])
    assert np.all((extents >= low - 1e-6) & (extents <= high + 1e-6))
    for name in NAMES:
        spec = registry[name]
        assert spec.split == "ood_procedural" and spec.collision_meshes
        assert abs(spec.volume) > 0 and spec.mass > 0
    # The library's own splits are unchanged beside it.
    assert len(ObjectNames(split="train")) == 8 and len(ObjectNames(split="ood")) == 4


def test_two_procedural_objects_are_placed_and_grasped_at():
    # A smoke run: placement in resting poses (simulated: cached by the generator's check
    # on its machine, computed here on a fresh one), then one DFC batch, the program and
    # the trial lifts; a batch with no candidate is a result too, said clearly.
    objects = NAMES[:2]
    scene = SampleTabletopScene(objects, seed=0)
    assert [o.name for o in scene.objects] == objects
    assert all(o.translation[2] > 0 for o in scene.objects)  # on the table (z = 0)
    config = ProposalConfig(attempts=1, synthesis=SynthesisConfig(
        batch_size=16, langevin_steps=150, refine_steps=30))
    try:
        candidates, _ = ProposePreGrasps(scene, config=config, seed=0,
                                         progress=lambda line: None)
    except NoPreGraspError as e:
        assert all(name in str(e) for name in objects)
        return
    assert all(c.scene.Specs()[0].name == objects[0] for c in candidates)
    assert all(c.metrics["PN_mm"] < 1.0 for c in candidates)


def test_a_procedural_object_keeps_its_size_in_a_pregrasp_record_and_a_dataset_entry():
    # The split keeps the source meshes with their scales (about 0.005), so a record's mesh
    # scale must not be applied again on top of the registry's when the spec is rebuilt.
    from mgdrake.diffusion.pointcloud import SpecFor
    from mgdrake.diffusion.toy_data import ToyGraspBatch
    from mgdrake.grasp.pregrasp import PreGraspsFromBatch
    from mgdrake.hand.hand_model import HandModel
    from mgdrake.objects import GetObjectSpec, ScaleArgument
    hand = HandModel()
    names = NAMES[:2]
    registry = LoadRegistry()
    batch = ToyGraspBatch(names, 2, seed=0, hand=hand)
    assert list(batch.object_scales) == [registry[n].scale for n in names]
    for pregrasp in PreGraspsFromBatch(batch, hand.link_names):
        for spec, name in zip(pregrasp.scene.Specs(), names):
            assert spec.extent == pytest.approx(registry[name].extent)
    for name, scale in zip(batch.object_names, batch.object_scales):
        assert SpecFor(name, scale).extent == pytest.approx(registry[name].extent)
    # A library object at another size and a mesh path keep theirs too.
    half = GetObjectSpec("cube", scale=0.5)
    assert ScaleArgument("cube", half.scale) == pytest.approx(0.5)
    assert ScaleArgument("cube", registry["cube"].scale) is None
    assert ScaleArgument("/tmp/scan.obj", 0.001) == 0.001
