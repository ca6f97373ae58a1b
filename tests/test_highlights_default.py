"""The default highlight recovery never does worse than none (issue 17: reference.highlights_energy.recover_highlights).

Tiny synthetic night scenes with exact box-filter coverage; the reference is the same bokeh rendered from the
true radiance, so the score isolates what the recovery adds (or costs)."""

from __future__ import annotations

import numpy as np
import pytest

from reference.bokeh import bokeh
from reference.camera import StereoCamera
from reference.highlights_energy import (DEFAULT_LAYER_KEY_RATIO, NONE, SOURCE, image_key, planar_share,
                                         recover_highlights, region_labels, source_layers, supported_sources)
from reference.quality import psnr_8bit

H, W = 64, 96
CAM = StereoCamera(focal_px=300.0, baseline_m=0.1, cx=(W - 1) / 2, cy=(H - 1) / 2, width=W, height=H)
LENS = dict(f_number=1.4, focus_depth_m=4.0, camera=CAM, focal_length_mm=50.0, sensor_width_mm=16.0, seed=0)


def coverage(x, y, r, ss=8):
    """Share of each pixel covered by a disc (box filter, ss×ss supersampled)."""
    o = (np.arange(ss) + 0.5) / ss - 0.5
    yy, xx = np.mgrid[:H, :W].astype(np.float64)
    cov = np.zeros((H, W))
    for oy in o:
        for ox in o:
            cov += (xx + ox - x) ** 2 + (yy + oy - y) ** 2 <= r * r
    return cov / ss ** 2


def night_scene(*, lamp=True, spots=True):
    """A dark wall at 12 m (key 0.02 of the clip level), a lamp globe (r = 2.5 px, 6 m) exposed at the level
    the default recovery assumes, and a few one-to-three-pixel lit spots just above the clip level."""
    hdr = np.full((H, W, 3), 0.02)
    z = np.full((H, W), 12.0)
    hdr[..., 0] += np.linspace(0.0, 0.01, W)[None, :]  # a little texture: the key is not one value
    if spots:  # lit surface barely above the clip (what most clipped pixels of a night street are)
        for (y, x) in ((10, 10), (11, 10), (50, 80), (30, 70), (30, 71), (31, 70)):
            hdr[y, x] = 1.6
    if lamp:
        cov = coverage(60.3, 30.6, 2.5)
        L = DEFAULT_LAYER_KEY_RATIO * 0.02
        hdr = hdr * (1 - cov[..., None]) + L * cov[..., None]
        z = np.where(cov > 0, 6.0, z)
    return hdr.astype(np.float32), z.astype(np.float32)


def score(hdr, z, image):
    ref = bokeh(hdr, z, highlights=False, **LENS)
    return psnr_8bit(ref, bokeh(image, z, highlights=False, **LENS))


def test_clipped_lamp_with_exact_depth_wins():
    hdr, z = night_scene()
    im8 = np.minimum(hdr, 1.0)
    assert image_key(im8) < 0.05 and planar_share(im8, z) > 0.9
    out = recover_highlights(im8, depth=z, focal_px=CAM.focal_px)
    gain = score(hdr, z, out) - score(hdr, z, im8)
    assert gain > 1.0, gain  # 1.4 dB here
    # the lamp carries light; the one-to-three-pixel lit spots keep their clipped value
    assert out[30, 60].min() > 100.0
    for (y, x) in ((10, 10), (50, 80), (30, 70)):
        assert np.array_equal(out[y, x], im8[y, x])


def test_noisy_depth_recovers_nothing():
    """Matched depth is noisy on a clipped (textureless) region: the per-pixel source test cannot be trusted,
    so the default gives the image back — equal to no recovery, never below it."""
    hdr, z = night_scene()
    im8 = np.minimum(hdr, 1.0)
    rng = np.random.default_rng(0)
    noisy = (z * (1.0 + 0.05 * rng.standard_normal(z.shape))).astype(np.float32)
    assert planar_share(im8, noisy) < 0.3
    out = recover_highlights(im8, depth=noisy, focal_px=CAM.focal_px)
    assert np.array_equal(out, im8)
    assert score(hdr, noisy, out) == pytest.approx(score(hdr, noisy, im8))


