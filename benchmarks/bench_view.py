"""Time and size of ``nfmp view`` recordings of trained runs, and how long the web viewer takes to show one.

    python benchmarks/bench_view.py --run RUN --data TEST [--scale 200] [--browser] [--out /tmp/bench_view]

Predicts every scene of TEST with RUN once (timed apart: that is TTO, not recording), then writes the recording
(timed: what ``nfmp view`` adds) and prints its size. ``--scale N`` also records a set of N scenes made by repeating
TEST's records under new names (the prediction of 200 scenes is not what is measured). ``--browser`` serves each
recording and measures, in headless Chromium (Playwright), the time from opening the page to a settled screenshot
and from clicking the second scene's tab to the next settled one.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from nfmp.data import load_dataset
from nfmp.eval.statistics import machine
from nfmp.methods import load_method
from nfmp.view.content import run_content
from nfmp.view.recording import write_recording


def tabs_shown(shot: np.ndarray) -> bool:
    """Whether the viewer draws the recording's scene tabs (their names in the strip above the views): the
    recording's blueprint and data have arrived; an empty recording leaves the strip blank."""
    return shot[40:60, 200:980].std() > 20


def settle(page, path: Path, limit: float = 300.0) -> tuple[float, float]:
    """Seconds until the scene tabs are drawn, and until two screenshots a quarter of a second apart are equal
    below the top bar as well (the recording has arrived and the timeline stopped playing)."""
    from PIL import Image

    started, previous, tabs = time.monotonic(), None, float("nan")
    while time.monotonic() - started < limit:
        page.screenshot(path=str(path))
        shot = np.asarray(Image.open(path).convert("L"), dtype=np.float64)
        if tabs_shown(shot) and np.isnan(tabs):
            tabs = time.monotonic() - started
        if previous is not None and tabs_shown(shot) and np.array_equal(shot[40:], previous[40:]):
            return tabs, time.monotonic() - started
        previous = shot
        time.sleep(0.25)
    return tabs, float("nan")


def browse(recording: Path, port: int, out: Path) -> tuple[float, float, float]:
    """Serve ``recording`` as ``nfmp view --serve`` does; the seconds from opening the page to the scene tabs and to
    a settled page, and from clicking the second scene's tab to a settled page."""
    from playwright.sync_api import sync_playwright

    server = subprocess.Popen(
        [sys.executable, "-c", f"from pathlib import Path; from nfmp.view.recording import serve_recording; serve_recording(Path({str(recording)!r}), {port})"],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        url = next(m.group(1) for line in server.stdout if (m := re.search(r"on this machine: (\S+)", line)))
        with sync_playwright() as driver:
            browser = driver.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"])
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url)
            tabs, loaded = settle(page, out / f"{recording.stem}_loaded.png")
            page.mouse.click(350, 50)  # the second scene's tab
            clicked = settle(page, out / f"{recording.stem}_tab.png")[1]
            browser.close()
        return tabs, loaded, clicked
    finally:
        server.terminate()
        server.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--scale", type=int, default=0)
    parser.add_argument("--browser", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_view"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    print(machine("cpu"))
    started = time.perf_counter()
    content = run_content(load_method(args.run), args.run, load_dataset(args.data))
    print(f"{len(content.scenes)} scenes predicted in {time.perf_counter() - started:.1f} s")
    recordings = [(content, args.out / "test.rrd")]
    if args.scale:
        copies = [dataclasses.replace(r, name=f"{r.name}_{k}") for k in range(-(-args.scale // len(content.scenes))) for r in content.scenes][: args.scale]
        recordings.append((dataclasses.replace(content, scenes=copies), args.out / f"scaled_{args.scale}.rrd"))
    for view, path in recordings:
        started = time.perf_counter()
        write_recording(view, path)
        print(f"{len(view.scenes)} scenes recorded in {time.perf_counter() - started:.2f} s: {path} {path.stat().st_size / 1e6:.2f} MB")
        if args.browser:
            tabs, loaded, clicked = browse(path, 9400 + len(view.scenes) % 100, args.out)
            print(f"  browser: scene tabs drawn {tabs:.1f} s after opening, settled after {loaded:.1f} s; {clicked:.1f} s from clicking the second tab to a settled page")


if __name__ == "__main__":
    main()
