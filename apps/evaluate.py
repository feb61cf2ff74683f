#!/usr/bin/env python3
"""Evaluates the pipeline: ``--lift`` lifts pre-grasps, ``--pregrasp`` rates samplers, ``--end-to-end`` both.

    .venv/bin/python apps/evaluate.py --lift --controller model_based \\
        --pregrasps tests/data/pregrasps_small.yaml --trials 5 --out out/lift
    .venv/bin/python apps/evaluate.py --lift --controller direct,squeeze,model_based \\
        --pregrasps data/graspem --trials 5 --out out/lift --workers 2
    .venv/bin/python apps/evaluate.py --lift --controller model_based,teacher,policy \\
        --cameras --pregrasps FILE --out out/lift

    .venv/bin/python apps/evaluate.py --pregrasp --sampler diffusion --num-scenes 8 --seed 0 \\
        --out out/pregrasp

``--pregrasp`` samples pre-grasps on unseen placements of training pairs (Gen-Pl), held-out
pairs (Gen-Com) and out-of-domain objects (Gen-Geo) and writes ``DIR/pregrasp.json`` and
``DIR/pregrasp.md`` (Q1, PN, Div before and after the Drake program, seconds per 256; see
``mgdrake.evaluation.pregrasp``).

    .venv/bin/python apps/evaluate.py --end-to-end --rows Syn-Pl,Syn-Com,Syn-Geo \\
        --num-scenes 8 --trials 5 --seed 0 --out out/end_to_end --workers 2

``--end-to-end`` runs the arm pipeline of ``apps/plan_and_lift.py`` (propose, program, reach,
then the reach and the lift simulated ``--trials`` times under the perturbation protocol) on
``--num-scenes`` new placements per paper Table II row: ``Syn-`` rows sample with DFC,
``Gen-`` rows with the diffusion sampler (``--checkpoint``); ``-Pl`` are training pairs,
``-Com`` the held-out pairs, ``-Geo`` the out-of-domain objects, ``-Geo-P`` random pairs of
the procedural out-of-domain objects (``objects/ood_procedural``). A scene whose pipeline fails
counts as failed trials. Each scene's result goes to ``DIR/scenes/`` as it finishes, and the
same command again resumes from them. It writes ``DIR/end_to_end.json``, ``.md`` and ``.png`` (see
``mgdrake.evaluation.end_to_end``).

``--pregrasps`` takes a PreGrasp YAML file or a Grasp'Em dataset directory. Each pre-grasp
is lifted ``--trials`` times under the perturbation protocol (object pose noise, friction and
mass randomised; see ``mgdrake.lifting.perturbation``) by each controller named, on the
same perturbations. ``DIR/lift.json`` holds the first controller's summary at its top level
(``controller``, ``episodes``, ``success_rate``, ``mean_min_height_m``, ``seconds``) and every
controller under ``side_by_side``; ``DIR/lift.png`` is the bar chart.

``policy`` is the learned lifting policy (``LiftPolicySystem``) loaded from
``--policy-checkpoint DIR``, by default the vision student (``checkpoints/lift_policy/student``,
as in ``apps/plan_and_lift.py``), which needs ``--cameras`` (the station's three RGB-D cameras
and fused point cloud); ``teacher`` is the state-based teacher (``--teacher-checkpoint``,
default ``checkpoints/lift_policy/teacher_residual``). ``all`` means the three model-based
controllers. A clear failure (bad input, a checkpoint that cannot run) prints one
``evaluate: error: ...`` line and exits with status 2.

``--ray-address ADDR|local|auto`` runs every mode's independent tasks (the lift episodes,
the end-to-end scenes, the pre-grasp program's grasps) as Ray tasks instead of local
processes (see the README); the results come back to this process, which writes the
reports, and are the same as a local run's.
"""

import argparse
import contextlib
import json
import sys
from pathlib import Path

from mgdrake.dataset.sources import LoadPreGraspsFrom
from mgdrake.errors import MgdrakeError
from mgdrake.executor import Executor
from mgdrake.evaluation.end_to_end import (
    EndToEndConfig,
    EvaluateEndToEnd,
    WriteEndToEndReport,
)
from mgdrake.evaluation.lift import (
    Evaluate,
    EvaluationConfig,
    EvaluationError,
    WriteReport,
)
from mgdrake.evaluation.pregrasp import AddPregraspArguments, RunPregraspEvaluation
from mgdrake.lifting.controller_config import (
    CONTROLLERS,
    POLICY,
    TEACHER,
    LiftControllerConfig,
)
from mgdrake.lifting.perturbation import PerturbationConfig
from mgdrake.lifting.perturbation_arguments import (
    AddPerturbationArguments,
    PerturbationFromArguments,
)
from mgdrake.make_executor import AddRayAddressArgument, MakeExecutor
from mgdrake.pipeline.run import LoadPipelineScenario
from mgdrake.torch_threads import UseTorchThreads
from mgdrake.typed_yaml import ReadConfigFile