@pytest.mark.parametrize("bright_key", [False, True])
def test_no_lamp_is_a_no_op(bright_key):
    """No lamp: only lit spots just above the clip (night), or a clipped sheet of paper in a bright scene."""
    hdr, z = night_scene(lamp=False)
    if bright_key:
        hdr = hdr + 0.4
        hdr[20:40, 20:44] = 1.3
    im8 = np.minimum(hdr, 1.0)
    assert region_labels(im8)[0] > 0
    out = recover_highlights(im8, depth=z, focal_px=CAM.focal_px)
    assert np.array_equal(out, im8)
    assert score(hdr, z, out) == pytest.approx(score(hdr, z, im8))


def test_supported_sources_caps_a_lamp_at_its_physical_size():
    """A large clipped patch called source (as noisy depth does) keeps only a lamp-sized disc of source at its depth."""
    im = np.full((H, W, 3), 0.02, np.float32)
    im[10:40, 20:60] = 1.0  # 1200 px
    z = np.full((H, W), 30.0, np.float32)
    labels = region_labels(im)
    kinds = np.where(labels[1] > 0, SOURCE, NONE).astype(np.uint8)
    out = supported_sources(kinds, labels, z, focal_px=CAM.focal_px, max_source_radius_m=0.25)
    r = 300.0 * 0.25 / 30.0
    assert (out == SOURCE).sum() == int(np.floor(np.pi * r * r + 4 * r + 1))
    # the central pixels stay source; a region under the smallest lamp size is no source at all
    assert out[25, 40] == SOURCE
    small = np.full((H, W, 3), 0.02, np.float32)
    small[5, 5] = small[5, 6] = 1.0
    lab2 = region_labels(small)
    k2 = source_layers(small, z, focal_px=CAM.focal_px, labels=lab2)
    assert (supported_sources(k2, lab2, z, focal_px=CAM.focal_px) == NONE).all()


@pytest.mark.parametrize("rule, regions", [("auto", 1), ("exact", 2)])
def test_one_clipped_region_definition(rule, regions):
    """Two diagonal clipped pixels: one region under the default rule (8-connected), two under the thesis' (4)
    — the same for highlight registration, lamp energy and the default star's detection."""
    from reference.highlights import CLIP_CONNECTIVITY, clipped_regions, find_highlights

    img = np.full((20, 20, 3), 0.02, np.float32)
    img[8, 8] = img[9, 9] = 1.0
    assert CLIP_CONNECTIVITY[rule] == (8 if rule == "auto" else 4)
    assert clipped_regions(img, clip_rule=rule)[0] == regions
    assert len(find_highlights(img, shape_filter=False, clip_rule=rule)) == regions
    if rule == "auto":  # lamp energy and the stars read the default rule
        assert region_labels(img)[0] == regions
        from reference.star import star

        _, hs = star(img, np.full((20, 20), 5.0, np.float32), tone="none", return_highlights=True)
        assert len(hs) == regions


def test_filled_holes_are_no_evidence():
    """A matcher's holes filled smoothly look planar; with ``valid`` (where it matched) they count for nothing,
    so the gate closes and the default gives the image back."""
    hdr, z = night_scene()
    im8 = np.minimum(hdr, 1.0)
    valid = np.zeros(z.shape, bool)
    valid[:, :8] = True  # the matcher found disparities in one strip only; the rest was filled
    assert planar_share(im8, z) > 0.9 and planar_share(im8, z, valid=valid) < 0.1
    assert np.array_equal(recover_highlights(im8, depth=z, focal_px=CAM.focal_px, valid=valid), im8)
    nan_z = z.copy()
    nan_z[20:44, 40:80] = np.nan  # unknown depth around the lamp: no evidence either
    assert planar_share(im8, nan_z) < planar_share(im8, z)
