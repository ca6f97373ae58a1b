"""Screenshots of the editor's panels (fog, bokeh, star, depth) in real headless Chromium.

Run as ``.venv/bin/python benchmarks/editor_screenshots.py`` (``--out DIR``, default
``docs/img/editor``). Starts ``stereofx edit`` on the Motorcycle pair (ground-truth
disparity, holes filled by the scanline refinement) — and, for the star panel, on a night
version of it (pixels ≥ ½ in every channel clipped to 1, the rest ×0.08, as the star
gallery) — drives the page like a user (sliders, brush stroke, arc handles, scribbles,
focus click) and saves one PNG per panel.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-quic"]
TOKEN = "screenshot-token-0123456789"


def _start(folder: Path, port: int):
    cmd = [sys.executable, "-m", "stereofx.cli", "edit", "im0.png", "im1.png", "--disparity", "disp0GT.pfm",
           "--refine", "scanline", "--port", str(port), "--out", str(folder / "export"), "--token", TOKEN]
    proc = subprocess.Popen(cmd, cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "STEREOFX_QUIET": "1", "PYTHONPATH": str(ROOT)})
    line = proc.stdout.readline()
    if "token=" not in line:
        raise SystemExit(f"editor did not start: {line}{proc.stdout.read()}")
    import httpx

    base = f"http://127.0.0.1:{port}"
    for _ in range(300):
        try:
            httpx.get(base + "/api/state", timeout=2)
            break
        except httpx.TransportError:
            time.sleep(0.1)
    return proc, line.split()[-1]


def _clear_status(page):
    """Forget the last status line, so that waiting for "… done" waits for the next job."""
    page.evaluate("() => { document.querySelector('#status').textContent = ''; }")


def _wait_status(page, text, timeout=180000):
    page.wait_for_function(f"() => document.querySelector('#status').textContent.includes({text!r})", timeout=timeout)
    page.wait_for_function("() => window.__editor.busy === 0", timeout=timeout)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "editor")
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    from playwright.sync_api import sync_playwright

    from reference import io
    from reference.data import write_motorcycle
    from study.testing import free_port

    tmp = Path(tempfile.mkdtemp(prefix="stereofx-editor-shots-"))
    day, night = tmp / "day", tmp / "night"
    write_motorcycle(day)
    shutil.copytree(day, night)
    for name in ("im0.png", "im1.png"):
        img = io.read_image(day / name)
        clipped = (img * 2.0 >= 1.0).all(axis=2)
        io.write_image(night / name, np.where(clipped[..., None], 1.0, img * 0.08).astype(np.float32))
    procs = []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=shutil.which("chromium"), args=CHROMIUM_ARGS, headless=True)
            proc, url = _start(day, free_port())
            procs.append(proc)
            page = browser.new_context(viewport={"width": 1300, "height": 1020}).new_page()
            page.goto(url)
            page.wait_for_function("() => window.__editor.ready === true", timeout=180000)
            box = page.locator("#draw").bounding_box()
            sx = box["width"] / 741

            def at(x, y):
                return box["x"] + x * sx, box["y"] + y * sx

            def drag(points):
                page.mouse.move(*at(*points[0]))
                page.mouse.down()
                for q in points[1:]:
                    page.mouse.move(*at(*q), steps=10)
                page.mouse.up()
                page.wait_for_function("() => window.__editor.busy === 0")

            # fog: density, a warm air colour, the arc, a brush stroke on the floor
            page.fill("#fog-density", "0.35")
            page.dispatch_event("#fog-density", "change")
            page.locator("#arc").scroll_into_view_if_needed()
            arc = page.locator("#arc").bounding_box()
            for i, (t, f) in ((1, (0.15, 0.25)), (2, (0.45, 0.9)), (3, (0.9, 1.0))):
                h = page.locator(f"#arc circle[data-i='{i}']").bounding_box()
                page.mouse.move(h["x"] + h["width"] / 2, h["y"] + h["height"] / 2)
                page.mouse.down()
                page.mouse.move(arc["x"] + 14 + t * 192, arc["y"] + 14 + (1 - f) * 192, steps=6)
                page.mouse.up()
                page.wait_for_function("() => window.__editor.busy === 0")
            page.evaluate("() => window.scrollTo(0, 0)")
            box = page.locator("#draw").bounding_box()
            page.check("#tool-eraser")
            page.check("#tool-brush")
            page.fill("#brush-radius", "45")
            drag([(60, 80), (700, 80)])
            drag([(60, 160), (700, 170)])
            page.uncheck("#show-mask")
            page.wait_for_function("() => window.__editor.busy === 0")
            page.check("#split")
            page.fill("#split-pos", "35")
            page.dispatch_event("#split-pos", "input")
            page.screenshot(path=str(a.out / "fog.png"))
            page.uncheck("#split")
            page.dispatch_event("#split", "change")
            # depth
            page.click("#tabs button[data-panel='depth']")
            page.wait_for_function("() => window.__editor.busy === 0")
            page.screenshot(path=str(a.out / "depth.png"))
            # bokeh: scribbles on the motorcycle and the background, focus on the engine
            page.click("#tabs button[data-panel='bokeh']")
            page.wait_for_function("() => window.__editor.busy === 0")
            page.check("#tool-fg")
            drag([(200, 330), (330, 250), (470, 230), (560, 330)])
            page.check("#tool-bg")
            _clear_status(page)
            drag([(20, 40), (300, 30), (720, 40), (730, 200)])
            _wait_status(page, "matting: done")
            _clear_status(page)
            page.fill("#bokeh-f", "1.0")
            page.dispatch_event("#bokeh-f", "change")
            _wait_status(page, "bokeh preview: done")
            page.screenshot(path=str(a.out / "bokeh.png"))
            # star, on the night version
            proc2, url2 = _start(night, free_port())
            procs.append(proc2)
            page2 = browser.new_context(viewport={"width": 1300, "height": 1020}).new_page()
            page2.goto(url2)
            page2.wait_for_function("() => window.__editor.ready === true", timeout=180000)
            page2.click("#tabs button[data-panel='star']")
            _wait_status(page2, "stars: done")
            _clear_status(page2)
            page2.fill("#star-strength", "3")
            page2.dispatch_event("#star-strength", "change")
            _wait_status(page2, "stars: done")
            first = page2.locator(".hl-toggle").first
            if first.count():
                _clear_status(page2)
                first.uncheck()
                _wait_status(page2, "stars: done")
            page2.screenshot(path=str(a.out / "star.png"))
            browser.close()
    finally:
        for pr in procs:
            pr.terminate()
            pr.wait(10)
    for name in ("fog", "bokeh", "star", "depth"):
        print(a.out / f"{name}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
