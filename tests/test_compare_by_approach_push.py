"""``benchmarks/compare_by_approach_push.py`` on two committed transfer runs: its bins
partition the trials, and their lifts add up to each run's own counts."""

import importlib.util
import json

import mgdrake

DATA = mgdrake.REPO_ROOT / "benchmarks" / "data"
_spec = importlib.util.spec_from_file_location(
    "compare_by_approach_push",
    mgdrake.REPO_ROOT / "benchmarks" / "compare_by_approach_push.py")
compare = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare)


def _Lifts(run: str, hand: str, perturbed: bool) -> int:
    return sum(t[hand]["success"] for p in sorted((DATA / run / "scenes").glob("*.json"))
               for t in json.loads(p.read_text())["trials"] if t["perturbed"] == perturbed)


def test_the_bins_partition_the_trials_and_keep_each_runs_lifts():
    table = compare.Compare(DATA / "transfer_eval_v11", DATA / "transfer_eval_v12_floating_arrival",
                            other_hand="floating_arrival")
    for condition, perturbed, trials in (("protocol", True, 200), ("unperturbed", False, 40)):
        bins = table[condition]
        assert sum(b["trials"] for b in bins) == trials
        assert sum(b["arm"] for b in bins) == _Lifts("transfer_eval_v11", "arm", perturbed)
        assert sum(b["floating_arrival"] for b in bins) == _Lifts(
            "transfer_eval_v12_floating_arrival", "floating_arrival", perturbed)
        assert all(b["arm"] <= b["trials"] for b in bins)
