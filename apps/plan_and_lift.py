#!/usr/bin/env python3
"""Plans a multi-object grasp and lifts the objects with the UR10e-mounted Shadow Hand.

    .venv/bin/python apps/plan_and_lift.py                       # the Default scenario
    .venv/bin/python apps/plan_and_lift.py --objects duck,cube --seed 3 --html run.html \
        --report run.json --png run.png --trajectory run_trajectory.json
    .venv/bin/python apps/plan_and_lift.py --scenario_name ThreeObjects \
        --scenario_text '{selection: {arm_trials: 0}}'

The run is ``mgdrake.pipeline.run.RunPipeline`` over a ``PipelineScenario``: a named
scenario of ``mgdrake/pipeline/scenarios.yaml`` (or ``--scenario_file``), YAML overrides
from ``--scenario_text``, then the flags below, which are shorthands for common fields.
Pipeline: a tabletop scene -> candidate pre-grasps (DFC synthesis, or the diffusion sampler)
-> the Drake pre-grasp program -> ranking by quality and a floating-hand trial lift -> the
UR10e's reach is planned to the best reachable ones and each is tried once in simulation,
reach and lift, until one lifts every object (``--arm-trials``) -> one simulation of the
chosen reach and the lift (three RGB-D cameras, lifting controller or learned policy).

``--trajectory FILE`` exports the executed run as timed joint trajectories for the real
robots' drivers (``mgdrake.pipeline.export``, ``docs/TRAJECTORY_FORMAT.md``);
``apps/replay.py FILE`` plays it back open-loop in simulation.

Exit status: 0 when every object was lifted, 1 when the pipeline ran but the lift dropped
an object, 2 when it could not run (bad input, no feasible pre-grasp, no reachable one) or
its trajectory could not be exported (a joint past its limit).
"""

import argparse
import json
import sys
import time
from pathlib import Path

from pydrake.all import Meshcat, MeshcatParams

from mgdrake.errors import MgdrakeError
from mgdrake.grasp.pregrasp import SavePreGrasps
from mgdrake.pipeline.figure import SaveRunFigure
from mgdrake.pipeline.lift_controllers import PIPELINE_CONTROLLERS
from mgdrake.pipeline.propose import SAMPLERS
from mgdrake.pipeline.run import SCENARIOS_FILE, LoadPipelineScenario, RunPipeline
from mgdrake.provenance import RunProvenance, Stamped
from mgdrake.torch_threads import UseTorchThreads

EXIT_LIFTED, EXIT_DROPPED, EXIT_ERROR = 0, 1, 2


def _Parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario_file", type=Path, default=SCENARIOS_FILE,
                        help="pipeline scenarios YAML (default: the package's)")
    parser.add_argument("--scenario_name", default="Default", help="scenario in that file")
    parser.add_argument("--scenario_text", default="",
                        help="YAML overrides, e.g. '{selection: {arm_trials: 0}}'")
    shorthand = parser.add_argument_group("shorthands for scenario fields")
    shorthand.add_argument("--objects", help="scene.objects: comma-separated registry names "
                                             "or mesh paths")
    shorthand.add_argument("--num-objects", type=int,
                           help="scene.num_objects: this many random training objects")
    shorthand.add_argument("--scale", type=float,
                           help="scene.scale of the mesh-path objects (e.g. 0.001 for mm)")
    shorthand.add_argument("--seed", type=int, help="seed of placement, samplers and planner")
    shorthand.add_argument("--sampler", choices=SAMPLERS, help="proposal.sampler")
    shorthand.add_argument("--diffusion-checkpoint", help="proposal.diffusion_checkpoint")
    shorthand.add_argument("--pregrasps", help="proposal.pregrasps: a saved pre-grasp YAML "
                                               "(skips sampling)")
    shorthand.add_argument("--arm-trials", type=int, help="selection.arm_trials")
    shorthand.add_argument("--rounds", type=int, help="selection.rounds")
    shorthand.add_argument("--controller", choices=PIPELINE_CONTROLLERS,
                           help="lift.controller")
    shorthand.add_argument("--policy-checkpoint", help="lift.policy_checkpoint")
    shorthand.add_argument("--no-cameras", action="store_true",
                           help="lift.cameras: false and lift.object_poses: privileged "
                                "(faster; the controller reads the simulation's poses)")
    outputs = parser.add_argument_group("outputs")
    outputs.add_argument("--html", type=Path, help="Meshcat recording (HTML)")
    outputs.add_argument("--report", type=Path, help="JSON report")
    outputs.add_argument("--png", type=Path, help="summary picture")
    outputs.add_argument("--trajectory", type=Path,
                         help="write the executed run as timed joint trajectories: FILE "
                              "(JSON, docs/TRAJECTORY_FORMAT.md) and FILE with .csv; play "
                              "it back with apps/replay.py FILE")
    outputs.add_argument("--save-pregrasps", type=Path,
                         help="write the ranked candidates as YAML (replay with --pregrasps)")
    return parser


