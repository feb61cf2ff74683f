"""Tests for the Grasp'Em dataset store: shards, manifest, resumability, torch view, plots.

CPU only, offline, and fast: batches are random arrays, not synthesised grasps. The
resumability test kills a real writer process with SIGKILL and restarts it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import mgdrake
from mgdrake.dataset import cli
from mgdrake.dataset import store as ds
from mgdrake.dataset.stats import PlotDatasetStatistics
from mgdrake.dataset.store import (
    CompletedTasks,
    DatasetError,
    GraspBatch,
    ReadDataset,
    ReadManifest,
    ReadShard,
    ShardBuffer,
    VerifyDataset,
    WriteShard,
    WriteShards,
)
from mgdrake.dataset.torch_dataset import GraspDataset
from mgdrake.errors import MgdrakeError
from mgdrake.grasp.provenance import (
    CodeVersion,
    MakeProvenance,
    ModelFileHash,
    ProcessStamp,
)

ENERGIES = ("force_closure", "contact_distance", "penetration", "self_penetration", "table",
            "joint_limits", "total")
METRICS = ("Q1", "PN_mm", "contact_ratio")


def RandomBatch(n: int, names: list[str], *, k: int = 4, seed: int = 0,
                task_key: str = "t") -> GraspBatch:
    """A valid batch of ``n`` random records; ``q[:, 0]`` holds the record's global id."""
    rng = np.random.default_rng(seed)
    o = len(names)

    def Poses(*shape: int) -> np.ndarray:
        quat = rng.normal(size=shape + (4,))
        quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
        return np.concatenate([rng.uniform(-0.3, 0.3, shape + (3,)), quat], axis=-1)

    return GraspBatch(
        object_names=list(names), object_scales=rng.uniform(0.5, 1.5, o),
        X_WO=Poses(n, o), X_WH=Poses(n), q=rng.uniform(-0.3, 1.5, (n, 22)),
        contact_link=rng.integers(0, 20, (n, o, k)), contact_p_L=rng.normal(0, 0.01, (n, o, k, 3)),
        contact_candidate=rng.integers(0, 140, (n, o, k)),
        energies={e: rng.uniform(0, 1, n) for e in ENERGIES},
        metrics={"Q1": rng.uniform(0, 0.1, n), "PN_mm": rng.uniform(0, 3, n),
                 "contact_ratio": rng.uniform(0, 1, n)},
        provenance={"method": "dfc", "seed": seed, "task_key": task_key, "batch": 0,
                    "model_hash": "abc", "code_version": "test", "created": "2025-01-01"})


def test_round_trip_is_exact(tmp_path):
    batch = RandomBatch(17, ["cube", "duck"], seed=3)
    path = WriteShard(tmp_path, "cube+duck_s3_b0", batch)
    assert path == tmp_path / "shards" / "cube+duck_s3_b0.npz"
    again = ReadShard(path)
    assert again.Equals(batch)
    assert len(again) == 17 and again.num_objects == 2 and again.num_contacts == 4
    assert list(again.energies) == list(ENERGIES) and list(again.metrics) == list(METRICS)
    assert again.provenance == batch.provenance
    # The file loads without pickles: the JSON meta is a unicode array.
    with np.load(path, allow_pickle=False) as npz:
        assert npz["meta"].dtype.kind == "U"
    assert ReadDataset(tmp_path, object_names=["cube", "duck"]).Equals(batch)


def test_manifest_records_each_task(tmp_path):
    a = RandomBatch(5, ["cube"], seed=1)
    b = RandomBatch(0, ["cube", "duck"], seed=2)
    WriteShard(tmp_path, "a", a)
    WriteShard(tmp_path, "b", b)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["version"] == 1 and set(manifest["shards"]) == {"a", "b"}
    entry = manifest["shards"]["a"]
    assert entry["file"] == "shards/a.npz" and entry["records"] == 5
    assert entry["object_names"] == ["cube"] and entry["seed"] == 1 and entry["method"] == "dfc"
    assert entry["sha256"] == ds.hashlib.sha256((tmp_path / entry["file"]).read_bytes()).hexdigest()
    # An empty task is recorded, so a resumed run skips it.
    assert manifest["shards"]["b"]["records"] == 0
    assert CompletedTasks(tmp_path) == {"a", "b"}
    assert VerifyDataset(tmp_path) == {"tasks": 2, "records": 5, "combinations": 2}
    groups = ReadDataset(tmp_path)
    assert [g.object_names for g in groups] == [["cube"], ["cube", "duck"]]
    assert [len(g) for g in groups] == [5, 0]


