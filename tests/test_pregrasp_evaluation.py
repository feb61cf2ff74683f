"""The pre-grasp evaluation's hold rate, its saved pre-grasps, and resuming from its
per-placement records (a stub sampler proposes committed pre-grasps: no checkpoint)."""

import json
from types import SimpleNamespace

import pytest
from conftest import PREGRASPS_SMALL

from mgdrake.evaluation.pregrasp import EvaluatePregrasp
from mgdrake.grasp.pregrasp import LoadPreGrasps
from systems.hold_test import HoldTestConfig

# In tests/data/pregrasps_small.yaml (as in tests/test_hold_test.py): a grasp that holds from
# every side, and one that loses its cube.
HOLDS, DROPS = 0, 5


class CommittedSampler:
    """Proposes the committed grasps in turn, one per placement; ``calls`` counts them."""

    def __init__(self, pregrasps):
        self.pregrasps, self.calls = pregrasps, 0

    def sample(self, scene, n, palm_direction=None, seed=0):
        self.calls += 1
        return [self.pregrasps[(self.calls - 1) % len(self.pregrasps)]]


def AllSolved(pregrasps, workers):
    return [SimpleNamespace(pregrasp=p, success=True) for p in pregrasps]


@pytest.fixture(scope="module")
def grasps():
    pregrasps = LoadPreGrasps(PREGRASPS_SMALL)
    return [pregrasps[HOLDS], pregrasps[DROPS]]


def test_the_hold_rate_of_the_solved_pregrasps_and_resuming(grasps, tmp_path):
    hold = HoldTestConfig(directions=["-z"], gravity_s=0.3)
    common = dict(timing_batch=0, settings=("Gen-Pl",), refiner=AllSolved, hold=hold,
                  grasps_per_scene=1)
    sampler = CommittedSampler(grasps)
    report = EvaluatePregrasp("dfc", 2, 0, tmp_path, sampler=sampler, **common)
    solved = report["Gen-Pl"]["after_solved"]
    assert solved["num_grasps"] == 2
    assert solved["hold_rate"] == 0.5 and solved["hold_directions_mean"] == 0.5
    assert report["config"]["hold"] is True
    assert "hold 50.0%" in (tmp_path / "pregrasp.md").read_text()
    saved = sorted(p.name for p in (tmp_path / "pregrasps").iterdir())
    assert saved == ["Gen-Pl_000.yaml", "Gen-Pl_001.yaml"]
    assert LoadPreGrasps(tmp_path / "pregrasps" / "Gen-Pl_001.yaml")[0].q == grasps[1].q
    record = json.loads((tmp_path / "scenes" / "Gen-Pl_000.json").read_text())
    assert record["provenance"]["commit"] and record["record"]["hold"] == [True]
    # The same request again is answered from the records: nothing is proposed.
    again = EvaluatePregrasp("dfc", 2, 0, tmp_path, sampler=sampler, **common)
    assert sampler.calls == 2
    assert again["Gen-Pl"] == report["Gen-Pl"]
    # ... also from another checkout: DFC reads no checkpoint, so its path is not the request.
    EvaluatePregrasp("dfc", 2, 0, tmp_path, sampler=sampler, checkpoint_dir=tmp_path / "elsewhere",
                     **common)
    assert sampler.calls == 2
    # Another request (three placements; another hold test) proposes again where it differs.
    common["hold"] = HoldTestConfig(directions=["+z"], gravity_s=0.3)
    EvaluatePregrasp("dfc", 3, 0, tmp_path, sampler=sampler, **common)
    assert sampler.calls == 5


def test_procedural_placements_are_a_draw_of_pairs_not_the_first_object_s():
    from mgdrake.evaluation.pregrasp import _Combinations

    drawn = _Combinations("Gen-Geo-P", 0)[:20]
    assert len({name for pair in drawn for name in pair}) >= 30  # not 20 pairs of one object
    assert drawn == _Combinations("Gen-Geo-P", 0)[:20] != _Combinations("Gen-Geo-P", 1)[:20]
    assert _Combinations("Gen-Pl", 0) == _Combinations("Gen-Pl", 1)  # the paper rows: in turn
