"""The summary picture of a pipeline run: the first camera's last frame and the objects' rise."""

from pathlib import Path

from mgdrake.pipeline.run import PipelineReport
from systems.success_monitor import SUCCESS_HEIGHT


def SaveRunFigure(path: Path, report: PipelineReport) -> None:
    """Writes a PNG: camera 0 at the end of the lift (if rendered) and the rise over time.

    Args:
        path: the PNG file.
        report: a finished run's report (``stage == "done"``).
    """
    import matplotlib  # deferred: plotting only when a picture is asked for
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    outcome = report.outcome
    panels = 2 if outcome.camera_image is not None else 1
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 4), squeeze=False)
    if outcome.camera_image is not None:
        axes[0, 0].imshow(outcome.camera_image)
        axes[0, 0].set_title("camera0 at the end of the lift")
        axes[0, 0].axis("off")
    ax = axes[0, -1]
    for o, name in enumerate(report.scene.InstanceNames()):
        ax.plot(outcome.times_s, 100 * outcome.heights_m[:, o], label=name)
    ax.axvline(outcome.reach_end_s, color="grey", ls="--", label="reach done")
    ax.axhline(100 * SUCCESS_HEIGHT, color="k", ls=":",
               label=f"success ({100 * SUCCESS_HEIGHT:.0f} cm)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rise above start [cm]")
    ax.set_title("success" if outcome.success else "not every object lifted")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
