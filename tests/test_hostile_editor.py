"""Hostile and careless requests to the real editor (issue 19): ``stereofx edit`` as a process on
loopback with a crop of the Middlebury Motorcycle pair, its memory read from /proc.

Each refusal is the right HTTP status with a one-line JSON error, the server's peak memory
stays bounded, and it keeps answering. Also: ``matting-layered`` uses the editor's scribbles
(it failed with "needs scribbles"), a failed refinement leaves the recipe on the previous
choice, the matte is cached per scribble set, and background jobs are bounded in number.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from reference import io
from reference.hostile import png_bomb
from study.testing import free_port

TOKEN = "hostile-editor-token-0123456789"
W, H = 160, 120


def _scene(d: Path) -> None:
    from reference.data import motorcycle

    s = motorcycle()
    y, x = 180, 260
    disp = s.disparity[y:y + H, x:x + W]
    io.write_image(d / "L.png", s.left[y:y + H, x:x + W])
    io.write_image(d / "R.png", s.right[y:y + H, x:x + W])
    io.write_disparity(d / "d.pfm", np.where(np.isfinite(disp), disp, np.nanmedian(disp)).astype(np.float32))


def _peak_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        return next(int(ln.split()[1]) for ln in fh if ln.startswith("VmHWM:")) / 1024.0


@pytest.fixture(scope="module")
def editor(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile-editor")
    _scene(d)
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "stereofx.cli", "edit", "L.png", "R.png", "--disparity", "d.pfm",
                             "--refine", "none", "--port", str(port), "--out", str(d / "out"), "--token", TOKEN],
                            cwd=d, env={**os.environ, "STEREOFX_QUIET": "1"}, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert "token=" in proc.stdout.readline()
        c = httpx.Client(base_url=f"http://127.0.0.1:{port}", headers={"x-stereofx-token": TOKEN}, timeout=60)
        for _ in range(600):
            try:
                if c.get("/api/state").json()["ready"]:
                    break
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        else:
            raise AssertionError("the editor never became ready")
        c.pid = proc.pid
        c.folder = d
        yield c
        c.close()
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _refused(r, status, *needles):
    assert r.status_code == status, (r.status_code, r.text)
    msg = r.json()["error"]
    assert "\n" not in msg
    for n in needles:
        assert n in msg, (n, msg)
    return msg


def _wait(c, name):
    for _ in range(1200):
        j = c.get(f"/api/jobs/{name}").json()
        if j["state"] != "running":
            return j
        time.sleep(0.05)
    raise AssertionError(f"job {name} never finished")


def test_texture_bomb_is_refused_from_its_header(editor):
    bomb = png_bomb(40000, 26000)  # 1.04 Gpx declared
    assert len(bomb) < 200_000
    _refused(editor.post("/api/texture", content=bomb, headers={"content-type": "image/png"}), 422,
             "40000×26000", "--max-pixels")
    assert not (editor.folder / "out" / "texture.png").exists()
    ok = io.encoded_size  # a real small texture still goes through
    tex = (editor.folder / "L.png").read_bytes()
    assert ok(tex) == (W, H)
    assert editor.post("/api/texture", content=tex, headers={"content-type": "image/png"}).status_code == 200
    assert editor.post("/api/texture/clear", json={}).status_code == 200
    assert _peak_mb(editor.pid) < 1500


def test_huge_sigma_is_refused_before_it_is_stored(editor):
    _refused(editor.post("/api/fog", json={"values": {"sigma_px": 1e9}, "commit": True}), 422, "sigma_px", "4×")
    assert editor.get("/api/state").json()["recipe"]["fog"]["sigma_px"] != 1e9
    r = editor.post("/api/fog", json={"values": {"sigma_px": 30.0}, "commit": True})
    assert r.status_code == 200 and r.content[:2] == b"\xff\xd8"  # the preview still renders
    assert _peak_mb(editor.pid) < 1500


def test_far_huge_and_endless_strokes_are_refused(editor):
    before = len(editor.get("/api/state").json()["recipe"]["fog"]["strokes"])
    pts = [[float(x), 60 + 20 * float(np.sin(x / 7))] for x in np.linspace(0, W - 1, 2000)]
    _refused(editor.post("/api/strokes", json={"stroke": {"points": pts, "radius_px": 1e6}}), 422, "radius_px")
    _refused(editor.post("/api/strokes", json={"stroke": {"points": [[0, 0], [1e7, 0]], "radius_px": 5}}), 422,
             "outside")
    _refused(editor.post("/api/strokes", json={"stroke": {"points": [[1, 1]] * 20001, "radius_px": 5}}), 422,
             "20000 points")
    zig = [[float(x), 60 + 55 * float(np.sin(x))] for x in np.linspace(-150, 300, 19000)]
    _refused(editor.post("/api/strokes", json={"stroke": {"points": zig, "radius_px": 40}}), 422, "passes")
    _refused(editor.post("/api/scribbles", json={"scribble": {"points": [[0, 0], [1e7, 5]], "radius_px": 3,
                                                               "label": "fg"}}), 422, "within one image size")
    assert len(editor.get("/api/state").json()["recipe"]["fog"]["strokes"]) == before
    big = editor.post("/api/strokes", json={"stroke": {"points": pts, "radius_px": 150}})  # a big brush drag: fine
    assert big.status_code == 200
    assert editor.get("/api/preview/mask").status_code == 200
    assert editor.post("/api/strokes", json={"clear": True}).status_code == 200
    assert _peak_mb(editor.pid) < 1500


def test_malformed_bodies_are_400_not_500(editor):
    for body in (b"[" * 2000 + b"]" * 2000, b'{"values": {"density_per_m": ' + b"9" * 4000 + b"}}"):
        _refused(editor.post("/api/fog", content=body, headers={"content-type": "application/json"}), 400)


def test_matting_layered_uses_the_scribbles_and_a_failure_keeps_the_previous_choice(editor):
    assert editor.post("/api/scribbles", json={"clear": True}).status_code == 200
    _wait(editor, "matte")
    # without scribbles the strategy cannot work: the job fails, the recipe stays as it was
    assert editor.post("/api/refine", json={"method": "matting-layered"}).status_code == 200
    j = _wait(editor, "refine")
    assert j["state"] == "error" and "scribble" in j["error"]
    assert editor.get("/api/state").json()["recipe"]["depth"]["refine"] is None
    fg = {"points": [[60, 50], [100, 60]], "radius_px": 6, "label": "fg"}
    bg = {"points": [[5, 5], [150, 8]], "radius_px": 4, "label": "bg"}
    for s in (fg, bg):
        assert editor.post("/api/scribbles", json={"scribble": s}).status_code == 200
    assert _wait(editor, "matte")["state"] == "done"
    assert editor.post("/api/refine", json={"method": "matting-layered"}).status_code == 200
    # the page's polls are answered while the refinement computes (it runs off the event loop)
    st = editor.get("/api/state").json()
    assert st["jobs"]["refine"]["state"] in ("running", "done")
    j = _wait(editor, "refine")
    assert j["state"] == "done", j
    assert editor.get("/api/state").json()["recipe"]["depth"]["refine"] == "matting-layered"
    assert editor.post("/api/undo", json={}).status_code == 200
    _wait(editor, "refine")
    assert editor.get("/api/state").json()["recipe"]["depth"]["refine"] is None


def test_matte_is_cached_per_scribble_set_and_jobs_are_bounded(tmp_path):
    from editor import session as S

    _scene(tmp_path)
    ses = S.EditSession(tmp_path / "L.png", tmp_path / "R.png", out_dir=tmp_path / "out",
                        disparity=tmp_path / "d.pfm", refine=None)
    scr = [{"points": [[60, 50], [100, 60]], "radius_px": 6, "label": "fg"},
           {"points": [[5, 5], [150, 8]], "radius_px": 4, "label": "bg"}]
    m1 = ses.matte(scr)
    assert m1 is not None and m1.shape == (H, W)
    assert ses.matte([dict(s) for s in scr]) is m1  # same scribbles (a copy): the cached matte
    assert ses.matte(scr[:1]) is None and ses.matte(scr, full=True) is not m1
    # at most MAX_CONCURRENT_JOBS compute at once; the others say that they wait
    gate = threading.Event()
    running = []
    lock = threading.Lock()
    peak = [0]

    def blocker(job):
        with lock:
            running.append(job.name)
            peak[0] = max(peak[0], len(running))
        gate.wait(30)
        with lock:
            running.remove(job.name)
        return {}

    jobs = [S.Job(f"j{i}") for i in range(S.MAX_CONCURRENT_JOBS + 2)]
    for j in jobs:
        j.start(blocker)
    deadline = time.monotonic() + 10
    while len(running) < S.MAX_CONCURRENT_JOBS and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)
    assert len(running) == S.MAX_CONCURRENT_JOBS
    assert sum("waiting" in j.message for j in jobs) == 2
    gate.set()
    for j in jobs:
        j.wait(30)
    assert all(j.state == "done" for j in jobs) and peak[0] == S.MAX_CONCURRENT_JOBS


@pytest.mark.browser
@pytest.mark.slow
def test_refinement_menu_goes_back_after_a_failed_choice_in_chromium(editor):
    import shutil

    from playwright.sync_api import sync_playwright

    assert editor.post("/api/scribbles", json={"clear": True}).status_code == 200
    _wait(editor, "matte")
    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium must be installed (scripts/setup.sh)"
    args = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run", "--disable-quic"]
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=args, headless=True)
        try:
            page = browser.new_page()
            page.goto(f"{editor.base_url}/?token={TOKEN}".replace("//?", "/?"))
            page.wait_for_function("() => window.__editor && window.__editor.ready === true", timeout=60000)
            page.click("#tabs button[data-panel='depth']")
            assert page.input_value("#depth-refine") == "none"
            page.select_option("#depth-refine", "matting-layered")  # no scribbles: this strategy cannot work
            page.wait_for_function("() => document.querySelector('#status').textContent.includes('refinement failed')",
                                   timeout=120000)
            page.wait_for_function("() => document.querySelector('#depth-refine').value === 'none'", timeout=30000)
            assert "scribble" in page.inner_text("#status")
        finally:
            browser.close()
    assert editor.get("/api/state").json()["recipe"]["depth"]["refine"] is None
