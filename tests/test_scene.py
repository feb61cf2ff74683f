"""Tabletop scenes: YAML round trip, seeded placement, and physically resting placements."""

import itertools

import numpy as np
import pytest
from pydrake.all import Simulator

from mgdrake.errors import MgdrakeError, PlacementError
from mgdrake.objects import ObjectNames
from mgdrake.objects.resting import HOLD_TIME_S
from mgdrake.scene import SampleTabletopScene, SceneObject, TabletopScene
from mgdrake.station import FixDesiredStatesToDefaults, MakeStation, Scenario


def _pairs(n: int, seed: int) -> list[list[str]]:
    names = ObjectNames(split="train")
    pairs = list(itertools.combinations_with_replacement(names, 2))
    rng = np.random.default_rng(seed)
    return [list(pairs[i]) for i in rng.choice(len(pairs), n, replace=False)]


def test_scene_yaml_round_trip():
    scene = SampleTabletopScene(["duck", "cube"], seed=4)
    again = TabletopScene.from_yaml(scene.to_yaml())
    assert again == scene
    assert again.InstanceNames() == ["duck", "cube"]
    for a, b in zip(scene.objects, again.objects):
        assert a.X_WO.IsExactlyEqualTo(b.X_WO)


def test_sampler_is_deterministic_by_seed():
    a = SampleTabletopScene(["mouse", "pear"], seed=11)
    b = SampleTabletopScene(["mouse", "pear"], seed=11)
    c = SampleTabletopScene(["mouse", "pear"], seed=12)
    assert a == b and a != c


def test_repeated_objects_get_unique_instance_names():
    scene = SampleTabletopScene(["cube", "cube", "duck"], seed=0)
    assert scene.InstanceNames() == ["cube", "cube_1", "duck"]


@pytest.mark.parametrize("index,objects", list(enumerate(_pairs(20, seed=0))))
def test_sampled_two_object_scenes_rest_without_penetration_or_drift(index, objects):
    scene = SampleTabletopScene(objects, seed=100 + index)
    station = MakeStation(Scenario(hand="floating", scene=scene))
    context = station.CreateDefaultContext()
    FixDesiredStatesToDefaults(station, context)
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    query = station.GetOutputPort("query_object").Eval(context)
    inspector = query.inspector()
    names = set(scene.InstanceNames())
    checked = 0
    for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance=0.01):
        bodies = {plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name()
                  for g in (pair.id_A, pair.id_B)}
        if not bodies <= names | {"table"}:
            continue  # the hand, 25 cm above
        checked += 1
        # Objects rest on the table (touching, not sunk in) and stay clear of each other.
        if "table" in bodies:
            assert pair.distance > -1e-4, bodies
        else:
            assert pair.distance > 0.004, bodies
    assert checked >= 2  # each object's pieces touch the table
    bodies = [plant.GetBodyByName(name) for name in scene.InstanceNames()]
    X0 = [plant.EvalBodyPoseInWorld(plant_context, b) for b in bodies]
    Simulator(station, context).AdvanceTo(1.0)
    for body, X in zip(bodies, X0):
        drift = np.linalg.norm(plant.EvalBodyPoseInWorld(plant_context, body).translation()
                               - X.translation())
        assert drift < 0.002, (body.name(), drift)


def test_unplaceable_scenes_raise_clear_errors():
    with pytest.raises(PlacementError, match="1 to 5 objects"):
        SampleTabletopScene(["cube"] * 6, seed=0)
    with pytest.raises(PlacementError, match="could not place"):
        SampleTabletopScene(["camera"] * 5, seed=0, max_spread=0.12, max_attempts=20)
    with pytest.raises(MgdrakeError, match="cm across"):
        SampleTabletopScene(["controller", "cube"], seed=0, max_spread=0.05)


def test_scene_object_pose_accessor():
    obj = SceneObject(name="cube", translation=[0.1, 0.0, 0.02],
                      quaternion_wxyz=[2.0, 0.0, 0.0, 0.0])  # normalised on use
    assert obj.X_WO.translation() == pytest.approx([0.1, 0.0, 0.02])
    assert obj.X_WO.rotation().IsExactlyIdentity()


@pytest.mark.parametrize("seed", [500_006, 600_003, 600_004])
def test_round_objects_stay_put_while_the_arm_reaches(seed):
    """A bulb on its side rocks for seconds and may then roll away (the simulation has no
    rolling resistance): sampled placements must hold for as long as a reach and a lift
    take, not just the first second."""
    scene = SampleTabletopScene(["bulb", "bulb"], seed=seed)
    station = MakeStation(Scenario(hand="floating", scene=scene))
    context = station.CreateDefaultContext()
    FixDesiredStatesToDefaults(station, context)
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    bodies = [plant.GetBodyByName(name) for name in scene.InstanceNames()]
    simulator = Simulator(station, context)
    simulator.AdvanceTo(1.0)  # settled
    X1 = [plant.EvalBodyPoseInWorld(plant_context, b).translation() for b in bodies]
    simulator.AdvanceTo(HOLD_TIME_S)
    for body, p in zip(bodies, X1):
        drift = np.linalg.norm(plant.EvalBodyPoseInWorld(plant_context, body).translation() - p)
        assert drift < 0.002, (body.name(), drift)


def test_same_placement_ignores_the_seed_and_rounding_but_not_a_move():
    scene = SampleTabletopScene(["cube", "duck"], seed=3)
    copy = TabletopScene.from_yaml(scene.to_yaml())
    copy.seed = None
    copy.objects[0].scale = 1.0  # the registry's own scale, written out
    copy.objects[1].quaternion_wxyz = [q + 1e-12 for q in copy.objects[1].quaternion_wxyz]
    assert scene.SamePlacement(copy)
    copy.objects[1].translation[0] += 0.001
    assert not scene.SamePlacement(copy)
    assert not scene.SamePlacement(SampleTabletopScene(["cube", "pear"], seed=3))
