"""Realism machinery (evaluation.realism): registry, runner, table, CLI, and the fog study on a real render."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evaluation import realism
from evaluation.realism import RealismContext, Row, corrected_psnr, psnr_8bit, register, run_realism, write_tables


@pytest.fixture(scope="module")
def planes_scene(tmp_path_factory):
    """A tiny real synth scene (planes family, Mitsuba render) with fog and bokeh references."""
    from synth.dataset import generate_scene

    folder = tmp_path_factory.mktemp("realism") / "planes-00000"
    generate_scene(folder, family="planes", seed=0, width=40, height=30, spp=4,
                   references=[{"id": "fog_0", "effect": "fog", "params": {"density_per_m": 0.05}}])
    return folder


def test_psnr_helpers():
    a = np.full((4, 5, 3), 0.5, np.float32)
    assert psnr_8bit(a, a) == float("inf")
    b = a.copy()
    b[0, 0] = 0.6
    p = psnr_8bit(a, b)
    assert 20 < p < 60
    mask = np.zeros((4, 5), bool)
    mask[1:] = True
    assert psnr_8bit(a, b, mask) == float("inf")
    # removing the reference's noise can only raise the PSNR; a noise-free floor changes nothing much
    assert corrected_psnr(a, b, 40.0) > p
    assert corrected_psnr(a, b, 200.0) == pytest.approx(p, abs=1e-6)
    assert np.isnan(corrected_psnr(a, b, None))


def test_registry_runner_and_tables(planes_scene, tmp_path):
    calls = []

    @register("dummy", families=("planes",), order=99)
    def dummy(scene, ctx):
        calls.append(scene.name)
        img = ctx.clear_hdr()
        return [Row("dummy", ctx.family, scene.name, "none", "thesis", psnr_db=psnr_8bit(img, img)),
                {"effect": "dummy", "family": ctx.family, "scene": scene.name, "reference": "none", "model": "new",
                 "metric": "spearman", "value": 0.95}]

    @register("broken", families=("planes",), order=98)
    def broken(scene, ctx):
        raise ValueError("boom")

    try:
        rows, notes = run_realism([planes_scene.parent], effects=["dummy", "broken"])
    finally:
        realism.STUDIES.pop("dummy")
        realism.STUDIES.pop("broken")
    assert calls == ["planes-00000"]
    assert [r["status"] for r in rows] == ["error", "ok", "ok"]
    assert "boom" in rows[0]["note"]
    md = write_tables(rows, tmp_path / "realism.md", header="# t\n", notes=notes)
    text = md.read_text()
    assert "| dummy | planes | none | overall | model | thesis | PSNR dB | ∞ |" in text
    assert "spearman" in text and (tmp_path / "realism.csv").read_text().count("\n") == 4
    with pytest.raises(Exception, match="unknown realism effect"):
        run_realism([planes_scene.parent], effects=["nope"])


def test_fog_study_on_a_real_render(planes_scene):
    rows, _ = run_realism([planes_scene], effects=["fog"])
    ok = [r for r in rows if r["status"] == "ok"]
    models = {r["model"] for r in ok}
    assert {"thesis (best fit)", "thesis (recorded)", "physical"} <= models
    for r in ok:
        assert np.isfinite(r["psnr_db"]) and r["psnr_db"] > 10
        assert r["effect"] == "fog" and r["reference"] == "fog_0"
    model_rows = [r for r in ok if r["split"] == "model"]
    # planes: the thesis model stays the default (the physical one is the default for landscapes only)
    assert [r["model"] for r in model_rows if r["default"]] == ["thesis (best fit)", "thesis (best fit)"]
    # the depth/total split: the models also run on the depth estimated from the pair
    assert {(r["model"], r["split"]) for r in ok if r["split"] != "model"} == {
        (m, s) for m in ("thesis (best fit)", "thesis (recorded)", "physical") for s in ("depth", "total")} | {
        (m, s) for m in ("thesis (best fit)", "thesis (recorded)", "physical", "physical (segment-median, before)",
                         "physical (normals as estimated, before)")
        for s in ("depth (own pipeline)", "total (own pipeline)")}  # each model with its command's depth (issue 23)
    assert not any(r["default"] for r in ok if r["model"].endswith(", before)"))
    own = {r["model"]: r["note"] for r in ok if r["split"] == "total (own pipeline)"}
    assert "fog-transmittance" in own["physical"] and "segment-median" in own["thesis (recorded)"]
    # the best fit is at least as good as the recorded thesis parameters (it starts there)
    by = {(r["model"], r["part"]): r["psnr_db"] for r in model_rows}
    assert by[("thesis (best fit)", "overall")] >= by[("thesis (recorded)", "overall")] - 1e-6


def test_bench_realism_cli(planes_scene, tmp_path):
    out = tmp_path / "o"
    res = subprocess.run([sys.executable, "-m", "stereofx", "bench", "--realism", "--data", str(planes_scene.parent),
                          "--effects", "fog", "--out", str(out)], capture_output=True, text=True,
                         env={**__import__("os").environ, "STEREOFX_QUIET": "1"})
    assert res.returncode == 0, res.stderr
    assert "thesis (best fit)" in (out / "realism.md").read_text()
    bad = subprocess.run([sys.executable, "-m", "stereofx", "bench", "--realism", "--size", "big", "--out", str(out)],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--size" in bad.stderr and "Traceback" not in bad.stderr
    meta = json.loads((planes_scene / "meta.json").read_text())
    assert meta["family"] == "planes"


def test_physical_fog_term_split(planes_scene, tmp_path):
    """benchmarks/fog_terms.py: the physical fog's terms swapped between exact and estimated depth."""
    from evaluation.realism.fog_terms import TERM_ROWS, physical_term_split

    from reference.io import read_scene

    ctx = RealismContext(folder=planes_scene, meta=json.loads((planes_scene / "meta.json").read_text()), family="planes")
    ctx.scene = read_scene(planes_scene)
    z = ctx.gt_depth()
    # with the exact depth as the "own" one every swap is the identity: each row is the exact render
    same = {r["row"]: r["psnr_db"] for r in physical_term_split(planes_scene, depth=z)}
    assert list(same) == list(TERM_ROWS)
    for row in TERM_ROWS:
        ref = same["exact depth"] if "normals" in row or row.endswith("depth") else same["exact (T·I·r + L_in)"]
        assert same[row] == pytest.approx(ref, abs=1e-6), row
    # with the depth from the pair: every row renders and scores
    own = {r["row"]: r["psnr_db"] for r in physical_term_split(planes_scene)}
    assert all(np.isfinite(v) and v > 10 for v in own.values())
    res = subprocess.run([sys.executable, "benchmarks/fog_terms.py", str(planes_scene.parent), "--light", "--out",
                          str(tmp_path / "t.md")], capture_output=True, text=True, cwd=Path(__file__).parents[1],
                         env={**__import__("os").environ, "STEREOFX_QUIET": "1"})
    assert res.returncode == 0, res.stderr
    table = (tmp_path / "t.md").read_text()
    assert "| own + exact r |" in table and "planes (mean of 1)" in table
    assert "| exact depth, auto sun and sky |" in table  # --light: the light estimated from the image
    for bad in (["--refine", "nope", str(planes_scene)], [str(tmp_path / "empty")]):
        res = subprocess.run([sys.executable, "benchmarks/fog_terms.py", *bad], capture_output=True, text=True,
                             cwd=Path(__file__).parents[1])
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and res.stderr.startswith("error:"), res.stderr


def test_realism_fog_night_script_rejects_bad_counts():
    """benchmarks/realism_fog_night.py: a clear one-line error and exit 2 before anything is rendered."""
    for bad in (["--count", "0"], ["--spp", "1"]):
        res = subprocess.run([sys.executable, "benchmarks/realism_fog_night.py", *bad, "--out", "/nonexistent/x"],
                             capture_output=True, text=True, cwd=Path(__file__).parents[1])
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and res.stderr.startswith("error:"), res.stderr
