"""Disparity and image metrics against hand-computed cases and against their definitions."""

from __future__ import annotations

import numpy as np
import pytest

from evaluation.disparity_metrics import (
    METRIC_NAMES,
    discontinuity_mask,
    disparity_metrics,
    edge_metrics,
    interpolate_background,
    kitti_d1,
    region_masks,
)
from evaluation.image_metrics import ciede2000, flip, image_metrics, psnr, ssim
from reference.errors import StereofxError

NAN = np.nan


# ----------------------------------------------------------------------------- hand-computed
def test_hand_computed_small_case():
    # ground truth with one unknown pixel; estimate with one invalid pixel and known errors
    g = np.array([[10, 10, 10, 20], [10, 10, 20, 20], [10, 20, 20, NAN]], np.float32)
    d = np.array([[10.2, 10.6, NAN, 23], [9, 12.5, 20, 14], [10, 20.4, 25, 3]], np.float32)
    m = disparity_metrics(d, g)
    # evaluated: 11 pixels (the NaN GT excluded even though the estimate is 3)
    assert m["n"] == 11
    assert m["invalid"] == pytest.approx(1 / 11)
    errs = np.array([0.2, 0.6, 3, 1, 2.5, 0, 6, 0, 0.4, 5])  # valid errors, by hand
    for t in (0.5, 1, 2, 4):
        bad = (errs > t).sum()
        assert m[f"bad-{t:g}"] == pytest.approx(bad / 11)
        assert m[f"total_bad-{t:g}"] == pytest.approx((bad + 1) / 11)
    assert m["bad-1"] == pytest.approx(4 / 11)  # 3, 2.5, 6, 5 (an error of exactly 1 is not > 1)
    assert m["avgerr"] == pytest.approx(errs.mean())
    assert m["rms"] == pytest.approx(np.sqrt((errs**2).mean()))
    # A50 "lower" rule: sorted errs 0 0 0.2 0.4 0.6 1 2.5 3 5 6 -> index floor(0.5*9)=4 -> 0.6
    assert m["A50"] == pytest.approx(0.6)
    assert m["A90"] == pytest.approx(5.0)  # floor(0.9*9)=8
    assert m["A99"] == pytest.approx(5.0)  # floor(0.99*9)=8
    for k in METRIC_NAMES:
        assert k in m


def test_bad1_hand_count():
    # errors exactly at the threshold are not bad (Middlebury: err > thresh)
    g = np.full((1, 4), 10, np.float32)
    d = np.array([[11.0, 11.01, 9.0, 8.9]], np.float32)
    m = disparity_metrics(d, g)
    assert m["bad-1"] == pytest.approx(0.5)
    assert m["bad-2"] == 0.0


def test_perfect_and_all_invalid():
    g = np.arange(12, dtype=np.float32).reshape(3, 4) + 1
    m = disparity_metrics(g, g)
    assert m["invalid"] == 0 and m["total_bad-0.5"] == 0 and m["avgerr"] == 0 and m["D1"] == 0
    m = disparity_metrics(np.full_like(g, NAN), g)
    assert m["invalid"] == 1.0 and m["total_bad-2"] == 1.0 and m["bad-2"] == 0.0
    assert np.isnan(m["avgerr"]) and np.isnan(m["A50"])
    assert m["D1"] == 1.0


def test_inf_is_invalid_like_middlebury():
    g = np.full((2, 2), 5, np.float32)
    d = np.array([[5, np.inf], [-np.inf, 5]], np.float32)
    m = disparity_metrics(d, g)
    assert m["invalid"] == 0.5 and m["bad-0.5"] == 0.0


def test_mask_restricts_region():
    g = np.full((2, 3), 4, np.float32)
    d = np.array([[4, 4, 9], [4, NAN, 4]], np.float32)
    mask = np.array([[1, 1, 0], [1, 0, 1]], bool)
    m = disparity_metrics(d, g, mask=mask)
    assert m["n"] == 4 and m["bad-0.5"] == 0 and m["invalid"] == 0
    with pytest.raises(StereofxError, match="mask"):
        disparity_metrics(d, g, mask=np.ones((3, 3), bool))
    with pytest.raises(StereofxError):
        disparity_metrics(np.ones((2, 2)), g)


