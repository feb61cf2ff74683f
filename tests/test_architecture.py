"""The architecture of docs/ARCHITECTURE.md holds: layers never climb, no module-level cycles,
and tests import the apps without touching ``sys.path``."""

import re
import subprocess
import sys
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def test_the_layers_contract_is_kept():
    # pyproject.toml's [tool.importlinter] contract, checked by import-linter itself.
    result = subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=ROOT, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "1 kept, 0 broken" in result.stdout


def test_no_two_modules_import_each_other():
    # Imports for type annotations only (``if TYPE_CHECKING:``) do not run: not a cycle.
    graph = grimp.build_graph("mgdrake", "systems", cache_dir=None,
                              exclude_type_checking_imports=True)
    cycles = sorted({tuple(sorted((a, b))) for a in graph.modules
                     for b in graph.find_modules_directly_imported_by(a)
                     if a in graph.find_modules_directly_imported_by(b)})
    assert cycles == []


def test_no_test_touches_sys_path():
    offenders = [p.name for p in (ROOT / "tests").glob("*.py")
                 if p.name != Path(__file__).name
                 and re.search(r"sys\.path\.(insert|append)", p.read_text())]
    assert offenders == []
