"""apps/show_scene.py writes an offline Meshcat page and fails cleanly on bad input."""

import base64
import re
from pathlib import Path

from conftest import LoadApp

show_scene = LoadApp("show_scene")


def test_writes_html_of_sampled_scene(tmp_path: Path, capsys):
    out = tmp_path / "scene.html"
    assert show_scene.main(["--objects", "duck,cube", "--seed", "2", "--html", str(out),
                            "--duration", "0.05"]) == 0
    # The page embeds its Meshcat commands as base64 msgpack data URLs.
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)',
                       out.read_text())
    commands = b"".join(base64.b64decode(b) for b in blobs)
    for path in (b"/drake/visualizer/shadow_hand/palm", b"/drake/visualizer/duck",
                 b"/drake/visualizer/cube", b"/drake/visualizer/table"):
        assert path in commands, path
    assert "wrote" in capsys.readouterr().out


def test_bad_input_exits_with_a_clear_message(tmp_path: Path, capsys):
    assert show_scene.main(["--objects", "teapot", "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert "teapot" in err and "Traceback" not in err
    assert not (tmp_path / "x.html").exists()
