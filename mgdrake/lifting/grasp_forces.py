"""The grasp-force QP: contact forces that hold one object against gravity, solved with OSQP.

For an object with contacts i = 1..n at points p_Wi with inward unit normals n_Wi (pointing
from the hand into the object), find the forces f_i that the hand applies (world frame) by

    minimise   w_wrench ||S (G f - w_required)||^2 + w_force ||f||^2
    subject to n_i . f_i >= f_min                      (minimum normal force: squeeze)
               (t_ik - mu n_i) . f_i <= 0,  k = 1..K   (friction cone as a K-sided pyramid)

where G f = [sum f_i; sum (p_i - p_WCm) x f_i] is the net wrench on the object about its
centre of mass and w_required = [m (a - g); 0] the wrench that accelerates it by ``a`` against
gravity ``g``; S divides the torque rows by a lever arm (1 cm). The wrench balance is a heavily weighted cost rather than an equality, so the
problem is always feasible (f_i = f_min n_i satisfies every constraint): when the contacts
cannot balance the object, the solution is the best compromise and ``wrench_residual`` says
by how much it misses. The pyramid's facets lie inside the true cone (inscribed), so the
forces it allows never slip under Coulomb friction ``mu``.

The problem's sparsity never changes for a fixed number of contacts, so ``GraspForceQp``
sets OSQP up once and only updates the numbers (and warm-starts) on each solve.
"""

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from mgdrake.errors import MgdrakeError

GRAVITY_W = np.array([0.0, 0.0, -9.81])


class GraspForceError(MgdrakeError, ValueError):
    """The grasp-force problem is malformed (shapes, non-unit normals, bad parameters)."""


@dataclass
class GraspForceSolution:
    """The QP's answer.

    Attributes:
        f_W: (n, 3) force the hand applies at each contact, world frame [N].
        wrench_residual: |G f - w_required| (force part [N] and torque part [N m] stacked).
        solved: OSQP reported "solved" (else f_W is the minimum-normal-force fallback).
    """

    f_W: np.ndarray
    wrench_residual: np.ndarray
    solved: bool


def _Cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # Row-wise cross product; np.cross costs ~10x more on small arrays.
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], 1)


