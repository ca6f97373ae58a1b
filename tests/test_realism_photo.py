"""The realism benchmark's photo path (issue 17): effects from the 8-bit / JPEG image beside the exact HDR."""

from __future__ import annotations

import numpy as np
import pytest

from evaluation.realism.photo import jpeg_roundtrip, lamps_with_star


@pytest.fixture(scope="module")
def night_scene(tmp_path_factory):
    """A tiny real synth night street (Mitsuba) with bokeh, fog and star references."""
    from synth.dataset import generate_scene

    folder = tmp_path_factory.mktemp("realism_photo") / "night_street-00003"
    generate_scene(folder, family="night_street", seed=3, width=96, height=72, spp=4,
                   references=[{"id": "bokeh_0", "effect": "bokeh", "params": {"f_number": 1.4}},
                               {"id": "star_0", "effect": "star", "params": {"blades": 6, "f_number": 22.0}}])
    return folder


def test_lamps_with_star_counts_visible_star_light():
    base = np.full((40, 60, 3), 0.01, np.float32)
    out = base.copy()
    out[15:26, 10:21] += 0.2  # light around the first lamp only
    lights = [{"visible": True, "in_frame": True, "centroid_px": [15.0, 20.0]},
              {"visible": True, "in_frame": True, "centroid_px": [45.0, 20.0]},
              {"visible": False, "in_frame": True, "centroid_px": [30.0, 30.0]}]
    assert lamps_with_star(base, out, lights) == (1, 2)


def test_jpeg_roundtrip_is_lossy_and_unclips_lamp_cores():
    rng = np.random.default_rng(0)
    img = (0.02 + 0.05 * rng.random((48, 64, 3))).astype(np.float32)
    img[20:23, 30:33] = 1.0
    j = jpeg_roundtrip(img)
    assert j.shape == img.shape and j.dtype == np.float32
    assert 0 < float(np.abs(j - img).mean()) < 0.02
    assert (j.min(axis=2) >= 1.0).sum() < 9  # ringing: the core is no longer exactly clipped


@pytest.mark.filterwarnings("ignore:An input array is constant")
def test_photo_study_on_a_real_night_render(night_scene):
    from evaluation.realism import run_realism

    rows, _ = run_realism([night_scene], effects=["photo"])
    assert rows and all(r["status"] == "ok" for r in rows), [r["note"] for r in rows if r["status"] != "ok"]
    psnr = {(r["effect"], r["model"]): r["psnr_db"] for r in rows if r["metric"] == ""}
    gap = {(r["effect"], r["model"]): r["value"] for r in rows if r["metric"] == "gap_to_hdr_db"}
    for depth in ("exact", "matched"):
        assert gap[("photo:bokeh", f"HDR, {depth} depth")] == 0.0
        for inp in ("8-bit", "JPEG q90"):
            key = ("photo:bokeh", f"{inp}, none, {depth} depth")
            assert 5 < psnr[key] < 80
            # the gap is the HDR row's PSNR minus this one's, same depth
            assert gap[key] == pytest.approx(psnr[("photo:bokeh", f"HDR, {depth} depth")] - psnr[key])
        assert ("photo:bokeh", f"8-bit, auto, {depth} depth") in psnr
        assert ("photo:fog", f"8-bit, {depth} depth") not in psnr  # no fog reference in this scene
    cover = {r["model"]: r["value"] for r in rows if r["metric"] == "lamps_with_star"}
    assert set(cover) >= {"8-bit, thesis, exact depth", "8-bit, thesis, luminance=energy, exact depth"}
    assert all(0.0 <= v <= 1.0 for v in cover.values() if v == v)
    # one-pixel lamps of a 96-px night street: the energy stars cover at least as many as the thesis'
    assert cover["8-bit, thesis, luminance=energy, exact depth"] >= cover["8-bit, thesis, exact depth"]
