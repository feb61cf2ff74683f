"""The released code's measured throughput beside a synthesis benchmark run
(``benchmarks/bench_synthesis.py: ReleaseComparison``, ``benchmarks/data/release_timing.json``)."""

import json

import pytest

from conftest import LoadBenchmark

bench_synthesis = LoadBenchmark("bench_synthesis")
ReleaseComparison = bench_synthesis.ReleaseComparison


def test_a_run_is_set_beside_the_releases_best_on_its_cpu_model():
    facts = json.loads(bench_synthesis.RELEASE_TIMING.read_text())
    assert "27a28b8" in facts["source"] and facts["measurements"]
    # The release's best on the AMD EPYC: batch 64 (0.0075 accepted per second), not 256.
    amd = ReleaseComparison("AMD EPYC", 1.5)
    assert amd["release_batch"] == 64 and amd["release_accepted_per_s"] == 0.0075
    assert amd["ratio_per_process"] == pytest.approx(200.0)
    xeon = ReleaseComparison("Intel(R) Xeon(R) Processor @ 2.60GHz", 0.77)
    assert xeon["ratio_per_process"] == pytest.approx(100.0)


def test_a_cpu_model_the_release_was_not_timed_on_says_so():
    out = ReleaseComparison("Apple M2", 1.0)
    assert "ratio_per_process" not in out and "not timed" in out["note"]


def test_the_machine_probe_times_small_ops_and_arithmetic():
    probe = bench_synthesis.MachineProbe(ops=200, repeats=2)
    assert 0 < probe["small_op_us"] < probe["small_op_autograd_us"] < 1e4
    assert probe["matmul_gflops"] > 0.1 and probe["torch_threads"] >= 1
