"""Where a lift episode loses its objects: the episode sampled over time, and a per-phase funnel.

``RecordEpisode`` simulates a ``LiftEpisode`` (``systems.lift_episode``) and samples the palm
and the objects at the control rate; ``PhaseFunnel`` turns the samples into, per phase
(approach, settle, squeeze, lift, hold; the floating hand has no approach or settle):

- each object's displacement (and rotation) from where the pre-grasp expects it in the palm
  frame, at the end of the phase [mm, deg] (so the approach's entry says how far from their
  planned places in the hand the objects are when the fingers start to close);
- each object's world displacement and rise at the end of the phase;
- the phase in which each dropped object was lost: the first whose end finds the object
  more than ``LOST_MM`` from its planned place in the palm frame (an object that never
  moved that far but did not rise is lost in the lift);
- during the lift and hold, the palm's position error from its commanded path (the
  desired base or arm joints through the plant's kinematics) and the palm's achieved rise
  against the commanded one;
- how deep the hand is inside each object when the lifter starts: a hand placed at the
  pre-grasp (the floating hand, the arm started at it) starts inside objects that the
  trial's perturbation moved, and its contacts push them out at once; a hand that reached
  them cannot start there.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.all import RigidTransform, Simulator

from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.robot import ARM_INSTANCE, BASE_INSTANCE, HAND_INSTANCE, PALM_LINK
from systems.lift_episode import LiftEpisode
from systems.success_monitor import SUCCESS_HEIGHT

PHASES = ("approach", "settle", "squeeze", "lift", "hold")
LOST_MM = 15.0  # mm: an object this far from its planned place in the palm has slipped out


@dataclass
class EpisodeRecord:
    """An episode sampled at the control rate.

    Attributes:
        times_s: (T,) sample times [s].
        X_WH: palm poses (T of them).
        X_WO: per sample, each object's pose.
        X_WH_commanded: per sample, the palm pose the base/arm commands put it at (None
            before the lift starts).
        success: the success monitor's verdict at the end.
        heights_m: each object's final rise [m].
        start_penetration_mm: per object, the deepest penetration of the hand into it when
            the lifter starts (``HandPenetrationMm``); empty when the record starts later.
    """

    times_s: np.ndarray
    X_WH: list
    X_WO: list
    X_WH_commanded: list
    success: bool
    heights_m: list[float]
    start_penetration_mm: list[float] = field(default_factory=list)


@dataclass
class PhaseTimes:
    """Phase boundaries of an episode [s] (approach and settle are empty on the floating
    hand)."""

    approach_end_s: float
    lift_start_s: float  # the lifter's start: the squeeze begins
    squeeze_s: float
    lift_s: float
    end_s: float

    def Ends(self) -> dict[str, float]:
        squeeze_end = self.lift_start_s + self.squeeze_s
        return {"approach": self.approach_end_s, "settle": self.lift_start_s,
                "squeeze": squeeze_end, "lift": squeeze_end + self.lift_s, "hold": self.end_s}


def _CommandedPalm(episode: LiftEpisode, plant_context, scratch) -> RigidTransform:
    """The palm pose the current base/arm desired positions would give (fingers as they are)."""
    plant, station = episode.plant, episode.station
    station_context = station.GetMyContextFromRoot(episode.context)
    name, instance = (("arm.desired_state", ARM_INSTANCE) if station.HasInputPort(
        "arm.desired_state") else ("base.desired_state", BASE_INSTANCE))
    desired = station.GetInputPort(name).Eval(station_context)
    model = plant.GetModelInstanceByName(instance)
    plant.SetPositions(scratch, plant.GetPositions(plant_context))
    plant.SetPositions(scratch, model, desired[:plant.num_positions(model)])
    return plant.EvalBodyPoseInWorld(scratch, plant.GetBodyByName(
        PALM_LINK, plant.GetModelInstanceByName(HAND_INSTANCE)))


def HandPenetrationMm(episode: LiftEpisode) -> list[float]:
    """Per object, the deepest penetration of any hand body into it now [mm] (0: none)."""
    plant = episode.plant
    plant_context = plant.GetMyContextFromRoot(episode.context)
    query = plant.get_geometry_query_input_port().Eval(plant_context)
    inspector = query.inspector()
    hand = set(plant.GetBodyIndices(plant.GetModelInstanceByName(HAND_INSTANCE)))
    objects = [body.index() for body in episode.object_bodies]
    deepest = [0.0] * len(objects)
    for pair in query.ComputePointPairPenetration():
        a, b = (plant.GetBodyFromFrameId(inspector.GetFrameId(g)).index()
                for g in (pair.id_A, pair.id_B))
        for body, other in ((a, b), (b, a)):
            if body in objects and other in hand:
                k = objects.index(body)
                deepest[k] = max(deepest[k], 1000.0 * pair.depth)
    return deepest


def RecordEpisode(episode: LiftEpisode, *, period_s: float = 0.02,
                  until_s: float | None = None,
                  commanded_from_s: float | None = None) -> EpisodeRecord:
    """Simulates ``episode`` from its context's time to ``until_s`` (default: its end),
    sampling the palm and objects every ``period_s``, and the commanded palm pose from
    ``commanded_from_s`` (default: the lift's start).

    Stepping the simulator to the sample times does not change the result: the plant and the
    controllers are discrete with periods that divide ``period_s``.
    """
    plant = episode.plant
    plant_context = plant.GetMyContextFromRoot(episode.context)
    scratch = plant.CreateDefaultContext()
    palm = plant.GetBodyByName(PALM_LINK, plant.GetModelInstanceByName(HAND_INSTANCE))
    simulator = Simulator(episode.diagram, episode.context)
    until_s = episode.end_s if until_s is None else until_s
    start = episode.context.get_time()
    times = np.append(np.arange(start, until_s - 1e-9, period_s), until_s)  # ends at until_s
    X_WH, X_WO, commanded = [], [], []
    from_s = episode.start_s if commanded_from_s is None else commanded_from_s
    penetration = []
    for k, t in enumerate(times):
        if k:  # the first sample is the start itself: AdvanceTo(start) would take a step
            simulator.AdvanceTo(float(t))
        if not penetration and start - 1e-9 <= episode.start_s <= t + 1e-9:
            penetration = HandPenetrationMm(episode)
        X_WH.append(plant.EvalBodyPoseInWorld(plant_context, palm))
        X_WO.append([plant.EvalBodyPoseInWorld(plant_context, b) for b in episode.object_bodies])
        commanded.append(_CommandedPalm(episode, plant_context, scratch)
                         if t >= from_s else None)
    success = bool(episode.diagram.GetOutputPort("success").Eval(episode.context)[0])
    heights = episode.diagram.GetOutputPort("lift_heights").Eval(episode.context)
    return EpisodeRecord(times_s=times, X_WH=X_WH, X_WO=X_WO, X_WH_commanded=commanded,
                         success=success, heights_m=[float(h) for h in heights],
                         start_penetration_mm=penetration)


def ConcatenateRecords(first: EpisodeRecord, second: EpisodeRecord) -> EpisodeRecord:
    """One record of an episode simulated in two diagrams (the second continues the first);
    the outcome is the second's."""
    return EpisodeRecord(
        times_s=np.concatenate([first.times_s, second.times_s[1:]]),
        X_WH=first.X_WH + second.X_WH[1:], X_WO=first.X_WO + second.X_WO[1:],
        X_WH_commanded=first.X_WH_commanded + second.X_WH_commanded[1:],
        success=second.success, heights_m=second.heights_m,
        start_penetration_mm=second.start_penetration_mm or first.start_penetration_mm)


@dataclass
class Funnel:
    """One trial's funnel (see the module docstring); JSON-able.

    Attributes:
        success: every object rose at least the success height.
        heights_m: each object's final rise [m].
        in_hand_mm: phase -> each object's distance from its planned place in the palm [mm].
        in_hand_deg: phase -> each object's rotation from its planned pose in the palm [deg]
            (a fingertip can turn an object by tens of degrees and move it only millimetres).
        world_mm: phase -> each object's displacement from its start [mm].
        rise_m: phase -> each object's rise [m].
        lost: per object, the phase it was lost in ("" when it was lifted).
        palm_error_mm: the palm's largest and mean distance from its commanded position
            during the lift and hold [mm].
        palm_rise_m: the palm's rise from the squeeze's end to the episode's end [m].
        start_penetration_mm: per object, how deep the hand was inside it when the lifter
            started [mm] (``EpisodeRecord``'s).
    """

    success: bool
    heights_m: list[float]
    in_hand_mm: dict = field(default_factory=dict)
    in_hand_deg: dict = field(default_factory=dict)
    world_mm: dict = field(default_factory=dict)
    rise_m: dict = field(default_factory=dict)
    lost: list[str] = field(default_factory=list)
    palm_error_mm: dict = field(default_factory=dict)
    palm_rise_m: float = 0.0
    start_penetration_mm: list[float] = field(default_factory=list)


def PhaseFunnel(record: EpisodeRecord, pregrasp: PreGrasp, phases: PhaseTimes, *,
                executed: PreGrasp | None = None) -> Funnel:
    """The trial's funnel from its record (see the module docstring).

    Args:
        record: the sampled episode.
        pregrasp: the planned pre-grasp (the objects' planned places in the hand).
        phases: the phase boundaries.
        executed: the pre-grasp closed on after the approach when it differs from the plan
            (closed-loop acquisition re-plans it); the phases after the approach measure
            the objects against it.
    """
    def InHand(p: PreGrasp) -> list[RigidTransform]:
        return [p.X_WH.InvertAndCompose(o.X_WO) for o in p.scene.objects]

    X_HO_planned, X_HO_executed = InHand(pregrasp), InHand(executed or pregrasp)
    start = record.X_WO[0]
    funnel = Funnel(success=record.success, heights_m=record.heights_m,
                    start_penetration_mm=list(record.start_penetration_mm))
    ends = phases.Ends()
    index = {name: int(np.searchsorted(record.times_s, t - 1e-9)) for name, t in ends.items()}
    # A phase is present when it lasts: the floating hand has no approach and no settle.
    present = [p for i, p in enumerate(PHASES)
               if ends[p] > (ends[PHASES[i - 1]] if i else 0.0) + 1e-9]
    for name in present:
        k = min(index[name], len(record.times_s) - 1)
        X_WH = record.X_WH[k]
        X_HO_goal = X_HO_planned if name == "approach" else X_HO_executed
        X_HO_now = [X_WH.InvertAndCompose(X_WO) for X_WO in record.X_WO[k]]
        funnel.in_hand_mm[name] = [
            1000.0 * float(np.linalg.norm(X.translation() - X_HO.translation()))
            for X, X_HO in zip(X_HO_now, X_HO_goal)]
        funnel.in_hand_deg[name] = [
            float(np.degrees(X.rotation().InvertAndCompose(X_HO.rotation()).ToAngleAxis()
                             .angle())) for X, X_HO in zip(X_HO_now, X_HO_goal)]
        funnel.world_mm[name] = [
            1000.0 * float(np.linalg.norm(X_WO.translation() - X0.translation()))
            for X_WO, X0 in zip(record.X_WO[k], start)]
        funnel.rise_m[name] = [float(X_WO.translation()[2] - X0.translation()[2])
                               for X_WO, X0 in zip(record.X_WO[k], start)]
    for o, height in enumerate(record.heights_m):
        if height >= SUCCESS_HEIGHT:
            funnel.lost.append("")
            continue
        slipped = [p for p in present if funnel.in_hand_mm[p][o] > LOST_MM]
        funnel.lost.append(slipped[0] if slipped else "lift")
    lift = [k for k, t in enumerate(record.times_s) if t >= ends["squeeze"] - 1e-9]
    errors = [1000.0 * float(np.linalg.norm(record.X_WH[k].translation()
                                            - record.X_WH_commanded[k].translation()))
              for k in lift if record.X_WH_commanded[k] is not None]
    funnel.palm_error_mm = {"max": max(errors, default=0.0),
                            "mean": float(np.mean(errors)) if errors else 0.0}
    if lift:
        funnel.palm_rise_m = float(record.X_WH[-1].translation()[2]
                                   - record.X_WH[lift[0]].translation()[2])
    return funnel
