r"""Draw docs/figures/rerun_arm2_reach.png: the Rerun web viewer on an arm2-reach rollout.

Needs Chromium and playwright outside the project's environment (neither is a dependency):

    apt-get install -y chromium
    python3 -m venv /tmp/pw && /tmp/pw/bin/pip install 'playwright==1.65.*'
    .venv/bin/dacph train --task arm2-reach --method oracle --episodes 1 --out /tmp/rrd \
        --name oracle
    .venv/bin/dacph view /tmp/rrd/oracle/rollouts/oracle_eval00_seed10000.rrd --web &
    /tmp/pw/bin/python docs/figures/rerun_screenshot.py

Headless Chromium renders the viewer with its software rasterizer, slowly: the screenshot is
taken after the viewer has loaded and played the recording (about a minute on 2 cores).
"""
from __future__ import annotations

import base64
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

URL = "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy"
OUT = Path(__file__).resolve().parent / "rerun_arm2_reach.png"


def main(wait_s: float = 75.0) -> Path:
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path="/usr/bin/chromium", headless=True,
            args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--ignore-gpu-blocklist", "--no-sandbox"])
        page = browser.new_page(viewport={"width": 1600, "height": 900})
        page.goto(URL)
        time.sleep(wait_s)
        # CDP's capture does not wait for an animation frame, which the software renderer is
        # too slow to give within playwright's screenshot timeout
        shot = page.context.new_cdp_session(page).send("Page.captureScreenshot", {"format": "png"})
        OUT.write_bytes(base64.b64decode(shot["data"]))
        browser.close()
    return OUT


if __name__ == "__main__":
    print(main())
