"""Scene point clouds from depth images: unproject, fuse, crop, remove the table, resample.

Pure numpy/open3d functions; ``systems/point_cloud_fusion.py`` wraps them in a LeafSystem.
The resampled cloud always has exactly ``num_points`` points: a voxel grid first evens out
the density (near cameras see more points per square centimetre), then farthest-point
sampling picks points spread over the whole scene, as the paper's re-sampling does. A cloud
with fewer points than asked is padded by repeating points, so downstream encoders always
see one fixed shape.
"""

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

from mgdrake.errors import MgdrakeError


class PointCloudError(MgdrakeError, ValueError):
    """A point-cloud configuration is invalid."""


@dataclass
class PointCloudConfig:
    """How the cameras' depth images become one fixed-size scene cloud.

    Attributes:
        num_points: points in the output cloud.
        workspace_lower: lower corner of the crop box in the world [m].
        workspace_upper: upper corner of the crop box in the world [m].
        table_margin: points below this height above the table top (z = 0) are the table
            and are removed [m]. Drake's VTK depth images (and its DepthImageToPointCloud,
            which this unprojection matches) put the table up to about half a pixel's ray
            angle too high: 1.5-2.5 mm at 160x120 from the default cameras, 4-6 mm at 64x48.
            Keep the margin above that.
        voxel_size: edge of the voxel grid that evens out the density [m].
    """

    num_points: int = 1024
    workspace_lower: list[float] = field(default_factory=lambda: [-0.2, -0.2, -0.01])
    workspace_upper: list[float] = field(default_factory=lambda: [0.2, 0.2, 0.4])
    table_margin: float = 0.005
    voxel_size: float = 0.004

    def Validate(self) -> "PointCloudConfig":
        if self.num_points < 1 or self.voxel_size <= 0:
            raise PointCloudError("num_points must be >= 1 and voxel_size > 0")
        if np.any(np.asarray(self.workspace_lower) >= np.asarray(self.workspace_upper)):
            raise PointCloudError("workspace_lower must be below workspace_upper on every axis")
        return self


def UnprojectDepth(depth: np.ndarray, *, fx: float, fy: float, cx: float, cy: float,
                   X_WC: np.ndarray) -> np.ndarray:
    """World points (N, 3) of every finite pixel of a depth image.

    Args:
        depth: (H, W) depth along the camera's +z [m]; inf or 0 where nothing was seen.
        fx, fy, cx, cy: pinhole intrinsics [pixels].
        X_WC: (4, 4) pose of the camera (depth) frame in the world: +x right, +y down,
            +z forward (Drake's camera convention).
    """
    depth = np.asarray(depth, float).reshape(depth.shape[0], depth.shape[1])
    v, u = np.indices(depth.shape)
    valid = np.isfinite(depth) & (depth > 0)
    z = depth[valid]
    p_C = np.stack([(u[valid] - cx) * z / fx, (v[valid] - cy) * z / fy, z], 1)
    return p_C @ X_WC[:3, :3].T + X_WC[:3, 3]


def CropAndRemoveTable(p_W: np.ndarray, config: PointCloudConfig) -> np.ndarray:
    """Keeps the points inside the workspace box and above the table margin."""
    lower = np.asarray(config.workspace_lower, float)
    upper = np.asarray(config.workspace_upper, float)
    keep = np.all((p_W >= lower) & (p_W <= upper), axis=1) & (p_W[:, 2] > config.table_margin)
    return p_W[keep]


def Resample(p_W: np.ndarray, *, num_points: int, voxel_size: float) -> np.ndarray:
    """Voxel down-sampling then farthest-point sampling to exactly ``num_points`` points.

    Deterministic (open3d's farthest-point sampling starts from the first point). An empty
    input gives zeros; fewer points than asked are padded by cycling through them.
    """
    if len(p_W) == 0:
        return np.zeros((num_points, 3))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(p_W, float)))
    cloud = cloud.voxel_down_sample(voxel_size)
    if len(cloud.points) > num_points:
        cloud = cloud.farthest_point_down_sample(num_points)
    points = np.asarray(cloud.points)
    if len(points) < num_points:
        points = points[np.arange(num_points) % len(points)]
    return points


def FuseDepthImages(images: list[np.ndarray], intrinsics: list[tuple[float, float, float, float]],
                    poses: list[np.ndarray], config: PointCloudConfig) -> np.ndarray:
    """The fixed-size scene cloud (num_points, 3) seen by several depth cameras.

    Args:
        images: one (H, W) depth image per camera [m].
        intrinsics: (fx, fy, cx, cy) per camera.
        poses: X_WC (4, 4) per camera.
        config: crop, table removal and resampling settings.
    """
    points = [UnprojectDepth(d, fx=k[0], fy=k[1], cx=k[2], cy=k[3], X_WC=X)
              for d, k, X in zip(images, intrinsics, poses)]
    fused = CropAndRemoveTable(np.concatenate(points) if points else np.zeros((0, 3)), config)
    return Resample(fused, num_points=config.num_points, voxel_size=config.voxel_size)
