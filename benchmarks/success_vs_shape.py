#!/usr/bin/env python3
"""Plot: end-to-end success against object size and shape (convexity), per object and per pair.

    .venv/bin/python benchmarks/success_vs_shape.py DIR/end_to_end.json [...] \\
        --rows Syn-Geo-P,Gen-Geo-P --out benchmarks/success_vs_shape_DATE.png

Reads end-to-end reports (``apps/evaluate.py --end-to-end``) and, for every object of the
chosen rows, measures its shape as the pipeline saw it (``GetObjectSpec``'s mesh at its
registry scale): the largest extent of its bounding box [cm] and its convexity ratio (the
mesh's volume over its convex hull's: 1 for a convex object, small for a thin or hollow one).
Each scene's trials count for both its objects. The PNG has two panels, success against size
and against convexity, one dot per object (area ~ its trials) and, per third of the objects
sorted by the measure, the pooled rate; a JSON beside it (same stem) holds the per-object
figures and the report files' provenance.
"""

import argparse
import json
from pathlib import Path

import numpy as np

from mgdrake.objects import GetObjectSpec
from mgdrake.provenance import RunProvenance, Stamped
from mgdrake.run_dir import AtomicWrite


def ObjectShape(name: str) -> dict:
    """The largest extent [cm] and the convexity ratio of a registry object at its size."""
    mesh = GetObjectSpec(name).LoadMesh()
    return {"size_cm": float(100 * mesh.extents.max()),
            "convexity": float(mesh.volume / mesh.convex_hull.volume)}


def PerObject(reports: list[dict], rows: list[str]) -> dict[str, dict]:
    """{name: {"trials", "successes"}} over the rows' scenes (a scene counts for both objects)."""
    counts: dict[str, dict] = {}
    for report in reports:
        for scene in report["scenes"]:
            if scene["setting"] not in rows:
                continue
            # A failed pipeline has no trials: its trials count as lost (the report's rate).
            trials = report["config"]["trials"]
            successes = sum(t["success"] for t in scene["trials"])
            for name in set(scene["objects"]):
                entry = counts.setdefault(name, {"trials": 0, "successes": 0})
                entry["trials"] += trials
                entry["successes"] += successes
    return counts


def _Binned(x: np.ndarray, trials: np.ndarray, successes: np.ndarray, bins: int = 3):
    """Pooled rate per equal-count bin of x: (bin centres, rates)."""
    order = np.argsort(x)
    centres, rates = [], []
    for part in np.array_split(order, bins):
        if len(part):
            centres.append(float(np.median(x[part])))
            rates.append(float(successes[part].sum() / max(1, trials[part].sum())))
    return centres, rates


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", type=Path, nargs="+", help="end_to_end.json files")
    parser.add_argument("--rows", default="Syn-Geo-P,Gen-Geo-P",
                        help="comma-separated rows whose scenes count")
    parser.add_argument("--out", type=Path, required=True, help="the PNG (a JSON beside it)")
    args = parser.parse_args(argv)
    started = RunProvenance()
    rows = [r for r in args.rows.split(",") if r]
    reports = [json.loads(p.read_text()) for p in args.reports]
    counts = PerObject(reports, rows)
    if not counts:
        parser.error(f"no scene of the rows {rows} in {[str(p) for p in args.reports]}")
    objects = {name: {**ObjectShape(name), **c} for name, c in sorted(counts.items())}

    import matplotlib  # deferred: plotting only here
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    trials = np.array([o["trials"] for o in objects.values()], dtype=float)
    successes = np.array([o["successes"] for o in objects.values()], dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    for ax, key, label in ((axes[0], "size_cm", "largest extent [cm]"),
                           (axes[1], "convexity", "volume / convex hull volume")):
        x = np.array([o[key] for o in objects.values()])
        ax.scatter(x, 100 * successes / trials, s=8 * trials, alpha=0.4,
                   label="one object (area ~ trials)")
        centres, rates = _Binned(x, trials, successes)
        ax.plot(centres, [100 * r for r in rates], "o-", color="C3",
                label="pooled, per third of the objects")
        ax.set_xlabel(label)
        ax.set_ylim(-5, 105)
    axes[0].set_ylabel("end-to-end success [%]")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"{', '.join(rows)}: {len(objects)} objects (a scene's trials count for "
                 f"both its objects)", fontsize=9)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    plt.close(fig)
    AtomicWrite(args.out.with_suffix(".json"), json.dumps(Stamped({
        "rows": rows, "reports": [str(p) for p in args.reports],
        "report_provenance": [r.get("provenance", {}) for r in reports],
        "objects": objects}, started=started), indent=1))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
