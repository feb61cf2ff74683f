"""An episode's Diagram is freed after use (the lifting systems keep no element references).

A LeafSystem that holds references to bodies, joints, actuators or frames of a plant inside a
sub-diagram keeps its whole Diagram alive through keep-alive links that Python's cycle
collector cannot see; every episode leaked 3.7 MB that way (17.7 GB over a 406 k-step PPO run).
"""

import gc
import weakref
from pathlib import Path

import pytest
import torch

import mgdrake.learning.rollout as rollout
from mgdrake.learning.ppo import PpoTrainConfig, RolloutConfig
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.lifting.policy import LiftPolicy, PolicyConfig, PolicyWeights
from systems.lift_episode import BuildEpisode, EpisodeTask

FIXTURE = Path(__file__).parent / "data" / "pregrasps_small.yaml"
torch.set_num_threads(1)


def _Freed(ref) -> bool:
    gc.collect()
    return ref() is None


@pytest.mark.parametrize("controller", ["model_based", "squeeze"])
def test_a_controller_episode_is_freed(pregrasp, controller):
    task = EpisodeTask(pregrasp=pregrasp, controller=LiftControllerConfig(controller=controller),
                       perturbation=Perturbation.Identity(len(pregrasp.scene.objects)))
    episode = BuildEpisode(task)
    ref = weakref.ref(episode.diagram)
    del episode
    assert _Freed(ref)


def test_a_residual_policy_rollout_episode_is_freed(pregrasp, monkeypatch):
    built = []

    def Build(*args, **kwargs):
        episode = BuildEpisode(*args, **kwargs)
        built.append(weakref.ref(episode.diagram))
        return episode

    monkeypatch.setattr(rollout, "BuildEpisode", Build)
    config = PpoTrainConfig(policy=PolicyConfig(hidden_sizes=[16], residual=True),
                            rollout=RolloutConfig(pregrasps=str(FIXTURE), episode_s=0.1),
                            num_workers=1)
    worker = rollout.RolloutWorker(config, seed=0, pregrasps=[pregrasp])
    batch = worker.Collect(PolicyWeights(LiftPolicy(config.policy)), steps=1, seed=0)
    assert len(batch) > 0 and len(built) == 1
    assert _Freed(built[0])
