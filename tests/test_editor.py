"""The interactive editor (issue 12), end to end: the real ``stereofx edit`` process, its HTTP API,
and one session in real headless Chromium (Debian's, driven by Playwright) that paints a
depth-aware stroke, drags the arc, loads a texture, scribbles a matte, undoes/redoes and
exports — and the exported recipe replayed by ``stereofx fog --recipe`` gives the same pixels.

The scene: two fronto-parallel planes at different depths — an orange square (disparity 16)
in front of a blue background (disparity 4) — with a known disparity (``--disparity``,
``--refine none``) so the planes are exact.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from reference import io
from reference.fog import BezierArc
from study.testing import free_port

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-quic"]
W, H = 180, 120
SQ = (slice(30, 90), slice(40, 100))  # rows, columns of the near plane (the square)
TOKEN = "editor-test-token-0123456789"


def _scene(d: Path) -> None:
    rng = np.random.default_rng(1)
    left = np.empty((H, W, 3), np.float32)
    left[...] = (0.12, 0.22, 0.55)
    left += (rng.random((H, W, 1)) * 0.06).astype(np.float32)
    left[SQ] = (0.75, 0.35, 0.08)
    left[SQ] += (rng.random((60, 60, 1)) * 0.04).astype(np.float32)
    left[10:14, 150:154] = 1.0  # a clipped highlight for the star panel
    disp = np.full((H, W), 4.0, np.float32)
    disp[SQ] = 16.0
    io.write_image(d / "L.png", left)
    io.write_image(d / "R.png", left)
    io.write_disparity(d / "d.pfm", disp)
    tex = np.tile(np.linspace(0.2, 1.0, W, dtype=np.float32), (H, 1))
    io.write_mask(d / "texture.png", tex)


class Editor:
    def __init__(self, folder: Path, extra=()):
        self.folder = folder
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.out = folder / "export"
        env = {**os.environ, "STEREOFX_QUIET": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "stereofx.cli", "edit", "L.png", "R.png", "--disparity", "d.pfm", "--refine", "none",
             "--port", str(self.port), "--out", str(self.out), "--token", TOKEN, *extra],
            cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        line = self.proc.stdout.readline()
        assert f"http://127.0.0.1:{self.port}/?token={TOKEN}" in line, line
        self.url = line.split()[-1]
        deadline = time.monotonic() + 60
        while True:
            try:
                httpx.get(self.base + "/api/state", timeout=2)
                break
            except httpx.TransportError:
                assert time.monotonic() < deadline, "editor did not start"
                time.sleep(0.1)

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.base, headers={"x-stereofx-token": TOKEN}, timeout=30)

    def wait_ready(self):
        with self.client() as c:
            for _ in range(600):
                s = c.get("/api/state").json()
                if s["ready"]:
                    return s
                time.sleep(0.1)
        raise AssertionError("depth never became ready")

    def close(self):
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture(scope="module")
def editor(tmp_path_factory):
    d = tmp_path_factory.mktemp("editor")
    _scene(d)
    e = Editor(d)
    try:
        e.wait_ready()
        yield e
    finally:
        e.close()


def test_api_rejects_foreign_and_malformed_requests(editor):
    with httpx.Client(base_url=editor.base, timeout=10) as anon:
        r = anon.get("/api/state")
        assert r.status_code == 403 and "token" in r.json()["error"]
        assert anon.get("/").status_code == 403
        assert anon.get("/?token=wrong-token").status_code == 403
        assert anon.post("/api/fog", json={"values": {}}, headers={"x-stereofx-token": "nope"}).status_code == 403
        # DNS rebinding: a page on another name that resolves here
        r = anon.get("/api/state", headers={"host": f"evil.example:{editor.port}", "x-stereofx-token": TOKEN})
        assert r.status_code == 403
        r = anon.get("/")
        assert "default-src 'self'" in r.headers["content-security-policy"]
        assert r.headers["x-frame-options"] == "DENY"
    with editor.client() as c:
        r = c.post("/api/fog", json={"values": {}}, headers={"origin": "http://evil.example"})
        assert r.status_code == 403 and "cross-origin" in r.json()["error"]
        r = c.post("/api/fog", content=b"{not json", headers={"content-type": "application/json"})
        assert r.status_code == 400 and "JSON" in r.json()["error"]
        r = c.post("/api/fog", json={"values": {}, "extra": 1})
        assert r.status_code == 400 and "extra" in r.json()["error"]
        r = c.post("/api/fog", json={"values": {"density_per_m": -1}})
        assert r.status_code == 422 and "density_per_m" in r.json()["error"]
        r = c.post("/api/fog", json={"values": {"strokes": []}})
        assert r.status_code == 422 and "strokes" in r.json()["error"]
        r = c.post("/api/fog", json={"values": {"arc": {"points": [[0.5, 0], [0.9, 0.2], [0.1, 0.8], [0.6, 1]]}}})
        assert r.status_code == 422 and "not a function of tau" in r.json()["error"]
        r = c.post("/api/strokes", json={"stroke": {"points": [[5000, 5000]], "radius_px": 3}})
        assert r.status_code == 422 and "outside" in r.json()["error"]
        r = c.post("/api/strokes", json={"stroke": {"points": [[5, 5]], "radius_px": 3, "colour": 1}})
        assert r.status_code == 422 and "colour" in r.json()["error"]
        r = c.post("/api/texture", content=b"not an image", headers={"content-type": "image/png"})
        assert r.status_code == 422 and "PNG or JPEG" in r.json()["error"]
        r = c.post("/api/texture", content=b"x", headers={"content-type": "text/plain"})
        assert r.status_code == 415
        r = c.post("/api/scribbles", json={"scribble": {"points": [[1, 1]], "radius_px": 2, "label": "maybe"}})
        assert r.status_code == 422 and "label" in r.json()["error"]
        r = c.post("/api/refine", json={"method": "magic"})
        assert r.status_code == 422 and "segment-median" in r.json()["error"]
        assert c.get("/api/preview/secret").status_code == 404
        assert c.get("/api/jobs/nothing").status_code == 404
        assert c.post("/api/export", json={"effect": "glow"}).status_code == 422
        s = c.get("/api/state").json()
        assert s["recipe"]["fog"]["strokes"] == [] and s["undo"] is False  # nothing malformed got in
        r = c.post("/api/fog", json={"values": {"height_fog": {"falloff_per_m": 0.5, "altitude": 3}}})
        assert r.status_code == 422 and "altitude" in r.json()["error"]
        # height fog renders, and a refinement chosen in the depth view is undone like any other change
        r = c.post("/api/fog", json={"values": {"height_fog": {"falloff_per_m": 0.8, "camera_height_m": 2.0}}})
        assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg" and float(r.headers["x-render-ms"]) > 0
        assert c.post("/api/fog", json={"values": {"height_fog": None}}).status_code == 200

        def refined(method):
            for _ in range(600):
                j = c.get("/api/jobs/refine").json()
                if j["state"] != "running":
                    break
                time.sleep(0.05)
            assert j["state"] == "done", j
            st = c.get("/api/state").json()
            assert st["recipe"]["depth"]["refine"] == method
            return st

        assert c.post("/api/refine", json={"method": "gaussian"}).status_code == 200
        assert refined("gaussian")["undo"] is True
        assert c.get("/api/preview/depth?kind=raw").headers["content-type"] == "image/png"
        assert c.get("/api/preview/depth?kind=blue").status_code == 422
        assert c.post("/api/undo", json={}).json() == {"moved": True}
        assert refined(None)["undo"] is False


def test_editor_session_in_chromium(editor, tmp_path):
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium must be installed (scripts/setup.sh)"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_context(viewport={"width": 1200, "height": 1300}).new_page()
            page.set_default_timeout(180000)  # the machine may be shared and busy; waits are for events, not speed
            problems, outside = [], []
            page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: problems.append(str(e)))
            page.on("request", lambda r: outside.append(r.url) if not r.url.startswith((editor.base, "blob:")) else None)
            page.goto(editor.url)
            page.wait_for_function("() => window.__editor.ready === true", timeout=60000)
            box = page.locator("#draw").bounding_box()
            scale = box["width"] / W

            def at(x, y):  # full-resolution pixel → page coordinates
                return box["x"] + (x + 0.5) * scale, box["y"] + (y + 0.5) * scale

            def drag(points, steps=8):
                page.mouse.move(*at(*points[0]))
                page.mouse.down()
                for p in points[1:]:
                    page.mouse.move(*at(*p), steps=steps)
                page.mouse.up()

            def idle():
                page.wait_for_function("() => window.__editor.busy === 0")

            # 1. fog: density, then a depth-aware stroke that starts on the square and slides onto the background
            page.fill("#fog-density", "4")
            page.dispatch_event("#fog-density", "change")
            page.check("#tool-brush")
            page.fill("#brush-radius", "10")
            page.fill("#brush-feather", "0")
            drag([(55, 60), (95, 60), (160, 60)])
            page.wait_for_function("() => document.querySelector('#stroke-count').textContent.startsWith('1 ')")
            idle()
            # 2. the arc: drag both control points and the near end point
            page.locator("#arc").scroll_into_view_if_needed()
            arc = page.locator("#arc").bounding_box()

            def drag_handle(i, tau, f):
                h = page.locator(f"#arc circle[data-i='{i}']").bounding_box()
                page.mouse.move(h["x"] + h["width"] / 2, h["y"] + h["height"] / 2)
                page.mouse.down()
                page.mouse.move(arc["x"] + 14 + tau * 192, arc["y"] + 14 + (1 - f) * 192, steps=6)
                page.mouse.up()
                idle()

            drag_handle(1, 0.1, 0.05)
            drag_handle(2, 0.3, 0.9)
            drag_handle(3, 0.85, 1.0)
            # 3. a texture, loaded from a file
            page.set_input_files("#texture-file", str(editor.folder / "texture.png"))
            page.wait_for_function("() => document.querySelector('#texture-name').textContent === 'texture.png'")
            idle()
            # undo/redo of the texture
            page.click("#undo")
            page.wait_for_function("() => document.querySelector('#texture-name').textContent === 'none'")
            page.click("#redo")
            page.wait_for_function("() => document.querySelector('#texture-name').textContent === 'texture.png'")
            idle()
            page.check("#split")
            page.screenshot(path=str(tmp_path / "fog.png"))
            page.click("#export")
            page.wait_for_function("() => window.__editor.lastExport && window.__editor.lastExport.effect === 'fog'",
                                   timeout=60000)
            fog_files = dict(page.evaluate("() => window.__editor.lastExport.files"))
            recipe_fog = json.loads((editor.out / "edit.json").read_text())
            fog_png = io.read_image(editor.out / "fog.png", linear=False)
            mask = io.read_mask(editor.out / "mask.png").astype(np.float64) / 65535
            # 4. bokeh: scribble the subject and the background; the matte is shown as an overlay
            page.click("#tabs button[data-panel='bokeh']")
            page.evaluate("() => window.scrollTo(0, 0)")
            box = page.locator("#draw").bounding_box()
            page.check("#tool-fg")
            drag([(50, 40), (90, 50), (60, 80), (88, 84)])
            page.wait_for_function("() => document.querySelector('#scribble-count').textContent.startsWith('1 ')")
            page.check("#tool-bg")
            drag([(10, 10), (170, 10), (170, 110), (10, 110), (10, 20)])
            page.wait_for_function("() => document.querySelector('#scribble-count').textContent.startsWith('2 ')")
            idle()
            page.wait_for_function("() => document.querySelector('#overlay').naturalWidth > 0")
            page.check("#tool-focus")
            page.mouse.click(*at(70, 60))
            page.wait_for_function("() => document.querySelector('#focus-text').textContent.includes('(70, 60)')")
            idle()
            page.click("#export")
            page.wait_for_function("() => window.__editor.lastExport && window.__editor.lastExport.effect === 'bokeh'",
                                   timeout=90000)
            assert page.evaluate("() => window.__editor.lastRenderMs") > 0
            assert outside == [], outside
            assert problems == [], problems
        finally:
            browser.close()

    # the brush painted the plane it started on, and only that plane
    near = np.zeros((H, W), bool)
    near[SQ] = True
    band = np.zeros((H, W), bool)
    band[54:67, 58:93] = True  # well inside the stroke's footprint on the square
    assert mask[band & near].min() > 0.95
    assert mask[~near].max() < 0.01, "the brush leaked onto the far plane"
    assert fog_files == {"mask": "mask.png", "result": "fog.png", "recipe": "edit.json"}
    # the arc the page shows is the one exported; its density curve is f_alpha(exp(-rho g))
    pts = recipe_fog["fog"]["arc"]["points"]
    assert pts[1] == pytest.approx([0.1, 0.05], abs=0.02) and pts[2] == pytest.approx([0.3, 0.9], abs=0.02)
    assert pts[3] == pytest.approx([0.85, 1.0], abs=0.02)
    curve = recipe_fog["density_curve"]
    tau = np.array(curve["tau"])
    assert recipe_fog["fog"]["density_per_m"] == 4
    ratio = -np.log(tau[1:]) / 4 / np.array(curve["distance"][1:])  # tau = exp(-rho g), g ∝ distance
    assert tau[0] == 1 and np.allclose(ratio, ratio[0], rtol=1e-9)
    expect = BezierArc.from_dict(recipe_fog["fog"]["arc"])(tau)
    assert np.allclose(curve["transmittance"], expect, atol=1e-12)
    assert np.allclose(curve["fog"], 1 - expect, atol=1e-12)
    near_end = tau >= pts[3][0]
    assert near_end.any() and np.all(np.array(curve["fog"])[near_end] == 0)  # no fog nearer than the end point
    assert not np.allclose(expect, tau, atol=0.02)  # not the identity any more
    assert recipe_fog["fog"]["texture"] == "texture.png"

    # the matte: subject ≈ 1, background ≈ 0
    matte = io.read_mask(editor.out / "matte.png").astype(np.float64) / 65535
    inner = np.zeros((H, W), bool)
    inner[33:87, 43:97] = True
    outer = np.ones((H, W), bool)
    outer[26:94, 36:104] = False
    assert matte[inner].mean() > 0.97 and matte[inner].min() > 0.8
    assert matte[outer].mean() < 0.03 and matte[outer].max() < 0.2
    bok = json.loads((editor.out / "edit.json").read_text())
    assert bok["effect"] == "bokeh" and bok["bokeh"]["focus_point"] == pytest.approx([70, 60], abs=0.01)

    # export → replay through the CLI → identical pixels (fog recipe, with strokes, arc and texture)
    (tmp_path / "replay").mkdir()
    rec_path = tmp_path / "replay" / "edit.json"
    rec_path.write_text(json.dumps(recipe_fog))
    shutil.copy(editor.out / "texture.png", tmp_path / "replay" / "texture.png")
    out = tmp_path / "replay.png"
    r = subprocess.run([sys.executable, "-m", "stereofx.cli", "fog", "L.png", "R.png", "--recipe", str(rec_path),
                        "-o", str(out)], cwd=editor.folder, capture_output=True, text=True,
                       env={**os.environ, "STEREOFX_QUIET": "1"}, timeout=120)
    assert r.returncode == 0, r.stderr
    replay = io.read_image(out, linear=False)
    assert replay.shape == fog_png.shape
    assert np.array_equal(replay, fog_png)
    # and the fog really used the mask and texture: the masked pixels are foggier than the rest
    assert not np.array_equal(fog_png[near & (mask > 0.9)], io.read_image(editor.folder / "L.png", linear=False)[
        near & (mask > 0.9)])
    if os.environ.get("STEREOFX_SCREENSHOTS"):
        shutil.copy(tmp_path / "fog.png", Path(os.environ["STEREOFX_SCREENSHOTS"]) / "editor_fog_test.png")


def test_every_control_works_without_page_errors(editor):
    """Click through every panel and control once (sliders, colour, selects, eraser, height fog,
    texture removal, star options, highlight toggle, depth views and refinement, undo/redo, split):
    no page error, no failed request, and each change lands in the recipe."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=shutil.which("chromium"), args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_context(viewport={"width": 1200, "height": 1300}).new_page()
            page.set_default_timeout(180000)
            problems = []
            page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: problems.append(str(e)))
            page.goto(editor.url)
            page.wait_for_function("() => window.__editor.ready === true")

            def idle():
                page.wait_for_function("() => window.__editor.busy === 0")

            def change(sel, value):
                page.fill(sel, value)
                page.dispatch_event(sel, "input")
                page.dispatch_event(sel, "change")
                idle()

            change("#fog-omega", "0.8")
            change("#fog-sigma", "7")
            page.evaluate("() => { const c = document.querySelector('#fog-air'); c.value = '#ff8000';"
                          " c.dispatchEvent(new Event('change')); }")
            idle()
            page.select_option("#fog-distance", "z")
            idle()
            page.check("#fog-gamma")
            idle()
            page.check("#hf-enable")
            idle()
            change("#hf-falloff", "1.2")
            page.uncheck("#fog-gamma")
            idle()
            page.check("#tool-eraser")
            box = page.locator("#draw").bounding_box()
            page.mouse.move(box["x"] + 60, box["y"] + 60)
            page.mouse.down()
            page.mouse.move(box["x"] + 80, box["y"] + 62, steps=4)
            page.mouse.up()
            idle()
            page.click("#texture-clear")
            idle()
            page.uncheck("#arc-enable")
            page.dispatch_event("#arc-enable", "change")
            idle()
            page.check("#split")
            change("#split-pos", "20")
            for name in ("star", "depth", "bokeh", "fog"):
                page.click(f"#tabs button[data-panel='{name}']")
                idle()
                if name == "star":
                    page.select_option("#star-texture", "filter:4")
                    page.wait_for_function("() => document.querySelectorAll('.hl-toggle').length > 0")
                    idle()
                    change("#star-variations", "2")
                    page.locator(".hl-toggle").first.uncheck()
                    idle()
                if name == "depth":
                    page.select_option("#depth-kind", "raw")
                    idle()
                    page.select_option("#depth-refine", "gaussian")
                    page.wait_for_function("() => document.querySelector('#status').textContent.includes('refinement: done')")
                    idle()
                if name == "bokeh":
                    page.select_option("#bokeh-aperture", "heart")
                    page.wait_for_function("() => document.querySelector('#status').textContent.includes('bokeh preview: done')")
                    idle()
                    change("#bokeh-swirl", "0.3")
            with editor.client() as c:
                r = c.get("/api/state").json()["recipe"]
            f = r["fog"]
            assert f["omega"] == 0.8 and f["sigma_px"] == 7 and f["distance"] == "z" and f["gamma_space"] is False
            assert f["air"][0] == 1.0 and 0.2 < f["air"][1] < 0.23 and f["air"][2] == 0  # #ff8000, linear
            assert f["height_fog"]["falloff_per_m"] == 1.2 and f["arc"] is None and f["texture"] is None
            assert f["strokes"][-1]["erase"] is True
            assert r["star"]["texture"] == "filter:4" and r["star"]["variations"] == 2 and r["star"]["disabled"] == [0]
            assert r["depth"]["refine"] == "gaussian"
            assert r["bokeh"]["aperture"] == "heart" and r["bokeh"]["swirl"] == 0.3
            # undo walks back through them, redo forward again
            for _ in range(3):
                page.click("#undo")
                idle()
            with editor.client() as c:
                assert c.get("/api/state").json()["recipe"]["bokeh"]["aperture"] == "circle"
            page.click("#redo")
            idle()
            with editor.client() as c:
                assert c.get("/api/state").json()["recipe"]["bokeh"]["aperture"] == "heart"
            assert problems == [], problems
        finally:
            browser.close()


