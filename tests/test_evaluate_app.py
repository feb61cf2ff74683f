"""apps/evaluate.py --pregrasp: the Table II pre-grasp rows from the command line."""

import json
from pathlib import Path

from conftest import LoadApp

evaluate = LoadApp("evaluate")

DEMO = Path(__file__).resolve().parents[1] / "checkpoints" / "diffusion" / "demo-proxy"


def test_pregrasp_mode_writes_the_settings_table(tmp_path):
    code = evaluate.main(["--pregrasp", "--sampler", "diffusion", "--checkpoint", str(DEMO),
                          "--num-scenes", "1", "--grasps-per-scene", "2", "--no-refine",
                          "--timing-batch", "0", "--settings", "Gen-Pl", "--out", str(tmp_path)])
    assert code == 0
    report = json.loads((tmp_path / "pregrasp.json").read_text())
    before = report["Gen-Pl"]["before"]
    assert set(before) >= {"Q1", "Q1_paper", "Q1_ddg", "PN_mm", "div_deg"}
    assert before["num_grasps"] == 2 and 0.0 <= before["Q1_ddg"] < 0.37
    assert report["Gen-Pl"]["after"] is None and report["Gen-Pl"]["seconds_per_256"] > 0
    assert "Gen-Pl" in (tmp_path / "pregrasp.md").read_text()
    # Where it came from: the code, the machine and the checkpoint's hash.
    assert {"commit", "dirty", "machine", "date"} <= set(report["provenance"])
    assert list(report["provenance"]["checkpoints"]) == [str(DEMO)]
    assert "Q1 (Liu et al.)" in (tmp_path / "pregrasp.md").read_text()


def test_pregrasp_mode_without_a_checkpoint_fails_clearly(tmp_path, capsys):
    code = evaluate.main(["--pregrasp", "--checkpoint", str(tmp_path / "none"), "--num-scenes",
                          "1", "--no-refine", "--settings", "Gen-Pl", "--out", str(tmp_path)])
    assert code == 2
    assert "checkpoint" in capsys.readouterr().err.lower()
