"""apps/plan_and_lift.py end to end on fixture pre-grasps: report, picture, exit status."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "apps"))
import plan_and_lift  # noqa: E402

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"


def test_plan_and_lift_from_saved_pregrasps_writes_report_and_picture(tmp_path):
    report, png = tmp_path / "run.json", tmp_path / "run.png"
    code = plan_and_lift.main(["--pregrasps", str(FIXTURE), "--report", str(report),
                               "--png", str(png), "--seed", "0"])
    assert code == 0
    data = json.loads(report.read_text())
    assert set(data) >= {"success", "object_heights_m", "pregrasp", "reach", "timings_s", "seed"}
    assert data["reach"]["planned"] and data["reach"]["plan_time_s"] > 0
    assert set(data["timings_s"]) == {"sample", "optimize", "plan", "simulate"}
    heights = list(data["object_heights_m"].values())
    # Success is exactly "every object rose at least 10 cm", whatever the outcome.
    assert data["success"] == all(h >= 0.10 for h in heights)
    assert data["reach"]["max_object_displacement_mm"] < 10.0
    assert png.stat().st_size > 10_000


def test_plan_and_lift_rejects_unknown_objects_with_exit_status_2(tmp_path, capsys):
    report = tmp_path / "bad.json"
    code = plan_and_lift.main(["--objects", "duck,no_such_object", "--report", str(report)])
    assert code == 2
    assert "no_such_object" in capsys.readouterr().err
    assert json.loads(report.read_text())["success"] is False
