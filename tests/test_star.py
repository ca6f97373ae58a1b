"""The star effect (SPEC §6, thesis 6.6–6.8) and its depth-free baselines (SPEC §7)."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import reference.star as star_module
from reference.color import linear_to_srgb, rgb_to_hsv
from reference.errors import StereofxError
from reference.highlights import find_highlights
from reference.star import get_texture, star, star_size_px

W, H = 320, 160


def night(lights, *, background=0.01):
    """Dark image with clipped discs ``(x, y, r, fringe_rgb)`` ringed by a coloured fringe."""
    img = np.full((H, W, 3), background, np.float32)
    yy, xx = np.mgrid[:H, :W]
    for x, y, r, fringe in lights:
        d2 = (xx - x) ** 2 + (yy - y) ** 2
        img[(d2 > r * r) & (d2 <= (r + 1.5) ** 2)] = fringe
        img[d2 <= r * r] = 1.0
    return img


YELLOW = (1.0, 0.5, 0.05)


def star_radius(out, img, x, y, threshold=0.01):
    """Farthest distance from (x, y) at which the star added more than ``threshold``."""
    added = (out - img).max(axis=2)
    yy, xx = np.mgrid[: out.shape[0], : out.shape[1]]
    r = np.hypot(xx - x, yy - y)
    return float(r[added > threshold].max())


def test_doctests():
    res = doctest.testmod(star_module)
    assert res.attempted > 0 and res.failed == 0


@pytest.mark.parametrize("texture", ["filter:4", "blades:6"])
def test_star_size_strictly_increases_with_disparity(texture):
    img = night([(160, 80, 4.0, YELLOW)])
    radii, sizes = [], []
    for d in (20.0, 30.0, 40.0, 50.0, 60.0):
        out, (h,) = star(img, np.full((H, W), d, np.float32), texture=texture, texture_size=127,
                         return_highlights=True, tone="none")
        radii.append(star_radius(out, img, h.x, h.y))
        sizes.append(star_size_px(h.luminance))
    assert all(b > a for a, b in zip(radii, radii[1:]))
    # N_S = sqrt(V_S) = d · sqrt(C_color): the drawn star scales with it
    np.testing.assert_allclose(sizes, np.array([20, 30, 40, 50, 60]) * 1.0, rtol=1e-5)
    ratio = np.array(radii) / np.array(sizes)
    assert ratio.std() / ratio.mean() < 0.1  # radius ∝ N_S


def test_star_size_strictly_increases_with_sqrt_luminance():
    img = night([(160, 80, 4.0, YELLOW)])
    disp = np.full((H, W), 20.0, np.float32)
    radii, roots = [], []
    for strength in (1.0, 2.0, 4.0, 8.0):
        out, (h,) = star(img, disp, texture="filter:4", strength=strength, texture_size=127,
                         return_highlights=True, tone="none")
        radii.append(star_radius(out, img, h.x, h.y))
        roots.append(np.sqrt(h.luminance))
    assert all(b > a for a, b in zip(radii, radii[1:]))
    ratio = np.array(radii) / np.array(roots)
    assert ratio.std() / ratio.mean() < 0.1  # radius ∝ sqrt(V)


@pytest.mark.parametrize("fringe", [(1.0, 0.5, 0.05), (0.05, 1.0, 0.1), (1.0, 0.02, 0.05), (0.1, 0.3, 1.0)])
def test_the_star_takes_the_recovered_hue(fringe):
    img = night([(160, 80, 4.0, fringe)])
    out, (h,) = star(img, np.full((H, W), 30.0, np.float32), texture="filter:4", strength=9.0,
                     return_highlights=True, tone="none", texture_size=127)
    added = out - img
    yy, xx = np.mgrid[:H, :W]
    far = (np.hypot(xx - h.x, yy - h.y) > 8) & (added.max(axis=2) > 0.02)
    assert far.sum() > 20
    hue = rgb_to_hsv(linear_to_srgb(added[far] / added[far].max(axis=1, keepdims=True)))[:, 0]
    diff = (hue - h.hue_deg + 180.0) % 360.0 - 180.0
    assert np.abs(diff).max() < 1.0
    # and the recovered hue is the fringe's
    want = rgb_to_hsv(linear_to_srgb(np.array(fringe, np.float32)))[0]
    assert abs((h.hue_deg - want + 180) % 360 - 180) < 1.0


def test_same_seed_identical_image_other_seed_other_variations():
    img = night([(80, 60, 4.0, YELLOW), (220, 90, 3.0, (0.05, 1.0, 0.1))])
    disp = np.full((H, W), 25.0, np.float32)
    a = star(img, disp, texture="filter:6", variations=3, seed=7, texture_size=127)
    b = star(img, disp, texture="filter:6", variations=3, seed=7, texture_size=127)
    c = star(img, disp, texture="filter:6", variations=3, seed=8, texture_size=127)
    plain = star(img, disp, texture="filter:6", variations=0, seed=7, texture_size=127)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.01
    assert np.abs(a - plain).max() > 0.01


def test_occluded_highlight_gets_a_star_through_the_fallback_and_is_listed():
    img = night([(80, 80, 4.0, YELLOW), (240, 80, 4.0, YELLOW)])
    disp = np.full((H, W), 24.0, np.float32)
    disp[:, 60:110] = np.nan  # an occlusion band over the first light (Fig. 6.14)
    out, hs = star(img, disp, texture="filter:4", return_highlights=True, tone="none", texture_size=127)
    by_x = {round(h.x): h for h in hs}
    assert by_x[80].depth_source == "fallback" and by_x[240].depth_source == "region"
    assert by_x[80].disparity == pytest.approx(24.0)
    assert [round(h.x) for h in hs if h.depth_source == "fallback"] == [80]
    assert star_radius(out, img, 80, 80) == pytest.approx(star_radius(out, img, 240, 80), abs=1.0)
    # the thesis' behaviour: no star without depth
    thesis, hs2 = star(img, disp, texture="filter:4", return_highlights=True, tone="none", fallback="none",
                       texture_size=127)
    assert {round(h.x): h.depth_source for h in hs2}[80] == "none"
    np.testing.assert_array_equal(thesis[:, 40:120], img[:, 40:120])


def test_additive_linear_light_tone_and_gamma_switch():
    img = night([(160, 80, 4.0, YELLOW)])
    disp = np.full((H, W), 30.0, np.float32)
    hdr = star(img, disp, texture="blades:6", tone="none", texture_size=127)
    assert (hdr >= img - 1e-7).all() and hdr.max() > 1.0
    clip = star(img, disp, texture="blades:6", tone="clip", texture_size=127)
    np.testing.assert_allclose(clip, np.clip(hdr, 0, 1))
    rein = star(img, disp, texture="blades:6", tone="reinhard", texture_size=127)
    assert rein.max() <= 1.0 and (rein < 1.0).sum() > (clip < 1.0).sum()
    thesis = star(img, disp, texture="blades:6", gamma_space=True, texture_size=127)
    assert thesis.shape == img.shape and np.abs(thesis - clip).max() > 0.01


def test_real_pair_nearer_lights_get_bigger_stars(motorcycle_half):
    s = motorcycle_half
    # a night version: darken, keep the spots that clip when exposed 3× longer
    clipped = (s.left * 3.0 >= 1.0).all(axis=2)
    img = np.where(clipped[..., None], 1.0, s.left * 0.15).astype(np.float32)
    out, hs = star(img, s.disparity, texture="blades:6", strength=2.0, return_highlights=True,
                   texture_size=127, max_radius_frac=0.06)
    assert len(hs) >= 3
    assert np.abs(out - img).max() > 0.1
    lit = [h for h in hs if np.isfinite(h.luminance)]
    for a in lit:
        for b in lit:
            if a.color_class == b.color_class and a.disparity > b.disparity:
                assert star_size_px(a.luminance) > star_size_px(b.luminance)


@pytest.mark.parametrize("points", [4, 6, 8])
def test_star_filter_textures_have_their_ray_count(points):
    from test_diffraction import spike_angles

    t = get_texture(f"filter:{points}", size=127)
    assert t.shape == (127, 127, 3) and t.max() == pytest.approx(1.0)
    assert len(spike_angles(t, 20, 50, prominence=0.3, log=False)) == points


def test_texture_sources(tmp_path):
    from reference import io

    for name in star_module.TEXTURES:
        t = get_texture(name, size=63)
        assert t.shape == (63, 63, 3) and 0 <= t.min() and t.max() == pytest.approx(1.0)
    arr = np.zeros((21, 31))
    arr[10, 15] = 2.0
    t = get_texture(arr, size=31)
    assert t.max() == pytest.approx(1.0, abs=0.05) and t.shape == (31, 31, 3)
    path = tmp_path / "cross.png"
    cross = np.zeros((41, 41, 3), np.float32)
    cross[20, :] = cross[:, 20] = 1.0
    io.write_image(path, cross)
    t = get_texture(str(path), size=41)
    assert t[20, 5].min() == pytest.approx(1.0) and t[5, 5].max() == 0.0
    with pytest.raises(StereofxError, match="valid textures"):
        get_texture("comet")
    with pytest.raises(StereofxError, match="does not exist"):
        get_texture(str(tmp_path / "missing.png"))


def test_bad_input():
    img = night([(160, 80, 4.0, YELLOW)])
    disp = np.full((H, W), 10.0, np.float32)
    with pytest.raises(StereofxError, match="tone"):
        star(img, disp, tone="filmic")
    with pytest.raises(StereofxError, match="variations"):
        star(img, disp, variations=-1, texture="filter:4")
    with pytest.raises(StereofxError, match="disparity is"):
        star(img, disp[:, :-1], texture="filter:4")
    with pytest.raises(StereofxError, match="strength"):
        star(img, disp, strength=-2, texture="filter:4")
    with pytest.raises(StereofxError, match="disparity"):
        star(img, None, texture="filter:4")
    assert find_highlights(np.zeros((8, 8, 3), np.float32)) == []
    np.testing.assert_array_equal(star(np.zeros((8, 8, 3), np.float32), np.zeros((8, 8)), texture="filter:4"), 0)


def test_baselines_uniform_on_every_clipped_region_and_random_sizes():
    from reference.baselines.star import BASELINES, baseline

    img = night([(80, 60, 4.0, YELLOW), (220, 90, 3.0, (0.05, 1.0, 0.1))])
    img[130:133, 20:60] = 1.0  # a long reflection: no highlight, but the tutorials star it too
    out, hs = baseline(img, method="uniform", texture="filter:4", size_px=40, return_highlights=True,
                       texture_size=127)
    assert len(hs) == 3 and len(find_highlights(img)) == 2
    np.testing.assert_allclose([star_size_px(h.luminance) for h in hs], 40.0)
    assert all(h.color == (1.0, 1.0, 1.0) for h in hs)  # monochrome: the clipped pixels have no colour
    assert np.abs(out[115:129, 38:42] - img[115:129, 38:42]).max() > 0.01  # its vertical ray
    a, hs_a = baseline(img, method="random", texture="filter:4", seed=1, return_highlights=True, texture_size=127)
    b, hs_b = baseline(img, method="random", texture="filter:4", seed=1, return_highlights=True, texture_size=127)
    c, hs_c = baseline(img, method="random", texture="filter:4", seed=2, return_highlights=True, texture_size=127)
    np.testing.assert_array_equal(a, b)
    sizes = [star_size_px(h.luminance) for h in hs_a]
    assert len(sizes) == 2 and all(0.02 * W <= s <= 0.12 * W for s in sizes)
    assert sizes != [star_size_px(h.luminance) for h in hs_c]
    assert hs_a[1].color_class == "green"  # colours are kept
    assert set(BASELINES) == {"uniform", "random"}
    with pytest.raises(StereofxError, match="valid: random, uniform"):
        baseline(img, method="photoshop")


@pytest.mark.parametrize("blades, spikes", [(6, 6), (7, 14)])
def test_rendered_star_of_n_blades_has_the_physical_spike_count(blades, spikes):
    from test_diffraction import spike_angles

    from reference.cli.star import _texture_spec

    class Args:  # what `stereofx star --blades N` passes on
        texture, rotation, curvature = None, 0.0, 0.0

    Args.blades = blades
    img = night([(160, 80, 3.0, (1.0, 1.0, 1.0))], background=0.0)
    out, (h,) = star(img, np.full((H, W), 75.0, np.float32), texture=_texture_spec(Args), strength=12.0, tone="none",
                     return_highlights=True)
    added = out - img
    c = int(round(h.y)), int(round(h.x))
    patch = added[c[0] - 70:c[0] + 71, c[1] - 70:c[1] + 71]
    assert star_size_px(h.luminance) > 110  # N_S = sqrt(12 · 0.2) · 75 ≈ 116 px
    assert len(spike_angles(patch, 20, 45, prominence=0.3, log=False)) == spikes


def test_given_highlights_are_used():
    img = night([(80, 60, 4.0, YELLOW), (220, 90, 3.0, (0.05, 1.0, 0.1))])
    disp = np.full((H, W), 25.0, np.float32)
    hs = find_highlights(img)
    out, used = star(img, disp, texture="filter:4", highlights=hs[:1], return_highlights=True, tone="none")
    assert len(used) == 1 and used[0].depth_source == "region"
    assert np.abs(out - img)[:, 180:].max() == 0  # the dropped one got no star