def _AddLiftArguments(parser: argparse.ArgumentParser) -> None:
    lift = parser.add_argument_group("lift evaluation (--lift)")
    lift.add_argument("--controller", default=None,
                      help=f"one or more of {', '.join((*CONTROLLERS, TEACHER, POLICY))} "
                           f"(comma-separated), or all (the first three); teacher runs "
                           f"--teacher-checkpoint, policy --policy-checkpoint (default: "
                           f"model_based; --end-to-end: the scenario's)")
    lift.add_argument("--teacher-checkpoint", default=EvaluationConfig.teacher_checkpoint,
                      help="the teacher controller's checkpoint directory (--lift)")
    lift.add_argument("--policy-checkpoint", default=None,
                      help="the policy controller's checkpoint directory (config.yaml + "
                           f"policy.safetensors; default: the vision student "
                           f"{EvaluationConfig.policy_checkpoint}, which needs --cameras; "
                           "--end-to-end: that of the learned --controller, teacher or policy)")
    lift.add_argument("--cameras", action="store_true",
                      help="render the station's cameras (needed by the student policy)")
    lift.add_argument("--pregrasps", type=Path, help="PreGrasp YAML file or Grasp'Em dataset dir")
    lift.add_argument("--trials", type=int, default=5, help="perturbed trials per pre-grasp")
    lift.add_argument("--limit", type=int, default=None, help="use only the first N pre-grasps")
    lift.add_argument("--hand", choices=("floating", "arm"), default="floating")
    lift.add_argument("--controller-config", type=Path,
                      help="LiftControllerConfig YAML (the controller field is overridden)")
    AddPerturbationArguments(lift)


def RunLift(args: argparse.Namespace, executor: Executor | None = None) -> dict:
    """The --lift mode: evaluates the pre-grasps and writes DIR/lift.json and DIR/lift.png."""
    if args.pregrasps is None:
        raise EvaluationError("--lift needs --pregrasps FILE_OR_DIR")
    named = args.controller or LiftControllerConfig().controller
    controllers = (list(CONTROLLERS) if named == "all"
                   else [c for c in named.split(",") if c])
    controller = (LiftControllerConfig.from_yaml(ReadConfigFile(args.controller_config))
                  if args.controller_config else LiftControllerConfig())
    config = EvaluationConfig(
        controllers=controllers, trials=args.trials, seed=args.seed, hand=args.hand,
        workers=args.workers, controller=controller, cameras=args.cameras,
        policy_checkpoint=args.policy_checkpoint or EvaluationConfig.policy_checkpoint,
        teacher_checkpoint=args.teacher_checkpoint,
        perturbation=PerturbationFromArguments(args, PerturbationConfig()))
    pregrasps = LoadPreGraspsFrom(args.pregrasps, limit=args.limit)
    report = Evaluate(pregrasps, config, executor=executor)
    path = WriteReport(args.out, report)
    print(f"wrote {path}", file=sys.stderr)
    return {s["controller"]: {k: v for k, v in s.items() if k != "controller"}
            for s in report["side_by_side"]}


