"""A process that renders the cameras and then uses torch's optimisers does not crash.

Mesa's llvmpipe (the headless renderer) and triton (imported lazily by torch) each load an
LLVM; triton after Mesa segfaulted (``systems/cameras.py`` loads triton first). A crash kills
the interpreter, so the sequence runs in a child process.
"""

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import torch
    from mgdrake.scene import SampleTabletopScene
    from mgdrake.station import Scenario
    from systems.lifting_station import LoadLiftingStationConfig, MakeLiftingStation
    config = LoadLiftingStationConfig("WithCameras")
    config.station = Scenario(hand="floating", scene=SampleTabletopScene(["cube"], seed=0))
    station = MakeLiftingStation(config)
    image = station.GetOutputPort("camera0.rgb_image").Eval(station.CreateDefaultContext())
    assert image.width() > 0
    torch.optim.Adam([torch.zeros(2, requires_grad=True)])
    print("survived")
""")


def test_rendering_then_an_optimizer_does_not_crash():
    result = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "survived" in result.stdout
