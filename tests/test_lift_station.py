"""The lifting station builds in both variants, simulates, and exports its named ports."""

import numpy as np
from pydrake.all import Simulator

from mgdrake.scene import SceneObject, TabletopScene
from mgdrake.station import FixDesiredStatesToDefaults, Scenario
from systems.cameras import DefaultCameras
from systems.lifting_station import (
    LiftingStationConfig,
    LoadLiftingStationConfig,
    MakeLiftingStation,
)

CUBE = TabletopScene(objects=[SceneObject(name="cube", translation=[0.0, 0.0, 0.0196])])


def _Simulate(config: LiftingStationConfig, duration: float):
    diagram = MakeLiftingStation(config)
    context = diagram.CreateDefaultContext()
    station = diagram.GetSubsystemByName("station")
    FixDesiredStatesToDefaults(station, station.GetMyMutableContextFromRoot(context))
    Simulator(diagram, context).AdvanceTo(duration)
    return diagram, context


def test_floating_station_without_cameras_simulates_and_monitors_heights():
    diagram, context = _Simulate(LiftingStationConfig(station=Scenario(scene=CUBE)), 0.1)
    for name in ("hand.desired_state", "base.desired_state"):
        assert diagram.HasInputPort(name)
    for name in ("state", "hand.state", "body_poses", "contact_results", "query_object",
                 "lift_heights", "success"):
        assert diagram.HasOutputPort(name)
    assert not diagram.HasOutputPort("point_cloud")  # cameras are off by default
    assert abs(diagram.GetOutputPort("lift_heights").Eval(context)[0]) < 2e-3  # resting cube
    assert diagram.GetOutputPort("success").Eval(context)[0] == 0.0


def test_arm_station_with_small_cameras_simulates_and_renders():
    config = LiftingStationConfig(station=Scenario(hand="arm", scene=CUBE),
                                  cameras=DefaultCameras(width=64, height=48))
    diagram, context = _Simulate(config, 0.1)
    assert diagram.HasInputPort("arm.desired_state")
    rgb = diagram.GetOutputPort("camera0.rgb_image").Eval(context)
    depth = diagram.GetOutputPort("camera2.depth_image").Eval(context)
    assert (rgb.width(), rgb.height()) == (64, 48)
    assert np.isfinite(np.asarray(depth.data)).mean() > 0.5  # the table fills the view
    assert diagram.HasOutputPort("point_cloud")


def test_named_scenarios_load_from_yaml():
    assert LoadLiftingStationConfig("Defaults").cameras == []
    cameras = LoadLiftingStationConfig("WithCameras").cameras
    assert [c.name for c in cameras] == ["camera0", "camera1", "camera2"]
    assert (cameras[0].width, cameras[0].height) == (160, 120)
    # The YAML poses are those of DefaultCameras (both look at the table centre).
    for loaded, default in zip(cameras, DefaultCameras()):
        assert loaded.X_PB.GetDeterministicValue().IsNearlyEqualTo(
            default.X_PB.GetDeterministicValue(), 1e-5)
