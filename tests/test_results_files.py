"""Every raw JSON that ``benchmarks/RESULTS.md`` names is in the repository and parses; the
ones written since the project stamps its files say where they came from.

A raw file is named in RESULTS as inline code: ``benchmarks/NAME.json``, a path under
``benchmarks/data/``, a bare name of a file in ``benchmarks/``, or a folder's files
(``{a,b}`` alternatives and ``*`` patterns, each of which must match). Commands (code with a
space, and fenced blocks) name the files they write, not committed ones, and are skipped;
so are the few names below, which RESULTS uses for files that are not results.
"""

import glob
import itertools
import json
import re
import subprocess
from pathlib import Path

import pytest

import mgdrake

RESULTS = mgdrake.REPO_ROOT / "benchmarks" / "RESULTS.md"
# Where a name in RESULTS is looked for, in order.
SEARCH_DIRS = (mgdrake.REPO_ROOT, mgdrake.REPO_ROOT / "benchmarks")
NOT_RESULT_FILES = {
    "summary.json": "what apps/synthesize.py writes in a dataset directory, named generically",
    "labels/NAME.json": "a name pattern for the files of an uncommitted run directory",
    "data/graspem/summary.json": "the dataset's own, outside the repository (RESULTS says "
                                 "which copy is committed, and that the earlier one was lost)",
}
# The commit that added mgdrake/provenance.py: raw files added after it must be stamped.
STAMPED_SINCE = "882ace3"
STAMP_FIELDS = ("commit", "dirty", "machine", "date")
# Raw files written after it by apps and evaluations that did not stamp yet; RESULTS gives
# each one's commit beside its figure.
UNSTAMPED = {
    "benchmarks/pregrasp_diffusion_q1ddg_2026-12-21.json",
    "benchmarks/data/replay/default_run_2026-12-21.json",
    "benchmarks/data/replay/default_replay_2026-12-21.json",
    "benchmarks/data/main_job_determinism_2026-12-21/saved_run1.json",
    "benchmarks/data/main_job_determinism_2026-12-21/saved_run2.json",
    "benchmarks/data/main_job_determinism_2026-12-21/full_run1.json",
    "benchmarks/data/main_job_determinism_2026-12-21/full_run2.json",
    "benchmarks/data/graspem_summary.json",  # apps/synthesize.py's, from before it stamped
    # The object split's manifest, written before objects/make_procedural.py stamped its
    # runs (it records the source archive's sha256 and the command).
    "objects/ood_procedural/provenance.json",
    # The released code's timings: facts measured elsewhere, with their source inside.
    "benchmarks/data/release_timing.json",
    # The main job of b3fd95a timed beside today's, by that tree's app (it wrote no stamp).
    "benchmarks/data/main_job_2026-12-23/run_b3fd95a.json",
}


def _Expand(name: str) -> list[str]:
    """``a_{x,y}.json`` -> ``a_x.json``, ``a_y.json`` (every brace group)."""
    parts = re.split(r"\{([^{}]*)\}", name)
    choices = [[p] if i % 2 == 0 else p.split(",") for i, p in enumerate(parts)]
    return ["".join(c) for c in itertools.product(*choices)]


def NamedRawFiles() -> list[str]:
    """The JSON names RESULTS gives as inline code outside commands, in order of appearance."""
    text = re.sub(r"```.*?```", "", RESULTS.read_text(), flags=re.DOTALL)
    names = []
    for span in re.findall(r"`([^`\s]+\.json)`", text):
        if span not in NOT_RESULT_FILES and span not in names:
            names.append(span)
    return names


def Resolve(name: str) -> list[Path]:
    """The committed files a name in RESULTS stands for (empty: none)."""
    for directory in SEARCH_DIRS:
        matches = [sorted(glob.glob(str(directory / pattern))) for pattern in _Expand(name)]
        if all(matches):  # every alternative matched here
            return [Path(p) for found in matches for p in found]
    return []


def _AddedAfterStamping(path: Path) -> bool:
    """Whether git added the file in ``STAMPED_SINCE`` or after it (False without that
    history, e.g. in a shallow clone)."""
    run = subprocess.run(["git", "log", "--diff-filter=A", "--format=%H", "--", str(path)],
                         cwd=mgdrake.REPO_ROOT, capture_output=True, text=True)
    added = run.stdout.split()
    if run.returncode != 0 or not added:
        return False  # not committed yet: checked when it is
    since = subprocess.run(["git", "merge-base", "--is-ancestor", STAMPED_SINCE, added[-1]],
                           cwd=mgdrake.REPO_ROOT, capture_output=True)
    return since.returncode == 0


def _Stamp(data) -> dict:
    """The provenance fields of a raw file: its ``provenance`` entry, or its top level."""
    if isinstance(data, dict) and isinstance(data.get("provenance"), dict):
        return data["provenance"]
    return data if isinstance(data, dict) else {}


def test_results_names_raw_files():
    names = NamedRawFiles()
    assert len(names) > 50  # the parse found RESULTS' references (there are about 80)
    assert "benchmarks/bench_transfer_2026-12-21.json" in names


@pytest.mark.parametrize("name", NamedRawFiles())
def test_each_named_raw_file_exists_and_parses(name):
    files = Resolve(name)
    assert files, (f"RESULTS names {name}, which is not in the repository; commit it under "
                   "benchmarks/ or say in RESULTS that it was not kept")
    for path in files:
        data = json.loads(path.read_text())
        relative = path.relative_to(mgdrake.REPO_ROOT).as_posix()
        if relative not in UNSTAMPED and _AddedAfterStamping(path):
            missing = [f for f in STAMP_FIELDS if f not in _Stamp(data)]
            assert not missing, f"{relative} lacks {missing}"
