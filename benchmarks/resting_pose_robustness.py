#!/usr/bin/env python3
"""Do the objects' resting poses hold at the lifting protocol's friction and mass extremes?

    .venv/bin/python benchmarks/resting_pose_robustness.py [--objects bulb,cube] \\
        --report benchmarks/resting_pose_robustness_DATE.json

``mgdrake.objects.resting`` keeps the resting poses that an object holds for
``HOLD_TIME_S`` alone on the table at its registry friction and mass. The lifting protocol
draws each trial's friction and mass (``PerturbationConfig``'s ranges), and the objects wait
on the table while the arm reaches; this checks every kept pose again at the four corners
of those ranges (``RestingPoseRobustness``), and reports per object how many poses hold at
all of them.
"""

import argparse
import json
import sys
from pathlib import Path

from mgdrake.lifting.perturbation import PerturbationConfig
from mgdrake.objects.registry import GetObjectSpec, ObjectNames
from mgdrake.objects.resting import RestingPoseRobustness
from mgdrake.provenance import RunProvenance


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default="",
                        help="comma-separated registry names (default: the training "
                             "split's, whose pairs the transfer benchmark draws)")
    parser.add_argument("--report", type=Path, required=True)
    args = parser.parse_args(argv)
    provenance = RunProvenance()
    protocol = PerturbationConfig()
    frictions, mass_scales = protocol.friction_range, protocol.mass_scale_range
    names = [n for n in args.objects.split(",") if n] or ObjectNames(split="train")
    objects = {}
    for name in names:
        holds = RestingPoseRobustness(GetObjectSpec(name), frictions=frictions,
                                      mass_scales=mass_scales)
        objects[name] = {"poses": len(holds), "hold_everywhere": sum(map(all, holds)),
                         "holds": holds}
        print(f"{name}: {objects[name]['hold_everywhere']} of {len(holds)} kept poses hold "
              f"at every corner", file=sys.stderr)
    report = {"provenance": provenance,
              "protocol": {"frictions": frictions, "mass_scales": mass_scales,
                           "columns": [[mu, m] for mu in frictions for m in mass_scales]},
              "objects": objects}
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
