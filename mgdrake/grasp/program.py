"""The pre-grasp program: force closure, contact and non-penetration as a Drake MathematicalProgram.

Given a scene, a warm start (a ``PreGrasp`` from DFC, diffusion or any guess) and its
per-object contact assignment, ``PreGraspProgram.Solve`` refines the hand configuration:

- **Decision variables:** the 30 positions of the floating-hand plant
  (``program_plant.MakeHandPlant``): the base's x, y, z, yaw, pitch, roll (the palm pose up to
  a fixed rotation; like any Euler parameterisation it loses a direction at pitch = +-90
  degrees, which for this base is the palm's fingers pointing straight up or down, and SNOPT
  then simply moves in the remaining directions), the two wrist joints (fixed at zero) and
  the 22 finger joints.
- **Costs:**
  - force closure of each object: ``energy.ForceClosureEnergy`` at the rolled contacts of
    ``energy.RolledContacts`` (the capsule point nearest the object, with the SDF-grid
    normal), i.e. the synthesis energy's term itself, computed by torch on Drake's link
    poses (``program_plant.LinkPoseKinematics``) and reached through the one torch-to-Drake
    adapter ``torch_drake.TorchFunction``. Its weight (10) is higher than in synthesis: the
    contacts are constraints here, so force closure is the main thing left to improve;
  - contact attraction, paper Eq. (4): ``lambda_c / (N_o |S|) sum_j sum_{x in S, d <= tau}
    d(x, O_j)`` over the hand's contact sites S (every candidate, rolled on its capsule).
    The paper writes this term with a minus sign, yet describes it as pulling floating
    fingers onto the surfaces; minimising ``+d`` is what does that, so that is the sign
    used. Summing ``min(d, tau)`` (d clamped at 0) instead of ``d`` over the points with
    ``d <= tau`` differs only by a constant per point beyond tau and keeps the cost
    continuous at tau. Tau decreases over a coarse-to-fine sequence of solves, 2.0, 1.5,
    1.0 mm by default, each warm-started from the previous one;
  - a small quadratic regulariser towards the warm start.
- **Constraints:**
  - non-penetration: Drake's exact signed distance between each hand collision geometry
    (capsules, boxes) and everything it may touch: each object's convex (CoACD) pieces, the
    table, and the hand's own links where the plant's collision filters allow
    (self-collision). One row per hand geometry (``hand_distance.HandDistances``), at least
    ``min_distance``. (``MinimumDistanceLowerBoundConstraint`` sums penalties over all
    close pairs; with six contacts touching at once that sum was infeasible although every
    pair was above the bound.)
  - joint limits, the wrist held at zero, and the J0 = J1 couplings as linear equalities;
  - a trust region around the warm start's palm pose (the program refines, it does not
    search: a start far from its objects is reported infeasible);
  - every assigned contact, as a site (capsule axis point and radius, or palm point), within
    ``[contact_distance_min, contact_distance_max]`` = [0, 1 mm] of its object's convex
    pieces (Drake point distance minus the radius: the rolled contact's distance).
- **Solving:** SNOPT with explicit tolerances. When it ends infeasible, a cost-free SNOPT
  solve restores feasibility from its last iterate (and the costs are solved again from
  there); IPOPT from SNOPT's last iterate is the last resort. A result counts as solved only when it is finite and
  ``GetInfeasibleConstraintNames`` finds no violated constraint (SNOPT's status 41 is often
  feasible, and is then a success); otherwise it is reported as failed, with the violated
  constraints named (the geometry or contact of each row). A warm start that is not finite
  fails before solving.
- **Result:** the refined ``PreGrasp`` (contacts stored where they touch, in link frames, as
  synthesis stores them), the solver status of every stage, and timings.

``OptimizePreGrasps`` runs many candidates, in parallel processes (or on any
``mgdrake.executor.Executor``, e.g. Ray tasks) when asked.
"""

import contextlib
import functools
import logging
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from pydrake.all import (
    IpoptSolver,
    MathematicalProgram,
    SnoptSolver,
    SolverOptions,
)
from pydrake.common.yaml import yaml_dump_typed

