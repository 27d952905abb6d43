"""``nfmp view --serve`` in a real browser: headless Chromium (Debian's ``chromium``, driven by Playwright's Python
API) opens the served page, waits for the web viewer to draw the recording and compares the screenshot with the
viewer's own start page. Skipped where Chromium or Playwright is absent (``apt-get install -y chromium`` and ``pip
install playwright``; Playwright's own browser download is not needed); README "Looking at a run" says how to run it (make test-browser).
47-64 s on 2 busy cores (AMD EPYC, 2026-12-18), most of it the viewer's WebAssembly under the software rasteriser."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = os.environ.get("NFMP_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium browser (apt-get install -y chromium, or set NFMP_CHROMIUM)")
playwright = pytest.importorskip("playwright.sync_api", reason="no playwright (pip install playwright)")
pytest.importorskip("rerun")

from nfmp.data import write_dataset  # noqa: E402
from nfmp.data.synthetic import grid_dataset  # noqa: E402

LOAD_SECONDS = 90


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def settled_screenshot(page, path: Path, ready=lambda shot: True) -> np.ndarray:
    """The page's screenshot, as a grey image, once it is ``ready`` and two taken half a second apart are equal below
    the top bar (where the viewer counts a stream's latency up)."""
    from PIL import Image

    started, previous = time.monotonic(), None
    while time.monotonic() - started < LOAD_SECONDS:
        page.screenshot(path=str(path))
        shot = np.asarray(Image.open(path).convert("L"), dtype=np.float64)
        if previous is not None and shot.std() > 10 and ready(shot) and np.array_equal(shot[40:], previous[40:]):
            return shot
        previous = shot
        time.sleep(0.5)
    raise AssertionError(f"the page did not settle in {LOAD_SECONDS} s")


def tabs_shown(shot: np.ndarray) -> bool:
    """Whether the viewer draws the recording's scene tabs (their names in the strip above the views, 1280x800): its
    blueprint and data have arrived (an empty recording leaves the strip blank)."""
    return shot[40:60, 200:980].std() > 20


def test_the_served_recording_loads_in_a_headless_browser(tmp_path):
    data = tmp_path / "data"
    write_dataset(grid_dataset(2, robot=True), data)
    port = free_port()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    server = subprocess.Popen([sys.executable, "-m", "nfmp", "view", str(data), "--serve", "--port", str(port)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        url = None
        for line in server.stdout:
            found = re.search(r"on this machine: (\S+)", line)
            if found:
                url = found.group(1)
                break
        assert url is not None and url.startswith(f"http://localhost:{port}/?url=")
        with playwright.sync_playwright() as driver:
            browser = driver.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"])
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(f"http://localhost:{port}/")
            empty = settled_screenshot(page, tmp_path / "empty.png")
            started = time.monotonic()
            page.goto(url)
            shown = settled_screenshot(page, tmp_path / "shown.png", tabs_shown)
            seconds = time.monotonic() - started
            browser.close()
        assert shown.std() > 20, "the viewer's page is blank"
        assert not tabs_shown(empty) and np.abs(shown - empty).mean() > 5, "the page with the recording looks like the viewer without it"
        print(f"recording shown in {seconds:.1f} s")
    finally:
        server.terminate()
        server.wait(timeout=10)
