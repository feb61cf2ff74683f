"""The README's Python examples run as written (from the repository root, as a user would)."""

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
# Examples that name a file the reader brings (a mesh of their own) are shown, not run.
RUNNABLE = [b for b in BLOCKS if "/path/to/" not in b]


def test_the_readme_has_examples():
    assert len(RUNNABLE) >= 4


@pytest.mark.parametrize("index", range(len(RUNNABLE)))
def test_a_readme_example_runs(index, monkeypatch):
    monkeypatch.chdir(ROOT)
    namespace = {"__name__": f"readme_example_{index}"}
    exec(compile(RUNNABLE[index], f"README.md example {index}", "exec"), namespace)
    # Each example ends with what it computed: the run must have produced it.
    if "RunPipeline" in RUNNABLE[index]:
        assert namespace["report"].stage == "done"
    if "lift_heights" in RUNNABLE[index]:
        assert len(namespace["heights"]) == 2
    assert os.getcwd() == str(ROOT)
