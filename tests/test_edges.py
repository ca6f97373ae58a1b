"""Edges (issue 17): the edge-band metric, fog without rims, bokeh without shards at depth discontinuities."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from evaluation.edge_band import band_scores, depth_discontinuities, edge_band
from reference.bokeh import bokeh
from reference.bokeh.edges import soft_edge_coc
from reference.camera import StereoCamera
from reference.errors import StereofxError
from reference.fog import fog
from reference.fog.model import gaussian_blur, occlusion_aware_blur

H, W = 60, 80


def test_edge_band_follows_the_ground_truth_jumps():
    z = np.full((H, W), 10.0)
    z[20:40, 30:50] = 2.0
    z[:5] = np.inf  # sky above
    z[50:, 70:] = np.nan  # unknown: no edge
    e = depth_discontinuities(z)
    assert e[20, 35] and e[19, 35] and e[30, 29] and e[4, 10] and e[5, 10]
    assert not e[30, 40] and not e[55, 75] and not e[50, 10]
    band = edge_band(z, width_px=3)
    assert band[16, 35] and not band[15, 35] and band[30, 26]
    # disparity in pixels gives the same band as depth (a relative jump)
    np.testing.assert_array_equal(edge_band(disparity=np.where(np.isnan(z), np.nan, 100.0 / z)), band)
    # a slanted plane is no discontinuity
    assert not depth_discontinuities(np.tile(np.linspace(2.0, 3.0, W), (H, 1))).any()
    sc = band_scores(np.full((H, W, 3), 0.5), np.full((H, W, 3), 0.5), band)
    assert sc["band_psnr_db"] == np.inf and sc["band_mae8"] == 0 and 0 < sc["band_share"] < 0.5
    with pytest.raises(StereofxError):
        edge_band(z, disparity=z)


def _scene(rng_seed=0):
    """A dark foreground square at 1 m before a bright textured background at 8 m; depth fattened by 2 px."""
    rng = np.random.default_rng(rng_seed)
    img = np.empty((H, W, 3), np.float32)
    img[:] = (0.6, 0.65, 0.7)
    img *= (0.9 + 0.1 * rng.random((H, W, 1))).astype(np.float32)
    fg = np.zeros((H, W), bool)
    fg[20:40, 30:50] = True
    img[fg] = (0.05, 0.04, 0.03)
    z = np.where(fg, 1.0, 8.0).astype(np.float32)
    fat = np.where(ndimage.binary_dilation(fg, iterations=2), 1.0, 8.0).astype(np.float32)
    return img, fg, z, fat


def test_soft_edge_coc_moves_background_coloured_pixels_to_the_background():
    img, fg, z, fat = _scene()
    signed = np.where(fat < 2, 0.0, -12.0)
    out = soft_edge_coc(signed, img)
    ring = ndimage.binary_dilation(fg, iterations=2) & ~fg
    assert np.all(out[ring] < -10.0)  # the fattened ring's background colour wins
    np.testing.assert_array_equal(out[fg], 0.0)  # the subject keeps its own CoC
    # random colours on both sides: colour decides nothing, the CoC is kept
    noise = np.random.default_rng(1).random((H, W, 3)).astype(np.float32)
    np.testing.assert_array_equal(soft_edge_coc(signed, noise), signed)


def test_bokeh_soft_edges_remove_sharp_background_shards():
    img, fg, z, fat = _scene(2)
    lens = dict(f_number=1.4, focus_depth_m=1.0, equivalent_focal_length_mm=85.0, highlights=False)
    exact = bokeh(img, z, **lens)
    before = bokeh(img, fat, soft_edges=False, **lens)
    after = bokeh(img, fat, **lens)
    band = edge_band(z, width_px=3)
    b, a = band_scores(exact, before, band), band_scores(exact, after, band)
    assert a["band_psnr_db"] > b["band_psnr_db"] + 3.0
    # before: the fattened ring stays a sharp copy of the input (a shard); after: it is the blurred background
    ring = ndimage.binary_dilation(fg, iterations=2) & ~fg
    assert np.abs(before[ring] - img[ring]).mean() < 1e-3
    assert np.abs(after[ring] - exact[ring]).mean() < 0.5 * np.abs(before[ring] - exact[ring]).mean()


def test_fog_colour_is_not_darkened_by_a_thin_foreground_object():
    rng = np.random.default_rng(3)
    img = (0.7 + 0.05 * rng.random((H, W, 3))).astype(np.float32)
    z = np.full((H, W), 50.0, np.float32)
    img[:, 39:41] = 0.02  # a thin dark pole at 2 m
    z[:, 39:41] = 2.0
    plain = gaussian_blur(img, 4.0)
    aware = occlusion_aware_blur(img, z, 4.0)
    near, far = (slice(None), slice(42, 45)), (slice(None), slice(60, 70))
    # the plain blur darkens the background's fog colour next to the pole; the aware one does not
    assert plain[near].mean() < aware[near].mean() - 0.05
    assert abs(aware[near].mean() - aware[far].mean()) < 0.01
    np.testing.assert_allclose(occlusion_aware_blur(img, np.full((H, W), 5.0), 4.0), plain, atol=1e-6)
    cam = StereoCamera(focal_px=80.0, baseline_m=0.1, cx=W / 2, cy=H / 2, width=W, height=H)
    kw = dict(camera=cam, density_per_m=0.05, omega=1.0, sigma_px=4.0, air=(0.8, 0.8, 0.8))
    rim_before = fog(img, z, occlusion_blur=False, soft_edges=False, **kw)
    rim_after = fog(img, z, occlusion_blur=True, **kw)
    assert rim_before[near].mean() < rim_after[near].mean() - 0.02
    assert abs(rim_after[near].mean() - rim_after[far].mean()) < 0.01


def test_fog_soft_edges_undo_a_fattened_depth(motorcycle_half):
    """Real image: the ground-truth disparity fattened by 2 px (what a matcher does); fog on it before
    / after, against fog on the ground truth, in the ground truth's edge band."""
    s = motorcycle_half
    d = np.where(np.isfinite(s.disparity), s.disparity, np.nan).astype(np.float32)
    from evaluation.disparity_metrics import interpolate_background

    d = interpolate_background(d)
    fat = ndimage.grey_dilation(d, size=(5, 5))  # nearer surfaces spread 2 px
    z_gt, z_fat = s.camera.depth(d), s.camera.depth(fat)
    band = edge_band(disparity=d)
    kw = dict(camera=s.camera, density_per_m=0.6)
    ref = fog(s.left, z_gt, **kw)
    before = fog(s.left, z_fat, soft_edges=False, **kw)
    after = fog(s.left, z_fat, **kw)
    b, a = band_scores(ref, before, band)["band_psnr_db"], band_scores(ref, after, band)["band_psnr_db"]
    assert a > b + 0.1, (a, b)  # deterministic: +0.17 dB in the band
    lens = dict(f_number=1.4, focus_point=(185, 125), camera=s.camera, highlights=False)
    ref_b = bokeh(s.left, z_gt, **lens)
    bb = band_scores(ref_b, bokeh(s.left, z_fat, soft_edges=False, **lens), band)["band_psnr_db"]
    ab = band_scores(ref_b, bokeh(s.left, z_fat, **lens), band)["band_psnr_db"]
    # bokeh on this synthetic fattening of a busy real image: colour decides few pixels and some
    # wrongly (−0.2 dB in the band); on the matcher's own depth it gains (benchmarks/results/edge_band.md)
    assert ab > bb - 0.5, (ab, bb)


def test_compiled_soft_edges_equal_the_numpy_rule(motorcycle_half):
    """The compiled kernel decides exactly as the vectorised numpy reference, on real edges."""
    from reference.bokeh.edges import _soft_edge_coc_numpy

    img = motorcycle_half.left.astype(np.float32)
    d = motorcycle_half.disparity.copy()
    d[~np.isfinite(d)] = np.nanmedian(d)
    coc = (d - np.nanmedian(d)) / 2.0
    fast = soft_edge_coc(coc, img)
    ref = _soft_edge_coc_numpy(coc, img)
    assert (ref != coc).sum() > 50  # real edges were decided by colour
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)
    # the float32 photo is read as it is (no float64 copy) and gives the same answer
    np.testing.assert_allclose(soft_edge_coc(coc, img.astype(np.float64)), fast, rtol=0, atol=1e-9)
