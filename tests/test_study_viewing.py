"""Viewing conditions in real headless Chromium: the page reports screen, device pixel ratio, viewport,
input and browser; the study's rules exclude a small viewport (and a touch screen); the analysis
counts complete, incomplete, returned and excluded participants."""

from __future__ import annotations

import json
import shutil

import httpx
import pytest

from stereofx.cli import main
from study.stimuli import make_demo_study
from study.storage import open_storage
from study.testing import ServerProcess

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-quic"]
RULES = {"min_viewport_width_px": 800, "exclude_touch": True}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("viewing-study")
    make_demo_study(d, parts=("fog",), items=2, width=48, viewing=RULES)
    m = json.loads((d / "study.json").read_text())
    (d / "consent.html").write_text("<p id='sfx-test-consent'>Do you agree?</p>")
    m["consent"] = "consent.html"
    (d / "study.json").write_text(json.dumps(m))
    return d


def _answer_all(page):
    while True:
        page.wait_for_selector("button.sfx-choice, #jspsych-html-button-response-btngroup button, .sfx-results",
                               timeout=30000)
        if page.query_selector(".sfx-results"):
            return
        if page.query_selector("button.sfx-choice") is None:  # "Part k of n"
            page.click("#jspsych-html-button-response-btngroup button")
            continue
        page.wait_for_function("() => [...document.querySelectorAll('button.sfx-choice img')]"
                               ".every(i => i.complete && i.naturalWidth > 0)")
        page.click("button.sfx-choice[data-side='left']")


def test_viewing_conditions_and_exclusion_in_chromium(study, tmp_path):
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium must be installed (scripts/setup.sh)"
    db = tmp_path / "responses.sqlite"
    with ServerProcess(study, db_url=f"sqlite:///{db}") as server, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
        try:
            # 1. a large enough window: accepted, conditions recorded, completes the study
            big = browser.new_context(viewport={"width": 1000, "height": 700}).new_page()
            big.goto(f"{server.base}/?token=viewing-big-1")
            big.wait_for_selector("#sfx-test-consent")
            viewing = big.evaluate("() => window.__stereofx.viewing")
            assert viewing["viewport_width_px"] == 1000 and viewing["viewport_height_px"] == 700
            assert viewing["device_pixel_ratio"] == 1 and viewing["input"] == "mouse"
            assert viewing["screen_width_px"] >= 1000 and viewing["browser"] != "unknown"
            big.click("#jspsych-html-button-response-btngroup button[data-choice='0']")  # I agree
            _answer_all(big)
            big.wait_for_function("() => window.__stereofx.finished === true")

            # 2. a small window: refused before it starts, with the reason; the token stays unused
            small_ctx = browser.new_context(viewport={"width": 600, "height": 800})
            small = small_ctx.new_page()
            small.goto(f"{server.base}/?token=viewing-small-1")
            small.wait_for_function("() => window.__stereofx && window.__stereofx.refused === 403")
            text = small.inner_text("body")
            assert "at least 800 pixels wide" in text and "600 pixels wide" in text
            assert small.query_selector("button.sfx-choice") is None
            small_ctx.close()

            # 3. a touch screen, wide enough: refused by exclude_touch
            touch = browser.new_context(viewport={"width": 1000, "height": 700}, has_touch=True, is_mobile=True)
            tp = touch.new_page()
            tp.goto(f"{server.base}/?token=viewing-touch-1")
            tp.wait_for_function("() => window.__stereofx && window.__stereofx.refused === 403")
            assert tp.evaluate("() => window.__stereofx.viewing.input") == "touch"
            assert "touch screen" in tp.inner_text("body")
            touch.close()

            # 4. declines the consent page: returned; 5. answers one trial and leaves: incomplete
            ret = browser.new_context(viewport={"width": 1200, "height": 800}).new_page()
            ret.goto(f"{server.base}/?token=viewing-returned-1")
            ret.wait_for_selector("#sfx-test-consent")
            ret.click("#jspsych-html-button-response-btngroup button[data-choice='1']")  # I do not agree
            ret.wait_for_function("() => window.__stereofx.returned === 200")
            inc_ctx = browser.new_context(viewport={"width": 900, "height": 700})
            inc = inc_ctx.new_page()
            inc.goto(f"{server.base}/?token=viewing-incomplete-1")
            inc.wait_for_selector("#sfx-test-consent")
            inc.click("#jspsych-html-button-response-btngroup button[data-choice='0']")
            inc.wait_for_selector("button.sfx-choice, #jspsych-html-button-response-btngroup button")
            if inc.query_selector("button.sfx-choice") is None:
                inc.click("#jspsych-html-button-response-btngroup button")
            inc.wait_for_selector("button.sfx-choice")
            inc.wait_for_function("() => [...document.querySelectorAll('button.sfx-choice img')]"
                                  ".every(i => i.complete && i.naturalWidth > 0)")
            inc.click("button.sfx-choice[data-side='right']")
            inc.wait_for_function("() => window.__stereofx.queue.sent === 1")
            inc_ctx.close()

            # the small window's token was not used up: with a larger window it can still take part
            again = browser.new_context(viewport={"width": 1000, "height": 700}).new_page()
            again.goto(f"{server.base}/?token=viewing-small-1")
            again.wait_for_selector("#sfx-test-consent")
        finally:
            browser.close()
        # the API validates the viewing object strictly
        bad = httpx.post(server.base + "/api/sessions", json={"viewing": {"screen_width_px": 1}}, timeout=10)
        assert bad.status_code == 400 and "viewing needs exactly the keys" in bad.json()["error"]
        none = httpx.post(server.base + "/api/sessions", json={}, timeout=10)  # rules need a report
        assert none.status_code == 403 and "did not report" in none.json()["error"]

    s = open_storage(f"sqlite:///{db}")
    s.init()
    info = s.participation()
    s.close()
    status = sorted(p["status"] for p in info["participants"])
    assert status == ["complete", "incomplete", "incomplete", "returned"]  # "again" started and stopped
    done = next(p for p in info["participants"] if p["status"] == "complete")
    assert done["viewport_width_px"] == 1000 and done["input"] == "mouse" and done["device_pixel_ratio"] == 1.0
    vw = [e["viewport_width_px"] for e in info["exclusions"]]  # small window, touch screen, no report
    assert sorted(v for v in vw if v is not None) == [600, 1000] and vw.count(None) == 1
    assert [e["input"] for e in info["exclusions"] if e["viewport_width_px"] == 1000] == ["touch"]

    out = tmp_path / "report.html"
    assert main(["study", "analyze", str(study), "--db", f"sqlite:///{db}", "--bootstrap", "20",
                 "--report", str(out)]) == 0
    html = out.read_text()
    assert "Participation and viewing conditions" in html


