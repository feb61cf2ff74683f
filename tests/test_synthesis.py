"""Grasp synthesis: a tiny-budget 2-object run end to end, determinism, and bad input."""

import json
import signal
from dataclasses import replace

import numpy as np
import pytest
import torch

import mgdrake
from mgdrake.dataset.store import ReadDataset, VerifyDataset
from mgdrake.grasp.energy import GraspObjects
from mgdrake.grasp.synthesis import (
    InitialGrasps,
    SynthesisConfig,
    SynthesisError,
    Synthesize,
)
from mgdrake.hand.hand_model import HandModel
from mgdrake.scene import SampleTabletopScene

from conftest import LoadApp

TINY = SynthesisConfig(batch_size=8, langevin_steps=20, refine_steps=5)

synthesize_app = LoadApp("synthesize")


@pytest.fixture(scope="module")
def hand() -> HandModel:
    return HandModel()


@pytest.fixture(scope="module")
def objects() -> GraspObjects:
    scene = SampleTabletopScene(["duck", "cube"], seed=0)
    return GraspObjects(scene.Specs(), [o.X_WO for o in scene.objects])


def test_synthesis_lowers_the_energy_and_is_deterministic(hand, objects):
    energies = []
    a = Synthesize(hand, objects, seed=3, config=TINY,
                   progress=lambda t, e: energies.append(float(e.mean())))
    b = Synthesize(hand, objects, seed=3, config=TINY)
    # The Langevin stage lowers the mean energy (the refinement reports other weights).
    langevin = energies[:TINY.langevin_steps]
    assert langevin[-1] < 0.8 * langevin[0]
    torch.testing.assert_close(a.p_WH, b.p_WH, rtol=0, atol=0)
    assert torch.equal(a.contact_index, b.contact_index)
    c = Synthesize(hand, objects, seed=4, config=TINY)
    assert not torch.equal(a.p_WH, c.p_WH)
    # Contacts stay distinct within each grasp and the coupling holds.
    flat = a.contact_index.flatten(1)
    assert all(len(set(row.tolist())) == flat.shape[1] for row in flat)
    for follower, leader, ratio, offset in hand.couplings:
        torch.testing.assert_close(a.q[:, follower], ratio * a.q[:, leader] + offset)


def test_chains_start_from_given_grasps(hand, objects):
    a = Synthesize(hand, objects, seed=3, config=TINY)
    initial = InitialGrasps(a.R_WH, a.p_WH, a.q)
    # Without steps the chains end where they start: one chain per given grasp, whatever
    # the configured batch size.
    still = replace(TINY, batch_size=3, langevin_steps=0, refine_steps=0)
    b = Synthesize(hand, objects, seed=5, config=still, initial=initial)
    assert len(b.p_WH) == len(a.p_WH) == TINY.batch_size
    torch.testing.assert_close(b.p_WH, a.p_WH)
    torch.testing.assert_close(b.R_WH, a.R_WH, atol=1e-5, rtol=0)
    torch.testing.assert_close(b.q, a.q, atol=1e-6, rtol=0)
    # With steps they move, deterministically.
    c = Synthesize(hand, objects, seed=5, config=TINY, initial=initial)
    d = Synthesize(hand, objects, seed=5, config=TINY, initial=initial)
    torch.testing.assert_close(c.p_WH, d.p_WH, rtol=0, atol=0)
    assert not torch.equal(c.p_WH, a.p_WH)


def test_objects_too_far_apart_for_one_hand_are_rejected(hand):
    from pydrake.all import RigidTransform

    from mgdrake.objects import GetObjectSpec
    specs = [GetObjectSpec("cube"), GetObjectSpec("duck")]
    far = GraspObjects(specs, [RigidTransform([0, 0, 0.02]), RigidTransform([0.4, 0, 0.03])])
    with pytest.raises(SynthesisError, match="too far apart"):
        Synthesize(hand, far, seed=0, config=TINY)


def test_app_writes_a_resumable_dataset_and_summary(tmp_path, capsys):
    out = tmp_path / "graspem"
    args = ["--objects", "duck,cube", "--num", "1", "--seed", "0", "--out", str(out),
            "--batch-size", "8", "--steps", "20", "--refine-steps", "5", "--max-batches", "2"]
    assert synthesize_app.main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("accepted", "raw", "seconds", "accept_rate", "Q1_mean", "Q1_ddg_mean",
                "PN_mm_mean", "PN_mm_max", "div_deg"):
        assert key in summary
    # The shards of this run carry Liu et al.'s Q1 for every accepted grasp.
    assert summary["Q1_ddg_measured"] == summary["accepted"]
    assert summary["raw"] > 0 and VerifyDataset(out)["tasks"] >= 1
    tasks_before = VerifyDataset(out)["tasks"]
    # Running the same command again repeats no task, and its progress bar starts at what
    # the directory holds.
    capsys.readouterr()
    assert synthesize_app.main(args) == 0
    assert VerifyDataset(out)["tasks"] == tasks_before
    assert f"{min(1, summary['accepted'])}/1 " in capsys.readouterr().err
    for batch in ReadDataset(out):
        assert batch.object_names == ["duck", "cube"]
        assert np.isfinite(batch.q).all()


