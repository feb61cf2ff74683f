#!/usr/bin/env python3
"""Plans a multi-object grasp and lifts the objects with the UR10e-mounted Shadow Hand.

    .venv/bin/python apps/plan_and_lift.py                       # built-in two-object scene
    .venv/bin/python apps/plan_and_lift.py --objects duck,cube --seed 3 --html run.html \
        --report run.json --png run.png

Pipeline: a tabletop scene -> candidate pre-grasps (DFC synthesis, or the diffusion sampler)
-> the Drake pre-grasp program -> ranking by quality and a floating-hand trial lift -> the
UR10e's reach is planned to the best reachable ones (trajectory optimisation, jerk-limited
timing) and each is tried once in simulation, reach and lift, until one lifts every object
(``--arm-trials``) -> one simulation of the chosen reach and the lift (three RGB-D cameras,
lifting controller or learned policy). Exit status 0 when the pipeline ran
(whether or not the lift held every object), 2 when it could not (bad input, no feasible
pre-grasp, no reachable one).
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from mgdrake.pipeline.lift_controllers import PIPELINE_CONTROLLERS

DEFAULT_OBJECTS = "cube,cylinder"
DEFAULT_SEED = 0
AUTO_SIZE = 0.07  # m: a user mesh too large for the hand is rescaled to this
AUTO_RESCALE_MAX = 0.20  # m: ... unless it is larger than this (then --scale is required)
# m: the commanded palm rise. On the default scene the objects rose 11.1 / 10.0 cm for a
# 0.15 m command and 16.2 / 15.0 cm for 0.20 m: the arm's PD tracking falls short.
ARM_LIFT_HEIGHT = 0.20


def _Scene(args):
    from mgdrake.errors import ObjectTooLargeError
    from mgdrake.objects import GetObjectSpec, ObjectNames
    from mgdrake.scene import SampleTabletopScene
    if args.num_objects is not None:
        if not 1 <= args.num_objects <= 5:
            raise ValueError(f"--num-objects must be 1 to 5, got {args.num_objects}")
        rng = np.random.default_rng(args.seed)
        names = [str(n) for n in rng.choice(ObjectNames(split="train"), size=args.num_objects,
                                            replace=False)]
    else:
        names = [o for o in args.objects.split(",") if o]
    scales, sizes = [], []
    for name in names:
        scale, size = None, None
        if Path(name).suffix.lower() in (".obj", ".stl", ".ply"):
            scale = args.scale
            if scale is None:
                try:
                    GetObjectSpec(name)
                except ObjectTooLargeError as e:
                    extent = GetObjectSpec(name, max_extent=float("inf")).extent
                    if extent > AUTO_RESCALE_MAX:
                        raise ObjectTooLargeError(
                            f"{e}; at {extent * 100:.0f} cm it is too far from hand size to "
                            f"rescale silently: pass --scale (e.g. --scale "
                            f"{AUTO_SIZE / extent:.2f} for {AUTO_SIZE * 100:.0f} cm)") from e
                    size = AUTO_SIZE
                    print(f"warning: {e}; rescaling it to {AUTO_SIZE * 100:.0f} cm across "
                          f"(use --scale to choose)")
        scales.append(scale)
        sizes.append(size)
    return SampleTabletopScene(names, seed=args.seed, scales=scales, target_sizes=sizes)


def _SavePng(path: Path, outcome, names: list[str]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    panels = 2 if outcome.camera_image is not None else 1
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 4), squeeze=False)
    if outcome.camera_image is not None:
        axes[0, 0].imshow(outcome.camera_image)
        axes[0, 0].set_title("camera0 at the end of the lift")
        axes[0, 0].axis("off")
    ax = axes[0, -1]
    for o, name in enumerate(names):
        ax.plot(outcome.times_s, 100 * outcome.heights_m[:, o], label=name)
    ax.axvline(outcome.reach_end_s, color="grey", ls="--", label="reach done")
    ax.axhline(10, color="k", ls=":", label="success (10 cm)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rise above start [cm]")
    ax.set_title("success" if outcome.success else "not every object lifted")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(args) -> dict:
    """Runs the pipeline; returns the report (see the module docstring)."""
    from pydrake.all import Meshcat, MeshcatParams

    from mgdrake.grasp.pregrasp import LoadPreGrasps, SavePreGrasps
    from mgdrake.lifting.controller_config import LiftControllerConfig
    from mgdrake.pipeline.propose import ArmProposalConfig, ProposePreGrasps
    from mgdrake.pipeline.lift_controllers import ResolveLiftController
    from mgdrake.pipeline.reach import PlanFirstReachable
    from mgdrake.pipeline.select import (
        REPORTED_METRICS,
        ProposalClock,
        ProposeAndChoose,
        RoundSeed,
    )
    from mgdrake.pipeline.simulate import SimulateReachAndLift

    if args.pregrasps is not None:
        loaded = LoadPreGrasps(args.pregrasps)
        scene = loaded[0].scene
        loaded = [c for c in loaded if c.scene.to_yaml() == scene.to_yaml()]
        print(f"loaded {len(loaded)} pre-grasps of one scene from {args.pregrasps}")
        rounds = 1

        def Propose(round_: int) -> tuple[list, dict]:
            return loaded, {"sample": 0.0, "optimize": 0.0}
    else:
        scene = _Scene(args)
        print("scene: " + ", ".join(f"{n} at ({o.translation[0]:.3f}, {o.translation[1]:.3f})"
                                    for n, o in zip(scene.InstanceNames(), scene.objects)))
        config = ArmProposalConfig(
            len(scene.objects), sampler=args.sampler, optimize=not args.no_optimize,
            batch_size=args.batch_size, steps=args.steps, refine_steps=args.refine_steps,
            diffusion_checkpoint=str(args.diffusion_checkpoint or ""))
        rounds = args.rounds

        def Propose(round_: int) -> tuple[list, dict]:
            return ProposePreGrasps(scene, config=config, seed=RoundSeed(args.seed, round_))
    lifter = ResolveLiftController(args.controller, num_objects=len(scene.objects),
                                   cameras=not args.no_cameras,
                                   checkpoint=args.policy_checkpoint)
    controller = LiftControllerConfig(controller=lifter.controller,
                                      lift_height_m=args.lift_height)
    clock = ProposalClock(Propose)
    start = time.perf_counter()
    try:
        if args.arm_trials > 0:
            reach = ProposeAndChoose(clock, rounds=rounds, controller=controller,
                                     policy=lifter.policy, max_trials=args.arm_trials,
                                     seed=args.seed, robust_trials=args.robust_trials,
                                     finger_opening=args.finger_opening)
        else:
            reach = PlanFirstReachable(clock(0), seed=args.seed,
                                       finger_opening=args.finger_opening)
    finally:
        if args.save_pregrasps and clock.candidates:
            SavePreGrasps(args.save_pregrasps, clock.candidates)
            print(f"wrote {len(clock.candidates)} ranked pre-grasps to {args.save_pregrasps}")
    # Planning and arm trials: the selection's time less the proposals' own.
    timings = {"sample": clock.sample_s, "optimize": clock.optimize_s,
               "plan": time.perf_counter() - start - clock.wall_s, "simulate": 0.0}
    meshcat = Meshcat(MeshcatParams(host="localhost")) if args.html else None
    if meshcat is not None:
        meshcat.SetCameraPose(camera_in_world=[0.45, -0.6, 0.5], target_in_world=[0, 0, 0.1])
    print(f"simulating the reach ({reach.timed.duration:.2f} s) and the {lifter.name} lift")
    outcome = SimulateReachAndLift(reach, controller=controller, cameras=not args.no_cameras,
                                   meshcat=meshcat, policy=lifter.policy)
    timings["simulate"] = outcome.seconds
    names = scene.InstanceNames()
    report = {
        "success": outcome.success,
        "object_heights_m": dict(zip(names, outcome.object_heights_m)),
        "pregrasp": {k: reach.pregrasp.metrics[k] for k in REPORTED_METRICS
                     if k in reach.pregrasp.metrics},
        "reach": {"planned": True, "plan_time_s": reach.plan_time_s,
                  "attempts": reach.attempts, "duration_s": reach.timed.duration,
                  "max_object_displacement_mm": outcome.max_object_displacement_mm},
        "timings_s": timings,
        "seed": args.seed,
        "sampler": args.sampler if args.pregrasps is None else f"file:{args.pregrasps}",
        "controller": lifter.name,
        "policy_checkpoint": lifter.checkpoint,
        "objects": [o.name for o in scene.objects],
    }
    if args.html:
        args.html.parent.mkdir(parents=True, exist_ok=True)
        args.html.write_text(meshcat.StaticHtml())
        print(f"wrote {args.html}")
    if args.png:
        _SavePng(args.png, outcome, names)
        print(f"wrote {args.png}")
    heights = ", ".join(f"{n} {100 * h:.1f} cm" for n, h in zip(names, outcome.object_heights_m))
    print(f"{'SUCCESS' if outcome.success else 'FAILED'}: rise {heights}")
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default=DEFAULT_OBJECTS,
                        help=f"comma-separated registry names or mesh paths "
                             f"(default: {DEFAULT_OBJECTS})")
    parser.add_argument("--scale", type=float, default=None,
                        help="scale of the mesh-path objects (e.g. 0.001 for millimetres); "
                             "without it, a mesh too large for the hand is rescaled to "
                             f"{AUTO_SIZE * 100:.0f} cm with a warning")
    parser.add_argument("--num-objects", type=int, default=None,
                        help="instead of --objects: this many random training objects (1-5)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED,
                        help="seed of the placement, the sampler and the planner")
    parser.add_argument("--sampler", choices=["dfc", "diffusion", "diffusion+dfc"],
                        default="dfc",
                        help="pre-grasp proposals: DFC synthesis (no model needed), the "
                             "diffusion sampler, or DFC started from diffusion samples (both "
                             "need checkpoints/diffusion)")
    parser.add_argument("--diffusion-checkpoint", type=Path, default=None,
                        help="diffusion checkpoint directory (default: checkpoints/diffusion)")
    parser.add_argument("--controller", choices=PIPELINE_CONTROLLERS, default="model_based",
                        help="lifting controller: the model-based family, 'teacher' (the "
                             "state-based PPO policy) or 'policy' (the vision student); a "
                             "learned one without its checkpoint falls back to model_based "
                             "with a warning")
    parser.add_argument("--policy-checkpoint", type=Path, default=None,
                        help="the learned controller's checkpoint directory (default: "
                             "checkpoints/lift_policy/teacher_residual or .../student)")
    parser.add_argument("--arm-trials", type=int, default=3,
                        help="reachable candidates tried in simulation (reach and lift, "
                             "unperturbed) before the final run; the first that lifts every "
                             "object is executed (0: the first reachable, untried)")
    parser.add_argument("--rounds", type=int, default=2,
                        help="with arm trials: proposal batches drawn at most until a "
                             "candidate lifts every object in all its arm trials")
    parser.add_argument("--finger-opening", type=float, default=0.2,
                        help="how far open the fingers arrive at the end of the reach (0: "
                             "the pre-grasp's own, 1: the flat open hand); the lifting "
                             "controller closes them")
    parser.add_argument("--robust-trials", type=int, default=0,
                        help="with arm trials: perturbed trials (objects moved up to 5 mm, "
                             "friction, mass) of each candidate that lifts unperturbed; "
                             "candidates are ranked by the share that lift every object")
    parser.add_argument("--lift-height", type=float, default=ARM_LIFT_HEIGHT,
                        help="commanded palm rise [m]; the arm's PD tracking delivers about "
                             "4-5 cm less (measured), so the default 0.20 lifts the objects "
                             "about 15 cm")
    parser.add_argument("--pregrasps", type=Path, default=None,
                        help="skip sampling: use the pre-grasps of this YAML file, best first")
    parser.add_argument("--batch-size", type=int, default=64, help="DFC chains")
    parser.add_argument("--steps", type=int, default=None,
                        help="DFC Langevin steps (default: 600 for up to two objects, 1000 "
                             "for more)")
    parser.add_argument("--refine-steps", type=int, default=None,
                        help="DFC refinement steps (default: 150 for up to two objects, 200 "
                             "for more)")
    parser.add_argument("--no-optimize", action="store_true",
                        help="skip the Drake pre-grasp program")
    parser.add_argument("--no-cameras", action="store_true",
                        help="simulate without the RGB-D cameras (faster)")
    parser.add_argument("--html", type=Path, default=None, help="Meshcat recording (HTML)")
    parser.add_argument("--report", type=Path, default=None, help="JSON report")
    parser.add_argument("--png", type=Path, default=None, help="summary picture")
    parser.add_argument("--save-pregrasps", type=Path, default=None,
                        help="write the ranked candidate pre-grasps as YAML (replay them "
                             "with --pregrasps)")
    args = parser.parse_args(argv)
    if not 0.0 <= args.finger_opening <= 1.0:
        parser.error(f"--finger-opening must be in [0, 1], got {args.finger_opening}")
    if args.arm_trials < 0 or args.rounds < 1 or args.robust_trials < 0:
        parser.error(f"--arm-trials and --robust-trials must be >= 0 and --rounds >= 1, got "
                     f"{args.arm_trials}, {args.robust_trials} and {args.rounds}")

    from mgdrake.errors import MgdrakeError
    from mgdrake.torch_threads import UseTorchThreads
    try:
        UseTorchThreads()
        report = run(args)
    except (MgdrakeError, ValueError) as e:
        print(f"plan_and_lift: error: {e}", file=sys.stderr)
        if args.report:
            args.report.write_text(json.dumps({"success": False, "error": str(e),
                                               "seed": args.seed}, indent=1))
        return 2
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(report, indent=1))
        print(f"wrote {args.report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