from mgdrake.errors import MgdrakeError
from mgdrake.executor import Executor, GivenOrLocal
from mgdrake.grasp.energy import (
    EnergyWeights,
    ForceClosureEnergy,
    GraspObjects,
    RolledContacts,
)
from mgdrake.grasp.hand_distance import HandDistances
from mgdrake.grasp.metrics import GraspMetrics
from mgdrake.grasp.pregrasp import ObjectContacts, PreGrasp
from mgdrake.grasp.program_plant import (
    LinkPoseKinematics,
    MakeHandPlant,
    PointKinematics,
)
from mgdrake.grasp.torch_drake import EvaluateWithJacobian, TorchFunction
from mgdrake.hand.hand_model import HandModel
from mgdrake.scene import TabletopScene
from mgdrake.torch_threads import UseTorchThreads
from mgdrake.typed_yaml import LoadTypedYaml


class ProgramError(MgdrakeError, ValueError):
    """A pre-grasp program cannot be set up (malformed warm start or configuration)."""


IPOPT_ITERATION_LIMIT_WARNING = "IPOPT terminated after exceeding the maximum iteration limit"


def _NotIpoptIterationLimit(record: logging.LogRecord) -> bool:
    return not record.getMessage().startswith(IPOPT_ITERATION_LIMIT_WARNING)


@contextlib.contextmanager
def QuietIpoptIterationLimit() -> Iterator[None]:
    """Drops Drake's warning that IPOPT hit ``max_iter`` while the block runs.

    The fallback caps IPOPT on purpose and checks its last iterate itself (``_Infeasible``),
    so the warning says nothing the stage report does not; every other Drake message passes.
    """
    logger, drop = logging.getLogger("drake"), _NotIpoptIterationLimit
    logger.addFilter(drop)
    try:
        yield
    finally:
        logger.removeFilter(drop)


@dataclass
class ProgramConfig:
    """Settings of the pre-grasp program (SI units); loads from YAML with ``from_yaml``.

    Attributes:
        force_closure_weight: weight of the summed per-object force-closure error.
        friction: friction coefficient of the force-closure energy's cones (as in synthesis).
        attraction_weight: lambda_c of the contact attraction (paper Eq. (4)).
        attraction_thresholds: tau of each solve of the coarse-to-fine sequence [m].
        regularizer_weight: weight of the quadratic pull towards the warm start.
        regularizer_translation_scale: palm translation that costs one unit weight [m].
        regularizer_angle_scale: joint or base rotation that costs one unit weight [rad].
        trust_translation: the palm position may move this far per axis from the start [m].
        trust_rotation: the base's yaw, pitch and roll may move this far [rad].
        min_distance: signed-distance lower bound between all collision pairs [m]. Slightly
            negative: the CoACD pieces enclose the mesh by up to about 1 mm, so 0.2 mm into
            a piece is at most 0.2 mm into the mesh, and contact stays reachable where the
            pieces bulge.
        influence_distance: pairs farther apart than min_distance plus this are ignored [m].
        contact_distance_min: lowest signed distance between an assigned contact's link and
            its object's convex pieces [m].
        contact_distance_max: largest such distance [m].
        sdf_spacing: lattice spacing of the SDF grids [m] (as in synthesis).
        feasibility_tolerance: constraint violation GetInfeasibleConstraintNames tolerates.
        snopt_major_optimality: SNOPT "Major optimality tolerance".
        snopt_major_feasibility: SNOPT "Major feasibility tolerance".
        snopt_major_iterations: SNOPT "Major iterations limit" per solve.
        ipopt_fallback: run IPOPT when SNOPT ends infeasible.
        ipopt_tolerance: IPOPT "tol".
        ipopt_max_iterations: IPOPT "max_iter".
        ipopt_time_limit: IPOPT "max_wall_time" [s].
        measure: compute the exact metrics (Q1, PN, contact ratio) before and after.
    """

    force_closure_weight: float = 10.0
    friction: float = EnergyWeights.friction
    attraction_weight: float = 100.0
    attraction_thresholds: list[float] = field(default_factory=lambda: [0.002, 0.0015, 0.001])
    regularizer_weight: float = 1e-3
    regularizer_translation_scale: float = 0.01
    regularizer_angle_scale: float = 0.1
    trust_translation: float = 0.03
    trust_rotation: float = 0.5
    min_distance: float = -0.0002
    influence_distance: float = 0.01
    contact_distance_min: float = 0.0
    contact_distance_max: float = 0.001
    sdf_spacing: float = 0.002
    feasibility_tolerance: float = 1e-4
    snopt_major_optimality: float = 1e-3
    snopt_major_feasibility: float = 1e-6
    snopt_major_iterations: int = 30
    ipopt_fallback: bool = True
    ipopt_tolerance: float = 1e-6
    ipopt_max_iterations: int = 100
    ipopt_time_limit: float = 5.0
    measure: bool = True

    @staticmethod
    def from_yaml(text: str) -> "ProgramConfig":
        return LoadTypedYaml(ProgramConfig, text, error=ProgramError, what="program config")


