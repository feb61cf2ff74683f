#!/usr/bin/env python3
"""Replays an exported joint trajectory open-loop in the simulated station.

    .venv/bin/python apps/plan_and_lift.py --trajectory run_trajectory.json
    .venv/bin/python apps/replay.py run_trajectory.json --report replay.json --html replay.html
    .venv/bin/python apps/replay.py run_trajectory.json --trials 5 --seed 0 --report replay.json

The file (``docs/TRAJECTORY_FORMAT.md``, written by ``apps/plan_and_lift.py --trajectory``)
carries its scene; the replay rebuilds it and plays the points with no controller
(``mgdrake.pipeline.replay``). ``--trials N`` adds N replays under the perturbation protocol
(object pose noise, friction and mass as in ``apps/evaluate.py``): what open-loop
execution does where the world is not as planned. ``--report`` holds the unperturbed
replay's success, object heights and palm tracking error, and each trial's.

Exit status: 0 when the unperturbed replay lifted every object, 1 when it dropped one, 2 on
a clear failure (a missing, truncated or malformed file).
"""

import argparse
import json
import sys
from pathlib import Path

from pydrake.all import Meshcat, MeshcatParams

from mgdrake.errors import MgdrakeError
from mgdrake.lifting.perturbation import PerturbationConfig
from mgdrake.lifting.perturbation_arguments import (
    AddPerturbationArguments,
    PerturbationFromArguments,
)
from mgdrake.pipeline.replay import LoadAndReplay
from mgdrake.provenance import RunProvenance, Stamped

EXIT_LIFTED, EXIT_DROPPED, EXIT_ERROR = 0, 1, 2


def _Parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trajectory", type=Path, help="the exported trajectory (JSON)")
    parser.add_argument("--trials", type=int, default=0,
                        help="perturbed replays after the unperturbed one")
    parser.add_argument("--seed", type=int, default=0, help="seed of the perturbations")
    AddPerturbationArguments(parser)
    parser.add_argument("--cameras", action="store_true",
                        help="render the station's cameras in the recording")
    parser.add_argument("--report", type=Path, help="JSON report")
    parser.add_argument("--html", type=Path, help="Meshcat recording of the unperturbed replay")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _Parser().parse_args(argv)
    meshcat = Meshcat(MeshcatParams(host="localhost")) if args.html else None
    try:
        if args.trials < 0:
            raise MgdrakeError(f"--trials must be >= 0, got {args.trials}")
        started = RunProvenance()
        report = LoadAndReplay(
            args.trajectory, trials=args.trials, seed=args.seed, cameras=args.cameras,
            perturbation=PerturbationFromArguments(args, PerturbationConfig()),
            meshcat=meshcat)
    except MgdrakeError as e:
        print(f"replay: error: {e}", file=sys.stderr)
        if args.report:
            args.report.write_text(json.dumps({"success": False, "error": str(e)}, indent=1))
        return EXIT_ERROR
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(Stamped(report.ToJson(), started=started), indent=1))
        print(f"wrote {args.report}")
    if args.html:
        args.html.parent.mkdir(parents=True, exist_ok=True)
        args.html.write_text(meshcat.StaticHtml())
        print(f"wrote {args.html}")
    first = report.unperturbed
    heights = ", ".join(f"{n} {100 * h:.1f} cm" for n, h in first.object_heights_m.items())
    print(f"{'SUCCESS' if first.success else 'FAILED'}: rise {heights}; palm tracking error "
          f"max {first.palm_tracking_error_mm['max']:.1f} mm")
    if report.trials:
        print(f"perturbed replays: {sum(t.success for t in report.trials)} of "
              f"{len(report.trials)} lift every object")
    return EXIT_LIFTED if first.success else EXIT_DROPPED


if __name__ == "__main__":
    sys.exit(main())
