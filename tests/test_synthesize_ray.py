"""``apps/synthesize.py`` on Ray: the local pool's records, a killed worker, a killed driver.

One Ray instance (2 CPUs, 127.0.0.1 only: conftest's ``ray_cluster``) serves the module. On a tiny budget (a cube,
batches of 4 chains, 20 Langevin steps, 4 tasks, loose acceptance filters as in
``test_synthesize_resume.py``) the same command must store the same records, byte for byte
apart from the provenance's ``created`` time, on the local pool of two processes, on Ray
with one task at a time (each task reserving both CPUs) and on Ray with two at a time; a
task whose worker is SIGKILLed after its work but before its result is returned is run again
by Ray and stored once; and a driver killed with SIGKILL resumes, against the same cluster,
to the same records. Skipped when ray (the optional extra ``mgdrake[ray]``) is missing.
"""

import functools
import importlib.util
import json
import os
import signal
import sys
from pathlib import Path

import pytest

import mgdrake
from conftest import LoadApp
from kill_app import SigkillWhen
from mgdrake.dataset.store import ReadManifest, ReadShard, VerifyDataset
from mgdrake.executor import LOCAL_RAY

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                                reason="ray is not installed (pip install 'mgdrake[ray]')")

BATCHES = 4  # tasks of the run (--max-batches): the target --num is never reached
LOOSE_FILTERS = Path(__file__).parent / "data" / "synthesis_loose_filters.yaml"


@pytest.fixture(scope="module")
def arguments():
    """The app's arguments for an output directory (always --workers 2)."""
    def Arguments(out: Path) -> list[str]:
        return ["--objects", "cube", "--num", "100000", "--max-batches", str(BATCHES),
                "--batch-size", "4", "--steps", "20", "--refine-steps", "5", "--seed", "3",
                "--config", str(LOOSE_FILTERS), "--workers", "2", "--out", str(out)]
    return Arguments


def _Records(out: Path) -> dict:
    """Task key -> its shard's records, less the provenance's ``created`` time, after checking
    that the directory verifies and holds each of the BATCHES tasks exactly once."""
    manifest = ReadManifest(out)["shards"]
    assert VerifyDataset(out)["tasks"] == len(manifest) == BATCHES
    assert sorted(p.name for p in (out / "shards").iterdir()) == sorted(
        Path(entry["file"]).name for entry in manifest.values())
    records = {}
    for key, entry in manifest.items():
        batch = ReadShard(out / entry["file"])
        batch.provenance.pop("created")
        records[key] = batch
    return records


def _Summary(out: Path) -> dict:
    """summary.json less what differs between runs of one command (provenance, time)."""
    summary = json.loads((out / "summary.json").read_text())
    return {k: v for k, v in summary.items() if k not in ("provenance", "seconds")}


def _AssertSameRecords(records: dict, expected: dict) -> None:
    assert records.keys() == expected.keys()
    for key, batch in expected.items():
        assert records[key].Equals(batch), f"task {key}: not the local pool's records"


@pytest.fixture(scope="module")
def local(tmp_path_factory, arguments):
    """(records, summary) of the command on the local pool (two spawned processes)."""
    out = tmp_path_factory.mktemp("local") / "graspem"
    assert LoadApp("synthesize").main(arguments(out)) == 0
    records = _Records(out)
    assert sum(len(batch) for batch in records.values()) > 0  # records, not empty shards
    return records, _Summary(out)


@pytest.mark.parametrize("cpus_per_task", [2, 1], ids=["one_worker", "two_workers"])
def test_ray_stores_the_local_pools_records(tmp_path, ray_cluster, arguments, local,
                                            cpus_per_task):
    from mgdrake.ray_executor import RayExecutor
    app, out = LoadApp("synthesize"), tmp_path / "graspem"
    # Tasks reserving both CPUs run one at a time; reserving one, two at a time. The rounds
    # (--workers 2 tasks per combination) are the command's either way.
    executor = RayExecutor(LOCAL_RAY, workers=2, num_cpus=cpus_per_task)
    summary = _Run(app, arguments(out), executor=executor)
    _AssertSameRecords(_Records(out), local[0])
    assert _Summary(out) == local[1] == {k: v for k, v in summary.items()
                                         if k not in ("provenance", "seconds")}


def _Run(app, argv: list[str], *, executor) -> dict:
    """The app's ``run`` with ``argv``'s settings on ``executor`` (what ``main`` does)."""
    values = dict(zip(argv[::2], argv[1::2]))
    config = app.yaml_load_typed(schema=app.SynthesisConfig,
                                 data=Path(values["--config"]).read_text())
    config.batch_size, config.langevin_steps = int(values["--batch-size"]), int(values["--steps"])
    config.refine_steps = int(values["--refine-steps"])
    return app.run(combinations=[(values["--objects"],)], num=int(values["--num"]),
                   seed=int(values["--seed"]), out=Path(values["--out"]), config=config,
                   workers=int(values["--workers"]),
                   max_batches=int(values["--max-batches"]), executor=executor)


def _KilledOnce(function, marker: Path, task):
    """``function(task)``, but the first time task batch 1 runs, its worker SIGKILLs itself
    after the work and before the result is returned (the marker keeps the killed pid)."""
    result = function(task)
    if task.batch == 1 and not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return result


def test_a_task_whose_worker_is_killed_is_stored_once(tmp_path, ray_cluster, arguments, local):
    from ray import cloudpickle

    from mgdrake.ray_executor import RayExecutor

    # Ray's workers cannot import this test module: send ``_KilledOnce`` by value.
    cloudpickle.register_pickle_by_value(sys.modules[__name__])

    class KillingExecutor(RayExecutor):
        def Map(self, function, items, *, chunksize=1):
            return super().Map(functools.partial(_KilledOnce, function, marker), items,
                               chunksize=chunksize)

    marker, out = tmp_path / "killed.pid", tmp_path / "graspem"
    _Run(LoadApp("synthesize"), arguments(out),
         executor=KillingExecutor(LOCAL_RAY, workers=2, num_cpus=1))
    killed = int(marker.read_text())  # the kill happened, in a Ray worker
    assert killed != os.getpid()
    with pytest.raises(ProcessLookupError):
        os.kill(killed, 0)
    _AssertSameRecords(_Records(out), local[0])


def test_a_killed_ray_driver_resumes_to_the_same_records(tmp_path, ray_cluster, arguments,
                                                         local):
    out = tmp_path / "graspem"
    command = [sys.executable, str(mgdrake.REPO_ROOT / "apps" / "synthesize.py"),
               *arguments(out), "--ray-address", ray_cluster]

    def Stored() -> int:
        try:
            return len(ReadManifest(out)["shards"])
        except (OSError, ValueError):  # not written yet
            return 0

    SigkillWhen(command, lambda: Stored() >= 1, timeout_s=180)
    assert 1 <= Stored() < BATCHES
    # The same command again, in this process (the driver of the module's cluster).
    assert LoadApp("synthesize").main([*arguments(out), "--ray-address", ray_cluster]) == 0
    _AssertSameRecords(_Records(out), local[0])