def test_quantiles_match_definition(rng):
    g = rng.uniform(5, 50, (40, 50)).astype(np.float32)
    d = g + rng.normal(0, 2, g.shape).astype(np.float32)
    d[rng.random(g.shape) < 0.1] = NAN
    m = disparity_metrics(d, g)
    ok = np.isfinite(d)
    e = np.sort(np.abs(d[ok] - g[ok]).astype(np.float64))
    for q in (50, 90, 95, 99):
        assert m[f"A{q}"] == pytest.approx(e[int(np.floor(q / 100 * (e.size - 1)))])
    assert m["avgerr"] == pytest.approx(e.mean(), rel=1e-6)
    assert m["invalid"] == pytest.approx(1 - ok.mean())


def test_kitti_d1_definition():
    g = np.array([[100.0, 100.0, 40.0, 40.0]], np.float32)
    # errors: 4 (>3 but < 5% of 100) -> inlier; 6 (>3, >5%) -> outlier; 2.5 -> inlier; 3.5 (> 3, > 2) -> outlier
    d = np.array([[104.0, 106.0, 42.5, 43.5]], np.float32)
    assert kitti_d1(d, g) == pytest.approx(0.5)


def test_interpolate_background_takes_the_smaller_neighbour():
    d = np.array([[5, NAN, NAN, 9, NAN], [NAN, NAN, NAN, NAN, NAN], [NAN, 2, NAN, 1, NAN]], np.float32)
    f = interpolate_background(d)
    np.testing.assert_array_equal(f[0], [5, 5, 5, 9, 9])
    np.testing.assert_array_equal(f[2], [2, 2, 1, 1, 1])
    assert np.isfinite(f).all()  # empty row filled from a neighbouring row
    # D1 with invalid pixels: filled with background before scoring
    g = np.array([[5, 5, 5, 9, 9]], np.float32)
    assert kitti_d1(d[:1], g) == 0.0


def test_discontinuity_mask_2001_definition():
    g = np.full((20, 20), 10, np.float32)
    g[:, 10:] = 20  # a vertical step between columns 9 and 10
    m = discontinuity_mask(g, gap=2.0, width=9)
    # jump pixels: columns 9 and 10; a 9-wide box dilates by 4 on each side -> columns 5..14
    cols = np.flatnonzero(m.any(axis=0))
    assert cols.min() == 5 and cols.max() == 14
    assert m[:, 5:15].all()
    # a step of exactly gap is not a discontinuity
    g2 = np.full((10, 10), 10, np.float32)
    g2[:, 5:] = 12
    assert not discontinuity_mask(g2, gap=2.0).any()
    # unknown ground truth never jumps and is never in the band
    g3 = g.copy()
    g3[:, 10:] = NAN
    assert not discontinuity_mask(g3).any()


def test_region_masks_from_middlebury_mask():
    g = np.full((12, 12), 10, np.float32)
    g[:, 6:] = 20
    g[0, 0] = NAN
    mk = np.full((12, 12), 255, np.uint8)
    mk[:, 4:6] = 128
    mk[11, :] = 0
    r = region_masks(g, mask_nocc=mk)
    assert r["all"].sum() == 12 * 12 - 12 - 1  # unknown row and NaN pixel out
    assert not r["nonocc"][:, 4:6].any() and r["nonocc"][:11, 6:].all()
    assert not (r["disc"] & ~r["nonocc"]).any()
    r2 = region_masks(g)
    assert (r2["nonocc"] == r2["all"]).all()


def test_edge_bleeding_and_soft_edge():
    g = np.full((20, 30), 10, np.float32)
    g[:, 15:] = 30
    sharp = g.copy()
    sharp[:, 14] = 30  # edge shifted by one pixel: wrong side, but not "between"
    blurred = g.copy()
    blurred[:, 12:18] = np.linspace(10, 30, 8)[1:-1]  # a ramp: bleeding
    e_sharp = edge_metrics(sharp, g)
    e_blur = edge_metrics(blurred, g)
    assert e_sharp["edge_bleed"] == 0.0
    assert e_blur["edge_bleed"] > 0.0
    assert edge_metrics(g, g)["soft_edge"] == 0.0 and edge_metrics(g, g)["edge_bleed"] == 0.0
    # soft edge of the shifted edge: one column of 20 rows fully wrong among the band (9 px band each side)
    n = e_sharp["edge_n"]
    assert e_sharp["soft_edge"] == pytest.approx(20 / n)
    # invalid estimates count as a full step in soft-edge
    holes = g.copy()
    holes[:, 14] = NAN
    assert edge_metrics(holes, g)["soft_edge"] == pytest.approx(20 / n)
    flat = np.full((10, 10), 3, np.float32)
    assert np.isnan(edge_metrics(flat, flat)["edge_bleed"])