def _CountManifestWrites(monkeypatch) -> list:
    writes = []
    real = ds._WriteManifest

    def Counted(out_dir, manifest):
        writes.append(len(manifest["shards"]))
        real(out_dir, manifest)

    monkeypatch.setattr(ds, "_WriteManifest", Counted)
    return writes


def test_shards_written_together_rewrite_the_manifest_once(tmp_path, monkeypatch):
    writes = _CountManifestWrites(monkeypatch)
    batches = [RandomBatch(n, ["cube"], seed=n) for n in (3, 0, 2)]
    paths = WriteShards(tmp_path, [(f"t{i}", b) for i, b in enumerate(batches)])
    assert writes == [3]  # one rewrite for the three
    assert [p.name for p in paths] == ["t0.npz", "t1.npz", "t2.npz"]
    verified = VerifyDataset(tmp_path)
    assert (verified["tasks"], verified["records"]) == (3, 5)
    assert all(ReadShard(p).Equals(b) for p, b in zip(paths, batches))
    # Identical content again is a no-op (no rewrite); other content is a conflict, and the
    # items before it are stored.
    WriteShards(tmp_path, [("t0", batches[0])])
    assert writes == [3]
    with pytest.raises(DatasetError, match="append-only"):
        WriteShards(tmp_path, [("t3", batches[1]), ("t0", batches[2])])
    assert CompletedTasks(tmp_path) == {"t0", "t1", "t2", "t3"}


def test_the_shard_buffer_writes_at_once_then_at_most_once_a_flush_period(tmp_path,
                                                                        monkeypatch):
    writes = _CountManifestWrites(monkeypatch)
    stored = []
    batches = [RandomBatch(1, ["cube"], seed=i) for i in range(4)]
    with pytest.raises(RuntimeError, match="driver stopped"):
        with ShardBuffer(tmp_path, flush_s=1e9, on_stored=stored.append) as shards:
            shards.Add("a", batches[0], "a")  # the first write is due at once
            assert writes == [1] and stored == ["a"]
            shards.Add("b", batches[1], "b")
            shards.Add("c", batches[2], "c")  # kept: the last write is not a period old
            assert writes == [1] and stored == ["a"]
            raise RuntimeError("driver stopped")
    # Leaving the block, even by an exception, writes what it kept, in one rewrite.
    assert writes == [1, 3] and stored == ["a", "b", "c"]
    assert CompletedTasks(tmp_path) == {"a", "b", "c"}
    with ShardBuffer(tmp_path, flush_s=0.0) as shards:
        shards.Add("d", batches[3])  # no period: each is written as it comes
        assert writes == [1, 3, 4]


def test_duplicate_task_key_rejected_unless_identical(tmp_path):
    batch = RandomBatch(3, ["cube"], seed=1)
    WriteShard(tmp_path, "task", batch)
    WriteShard(tmp_path, "task", batch)  # identical: a no-op
    with pytest.raises(DatasetError, match="append-only"):
        WriteShard(tmp_path, "task", RandomBatch(3, ["cube"], seed=2))
    assert isinstance(DatasetError("x"), MgdrakeError) and isinstance(DatasetError("x"), ValueError)
    assert list(ReadManifest(tmp_path)["shards"]) == ["task"]


@pytest.mark.parametrize("key", ["", ".hidden", "a/b", "../x", "a b", "x" * 201, "tab\t"])
def test_unsafe_task_keys_rejected(tmp_path, key):
    with pytest.raises(DatasetError, match="invalid task key"):
        WriteShard(tmp_path, key, RandomBatch(1, ["cube"]))


