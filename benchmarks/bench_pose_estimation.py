#!/usr/bin/env python3
"""Benchmark: ObjectPoseEstimator's accuracy and cost under the lifting perturbation protocol.

    .venv/bin/python benchmarks/bench_pose_estimation.py --trials 5 --random-scenes 12 --seed 0

Scenes are two-object ``SampleTabletopScene``s of training objects, with the three 160x120
``WithCameras`` cameras. Every trial moves each object as ``SamplePerturbation`` draws it
(``PerturbationConfig``: ``--position-noise-m`` in the table plane, ``--yaw-noise-deg`` about
the vertical; the protocol's default yaw noise is 0, which would leave rotation untested, so
5 deg is the default here) and asks the estimator for each object's pose, seeded by the
planned (unperturbed) pose. Conditions:

- ``hand``: the floating hand at a DFC pre-grasp of the scene, in view of the cameras: the
  Syn-Pl pre-grasps of ``benchmarks/data/synpl_unseen_pregrasps`` whose scene is exactly
  ``SampleTabletopScene(objects, seed=100000 + i)`` (the end-to-end evaluation's Syn-Pl
  placements; checked here), every pre-grasp of those scenes;
- ``no_hand``: the same scenes and perturbations with the hand 0.6 m up, out of every view;
- ``no_hand_random``: ``--random-scenes`` more scenes, ``SampleTabletopScene(pair,
  seed=k)`` for k = 0, 1, ..., of training pairs drawn with ``--seed``, hand out of view;
- ``hand_depth_noise``: the ``hand`` images again with Gaussian depth noise
  (``--depth-noise-mm`` standard deviation per pixel; the renders themselves are exact).

The objects are placed in the station context (no simulation), so the true pose is exact.
Errors: position of the object frame's origin (its centre of mass) [mm]; rotation [deg]
modulo the object's symmetry, found from its mesh (rotations about the frame's and the
inertia's axes that map the surface onto itself within 0.3 mm: the cube's 24 rotations,
the cylinder's axis and end-over-end flip, the bulb's, knob's and pear's axis), and the raw
rotation error beside it. Seconds per estimate: one evaluation of ``object_pose_estimates``
in a new context (rendering three depth and three label images, back-projecting, fitting
both objects), after the diagram's first render, whose start-up is reported apart.
Writes a JSON (``--out``) with the commit, a dirty flag, the machine and the command.
"""

import argparse
import datetime
import glob
import json
import sys
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from pydrake.all import AngleAxis, DiagramBuilder, RotationMatrix

from mgdrake.grasp.pregrasp import LoadPreGrasps, PreGrasp
from mgdrake.lifting.perturbation import (
    Perturbation,
    PerturbationConfig,
    PerturbScene,
    SamplePerturbation,
)
from mgdrake.objects import GetObjectSpec, ObjectNames, ObjectSpec
from mgdrake.provenance import RunProvenance
from mgdrake.scene import SampleTabletopScene, TabletopScene
from mgdrake.station import Scenario
from systems.lift_episode import EpisodeScenario
from systems.lifting_station import (
    LiftingStationPlant,
    LoadLiftingStationConfig,
    MakeLiftingStation,
)
from systems.object_pose_estimator import (
    AddObjectPoseEstimator,
    ObjectModel,
    ObjectNotEstimableWarning,
    ObjectPoseEstimatorConfig,
)

ROOT = Path(__file__).resolve().parents[1]
SYNPL_PREGRASPS = ROOT / "benchmarks" / "data" / "synpl_unseen_pregrasps"
SYNPL_SCENE_SEEDS = range(100000, 100010)  # end_to_end's SCENE_SEED_OFFSET + scene index
HAND_OUT_OF_VIEW = [0.0, 0.0, 0.6]  # the cameras see up to about 0.31 m above the table centre
SYMMETRY_TOLERANCE_M = 3e-4  # symmetric: < 0.05 mm; the nearest asymmetric turn: > 2 mm


