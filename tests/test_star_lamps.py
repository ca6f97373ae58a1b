"""Issue 17: the default star (``luminance="depth"``) reaches every lamp of a night photo — lamps inside larger
clipped regions, far lamps whose V_S ∝ d² star was a few pixels wide — and no lit glint.

Small drawn night frames test each rule alone; the real Motorcycle frame (daylight) checks that the night-only
rules stay off in a bright exposure.
"""

from __future__ import annotations

import numpy as np
import pytest

from reference.highlights_energy import explained_by_surfaces
from reference.star import (CORE_RADIUS_PX, MIN_STAR_FRACTION, SPOT_SURROUND, auto_strength, lamp_cores, star)

W, H = 240, 160


def _night(background=0.01):
    img = np.full((H, W, 3), background, np.float32)
    img[..., 2] *= 1.5  # a bluish night, keyed far below the clip: explained_by_surfaces is False
    return img


def _added_ring(out, img, x, y, r0=1.5, r1=6.0):
    yy, xx = np.mgrid[: img.shape[0], : img.shape[1]]
    d = np.hypot(xx - x, yy - y)
    ring = (d > r0) & (d <= r1)
    return float(((out - img) @ np.array([0.2126, 0.7152, 0.0722], np.float32))[ring].mean())


def _pole_lamp(img, x=60, y=40, r=3.6, pole_w=3, pole_len=60):
    """A clipped lamp disc on top of a clipped (lit) pole: one region of aspect ≫ 1.5."""
    yy, xx = np.mgrid[: img.shape[0], : img.shape[1]]
    img[(xx - x) ** 2 + (yy - y) ** 2 <= r * r] = 1.0
    img[y:y + pole_len, x - pole_w // 2:x - pole_w // 2 + pole_w] = 1.0
    return img


def test_a_lamp_inside_a_larger_clipped_region_gets_a_star():
    img = _pole_lamp(_night())
    assert not explained_by_surfaces(img)
    disp = np.full((H, W), 6.0, np.float32)
    out, hs = star(img, disp, texture="blades:6", tone="none", return_highlights=True)
    near = [h for h in hs if np.hypot(h.x - 60, h.y - 40) < 1.5]
    assert len(near) == 1 and near[0].radius_px >= CORE_RADIUS_PX  # the core, at the disc's centre
    assert _added_ring(out, img, 60, 40) > 0.01  # visible star light around the lamp
    # the thesis' shape filter drops the whole region: no star there
    thesis, hs_t = star(img, disp, texture="blades:6", tone="none", return_highlights=True, luminance="thesis")
    assert not [h for h in hs_t if np.hypot(h.x - 60, h.y - 40) < 10]
    assert _added_ring(thesis, img, 60, 40) == 0.0


def test_a_thin_lit_strip_or_a_long_facade_holds_no_lamp_core():
    img = _night()
    img[20:120, 30:32] = 1.0  # a 2-px lit edge: no disc of radius 2 fits
    img[20:140, 120:132] = 1.0  # a long lit facade: 1440 px, far more than 7 × its thickest disc
    disp = np.full((H, W), 6.0, np.float32)
    out, hs = star(img, disp, texture="blades:6", tone="none", return_highlights=True)
    assert hs == [] and np.array_equal(out, img)


def test_a_lamp_in_front_of_the_lit_wall_is_found_by_its_disparity():
    img = _night()
    img[40:64, 100:110] = 1.0  # a lit wall patch, aspect 2.4: fails the shape filter
    disp = np.full((H, W), 4.0, np.float32)
    disp[41:46, 101:106] = 6.0  # the lamp hangs in front of it, near the wall's corner (not its thickest spot)
    _, hs = star(img, disp, texture="blades:6", tone="none", return_highlights=True)
    assert len(hs) == 1 and abs(hs[0].x - 103) < 0.6 and abs(hs[0].y - 43) < 0.6
    # without a depth step the core is the wall's thickest spot
    _, flat = star(img, np.full((H, W), 4.0, np.float32), texture="blades:6", tone="none", return_highlights=True)
    assert len(flat) == 1 and abs(flat[0].x - 104.5) <= 1.0 and abs(flat[0].y - 51.5) <= 1.0


def test_a_far_lamp_beside_a_near_one_still_gets_a_visible_star():
    img = _night()
    yy, xx = np.mgrid[:H, :W]
    for x, y in ((50, 60), (180, 60)):
        img[(xx - x) ** 2 + (yy - y) ** 2 <= 2.3 ** 2] = 1.0
    disp = np.full((H, W), 1.0, np.float32)
    disp[:, :120] = 12.0  # the left lamp is 12× nearer: V_S 144× larger
    _, hs = star(img, disp, texture="blades:6", tone="none", return_highlights=True)
    c = auto_strength(hs, img.shape)
    out, hs = star(img, disp, texture="blades:6", tone="none", return_highlights=True, strength=c)
    bare = star(img, disp, texture="blades:6", tone="none", strength=c, min_star_px=0.0)
    far = min(hs, key=lambda h: np.hypot(h.x - 180, h.y - 60))
    assert np.sqrt(far.luminance) < 0.2 * MIN_STAR_FRACTION * W  # V_S alone: a star of a pixel or two
    assert _added_ring(bare, img, 180, 60) < 0.01 < _added_ring(out, img, 180, 60)
    # the near lamp's star keeps its V_S size: the minimum only lifts the small ones
    np.testing.assert_array_equal(out[:, :120], bare[:, :120])


def test_a_small_spot_on_a_lit_ring_gets_no_star_a_lamp_on_black_does():
    img = _night()
    img[60, 40] = 1.0  # a one-pixel lamp on the night sky
    img[99:104, 149:154] = 3 * SPOT_SURROUND  # a lit patch ...
    img[101, 151] = 1.0  # ... with a glint just above the clip
    out, hs = star(img, np.full((H, W), 5.0, np.float32), texture="blades:6", tone="none", return_highlights=True)
    assert [(round(h.x), round(h.y)) for h in hs] == [(40, 60)]
    assert _added_ring(out, img, 40, 60) > 0.01


def test_lamp_cores_needs_a_thick_enough_disc():
    from reference.highlights import _clipped_components, find_highlights

    img = _pole_lamp(_night(), r=1.0, pole_w=2)  # no 3×3 block of clipped pixels anywhere: no core
    hs = find_highlights(img, shape_filter=False, min_radius_px=0.0)
    n, lab, _, _ = _clipped_components(img, 1.0)
    assert len(hs) == 1 and lamp_cores(lab, hs) == []
    assert lamp_cores(lab, hs, min_radius_px=1.0) == []  # thick enough now, but the region is 19× the core's disc
    (core,) = lamp_cores(lab, hs, min_radius_px=1.0, max_region_ratio=50.0)
    assert core.radius_px == pytest.approx(np.sqrt(2.0)) and core.area_px == round(np.pi * 2.0)


@pytest.mark.parametrize("luminance", ["depth", "thesis"])
def test_daylight_motorcycle_keeps_its_stars_sizes(motorcycle_half, luminance):
    """A bright exposure: no minimum size, no cores (lit surfaces, not lamps, fill its clipped regions)."""
    img = np.clip(motorcycle_half.left * 1.6, 0, 1).astype(np.float32)
    assert explained_by_surfaces(img)
    disp = np.nan_to_num(motorcycle_half.disparity, nan=0.0).astype(np.float32)
    a, hs = star(img, disp, texture="filter:4", tone="none", return_highlights=True, luminance=luminance)
    b, hs0 = star(img, disp, texture="filter:4", tone="none", return_highlights=True, luminance=luminance,
                  min_star_px=0.0)
    assert len(hs) == len(hs0) and np.array_equal(a, b)
    from reference.highlights import find_highlights

    regions = {(r.bbox, round(r.x, 3), round(r.y, 3)) for r in find_highlights(
        img, shape_filter=False, min_radius_px=0.0, clip_rule="exact" if luminance == "thesis" else "auto")}
    assert hs and all((h.bbox, round(h.x, 3), round(h.y, 3)) in regions for h in hs)  # whole regions, no cores
