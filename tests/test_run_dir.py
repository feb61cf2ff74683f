"""mgdrake.run_dir: atomic writes, state.json and the append-only log of a run directory."""

import csv
import json

import pytest

from mgdrake.run_dir import (
    AtomicWrite,
    CsvLog,
    ReadCsvRows,
    ReadState,
    RunDirError,
    TempPattern,
    WriteState,
)


def test_atomic_write_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "file.txt"
    AtomicWrite(path, "old")
    AtomicWrite(path, b"new")
    assert path.read_text() == "new"
    assert path.stat().st_mode & 0o777 == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


def test_a_failed_write_keeps_the_old_file_and_removes_its_temporary(tmp_path):
    path = tmp_path / "file.txt"
    AtomicWrite(path, "old")
    with pytest.raises(TypeError):
        AtomicWrite(path, 3)  # not str or bytes: fails inside the write
    assert path.read_text() == "old"
    assert not list(tmp_path.glob(TempPattern("file.txt")))


def test_the_temporaries_pattern_matches_hidden_names_only(tmp_path):
    (tmp_path / ".a.npz.x1.tmp").write_text("")
    (tmp_path / "a.npz").write_text("")
    (tmp_path / ".keep.tmp").write_text("")
    assert [p.name for p in tmp_path.glob(TempPattern("*.npz"))] == [".a.npz.x1.tmp"]


def test_state_round_trips_and_a_corrupt_one_is_a_clear_error(tmp_path):
    assert ReadState(tmp_path) is None
    WriteState(tmp_path, {"iteration": 3, "groups": [{"lr": 0.1}]})
    assert ReadState(tmp_path) == {"iteration": 3, "groups": [{"lr": 0.1}]}
    assert json.loads((tmp_path / "state.json").read_text())["iteration"] == 3
    (tmp_path / "state.json").write_text("{not json")
    with pytest.raises(RunDirError, match="state.json is corrupt"):
        ReadState(tmp_path)
    (tmp_path / "state.json").write_text("[1]")
    with pytest.raises(RunDirError, match="not a JSON object"):
        ReadState(tmp_path)


def test_the_log_appends_and_keeps_an_older_header(tmp_path):
    path = tmp_path / "log.csv"
    log = CsvLog(path, ("iteration", "loss"))
    assert path.read_bytes() == b"iteration,loss\r\n"  # what csv.writer writes
    log.Append({"iteration": 1, "loss": 0.5, "extra": "dropped"})
    log.Append({"iteration": 2, "loss": None})
    assert ReadCsvRows(path) == [{"iteration": "1", "loss": "0.5"},
                                 {"iteration": "2", "loss": ""}]
    # A later version adds a column: the existing run keeps its header.
    resumed = CsvLog(path, ("iteration", "loss", "seconds"))
    assert resumed.fields == ("iteration", "loss")
    resumed.Append({"iteration": 3, "loss": 0.25, "seconds": 9})
    with path.open(newline="") as f:
        assert list(csv.reader(f)) == [["iteration", "loss"], ["1", "0.5"], ["2", ""],
                                       ["3", "0.25"]]
    assert ReadCsvRows(tmp_path / "missing.csv") == []


def test_on_resume_the_rows_after_the_resume_point_are_dropped(tmp_path):
    path = tmp_path / "log.csv"
    log = CsvLog(path, ("iteration", "value"))
    for i in range(3):
        log.Append({"iteration": i, "value": 10 * i})
    CsvLog(path, ("iteration", "value"), keep=lambda row: int(row["iteration"]) < 2)
    assert [r["iteration"] for r in ReadCsvRows(path)] == ["0", "1"]
    with pytest.raises(RunDirError, match="cannot read"):
        CsvLog(path, ("iteration", "value"), keep=lambda row: int(row["missing"]) < 2)