@dataclass
class Symmetry:
    """The rotations that map an object's surface onto itself (object frame).

    Attributes:
        discrete: a finite group of rotation matrices (with the identity).
        axis: a continuous symmetry axis (every turn about it), or None.
    """

    discrete: list[np.ndarray]
    axis: np.ndarray | None

    def Describe(self) -> str:
        if self.axis is None:
            return "none" if len(self.discrete) == 1 else f"{len(self.discrete)} rotations"
        flips = len(self.discrete) > 1 and any(
            np.dot(S @ self.axis, self.axis) < 0 for S in self.discrete)
        axis = np.round(self.axis, 3).tolist()
        return f"about {axis}" + (" and end over end" if flips else "")


def FindSymmetry(spec: ObjectSpec) -> Symmetry:
    """The object's symmetries, found by testing turns about candidate axes on its mesh."""
    dense = ObjectModel.FromSpec(spec, num_points=20000, seed=1)
    probe = ObjectModel.FromSpec(spec, num_points=1000, seed=2).points

    def Invariant(axis: np.ndarray, degrees: float) -> bool:
        R = RotationMatrix(AngleAxis(np.radians(degrees), axis)).matrix()
        d = dense.SurfaceDistances(probe @ R.T, max_distance=0.01)
        return np.mean(d <= SYMMETRY_TOLERANCE_M) >= 0.95

    _, principal = np.linalg.eigh(spec.LoadMesh().moment_inertia)
    axes: list[np.ndarray] = []
    for a in [*np.eye(3), *principal.T]:
        if all(abs(a @ b) < 0.999 for b in axes):
            axes.append(a / np.linalg.norm(a))
    continuous = None
    generators = []
    for a in axes:
        if continuous is None and all(Invariant(a, d) for d in (10, 25, 45, 90, 137)):
            continuous = a
            continue
        for n in range(12, 1, -1):
            if Invariant(a, 360.0 / n):
                generators.append(RotationMatrix(AngleAxis(2 * np.pi / n, a)).matrix())
                break
    group = [np.eye(3)]
    while True:  # closure under products (finite: at most the 24 of a cube here)
        new = [g @ h for g in group for h in generators
               if all(np.abs(g @ h - k).max() > 1e-6 for k in group)]
        unique = []
        for m in new:
            if all(np.abs(m - k).max() > 1e-6 for k in unique):
                unique.append(m)
        if not unique or len(group) > 200:
            break
        group.extend(unique)
    return Symmetry(discrete=group, axis=continuous)


def RotationErrorDeg(R_true: np.ndarray, R_est: np.ndarray, symmetry: Symmetry | None) -> float:
    """The angle [deg] from R_true to the nearest pose indistinguishable from R_est.

    Poses R_true S, S a symmetry, look the same, so the error is min over S of the angle of
    S^T R_true^T R_est. About a continuous axis a the best turn has a closed form: the trace
    of Rot(a, t) M is A + B cos t + C sin t, at most A + sqrt(B^2 + C^2).
    """
    D = R_true.T @ R_est
    if symmetry is None:
        return float(np.degrees(np.arccos(np.clip((np.trace(D) - 1) / 2, -1, 1))))
    best = -1.0
    for S in symmetry.discrete:
        M = D @ S.T
        if symmetry.axis is None:
            trace = np.trace(M)
        else:
            a = symmetry.axis
            A = a @ M @ a
            skew = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
            trace = A + np.hypot(np.trace(M) - A, np.trace(skew @ M))
        best = max(best, trace)
    return float(np.degrees(np.arccos(np.clip((best - 1) / 2, -1, 1))))


def SynPlPregrasps() -> list[PreGrasp]:
    """The two-object Syn-Pl pre-grasps whose scene ``SampleTabletopScene`` reproduces from a
    stated seed (SYNPL_SCENE_SEEDS); the others came from later proposal rounds' seeds."""
    chosen = []
    for path in sorted(glob.glob(str(SYNPL_PREGRASPS / "*.yaml"))):
        pregrasps = LoadPreGrasps(path)
        scene = pregrasps[0].scene
        names = [o.name for o in scene.objects]
        for seed in SYNPL_SCENE_SEEDS:
            sampled = SampleTabletopScene(names, seed=seed)
            if all(np.allclose(a.translation, b.translation) and
                   np.allclose(a.quaternion_wxyz, b.quaternion_wxyz)
                   for a, b in zip(sampled.objects, scene.objects)):
                for p in pregrasps:
                    p.scene.seed = seed
                chosen.extend(pregrasps)
                break
    return chosen