def RunEndToEnd(args: argparse.Namespace, executor: Executor | None = None) -> dict:
    """The --end-to-end mode: writes DIR/end_to_end.json, .md and .png; returns the summaries."""
    pipeline = LoadPipelineScenario(args.scenario_name, text=args.scenario_text)
    shorthands = [
        (args.controller, pipeline.lift, "controller"),
        (args.policy_checkpoint, pipeline.lift, "policy_checkpoint"),
        (True if args.cameras else None, pipeline.lift, "cameras"),
        (None if args.checkpoint is None else str(args.checkpoint), pipeline.proposal,
         "diffusion_checkpoint"),
        (args.arm_trials, pipeline.selection, "arm_trials"),
        (args.rounds, pipeline.selection, "rounds"),
        (args.finger_opening, pipeline.selection, "finger_opening"),
        (args.robust_trials, pipeline.selection, "robust_trials"),
    ]
    for value, owner, name in shorthands:
        if value is not None:
            setattr(owner, name, value)
    pipeline.perturbation = PerturbationFromArguments(args, pipeline.perturbation)
    config = EndToEndConfig(
        settings=[r for r in args.rows.split(",") if r], num_scenes=args.num_scenes,
        first_scene=args.first_scene, num_objects=args.num_objects, trials=args.trials,
        seed=args.seed, workers=args.workers,
        pipeline=pipeline, pregrasp_cache=str(args.pregrasp_cache or "")).Validate()
    # Each scene's result is kept as it finishes: the same command again resumes.
    report = EvaluateEndToEnd(config, progress=lambda line: print(line, file=sys.stderr),
                              executor=executor, records_dir=args.out / "scenes")
    path = WriteEndToEndReport(args.out, report)
    print(f"wrote {path}", file=sys.stderr)
    return report["settings"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--lift", action="store_true", help="lift pre-grasps with controllers")
    mode.add_argument("--pregrasp", action="store_true",
                      help="pre-grasp quality (Q1, PN, Div, time) on Gen-Pl, Gen-Com, Gen-Geo, "
                           "before and after the Drake program")
    mode.add_argument("--end-to-end", action="store_true",
                      help="the arm pipeline (propose, reach, lift) on new scenes per Table II "
                           "row")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2,
                        help="parallel worker processes (with --ray-address local: its CPUs)")
    AddRayAddressArgument(parser, what="the episodes (--lift), scenes (--end-to-end) or the "
                                       "program's grasps (--pregrasp)")
    _AddLiftArguments(parser)
    AddPregraspArguments(parser)
    end_to_end = parser.add_argument_group(
        "end-to-end evaluation (--end-to-end; also --num-scenes, --trials, --controller "
        "(model_based, squeeze, direct, teacher, policy), --policy-checkpoint, --cameras, "
        "--checkpoint and the perturbation ranges)")
    end_to_end.add_argument(
        "--rows", default="Syn-Pl,Syn-Com,Syn-Geo",
        help="comma-separated Table II rows: Syn-Pl, Syn-Com, Syn-Geo (DFC), Gen-Pl, Gen-Com, "
             "Gen-Geo (diffusion); Syn-Geo-P, Gen-Geo-P: random pairs of the procedural "
             "out-of-domain objects (objects/ood_procedural)")
    end_to_end.add_argument(
        "--scenario_name", default="EndToEnd",
        help="the pipeline scenario run on every scene (mgdrake/pipeline/scenarios.yaml)")
    end_to_end.add_argument(
        "--scenario_text", default="",
        help="YAML overrides of that scenario, e.g. '{selection: {arm_trials: 0}}'")
    end_to_end.add_argument(
        "--first-scene", type=int, default=EndToEndConfig.first_scene,
        help="index of the first scene of each row (scene i is the same whatever the range)")
    end_to_end.add_argument("--arm-trials", type=int, default=None,
                            help="shorthand for the scenario's selection.arm_trials")
    end_to_end.add_argument("--rounds", type=int, default=None,
                            help="shorthand for the scenario's selection.rounds")
    end_to_end.add_argument("--finger-opening", type=float, default=None,
                            help="shorthand for the scenario's selection.finger_opening")
    end_to_end.add_argument(
        "--num-objects", type=int, default=EndToEndConfig.num_objects,
        help="objects per scene (1-5; other than 2 only for the Syn-Pl and Gen-Pl rows)")
    end_to_end.add_argument("--robust-trials", type=int, default=None,
                            help="shorthand for the scenario's selection.robust_trials")
    end_to_end.add_argument(
        "--pregrasp-cache", type=Path, default=None,
        help="save each scene's proposals here and reuse them in later runs (compare "
             "controllers on the same pre-grasps)")
    args = parser.parse_args(argv)
    try:
        UseTorchThreads()
        # Without --ray-address every mode keeps its own local pool (None here).
        with (MakeExecutor(workers=args.workers, ray_address=args.ray_address,
                           initializer=UseTorchThreads) if args.ray_address
              else contextlib.nullcontext()) as executor:
            if args.lift:
                summary = RunLift(args, executor)
            elif args.end_to_end:
                summary = RunEndToEnd(args, executor)
            else:
                summary = RunPregraspEvaluation(args, executor=executor)
    except MgdrakeError as e:
        print(f"evaluate: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
