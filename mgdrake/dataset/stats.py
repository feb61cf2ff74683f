"""Grasp'Em dataset statistics: per-combination counts, metric summaries and a plot.

``PlotDatasetStatistics`` backs ``python -m mgdrake.dataset stats DIR --png FILE``.
"""

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mgdrake.dataset.store import (
    NUM_FINGER_JOINTS,
    DatasetError,
    ReadDataset,
    ReadManifest,
)
from mgdrake.errors import MgdrakeError


def _Summary(x: np.ndarray) -> dict[str, float | int | None]:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"count": 0, "mean": None, "std": None, "min": None, "median": None, "max": None}
    return {"count": int(x.size), "mean": float(x.mean()), "std": float(x.std()),
            "min": float(x.min()), "median": float(np.median(x)), "max": float(x.max())}


def _CombinationLabel(names: Sequence[str]) -> str:
    return "+".join(Path(n).stem if ("/" in n or "." in n) else n for n in names)


def _FingerJointNames() -> list[str]:
    try:
        # deferred: torch only for the labels, so `verify` (cli.py) stays quick to start
        from mgdrake.hand.hand_model import HandModel
        names = list(HandModel().finger_joints)
    except (MgdrakeError, OSError):
        names = []
    # Labels only: fall back to positions rather than fail a statistics run.
    return names if len(names) == NUM_FINGER_JOINTS else [f"q{i}" for i in
                                                           range(NUM_FINGER_JOINTS)]


def PlotDatasetStatistics(out_dir: Path, png_path: Path, *,
                          joint_names: Sequence[str] | None = None, bins: int = 30) -> dict:
    """Histograms of a dataset: joints, metrics, total energy, records per combination.

    Args:
        out_dir: the dataset directory.
        png_path: the PNG to write (parent directories are created).
        joint_names: 22 labels for the joint histograms; None reads them from the HandModel.
        bins: histogram bins.

    Returns:
        ``{"tasks", "records", "combinations": {label: records}, "joints": {name: summary},
        "metrics": {name: summary}, "energies": {"total": summary}}``, a summary being
        count/mean/std/min/median/max of the finite values (None when there are none).
    """
    # deferred: matplotlib only when a plot is drawn
    import matplotlib
    matplotlib.use("Agg")  # headless: workers and CI have no display
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    manifest = ReadManifest(out_dir)
    batches = ReadDataset(out_dir)
    joint_names = list(joint_names) if joint_names is not None else _FingerJointNames()
    if len(joint_names) != NUM_FINGER_JOINTS:
        raise DatasetError(f"joint_names needs {NUM_FINGER_JOINTS} names, got {len(joint_names)}")
    q = np.concatenate([b.q for b in batches]) if batches else np.zeros((0, NUM_FINGER_JOINTS))
    metric_names = sorted({k for b in batches for k in b.metrics})

    def Column(group: str, name: str) -> np.ndarray:
        parts = [getattr(b, group).get(name, np.full(len(b), np.nan)) for b in batches]
        return np.concatenate(parts) if parts else np.zeros(0)

    metrics = {k: Column("metrics", k) for k in metric_names}
    total = Column("energies", "total")
    per_combination: dict[str, int] = {}
    for b in batches:
        label = _CombinationLabel(b.object_names)
        per_combination[label] = per_combination.get(label, 0) + len(b)

    cols = 6
    joint_rows = math.ceil(NUM_FINGER_JOINTS / cols)
    extra = len(metric_names) + 1  # metrics and the total energy; the bar chart gets a row
    extra_rows = math.ceil(extra / cols)
    rows = joint_rows + extra_rows + 1
    fig = plt.figure(figsize=(3.0 * cols, 2.4 * rows))
    grid = fig.add_gridspec(rows, cols)
    for j, name in enumerate(joint_names):
        ax = fig.add_subplot(grid[j // cols, j % cols])
        ax.hist(q[:, j], bins=bins, histtype="stepfilled", color="tab:blue")
        ax.set_title(f"{name} [rad]", fontsize=8)
        ax.tick_params(labelsize=6)
        ax.locator_params(nbins=4)
    panels = [(f"metric {k}", metrics[k]) for k in metric_names] + [("energy total", total)]
    for p, (title, values) in enumerate(panels):
        ax = fig.add_subplot(grid[joint_rows + p // cols, p % cols])
        ax.hist(values[np.isfinite(values)], bins=bins, histtype="stepfilled",
                color="tab:orange")
        ax.set_title(title, fontsize=8)
        ax.tick_params(labelsize=6)
        ax.locator_params(nbins=4)
    ax = fig.add_subplot(grid[rows - 1, :])
    labels = list(per_combination)
    ax.bar(range(len(labels)), [per_combination[k] for k in labels], color="tab:green")
    ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=7)
    ax.set_title("records per combination", fontsize=8)
    records = int(sum(per_combination.values()))
    fig.suptitle(f"{out_dir.name}: {records} records, {len(manifest['shards'])} tasks")
    # Fixed spacing instead of tight_layout, which draws the whole figure an extra time.
    fig.subplots_adjust(left=0.04, right=0.99, bottom=0.08, top=0.94, hspace=0.7, wspace=0.3)
    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path, dpi=80)
    plt.close(fig)
    return {
        "tasks": len(manifest["shards"]), "records": records, "combinations": per_combination,
        "joints": {n: _Summary(q[:, j]) for j, n in enumerate(joint_names)},
        "metrics": {k: _Summary(v) for k, v in metrics.items()},
        "energies": {"total": _Summary(total)},
    }


