"""RGB-D cameras for a station: ``AddRgbdCameras`` and ``LookAtCameraConfig``.

Cameras are plain ``pydrake.systems.sensors.CameraConfig`` values (so they load from the
scenario YAML with their pose ``X_PB``, image size and field of view). ``AddRgbdCameras``
registers a VTK render engine (headless EGL) with the station's SceneGraph when it has none
of that name, and adds one ``RgbdSensor`` per camera, fixed in the world, wired to the
station's ``query_object`` output. A sensor renders only when one of its outputs is
evaluated, so a diagram with cameras that nobody reads costs nothing per step.
"""

import ctypes
import importlib.util

import numpy as np
from pydrake.all import (
    CameraConfig,
    Diagram,
    DiagramBuilder,
    MakeRenderEngineVtk,
    RenderEngineVtkParams,
    RgbdSensor,
    RigidTransform,
    RotationMatrix,
    SceneGraph,
    Transform,
)
from pydrake.systems.sensors import CameraConfig as _CameraConfig

from mgdrake.errors import RenderingUnavailableError, ScenarioError


def LookAtCameraConfig(*, name: str, p_WC: list[float], p_WTarget: list[float], width: int = 160,
                       height: int = 120, fov_y_deg: float = 45.0) -> CameraConfig:
    """A world-fixed camera at p_WC whose optical axis (+z) points at p_WTarget.

    The image's "down" (+y) points as close to the world's -z as the view allows.
    """
    z = np.asarray(p_WTarget, float) - np.asarray(p_WC, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ScenarioError(f"camera '{name}' looks straight up or down; tilt it")
    x /= np.linalg.norm(x)
    R_WC = RotationMatrix(np.stack([x, np.cross(z, x), z], 1))
    config = CameraConfig()
    config.name = name
    config.width, config.height = width, height
    config.focal = _CameraConfig.FovDegrees(y=fov_y_deg)
    config.renderer_name = "vtk"
    config.renderer_class = "RenderEngineVtk"
    config.depth = True
    config.X_PB = Transform(RigidTransform(R_WC, np.asarray(p_WC, float)))
    config.X_PB.base_frame = "world"
    return config


def DefaultCameras(*, width: int = 160, height: int = 120) -> list[CameraConfig]:
    """Three cameras around the table, 120 degrees apart, 0.55 m out and 0.4 m up."""
    cameras = []
    for k, angle in enumerate(np.radians([0.0, 120.0, 240.0])):
        p_WC = [0.55 * np.cos(angle), 0.55 * np.sin(angle), 0.4]
        cameras.append(LookAtCameraConfig(name=f"camera{k}", p_WC=p_WC,
                                          p_WTarget=[0.0, 0.0, 0.05], width=width,
                                          height=height))
    return cameras


def CameraPoseInWorld(config: CameraConfig) -> RigidTransform:
    """X_WD, the depth frame's pose (the body pose X_PB composed with X_BD)."""
    if config.X_PB.base_frame not in (None, "", "world"):
        raise ScenarioError(f"camera '{config.name}': only world-fixed cameras are supported "
                            f"(base_frame '{config.X_PB.base_frame}')")
    return config.X_PB.GetDeterministicValue() @ config.X_BD.GetDeterministicValue()


def _LoadTritonBeforeMesa() -> None:
    """Imports triton (when installed) before the first render.

    The headless renderer's Mesa llvmpipe and triton, which torch imports lazily (for example
    on the first ``torch.optim`` optimiser), each bring their own LLVM; importing triton after
    Mesa has loaded crashes the process (a segfault in ``libtriton``), the other order works.
    """
    if importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401  (deferred on purpose: only before the first render)


# The library VTK renders through headless; ./setup.sh installs it (libegl1, libegl-mesa0).
EGL_LIBRARY = "libEGL.so.1"


def CheckHeadlessRendering() -> None:
    """Raises RenderingUnavailableError when the EGL library cannot be loaded.

    Without it VTK cannot open a headless context; checked before the first renderer is added,
    so a machine without EGL gets this error rather than a failure deep inside the renderer.
    """
    try:
        ctypes.CDLL(EGL_LIBRARY)
    except OSError as error:
        raise RenderingUnavailableError(
            f"the cameras render headless through EGL, and {EGL_LIBRARY} cannot be loaded "
            f"({error}); run ./setup.sh (it installs libegl1 libegl-mesa0 libgl1-mesa-dri), "
            f"or run without cameras") from None


def AddRgbdCameras(builder: DiagramBuilder, *, station: Diagram,
                   cameras: list[CameraConfig]) -> list[RgbdSensor]:
    """Adds one RgbdSensor per camera, named ``config.name``, rendering the station's scene.

    Args:
        builder: the builder that holds ``station``.
        station: a station diagram with a "scene_graph" subsystem and a "query_object" output
            (from ``mgdrake.station.MakeStation``); no context may exist yet.
        cameras: the camera configurations (world-fixed; image size and field of view).

    Returns:
        The sensors, in the order given.

    Raises:
        RenderingUnavailableError: the machine cannot render headless (no EGL).
    """
    if cameras:
        CheckHeadlessRendering()
    _LoadTritonBeforeMesa()
    scene_graph: SceneGraph = station.GetSubsystemByName("scene_graph")
    sensors = []
    for config in cameras:
        if config.renderer_class not in ("", "RenderEngineVtk"):
            raise ScenarioError(f"camera '{config.name}': only RenderEngineVtk is supported")
        if not scene_graph.HasRenderer(config.renderer_name):
            scene_graph.AddRenderer(config.renderer_name,
                                    MakeRenderEngineVtk(RenderEngineVtkParams()))
        color, depth = config.MakeCameras()
        sensor = builder.AddNamedSystem(config.name, RgbdSensor(
            parent_id=scene_graph.world_frame_id(),
            X_PB=config.X_PB.GetDeterministicValue(), color_camera=color,
            depth_camera=depth))
        builder.Connect(station.GetOutputPort("query_object"), sensor.query_object_input_port())
        sensors.append(sensor)
    return sensors
