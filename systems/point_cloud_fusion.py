"""``PointCloudFusion``: the cameras' depth images as one fixed-size scene point cloud.

Inputs ``{camera}.depth_image`` (one ``ImageDepth32F`` per camera, e.g. from
``systems/cameras.py``); output ``point_cloud``, a ``PointCloud`` of exactly
``config.num_points`` world-frame points: fused, cropped to the workspace, table removed,
voxel-down-sampled and farthest-point resampled (``mgdrake.lifting.point_cloud``).
The output is computed on demand, so it costs nothing unless something evaluates it.
"""

import numpy as np
from pydrake.all import (
    AbstractValue,
    CameraConfig,
    Context,
    ImageDepth32F,
    LeafSystem,
    PointCloud,
)

from mgdrake.lifting.point_cloud import FuseDepthImages, PointCloudConfig
from systems.cameras import CameraPoseInWorld


class PointCloudFusion(LeafSystem):
    """Fuses several world-fixed depth cameras into one resampled cloud.

    Args:
        cameras: the camera configurations (for their intrinsics and poses).
        config: crop, table removal and resampling settings.
    """

    def __init__(self, cameras: list[CameraConfig], config: PointCloudConfig):
        super().__init__()
        self._config = config.Validate()
        self._intrinsics, self._poses = [], []
        for camera in cameras:
            _, depth = camera.MakeCameras()
            info = depth.core().intrinsics()
            self._intrinsics.append((info.focal_x(), info.focal_y(), info.center_x(),
                                     info.center_y()))
            self._poses.append(CameraPoseInWorld(camera).GetAsMatrix4())
        self._inputs = [self.DeclareAbstractInputPort(f"{c.name}.depth_image",
                                                      AbstractValue.Make(ImageDepth32F()))
                        for c in cameras]
        self.DeclareAbstractOutputPort("point_cloud",
                                       lambda: AbstractValue.Make(PointCloud(config.num_points)),
                                       self._CalcPointCloud)

    def _CalcPointCloud(self, context: Context, output: AbstractValue) -> None:
        images = [np.asarray(port.Eval(context).data)[..., 0] for port in self._inputs]
        points = FuseDepthImages(images, self._intrinsics, self._poses, self._config)
        cloud = PointCloud(len(points))
        cloud.mutable_xyzs()[:] = points.T
        output.set_value(cloud)