def _TangentBases(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents (n, 3) each, orthogonal to each row of the unit normals n."""
    helper = np.where((np.abs(n[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    t1 = _Cross(n, helper)
    t1 /= np.sqrt(np.einsum("ij,ij->i", t1, t1))[:, None]
    return t1, _Cross(n, t1)


def GraspMap(p_WC: np.ndarray, p_WCm: np.ndarray) -> np.ndarray:
    """The (6, 3n) matrix G mapping stacked contact forces to the net wrench about p_WCm."""
    n = len(p_WC)
    r = np.asarray(p_WC, float) - p_WCm
    G = np.zeros((6, 3, n))
    G[:3] = np.eye(3)[:, :, None]
    # Torque rows: the skew matrix [r]x of each contact's lever arm.
    G[3, 1], G[3, 2] = -r[:, 2], r[:, 1]
    G[4, 0], G[4, 2] = r[:, 2], -r[:, 0]
    G[5, 0], G[5, 1] = -r[:, 1], r[:, 0]
    return G.transpose(0, 2, 1).reshape(6, 3 * n)


class GraspForceQp:
    """The grasp-force QP for one object with a fixed number of contacts.

    Args:
        num_contacts: n, the number of contacts on the object (>= 1).
        friction: mu used in the cone constraints (use a margin below the true value).
        min_normal_force: f_min [N].
        pyramid_sides: K, the number of facets of the linearised friction cone (>= 3).
        wrench_weight: w_wrench, the weight of the wrench balance.
        force_weight: w_force, the weight of the force magnitude (regularisation).
        torque_length: the torque residual is divided by this lever arm [m] before it is
            weighed, so that a torque imbalance costs like a force imbalance.
    """

    def __init__(self, num_contacts: int, *, friction: float, min_normal_force: float,
                 pyramid_sides: int = 8, wrench_weight: float = 1e5,
                 force_weight: float = 1.0, torque_length: float = 0.01):
        if num_contacts < 1:
            raise GraspForceError("an object needs at least one contact to hold it")
        if friction <= 0 or min_normal_force < 0 or pyramid_sides < 3:
            raise GraspForceError(f"need friction > 0, min_normal_force >= 0 and at least 3 "
                                  f"pyramid sides; got {friction}, {min_normal_force}, "
                                  f"{pyramid_sides}")
        self.num_contacts = num_contacts
        self.friction = friction
        self.min_normal_force = min_normal_force
        self._sides = pyramid_sides
        self._w_wrench = wrench_weight
        self._w_force = force_weight
        # Inscribed pyramid: facet k at angle a_k bounds f_t . d_k <= mu cos(pi / K) f_n.
        angles = 2 * np.pi * np.arange(pyramid_sides) / pyramid_sides
        self._directions = np.stack([np.cos(angles), np.sin(angles)], 1)
        self._mu_inscribed = friction * np.cos(np.pi / pyramid_sides)
        self._lower = np.tile(np.concatenate([[min_normal_force], np.full(pyramid_sides, -np.inf)]),
                              num_contacts)
        self._upper = np.tile(np.concatenate([[np.inf], np.zeros(pyramid_sides)]), num_contacts)
        self._eye = np.eye(3 * num_contacts)
        self._row_scale = np.array([1.0, 1.0, 1.0] + [1.0 / torque_length] * 3)
        self._block_rows = np.arange(num_contacts)
        self._solver = None

    def _Matrices(self, p_WC, n_WC, p_WCm, mass, a_WCm):
        n = self.num_contacts
        G = GraspMap(p_WC, p_WCm)
        w_required = np.concatenate([mass * (a_WCm - GRAVITY_W), np.zeros(3)])
        Gs = G * self._row_scale[:, None]  # torques in force units: divided by a lever arm
        P = 2 * (self._w_wrench * Gs.T @ Gs + self._w_force * self._eye)
        q = -2 * self._w_wrench * Gs.T @ (self._row_scale * w_required)
        t1, t2 = _TangentBases(n_WC)
        # Per contact: the normal row, then one row per pyramid facet.
        facets = (self._directions[None, :, 0, None] * t1[:, None]
                  + self._directions[None, :, 1, None] * t2[:, None]
                  - self._mu_inscribed * n_WC[:, None])  # (n, K, 3)
        blocks = np.concatenate([n_WC[:, None], facets], 1)  # (n, 1 + K, 3)
        A = np.zeros((n, 1 + self._sides, n, 3))
        A[self._block_rows, :, self._block_rows] = blocks
        A = A.reshape((1 + self._sides) * n, 3 * n)
        return G, w_required, P, q, A, self._lower, self._upper

    def Solve(self, *, p_WC: np.ndarray, n_WC: np.ndarray, p_WCm: np.ndarray, mass: float,
              a_WCm: np.ndarray = np.zeros(3)) -> GraspForceSolution:
        """Solves for the contact forces.

        Args:
            p_WC: (n, 3) contact points in the world [m].
            n_WC: (n, 3) inward unit normals (hand into object), world frame.
            p_WCm: the object's centre of mass in the world [m].
            mass: the object's mass [kg].
            a_WCm: the object's desired acceleration [m/s^2] (e.g. the lift's).

        Returns:
            The forces and the wrench residual.
        """
        p_WC, n_WC = np.asarray(p_WC, float), np.asarray(n_WC, float)
        if p_WC.shape != (self.num_contacts, 3) or n_WC.shape != (self.num_contacts, 3):
            raise GraspForceError(f"expected ({self.num_contacts}, 3) points and normals, got "
                                  f"{p_WC.shape} and {n_WC.shape}")
        if np.abs(np.einsum("ij,ij->i", n_WC, n_WC) - 1.0).max() > 1e-6:
            raise GraspForceError("contact normals must be unit vectors")
        G, w_required, P, q, A, lower, upper = self._Matrices(p_WC, n_WC, np.asarray(p_WCm, float),
                                                              mass, np.asarray(a_WCm, float))
        if self._solver is None:
            self._Setup(P, q, A, lower, upper)
        else:
            self._solver.update(Px=P[self._P_rows, self._P_cols], q=q,
                                Ax=A[self._A_rows, self._A_cols])
        result = self._solver.solve(raise_error=False)
        solved = result.info.status_val == osqp.SolverStatus.OSQP_SOLVED and \
            result.x is not None and np.all(np.isfinite(result.x))
        f = result.x if solved else (self.min_normal_force * n_WC).reshape(-1)
        return GraspForceSolution(f_W=np.asarray(f).reshape(-1, 3).copy(),
                                  wrench_residual=np.abs(G @ f - w_required), solved=bool(solved))

    def _Setup(self, P, q, A, lower, upper) -> None:
        # The sparsity never changes: P's upper triangle is dense, and each contact's rows of
        # A touch only its own 3 columns. Updates then pass values in CSC order.
        P_pattern = sp.triu(sp.csc_matrix(np.ones_like(P)), format="csc")
        n, rows = self.num_contacts, 1 + self._sides
        block = np.zeros(A.shape)
        for i in range(n):
            block[rows * i:rows * (i + 1), 3 * i:3 * i + 3] = 1.0
        A_pattern = sp.csc_matrix(block)
        self._P_rows, self._P_cols = self._Entries(P_pattern)
        self._A_rows, self._A_cols = self._Entries(A_pattern)
        P_matrix = sp.csc_matrix((P[self._P_rows, self._P_cols], P_pattern.indices,
                                  P_pattern.indptr), shape=P.shape)
        A_matrix = sp.csc_matrix((A[self._A_rows, self._A_cols], A_pattern.indices,
                                  A_pattern.indptr), shape=A.shape)
        self._solver = osqp.OSQP()
        self._solver.setup(P_matrix, q, A_matrix, lower, upper, verbose=False, eps_abs=1e-5,
                           eps_rel=1e-5, polishing=False, max_iter=4000)

    @staticmethod
    def _Entries(pattern: sp.csc_matrix) -> tuple[np.ndarray, np.ndarray]:
        cols = np.repeat(np.arange(pattern.shape[1]), np.diff(pattern.indptr))
        return pattern.indices.copy(), cols
