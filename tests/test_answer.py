"""The answer at the top of the report: derived from the results table, vacuous pairs excluded."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from evaluation import stats
from evaluation.answer import answer_table, changed_only, excluded_pairs, family_of, resolvable_db
from evaluation.benchmark import CHANGE_PART, COLUMNS, run_benchmark
from evaluation.report import write_report


def _rows(effect, family, n, values: dict, *, floor=np.nan, changed=0.5, seed0=0):
    """Results-table rows: ``n`` scenes of ``family``, one reference each, depth-part PSNR and
    FLIP per refiner, and the effect's changed fraction."""
    rows = []
    for i in range(n):
        scene = f"{family}-{seed0 + i:05d}"
        for refiner, (psnr, flip) in values.items():
            for metric, v in (("psnr", psnr[i]), ("flip", flip[i])):
                rows.append({c: "" for c in COLUMNS} | dict(kind="effect", dataset="synth", scene=scene, matcher="m",
                                                            refiner=refiner, effect=effect, reference=f"{effect}_0",
                                                            part="depth", metric=metric, value=float(v),
                                                            noise_floor_db=floor, status="ok"))
            rows.append({c: "" for c in COLUMNS} | dict(kind="effect", dataset="synth", scene=scene, matcher="m",
                                                        refiner=refiner, effect=effect, reference=f"{effect}_0",
                                                        part=CHANGE_PART, metric="changed_fraction", value=changed,
                                                        noise_floor_db=np.nan, status="ok"))
    return rows


def test_answer_table_is_derived_from_the_results_table():
    rng = np.random.default_rng(4)
    n = 10
    base = rng.uniform(25, 35, n)
    noise = lambda: rng.normal(0, 0.05, n)  # noqa: E731
    # fog on planes: guided clearly best, the thesis' segment-median 3 dB behind
    planes = {"guided": (base + 3 + noise(), 0.05 - 0.001 * base / 10),
              "segment-median": (base + noise(), 0.08 + 0 * base),
              "gaussian": (base - 2 + noise(), 0.1 + 0 * base)}
    # fog on landscapes: segment-median best by 10 dB
    land = {"guided": (base + noise(), 0.09 + 0 * base), "segment-median": (base + 10 + noise(), 0.02 + 0 * base),
            "gaussian": (base - 1 + noise(), 0.1 + 0 * base)}
    # bokeh: all three identical within noise -> no measurable difference
    tie = {r: (base + rng.normal(0, 1.0, n), 0.03 + rng.normal(0, 0.001, n))
           for r in ("guided", "matting-layered", "gaussian")}
    df = pd.DataFrame(_rows("fog", "planes", n, planes, floor=30.0) + _rows("fog", "landscape", n, land, seed0=20)
                      + _rows("bokeh", "portrait", n, tie, floor=30.0), columns=COLUMNS)
    a = answer_table(df).set_index(["effect", "family"])
    assert set(a.index) == {("fog", "planes"), ("fog", "landscape"), ("fog", "all scenes"), ("bokeh", "portrait")}
    p = a.loc[("fog", "planes")]
    assert p.leader == "guided" and p.recommended == "guided" and p.verdict == "use guided"
    assert p.thesis_choice == "segment-median" and p.runner_up == "segment-median"
    # the margins are the paired means of the table's own numbers, with a CI around them
    want = float(np.mean(planes["guided"][0] - planes["segment-median"][0]))
    assert p.vs_thesis == pytest.approx(want) and p.vs_runner_up == pytest.approx(want)
    assert p.vs_thesis_ci_low < want < p.vs_thesis_ci_high
    assert p.vs_thesis_flip == pytest.approx(float(np.mean(planes["segment-median"][1] - planes["guided"][1])))
    assert p.scenes == n and p.blocks == n
    # the recommendation is stats.ranking's tier 1 on the family's blocks
    r = stats.ranking(df[df.scene.str.startswith("planes")], kind="effect", metric="psnr", effect="fog", part="depth")
    assert p.recommended == ", ".join(r.loc[r.tier == 1, "refiner"])
    lnd = a.loc[("fog", "landscape")]
    assert lnd.leader == "segment-median" and lnd.vs_thesis == 0 and lnd.thesis_tier == 1
    assert np.isnan(lnd.noise_floor_db) and np.isnan(lnd.resolvable_db)  # no floor recorded there
    b = a.loc[("bokeh", "portrait")]
    assert b.verdict == "no measurable difference" and set(b.recommended.split(", ")) == set(tie)
    # the resolvable difference comes from the floor; the 0.x dB tie margins are below it
    assert b.resolvable_db == pytest.approx(resolvable_db(b.leader_mean, 30.0))
    assert "runner-up" in b.below_floor
    # change the table and the answer follows
    df2 = df.copy()
    sel = (df2.effect == "fog") & df2.scene.str.startswith("planes") & (df2.refiner == "gaussian") & (df2.metric == "psnr")
    df2.loc[sel, "value"] += 20
    assert answer_table(df2).set_index(["effect", "family"]).loc[("fog", "planes")].leader == "gaussian"