@dataclass
class StageReport:
    """One solve of the coarse-to-fine sequence."""

    tau: float  # attraction threshold [m]
    solver: str  # "SNOPT" or "IPOPT"
    status: str  # the solver's SolutionResult
    cost: float
    seconds: float


@dataclass
class ProgramResult:
    """The outcome of one program solve.

    Attributes:
        pregrasp: the refined pre-grasp when ``success`` (else the last iterate, or the warm
            start when no solve ran); its metrics are the exact ones after the program.
        success: finite and every constraint satisfied within the feasibility tolerance.
        status: "solved", "infeasible" (constraints named in ``infeasible_constraints``),
            or "invalid_start".
        solver: the solver whose solution is returned: "SNOPT", "SNOPT (feasibility)" (the
            cost-free restoration, when SNOPT with the costs ended infeasible from it),
            "IPOPT", or "" when failed.
        infeasible_constraints: descriptions of the violated constraints (when failed).
        stages: the solves that ran.
        metrics_before: exact metrics of the warm start.
        seconds: "setup" (program construction), "solve" (all solver calls) and "measure".
        message: a readable account of a failure.
    """

    pregrasp: PreGrasp
    success: bool
    status: str
    solver: str = ""
    infeasible_constraints: list[str] = field(default_factory=list)
    stages: list[StageReport] = field(default_factory=list)
    metrics_before: dict[str, float] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    message: str = ""