@pytest.mark.parametrize("args,message", [
    (["--objects", "teapot,cube", "--num", "5"], "teapot"),
    (["--objects", "duck,cube", "--num", "0"], "--num"),
])
def test_app_bad_input_exits_cleanly(tmp_path, capsys, args, message):
    assert synthesize_app.main(args + ["--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_app_reads_a_synthesis_config(tmp_path, capsys):
    """--config: a SynthesisConfig YAML (here the Q1-aligned energy options); --steps etc.
    still override it, and a bad file exits cleanly."""
    config = tmp_path / "config.yaml"
    config.write_text("batch_size: 4\nweights: {q1_torque_length: true, wrench_margin: 10.0}\n"
                      "refine_weights: {q1_torque_length: true, wrench_margin: 10.0}\n")
    out = tmp_path / "graspem"
    args = ["--objects", "cube", "--num", "1", "--out", str(out), "--config", str(config),
            "--steps", "5", "--refine-steps", "2", "--max-batches", "1"]
    assert synthesize_app.main(args) == 0
    assert json.loads((out / "summary.json").read_text())["raw"] == 4
    config.write_text("weights: {no_such_weight: 1.0}\n")
    assert synthesize_app.main(args) == 2
    err = capsys.readouterr().err
    assert "no_such_weight" in err and "Traceback" not in err


def test_initial_fingers_point_the_requested_way(hand, objects):
    """finger_direction: the fingers start within the spread of the wanted heading."""
    from mgdrake.grasp.synthesis import _InitialStates
    from mgdrake.hand.rotation import MatrixFromRot6d
    config = SynthesisConfig(batch_size=256, finger_direction=[1.0, 0.0], finger_spread_deg=45)
    _, r6, _, _ = _InitialStates(hand, objects, config, torch.Generator().manual_seed(0))
    fingers = MatrixFromRot6d(r6)[:, :, 2]  # the palm frame's +z points along the fingers
    horizontal = fingers[:, :2].norm(dim=-1) > 0.3
    heading = torch.rad2deg(torch.atan2(fingers[:, 1], fingers[:, 0]))[horizontal]
    assert horizontal.float().mean() > 0.5 and heading.abs().max() <= 45.0 + 1e-3
    free = _InitialStates(hand, objects, SynthesisConfig(batch_size=256),
                          torch.Generator().manual_seed(0))[1]
    fingers = MatrixFromRot6d(free)[:, :, 2]
    assert torch.rad2deg(torch.atan2(fingers[:, 1], fingers[:, 0])).abs().max() > 90


def test_an_interrupt_inside_a_shard_write_leaves_a_consistent_directory(tmp_path,
                                                                          monkeypatch):
    """The signal can land between a shard's rename and its manifest entry (with one
    worker the write runs in the app's process): the app adopts that shard before its
    summary, so the directory verifies and the summary counts what it holds."""
    import mgdrake.dataset.store as dataset

    write_manifest, calls = dataset._WriteManifest, []

    def InterruptedSecondWrite(out_dir, manifest):
        calls.append(1)
        if len(calls) == 2:  # the second task's shard is on disk, its entry is not
            raise KeyboardInterrupt
        write_manifest(out_dir, manifest)

    monkeypatch.setattr(dataset, "_WriteManifest", InterruptedSecondWrite)
    out = tmp_path / "graspem"
    handler = signal.getsignal(signal.SIGTERM)
    assert synthesize_app.main(["--objects", "cube", "--num", "100000", "--out", str(out),
                                "--batch-size", "4", "--steps", "5", "--refine-steps",
                                "2"]) == 130
    # SIGTERM is ignored only while the summary is written: a caller (or a child it starts
    # later, which would inherit SIG_IGN) gets its own handler back.
    assert signal.getsignal(signal.SIGTERM) is handler
    assert VerifyDataset(out)["tasks"] == 2
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["raw"] == 4 * 2
    assert summary["accepted"] == sum(len(b) for b in ReadDataset(out))


def test_app_stopped_by_sigterm_keeps_its_shards_and_summary(tmp_path):
    """The way a background run is stopped: finished shards stay, summary.json describes
    them and the exit status says it was interrupted (resuming is tested above)."""
    import datetime
    import subprocess
    import sys
    import time

    out = tmp_path / "graspem"
    command = [sys.executable, str(mgdrake.REPO_ROOT / "apps" / "synthesize.py"),
               "--objects", "cube", "--num", "100000", "--out", str(out), "--batch-size", "4",
               "--steps", "5", "--refine-steps", "2"]
    started = time.time()
    app = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (
                (out / "manifest.json").exists() and VerifyDataset(out)["tasks"] >= 2):
            time.sleep(0.2)
        app.send_signal(signal.SIGTERM)
        stdout, _ = app.communicate(timeout=60)
    finally:
        app.kill()
    assert app.returncode == 130
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["accepted"] == sum(len(b) for b in ReadDataset(out))
    assert summary["raw"] == 4 * VerifyDataset(out)["tasks"]  # 4 chains per task
    assert json.loads(stdout.strip().splitlines()[-1])["interrupted"] is True
    # Stamped like every raw file: this checkout's commit, the machine and its load at the
    # start, the date and the command that wrote it.
    stamp = summary["provenance"]
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=mgdrake.REPO_ROOT,
                          capture_output=True, text=True).stdout.strip()
    assert stamp["commit"] == head and isinstance(stamp["dirty"], bool)
    assert stamp["machine"]["cores"] >= 1 and len(stamp["machine"]["load_at_start"]) == 3
    assert "apps/synthesize.py" in stamp["command"] and "--num 100000" in stamp["command"]
    assert abs(datetime.datetime.fromisoformat(stamp["date"]).timestamp() - started) < 60