def test_task_key_helper_is_safe_and_deterministic():
    key = ds.TaskKey(["cube", "/data/my mesh.obj"], seed=7, batch=2)
    assert key == ds.TaskKey(["cube", "/data/my mesh.obj"], seed=7, batch=2)
    assert key.startswith("cube+my-mesh-") and key.endswith("_s7_b2")
    assert ds.TaskKey(["cube", "/other/my mesh.obj"], 7, 2) != key
    assert ds.ValidateTaskKey(key) == key


def test_batch_validation_messages():
    good = RandomBatch(4, ["cube", "duck"])
    with pytest.raises(DatasetError, match=r"q has shape \(4, 21\), expected \(4, 22\)"):
        GraspBatch(**{**vars(good), "q": good.q[:, :21]})
    with pytest.raises(DatasetError, match=r"X_WO has shape"):
        GraspBatch(**{**vars(good), "X_WO": good.X_WO[:, :1]})
    with pytest.raises(DatasetError, match="not unit"):
        GraspBatch(**{**vars(good), "X_WH": np.zeros((4, 7))})
    with pytest.raises(DatasetError, match=r"metrics\['Q1'\] has shape"):
        GraspBatch(**{**vars(good), "metrics": {"Q1": np.zeros(3)}})
    with pytest.raises(DatasetError, match="only str, int, float and bool"):
        GraspBatch(**{**vars(good), "provenance": {"seed": [1, 2]}})
    with pytest.raises(DatasetError, match="integers"):
        GraspBatch(**{**vars(good), "contact_link": good.contact_link + 0.5})


def test_select_and_concatenate():
    a, b = RandomBatch(4, ["cube"], seed=1), RandomBatch(3, ["cube"], seed=2)
    b.object_scales[:] = a.object_scales  # same combination
    both = GraspBatch.Concatenate([a, b, GraspBatch.Empty(["cube"], a.object_scales, 4,
                                                                 provenance={"method": "dfc"})])
    assert len(both) == 7 and np.array_equal(both.q, np.concatenate([a.q, b.q]))
    # Provenance keeps the entries that agree.
    assert both.provenance["method"] == "dfc" and "seed" not in both.provenance
    assert both.Select([4, 5, 6]).Equals(GraspBatch(**{**vars(b), "provenance": both.provenance}))
    assert len(a.Select(a.metrics["Q1"] > 2.0)) == 0
    with pytest.raises(DatasetError, match="different objects"):
        GraspBatch.Concatenate([a, RandomBatch(2, ["duck"])])
    with pytest.raises(DatasetError, match="contacts per object"):
        GraspBatch.Concatenate([a, GraspBatch.Empty(["cube"], a.object_scales, 3)])
    # A shard written before a metric was measured: NaN (not computed) in its records.
    newer = GraspBatch(**{**vars(b), "metrics": {**b.metrics, "Q1_ddg": np.full(3, 0.3)}})
    mixed = GraspBatch.Concatenate([a, newer])
    assert list(mixed.metrics) == ["Q1", "PN_mm", "contact_ratio", "Q1_ddg"]
    np.testing.assert_array_equal(mixed.metrics["Q1_ddg"], [np.nan] * 4 + [0.3] * 3)
    np.testing.assert_array_equal(mixed.metrics["Q1"], np.concatenate([a.metrics["Q1"],
                                                                       b.metrics["Q1"]]))
    with pytest.raises(DatasetError, match="different energy names"):
        GraspBatch.Concatenate([a, GraspBatch(**{**vars(b), "energies": {"total": np.zeros(3)}})])


def _Corrupt(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def test_corrupt_shard_detected(tmp_path):
    WriteShard(tmp_path, "good", RandomBatch(3, ["cube"], seed=1))
    bad = WriteShard(tmp_path, "bad", RandomBatch(3, ["cube"], seed=2))
    _Corrupt(bad)
    with pytest.raises(DatasetError, match="bad.npz does not match its sha256"):
        VerifyDataset(tmp_path)
    assert CompletedTasks(tmp_path) == {"good"}
    with pytest.raises(DatasetError, match="bad"):
        ReadDataset(tmp_path)
    # Redoing the task replaces the corrupt shard.
    WriteShard(tmp_path, "bad", RandomBatch(3, ["cube"], seed=2))
    assert CompletedTasks(tmp_path) == {"good", "bad"}
    VerifyDataset(tmp_path)
    bad.unlink()
    with pytest.raises(DatasetError, match="bad.npz is missing"):
        VerifyDataset(tmp_path)
    # A file that is not a zip at all is a clear DatasetError too.
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="junk.npz is unreadable or corrupt"):
        ReadShard(tmp_path / "junk.npz")


