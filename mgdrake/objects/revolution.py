"""An object's axis of revolution, if its shape has one (a bulb, a pear, a cylinder).

A shape of revolution looks the same turned about its axis, so no view of it fixes that
turn: a pose estimator can leave it where its seed had it
(``systems/object_pose_estimator.py``).
"""

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from mgdrake.objects.mesh import SampleSurfacePointsAndNormals
from mgdrake.objects.registry import ObjectSpec

# A shape is of revolution when its surface sample, turned about the candidate axis, lies
# within this distance of the surface (95th percentile) [m]: the bulb, pear, cylinder,
# bottle and knob lie within 0.8 mm at any turn, the strawberry 2.3 mm off, the others more
# than 7 mm.
REVOLUTION_TOLERANCE_M = 0.001
_SAMPLE_POINTS = 2000
_TEST_TURNS_DEG = (30.0, 60.0, 90.0, 137.0)


def RevolutionAxis(spec: ObjectSpec, *, sample: tuple[np.ndarray, np.ndarray] | None = None
                   ) -> tuple[np.ndarray, np.ndarray] | None:
    """The axis of a shape of revolution, (a_O, p_OA), or None if the shape is not one.

    The candidate is the mesh's principal axis of inertia whose moment differs from the
    other two (which are equal for a shape of revolution), through its centre of mass; the
    shape is of revolution when a sample of its surface, turned about it by 30, 60, 90 and
    137 degrees, stays within ``REVOLUTION_TOLERANCE_M`` of the surface (the distance to
    the tangent plane at the nearest sample point, so the sample's spacing does not count).

    Args:
        spec: the object.
        sample: (points, outward normals) on its surface, in the object frame, to test
            with (a caller that has one already); None: 2000 points sampled here.

    Returns:
        (a_O, p_OA): the axis's unit direction and a point on it, in the object frame.
    """
    mesh = spec.LoadMesh()
    moments = mesh.principal_inertia_components
    # The axis whose two other moments are closest to each other.
    k = int(np.argmin([abs(moments[(i + 1) % 3] - moments[(i + 2) % 3]) for i in range(3)]))
    a_O = np.asarray(mesh.principal_inertia_vectors[k], float)
    p_OA = np.asarray(mesh.center_mass, float)
    points, normals = (sample if sample is not None else
                       SampleSurfacePointsAndNormals(spec, _SAMPLE_POINTS, seed=0))
    tree = cKDTree(points)
    for degrees in _TEST_TURNS_DEG:
        R = Rotation.from_rotvec(np.radians(degrees) * a_O).as_matrix()
        turned = (points - p_OA) @ R.T + p_OA
        _, nearest = tree.query(turned)
        plane = np.abs(np.sum((turned - points[nearest]) * normals[nearest], axis=1))
        if np.percentile(plane, 95) > REVOLUTION_TOLERANCE_M:
            return None
    return a_O, p_OA


def TurnAboutAxis(angle: float, revolution: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The object-frame transform (4x4) that turns the object by ``angle`` [rad] about its
    axis of revolution (which leaves its shape where it is)."""
    a_O, p_OA = revolution
    R = Rotation.from_rotvec(angle * np.asarray(a_O)).as_matrix()
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, p_OA - R @ p_OA
    return X


def TurnAboutAxisAngle(R_AB: np.ndarray, a: np.ndarray) -> float:
    """The twist of the rotation ``R_AB`` about the unit axis ``a`` (the same in A and B):
    the angle of the rotation about ``a`` left when its swing, which tilts ``a``, is taken
    out [rad], in (-pi, pi]."""
    x, y, z, w = Rotation.from_matrix(R_AB).as_quat()
    angle = 2.0 * np.arctan2(np.dot([x, y, z], a), w)
    return float(np.angle(np.exp(1j * angle)))

