"""``benchmarks/success_vs_shape.py``: per-object success and shape from end-to-end reports."""

import json

import pytest

from conftest import LoadBenchmark

success_vs_shape = LoadBenchmark("success_vs_shape")


def test_a_scene_counts_for_both_objects_and_a_failed_pipeline_loses_its_trials():
    report = {"config": {"trials": 5}, "scenes": [
        {"setting": "Syn-Geo-P", "objects": ["cube", "cylinder"],
         "trials": [{"success": True}] * 3 + [{"success": False}] * 2},
        {"setting": "Syn-Geo-P", "objects": ["cube", "duck"], "trials": [], "stage": "propose"},
        {"setting": "Syn-Pl", "objects": ["cube", "knob"], "trials": [{"success": True}] * 5},
    ]}
    counts = success_vs_shape.PerObject([report], ["Syn-Geo-P"])
    assert counts == {"cube": {"trials": 10, "successes": 3},
                      "cylinder": {"trials": 5, "successes": 3},
                      "duck": {"trials": 5, "successes": 0}}


def test_shape_measures_a_convex_cube_and_a_non_convex_duck():
    cube, duck = (success_vs_shape.ObjectShape(n) for n in ("cube", "duck"))
    assert cube["convexity"] == pytest.approx(1.0, abs=1e-3)
    assert 0.3 < duck["convexity"] < 0.98
    assert 3.0 < cube["size_cm"] < 10.0


def test_the_plot_and_its_json_are_written(tmp_path):
    report = tmp_path / "end_to_end.json"
    report.write_text(json.dumps({"config": {"trials": 2}, "provenance": {"commit": "c"},
                                  "scenes": [{"setting": "Syn-Geo-P",
                                              "objects": ["cube", "cylinder"],
                                              "trials": [{"success": True}] * 2}]}))
    out = tmp_path / "plot.png"
    assert success_vs_shape.main([str(report), "--out", str(out)]) == 0
    written = json.loads(out.with_suffix(".json").read_text())
    assert out.stat().st_size > 0 and set(written["objects"]) == {"cube", "cylinder"}
    assert written["report_provenance"] == [{"commit": "c"}]