def _Build(planned: TabletopScene, pregrasp: PreGrasp | None,
           estimator_config: ObjectPoseEstimatorConfig):
    """(diagram, plant, estimator, cameras): a station with the hand at the pre-grasp (or out
    of view), the planned scene, and an estimator seeded by the plan."""
    config = LoadLiftingStationConfig("WithCameras")
    n = len(planned.objects)
    config.station = (EpisodeScenario(pregrasp, Perturbation.Identity(n), hand="floating")
                      if pregrasp is not None else
                      Scenario(hand="floating", scene=planned, palm_translation=HAND_OUT_OF_VIEW))
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("lifting_station", MakeLiftingStation(config))
    estimator = AddObjectPoseEstimator(builder, lifting_station=station, config=config,
                                       scene=planned, estimator_config=estimator_config)
    diagram = builder.Build()
    return diagram, station, estimator, config.cameras


def _RunCase(case: dict, planned: TabletopScene, pregrasp: PreGrasp | None,
             perturbations: list[Perturbation], symmetries: dict[str, Symmetry], *,
             estimator_config: ObjectPoseEstimatorConfig, depth_noise_m: float,
             noise_seed: int) -> tuple[list[dict], dict]:
    """Estimates every trial of one scene; returns (records, timings)."""
    start = time.perf_counter()
    diagram, station, estimator, cameras = _Build(planned, pregrasp, estimator_config)
    build_s = time.perf_counter() - start
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ObjectNotEstimableWarning)
        estimator.GetOutputPort("object_poses").Eval(
            estimator.GetMyContextFromRoot(diagram.CreateDefaultContext()))
    first_s = time.perf_counter() - start
    plant = LiftingStationPlant(station)
    names = planned.InstanceNames()
    bodies = [plant.GetBodyByName(n) for n in names]
    seeds = [o.X_WO for o in planned.objects]
    rng = np.random.default_rng(noise_seed)
    records = []
    for trial, perturbation in enumerate(perturbations):
        actual = PerturbScene(planned, perturbation)
        context = diagram.CreateDefaultContext()
        plant_context = plant.GetMyMutableContextFromRoot(context)
        for body, obj in zip(bodies, actual.objects):
            plant.SetFreeBodyPose(plant_context, body, obj.X_WO)
        estimator_context = estimator.GetMyContextFromRoot(context)
        variants = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ObjectNotEstimableWarning)
            t = time.perf_counter()
            variants["clean"] = estimator.GetOutputPort("object_pose_estimates").Eval(
                estimator_context)
            estimate_s = time.perf_counter() - t
            station_context = station.GetMyContextFromRoot(context)
            images = [(np.asarray(station.GetOutputPort(f"{c.name}.depth_image")
                                  .Eval(station_context).data)[..., 0].copy(),
                       np.asarray(station.GetOutputPort(f"{c.name}.label_image")
                                  .Eval(station_context).data)[..., 0].copy())
                      for c in cameras]
            t = time.perf_counter()
            estimator.Estimate(images, seeds)
            fit_s = time.perf_counter() - t
            if depth_noise_m > 0 and pregrasp is not None:
                noisy = [(d + rng.normal(0.0, depth_noise_m, d.shape).astype(d.dtype), lab)
                         for d, lab in images]
                variants["depth_noise"] = estimator.Estimate(noisy, seeds)
        for variant, estimates in variants.items():
            for estimate, obj, seed_pose in zip(estimates, actual.objects, seeds):
                X_true = obj.X_WO
                symmetry = symmetries[GetObjectSpec(obj.name).name]
                records.append({
                    **case, "variant": variant, "trial": trial, "object": obj.name,
                    "estimable": estimate.estimable, "points": estimate.num_points,
                    "fitness": round(estimate.fitness, 4),
                    "position_mm": 1e3 * float(np.linalg.norm(
                        estimate.X_WO.translation() - X_true.translation())),
                    "rotation_deg": RotationErrorDeg(X_true.rotation().matrix(),
                                                     estimate.X_WO.rotation().matrix(),
                                                     symmetry),
                    "rotation_raw_deg": RotationErrorDeg(X_true.rotation().matrix(),
                                                         estimate.X_WO.rotation().matrix(),
                                                         None),
                    "seed_position_mm": 1e3 * float(np.linalg.norm(
                        seed_pose.translation() - X_true.translation())),
                    "seed_rotation_deg": RotationErrorDeg(X_true.rotation().matrix(),
                                                          seed_pose.rotation().matrix(),
                                                          symmetry),
                    "estimate_s": estimate_s, "fit_s": fit_s})
    return records, {"build_s": build_s, "first_estimate_s": first_s}


