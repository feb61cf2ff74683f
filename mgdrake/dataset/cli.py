"""``python -m mgdrake.dataset {stats DIR [--png OUT.png] | verify DIR}``: inspect a dataset.

Kept apart from ``store`` because the statistics plot (``stats``) reads the store: the store
cannot import it back without a cycle.
"""

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from mgdrake.dataset.stats import PlotDatasetStatistics
from mgdrake.dataset.store import VerifyDataset
from mgdrake.errors import MgdrakeError


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mgdrake.dataset {stats DIR [--png OUT.png] | verify DIR}``.

    Args:
        argv: the arguments (default: ``sys.argv[1:]``).

    Returns:
        The exit status: 0, or 1 on a DatasetError (printed without a traceback).
    """
    parser = argparse.ArgumentParser(prog="python -m mgdrake.dataset",
                                     description="Inspect a Grasp'Em dataset directory.")
    sub = parser.add_subparsers(dest="command", required=True)
    stats = sub.add_parser("stats", help="plot histograms and print summary numbers as JSON")
    stats.add_argument("dir", type=Path)
    stats.add_argument("--png", type=Path, default=None,
                       help="output PNG (default: DIR/statistics.png)")
    verify = sub.add_parser("verify", help="check every shard against the manifest")
    verify.add_argument("dir", type=Path)
    args = parser.parse_args(argv)
    try:
        if args.command == "stats":
            png = args.png or args.dir / "statistics.png"
            summary = PlotDatasetStatistics(args.dir, png)
            print(json.dumps(summary, indent=1))
            print(f"wrote {png}", file=sys.stderr)
        else:
            print(json.dumps(VerifyDataset(args.dir)))
    except MgdrakeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0
