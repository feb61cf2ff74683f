"""Provenance of a benchmark or evaluation file: code version, machine, date, inputs.

Every raw JSON behind a figure records where it came from (``RunProvenance``): the commit and
whether the tree was dirty, the machine (CPU model, cores, load at the start), the date, the
command line, and the sha256 of each checkpoint it used. ``Stamped`` adds it to a report as
its ``provenance`` entry (the evaluations' files, the apps' ``--report``), from a stamp taken
when the run began.
"""

import datetime
import hashlib
import os
import platform
import subprocess
import sys
from pathlib import Path

import mgdrake


def _Git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=mgdrake.REPO_ROOT, capture_output=True,
                              text=True, timeout=30, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def _CpuModel() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def FileSha256(path: Path) -> str:
    """The sha256 of a file, or of every file in a directory (sorted by name)."""
    path, digest = Path(path), hashlib.sha256()
    for f in sorted(path.rglob("*")) if path.is_dir() else [path]:
        if f.is_file():
            digest.update(f.relative_to(path).as_posix().encode() if path.is_dir() else b"")
            digest.update(f.read_bytes())
    return digest.hexdigest()


def RunProvenance(*, checkpoints: list[Path] = ()) -> dict:
    """What a raw result file records about its run (see the module docstring).

    Args:
        checkpoints: the checkpoint files or directories the run used.
    """
    return {
        "commit": _Git("rev-parse", "HEAD"),
        "dirty": bool(_Git("status", "--porcelain", "--untracked-files=no")),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "machine": {"cpu": _CpuModel(), "cores": os.cpu_count(),
                    "load_at_start": list(os.getloadavg())},
        "checkpoints": {str(p): FileSha256(p) for p in checkpoints},
    }


def Stamped(report: dict, *, started: dict | None = None,
            checkpoints: list[Path | str | None] = ()) -> dict:
    """The report with its ``provenance`` entry added, for writing.

    Args:
        report: a result file's content.
        started: ``RunProvenance()`` taken when the run began (its commit and load at the
            start); None: taken now.
        checkpoints: the checkpoints the run used; None and paths that do not exist (a
            controller that was not run, a default never trained) are left out.
    """
    provenance = dict(started) if started is not None else RunProvenance()
    provenance["checkpoints"] = {str(p): FileSha256(Path(p)) for p in checkpoints
                                 if p and Path(p).exists()}
    return {**report, "provenance": provenance}
