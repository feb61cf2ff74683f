"""``benchmarks/check_procedural_meshes.py``: each app run's outcome, and the archive check."""

import pytest

from conftest import LoadBenchmark
from mgdrake.objects.pybullet_archive import ArchiveError, CheckedArchive

check = LoadBenchmark("check_procedural_meshes")


def test_outcomes_follow_the_apps_exit_status_and_report():
    Outcome = check.Outcome
    assert Outcome(0, {"stage": "done"}, "") == "lifted"
    assert Outcome(1, {"stage": "done"}, "") == "dropped"
    assert Outcome(2, {"stage": "scene"}, "plan_and_lift: error: too small") == "refused"
    assert Outcome(2, {"stage": "scenario"}, "") == "refused"
    assert Outcome(2, {"stage": "propose"}, "") == "no_pregrasp"
    assert Outcome(2, {"stage": "reach"}, "") == "no_reach"
    assert Outcome(None, None, "") == "timeout"
    # A Python traceback, a run without a report, or another exit status is a crash.
    assert Outcome(1, None, "Traceback (most recent call last):\n ...") == "crash"
    assert Outcome(0, None, "") == "crash"
    assert Outcome(-6, {"stage": "done"}, "") == "crash"


def test_summary_counts_every_outcome():
    records = [{"mesh": "000", "outcome": "refused", "error": "not watertight",
                "stderr_tail": "", "seconds": 1.0},
               {"mesh": "001", "outcome": "crash", "error": "", "stderr_tail": "boom",
                "seconds": 2.0}]
    summary = check.Summarise(records)
    assert summary["counts"]["refused"] == 1 and summary["counts"]["crash"] == 1
    assert sum(summary["counts"].values()) == summary["meshes"] == 2
    assert summary["refused"] == {"000": "not watertight"}
    assert summary["crashes"] == {"001": "boom"} and summary["seconds_total"] == 3.0


def test_an_archive_that_is_not_the_checked_one_is_refused(tmp_path):
    with pytest.raises(ArchiveError, match="no such file"):
        CheckedArchive(tmp_path / "missing.tar.gz")
    other = tmp_path / "pybullet-3.2.7.tar.gz"
    other.write_bytes(b"not the archive")
    with pytest.raises(ArchiveError, match="sha256"):
        CheckedArchive(other)