# ----------------------------------------------------------------------------- the physical fog model (issue 23)
@pytest.fixture(scope="module")
def editor_calibrated(tmp_path_factory):
    """The same two planes with a metric calibration (f = 150 px, 0.3 m baseline: the square at
    2.8 m, the background at 11 m), which the physical model needs."""
    d = tmp_path_factory.mktemp("editor_calibrated")
    _scene(d)
    K = np.array([[150.0, 0.0, (W - 1) / 2], [0.0, 150.0, (H - 1) / 2], [0.0, 0.0, 1.0]])
    io.write_calib(d / "calib.txt", {"cam0": K, "cam1": K, "doffs": 0.0, "baseline": 300.0, "width": W, "height": H,
                                     "ndisp": 32})
    e = Editor(d, extra=("--calib", "calib.txt"))
    try:
        e.wait_ready()
        yield e
    finally:
        e.close()


def test_physical_fog_model_in_chromium(editor_calibrated):
    """Switch the fog panel to the physical model, move the visibility slider: a new preview comes back
    (a thicker fog: the far background greyer, further from its clear colour), the recipe records the
    model and its parameters, and no page error."""
    from playwright.sync_api import sync_playwright

    e = editor_calibrated
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=shutil.which("chromium"), args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_context(viewport={"width": 1200, "height": 1300}).new_page()
            page.set_default_timeout(180000)
            problems, previews = [], []
            page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda err: problems.append(str(err)))
            page.on("response", lambda r: previews.append(r) if r.url.endswith("/api/fog") and r.ok else None)
            page.goto(e.url)
            page.wait_for_function("() => window.__editor.ready === true")

            def idle():
                page.wait_for_function("() => window.__editor.busy === 0")

            def preview():  # the fog preview of the recipe as it stands now (the one the page shows) → RGB uint8
                import cv2

                with e.client() as c:
                    r = c.get("/api/preview/fog")
                assert r.status_code == 200, r.text
                return cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]

            page.select_option("#fog-model", "physical")
            idle()
            assert previews, "no preview after choosing the physical model"
            n0, first = len(previews), preview()
            page.fill("#fog-visibility", "30")
            page.dispatch_event("#fog-visibility", "input")
            page.dispatch_event("#fog-visibility", "change")
            idle()
            assert len(previews) > n0, "moving the visibility slider gave no new preview"
            thick = preview()
            with e.client() as c:
                f = c.get("/api/state").json()["recipe"]["fog"]
            assert f["model"] == "physical" and f["visibility_m"] == 30 and f["sun"] is None
            # the background (11 m) at 30 m visibility: e^(−3.912·11/30) ≈ 24 % of its light left, the
            # rest fog light; at the default 200 m it kept ≈ 81 %: the thick fog moves it further
            bg = (slice(100, 118), slice(110, 178))
            blue = np.array([0.12, 0.22, 0.55]) + 0.03
            from reference.color import srgb_to_linear

            d_first = np.abs(srgb_to_linear(first[bg].astype(np.float32) / 255).mean((0, 1)) - blue).sum()
            d_thick = np.abs(srgb_to_linear(thick[bg].astype(np.float32) / 255).mean((0, 1)) - blue).sum()
            assert d_thick > d_first + 0.05, (d_first, d_thick)
            assert problems == [], problems
        finally:
            browser.close()


