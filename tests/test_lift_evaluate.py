"""The lift evaluation: paired perturbations, the process pool, lift.json and the CLI."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.evaluate import EvaluationConfig, EvaluationError, MakeEpisodeTasks
from mgdrake.lifting.perturbation import PerturbationConfig, SamplePerturbation

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "data" / "pregrasps_small.yaml"
sys.path.insert(0, str(ROOT / "apps"))
import evaluate as evaluate_app  # noqa: E402


def test_perturbations_are_seeded_within_range_and_shared_by_controllers():
    config = PerturbationConfig(position_noise_m=0.005, friction_range=[0.7, 1.2],
                                mass_scale_range=[0.7, 1.3])
    a = SamplePerturbation(config, 2, seed=3)
    assert a == SamplePerturbation(config, 2, seed=3)
    assert np.linalg.norm(a.offsets_m, axis=1).max() <= 0.005
    assert all(0.7 <= f <= 1.2 for f in a.friction)
    assert all(0.7 <= m <= 1.3 for m in a.mass_scale)
    pregrasps = LoadPreGrasps(FIXTURE)[:2]
    tasks = MakeEpisodeTasks(pregrasps, EvaluationConfig(controllers=["direct", "squeeze"],
                                                         trials=3))
    assert len(tasks) == 2 * 2 * 3
    direct, squeeze = tasks[:6], tasks[6:]
    assert [t.perturbation for t in direct] == [t.perturbation for t in squeeze]
    assert direct[0].perturbation != direct[1].perturbation
    with pytest.raises(EvaluationError, match="unknown controller"):
        MakeEpisodeTasks(pregrasps, EvaluationConfig(controllers=["grab"]))


def test_cli_writes_lift_json_and_chart(tmp_path, capsys):
    code = evaluate_app.main(["--lift", "--controller", "direct,squeeze", "--pregrasps",
                              str(FIXTURE), "--limit", "1", "--trials", "1", "--workers", "1",
                              "--out", str(tmp_path)])
    assert code == 0
    report = json.loads((tmp_path / "lift.json").read_text())
    for key in ("controller", "episodes", "success_rate", "mean_min_height_m", "seconds"):
        assert key in report
    assert report["controller"] == "direct" and report["episodes"] == 1
    assert [s["controller"] for s in report["side_by_side"]] == ["direct", "squeeze"]
    assert report["side_by_side"][1]["success_rate"] == 1.0  # the fixture cube lifts
    assert report["protocol"]["perturbation"]["friction_range"] == [0.7, 1.2]
    assert (tmp_path / "lift.png").stat().st_size > 1000
    assert json.loads(capsys.readouterr().out)["squeeze"]["episodes"] == 1


def test_cli_reports_bad_input(tmp_path, capsys):
    assert evaluate_app.main(["--lift", "--pregrasps", str(tmp_path / "missing.yaml"),
                              "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