def _Scenario(args: argparse.Namespace):
    scenario = LoadPipelineScenario(args.scenario_name, filename=args.scenario_file,
                                    text=args.scenario_text)
    shorthands = [
        (args.objects, scenario.scene, "objects",
         lambda v: [o for o in v.split(",") if o]),
        (args.num_objects, scenario.scene, "num_objects", None),
        (args.scale, scenario.scene, "scale", None),
        (args.seed, scenario, "seed", None),
        (args.sampler, scenario.proposal, "sampler", None),
        (args.diffusion_checkpoint, scenario.proposal, "diffusion_checkpoint", None),
        (args.pregrasps, scenario.proposal, "pregrasps", None),
        (args.arm_trials, scenario.selection, "arm_trials", None),
        (args.rounds, scenario.selection, "rounds", None),
        (args.controller, scenario.lift, "controller", None),
        (args.policy_checkpoint, scenario.lift, "policy_checkpoint", None),
        (False if args.no_cameras else None, scenario.lift, "cameras", None),
        ("privileged" if args.no_cameras else None, scenario.lift, "object_poses", None),
    ]
    for value, owner, name, convert in shorthands:
        if value is not None:
            setattr(owner, name, convert(value) if convert else value)
    return scenario.Validate()


def main(argv: list[str] | None = None) -> int:
    args = _Parser().parse_args(argv)
    UseTorchThreads()
    meshcat = None
    try:
        scenario = _Scenario(args)
        if args.html:
            meshcat = Meshcat(MeshcatParams(host="localhost"))
            meshcat.SetCameraPose(camera_in_world=[0.45, -0.6, 0.5],
                                  target_in_world=[0, 0, 0.1])
    except (MgdrakeError, ValueError) as e:
        print(f"plan_and_lift: error: {e}", file=sys.stderr)
        if args.report:
            args.report.write_text(json.dumps({"success": False, "stage": "scenario",
                                               "error": str(e)}, indent=1))
        return EXIT_ERROR
    started = RunProvenance()
    report = RunPipeline(scenario, meshcat=meshcat, export_trajectory=bool(args.trajectory))
    if report.trajectory is not None:
        start = time.perf_counter()
        report.trajectory_info["files"] = [str(p) for p in report.trajectory.Save(
            args.trajectory)]
        report.trajectory_info["write_s"] = time.perf_counter() - start
        print(f"wrote {' and '.join(report.trajectory_info['files'])}")
    if args.save_pregrasps and report.candidates:
        SavePreGrasps(args.save_pregrasps, report.candidates)
        print(f"wrote {len(report.candidates)} ranked pre-grasps to {args.save_pregrasps}")
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(Stamped(report.ToJson(), started=started,
                                                  checkpoints=[report.policy_checkpoint,
                                                               report.diffusion_checkpoint]),
                                          indent=1))
        print(f"wrote {args.report}")
    if report.stage != "done":
        print(f"plan_and_lift: error: {report.error}", file=sys.stderr)
        return EXIT_ERROR
    if "error" in report.trajectory_info:
        print(f"plan_and_lift: error: {report.trajectory_info['error']}", file=sys.stderr)
        return EXIT_ERROR
    if args.html:
        args.html.parent.mkdir(parents=True, exist_ok=True)
        args.html.write_text(meshcat.StaticHtml())
        print(f"wrote {args.html}")
    if args.png:
        SaveRunFigure(args.png, report)
        print(f"wrote {args.png}")
    heights = ", ".join(f"{n} {100 * h:.1f} cm" for n, h in zip(
        report.scene.InstanceNames(), report.trials[0].object_heights_m))
    print(f"{'SUCCESS' if report.success else 'FAILED'}: rise {heights}")
    return EXIT_LIFTED if report.success else EXIT_DROPPED


if __name__ == "__main__":
    sys.exit(main())
