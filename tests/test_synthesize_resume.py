"""``apps/synthesize.py`` killed with SIGKILL mid-run, then run again, with one worker and two.

The app runs as it does from a shell, on a tiny budget (a cube, batches of 4 chains, a few
Langevin steps, a fixed number of batches), with acceptance filters loose enough that so
short a run accepts grasps (the exact-PN filter of the measurement still applies). Each run
is killed once some but not all of its tasks are stored; the same command then resumes. The directory must verify, hold every task
exactly once (no duplicate, none missing, no stray file) and the same records as an
uninterrupted run of one worker: each task's records depend on its own seed only, however
many workers ran and wherever the run was stopped.
"""

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

import mgdrake
from conftest import LoadApp
from kill_app import SigkillWhen
from mgdrake.dataset.store import ReadManifest, ReadShard, VerifyDataset

BATCHES = 4  # tasks of the run (--max-batches): the target --num is never reached
# A SynthesisConfig YAML: 20 Langevin steps end far from the default filters' thresholds.
LOOSE_FILTERS = Path(__file__).parent / "data" / "synthesis_loose_filters.yaml"


@pytest.fixture(scope="module")
def command():
    """The app's command line for an output directory and a worker count."""
    def Command(out: Path, workers: int) -> list[str]:
        return [sys.executable, str(mgdrake.REPO_ROOT / "apps" / "synthesize.py"),
                "--objects", "cube", "--num", "100000", "--max-batches", str(BATCHES),
                "--batch-size", "4", "--steps", "20", "--refine-steps", "5", "--seed", "3",
                "--config", str(LOOSE_FILTERS), "--workers", str(workers), "--out", str(out)]
    return Command


def _StoredTasks(out: Path) -> int:
    try:
        return len(ReadManifest(out)["shards"])
    except (OSError, ValueError):  # not written yet
        return 0


def _Records(out: Path) -> dict:
    """Task key -> its shard's records (``GraspBatch``, less the provenance's ``created``
    time), after checking the directory holds exactly the manifest's shards."""
    manifest = ReadManifest(out)["shards"]
    summary = VerifyDataset(out)
    assert summary["tasks"] == len(manifest) == BATCHES
    assert sorted(p.name for p in (out / "shards").iterdir()) == sorted(
        Path(entry["file"]).name for entry in manifest.values())
    records = {}
    for key, entry in manifest.items():
        batch = ReadShard(out / entry["file"])
        records[key] = dataclasses.replace(batch, provenance={
            k: v for k, v in batch.provenance.items() if k != "created"})
    return records


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, command) -> dict:
    """The records of the same command run to its end (in this process: the app's ``main``
    is what its script runs)."""
    out = tmp_path_factory.mktemp("uninterrupted") / "graspem"
    assert LoadApp("synthesize").main(command(out, workers=1)[2:]) == 0
    records = _Records(out)
    # Some tasks accept grasps, so the comparison below compares records, not empty shards.
    assert sum(len(batch) for batch in records.values()) > 0
    return records


@pytest.mark.parametrize("workers", [1, 2])
def test_killed_app_resumes_to_the_uninterrupted_records(tmp_path, command, uninterrupted,
                                                          workers):
    out = tmp_path / "graspem"
    # Killed once at least one task is stored (its workers end with it).
    SigkillWhen(command(out, workers), lambda: _StoredTasks(out) >= 1)
    stored = _StoredTasks(out)
    assert 1 <= stored < BATCHES
    again = subprocess.run(command(out, workers), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    resumed = _Records(out)
    assert resumed.keys() == uninterrupted.keys()
    for key, batch in uninterrupted.items():
        assert resumed[key].Equals(batch), f"task {key}: not the uninterrupted run's records"
