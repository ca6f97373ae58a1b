"""Benchmark runner, statistics and the ``stereofx bench`` command, on real data."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from evaluation import stats
from evaluation.benchmark import (
    CHANGE_PART,
    COLUMNS,
    available_matchers,
    available_refiners,
    discover_scenes,
    read_table,
    run_benchmark,
)
from reference.errors import StereofxError
from stereofx.cli import main


@pytest.fixture(scope="module")
def middlebury_dir(tmp_path_factory):
    """A data-set folder holding the real Motorcycle scene exactly as Middlebury distributes
    it: im0.png, im1.png, calib.txt, disp0GT.pfm and nothing else."""
    from reference.data import write_motorcycle

    root = tmp_path_factory.mktemp("mb") / "middlebury"
    write_motorcycle(root / "Motorcycle")
    assert sorted(p.name for p in (root / "Motorcycle").iterdir()) == ["calib.txt", "disp0GT.pfm", "im0.png",
                                                                         "im1.png"]
    return root


@pytest.fixture(scope="module")
def planes_dir(tmp_path_factory):
    """The tiny planes pair as a scene folder with an occlusion mask."""
    from conftest import make_planes_pair
    from reference.camera import StereoCamera
    from reference.io import write_scene

    left, right, disp, occ = make_planes_pair()
    mask = np.where(occ, 128, 255).astype(np.uint8)
    root = tmp_path_factory.mktemp("planes") / "toy"
    cam = StereoCamera(focal_px=100.0, baseline_m=0.1, cx=47.5, cy=31.5, width=96, height=64)
    write_scene(root / "planes", left=left, right=right, camera=cam, ndisp=16, disparity=disp, mask_nocc=mask)
    return root


def test_bench_data_on_middlebury_as_distributed(middlebury_dir, tmp_path, capsys):
    matchers = [m for m in ("sgm", "opencv-sgbm") if m in available_matchers()]
    methods = [m for m in ("gaussian", "joint-bilateral", "scanline") if m in available_refiners()]
    assert matchers and methods
    out = tmp_path / "out"
    rc = main(["bench", "--data", str(middlebury_dir), "--matchers", *matchers, "--methods", *methods,
               "--scale", "0.25", "--workers", "0", "--out", str(out)])
    assert rc == 0
    df = read_table(out / "results.parquet")
    csv = read_table(out / "results.csv")
    assert list(df.columns) == COLUMNS and len(csv) == len(df)
    # every matcher x refinement (and the raw disparity) is scored on the real scene
    scored = df[(df.kind == "disparity") & (df.status == "ok") & (df.metric == "total_bad-2")]
    for m in matchers:
        for r in ["none", *methods]:
            got = scored[(scored.matcher == m) & (scored.refiner == r)]
            assert set(got.region) == {"all", "nonocc", "disc"}, (m, r)
            assert ((got.value >= 0) & (got.value <= 1)).all()
    # effects: no physical reference in a Middlebury folder -> only the depth part, with a note;
    # an effect whose implementation is missing is skipped with a note, never an error
    eff = df[df.kind == "effect"]
    assert not (eff.status == "error").any(), eff[eff.status == "error"].note.unique()
    assert set(eff[eff.status == "ok"].part) <= {"depth", CHANGE_PART}  # and how much the effect changed
    assert (eff.status == "skipped").all() or (eff.status == "ok").any()
    notes = set(df[df.kind == "note"].note)
    if (eff.status == "ok").any():
        assert any("only the depth part" in n for n in notes)
    assert any("mask0nocc" in n for n in notes)
    assert (out / "report.html").exists()
    err = capsys.readouterr().err
    assert "report" in err


def test_failing_registry_entries_are_recorded_not_fatal(planes_dir, tmp_path, monkeypatch):
    import reference.refine as rf
    import reference.stereo as st

    def broken_matcher(left, right, **kw):
        raise RuntimeError("matcher exploded")

    calls = {"n": 0}

    def broken_refiner(disparity, image=None, **kw):
        calls["n"] += 1
        raise ZeroDivisionError("refiner exploded")

    def needs_scribbles(disparity, image=None, **kw):
        raise StereofxError("needs scribbles")

    monkeypatch.setitem(st.MATCHERS, "broken", broken_matcher)
    monkeypatch.setitem(rf.REFINERS, "broken", broken_refiner)
    monkeypatch.setitem(rf.REFINERS, "picky", needs_scribbles)
    df = run_benchmark(planes_dir, out=tmp_path, matchers=["broken", "opencv-sgbm"], refiners=["broken", "picky"],
                       effects=["fog"], workers=0)
    bad = df[df.status != "ok"]
    assert (bad[bad.matcher == "broken"].note.str.contains("matcher exploded")).all()
    assert len(bad[bad.matcher == "broken"]) == 3  # none, broken, picky: one row each
    r = bad[(bad.matcher == "opencv-sgbm") & (bad.refiner == "broken")]
    assert (r.status == "error").all() and r.note.str.contains("ZeroDivisionError").all()
    p = bad[(bad.matcher == "opencv-sgbm") & (bad.refiner == "picky")]
    assert (p.status == "skipped").all() and p.note.str.contains("scribbles").all()
    # the raw disparity of the working matcher was still scored, with the occlusion mask
    ok = df[(df.matcher == "opencv-sgbm") & (df.refiner == "none") & (df.status == "ok") & (df.kind == "disparity")]
    assert {"all", "nonocc", "disc"} <= set(ok.region)
    n_all = ok[(ok.region == "all") & (ok.metric == "n")].value.iloc[0]
    n_nocc = ok[(ok.region == "nonocc") & (ok.metric == "n")].value.iloc[0]
    assert n_nocc < n_all
    # cached: a second run recomputes nothing and gives the same table
    before = calls["n"]
    df2 = run_benchmark(planes_dir, out=tmp_path, matchers=["broken", "opencv-sgbm"], refiners=["broken", "picky"],
                        effects=["fog"], workers=0)
    assert calls["n"] == before
    pd.testing.assert_frame_equal(df.reset_index(drop=True), df2.reset_index(drop=True))


def test_dask_local_cluster_matches_in_process(planes_dir, tmp_path):
    kw = dict(matchers=["opencv-sgbm"], refiners=[r for r in ("gaussian",) if r in available_refiners()],
              effects=["fog"])
    a = run_benchmark(planes_dir, out=tmp_path / "a", workers=0, **kw)
    b = run_benchmark(planes_dir, out=tmp_path / "b", workers=1, **kw)
    key = ["kind", "matcher", "refiner", "effect", "region", "part", "metric"]
    a = a[a.kind != "time"].sort_values(key).reset_index(drop=True)
    b = b[b.kind != "time"].sort_values(key).reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b)
    run = json.loads((tmp_path / "b" / "run.json").read_text())
    assert run["matchers"] == ["opencv-sgbm"] and run["scenes"][0]["name"] == "planes"


def test_discovery_and_user_errors(planes_dir, tmp_path, capsys):
    refs = discover_scenes(planes_dir)
    assert [(r.dataset, r.name) for r in refs] == [("toy", "planes")]
    assert discover_scenes(planes_dir / "planes")[0].name == "planes"  # a scene folder is a data set of one
    assert discover_scenes(planes_dir.parent)[0].dataset == "toy"  # two levels deep
    with pytest.raises(StereofxError, match="no scene folders"):
        discover_scenes(tmp_path)
    with pytest.raises(StereofxError, match="unknown refiner 'nope'"):
        run_benchmark(planes_dir, out=tmp_path / "x", refiners=["nope"], workers=0)
    assert main(["bench", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "data folder not found" in capsys.readouterr().err
    assert main(["bench"]) == 2
    assert "nothing to do" in capsys.readouterr().err
    assert main(["bench", "--quick", "--data", str(planes_dir)]) == 2


# ----------------------------------------------------------------------------- statistics
def _table(values: dict, *, metric="flip", kind="effect", part="depth") -> pd.DataFrame:
    rows = []
    for refiner, vals in values.items():
        for i, v in enumerate(vals):
            rows.append({c: "" for c in COLUMNS} | dict(kind=kind, dataset="d", scene=f"s{i}", matcher="m",
                                                        refiner=refiner, effect="fog", reference="r", part=part,
                                                        metric=metric, value=float(v), noise_floor_db=np.nan,
                                                        status="ok"))
    return pd.DataFrame(rows, columns=COLUMNS)


def test_bootstrap_ci_covers_the_mean():
    rng = np.random.default_rng(3)
    v = rng.normal(5.0, 1.0, 200)
    lo, hi = stats.bootstrap_ci(v, seed=1)
    se = v.std(ddof=1) / np.sqrt(v.size)
    assert lo < v.mean() < hi
    assert hi - lo == pytest.approx(2 * 1.96 * se, rel=0.15)  # agrees with the normal-theory interval
    assert stats.bootstrap_ci([2.0]) == (2.0, 2.0)
    assert np.isnan(stats.bootstrap_ci([np.nan])[0])


def test_paired_tests_and_holm_against_scipy():
    from scipy import stats as ss

    rng = np.random.default_rng(0)
    base = rng.normal(0.1, 0.02, 12)
    vals = {"a": base, "b": base + 0.01 + rng.normal(0, 0.002, 12), "c": base + rng.normal(0, 0.002, 12)}
    df = _table(vals)
    res = stats.paired_comparisons(df, kind="effect", metric="flip", effect="fog", part="depth")
    assert len(res) == 3
    ab = res[(res.a == "a") & (res.b == "b")].iloc[0]
    assert ab.p_wilcoxon == pytest.approx(ss.wilcoxon(vals["a"], vals["b"]).pvalue)
    assert ab.p_ttest == pytest.approx(ss.ttest_rel(vals["a"], vals["b"]).pvalue)
    # Holm: sort p ascending, multiply by (m - rank), running maximum, cap at 1
    p = res.p_wilcoxon.to_numpy()
    order = np.argsort(p)
    adj = np.minimum(1, np.maximum.accumulate(p[order] * (3 - np.arange(3))))
    np.testing.assert_allclose(res.p_wilcoxon_holm.to_numpy()[order], adj)
    assert ab.significant and ab.winner == "a"  # lower FLIP is better


def test_ranking_tiers_and_direction():
    rng = np.random.default_rng(1)
    base = rng.uniform(20, 30, 15)
    df = _table({"best": base + 3, "tie": base + 3 + rng.normal(0, 0.01, 15), "worst": base}, metric="psnr")
    r = stats.ranking(df, kind="effect", metric="psnr", effect="fog", part="depth")
    assert list(r.refiner[:2]) != ["worst"] and r.refiner.iloc[-1] == "worst"
    assert list(r.tier) == [1, 1, 2]
    assert "worst" in r.beats.iloc[0] and r.beats.iloc[-1] == ""
    # PSNR of identical images (inf) is capped, not propagated
    df.loc[0, "value"] = np.inf
    r2 = stats.ranking(df, kind="effect", metric="psnr", effect="fog", part="depth")
    assert np.isfinite(r2["mean"]).all()
    ranks = stats.primary_rankings(df, effect_metric="psnr")
    assert any(k.startswith("fog") for k in ranks)


def test_findings_are_computed_from_the_table():
    from evaluation.findings import compare, findings_markdown

    rng = np.random.default_rng(2)
    base = rng.uniform(0.1, 0.2, 12)
    df = _table({"segment-median": base - 0.02 + rng.normal(0, 0.001, 12), "joint-bilateral": base,
                 "gaussian": base + 0.01}, metric="flip", part="total")
    c = compare(df, "segment-median", "joint-bilateral", kind="effect", metric="flip", effect="fog", part="total")
    assert c["n"] == 12 and c["diff"] == pytest.approx(-0.02, abs=0.002) and c["p_w"] < 0.01
    md = findings_markdown(df)
    assert "### fog: total error, FLIP" in md
    line = next(ln for ln in md.splitlines() if ln.startswith("- C1 fog: segment-median beats joint bilateral"))
    assert "**holds**" in line
    assert "not enough shared scenes" in next(ln for ln in md.splitlines() if ln.startswith("- C2 bokeh:"))
