"""Objects that move on their own while the arm reaches: the table's scene without a hand.

The floating hand's protocol grasps the objects at once, where the trial puts them; the arm
reaches for 8-13 s first, and the objects wait on the table meanwhile. An object whose
resting pose holds at the registry's friction and mass (``mgdrake.objects.resting``) may
still roll off it at a trial's (the lifting protocol draws each object's friction and
mass): a bulb on its side rests in a neutral equilibrium about its axis, and the
simulation has no rolling resistance. ``RestingDrift`` simulates a trial's scene with the
arm held at its home pose, far from the objects, for as long as the reach took, and reports
how far each object moved; ``TransferRestingDrift`` does it for every trial of a transfer
benchmark run (``mgdrake.evaluation.transfer``) and keeps each trial's outcomes beside it,
so that the trials in which an object left its place before any hand came near can be told
apart (``benchmarks/bench_resting_drift.py``).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.all import Simulator

from mgdrake.evaluation.transfer import TrialPerturbations
from mgdrake.lifting.perturbation import ApplyPerturbation, Perturbation, PerturbScene
from mgdrake.pipeline.run import LoadPipelineScenario, MakePipelineScene, ScenarioForScene
from mgdrake.scene import TabletopScene
from mgdrake.station import FixDesiredStatesToDefaults, MakeStation, Scenario


@dataclass
class ObjectDrift:
    """How far each object (scene order) moved from where the trial put it.

    Attributes:
        drift_mm: the translation of each object's frame [mm] (about 0.4-0.7 mm is the
            point contact settling into the table).
        turn_deg: the rotation of each object [deg].
    """

    drift_mm: list[float]
    turn_deg: list[float]

    def Moved(self, *, max_drift_mm: float, max_turn_deg: float) -> bool:
        """Whether some object moved further or turned more than the bounds."""
        return (max(self.drift_mm) > max_drift_mm) or (max(self.turn_deg) > max_turn_deg)


def RestingDrift(scene: TabletopScene, perturbation: Perturbation | None, *,
                 duration_s: float) -> ObjectDrift:
    """Simulates the trial's scene (``perturbation`` applied: poses, friction and mass) in
    the arm station, the arm holding its default pose above the table, for ``duration_s``.

    Args:
        scene: the planned scene.
        perturbation: the trial's perturbation (None: the unperturbed trial).
        duration_s: how long the objects wait [s] (the reach's duration).

    Returns:
        Each object's drift over that time.
    """
    if duration_s <= 0:
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    placed = scene if perturbation is None else PerturbScene(scene, perturbation)
    station = MakeStation(Scenario(hand="arm", scene=placed))
    context = station.CreateDefaultContext()
    FixDesiredStatesToDefaults(station, context)
    plant = station.GetSubsystemByName("plant")
    bodies = [plant.GetBodyByName(name) for name in placed.InstanceNames()]
    if perturbation is not None:
        ApplyPerturbation(plant, station.GetSubsystemByName("scene_graph"), context, bodies,
                          perturbation)
    plant_context = plant.GetMyContextFromRoot(context)
    X_WO_start = [plant.EvalBodyPoseInWorld(plant_context, body) for body in bodies]
    Simulator(station, context).AdvanceTo(duration_s)
    X_WO_end = [plant.EvalBodyPoseInWorld(plant_context, body) for body in bodies]
    return ObjectDrift(
        drift_mm=[1000.0 * float(np.linalg.norm(b.translation() - a.translation()))
                  for a, b in zip(X_WO_start, X_WO_end)],
        turn_deg=[float(np.degrees(a.rotation().InvertAndCompose(b.rotation())
                                   .ToAngleAxis().angle()))
                  for a, b in zip(X_WO_start, X_WO_end)])


def TransferSceneDrift(task, record: dict) -> list[dict]:
    """Every trial of one transfer benchmark scene (``mgdrake.evaluation.transfer``'s task
    and its record): the objects' drift over the scene's reach, with the trial's outcome per
    hand (``"floating"`` and each arm variant the record holds). A scene that was not
    planned has no reach, and no rows."""
    if "reach_s" not in record:
        return []
    scenario = ScenarioForScene(LoadPipelineScenario(task.scenario_name,
                                                     text=task.scenario_text),
                                objects=task.objects, seed=task.scene_seed)
    scene = MakePipelineScene(scenario.scene, seed=scenario.seed)
    rows = []
    for k, (perturbation, trial) in enumerate(zip(TrialPerturbations(task, scenario),
                                                  record["trials"])):
        drift = RestingDrift(scene, perturbation, duration_s=record["reach_s"])
        rows.append({"trial": k, "perturbed": perturbation is not None,
                     "drift_mm": drift.drift_mm, "turn_deg": drift.turn_deg,
                     "success": {hand: bool(funnel["success"]) for hand, funnel in trial.items()
                                 if isinstance(funnel, dict) and "success" in funnel}})
    return rows
