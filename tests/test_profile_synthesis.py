"""The synthesis profile (``benchmarks/profile_synthesis.py``) on a tiny budget: its
categories account for the profiled time, and its report is stamped."""

import json

from conftest import LoadBenchmark


def test_profile_report_accounts_for_the_profiled_time(tmp_path):
    report_path = tmp_path / "profile.json"
    LoadBenchmark("profile_synthesis").main(["--batch-size", "4", "--threads", "1", "--steps", "3",
                        "--refine-steps", "1", "--torch-profiler-steps", "0",
                        "--measure-grasps", "2", "--report", str(report_path)])
    report = json.loads(report_path.read_text())
    for field in ("commit", "dirty", "machine", "date"):
        assert field in report["provenance"]
    (configuration,) = report["configurations"]
    assert configuration["batch_size"] == 4 and configuration["torch_threads"] == 1
    total = configuration["profiled_total_s"]
    assert total > 0
    assert abs(sum(configuration["split_s"].values()) - total) <= 0.05 * total
    assert set(configuration["split_s"]) == set(report["categories"])
    # The energies and the backward are found by name, not left to "other".
    assert configuration["split_s"]["autograd backward"] > 0
    assert configuration["split_s"]["other"] < 0.05 * total
    assert configuration["unprofiled"]["langevin_step_s"] > 0
    assert len(configuration["top_self"]) > 0 and len(configuration["top_cumulative"]) > 0
