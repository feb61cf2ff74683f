#!/usr/bin/env python3
"""Benchmark: reach planning and execution over seeded fixture pre-grasps.

    .venv/bin/python benchmarks/bench_reach.py --num 20 --seed 0

Each trial samples a one- or two-object scene and a fixture pre-grasp above it (palm down
within 25 degrees, random yaw, palm 6-8 cm above the objects' top, fingers 20 % flexed),
plans home -> approach -> pre-grasp (IK + two KinematicTrajectoryOptimization legs), times
it with ruckig and executes it in the arm station. It prints JSON: planning success rate,
median planning time, arrival errors and object displacement at arrival.
"""

import argparse
import json
import platform
import time

import numpy as np
from pydrake.all import RigidTransform, RollPitchYaw, RotationMatrix

from mgdrake.hand.hand_model import HandModel
from mgdrake.objects import ObjectNames
from mgdrake.pipeline.reach import TimeReach
from mgdrake.planning.execute import ExecuteReach
from mgdrake.planning.ik import UnreachableError
from mgdrake.planning.planning_plant import MakePlanningPlant
from mgdrake.planning.reach import PlanReach
from mgdrake.robot import ARM_INSTANCE
from mgdrake.scene import SampleTabletopScene
from mgdrake.station import Scenario


def FixturePregrasp(scene, rng, hand: HandModel):
    """A reachable palm pose above the objects and a 20 % flexed hand."""
    top = max(o.Spec().LoadMesh().bounds[1, 2] + o.translation[2] for o in scene.objects)
    centre = np.mean([o.translation for o in scene.objects], axis=0)
    tilt = RotationMatrix(RollPitchYaw(*rng.uniform(-np.radians(25), np.radians(25), 2), 0.0))
    yaw = RotationMatrix.MakeZRotation(rng.uniform(-np.pi / 2, np.pi / 2))
    R = yaw @ tilt @ RotationMatrix(RollPitchYaw(np.radians([90, 0, 90])))
    X_WH = RigidTransform(R, [centre[0], centre[1], top + rng.uniform(0.06, 0.08)])
    # Centre the fingers' span over the objects rather than the palm origin.
    X_WH.set_translation(X_WH.translation() - R.matrix() @ np.array([0.0, 0.0, 0.05]))
    q = hand.ApplyCoupling(hand.ClampToLimits(0.2 * hand.upper[None]))[0].double().numpy()
    return X_WH, q


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    hand = HandModel()
    names = ObjectNames(split="train")
    trials = []
    for k in range(args.num):
        objects = list(rng.choice(names, size=int(rng.integers(1, 3))))
        scene = SampleTabletopScene(objects, seed=args.seed * 1000 + k)
        diagram, plant = MakePlanningPlant(scene)
        context = plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
        plant.SetPositions(context, plant.GetModelInstanceByName(ARM_INSTANCE),
                           Scenario().arm_positions)
        X_WH, q = FixturePregrasp(scene, rng, hand)
        trial = {"objects": objects}
        start = time.perf_counter()
        try:
            plan = PlanReach(plant, context, X_WH, q, seed=k)
        except UnreachableError as e:
            trial.update(planned=False, plan_time_s=time.perf_counter() - start, reason=str(e))
            trials.append(trial)
            continue
        timed = TimeReach(plant, plan)
        result = ExecuteReach(Scenario(hand="arm", scene=scene), plant, timed, X_WH)
        trial.update(planned=True, plan_time_s=plan.plan_time_s, duration_s=timed.duration,
                     palm_error_mm=1000 * result.palm_position_error_m,
                     palm_error_deg=result.palm_rotation_error_deg,
                     max_object_displacement_mm=1000 * max(result.object_displacement_m))
        trials.append(trial)
    planned = [t for t in trials if t["planned"]]

    def Median(key):
        return float(np.median([t[key] for t in planned])) if planned else None

    print(json.dumps({
        "machine": f"{platform.machine()}, 2-core CPU",
        "trials": len(trials), "planned": len(planned),
        "success_rate": len(planned) / len(trials),
        "plan_time_s_median": float(np.median([t["plan_time_s"] for t in trials])),
        "duration_s_median": Median("duration_s"),
        "palm_error_mm_median": Median("palm_error_mm"),
        "palm_error_mm_max": max((t["palm_error_mm"] for t in planned), default=None),
        "object_displacement_mm_median": Median("max_object_displacement_mm"),
        "object_displacement_mm_max": max((t["max_object_displacement_mm"] for t in planned),
                                          default=None),
        "failures": [t.get("reason") for t in trials if not t["planned"]],
        "per_trial": trials,
    }, indent=1))


if __name__ == "__main__":
    main()
