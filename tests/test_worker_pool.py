"""Workers of a ``SpawnedPool`` end when their parent is killed, and run initializers."""

import os
import signal
import subprocess
import sys
import textwrap
import time

from mgdrake.worker_pool import SpawnedPool


def _Pid(_: int) -> int:
    return os.getpid()


def _Marked(_: int) -> str:
    return os.environ.get("MGDRAKE_TEST_MARK", "")


def _Mark(value: str) -> None:
    os.environ["MGDRAKE_TEST_MARK"] = value


def test_pool_runs_tasks_in_other_processes_with_the_initializer():
    with SpawnedPool(max_workers=2, initializer=_Mark, initargs=("set",)) as pool:
        assert os.getpid() not in set(pool.map(_Pid, range(4)))
        assert set(pool.map(_Marked, range(4))) == {"set"}


def _Alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (dead, not yet reaped) counts as ended.
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


def test_workers_end_when_the_parent_is_killed(tmp_path):
    pid_file = tmp_path / "worker.pid"
    script = tmp_path / "parent.py"
    # A file, not ``-c``: spawned workers re-import the parent's main module to find Work.
    script.write_text(textwrap.dedent(f"""
        import os, time
        from mgdrake.worker_pool import SpawnedPool
        def Work(path):
            open(path, "w").write(str(os.getpid()))
            time.sleep(600)
        if __name__ == "__main__":
            pool = SpawnedPool(max_workers=1)
            pool.submit(Work, {str(pid_file)!r})
            time.sleep(600)
        """))
    parent = subprocess.Popen([sys.executable, str(script)])
    try:
        deadline = time.time() + 60
        while not (pid_file.exists() and pid_file.read_text()) and time.time() < deadline:
            time.sleep(0.1)
        worker = int(pid_file.read_text())
        assert _Alive(worker)
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.time() + 10
        while _Alive(worker) and time.time() < deadline:
            time.sleep(0.1)
        assert not _Alive(worker)
    finally:
        parent.kill()


def _Sleep(seconds: float) -> int:
    time.sleep(seconds)
    return os.getpid()


def test_terminate_ends_running_tasks_at_once():
    pool = SpawnedPool(max_workers=1)
    worker = pool.submit(_Pid, 0).result()
    pool.submit(_Sleep, 600)
    start = time.time()
    pool.Terminate()
    assert time.time() - start < 30 and not _Alive(worker)