def test_crash_between_rename_and_manifest_is_adopted(tmp_path, monkeypatch):
    WriteShard(tmp_path, "first", RandomBatch(2, ["cube"], seed=1))
    batch = RandomBatch(5, ["cube"], seed=2)

    def Crash(out_dir, manifest):
        raise KeyboardInterrupt("simulated crash after the shard rename")

    with monkeypatch.context() as m:
        m.setattr(ds, "_WriteManifest", Crash)
        with pytest.raises(KeyboardInterrupt):
            WriteShard(tmp_path, "second", batch)
    assert (tmp_path / "shards" / "second.npz").exists()
    assert set(ReadManifest(tmp_path)["shards"]) == {"first"}
    with pytest.raises(DatasetError, match="no manifest entry"):
        VerifyDataset(tmp_path)
    # Stale temporaries and a corrupt orphan are cleaned up; the good orphan is adopted.
    (tmp_path / "shards" / ".third.npz.x1.tmp").write_bytes(b"partial")
    (tmp_path / "shards" / ".keep.tmp").write_bytes(b"not ours")
    (tmp_path / ".manifest.json.x2.tmp").write_bytes(b"partial")
    (tmp_path / "shards" / "broken.npz").write_bytes(b"partial")
    assert CompletedTasks(tmp_path) == {"first", "second"}
    assert sorted(p.name for p in (tmp_path / "shards").iterdir()) == [
        ".keep.tmp", "first.npz", "second.npz"]
    assert not list(tmp_path.glob(".*.tmp"))
    assert ReadManifest(tmp_path)["shards"]["second"]["records"] == 5
    assert VerifyDataset(tmp_path)["records"] == 7
    assert ReadShard(tmp_path / "shards" / "second.npz").Equals(batch)
    WriteShard(tmp_path, "second", batch)  # the resumed task rewriting it is fine


def test_verify_waits_for_a_writer_between_rename_and_manifest(tmp_path, monkeypatch):
    """A dataset checked while synthesis writes into it: the moment a shard is renamed but not
    yet listed is not a damaged dataset, so the check waits for the writer's lock."""
    import threading

    WriteShard(tmp_path, "first", RandomBatch(2, ["cube"], seed=1))
    renamed, release = threading.Event(), threading.Event()
    write_manifest = ds._WriteManifest

    def SlowManifest(out_dir, manifest):
        renamed.set()
        release.wait(10)
        write_manifest(out_dir, manifest)

    monkeypatch.setattr(ds, "_WriteManifest", SlowManifest)
    writer = threading.Thread(target=WriteShard,
                              args=(tmp_path, "second", RandomBatch(3, ["cube"], seed=2)))
    writer.start()
    assert renamed.wait(10) and (tmp_path / "shards" / "second.npz").exists()
    result = {}
    reader = threading.Thread(target=lambda: result.update(VerifyDataset(tmp_path)))
    reader.start()
    reader.join(0.5)
    assert reader.is_alive()  # held by the writer's lock, not failing on the unlisted shard
    release.set()
    writer.join(10)
    reader.join(10)
    assert (result["tasks"], result["records"]) == (2, 5)


