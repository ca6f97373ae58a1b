"""Votes against metrics, end to end: a study built from a real (small) benchmark run, served by the real
server, answered by simulated observers driven by one metric at a time (over HTTP; one of them in
headless Chromium), and the analysis finds the driving metric the best predictor each time."""

from __future__ import annotations

import hashlib
import json
import shutil

import httpx
import numpy as np
import pytest

from stereofx.cli import main
from study.design import load_study, trial_plan
from study.metrics import PSNR_CAP_DB, read_scores
from study.simulate import MetricObserver
from study.testing import ServerProcess

pytestmark = [pytest.mark.slow]

# six strategies + ground-truth depth + the physical reference = 8 conditions, 28 pairs per item: with
# only three strategies PSNR and FLIP ordered 38 of the 40 pairs alike and could not be told apart
REFINERS = ("gaussian", "joint-bilateral", "scanline", "weighted-median", "guided", "wls")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-quic"]


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    """Two tiny synthetic scenes (physical fog and bokeh references) through the real benchmark."""
    from evaluation.benchmark import run_benchmark
    from synth.dataset import generate_scene

    root = tmp_path_factory.mktemp("bench")
    for seed in (0, 1):
        generate_scene(root / "data" / f"planes-{seed:05d}", family="planes", seed=seed, width=96, height=64, spp=4)
    run_benchmark(root / "data", out=root / "run", matchers=["opencv-sgbm"], refiners=list(REFINERS),
                  effects=["fog", "bokeh"], workers=0)
    return root / "run"


