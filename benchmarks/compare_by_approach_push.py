#!/usr/bin/env python3
"""Lifts of two transfer runs' executions, by how far the arm's reach moved an object.

    .venv/bin/python benchmarks/compare_by_approach_push.py \\
        --arm benchmarks/data/transfer_eval_v11 \\
        --other benchmarks/data/transfer_eval_v12_floating_arrival --other-hand floating_arrival

Both runs must be of the same scenes, trials and perturbations (``benchmarks/bench_transfer.py``
with the same ``--num-scenes``, ``--trials``, ``--seed`` and proposals). Each trial is put in a
bin by the largest world displacement of an object at the end of the arm's approach and
settle (``world_mm`` of its funnel: the reach's pushes, and objects that rolled meanwhile),
and each bin counts the trials that the arm and the other execution lifted.
"""

import argparse
import json
import sys
from pathlib import Path

BINS_MM = (0.0, 1.0, 2.0, 4.0, 8.0, float("inf"))


def ApproachDisplacementMm(funnel: dict) -> float:
    """The largest object displacement at the end of the arm's settle (or approach) [mm]."""
    world = funnel["world_mm"]
    return max(world["settle"] if "settle" in world else world["approach"])


def Compare(arm_dir: Path, other_dir: Path, *, other_hand: str, arm_hand: str = "arm"
            ) -> dict:
    """{condition: [{"from_mm", "to_mm", "trials", arm_hand, other_hand}]} over the scenes
    both runs hold, protocol and unperturbed trials apart."""
    rows = {"unperturbed": [], "protocol": []}
    for path in sorted((arm_dir / "scenes").glob("*.json")):
        other_path = other_dir / "scenes" / path.name
        arm = json.loads(path.read_text())
        if not other_path.is_file() or not arm["trials"]:
            continue
        other = json.loads(other_path.read_text())
        if len(other["trials"]) != len(arm["trials"]):
            raise ValueError(f"{path.name}: {len(arm['trials'])} trials against "
                             f"{len(other['trials'])}: not the same protocol")
        for a, o in zip(arm["trials"], other["trials"]):
            rows["protocol" if a["perturbed"] else "unperturbed"].append(
                (ApproachDisplacementMm(a[arm_hand]), a[arm_hand]["success"],
                 o[other_hand]["success"]))
    return {condition: [
        {"from_mm": lo, "to_mm": hi, "trials": sum(lo <= d < hi for d, _, _ in trials),
         arm_hand: sum(s for d, s, _ in trials if lo <= d < hi),
         other_hand: sum(s for d, _, s in trials if lo <= d < hi)}
        for lo, hi in zip(BINS_MM[:-1], BINS_MM[1:])] for condition, trials in rows.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arm", type=Path, required=True, help="a run with an arm variant")
    parser.add_argument("--arm-hand", default="arm",
                        help="the arm execution of --arm whose approach bins the trials")
    parser.add_argument("--other", type=Path, required=True)
    parser.add_argument("--other-hand", default="floating",
                        help="the execution of --other to compare (floating or a variant)")
    args = parser.parse_args(argv)
    table = Compare(args.arm, args.other, other_hand=args.other_hand, arm_hand=args.arm_hand)
    for condition, bins in table.items():
        print(condition)
        for b in bins:
            print(f"  [{b['from_mm']:g}, {b['to_mm']:g}) mm: {b['trials']} trials, "
                  f"{args.arm_hand} {b[args.arm_hand]}, {args.other_hand} {b[args.other_hand]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
