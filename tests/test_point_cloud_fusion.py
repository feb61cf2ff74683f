"""The fused point cloud of a known scene: fixed size, points on the objects, none on the table."""

import numpy as np
from pydrake.all import Simulator

from mgdrake.lifting.point_cloud import PointCloudConfig, Resample
from mgdrake.scene import SceneObject, TabletopScene
from mgdrake.station import FixDesiredStatesToDefaults, Scenario
from systems.cameras import DefaultCameras
from systems.lifting_station import LiftingStationConfig, MakeLiftingStation


def test_fused_cloud_has_fixed_size_and_lies_on_the_object():
    cube = SceneObject(name="cube", translation=[0.02, -0.01, 0.0196])
    config = LiftingStationConfig(
        # The open hand waits 0.6 m up, out of the 40 cm high workspace box.
        station=Scenario(scene=TabletopScene(objects=[cube]), palm_translation=[0, 0, 0.6]),
        cameras=DefaultCameras(width=64, height=48),
        # 64x48 renders put the table up to 6 mm high (see PointCloudConfig.table_margin).
        point_cloud=PointCloudConfig(num_points=256, table_margin=0.008))
    diagram = MakeLiftingStation(config)
    context = diagram.CreateDefaultContext()
    station = diagram.GetSubsystemByName("station")
    FixDesiredStatesToDefaults(station, station.GetMyMutableContextFromRoot(context))
    Simulator(diagram, context).AdvanceTo(0.05)
    points = diagram.GetOutputPort("point_cloud").Eval(context).xyzs().T
    assert points.shape == (256, 3)
    assert points[:, 2].min() > config.point_cloud.table_margin  # no table points
    half = cube.Spec().LoadMesh().extents / 2 + 0.006  # the cube, plus a pixel's slack
    assert np.all(np.abs(points - cube.translation) <= half)
    # At 64x48 the cube covers few pixels: the cloud repeats about 50 distinct points.
    assert len(np.unique(points.round(4), axis=0)) > 32


def test_resample_pads_small_clouds_and_keeps_large_ones_spread():
    rng = np.random.default_rng(0)
    few = rng.uniform(-0.05, 0.05, (10, 3))
    assert Resample(few, num_points=32, voxel_size=0.001).shape == (32, 3)
    many = rng.uniform(-0.05, 0.05, (5000, 3))
    out = Resample(many, num_points=100, voxel_size=0.002)
    assert out.shape == (100, 3)
    # Farthest-point sampling spreads points: no two closer than a few millimetres.
    d = np.linalg.norm(out[:, None] - out[None], axis=2) + np.eye(100)
    assert d.min() > 0.005
    assert Resample(np.zeros((0, 3)), num_points=8, voxel_size=0.001).shape == (8, 3)