@pytest.fixture(scope="module")
def study(bench_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "pilot"
    assert main(["study", "stimuli", "--from-bench", str(bench_run), "--out", str(out)]) == 0
    return out


def test_stimuli_from_bench_are_the_benchmarks_images(bench_run, study):
    s = load_study(study)
    assert [p["name"] for p in s.parts] == ["fog", "bokeh"]
    run = json.loads((bench_run / "run.json").read_text())
    for part in s.parts:
        assert len(part["items"]) == 2  # one per scene (one reference job each)
        for item in part["items"]:
            assert set(item["conditions"]) == {*REFINERS, "gt-depth", "reference"}
            si = int(item["id"].split("-")[0])
            cache = bench_run / "cache" / run["scenes"][si]["key"]
            for r in REFINERS:  # byte for byte the image the benchmark scored
                src = next(cache.glob(f"effect__{part['name']}_*__opencv-sgbm__{r}.png"))
                assert (study / item["conditions"][r]).read_bytes() == src.read_bytes()
    sc = read_scores(study)
    assert len(sc) == 2 * 2 * 8 and {"psnr", "ssim", "ciede2000", "flip", "sha256"} <= set(sc.columns)
    ref = sc[sc.condition == "reference"]
    assert np.isinf(ref.psnr).all() and (ref.flip == 0).all() and (ref.ssim == 1).all()
    others = sc[sc.condition != "reference"]
    assert (others.psnr < PSNR_CAP_DB).all() and (others.flip > 0).all()
    # eight conditions: every one of an item's 28 pairs is shown
    assert sum(1 for t in trial_plan(s, seed=0) if t["part"] == "fog") == 2 * 28


def _chromium_participant(server, scores, metric, seed):
    """One participant in headless Chromium, choosing like a metric observer from the images it is shown."""
    from playwright.sync_api import sync_playwright

    obs = MetricObserver(scores, metric, noise=0.5, rng=seed)
    digests = {}

    def digest(src):
        if src not in digests:
            digests[src] = hashlib.sha256(httpx.get(server.base + src, timeout=10).content).hexdigest()
        return digests[src]

    answered = 0
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=shutil.which("chromium"), args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_context(viewport={"width": 1100, "height": 700}).new_page()
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(server.base + "/")
            while True:
                page.wait_for_selector("button.sfx-choice, #jspsych-html-button-response-btngroup button, "
                                       ".sfx-results", timeout=30000)
                if page.query_selector(".sfx-results"):
                    break
                if page.query_selector("button.sfx-choice") is None:  # "Part k of n"
                    page.click("#jspsych-html-button-response-btngroup button")
                    continue
                page.wait_for_function("() => [...document.querySelectorAll('button.sfx-choice img')]"
                                       ".every(i => i.complete && i.naturalWidth > 0)")
                left = page.get_attribute("button.sfx-choice[data-side='left'] img", "src")
                right = page.get_attribute("button.sfx-choice[data-side='right'] img", "src")
                page.click(f"button.sfx-choice[data-side='{obs.choose(digest(left), digest(right))}']")
                answered += 1
            page.wait_for_function("() => window.__stereofx.finished === true")
            assert errors == []
            assert page.evaluate("() => window.__stereofx.viewing.viewport_width_px") == 1100
        finally:
            browser.close()
    return answered


@pytest.mark.browser
def test_the_driving_metric_predicts_the_votes_best(study, tmp_path, capsys):
    scores = read_scores(study)
    n_trials = load_study(study).n_trials
    for k, metric in enumerate(("psnr", "ssim", "flip")):
        db = f"sqlite:///{tmp_path / f'{metric}.sqlite'}"
        with ServerProcess(study, db_url=db) as server:
            assert main(["study", "simulate", server.base, "--observer", metric, "--participants", "40",
                         "--scores", str(study), "--noise", "0.5", "--seed", str(1 + k)]) == 0
            said = capsys.readouterr().out
            assert f"40 simulated participant(s) ({metric} observer, noise 0.5)" in said
            if k == 0:
                assert _chromium_participant(server, scores, metric, seed=99) == n_trials
            exported = httpx.get(server.base + "/admin/export.json", headers=server.admin_headers).json()["responses"]
        assert len({r["participant"] for r in exported}) == (41 if k == 0 else 40)
        assert len(exported) == n_trials * (41 if k == 0 else 40)
        out_json, plot = tmp_path / f"{metric}.json", tmp_path / f"{metric}.png"
        assert main(["study", "analyze", str(study), "--db", db, "--bootstrap", "100", "--json", str(out_json),
                     "--plot", str(plot)]) == 0
        text = capsys.readouterr().out
        assert f"Best predictor of the votes: {metric}" in text
        res = json.loads(out_json.read_text())
        table = res["metrics_vs_votes"]["metrics"]
        assert res["metrics_vs_votes"]["best"] == metric and table[0]["metric"] == metric and table[0]["rank"] == 1
        assert {r["metric"] for r in table} == {"psnr", "ssim", "ciede2000", "flip"}
        assert all(r["lo"] <= r["hi"] and 0 <= r["p_best"] <= 1 for r in table)
        assert table[0]["rho"] > 0.9 and table[0]["lo"] > 0.5 and table[0]["p_best"] > 0.5
        assert len(res["metrics_vs_votes"]["pairs"]) == 2 * 2 * 28
        # every metric observer prefers the physical reference: it tops the JOD scale of both parts
        for part in ("fog", "bokeh"):
            jod = {r["condition"]: r["jod"] for r in res["jod"] if r["part"] == part}
            assert max(jod, key=jod.get) == "reference"
        assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        if k == 0:
            _check_exports(study, db, tmp_path, res)


def _check_exports(study, db, tmp_path, res):
    """pwcmp and choix exports of the same votes give the analysis' numbers back."""
    from study.scaling import counts_from_pairs, jod_scale

    assert main(["study", "export", str(study), "--db", db, "--format", "pwcmp", "--out", str(tmp_path / "pw")]) == 0
    assert main(["study", "export", str(study), "--db", db, "--format", "choix",
                 "--out", str(tmp_path / "choix.json")]) == 0
    files = sorted((tmp_path / "pw").glob("*.csv"))
    assert len(files) == 4
    lines = files[0].read_text().strip().splitlines()
    names = lines[0].split(",")
    assert names[0] == "reference"  # pwcmp fixes its first condition at 0: the reference goes first
    m = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    assert m.sum() == 41 * 28  # every participant's 28 comparisons of this item
    ch = json.loads((tmp_path / "choix.json").read_text())["groups"]
    g = next(g for g in ch if g["items"] == names and f"{g['part']}__{g['item']}" in files[0].stem)
    assert np.array_equal(counts_from_pairs(g["n_items"], g["pairs"]), m)
    q = jod_scale(m)
    pair = next(p for p in res["metrics_vs_votes"]["pairs"]
                if f"{p['part']}__{p['item']}" == files[0].stem and {p["cond_a"], p["cond_b"]} == {names[0], names[1]})
    d = q[names.index(pair["cond_a"])] - q[names.index(pair["cond_b"])]
    assert d == pytest.approx(pair["jod_diff"], abs=1e-6)