def test_participation_counts_in_the_text_report(study, tmp_path, capsys):
    """Without a browser: the same counts through the API (viewing objects sent as the page sends them)."""
    db = tmp_path / "responses.sqlite"
    view = {"screen_width_px": 1920, "screen_height_px": 1080, "device_pixel_ratio": 2.0, "viewport_width_px": 1280,
            "viewport_height_px": 800, "input": "mouse", "browser": "Firefox 133"}
    with ServerProcess(study, db_url=f"sqlite:///{db}") as server:
        def start(**v):
            return httpx.post(server.base + "/api/sessions", json={"viewing": {**view, **v}}, timeout=10)

        a = start().json()
        for t in a["trials"]:
            assert httpx.post(f"{server.base}/api/sessions/{a['session']}/responses",
                              json={"index": t["index"], "side": "left", "rt_ms": 800}, timeout=10).status_code == 200
        b = start(viewport_width_px=1024).json()
        r = httpx.post(f"{server.base}/api/sessions/{b['session']}/return", json={"reason": "withdrew"}, timeout=10)
        assert r.status_code == 200 and r.json()["status"] == "stored"
        assert httpx.post(f"{server.base}/api/sessions/{a['session']}/return", json={"reason": "withdrew"},
                          timeout=10).status_code == 409  # a complete participation cannot be returned
        assert start(viewport_width_px=799).status_code == 403
        assert start(input="touch").status_code == 403
        assert start(browser="<script>").status_code == 400
        assert start(device_pixel_ratio=True).status_code == 400
    assert main(["study", "analyze", str(study), "--db", f"sqlite:///{db}", "--bootstrap", "20"]) == 0
    text = capsys.readouterr().out
    assert ("Participation: 2 started, 1 complete, 0 incomplete, 1 returned; 2 excluded by viewing rules "
            "(small viewport: 1, touch: 1)") in text
    assert "browsers {'Firefox 133': 2}" in text