def test_resolvable_difference_is_the_reference_noise_in_error_energy():
    # leader at 40 dB, floor 30 dB: a result is resolvable once its error energy exceeds the
    # leader's by the reference's render-to-render noise
    m, n = 10 ** (-40 / 10), 10 ** (-30 / 10)
    delta = resolvable_db(40.0, 30.0)
    assert -10 * np.log10(m + n) == pytest.approx(40.0 - delta)
    assert resolvable_db(10.0, 40.0) == pytest.approx(0.0, abs=0.01)  # far below the floor: all resolvable
    assert np.isnan(resolvable_db(30.0, np.nan))


def test_family_of():
    assert family_of("synth", "night_street-00006") == "night_street"
    assert family_of("middlebury", "motorcycle-half") == "middlebury (real)"


@pytest.fixture(scope="module")
def unchanged_run(tmp_path_factory):
    """A real run on the (dimmed) planes pair, which has no clipped highlights, with fog and star."""
    from conftest import make_planes_pair
    from reference.camera import StereoCamera
    from reference.io import write_scene

    root = tmp_path_factory.mktemp("ans")
    left, right, disp, occ = make_planes_pair(width=80, height=56)
    # dimmed far below white: no clipped (near-255) pixel, so star has no highlight to draw on
    left, right = left * 0.4, right * 0.4
    assert left.max() < 0.5
    cam = StereoCamera(focal_px=100.0, baseline_m=0.1, cx=39.5, cy=27.5, width=80, height=56)
    write_scene(root / "data" / "planes", left=left, right=right, camera=cam, ndisp=16, disparity=disp,
                mask_nocc=np.where(occ, 128, 255).astype(np.uint8))
    df = run_benchmark(root / "data", out=root / "out", matchers=["opencv-sgbm"], refiners=["gaussian", "scanline"],
                       effects=["fog", "star"], workers=0)
    return root / "out", df


def test_effect_that_changes_nothing_is_reported_at_the_top_and_excluded(unchanged_run):
    out, df = unchanged_run
    ch = df[(df.part == CHANGE_PART) & (df.metric == "changed_fraction")]
    assert (ch[ch.effect == "star"].value == 0).all() and (ch[ch.effect == "fog"].value > 0.5).all()
    ex = excluded_pairs(df)
    assert list(map(tuple, ex[["scene", "effect"]].to_numpy())) == [("planes", "star")]
    kept, _ = changed_only(df)
    assert not ((kept.kind == "effect") & (kept.effect == "star")).any()
    assert ((kept.kind == "effect") & (kept.effect == "fog")).any()
    # the star rows of the full table are a vacuous tie (100 dB each) the rankings must not show
    star = df[(df.effect == "star") & (df.part == "depth") & (df.metric == "psnr")]
    assert len(star) and (star.value.clip(upper=100) == 100).all()
    a = answer_table(df)
    assert list(a.effect) == ["fog"]
    text = write_report(out).read_text(encoding="utf-8")
    warn, answer, rankings = text.index("class=warn"), text.index("id=answer"), text.index("<h2>Rankings</h2>")
    assert warn < answer < text.index("How to read this page") < rankings
    head = text[warn:answer]
    assert "1 scene/effect pair(s) excluded" in head and "<b>star</b>: 1 pair(s) — planes" in head
    body = text[rankings:text.index("<h2>The thesis")]
    assert "fog — flip" in body and "star —" not in body
    # the answer section comes before everything else on the page and shows the table's numbers
    first_h2 = text.index("<h2")
    assert text[first_h2:].startswith("<h2 id=answer>")
    fog = a.iloc[0]
    assert f"{fog.leader_mean:.1f} dB" in text[answer:rankings]
