"""The Meshcat recording of plan_and_lift opens offline in a headless browser and draws."""

import subprocess
from pathlib import Path

from conftest import LoadApp
from system_requirements import ChromiumPath

plan_and_lift = LoadApp("plan_and_lift")

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"


def test_the_recorded_episode_renders_offline_in_chromium(tmp_path):
    chromium = ChromiumPath()  # skipped without it, with the reason; a failure in CI
    html = tmp_path / "run.html"
    assert plan_and_lift.main(["--pregrasps", str(FIXTURE), "--no-cameras", "--html",
                               str(html)]) == 0
    # No network: the page must carry everything it needs; three.js then creates its canvas.
    dom = subprocess.run(
        [chromium, "--headless=new", "--no-sandbox", "--disable-gpu",
         "--proxy-server=127.0.0.1:9", "--virtual-time-budget=8000", "--dump-dom",
         html.as_uri()], capture_output=True, text=True, timeout=120).stdout
    assert 'data-engine="three.js' in dom
