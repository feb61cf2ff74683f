"""``apps/train_diffusion.py`` killed with SIGKILL mid-run, then run again: the same weights.

A tiny model on a tiny Grasp'Em directory (proxy grasps) trains as it does from a shell.
Killed once its first checkpoint is on disk, the same command resumes from that checkpoint
and ends with exactly the weights (the EMA weights the sampler loads) of an uninterrupted
run: the optimiser state and the data order resume with the model.
"""

import subprocess
import sys

import pytest
import torch
from kill_app import SigkillWhen
from safetensors.torch import load_file
from test_diffusion_training import TinyConfig

import mgdrake
from mgdrake.dataset.store import WriteShard
from mgdrake.diffusion import checkpoint
from mgdrake.diffusion.toy_data import ToyGraspBatch

STEPS, CHECKPOINT_EVERY = 400, 50


@pytest.fixture(scope="module")
def command(tmp_path_factory):
    """The app's command line for an output directory."""
    root = tmp_path_factory.mktemp("train")
    for k, objects in enumerate((["duck", "cube"], ["pear"])):
        WriteShard(root / "data", f"toy_{k}", ToyGraspBatch(objects, 6, seed=k + 1))
    config = root / "tiny.yaml"
    config.write_text(TinyConfig(steps=STEPS, checkpoint_every=CHECKPOINT_EVERY).to_yaml())

    def Command(out):
        return [sys.executable, str(mgdrake.REPO_ROOT / "apps" / "train_diffusion.py"),
                "--data", str(root / "data"), "--config", str(config), "--out", str(out),
                "--threads", "1"]
    return Command


def _Step(out) -> int:
    try:
        state = checkpoint.ReadState(out)
    except (OSError, ValueError):
        return 0
    return int(state["step"]) if state else 0


def test_killed_training_resumes_to_the_uninterrupted_weights(command, tmp_path):
    reference = tmp_path / "uninterrupted"
    run = subprocess.run(command(reference), capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr

    out = tmp_path / "killed"
    SigkillWhen(command(out), lambda: _Step(out) >= 1)  # once a checkpoint is on disk
    stopped = _Step(out)
    assert 0 < stopped < STEPS and stopped % CHECKPOINT_EVERY == 0

    again = subprocess.run(command(out), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"resuming at step {stopped}" in again.stderr
    assert _Step(out) == STEPS
    expected = load_file(reference / "weights.safetensors")
    resumed = load_file(out / "weights.safetensors")
    assert resumed.keys() == expected.keys()
    for name, tensor in expected.items():
        assert torch.equal(resumed[name], tensor), f"{name}: not the uninterrupted run's weights"
