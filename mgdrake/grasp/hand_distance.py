"""Signed distances of the hand's collision geometries, with their Drake gradients.

Two vector functions of the plant positions for the pre-grasp program, both from Drake's
exact signed distance between the hand's capsules and boxes and the objects' convex pieces
(and the table):

- ``NonPenetration``: for each hand collision geometry, its smallest signed distance to
  anything it may collide with (objects, table, and the hand links that the plant's
  collision filters let it touch), capped at the influence distance. One row per geometry,
  so SNOPT sees each active contact separately. (Drake's
  ``MinimumDistanceLowerBoundConstraint`` sums smoothed penalties over all pairs within its
  influence distance, which is conservative when several pairs touch at once, as they do in
  a grasp.)
- ``SiteValueAndJacobian``: for each assigned contact site (a sphere on a link: a
  capsule's axis point and radius), its signed distance to its object's pieces, which is
  the distance of the contact rolled on its capsule (``energy.RolledContacts``).

The gradient of a pair's distance is ``n_BA_W . (J_A(p_Ca) - J_B(p_Cb))`` (Drake's
``DistanceConstraint`` uses the same formula): ``n_BA_W`` is the unit normal from B to A and
``J_X(p)`` the translational Jacobian of the witness point fixed on body X. A site's is
``grad_W . J(c)``, with Drake's point-distance gradient ``grad_W``.
"""

from collections.abc import Sequence

import numpy as np
from pydrake.all import JacobianWrtVariable, Role

from mgdrake.grasp.program_plant import (
    HandPlant,
    PointKinematics,
    SetPositionsIfChanged,
)
from mgdrake.grasp.torch_drake import EvaluateWithJacobian
from mgdrake.robot import HAND_INSTANCE

_NEAR = 0.02  # m: point queries look this far first


class HandDistances:
    """Signed distances between the hand and the scene, as functions of the plant positions.

    Args:
        hand_plant: the program's plant.
        object_names: the model-instance name of each scene object (scene order).
        influence_distance: pairs farther apart are not evaluated by ``NonPenetration`` [m].
    """

    def __init__(self, hand_plant: HandPlant, object_names: Sequence[str], *,
                 influence_distance: float):
        self.plant = hand_plant.plant
        self.context = hand_plant.context
        self.influence_distance = influence_distance
        plant = self.plant
        self._inspector = self._Query().inspector()
        hand = plant.GetModelInstanceByName(HAND_INSTANCE)
        self.hand_geometries = [g for b in plant.GetBodyIndices(hand)
                                for g in self._Geometries(plant.get_body(b))]
        self.geometry_names = [self._inspector.GetName(g) for g in self.hand_geometries]
        self._row = {g: i for i, g in enumerate(self.hand_geometries)}
        self.object_geometries = [
            self._Geometries(plant.GetBodyByName(name, plant.GetModelInstanceByName(name)))
            for name in object_names]
        self._cache = None

    def _Geometries(self, body) -> list:
        frame = self.plant.GetBodyFrameIdOrThrow(body.index())
        return list(self._inspector.GetGeometries(frame, Role.kProximity))

    def _Query(self):
        return self.plant.get_geometry_query_input_port().Eval(self.context)

    def _Body(self, geometry_id):
        return self.plant.GetBodyFromFrameId(self._inspector.GetFrameId(geometry_id))

    def _PointInBody(self, geometry_id, p_G: np.ndarray) -> np.ndarray:
        return self._inspector.GetPoseInFrame(geometry_id) @ p_G

    def _PairGradient(self, pair) -> np.ndarray:
        """(nq,) d(distance)/dq of one SignedDistancePair."""
        world = self.plant.world_frame()
        gradient = np.zeros(self.plant.num_positions())
        for geometry, p_G, sign in ((pair.id_A, pair.p_ACa, 1.0), (pair.id_B, pair.p_BCb, -1.0)):
            if geometry not in self._row:
                continue  # objects and table are welded: their points do not move
            body = self._Body(geometry)
            J = self.plant.CalcJacobianTranslationalVelocity(
                self.context, JacobianWrtVariable.kQDot, body.body_frame(),
                self._PointInBody(geometry, p_G), world, world)
            gradient += sign * (pair.nhat_BA_W @ J)
        return gradient

    # ------------------------------------------------------------------ non-penetration
    def NonPenetrationValueAndJacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(G,) smallest signed distance of each hand geometry [m] and the (G, nq) Jacobian."""
        if self._cache is not None and np.array_equal(self._cache[0], x):
            return self._cache[1], self._cache[2]
        SetPositionsIfChanged(self.plant, self.context, x)
        values = np.full(len(self.hand_geometries), self.influence_distance)
        nearest: list = [None] * len(self.hand_geometries)
        for pair in self._Query().ComputeSignedDistancePairwiseClosestPoints(
                self.influence_distance):
            for geometry in (pair.id_A, pair.id_B):
                row = self._row.get(geometry)
                if row is not None and pair.distance < values[row]:
                    values[row], nearest[row] = pair.distance, pair
        J = np.zeros((len(values), self.plant.num_positions()))
        for row, pair in enumerate(nearest):
            if pair is not None:
                J[row] = self._PairGradient(pair)
        self._cache = (np.array(x, float), values, J)
        return values, J

    def NonPenetration(self, x: np.ndarray) -> np.ndarray:
        """The rows of ``NonPenetrationValueAndJacobian``, float or ``AutoDiffXd``."""
        return EvaluateWithJacobian(
            x, value=lambda v: self.NonPenetrationValueAndJacobian(v)[0],
            value_and_jacobian=self.NonPenetrationValueAndJacobian)

    # -------------------------------------------------------------------------- contacts
    def SiteValueAndJacobian(self, x: np.ndarray, sites: PointKinematics,
                             radii: np.ndarray, owners: Sequence[int]
                             ) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances [m] of contact sites (spheres on the hand) to their objects.

        A site is a point ``c`` fixed on a link with a radius ``r`` (a capsule's axis point
        and the capsule's radius, or a palm surface point with radius 0): its distance is
        ``min over the object's pieces of d(c) - r``, the distance of the capsule surface
        point nearest the object (the rolled contact of ``energy.RolledContacts``).

        Args:
            x: plant positions.
            sites: the sites' kinematics.
            radii: (N,) their radii [m].
            owners: (N,) the object index of each site.

        Returns:
            (N,) distances and their (N, nq) Jacobian.
        """
        p_W, J_p = sites.ValueAndJacobian(x)
        query = self._Query()
        values = np.zeros(len(p_W))
        J = np.zeros((len(p_W), len(x)))
        for i, (p, o) in enumerate(zip(p_W, owners)):
            pieces = set(self.object_geometries[o])
            # Near geometries first (cheap); everything when the site is far from its object.
            found = [r for r in query.ComputeSignedDistanceToPoint(p, _NEAR + radii[i])
                     if r.id_G in pieces]
            if not found:
                found = [r for r in query.ComputeSignedDistanceToPoint(p, np.inf)
                         if r.id_G in pieces]
            nearest = min(found, key=lambda r: r.distance)
            values[i] = nearest.distance - radii[i]
            J[i] = nearest.grad_W @ J_p[3 * i:3 * i + 3]
        return values, J


__all__ = ["HandDistances"]
