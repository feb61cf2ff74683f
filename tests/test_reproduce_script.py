"""``benchmarks/reproduce.sh``: each table's dry run names scripts and inputs that exist and
writes nothing, and an unknown table is refused with the usage line."""

import re
import shlex
import subprocess

import pytest

import mgdrake

SCRIPT = mgdrake.REPO_ROOT / "benchmarks" / "reproduce.sh"


def _DryRun(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], cwd=mgdrake.REPO_ROOT,
                          capture_output=True, text=True, timeout=60)


def _Commands(stdout: str) -> list[list[str]]:
    """The commands a run prints, each as ``NAME: $ COMMAND``, split as the shell would."""
    return [shlex.split(line.split(": $ ", 1)[1]) for line in stdout.splitlines()
            if ": $ " in line]


@pytest.mark.parametrize("table,runs", [("main-job", 3), ("lift", 2), ("syn-pl", 1)])
def test_a_dry_run_names_what_exists_and_writes_nothing(table, runs):
    run = _DryRun("--dry-run", table)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=mgdrake.REPO_ROOT,
                          capture_output=True, text=True).stdout.strip()
    assert lines[0].startswith(f"commit {head}") and "load average" in lines[1]
    out = re.search(r"^output: (\S+)", run.stdout, flags=re.M).group(1)
    assert out.startswith(f"benchmarks/data/reproduce/{table}_")
    assert not (mgdrake.REPO_ROOT / out).exists()
    commands = _Commands(run.stdout)
    assert len(commands) == runs
    for command in commands:
        scripts = [a for a in command if a.endswith(".py")]
        assert len(scripts) == 1 and scripts[0].split("/")[0] in ("apps", "benchmarks")
        assert (mgdrake.REPO_ROOT / scripts[0]).is_file(), scripts[0]
        for i, arg in enumerate(command):
            if arg == "--pregrasps":
                assert (mgdrake.REPO_ROOT / command[i + 1]).exists(), command[i + 1]
        # Every output goes into the run's own directory.
        assert any(a.startswith(out) for a in command)
    assert f"raw outputs: {out}" in run.stdout and "compare: " in run.stdout


def test_an_unknown_table_is_refused_with_the_usage():
    run = _DryRun("--dry-run", "main_job")
    assert run.returncode != 0 and run.stdout == ""
    assert "unknown table 'main_job'" in run.stderr
    assert "usage: benchmarks/reproduce.sh [--dry-run] TABLE" in run.stderr
    assert all(table in run.stderr for table in ("main-job", "lift", "syn-pl"))
