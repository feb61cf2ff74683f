"""How far the rest of a planned reach would come into objects that have moved since planning.

Looking first (``mgdrake.pipeline.acquire``) sees the objects at the reach's approach pose,
before the hand comes near them. The rest of the reach was planned for where the objects
were: it keeps clear of them on the way in and ends with the fingers at or just off their
contacts. An object moved a few millimetres may now lie in a finger's way, and a finger that
meets an object while the palm still moves pushes it (``benchmarks/RESULTS.md``: 12 of the 16
evaluation trials that the arm lost against the floating hand were pushed 8 mm or more on
the way in). Or the object moved aside, and the planned reach is as good as it was.

``TailIntrusion`` tells the two apart: it plays the rest of the reach in a planning plant with
the objects where they are now, and in one with them where they were planned, and returns
how much deeper than planned any hand link comes into any object. Looking first corrects the
pre-grasp only where that is more than ``AcquisitionConfig.correct_above_m``; elsewhere it
keeps the plan (a correction that re-plans a grasp that was fine lost as many trials as it
won, ``benchmarks/RESULTS.md``). ``ObjectTailIntrusions`` says which objects would be met, so
that a correction can move the grasp for those alone
(``AcquisitionConfig.correct_objects``).
"""

import numpy as np
from pydrake.all import RigidTransform

from mgdrake.planning.planning_plant import MakePlanningPlant
from mgdrake.scene import SceneObject, TabletopScene

TAIL_SAMPLES = 60  # samples of the rest of the reach, evenly in time


def MovedScene(scene: TabletopScene, X_WO: list[RigidTransform]) -> TabletopScene:
    """The scene with its objects at the poses ``X_WO`` (scene order)."""
    return TabletopScene(objects=[
        SceneObject.FromPose(o.name, X, scale=o.scale, target_size=o.target_size)
        for o, X in zip(scene.objects, X_WO)], seed=scene.seed)


def Penetrations(scene: TabletopScene, q_samples: list[np.ndarray]) -> list[dict]:
    """Per sample, {(body, body): penetration depth [m]} of every penetrating pair of the
    planning plant for ``scene`` at those positions (the hand's own pairs are filtered)."""
    diagram, plant = MakePlanningPlant(scene)
    context = plant.GetMyMutableContextFromRoot(diagram.CreateDefaultContext())
    depths = []
    for q in q_samples:
        plant.SetPositions(context, q)
        query = plant.get_geometry_query_input_port().Eval(context)
        inspector = query.inspector()
        sample = {}
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(0.0):
            key = tuple(sorted(plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name()
                               for g in (pair.id_A, pair.id_B)))
            sample[key] = max(sample.get(key, 0.0), -pair.distance)
        depths.append(sample)
    return depths


def _ExtraDepths(reach, X_WO: list[RigidTransform], *, from_s: float, samples: int
                 ) -> tuple[np.ndarray, list[dict]]:
    """(sample times, per sample {(body, body): how much deeper that pair is with the objects
    at ``X_WO`` than where the reach was planned [m]}, for the pairs penetrating at X_WO)."""
    times = np.linspace(from_s, reach.timed.duration, samples)
    q_samples = [np.asarray(reach.timed.Position(t), dtype=float) for t in times]
    scene = reach.pregrasp.scene
    planned = Penetrations(scene, q_samples)
    moved = Penetrations(MovedScene(scene, X_WO), q_samples)
    return times, [{pair: depth - p.get(pair, 0.0) for pair, depth in m.items()}
                   for m, p in zip(moved, planned)]


def TailIntrusions(reach, X_WO: list[RigidTransform], *, from_s: float,
                   samples: int = TAIL_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """(times, intrusion at each): how much deeper than the plan's the rest of the reach
    from ``from_s`` comes into objects now at ``X_WO``, sampled evenly in time.

    A sample's intrusion is the largest, over pairs of bodies (a hand or arm link and an
    object, or an object and the table), of the pair's penetration with the objects at
    ``X_WO`` less its penetration with the objects where the reach was planned: a finger
    planned to touch its object at the end adds nothing unless it now comes in deeper.

    Args:
        reach: the planned reach (``mgdrake.pipeline.reach.Reach``).
        X_WO: the objects' poses now (scene order).
        from_s: where the rest of the reach starts, on its clock [s].
        samples: how many times to check, from ``from_s`` to the reach's end.

    Returns:
        The sample times [s] and intrusions [m] (zero where nothing comes in deeper).
    """
    times, extra = _ExtraDepths(reach, X_WO, from_s=from_s, samples=samples)
    return times, np.array([max([0.0] + list(sample.values())) for sample in extra])


def TailIntrusion(reach, X_WO: list[RigidTransform], *, from_s: float,
                  samples: int = TAIL_SAMPLES) -> float:
    """The deepest of ``TailIntrusions`` over the rest of the reach [m]."""
    return float(TailIntrusions(reach, X_WO, from_s=from_s, samples=samples)[1].max())


def ObjectTailIntrusions(reach, X_WO: list[RigidTransform], *, from_s: float,
                         samples: int = TAIL_SAMPLES) -> np.ndarray:
    """Per object (scene order), the deepest of ``TailIntrusions``' terms over the pairs
    that hold that object [m]: which objects the rest of the reach would meet. Their
    largest is ``TailIntrusion``, since moving the objects changes no other pair."""
    _, extra = _ExtraDepths(reach, X_WO, from_s=from_s, samples=samples)
    # An object's planning body is named by its model instance (``MakePlanningPlant``).
    names = reach.pregrasp.scene.InstanceNames()
    return np.array([max([0.0] + [d for sample in extra for pair, d in sample.items()
                                  if name in pair]) for name in names])
