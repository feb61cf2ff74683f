"""The lifting station: the robot station plus cameras, point-cloud fusion and a success monitor.

``MakeLiftingStation(config) -> Diagram`` wraps ``mgdrake.station.MakeStation`` (either
variant: the floating hand of the paper's protocol, its base commanded through the PD
``base.desired_state`` port; or the UR10e-mounted hand, commanded through
``arm.desired_state``) and adds:

- optional RGB-D cameras (``config.cameras``; none by default, for fast evaluation; the
  three of ``systems/lifting_scenarios.yaml``'s ``WithCameras`` for vision), each exporting
  ``{name}.rgb_image``, ``{name}.depth_image`` and ``{name}.label_image`` (the renderer's
  per-pixel ``RenderLabel``: MultibodyPlant labels each visual geometry with its body's
  index, so every object has its own label; ``systems/object_pose_estimator.py`` segments
  the objects with it);
- with cameras, ``PointCloudFusion`` exporting ``point_cloud`` (a fixed-size PointCloud);
- ``SuccessMonitor`` exporting ``lift_heights`` and ``success``.

Every port of the inner station is re-exported under its own name (``hand.desired_state``,
``base.desired_state`` or ``arm.desired_state``, ``state``, ``hand.state``, ``body_poses``,
``contact_results``, ``query_object``).
"""

from dataclasses import dataclass, field
from pathlib import Path

from pydrake.all import CameraConfig, Diagram, DiagramBuilder, Meshcat, MultibodyPlant
from pydrake.common.yaml import yaml_load_typed

from mgdrake.errors import ScenarioError
from mgdrake.lifting.point_cloud import PointCloudConfig
from mgdrake.station import MakeStation, Scenario
from systems.cameras import AddRgbdCameras
from systems.point_cloud_fusion import PointCloudFusion
from systems.success_monitor import SUCCESS_HEIGHT, SuccessMonitor

SCENARIOS_FILE = Path(__file__).with_name("lifting_scenarios.yaml")


@dataclass
class LiftingStationConfig:
    """Everything the lifting station needs; loads from YAML.

    Attributes:
        station: the robot station (variant, plant settings, scene, initial pose).
        cameras: RGB-D cameras (world-fixed ``CameraConfig``s); empty: no rendering.
        overview_cameras: cameras for pictures of a run (``{name}.rgb_image`` only): never
            fused into the point cloud, rendered only when their image is asked for.
        point_cloud: how the depth images become the scene cloud (used with cameras).
        success_height: how far every object must rise for success [m].
    """

    station: Scenario = field(default_factory=Scenario)
    cameras: list[CameraConfig] = field(default_factory=list)
    overview_cameras: list[CameraConfig] = field(default_factory=list)
    point_cloud: PointCloudConfig = field(default_factory=PointCloudConfig)
    success_height: float = SUCCESS_HEIGHT


def LoadLiftingStationConfig(name: str = "Defaults", *,
                             filename: Path = SCENARIOS_FILE) -> LiftingStationConfig:
    """Reads the named entry of a lifting-scenarios YAML file.

    Raises:
        ScenarioError: the file has no such entry or it does not match the schema.
    """
    try:
        return yaml_load_typed(schema=LiftingStationConfig, filename=str(filename),
                               child_name=name)
    except RuntimeError as e:
        raise ScenarioError(f"{filename}: cannot load lifting scenario '{name}': {e}") from e


def MakeLiftingStation(config: LiftingStationConfig, *,
                       meshcat: Meshcat | None = None) -> Diagram:
    """Builds the lifting station Diagram (named "lifting_station").

    Args:
        config: the configuration.
        meshcat: when given, the station draws into it.

    Returns:
        The Diagram, with the subsystems "station" (holding "plant" and "scene_graph"), one
        RgbdSensor per camera (named as the camera), "point_cloud_fusion" (with cameras) and
        "success_monitor", and the ports listed in the module docstring.
    """
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(config.station, meshcat=meshcat))
    for i in range(station.num_input_ports()):
        port = station.get_input_port(i)
        builder.ExportInput(port, port.get_name())
    for i in range(station.num_output_ports()):
        port = station.get_output_port(i)
        builder.ExportOutput(port, port.get_name())

    names = [c.name for c in config.cameras + config.overview_cameras]
    if len(set(names)) != len(names):
        raise ScenarioError(f"camera names must be unique, got {names}")
    for camera, sensor in zip(config.overview_cameras, AddRgbdCameras(
            builder, station=station, cameras=config.overview_cameras)):
        builder.ExportOutput(sensor.color_image_output_port(), f"{camera.name}.rgb_image")
    sensors = AddRgbdCameras(builder, station=station, cameras=config.cameras)
    for camera, sensor in zip(config.cameras, sensors):
        builder.ExportOutput(sensor.color_image_output_port(), f"{camera.name}.rgb_image")
        builder.ExportOutput(sensor.depth_image_32F_output_port(), f"{camera.name}.depth_image")
        builder.ExportOutput(sensor.label_image_output_port(), f"{camera.name}.label_image")
    if sensors:
        fusion = builder.AddNamedSystem("point_cloud_fusion",
                                        PointCloudFusion(config.cameras, config.point_cloud))
        for camera, sensor in zip(config.cameras, sensors):
            builder.Connect(sensor.depth_image_32F_output_port(),
                            fusion.GetInputPort(f"{camera.name}.depth_image"))
        builder.ExportOutput(fusion.GetOutputPort("point_cloud"), "point_cloud")

    plant = station.GetSubsystemByName("plant")
    bodies = [plant.GetBodyByName(name) for name in config.station.scene.InstanceNames()]
    monitor = builder.AddNamedSystem("success_monitor",
                                     SuccessMonitor(bodies, threshold=config.success_height))
    builder.Connect(station.GetOutputPort("body_poses"), monitor.GetInputPort("body_poses"))
    builder.ExportOutput(monitor.GetOutputPort("lift_heights"), "lift_heights")
    builder.ExportOutput(monitor.GetOutputPort("success"), "success")
    diagram = builder.Build()
    diagram.set_name("lifting_station")
    return diagram


def LiftingStationPlant(lifting_station: Diagram) -> MultibodyPlant:
    """The MultibodyPlant inside a lifting station."""
    return lifting_station.GetSubsystemByName("station").GetSubsystemByName("plant")
