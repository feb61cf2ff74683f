"""``LiftController``: the grasp-and-lift controllers (direct, squeeze, model-based) as one LeafSystem.

The controller starts from a ``PreGrasp`` (hand at its palm pose and joints, objects at
their poses) and writes the station's desired-state ports from a periodic discrete update at
``rate_hz`` (never a feedthrough output, so the simulator calls it 50 times per second,
not once per step). Three behaviours, chosen by ``LiftControllerConfig.controller``:

- ``direct``: the finger targets stay at the pre-grasp joints; the palm rises (the paper's
  "w/o RL" lift).
- ``squeeze``: the finger targets move, over ``squeeze_s``, by a constant offset along the
  joint-space direction that closes each finger's assigned contacts onto their object
  (sum of J_c^T n_c per finger, scaled so its largest joint offset is
  ``squeeze_offset_rad``); then the palm rises (the first prototype's strategy, docs/ARCHITECTURE.md).
- ``model_based``: every period, a grasp-force QP per object (OSQP; friction pyramids with
  ``design_friction``, gravity and the lift's acceleration, minimum normal force) gives the
  contact forces f_c; the finger torques tau = sum J_c^T f_c (contact Jacobians at the
  current configuration, coupled joints folded into their leaders, each finger's torques
  scaled together to stay within its effort limits) become joint-target offsets through the
  PD law, tau / kp, on top of the offsets that move every contact along its normal by its
  pre-grasp gap to the surface (so the PD spring's rest point lies on the surface) and of a
  smaller squeeze-like closing offset (``closing_offset_rad``, 0.2 rad by default: measured,
  the QP forces alone lifted fewer pre-grasps than the plain squeeze). All ramp in over
  ``squeeze_s``; then the palm rises while the QP keeps holding.

Whatever the law, the squeeze's first ``closing_lead_s`` (0.15 s by default) lead the
finger targets beyond the pre-grasp's joints by a multiple of each finger's distance from
them, as measured at the squeeze's start (``ClosingLeadGains``; beyond a deadband of
``LEAD_DEADBAND_RAD``): the soft finger servos (0.1-0.2 s of lag) then cover that distance
in ``closing_lead_s``, together. On the floating hand, which starts at the pre-grasp, the
lead is zero. After a reach, whose fingers arrive 1.5-3 mm off their contacts, fingers that
close on the plain step meet their objects one after another, and a round object can roll
out of the grasp; on the transfer benchmark the lead lifted 2.5 +- 2.2 points more on the
tuning scenes and 1.5 +- 1.5 on the evaluation scenes (``benchmarks/RESULTS.md``).

The model-based QP reads the objects' poses from the plant state (``object_poses:
privileged``) or from the ``object_poses`` input (``estimated``: a list of X_WO in scene order,
an ``ObjectPoseEstimator``'s; a tracker with the palm as its ``carrier`` reports its last
estimates moved with the palm, so the held objects rise with it between and after its
updates), the hand's own configuration always from the state.

Ports: input ``state`` (the plant state) and ``object_poses`` (abstract, list of
``RigidTransform``; only read with ``object_poses: estimated``); outputs
``hand.desired_state`` (20 hand actuators, [q_d, v_d]), ``base.desired_state`` (floating) or
``arm.desired_state`` (arm) (6 joints, [q_d, v_d]), and ``action`` (the last command: the 18
actuated finger targets then the 6 driven-joint targets), all read from the discrete state.
"""

import numpy as np
from pydrake.all import (
    AbstractValue,
    BasicVector,
    Context,
    DiscreteValues,
    EventStatus,
    LeafSystem,
    MultibodyPlant,
    RigidTransform,
)
from scipy.spatial import cKDTree

from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.lifting.base_lift import ArmPalmLift, FloatingBaseLift, MinimumJerk
from mgdrake.lifting.contacts import HandActuation, LinkFinger, PreGraspContactGeometry
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.grasp_forces import GraspForceQp
from mgdrake.objects import SampleSurfacePointsAndNormals
from mgdrake.robot import BASE_INSTANCE, HAND_INSTANCE, WRIST_JOINTS
from mgdrake.station import RequireFiniteState, ServoLagTimes

NUM_HAND = 20
SURFACE_POINTS = 2000  # contact_normals "surface": points sampled on each object's surface
NUM_DRIVEN = 6
# A finger this close to its pre-grasp joint when the squeeze starts is at its contact: no
# lead (the floating hand starts there, and its servos read it up to 0.001 rad off) [rad].
LEAD_DEADBAND_RAD = 0.005