def test_an_image_replaced_while_loading_settles_its_waiter(editor):
    """Two previews set on one <img> back to back (a fog render landing while a tab switch redraws):
    the first load is aborted and fires no event, yet both waiters must settle, else the page's busy
    count never returns to 0 (the control-tour test once waited 180 s on exactly this)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=shutil.which("chromium"), args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_context().new_page()
            page.set_default_timeout(60000)
            page.goto(editor.url)
            page.wait_for_function("() => window.__editor.ready === true")
            settled = page.evaluate("""async () => {
                const png = async (w) => { const c = new OffscreenCanvas(w, w); c.getContext('2d').fillRect(0, 0, w, w);
                                           return await c.convertToBlob({ type: 'image/png' }); };
                const img = new Image();
                const a = window.__editor.setImage(img, await png(2000));
                const b = window.__editor.setImage(img, await png(8));
                const bad = window.__editor.setImage(new Image(), new Blob(['not an image'], { type: 'image/png' }));
                const timeout = new Promise((r) => setTimeout(() => r('timeout'), 10000));
                const all = Promise.all([a, b, bad]).then(() => 'settled');
                return [await Promise.race([all, timeout]), img.naturalWidth];
            }""")
            assert settled == ["settled", 8]  # every waiter settled; the newer image is the one shown
        finally:
            browser.close()
