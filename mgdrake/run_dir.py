"""The output directory of a long run: atomic writes, the resume point and the run's log.

Every resumable run (PPO and DAgger training, the diffusion trainer, the Grasp'Em dataset
store, the checkpoints and caches they write) writes its files the same way:

- ``AtomicWrite(path, data)``: the bytes go to a hidden temporary file beside ``path``
  (``.NAME.XXXXXXXX.tmp``, ``TempPattern(NAME)``), are fsynced and renamed over ``path``,
  and the directory entry is fsynced. A reader, or a run resumed after a crash (even
  ``kill -9``), sees the old file or the new one, never a part of one. Each writer has its
  own temporary, so several processes may write the same path.
- ``state.json`` (``ReadState`` / ``WriteState``): the resume point, a JSON object written
  last, once every file it names is complete.
- ``CsvLog``: ``log.csv``, one row per iteration, appended. A directory begun before a column
  was added keeps its header (the new column is left out of its rows), and on resume the
  rows logged after the resume point can be dropped, so none is duplicated.
"""

import contextlib
import csv
import io
import json
import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

from mgdrake.errors import MgdrakeError

STATE_NAME = "state.json"
LOG_NAME = "log.csv"
TEMP_SUFFIX = ".tmp"


class RunDirError(MgdrakeError, ValueError):
    """A run directory's ``state.json`` or ``log.csv`` is unreadable."""


def TempPattern(name: str) -> str:
    """The glob of ``AtomicWrite``'s temporaries for files named ``name`` (may hold ``*``).

    Only a writer that died leaves one behind; a caller that knows no writer is running
    (``mgdrake.dataset.store`` holds its lock) may delete them.
    """
    return f".{name}.*{TEMP_SUFFIX}"


def _FsyncDir(directory: Path) -> None:
    # The rename is durable only once the directory entry is on disk.
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def AtomicWrite(path: Path, data: str | bytes) -> None:
    """Writes ``data`` to ``path`` so that readers see the old file or the new one, never a part.

    Args:
        path: the file; its directory must exist.
        data: the contents (text is written as UTF-8).
    """
    path = Path(path)
    if isinstance(data, str):
        data = data.encode()
    fd, temp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TEMP_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as f:
            # mkstemp makes owner-only files; run directories and datasets are shared.
            os.fchmod(f.fileno(), 0o644)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(temp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temp)
        raise
    _FsyncDir(path.parent)


def ReadState(directory: Path) -> dict | None:
    """The ``state.json`` of a run directory, or None when there is none (a new run).

    Raises:
        RunDirError: it exists but is not a JSON object.
    """
    path = Path(directory) / STATE_NAME
    if not path.is_file():
        return None
    try:
        state = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise RunDirError(f"{path} is corrupt ({e})") from e
    if not isinstance(state, dict):
        raise RunDirError(f"{path} is corrupt (not a JSON object)")
    return state


def WriteState(directory: Path, state: dict) -> None:
    """Replaces the run directory's ``state.json`` atomically (write it last)."""
    AtomicWrite(Path(directory) / STATE_NAME, json.dumps(state, indent=1))


def ReadCsvRows(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV log (values as strings); none when the file does not exist."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _CsvText(fields: Iterable[str], rows: Iterable[Iterable]) -> str:
    text = io.StringIO()
    writer = csv.writer(text)
    writer.writerow(fields)
    writer.writerows(rows)
    return text.getvalue()


class CsvLog:
    """A run's ``log.csv``: one row per iteration, appended.

    Args:
        path: the file; a missing (or empty) one is created with ``fields`` as its header.
        fields: the columns of a new file. An existing file keeps its own header: a run
            begun before a column was added leaves that column out of its rows.
        keep: on resume, called with each existing row (a dict of strings); the rows it
            rejects (logged after the resume point, before a crash) are dropped and the
            file is rewritten atomically.

    Raises:
        RunDirError: ``keep`` fails on an existing row (the log is not this run's).
    """

    def __init__(self, path: Path, fields: Iterable[str], *,
                 keep: Callable[[dict[str, str]], bool] | None = None):
        self.path = Path(path)
        header = None
        if self.path.is_file():
            with self.path.open(newline="") as f:
                header = next(csv.reader(f), None)
        if header is None:
            self.fields = tuple(fields)
            AtomicWrite(self.path, _CsvText(self.fields, []))
            return
        self.fields = tuple(header)
        if keep is not None:
            rows = ReadCsvRows(self.path)
            try:
                kept = [row for row in rows if keep(row)]
            except (KeyError, TypeError, ValueError) as e:
                raise RunDirError(f"{self.path} has a row this run cannot read ({e}); "
                                  f"delete {self.path.parent} to start over") from e
            if len(kept) != len(rows):
                AtomicWrite(self.path, _CsvText(
                    self.fields, ([row.get(k, "") for k in self.fields] for row in kept)))

    def Append(self, row: dict) -> None:
        """Appends one row; keys outside the header are left out, missing ones are empty."""
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow([row.get(k, "") for k in self.fields])
