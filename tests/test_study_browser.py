"""End to end in real headless Chromium (Debian's, driven by Playwright with executable_path):
a participant completes a study against a real server over a flaky network, reloads midway,
and the database then holds exactly their answers."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import httpx
import pytest

from study.stimuli import make_demo_study
from study.storage import pseudonym
from study.testing import ServerProcess

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-quic"]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("browser-study")
    make_demo_study(d, parts=("bokeh", "fog"), items=3, width=48, repeats=1, catch_trials=1)
    (d / "instructions.html").write_text("<p id='sfx-test-instructions'>Click the photo that looks more natural.</p>")
    import json

    m = json.loads((d / "study.json").read_text())
    m["instructions"] = ["instructions.html"]
    (d / "consent.html").write_text("<p id='sfx-test-consent'>You take part anonymously. Do you agree?</p>")
    m["consent"] = "consent.html"
    (d / "study.json").write_text(json.dumps(m))
    return d


def test_participant_completes_study_in_chromium(study, tmp_path):
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium must be installed (scripts/setup.sh)"
    token = "browser-participant-1"
    with ServerProcess(study, db_url=f"sqlite:///{tmp_path / 'responses.sqlite'}") as server, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
        try:
            context = browser.new_context(viewport={"width": 1000, "height": 700})
            page = context.new_page()
            problems = []
            page.on("console", lambda m: problems.append(m.text)
                    if m.type == "error" and "ERR_CONNECTION_RESET" not in m.text else None)
            page.on("pageerror", lambda e: problems.append(str(e)))
            # a flaky network: every third answer request is dropped before it reaches the server, and
            # every fifth reaches the server but its reply is lost (the retry must not duplicate it)
            seen = {"n": 0, "dropped": 0, "reply_lost": 0}

            def flaky(route):
                seen["n"] += 1
                if seen["n"] % 3 == 0:
                    seen["dropped"] += 1
                    route.abort("connectionreset")
                elif seen["n"] % 5 == 0:
                    route.fetch()  # the server stores the answer ...
                    seen["reply_lost"] += 1
                    route.abort("connectionreset")  # ... but the browser never hears back
                else:
                    route.continue_()

            page.route("**/responses", flaky)
            # any request leaving loopback would be a CDN dependency
            outside = []
            page.on("request", lambda r: outside.append(r.url) if not r.url.startswith(server.base) else None)

            page.goto(f"{server.base}/?token={token}")
            page.wait_for_selector("#sfx-test-consent")
            page.click("#jspsych-html-button-response-btngroup button[data-choice='0']")  # I agree
            page.wait_for_selector("#sfx-test-instructions")
            page.click("#jspsych-instructions-next")
            clicked: dict[int, str] = {}
            reloaded = False
            while True:
                page.wait_for_selector("button.sfx-choice, #jspsych-html-button-response-btngroup button, .sfx-results",
                                       timeout=30000)
                if page.query_selector(".sfx-results"):
                    break
                choice = page.query_selector("button.sfx-choice")
                if choice is None:  # "Part k of n"
                    page.click("#jspsych-html-button-response-btngroup button")
                    continue
                page.wait_for_function("() => window.__stereofx.current !== undefined")
                index = page.evaluate("() => window.__stereofx.current")
                assert page.query_selector("#jspsych-progressbar-container") is not None
                side = "left" if index % 2 == 0 else "right"
                page.wait_for_function("() => [...document.querySelectorAll('button.sfx-choice img')]"
                                       ".every(i => i.complete && i.naturalWidth > 0)")
                if index == 0:
                    page.screenshot(path=str(tmp_path / "trial.png"))
                page.click(f"button.sfx-choice[data-side='{side}']")
                assert index not in clicked, f"trial {index} shown twice"
                clicked[index] = side
                if len(clicked) == 5 and not reloaded:
                    reloaded = True
                    page.reload()
                    page.wait_for_function("() => window.__stereofx && window.__stereofx.resumedAt !== undefined")
                    assert page.evaluate("() => window.__stereofx.resumedAt") == 5
            page.wait_for_function("() => window.__stereofx.finished === true")
            results_text = page.inner_text(".sfx-results")
            assert "bokeh" in results_text and "votes" in results_text
            page.screenshot(path=str(tmp_path / "results.png"))
            if os.environ.get("STEREOFX_SCREENSHOTS"):
                for name in ("trial.png", "results.png"):
                    shutil.copy(tmp_path / name, Path(os.environ["STEREOFX_SCREENSHOTS"]) / name)
            assert seen["dropped"] >= 2 and seen["reply_lost"] >= 1, "the flaky route should have interfered"
            assert outside == [] and problems == []

            # a second participation with the same link, in a fresh browser profile, is refused
            other = browser.new_context().new_page()
            other.goto(f"{server.base}/?token={token}")
            other.wait_for_function("() => window.__stereofx && window.__stereofx.refused === 409")
            assert "already taken part" in other.inner_text("body")
        finally:
            browser.close()
        rows = httpx.get(server.base + "/admin/export.json", headers=server.admin_headers).json()["responses"]
    n_trials = 2 * (3 + 1 + 1)
    assert len(clicked) == n_trials
    assert len({r["participant"] for r in rows}) == 1
    assert [r["trial_index"] for r in rows] == list(range(n_trials))
    assert {r["trial_index"]: r["chosen_side"] for r in rows} == clicked
    assert all(r["rt_ms"] > 0 for r in rows)
    assert rows[0]["participant"] != pseudonym(token)
