"""Highlight registration and recovery (SPEC §4, thesis 5.26–5.32)."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import reference.highlights as hl
from reference.color import linear_to_srgb, rgb_to_hsv
from reference.errors import StereofxError
from reference.highlights import (CLASS_WEIGHTS, color_class, estimate_luminance, find_highlights, highlights_table,
                                  restore_highlights)

FRINGES = {  # linear RGB of a fringe pixel → expected class
    "red": (1.0, 0.02, 0.01),
    "yellow": (1.0, 0.45, 0.02),
    "green": (0.05, 1.0, 0.1),
    "other": (0.05, 0.1, 1.0),
}


def scene_with_lights(lights, *, shape=(120, 200), background=0.02):
    """Dark image with clipped discs ``(x, y, r, fringe_rgb)`` and a 1-px coloured fringe ring."""
    img = np.full(shape + (3,), background, np.float32)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    for x, y, r, fringe in lights:
        d2 = (xx - x) ** 2 + (yy - y) ** 2
        ring = (d2 > r * r) & (d2 <= (r + 1.5) ** 2)
        img[ring] = fringe
        img[d2 <= r * r] = 1.0
    return img


def test_doctests():
    res = doctest.testmod(hl)
    assert res.attempted > 0 and res.failed == 0


def test_centroid_uses_mu00_erratum_fixed():
    img = np.zeros((60, 300, 3), np.float32)
    img[30:36, 50:56] = 1.0  # 6×6 block, centroid (52.5, 32.5)
    (h,) = find_highlights(img)
    assert h.x == pytest.approx(52.5)
    assert h.y == pytest.approx(32.5)
    # the thesis' misprint µ01/µ10 would give 32.5·36/(52.5·36) ≈ 0.62
    assert abs(h.y - 32.5 / 52.5) > 10
    assert h.area_px == 36 and h.bbox == (50, 30, 56, 36)
    assert h.radius_px == pytest.approx(np.hypot(2.5, 2.5) + 0.5)


def test_shape_filter_rejects_tiny_elongated_and_large():
    img = np.zeros((100, 200, 3), np.float32)
    img[10:17, 10:17] = 1.0          # kept: R ≈ 4.7
    img[40:42, 40:42] = 1.0          # too small: R ≈ 1.2 < 2
    img[60:64, 20:40] = 1.0          # elongated: aspect 5 ≥ 1.5
    img[20:40, 100:120] = 1.0        # too large: R ≈ 13.9 > 0.03·200 = 6
    img[70:75, 150:157] = 1.0        # aspect 1.4 < 1.5: kept
    kept = find_highlights(img)
    assert sorted((round(h.x), round(h.y)) for h in kept) == [(13, 13), (153, 72)]
    everything = find_highlights(img, shape_filter=False)
    assert len(everything) == 5
    # not clipped in every channel → not a highlight
    img2 = img.copy()
    img2[10:17, 10:17, 2] = 0.99
    assert len(find_highlights(img2)) == 1


def test_a_lamp_cut_by_the_frame_edge_is_still_round():
    # Half a disc at the left edge, a quarter in the top-right corner: both lamps (λ_S of the
    # mirrored region ≈ 1); a streak along the bottom edge (the mirrored region is 5:1) is not.
    img = scene_with_lights([(0, 60, 4, FRINGES["yellow"]), (199, 0, 4, FRINGES["yellow"])])
    img[116:120, 60:100] = 1.0
    kept = sorted((round(h.x), round(h.y)) for h in find_highlights(img))
    assert len(kept) == 2 and kept[0][0] <= 2 and abs(kept[0][1] - 60) <= 1
    assert kept[1][0] >= 196 and kept[1][1] <= 3
    assert all(h.aspect >= 1.0 for h in find_highlights(img))
    # the same discs fully inside the frame were always kept
    inside = scene_with_lights([(20, 60, 4, FRINGES["yellow"]), (170, 20, 4, FRINGES["yellow"])])
    assert len(find_highlights(inside)) == 2


@pytest.mark.parametrize("expected", list(FRINGES))
def test_colour_and_class_from_most_saturated_neighbour(expected):
    fringe = FRINGES[expected]
    img = scene_with_lights([(60, 50, 4.0, fringe)])
    (h,) = find_highlights(img)
    assert h.color_class == expected
    assert h.c_color == CLASS_WEIGHTS[expected]
    want = rgb_to_hsv(linear_to_srgb(np.array(fringe, np.float32)))
    assert h.hue_deg == pytest.approx(float(want[0]), abs=0.5)
    assert h.saturation == pytest.approx(float(want[1]), abs=1e-3)
    # the recovered linear colour encodes to exactly that hue/saturation with value 1
    got = rgb_to_hsv(linear_to_srgb(np.array(h.color, np.float32)))
    assert got[0] == pytest.approx(h.hue_deg, abs=0.5)
    assert got[1] == pytest.approx(h.saturation, abs=2e-3)
    assert max(h.color) == pytest.approx(1.0)


def test_colour_class_boundaries():
    assert [color_class(v) for v in (0, 29.9, 30, 74.9, 75, 164.9, 165, 329.9, 330, 359)] == [
        "red", "red", "yellow", "yellow", "green", "green", "other", "other", "red", "red"]
    assert color_class(10.0, saturation=0.0) == "other"  # grey: hue undefined


def test_luminance_is_strength_times_class_times_disparity_squared():
    img = scene_with_lights([(40, 40, 4.0, FRINGES["yellow"]), (140, 60, 4.0, FRINGES["red"])])
    disp = np.full(img.shape[:2], 12.0, np.float32)
    disp[:, 100:] = 30.0
    hs = estimate_luminance(find_highlights(img), disp, strength=2.0)
    by_x = {round(h.x): h for h in hs}
    assert by_x[40].luminance == pytest.approx(2.0 * 1.0 * 12.0**2)
    assert by_x[140].luminance == pytest.approx(2.0 * 0.3 * 30.0**2)
    assert all(h.depth_source == "region" for h in hs)


def test_invalid_disparity_falls_back_to_surroundings_and_is_reported():
    img = scene_with_lights([(60, 50, 4.0, FRINGES["yellow"]), (150, 50, 4.0, FRINGES["yellow"])])
    disp = np.full(img.shape[:2], 20.0, np.float32)
    disp[30:70, 40:80] = np.nan  # an occluded patch around the first light
    hs = estimate_luminance(find_highlights(img), disp)
    by_x = {round(h.x): h for h in hs}
    assert by_x[60].depth_source == "fallback"
    assert by_x[60].disparity == pytest.approx(20.0)
    assert by_x[60].luminance == pytest.approx(400.0)
    assert by_x[150].depth_source == "region"
    thesis = {round(h.x): h for h in estimate_luminance(find_highlights(img), disp, fallback="none")}
    assert thesis[60].depth_source == "none" and np.isnan(thesis[60].luminance)
    everything_invalid = estimate_luminance(find_highlights(img), np.full(img.shape[:2], np.nan, np.float32))
    assert all(h.depth_source == "none" for h in everything_invalid)


def test_restore_puts_the_energy_at_the_centroid_and_is_seeded():
    img = scene_with_lights([(60, 50, 4.0, FRINGES["green"]), (150, 70, 3.0, FRINGES["red"])])
    disp = np.full(img.shape[:2], 10.0, np.float32)
    hdr, hs = restore_highlights(img, disp, strength=1.0, seed=3, paint_color=False)
    assert hdr.dtype == np.float32 and hdr.shape == img.shape
    for h in hs:
        assert 2.0 <= h.blur_px <= 5.0
        x0, x1, y0, y1 = int(h.x) - 12, int(h.x) + 13, int(h.y) - 12, int(h.y) + 13
        added = (hdr - img)[y0:y1, x0:x1].reshape(-1, 3).sum(axis=0)
        np.testing.assert_allclose(added, h.luminance * np.array(h.color), rtol=1e-4)
        assert hdr[int(round(h.y)), int(round(h.x))].max() > 1.0
    again, hs2 = restore_highlights(img, disp, strength=1.0, seed=3, paint_color=False)
    np.testing.assert_array_equal(hdr, again)
    assert [h.blur_px for h in hs] == [h.blur_px for h in hs2]
    other, hs3 = restore_highlights(img, disp, strength=1.0, seed=4, paint_color=False)
    assert [h.blur_px for h in hs] != [h.blur_px for h in hs3]
    painted, _ = restore_highlights(img, disp, seed=3)
    core = painted[50, 60]
    assert core[1] == pytest.approx(core.max()) and core[0] < core[1]  # the grey core turned green


def test_table_and_real_data(motorcycle):
    # Motorcycle barely clips; brighten it ×3 so its brightest spots clip, as a camera would.
    bright = np.minimum(motorcycle.left * 3.0, 1.0).astype(np.float32)
    hs = find_highlights(bright)
    assert len(hs) >= 3
    w = bright.shape[1]
    for h in hs:
        assert 2.0 < h.radius_px < 0.03 * w and h.aspect < 1.5
    hs = estimate_luminance(hs, motorcycle.disparity)
    table = highlights_table(hs)
    assert len(table) == len(hs)
    assert {"x", "y", "radius_px", "color", "color_class", "luminance", "depth_source"} <= set(table[0])
    assert all(np.isfinite(t["luminance"]) for t in table)


def test_bad_input():
    img = np.zeros((20, 20, 3), np.float32)
    with pytest.raises(StereofxError, match="fallback"):
        estimate_luminance([], np.zeros((20, 20)), fallback="nearest")
    with pytest.raises(StereofxError, match="disparity is 10×20"):
        restore_highlights(img, np.zeros((20, 10)))
    with pytest.raises(StereofxError, match="strength"):
        estimate_luminance([], np.zeros((20, 20)), strength=-1)
    with pytest.raises(StereofxError, match="NaN"):
        find_highlights(np.full((5, 5, 3), np.nan))
    assert find_highlights(img) == []


def test_one_clipped_region_rule_for_8bit_and_jpeg_and_hdr():
    """clipped_regions: a lossless 8-bit lamp (255 core, anti-aliased 250 rim) registers as by the
    thesis' exact rule; a JPEG-broken plateau (sub-255 pixels inside a near-255 core) clips whole;
    float HDR input keeps the exact rule; highlights and lamp energy share the labels."""
    from reference.color import srgb_to_linear
    from reference.highlights import clipped_regions
    from reference.highlights_energy import region_labels

    codes = np.full((40, 60), 20.0, np.float32)
    codes[10:13, 10:13] = 255.0
    codes[9, 10:13] = codes[13, 10:13] = 250.0  # the rim of a lossless lamp
    codes[20:25, 30:35] = 255.0
    codes[21:24, 31:34] = 252.0  # ringing inside a clipped core
    img = srgb_to_linear(np.repeat(codes[..., None], 3, axis=2) / 255.0)
    n, lab = clipped_regions(img)
    assert n == 2
    assert (lab[9:14, 10:13] > 0).sum() == 9  # the rim is not clipped
    assert (lab[20:25, 30:35] > 0).all()  # the broken plateau is
    n_x, lab_x = clipped_regions(img, clip_rule="exact")
    assert n_x == 2 and (lab_x[20:25, 30:35] > 0).sum() == 16
    n_e, lab_e = region_labels(img)
    assert n_e == n and np.array_equal(lab_e, lab)
    hdr = img * 1.5  # float HDR: exact rule at the clip level
    assert np.array_equal(clipped_regions(hdr)[1] > 0, hdr.min(axis=2) >= 1.0)
    with pytest.raises(StereofxError, match="clip_rule"):
        clipped_regions(img, clip_rule="loose")