def test_metrics_on_real_motorcycle(motorcycle_half):
    s = motorcycle_half
    g = s.disparity
    noisy = g + np.random.default_rng(1).normal(0, 0.3, g.shape).astype(np.float32)
    m = disparity_metrics(noisy, g, mask=region_masks(g)["disc"])
    assert 0 < m["bad-0.5"] < 0.2 and m["invalid"] == 0
    assert m["n"] > 1000


# ----------------------------------------------------------------------------- image metrics
def test_psnr_hand_computed():
    a = np.zeros((8, 8, 3), np.float32)
    b = a.copy()
    b[0, 0, 0] = 1.0  # linear 1 -> display 1
    mse = 1.0 / (8 * 8 * 3)
    assert psnr(a, b) == pytest.approx(10 * np.log10(1 / mse), rel=1e-6)
    assert psnr(a, a) == float("inf")
    c = np.full((8, 8, 3), 0.5, np.float32)
    d = c.copy()
    d[0, 0, 0] = 1.0
    # linear space: peak = max of the reference (0.5), error 0.5 in one of 192 values
    assert psnr(c, d, space="linear") == pytest.approx(10 * np.log10(0.25 / (0.25 / 192)), rel=1e-6)


def test_image_metrics_order_and_identity(rng):
    a = rng.random((32, 40, 3)).astype(np.float32)
    small = np.clip(a + rng.normal(0, 0.01, a.shape).astype(np.float32), 0, 1)
    large = np.clip(a + rng.normal(0, 0.1, a.shape).astype(np.float32), 0, 1)
    same = image_metrics(a, a)
    assert same["psnr"] == float("inf") and same["ssim"] == pytest.approx(1.0)
    assert same["ciede2000"] == pytest.approx(0.0, abs=1e-6) and same["flip"] == pytest.approx(0.0, abs=1e-6)
    ms, ml = image_metrics(a, small), image_metrics(a, large)
    assert ms["psnr"] > ml["psnr"]
    assert ms["ssim"] > ml["ssim"]
    assert ms["ciede2000"] < ml["ciede2000"]
    assert ms["flip"] < ml["flip"]


def test_ciede2000_against_published_pair():
    from skimage.color import deltaE_ciede2000

    from reference.color import lab_to_rgb, rgb_to_lab

    # Sharma, Wu & Dalal 2005 test data, pair 1: ΔE00 = 2.0425 (the formula we rely on)
    assert float(deltaE_ciede2000(np.array([50, 2.6772, -79.7751]), np.array([50, 0.0, -82.7485]))) == (
        pytest.approx(2.0425, abs=1e-4))
    # our image function = mean ΔE00 of the images' Lab values (an in-gamut pair)
    lab1, lab2 = np.array([50.0, 10.0, 5.0]), np.array([55.0, 0.0, -5.0])
    a = np.broadcast_to(lab_to_rgb(lab1), (8, 8, 3)).astype(np.float32)
    b = np.broadcast_to(lab_to_rgb(lab2), (8, 8, 3)).astype(np.float32)
    expect = float(deltaE_ciede2000(rgb_to_lab(a[0, 0]), rgb_to_lab(b[0, 0])))
    assert ciede2000(a, b) == pytest.approx(expect, rel=1e-5)
    assert expect == pytest.approx(float(deltaE_ciede2000(lab1, lab2)), abs=0.01)


def test_image_metric_errors():
    a = np.zeros((8, 8, 3), np.float32)
    with pytest.raises(StereofxError, match="reference"):
        psnr(a, np.zeros((8, 9, 3), np.float32))
    with pytest.raises(StereofxError, match="NaN"):
        ssim(a, np.full((8, 8, 3), np.nan, np.float32))
    with pytest.raises(StereofxError, match="unknown image metric"):
        image_metrics(a, a, metrics=("nope",))
    assert flip(a, a) == pytest.approx(0.0, abs=1e-6)
