"""Rollout workers as Ray actors (``--ray-address local``): the same transitions as local ones.

The Ray test is skipped when ray is not installed (it is the optional extra
``mgdrake[ray]``).
"""

import importlib.util
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from mgdrake.executor import LOCAL_RAY, ExecutorError
from mgdrake.learning.ppo import PpoConfig, PpoTrainConfig, RolloutConfig
from mgdrake.learning.rollout import MakeWorkerPool, RayWorkerPool
from mgdrake.learning.train_ppo import Train
from mgdrake.lifting.policy import PolicyConfig
from mgdrake.ray_executor import ImportRay

FIXTURE = str(Path(__file__).parent / "data" / "pregrasps_small.yaml")
torch.set_num_threads(1)


def _Config() -> PpoTrainConfig:
    return PpoTrainConfig(policy=PolicyConfig(hidden_sizes=[16]),
                          ppo=PpoConfig(minibatch_size=4, epochs=1),
                          rollout=RolloutConfig(pregrasps=FIXTURE, episode_s=0.1),
                          steps_per_iteration=5, num_workers=1, iterations=2)


def test_missing_ray_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(ExecutorError, match=r"needs ray.*mgdrake\[ray\]"):
        MakeWorkerPool(config=_Config(), ray_address=LOCAL_RAY)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                    reason="ray is not installed (optional: pip install 'mgdrake[ray]')")
def test_ray_actors_train_exactly_like_the_local_worker(tmp_path):
    ray = ImportRay(LOCAL_RAY)  # loopback only, as the pool's own "local" start
    ray.init(num_cpus=1, include_dashboard=False)
    try:
        assert ray.util.get_node_ip_address() == "127.0.0.1"  # nothing listens outside
        with MakeWorkerPool(config=_Config(), ray_address=LOCAL_RAY) as pool:
            assert isinstance(pool, RayWorkerPool)
        assert ray.is_initialized()  # a running instance is used, not stopped
        Train(config=_Config(), out_dir=tmp_path / "ray", ray_address=LOCAL_RAY,
              log=lambda line: None)
    finally:
        ray.shutdown()
    Train(config=_Config(), out_dir=tmp_path / "local", log=lambda line: None)
    for name in ("policy.safetensors", "log.csv"):
        assert (tmp_path / "ray" / name).is_file()
    trained = {run: load_file(tmp_path / run / "policy.safetensors") for run in ("ray", "local")}
    for key, value in trained["local"].items():  # same transitions, so the same updates
        torch.testing.assert_close(trained["ray"][key], value, rtol=0, atol=0)
