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
    fig, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 4.2), squeeze=False)
    if outcome.camera_image is not None:
        axes[0, 0].imshow(outcome.camera_image)
        axes[0, 0].set_title("the cell at the end of the lift")
        axes[0, 0].axis("off")
    ax = axes[0, -1]
    # The approach is long and uneventful for the objects: show its last second only.
    left = max(0.0, outcome.phase_ends_s["approach"] - 1.0)
    # The phases as bands, and where each dropped object was lost.
    begin = 0.0
    for k, (phase, end) in enumerate(outcome.phase_ends_s.items()):
        if end > begin:
            ax.axvspan(begin, end, color="0.92" if k % 2 else "0.97", zorder=0)
            ax.text(max(begin, left), 1.01, phase, transform=ax.get_xaxis_transform(),
                    ha="left", va="bottom", fontsize=7, rotation=30)
            begin = end
    for o, name in enumerate(report.scene.InstanceNames()):
        lost = outcome.funnel.lost[o]
        line, = ax.plot(outcome.times_s, 100 * outcome.heights_m[:, o],
                        label=name + (f" (lost in the {lost})" if lost else ""))
        if lost:
            ax.axvline(outcome.phase_ends_s[lost], color=line.get_color(), ls=":")
    ax.axhline(100 * SUCCESS_HEIGHT, color="k", ls=":",
               label=f"success ({100 * SUCCESS_HEIGHT:.0f} cm)")
    ax.set_xlim(left, outcome.times_s[-1])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rise above start [cm]")
    ax.set_title("success" if outcome.success else "not every object lifted", pad=28)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