def ClosingLeadGains(lags_s: np.ndarray, lead_s: float) -> np.ndarray:
    """Per servo, the lead g (a target q_c + g (q_c - q_0)) that brings a first-order servo
    of lag ``lags_s`` from q_0 to q_c in ``lead_s``: the servo covers 1 - exp(-t / lag) of
    its distance to the target, so g = 1 / (exp(lead_s / lag) - 1); zero without a lead.

    Raises:
        ValueError: a lag that is not positive.
    """
    lags_s = np.asarray(lags_s, dtype=float)
    if np.any(lags_s <= 0):
        raise ValueError(f"servo lags must be positive, got {lags_s}")
    if lead_s <= 0:
        return np.zeros_like(lags_s)
    return 1.0 / np.expm1(lead_s / lags_s)


class LiftController(LeafSystem):
    """Grasp-and-lift controller for a station (either variant).

    Args:
        plant: the station's finalized plant.
        pregrasp: the pre-grasp the episode starts from.
        config: the controller's parameters.
        q_start: the plant's full position vector at the start of the episode (the hand
            at the pre-grasp, the arm or base holding the palm there, the objects at rest).
        hand_variant: "floating" or "arm".
    """

    def __init__(self, plant: MultibodyPlant, *, pregrasp: PreGrasp,
                 config: LiftControllerConfig, q_start: np.ndarray, hand_variant: str):
        super().__init__()
        self._config = config.Validate()
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        plant.SetPositions(self._context, q_start)
        self._act = HandActuation(plant)
        self._q_index = np.array([a.joint().position_start() for a in self._act.actuators])
        # The wrist is held where the episode starts it: zero on the floating hand, where
        # the reach's IK put it on the arm (commanding zero there turned the palm by up to
        # 0.6 rad during the squeeze: the transfer benchmark's squeeze losses).
        self._q_pre = np.asarray(q_start)[self._q_index]
        self._actuated_fingers = [k for k, name in enumerate(self._act.joint_names)
                                  if name not in WRIST_JOINTS]
        self._lead_gains = np.zeros(NUM_HAND)
        self._lead_gains[self._actuated_fingers] = ClosingLeadGains(
            ServoLagTimes(plant, plant.GetModelInstanceByName(HAND_INSTANCE)),
            config.closing_lead_s)[self._actuated_fingers]
        if hand_variant == "floating":
            self._lift = FloatingBaseLift(
                plant, self._DrivenStart(plant, q_start, BASE_INSTANCE),
                height=config.lift_height_m, duration=config.lift_s)
        else:
            self._lift = ArmPalmLift(plant, q_start, height=config.lift_height_m,
                                     duration=config.lift_s)
        hand = plant.GetModelInstanceByName(HAND_INSTANCE)
        # (contact geometry, object body index, its QP, contact link body indices): indices,
        # not element references (see ``HandActuation.actuators``).
        self._objects = []
        # contact_normals "surface": each object's surface sample (points and outward
        # normals in its frame) and a KD-tree over the points.
        self._surfaces = []
        for geometry, spec in zip(PreGraspContactGeometry(plant, pregrasp),
                                  pregrasp.scene.Specs()):
            if not geometry.links:
                continue
            if config.contact_normals == "surface":
                points, normals = SampleSurfacePointsAndNormals(spec, SURFACE_POINTS, seed=0)
                self._surfaces.append((cKDTree(points), np.asarray(normals)))
            body = plant.GetBodyByName(geometry.body_name).index()
            self._objects.append((geometry, body, GraspForceQp(
                len(geometry.links), friction=config.design_friction,
                min_normal_force=config.min_normal_force_n,
                pyramid_sides=config.pyramid_sides),
                [plant.GetBodyByName(link, hand).index() for link in geometry.links]))
        # contact_normals "link": each contact's planned normal in its link's frame, from the
        # model at the start (the hand at the pre-grasp, the objects where they were planned).
        self._link_normals = [] if config.contact_normals != "link" else [np.array([
            plant.EvalBodyPoseInWorld(self._context, plant.get_body(link)).rotation()
            .inverse().multiply(n) for link, n in zip(links, n_W)])
            for (_, _, _, links), n_W in zip(self._objects, self._NormalsInWorld(self._context))]
        self._contact_fingers = {LinkFinger(link) for g, _, _, _ in self._objects
                                 for link in g.links} - {None}
        self._closing = self._ClosingDirections()
        self._gap_offset = self._GapOffsets()

        self._state_port = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self._scene_bodies = [plant.GetBodyByName(name).index()
                              for name in pregrasp.scene.InstanceNames()]
        self._poses_port = self.DeclareAbstractInputPort(
            "object_poses", AbstractValue.Make([RigidTransform()] * len(self._scene_bodies)))
        initial = np.concatenate([self._q_pre, np.zeros(NUM_HAND),
                                  *self._lift.Targets(0.0)])
        self._command = self.DeclareDiscreteState(initial)
        # Where the squeeze found the hand's joints, then 1 once it has: the closing lead's
        # distances (the first update at or after start_time_s fills it).
        self._closing_from = self.DeclareDiscreteState(np.append(self._q_pre, 0.0))
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / config.rate_hz, 0.0, self._Update)
        self.DeclareVectorOutputPort("hand.desired_state", 2 * NUM_HAND, self._CalcHand,
                                     prerequisites_of_calc={self.xd_ticket()})
        driven = "base.desired_state" if hand_variant == "floating" else "arm.desired_state"
        self.DeclareVectorOutputPort(driven, 2 * NUM_DRIVEN, self._CalcDriven,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("action", len(self._actuated_fingers) + NUM_DRIVEN,
                                     self._CalcAction, prerequisites_of_calc={self.xd_ticket()})

    @staticmethod
    def _DrivenStart(plant: MultibodyPlant, q_start: np.ndarray, instance_name: str):
        instance = plant.GetModelInstanceByName(instance_name)
        return np.array([q_start[plant.get_joint_actuator(i).joint().position_start()]
                         for i in plant.GetJointActuatorIndices(instance)])

    # ------------------------------------------------------------------ squeeze directions
    def _ClosingTorques(self, context: Context, forces: list[np.ndarray]) -> np.ndarray:
        """sum_c J_c^T f_c over every object's contacts, in actuator order."""
        tau = np.zeros(NUM_HAND)
        for (geometry, _, _, _), f in zip(self._objects, forces):
            for link, p_L, f_c in zip(geometry.links, geometry.p_L, f):
                tau += self._act.ContactJacobian(context, link, p_L).T @ f_c
        return tau

    def _NormalsInWorld(self, context: Context) -> list[np.ndarray]:
        return [self._plant.EvalBodyPoseInWorld(context, self._plant.get_body(body))
                .rotation().multiply(g.n_O.T).T for g, body, _, _ in self._objects]

    def _LinkNormalsInWorld(self, context: Context) -> list[np.ndarray]:
        """The planned normals turned with their contact links (``contact_normals: link``)."""
        return [np.array([self._plant.EvalBodyPoseInWorld(context, self._plant.get_body(link))
                          .rotation().multiply(n_L) for link, n_L in zip(links, normals)])
                for (_, _, _, links), normals in zip(self._objects, self._link_normals)]

    def _SurfaceNormalsInWorld(self, k: int, X_WO: RigidTransform, p_W: np.ndarray
                               ) -> np.ndarray:
        """Object k's inward surface normals nearest the contact points ``p_W``, in the world
        (``contact_normals: surface``)."""
        tree, normals = self._surfaces[k]
        X_OW = X_WO.inverse()
        _, nearest = tree.query(X_OW.multiply(p_W.T).T)
        return -(X_WO.rotation().matrix() @ normals[nearest].T).T

    def _ClosingDirections(self) -> np.ndarray:
        # Joint-space closing direction per finger, scaled so its largest entry is 1.
        direction = self._ClosingTorques(self._context, self._NormalsInWorld(self._context))
        offset = np.zeros(NUM_HAND)
        for finger in self._contact_fingers:
            k = [i for i, f in enumerate(self._act.finger_of_actuator) if f == finger]
            largest = np.abs(direction[k]).max()
            if largest > 1e-12:
                offset[k] = direction[k] / largest
        return offset

    # ----------------------------------------------------------------------------- update
    def _Update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        config = self._config
        t = context.get_time() - config.start_time_s
        x = self._state_port.Eval(context)
        ramp = float(np.clip(t / config.squeeze_s, 0.0, 1.0))
        q_drv, v_drv = self._lift.Targets(t - config.squeeze_s)
        q_hand = self._q_pre.copy()
        if config.controller == "squeeze":
            q_hand = self._q_pre + ramp * config.squeeze_offset_rad * self._closing
        elif config.controller == "model_based":
            q_hand = self._ModelBasedTargets(context, x, t, ramp)
        q_hand = q_hand + self._ClosingLead(context, discrete_state, x, t)
        q_hand = np.clip(q_hand, self._act.lower, self._act.upper)
        discrete_state.set_value(self._command,
                                 np.concatenate([q_hand, np.zeros(NUM_HAND), q_drv, v_drv]))
        return EventStatus.Succeeded()

    def _ClosingLead(self, context: Context, discrete_state: DiscreteValues, x: np.ndarray,
                     t: float) -> np.ndarray:
        """The finger targets' lead at squeeze time ``t`` (see the module docstring); the
        first call at or after the squeeze's start records where the joints are."""
        closing_from = context.get_discrete_state(self._closing_from).value()
        if t < 0.0:
            return np.zeros(NUM_HAND)
        if closing_from[-1] == 0.0:
            closing_from = np.append(np.asarray(x)[self._q_index], 1.0)
            discrete_state.set_value(self._closing_from, closing_from)
        if t >= self._config.closing_lead_s:
            return np.zeros(NUM_HAND)
        distance = self._q_pre - closing_from[:-1]
        return self._lead_gains * np.sign(distance) * np.maximum(
            np.abs(distance) - LEAD_DEADBAND_RAD, 0.0)

    def _SetModelState(self, context: Context, x: np.ndarray, t: float) -> None:
        """The controller's model at the plant state, with the objects where the configured
        source says they are (estimated: as the ``object_poses`` input reports them now)."""
        self._plant.SetPositionsAndVelocities(self._context, RequireFiniteState(x, t))
        if self._config.object_poses != "estimated":
            return
        if not self._poses_port.HasValue(context):
            raise RuntimeError("LiftController with object_poses 'estimated' needs its "
                               "object_poses input connected (an ObjectPoseEstimator)")
        for body, X_WO in zip(self._scene_bodies, self._poses_port.Eval(context)):
            self._plant.SetFreeBodyPose(self._context, self._plant.get_body(body), X_WO)

    def _ModelBasedTargets(self, context: Context, x: np.ndarray, t: float,
                           ramp: float) -> np.ndarray:
        config = self._config
        self._SetModelState(context, x, t)
        _, _, a_z = MinimumJerk(t - config.squeeze_s, config.lift_s)
        a_z *= config.lift_height_m
        forces = []
        plant = self._plant
        if config.contact_normals == "surface":
            planned = None  # taken per object below, where its contacts are now
        elif config.contact_normals == "link":
            planned = self._LinkNormalsInWorld(self._context)
        else:
            planned = self._NormalsInWorld(self._context)
        for k, (geometry, body, qp, links) in enumerate(self._objects):
            body = plant.get_body(body)
            X_WO = plant.EvalBodyPoseInWorld(self._context, body)
            p_W = np.array([plant.EvalBodyPoseInWorld(self._context, plant.get_body(link))
                            .multiply(p) for link, p in zip(links, geometry.p_L)])
            n_W = (self._SurfaceNormalsInWorld(k, X_WO, p_W) if self._surfaces
                   else planned[k])
            solution = qp.Solve(p_WC=p_W, n_WC=n_W, p_WCm=X_WO.translation(),
                                mass=body.default_mass(), a_WCm=np.array([0.0, 0.0, a_z]))
            forces.append(solution.f_W)
        tau = self._ClosingTorques(self._context, forces)
        limit = config.torque_margin * self._act.effort_limits
        for finger in self._contact_fingers:
            # Scale a finger's torques together, so the clamp keeps their direction.
            k = [i for i, f in enumerate(self._act.finger_of_actuator) if f == finger]
            worst = np.max(np.abs(tau[k]) / np.maximum(limit[k], 1e-9))
            if worst > 1.0:
                tau[k] /= worst
        offset = self._gap_offset + config.closing_offset_rad * self._closing
        active = [i for i, f in enumerate(self._act.finger_of_actuator)
                  if f in self._contact_fingers]
        offset[active] += tau[active] / self._act.kp[active]
        q_hand = self._q_pre + ramp * offset
        return np.clip(q_hand, self._q_pre - config.max_offset_rad,
                       self._q_pre + config.max_offset_rad)

    def _GapOffsets(self, damping: float = 1e-4) -> np.ndarray:
        # Joint offsets that move each contact along its normal by its gap to the surface
        # (damped least squares on the rows n_c^T J_c), so the PD spring's rest point lies
        # on the surface and tau / kp is the force the fingers really apply.
        rows, gaps = [], []
        for (geometry, _, _, _), n_W in zip(self._objects, self._NormalsInWorld(self._context)):
            for link, p_L, n, gap in zip(geometry.links, geometry.p_L, n_W, geometry.gap):
                rows.append(n @ self._act.ContactJacobian(self._context, link, p_L))
                gaps.append(gap)
        if not rows:
            return np.zeros(NUM_HAND)
        A, b = np.array(rows), np.array(gaps)
        A[:, [k for k, name in enumerate(self._act.joint_names) if name in WRIST_JOINTS]] = 0.0
        return A.T @ np.linalg.solve(A @ A.T + damping * np.eye(len(b)), b)

    # ---------------------------------------------------------------------------- outputs
    def _CalcHand(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._command).value()[:2 * NUM_HAND])

    def _CalcDriven(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._command).value()[2 * NUM_HAND:])

    def _CalcAction(self, context: Context, output: BasicVector) -> None:
        command = context.get_discrete_state(self._command).value()
        output.SetFromVector(np.concatenate([command[self._actuated_fingers],
                                             command[2 * NUM_HAND:2 * NUM_HAND + NUM_DRIVEN]]))