class PreGraspProgram:
    """The program for one scene: the plant and SDF grids are built once, a program per grasp.

    Args:
        scene: the objects and their poses.
        config: program settings.
        hand: the torch hand model (default: a float64 ``HandModel``).
    """

    def __init__(self, scene: TabletopScene, *, config: ProgramConfig = ProgramConfig(),
                 hand: HandModel | None = None):
        if not scene.objects:
            raise ProgramError("the scene has no objects to grasp")
        if not config.attraction_thresholds:
            raise ProgramError("attraction_thresholds needs at least one tau (one solve)")
        self.scene = scene
        self.config = config
        self.hand = hand or HandModel(dtype=torch.float64)
        self.specs = scene.Specs()
        self.X_WO = [o.X_WO for o in scene.objects]
        self.names = scene.InstanceNames()
        self.objects = GraspObjects(self.specs, self.X_WO, dtype=torch.float64,
                                    sdf_spacing=config.sdf_spacing)
        self.hand_plant = MakeHandPlant(scene, self.hand.finger_joints)
        self.distances = HandDistances(self.hand_plant, self.names,
                                       influence_distance=config.influence_distance)
        self.link_poses = LinkPoseKinematics(self.hand_plant, self.hand.link_names)
        self.tau = config.attraction_thresholds[0]

    # ------------------------------------------------------------------- torch functions
    def _LinkPoses(self, poses: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(1, L, 3, 3) R_WL and (1, L, 3) p_WL from ``LinkPoseKinematics``' flat output."""
        L = len(self.hand.link_names)
        return poses[:9 * L].reshape(1, L, 3, 3), poses[9 * L:].reshape(1, L, 3)

    def CostTerms(self, poses: torch.Tensor, contact_index: torch.Tensor) -> torch.Tensor:
        """[force closure, contact attraction] of the hand's link poses.

        Force closure: ``energy.ForceClosureEnergy`` of each object at its rolled contacts
        (``energy.RolledContacts``), the synthesis energy's term, weighted. All objects go
        through ``ForceClosureEnergy`` as one batch (its batch dimension is free), which
        halves the cost of its unrolled friction iterations for two objects. Attraction:
        paper Eq. (4) over every contact site, ``lambda_c / (N_o |S|) sum min(d, tau)``
        with d clamped at 0.

        Args:
            poses: the flattened link poses (``LinkPoseKinematics``).
            contact_index: (1, O, K) contact-candidate indices.
        """
        O, K = contact_index.shape[1:]
        every_site = torch.arange(len(self.hand.contact_candidates_L)).repeat(1, O, 1)
        x_W, n_W, d = RolledContacts(self.hand, self.objects, *self._LinkPoses(poses),
                                     torch.cat([contact_index, every_site], dim=2))
        force_closure = ForceClosureEnergy(x_W[0, :, :K], n_W[0, :, :K],
                                           self.objects.com_W[:, None],
                                           self.objects.torque_length[:, None, None],
                                           self.config.friction).sum()
        sites = d[:, :, K:]
        attraction = sites.clamp(0.0, self.tau).sum() / sites.numel()
        return torch.stack([self.config.force_closure_weight * force_closure,
                            self.config.attraction_weight * attraction])

    # --------------------------------------------------------------------- the program
    def ContactIndex(self, start: PreGrasp) -> np.ndarray:
        """(O, K) contact-candidate index of each assigned contact of a warm start.

        A contact is stored where it touches (rolled on its capsule); its candidate is the
        site on the same link nearest to it (a capsule site is one radius away from its
        rolled contact, a palm site is the contact itself).
        """
        sites = self.hand.contact_centres_L
        index = []
        for c in start.contacts:
            row = []
            for link, p in zip(c.links, c.p_L):
                on_link = np.flatnonzero(np.asarray(sites.link) == link)
                if not len(on_link):
                    raise ProgramError(f"the contact on '{link}' has no contact site there; "
                                       f"sites are on {sorted(set(sites.link))}")
                gap = np.linalg.norm(sites.p_L[on_link] - np.asarray(p, float), axis=1)
                gap -= sites.radius[on_link]
                row.append(int(on_link[np.argmin(np.abs(gap))]))
            index.append(row)
        if len({len(r) for r in index}) != 1:
            raise ProgramError("every object needs the same number of contacts")
        return np.array(index)

    def _Check(self, start: PreGrasp) -> str:
        """Why the warm start cannot be solved ("" if it can)."""
        if len(start.contacts) != len(self.scene.objects):
            raise ProgramError(f"the warm start assigns contacts to {len(start.contacts)} "
                               f"objects, the scene has {len(self.scene.objects)}")
        if any(len(c.links) == 0 for c in start.contacts):
            raise ProgramError("every object needs at least one assigned contact")
        values = [*start.palm_translation, *start.palm_quaternion_wxyz, *start.q,
                  *(v for c in start.contacts for p in c.p_L for v in p)]
        if not np.all(np.isfinite(values)):
            return "the warm start is not finite (NaN or inf in the palm pose, joints or contacts)"
        return ""

    def _Build(self, x0: np.ndarray, contact_index: np.ndarray, *, costs: bool = True):
        """The program for one warm start; returns (prog, x). Without ``costs`` it keeps only
        the constraints and the regulariser (a feasibility restoration)."""
        config, hp = self.config, self.hand_plant
        plant = hp.plant
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(plant.num_positions(), "q")
        lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
        fingers, wrist, base = hp.finger_indices, hp.wrist_indices, hp.base_indices
        prog.AddBoundingBoxConstraint(lower[fingers], upper[fingers],
                                      x[fingers]).evaluator().set_description("joint_limits")
        prog.AddBoundingBoxConstraint(np.zeros(len(wrist)), np.zeros(len(wrist)),
                                      x[wrist]).evaluator().set_description("wrist_fixed")
        trust = np.array([config.trust_translation] * 3 + [config.trust_rotation] * 3)
        prog.AddBoundingBoxConstraint(x0[base] - trust, x0[base] + trust,
                                      x[base]).evaluator().set_description("trust_region")
        for follower, leader, ratio, offset in self.hand.couplings:
            prog.AddLinearEqualityConstraint(
                np.array([[1.0, -ratio]]), np.array([offset]),
                [x[fingers[follower]], x[fingers[leader]]]).evaluator().set_description(
                    f"coupling[{self.hand.finger_joints[follower]}]")
        distances = self.distances
        rows = len(distances.hand_geometries)
        prog.AddConstraint(distances.NonPenetration, np.full(rows, config.min_distance),
                           np.full(rows, np.inf), x, description="non_penetration")
        # The assigned contact sites within the distance band of their objects.
        sites = self.hand.contact_centres_L
        flat = contact_index.reshape(-1)
        site_points = PointKinematics(hp, [sites.link[i] for i in flat], sites.p_L[flat])
        radii = sites.radius[flat]
        owners = np.repeat(np.arange(contact_index.shape[0]), contact_index.shape[1])

        def SiteDistances(v):
            return distances.SiteValueAndJacobian(v, site_points, radii, owners)

        prog.AddConstraint(
            lambda q: EvaluateWithJacobian(q, value=lambda v: SiteDistances(v)[0],
                                           value_and_jacobian=SiteDistances),
            np.full(len(flat), config.contact_distance_min),
            np.full(len(flat), config.contact_distance_max), x,
            description="contact_distance")
        if costs:
            index = torch.as_tensor(contact_index)[None]
            terms = TorchFunction(lambda poses: self.CostTerms(poses, index).sum())
            prog.AddCost(lambda q: terms(self.link_poses(q))[0], x,
                         description="force_closure+contact_attraction")
        scale = np.full(len(x), config.regularizer_angle_scale)
        scale[base[:3]] = config.regularizer_translation_scale
        scale[wrist] = 1.0
        prog.AddQuadraticErrorCost(np.diag(config.regularizer_weight / scale**2), x0,
                                   x).evaluator().set_description("regularizer")
        return prog, x

    def _SnoptOptions(self) -> SolverOptions:
        options = SolverOptions()
        solver_id = SnoptSolver().solver_id()
        options.SetOption(solver_id, "Major optimality tolerance",
                          self.config.snopt_major_optimality)
        options.SetOption(solver_id, "Major feasibility tolerance",
                          self.config.snopt_major_feasibility)
        options.SetOption(solver_id, "Major iterations limit", self.config.snopt_major_iterations)
        # No finite-difference gradient checks: tests/test_program.py checks the gradients.
        options.SetOption(solver_id, "Verify level", -1)
        return options

    def _IpoptOptions(self) -> SolverOptions:
        options = SolverOptions()
        solver_id = IpoptSolver().solver_id()
        options.SetOption(solver_id, "tol", self.config.ipopt_tolerance)
        options.SetOption(solver_id, "max_iter", self.config.ipopt_max_iterations)
        options.SetOption(solver_id, "max_wall_time", self.config.ipopt_time_limit)
        options.SetOption(solver_id, "print_level", 0)
        return options

    def Measure(self, pregrasp: PreGrasp) -> dict[str, float]:
        """Exact metrics of a pre-grasp of this scene (``metrics.GraspMetrics``)."""
        X = pregrasp.X_WH
        links = [self.hand.link_names.index(l) for c in pregrasp.contacts for l in c.links]
        R_WL, p_WL = self.hand.LinkPoses(torch.as_tensor(X.rotation().matrix())[None],
                                         torch.as_tensor(X.translation())[None],
                                         torch.as_tensor(pregrasp.q)[None])
        p_L = torch.as_tensor(np.array([p for c in pregrasp.contacts for p in c.p_L], float))
        x_W = (R_WL[0, links] @ p_L[..., None])[..., 0] + p_WL[0, links]
        split = np.cumsum([len(c.links) for c in pregrasp.contacts])[:-1]
        m = GraspMetrics(self.hand, X.rotation().matrix()[None], X.translation()[None],
                         np.asarray(pregrasp.q, float)[None],
                         [p[None] for p in np.split(x_W.numpy(), split)], self.specs, self.X_WO)
        return {k: float(m[k][0]) for k in ("Q1", "Q1_paper", "Q1_ddg", "PN_mm", "contact_ratio")}

    def Solve(self, start: PreGrasp) -> ProgramResult:
        """Refines one warm start; never raises for an unsolvable start, reports it.

        Args:
            start: the warm start and its contact assignment (scene objects in the order of
                this program's scene; contacts stored where they touch, as synthesis
                stores them).

        Returns:
            The result: a solved pre-grasp, or the failure with its status and reasons.

        Raises:
            ProgramError: the warm start is malformed (contacts for another scene, unknown
                links, different contact counts per object).
        """
        t_start = time.perf_counter()
        problem = self._Check(start)
        if problem:
            return ProgramResult(pregrasp=start, success=False, status="invalid_start",
                                 message=problem)
        config = self.config
        contact_index = self.ContactIndex(start)
        before = self.Measure(start) if config.measure else {}
        t_build = time.perf_counter()
        x0 = self.hand_plant.Positions(start.X_WH, start.q)
        prog, x = self._Build(x0, contact_index)
        seconds = {"setup": time.perf_counter() - t_build}
        snopt, stages = SnoptSolver(), []
        guess, result, solver_name = x0, None, "SNOPT"
        t_solve = time.perf_counter()
        for tau in config.attraction_thresholds:
            self.tau = tau
            t = time.perf_counter()
            result = snopt.Solve(prog, guess, self._SnoptOptions())
            stages.append(StageReport(tau=tau, solver="SNOPT",
                                      status=str(result.get_solution_result()),
                                      cost=float(result.get_optimal_cost()),
                                      seconds=time.perf_counter() - t))
            solution = result.GetSolution(x)
            if np.all(np.isfinite(solution)):
                guess = solution
        infeasible = self._Infeasible(result, prog, x)
        if infeasible:
            # Restore feasibility from the last iterate without the costs (fast: the
            # constraints and the regulariser are cheap), before trying another solver.
            t = time.perf_counter()
            restoration, y = self._Build(x0, contact_index, costs=False)
            restored = snopt.Solve(restoration, guess, self._SnoptOptions())
            stages.append(StageReport(tau=self.tau, solver="SNOPT (feasibility)",
                                      status=str(restored.get_solution_result()),
                                      cost=float(restored.get_optimal_cost()),
                                      seconds=time.perf_counter() - t))
            if not self._Infeasible(restored, restoration, y):
                t = time.perf_counter()
                result = snopt.Solve(prog, restored.GetSolution(y), self._SnoptOptions())
                stages.append(StageReport(tau=self.tau, solver="SNOPT",
                                          status=str(result.get_solution_result()),
                                          cost=float(result.get_optimal_cost()),
                                          seconds=time.perf_counter() - t))
                infeasible = self._Infeasible(result, prog, x)
                if infeasible:  # keep the feasible restoration
                    result, prog, x, infeasible = restored, restoration, y, []
                    solver_name = "SNOPT (feasibility)"
        if infeasible and config.ipopt_fallback:
            t = time.perf_counter()
            with QuietIpoptIterationLimit():
                fallback = IpoptSolver().Solve(prog, guess, self._IpoptOptions())
            stages.append(StageReport(tau=self.tau, solver="IPOPT",
                                      status=str(fallback.get_solution_result()),
                                      cost=float(fallback.get_optimal_cost()),
                                      seconds=time.perf_counter() - t))
            if not self._Infeasible(fallback, prog, x):
                result, infeasible, solver_name = fallback, [], "IPOPT"
        seconds["solve"] = time.perf_counter() - t_solve
        solution = result.GetSolution(x)
        final = solution if np.all(np.isfinite(solution)) else guess
        pregrasp = self._PreGrasp(start, final, result, contact_index, solver_name)
        t_measure = time.perf_counter()
        if config.measure:
            pregrasp.metrics = self.Measure(pregrasp)
        seconds["measure"] = time.perf_counter() - t_measure
        seconds["total"] = time.perf_counter() - t_start
        success = not infeasible
        message = "" if success else (
            f"{stages[-1].solver} ended {stages[-1].status} with violated constraints: "
            f"{', '.join(self._Explain(infeasible, contact_index))}")
        return ProgramResult(pregrasp=pregrasp, success=success,
                             status="solved" if success else "infeasible",
                             solver=solver_name if success else "",
                             infeasible_constraints=infeasible, stages=stages,
                             metrics_before=before, seconds=seconds, message=message)

    def _Infeasible(self, result, prog, x) -> list[str]:
        """Violated constraints of a result ("non_finite" when the solution is not finite)."""
        if not np.all(np.isfinite(result.GetSolution(x))):
            return ["non_finite"]
        return list(result.GetInfeasibleConstraintNames(prog, self.config.feasibility_tolerance))

    def _Explain(self, infeasible: list[str], contact_index: np.ndarray) -> list[str]:
        """Names the geometry or contact behind each violated row ("name[row]: ...")."""
        sites = self.hand.contact_centres_L
        flat = contact_index.reshape(-1)
        K = contact_index.shape[1]
        out = []
        for entry in infeasible:
            name, _, rest = entry.partition("[")
            row = rest.split("]")[0]
            if row.isdigit() and name == "non_penetration":
                entry += f" ({self.distances.geometry_names[int(row)]})"
            elif row.isdigit() and name == "contact_distance":
                i = int(row)
                entry += f" ({sites.link[flat[i]]} on {self.names[i // K]})"
            out.append(entry)
        return out

    def _PreGrasp(self, start: PreGrasp, x: np.ndarray, result, contact_index: np.ndarray,
                  solver: str) -> PreGrasp:
        """The pre-grasp at plant positions x, its contacts stored where they touch."""
        X_WH = self.hand_plant.PalmPose(x)
        quaternion = X_WH.rotation().ToQuaternion()
        index = torch.as_tensor(contact_index)[None]
        with torch.no_grad():
            poses = torch.as_tensor(self.link_poses.Value(x))
            terms = self.CostTerms(poses, index)
            R_WL, p_WL = self._LinkPoses(poses)
            x_W = RolledContacts(self.hand, self.objects, R_WL, p_WL, index)[0]
        links = [[self.hand.link_names.index(l) for l in c.links] for c in start.contacts]
        contacts = []
        for o, c in enumerate(start.contacts):
            R, p = R_WL[0, links[o]], p_WL[0, links[o]]
            p_L = (R.transpose(1, 2) @ (x_W[0, o] - p)[..., None])[..., 0]
            contacts.append(ObjectContacts(links=list(c.links), p_L=p_L.numpy().tolist()))
        provenance = dict(start.provenance)
        provenance.update({"method": f"{start.provenance.get('method', 'start')}+program",
                           "program_solver": solver,
                           "program_status": str(result.get_solution_result())})
        return PreGrasp(
            scene=start.scene, palm_translation=X_WH.translation().tolist(),
            palm_quaternion_wxyz=[quaternion.w(), quaternion.x(), quaternion.y(),
                                  quaternion.z()],
            q=x[self.hand_plant.finger_indices].tolist(), contacts=contacts,
            energies={"force_closure": float(terms[0]) / self.config.force_closure_weight
                      if self.config.force_closure_weight else 0.0,
                      "contact_attraction": float(terms[1]),
                      "total": float(result.get_optimal_cost())},
            metrics=dict(start.metrics), provenance=provenance)


# ------------------------------------------------------------------------- many grasps
_PROGRAMS: dict[tuple[str, str], PreGraspProgram] = {}
_CACHE_SIZE = 4


def _ProgramFor(scene: TabletopScene, config: ProgramConfig) -> PreGraspProgram:
    """A program per (scene, config), kept for the next grasp of the same scene."""
    key = (scene.to_yaml(), yaml_dump_typed(config))
    if key not in _PROGRAMS:
        if len(_PROGRAMS) >= _CACHE_SIZE:
            _PROGRAMS.pop(next(iter(_PROGRAMS)))
        _PROGRAMS[key] = PreGraspProgram(scene, config=config)
    return _PROGRAMS[key]


def OptimizePreGrasp(start: PreGrasp, *, config: ProgramConfig = ProgramConfig()
                     ) -> ProgramResult:
    """Solves the program for one warm start (its scene's program cached per process)."""
    return _ProgramFor(start.scene, config).Solve(start)


def _Worker(start: PreGrasp, *, config: ProgramConfig) -> ProgramResult:
    UseTorchThreads()
    return OptimizePreGrasp(start, config=config)


def OptimizePreGrasps(starts: Sequence[PreGrasp], *, config: ProgramConfig = ProgramConfig(),
                      workers: int = 1, executor: Executor | None = None
                      ) -> list[ProgramResult]:
    """Solves the program for many warm starts, in parallel processes when ``workers > 1``.

    Candidates are independent. Grasps of one scene are sent to workers in contiguous
    chunks, so each worker builds that scene's plant and SDF grids once.

    Args:
        starts: the warm starts.
        config: the program's settings.
        workers: parallel processes (when no ``executor`` is given).
        executor: runs the chunks instead (e.g. Ray tasks); left open.

    Returns:
        One result per start, in order.
    """
    if executor is None and (workers <= 1 or len(starts) <= 1):
        return [OptimizePreGrasp(s, config=config) for s in starts]
    order = sorted(range(len(starts)), key=lambda i: starts[i].scene.to_yaml())
    workers = executor.workers if executor is not None else workers
    chunk = max(1, len(starts) // (4 * workers))
    with GivenOrLocal(executor, workers=workers) as runner:
        solved = list(runner.Map(functools.partial(_Worker, config=config),
                                 [starts[i] for i in order], chunksize=chunk))
    results: list[ProgramResult | None] = [None] * len(starts)
    for i, r in zip(order, solved):
        results[i] = r
    return results


__all__ = ["OptimizePreGrasp", "OptimizePreGrasps", "PreGraspProgram", "ProgramConfig",
           "ProgramError", "ProgramResult", "StageReport"]
