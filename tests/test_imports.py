"""Import order: every mgdrake module loads in a fresh interpreter, in any order with open3d."""

import subprocess
import sys

import pytest

MODULES = ["mgdrake.objects", "mgdrake.scene", "mgdrake.station", "mgdrake.hand.hand_model",
           "mgdrake.planning.ik", "mgdrake.planning.reach", "mgdrake.planning.execute",
           "mgdrake.grasp.energy", "mgdrake.grasp.metrics", "mgdrake.grasp.proposals",
           "mgdrake.dataset.synthesis_tasks", "mgdrake.objects.resting"]


@pytest.mark.parametrize("module", MODULES)
def test_module_then_open3d_imports(module):
    # coacd loaded before open3d breaks open3d's import (std::bad_cast); mgdrake guards it.
    code = f"import {module}; import open3d; import pydrake.all"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