def _Quantiles(values: list[float]) -> dict:
    if not values:
        return {"median": None, "p95": None}
    return {"median": round(float(np.median(values)), 3),
            "p95": round(float(np.percentile(values, 95)), 3)}


def Summary(records: list[dict]) -> dict:
    """Error and time statistics of a set of object estimates (errors of estimable ones)."""
    fitted = [r for r in records if r["estimable"]]
    by_trial = {(r["scene"], r["pregrasp"], r["trial"]): r for r in records}
    return {
        "objects": len(records),
        "estimable": len(fitted),
        "position_mm": _Quantiles([r["position_mm"] for r in fitted]),
        "rotation_deg_mod_symmetry": _Quantiles([r["rotation_deg"] for r in fitted]),
        "rotation_deg_raw": _Quantiles([r["rotation_raw_deg"] for r in fitted]),
        "seed_position_mm": _Quantiles([r["seed_position_mm"] for r in records]),
        "seed_rotation_deg_mod_symmetry": _Quantiles([r["seed_rotation_deg"] for r in records]),
        "visible_points": _Quantiles([r["points"] for r in records]),
        "seconds_per_estimate": _Quantiles([r["estimate_s"] for r in by_trial.values()]),
        "fit_seconds_per_estimate": _Quantiles([r["fit_s"] for r in by_trial.values()]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5, help="perturbations per pre-grasp")
    parser.add_argument("--random-scenes", type=int, default=12,
                        help="extra no-hand scenes SampleTabletopScene(pair, seed=k)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the random pairs and of the perturbations")
    parser.add_argument("--position-noise-m", type=float, default=0.005)
    parser.add_argument("--yaw-noise-deg", type=float, default=5.0)
    parser.add_argument("--depth-noise-mm", type=float, default=1.0)
    parser.add_argument("--max-pregrasps", type=int, default=0, help="0: all of them")
    parser.add_argument("--correspondence-distances-mm", type=float, nargs="+", default=None,
                        help="ICP stages (default: ObjectPoseEstimatorConfig's)")
    parser.add_argument("--out", type=Path, default=None,
                        help="JSON file (default benchmarks/bench_pose_estimation_<date>.json)")
    args = parser.parse_args()
    started = time.perf_counter()
    provenance = RunProvenance()  # the machine's load at the start, the commit, the command
    today = datetime.date.today().isoformat()
    out = args.out or ROOT / "benchmarks" / f"bench_pose_estimation_{today}.json"
    protocol = PerturbationConfig(position_noise_m=args.position_noise_m,
                                  yaw_noise_deg=args.yaw_noise_deg)
    estimator_config = ObjectPoseEstimatorConfig()
    if args.correspondence_distances_mm:
        estimator_config.correspondence_distances_m = [
            d * 1e-3 for d in args.correspondence_distances_mm]
    train = ObjectNames(split="train")
    symmetries = {name: FindSymmetry(GetObjectSpec(name)) for name in train}

    pregrasps = [p for p in SynPlPregrasps() if len(p.scene.objects) == 2]
    if args.max_pregrasps:
        pregrasps = pregrasps[:args.max_pregrasps]
    rng = np.random.default_rng(args.seed)
    random_scenes = [SampleTabletopScene(list(rng.choice(train, 2, replace=False)), seed=k)
                     for k in range(args.random_scenes)]
    records, builds = [], []

    def Trials(index: int) -> list[Perturbation]:
        return [SamplePerturbation(protocol, 2, seed=args.seed * 1_000_000 + 1000 * index + t)
                for t in range(args.trials)]

    for i, pregrasp in enumerate(pregrasps):
        scene = pregrasp.scene
        for condition, hand in (("hand", pregrasp), ("no_hand", None)):
            case = {"condition": condition, "scene": f"{'+'.join(o.name for o in scene.objects)}"
                    f"@{scene.seed}", "pregrasp": i}
            rows, timing = _RunCase(case, scene, hand, Trials(i), symmetries,
                                    estimator_config=estimator_config,
                                    depth_noise_m=args.depth_noise_mm * 1e-3,
                                    noise_seed=args.seed * 1000 + i)
            for r in rows:
                if r["variant"] == "depth_noise":
                    r["condition"] = "hand_depth_noise"
            records.extend(rows)
            builds.append({**case, **timing})
        print(f"pre-grasp {i + 1}/{len(pregrasps)} {case['scene']}: "
              f"{time.perf_counter() - started:.0f} s", file=sys.stderr)
    for k, scene in enumerate(random_scenes):
        case = {"condition": "no_hand_random",
                "scene": f"{'+'.join(o.name for o in scene.objects)}@{scene.seed}",
                "pregrasp": -1}
        rows, timing = _RunCase(case, scene, None, Trials(10_000 + k), symmetries,
                                estimator_config=estimator_config, depth_noise_m=0.0,
                                noise_seed=0)
        records.extend(rows)
        builds.append({**case, **timing})
    print(f"random scenes: {time.perf_counter() - started:.0f} s", file=sys.stderr)

    conditions = ("hand", "no_hand", "no_hand_random", "hand_depth_noise")
    summary = {c: Summary([r for r in records if r["condition"] == c]) for c in conditions}
    hand_objects = sorted({r["object"] for r in records if r["condition"] == "hand"})
    per_object_hand = {name: Summary([r for r in records if r["condition"] == "hand"
                                      and r["object"] == name]) for name in hand_objects}
    goal = summary["hand"]
    report = {
        "benchmark": "bench_pose_estimation",
        "date": today,
        "provenance": provenance,
        "wall_s": round(time.perf_counter() - started, 1),
        "protocol": {"perturbation": asdict(protocol), "trials_per_pregrasp": args.trials,
                     "seed": args.seed, "depth_noise_mm": args.depth_noise_mm,
                     "cameras": "WithCameras: three 160x120 RGB-D cameras",
                     "hand_scenes": sorted({r["scene"] for r in records
                                            if r["condition"] == "hand"}),
                     "random_scenes": [f"{'+'.join(o.name for o in s.objects)}@{s.seed}"
                                       for s in random_scenes]},
        "estimator_config": asdict(estimator_config),
        "symmetries": {name: s.Describe() for name, s in symmetries.items()},
        "goal": {"position_mm_median_max": 2.0, "rotation_deg_median_max": 3.0,
                 "met_with_hand": bool(
                     goal["estimable"] and goal["position_mm"]["median"] <= 2.0
                     and goal["rotation_deg_mod_symmetry"]["median"] <= 3.0)},
        "summary": summary,
        "per_object_hand": per_object_hand,
        "diagram_timings": {"build_s": _Quantiles([b["build_s"] for b in builds]),
                            "first_estimate_s": _Quantiles([b["first_estimate_s"]
                                                            for b in builds])},
        # One row per object estimate (a table, to keep the file small).
        "record_fields": list(records[0]) if records else [],
        "records": [[round(v, 4) if isinstance(v, float) else v for v in r.values()]
                    for r in records],
    }
    text = json.dumps({k: v for k, v in report.items() if k != "records"}, indent=1)
    rows = ",\n".join("  " + json.dumps(row) for row in report["records"])
    out.write_text(text[:-2] + ',\n "records": [\n' + rows + "\n ]\n}\n")
    print(json.dumps({k: report[k] for k in ("goal", "summary", "symmetries", "wall_s")},
                     indent=1))
    print(f"wrote {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
