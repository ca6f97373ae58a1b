"""Partial-occlusion bokeh (reference.bokeh.partial_occlusion) and the bokeh/highlights/star realism studies."""

from __future__ import annotations

import numpy as np
import pytest

from reference.bokeh import bokeh
from reference.bokeh.partial_occlusion import layered_bokeh, layers_from_matte, pull_push
from reference.errors import StereofxError


def test_pull_push_fills_holes_from_known_pixels():
    v = np.full((33, 47), 0.25)
    w = np.ones((33, 47))
    w[10:20, 5:30] = 0.0
    v[10:20, 5:30] = 9.0  # garbage under the hole
    out = pull_push(v, w)
    assert np.allclose(out, 0.25)
    ramp = np.tile(np.linspace(0, 1, 64), (40, 1))
    w = np.ones_like(ramp)
    w[:, 30:34] = 0.0
    got = pull_push(ramp, w)
    assert np.abs(got - ramp)[:, 30:34].max() < 0.05
    assert np.array_equal(got[w == 1], ramp[w == 1])
    with pytest.raises(StereofxError, match="weights"):
        pull_push(ramp, w[:10])


def _hair_scene(h=48, w=64):
    """In-focus thin strands (α = 0.5) and an opaque block over a far texture (16-px waves)."""
    yy, xx = np.mgrid[:h, :w]
    wave = 0.45 + 0.4 * np.sin(2 * np.pi * xx / 16.0) * np.cos(2 * np.pi * yy / 20.0)
    back = wave[..., None] * np.array([1.0, 0.8, 0.6])
    fg = np.array([0.3, 0.2, 0.1])
    alpha = np.zeros((h, w))
    alpha[:, 20:44][(xx[:, 20:44] % 4) == 0] = 0.5  # strands
    alpha[30:, 24:40] = 1.0  # head
    img = alpha[..., None] * fg + (1 - alpha[..., None]) * back
    depth = np.where(alpha >= 0.98, 2.0, 20.0)  # centre rays of strands see the background
    return img.astype(np.float32), depth.astype(np.float32), alpha, back, fg


def test_layered_bokeh_blurs_the_background_behind_hair():
    img, depth, alpha, back, fg = _hair_scene()
    kw = dict(f_number=1.4, focus_depth_m=2.0, focal_length_mm=85.0, sensor_width_mm=36.0)
    # the truth by the compositing equation: sharp strands over the disc-blurred *full* background
    full_blur = bokeh(back.astype(np.float32), np.full(depth.shape, 20.0, np.float32), highlights=False, **kw)
    truth = alpha[..., None] * fg + (1 - alpha[..., None]) * full_blur
    lay = layered_bokeh(img, depth, alpha=alpha, **kw)
    thesis = bokeh(img, depth, occlusion="thesis", hidden=False, highlights=False, **kw)
    region = np.zeros(alpha.shape, bool)
    region[2:28, 22:42] = True  # the strands, away from the borders
    e_lay = float(np.sqrt(np.mean((lay - truth)[region] ** 2)))
    e_th = float(np.sqrt(np.mean((thesis - truth)[region] ** 2)))
    assert e_lay < 0.5 * e_th, (e_lay, e_th)
    # the opaque head stays the foreground colour
    assert np.allclose(lay[36:46, 28:36], fg, atol=0.02)


def test_layers_from_matte_and_fallback():
    img, depth, alpha, back, fg = _hair_scene()
    L = layers_from_matte(img, depth, alpha)
    assert np.allclose(L["z_fg"], 2.0)
    assert np.all(L["z_bg"] >= 2.0)
    strands = (alpha > 0.4) & (alpha < 0.6)
    assert np.allclose(L["F"][strands], fg, atol=0.25)
    kw = dict(f_number=2.0, focus_depth_m=2.0, focal_length_mm=50.0)
    same = layered_bokeh(img, depth, alpha=None, **kw)
    assert np.array_equal(same, bokeh(img, depth, highlights=False, **kw))
    _, info = layered_bokeh(img, depth, alpha=alpha, return_info=True, **kw)
    assert info["mode"] == "layered" and info["focus_depth_m"] == 2.0
    with pytest.raises(StereofxError, match="empty"):
        layered_bokeh(img, depth, alpha=np.zeros_like(alpha), **kw)


@pytest.fixture(scope="module")
def night_scene(tmp_path_factory):
    """A tiny real synth night street (Mitsuba) with a bokeh and a star reference."""
    from synth.dataset import generate_scene

    folder = tmp_path_factory.mktemp("realism_b") / "night_street-00002"
    generate_scene(folder, family="night_street", seed=2, width=96, height=72, spp=4,
                   references=[{"id": "bokeh_0", "effect": "bokeh", "params": {"f_number": 1.4}},
                               {"id": "star_0", "effect": "star", "params": {"blades": 6, "f_number": 22.0}}])
    return folder


@pytest.mark.filterwarnings("ignore:An input array is constant")
def test_studies_on_a_real_night_render(night_scene):
    from evaluation.realism import run_realism

    rows, _ = run_realism([night_scene], effects=["bokeh", "highlights", "star"])
    assert all(r["status"] == "ok" for r in rows), [r["note"] for r in rows if r["status"] != "ok"]
    by = {}
    for r in rows:
        by.setdefault((r["effect"], r["model"], r["part"], r["metric"]), []).append(r)
    for model in ("thesis", "saturate+hidden", "layered"):
        r = by[("bokeh", model, "overall", "")][0]
        assert 5 < r["psnr_db"] < 80
    # the energy estimate is far closer to the lamps' true flux than the clipped image or the thesis rule
    lr = {m: by[("highlights", m, "flux", "log10_ratio_mae")][0]["value"] for m in ("clipped", "thesis (5.32)",
                                                                                   "energy", "true HDR")}
    assert lr["true HDR"] < 0.3
    assert lr["energy"] < lr["thesis (5.32)"] - 0.5 and lr["energy"] < lr["clipped"] - 0.5
    # a perfect recovery convolved with the PSF reproduces the reference
    # a perfect recovery convolved with the PSF ranks the lamps as the reference does
    assert by[("star", "physical, true HDR", "lamp flux", "spearman")][0]["value"] > 0.9
    assert by[("star", "physical, true HDR", "lamp flux", "log10_ratio_mae")][0]["value"] < 0.3
    assert {"thesis", "physical", "physical (footprint)"} <= {k[1] for k in by if k[0] == "star"}
    assert ("highlights", "energy (footprint)", "flux", "spearman") in by
    # the depth/total split: the same models on the default matcher's depth, scored both ways
    for effect, model in (("star", "physical"), ("star", "thesis"), ("highlights", "thesis bokeh, energy"),
                          ("highlights", "thesis bokeh, clipped")):
        splits = {r["split"]: r["psnr_db"] for r in rows if (r["effect"], r["model"], r["part"]) == (effect, model,
                                                                                                 "overall")}
        assert {"model", "depth", "total"} <= set(splits), (effect, model, splits)
        assert 5 < splits["total"] < 80 and splits["depth"] > 5
