"""The executors without Ray: the local one keeps today's behaviour, and asking for Ray where
it is not installed is one clear error in every app that takes ``--ray-address``."""

import os
import sys

import pytest

from conftest import PREGRASPS_SMALL, LoadApp
from mgdrake.executor import LOCAL_RAY, ExecutorError, LocalExecutor
from mgdrake.make_executor import MakeExecutor


def _Pid(_: int) -> int:
    return os.getpid()


def test_the_local_executor_runs_one_worker_here_and_more_in_spawned_processes():
    with MakeExecutor(workers=1) as executor:
        assert isinstance(executor, LocalExecutor)
        assert list(executor.Map(_Pid, range(3))) == [os.getpid()] * 3
    with MakeExecutor(workers=2) as executor:
        assert executor.workers == 2
        pids = list(executor.Map(_Pid, range(4), chunksize=2))
        assert len(pids) == 4 and os.getpid() not in pids


@pytest.mark.parametrize("app, argv", [
    ("synthesize", ["--objects", "cube", "--num", "1", "--out", "OUT"]),
    ("evaluate", ["--lift", "--pregrasps", str(PREGRASPS_SMALL), "--out", "OUT"]),
    ("train_policy", ["--out", "OUT"]),
])
def test_missing_ray_is_one_clear_error(monkeypatch, tmp_path, capsys, app, argv):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(ExecutorError, match=r"needs ray.*mgdrake\[ray\]"):
        MakeExecutor(workers=1, ray_address=LOCAL_RAY)
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    assert LoadApp(app).main([*argv, "--ray-address", LOCAL_RAY]) == 2
    assert f"{app}: error: --ray-address local needs ray" in capsys.readouterr().err