def test_orphan_with_other_content_is_a_conflict(tmp_path, monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(ds, "_WriteManifest", lambda *a: (_ for _ in ()).throw(OSError("crash")))
        with pytest.raises(OSError):
            WriteShard(tmp_path, "t", RandomBatch(2, ["cube"], seed=1))
    with pytest.raises(DatasetError, match="interrupted run"):
        WriteShard(tmp_path, "t", RandomBatch(2, ["cube"], seed=9))


def test_torch_dataset_pads_mixed_object_counts(tmp_path):
    WriteShard(tmp_path, "one", RandomBatch(3, ["mug"], k=3, seed=1))
    WriteShard(tmp_path, "two", RandomBatch(4, ["cube", "duck"], k=4, seed=2))
    WriteShard(tmp_path, "none", RandomBatch(0, ["pear"], seed=3))
    data = GraspDataset(tmp_path)
    assert len(data) == 7 and data.max_objects == 2 and data.max_contacts == 4
    assert data.vocabulary == ["cube", "duck", "mug", "pear"]
    one = ReadShard(tmp_path / "shards" / "one.npz")
    item = data[0]  # combinations sorted: ("cube", "duck") first, then ("mug",)
    assert item["X_WH"].shape == (7,) and item["q"].shape == (22,)
    assert item["X_WO"].shape == (2, 7) and item["object_mask"].tolist() == [True, True]
    assert item["object_index"].tolist() == [0, 1]
    item = data[4]
    assert item["object_mask"].tolist() == [True, False]
    assert item["object_index"].tolist() == [2, -1] and int(item["num_objects"]) == 1
    assert item["X_WO"][1].tolist() == [0, 0, 0, 1, 0, 0, 0]
    assert torch.allclose(item["X_WO"][0], torch.as_tensor(one.X_WO[0, 0], dtype=torch.float32))
    assert item["contact_p_L"].shape == (2, 4, 3) and item["contact_link"].shape == (2, 4)
    assert item["contact_mask"].sum() == 3 and item["contact_mask"][0, :3].all()
    assert item["contact_link"][0, 3] == -1 and (item["contact_link"][1] == -1).all()
    assert torch.equal(item["contact_link"][0, :3], torch.as_tensor(one.contact_link[0, 0]))
    assert set(item["metrics"]) == set(METRICS) and item["metrics"]["Q1"].shape == ()
    assert item["X_WH"].dtype == torch.float32 and item["object_index"].dtype == torch.int64
    batch = next(iter(torch.utils.data.DataLoader(data, batch_size=7)))
    assert batch["X_WO"].shape == (7, 2, 7) and batch["metrics"]["PN_mm"].shape == (7,)
    # A split keeps the whole directory's vocabulary and takes a fixed O_max.
    split = GraspDataset(tmp_path, combinations=[["mug"]], max_objects=5)
    assert len(split) == 3 and split.vocabulary == data.vocabulary
    assert split[0]["X_WO"].shape == (5, 7) and split[0]["object_index"].tolist()[0] == 2
    with pytest.raises(DatasetError, match="not a dataset"):
        GraspDataset(tmp_path / "missing")


def test_statistics_plot(tmp_path):
    WriteShard(tmp_path, "one", RandomBatch(30, ["mug"], seed=1))
    WriteShard(tmp_path, "two", RandomBatch(20, ["cube", "duck"], seed=2))
    png = tmp_path / "plots" / "stats.png"
    summary = PlotDatasetStatistics(tmp_path, png, joint_names=[f"J{i}" for i in range(22)])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert summary["records"] == 50 and summary["combinations"] == {"cube+duck": 20, "mug": 30}
    assert set(summary["metrics"]) == set(METRICS) and summary["metrics"]["Q1"]["count"] == 50
    assert summary["energies"]["total"]["count"] == 50 and len(summary["joints"]) == 22


def test_cli_verify_and_stats(tmp_path):
    WriteShard(tmp_path, "one", RandomBatch(5, ["mug"], seed=1))
    assert cli.main(["verify", str(tmp_path)]) == 0
    assert cli.main(["stats", str(tmp_path), "--png", str(tmp_path / "s.png")]) == 0
    assert (tmp_path / "s.png").exists()
    _Corrupt(tmp_path / "shards" / "one.npz")
    assert cli.main(["verify", str(tmp_path)]) == 1


def test_provenance_helpers():
    digest = ModelFileHash()
    assert len(digest) == 64 and digest == ModelFileHash()
    assert isinstance(CodeVersion(), str) and CodeVersion()
    provenance = MakeProvenance("dfc", np.int64(3), "k", batch=np.int64(1))
    assert provenance["seed"] == 3 and type(provenance["seed"]) is int
    assert provenance["model_hash"] == digest and type(provenance["batch"]) is int


def test_the_provenance_stamp_runs_git_once_per_process(monkeypatch):
    model_hash, _ = ProcessStamp()
    assert model_hash == ModelFileHash()

    def NoMoreGit(*args, **kwargs):
        raise AssertionError(f"git ran again: {args}")

    # Every later batch (a main-job proposal, a dataset task) reuses the stamp.
    monkeypatch.setattr(subprocess, "run", NoMoreGit)
    assert MakeProvenance("dfc", 0, "k")["code_version"] == ProcessStamp()[1]


def test_code_version_never_fails(monkeypatch):
    monkeypatch.setattr(mgdrake, "REPO_ROOT", Path("/nonexistent/repo"))
    assert CodeVersion() == mgdrake.__version__


WORKER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    import numpy as np
    from mgdrake.dataset.store import CompletedTasks, GraspBatch, WriteShard

    out = Path(sys.argv[1])
    done = CompletedTasks(out)
    for i in range(50):
        key = f"task_{i:03d}"
        if key in done:
            continue
        time.sleep(0.03)  # stands in for synthesis
        n = i % 4  # includes empty tasks
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        q = np.zeros((n, 22))
        q[:, 0] = i  # tags every record with its task
        WriteShard(out, key, GraspBatch(
            object_names=["cube"], object_scales=[1.0],
            X_WO=np.concatenate([np.zeros((n, 3)), quat], 1)[:, None],
            X_WH=np.concatenate([np.full((n, 3), 0.1), quat], 1), q=q,
            contact_link=np.zeros((n, 1, 4), int), contact_p_L=np.zeros((n, 1, 4, 3)),
            contact_candidate=np.zeros((n, 1, 4), int),
            energies={"total": np.full(n, float(i))}, metrics={"Q1": np.full(n, 0.01)},
            provenance={"method": "test", "seed": i, "task_key": key}))
    print("finished")
""")


def test_resume_after_sigkill(tmp_path):
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    out = tmp_path / "data"
    command = [sys.executable, str(script), str(out)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    try:
        # Kill it once about ten shards are recorded (the manifest is always complete JSON).
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "manifest.json").exists() and len(ReadManifest(out)["shards"]) >= 10:
                break
            time.sleep(0.005)
        assert proc.poll() is None, f"the worker ended early: {proc.communicate()}"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    first = set(ReadManifest(out)["shards"])
    assert 10 <= len(first) < 50

    again = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "finished" in again.stdout

    manifest = ReadManifest(out)
    keys = [f"task_{i:03d}" for i in range(50)]
    assert sorted(manifest["shards"]) == keys
    assert CompletedTasks(out) == set(keys)
    summary = VerifyDataset(out)
    expected = sum(i % 4 for i in range(50))
    assert summary == {"tasks": 50, "records": expected, "combinations": 1}
    assert sorted(p.name for p in (out / "shards").iterdir()) == [k + ".npz" for k in keys]
    # Every task's records exactly once: no loss, no duplicates.
    data = ReadDataset(out, object_names=["cube"])
    tags, counts = np.unique(data.q[:, 0].astype(int), return_counts=True)
    assert dict(zip(tags.tolist(), counts.tolist())) == {i: i % 4 for i in range(50) if i % 4}
    for key in keys:
        assert manifest["shards"][key]["records"] == int(key[-3:]) % 4


def test_parallel_writers_share_one_manifest(tmp_path):
    script = tmp_path / "writer.py"
    script.write_text(textwrap.dedent("""
        import sys
        from pathlib import Path
        import numpy as np
        from mgdrake.dataset.store import GraspBatch, WriteShard
        out, worker = Path(sys.argv[1]), int(sys.argv[2])
        for i in range(15):
            WriteShard(out, f"w{worker}_t{i}", GraspBatch.Empty(["cube"], [1.0], 4))
    """))
    procs = [subprocess.Popen([sys.executable, str(script), str(tmp_path), str(w)])
             for w in range(3)]
    assert [p.wait(timeout=120) for p in procs] == [0, 0, 0]
    assert len(ReadManifest(tmp_path)["shards"]) == 45
    assert VerifyDataset(tmp_path)["tasks"] == 45
