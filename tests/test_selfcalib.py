"""Self-calibration (thesis §6.3): a rectified pair whose right image is warped by a known small
homography is recovered about as well as the calibrated pair; too few pairs fail clearly."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from reference.errors import StereofxError
from reference.refine.scanline import scanline_fill
from reference.stereo import match, self_calibrate
from reference.stereo.selfcalib import feature_pairs


def _bad2(d, gt):
    known = np.isfinite(gt)
    return 100.0 * float(np.mean(np.abs(scanline_fill(d)[known] - gt[known]) > 2.0))


def _warp(image, *, angle_deg, ty, scale, persp):
    h, w = image.shape[:2]
    a = np.deg2rad(angle_deg)
    c = np.array([[1, 0, w / 2], [0, 1, h / 2], [0, 0, 1.0]])
    hk = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), ty], [0, 0, 1.0]])
    hk = c @ np.diag([scale, scale, 1.0]) @ hk @ np.linalg.inv(c)
    hk[2, 0] = persp
    return cv2.warpPerspective(image, hk, (w, h), borderMode=cv2.BORDER_REPLICATE), hk


@pytest.fixture(scope="module")
def calibrated(motorcycle_half):
    s = motorcycle_half
    return _bad2(match(s.left, s.right, max_disparity=31), s.disparity)


@pytest.mark.parametrize("warp", [dict(angle_deg=0.3, ty=1.5, scale=1.003, persp=2e-6),
                                  dict(angle_deg=-0.2, ty=-1.0, scale=0.997, persp=-1e-5)])
def test_warped_pair_recovered_within_two_points(motorcycle_half, calibrated, warp):
    s = motorcycle_half
    right, _ = _warp(s.right, **warp)
    uncal = _bad2(match(s.left, right, max_disparity=31), s.disparity)
    r = self_calibrate(s.left, right)
    got = _bad2(r.disparity, s.disparity)
    assert got <= calibrated + 2.0, (got, calibrated)
    assert uncal > calibrated + 5.0  # the warp really breaks matching without self-calibration
    assert r.inliers >= 100 and r.inliers <= r.pairs
    assert 0 <= r.vertical_error_px < 1.0
    assert r.disparity.shape == s.disparity.shape and r.disparity.dtype == np.float32
    assert r.F.shape == r.H_left.shape == r.H_right.shape == (3, 3)
    # The base image's composition is kept: its rectifying map is close to the identity.
    g = np.array([[0, 0, 1], [369, 0, 1], [0, 249, 1], [369, 249, 1], [185, 125, 1]], float)
    p = g @ r.H_left.T
    assert np.abs(p[:, :2] / p[:, 2:] - g[:, :2]).max() < 12


def test_inliers_satisfy_the_pair_tests(motorcycle_half):
    s = motorcycle_half
    right, _ = _warp(s.right, angle_deg=0.3, ty=1.5, scale=1.003, persp=2e-6)
    pl, pr = feature_pairs(s.left, right)
    h, w = s.left.shape[:2]
    assert len(pl) > 100
    assert (np.abs(pl[:, 0] - pr[:, 0]) < 0.15 * w).all()
    assert (np.abs(pl[:, 1] - pr[:, 1]) < max(0.01 * h, 8.0)).all()  # 1 % of the rows, at least 8 px


def test_too_few_pairs_fail_clearly(rng):
    flat = np.full((120, 160, 3), 0.4, np.float32)
    with pytest.raises(StereofxError, match="only 0 feature pairs"):
        self_calibrate(flat, flat)
    a = rng.random((120, 160, 3)).astype(np.float32)
    b = rng.random((120, 160, 3)).astype(np.float32)  # two unrelated images
    with pytest.raises(StereofxError, match="feature pairs|inlier pairs"):
        self_calibrate(a, b)


def test_bad_options(motorcycle_half):
    s = motorcycle_half
    with pytest.raises(StereofxError, match="unknown rectification 'loop'.*hartley"):
        self_calibrate(s.left, s.right, rectification="loop")
    with pytest.raises(StereofxError, match="221×250 but left image is 370×250"):
        self_calibrate(s.left, s.right[:, :221])


def test_hartley_alternative(motorcycle_half, calibrated):
    s = motorcycle_half
    right, _ = _warp(s.right, angle_deg=0.3, ty=1.5, scale=1.003, persp=2e-6)
    r = self_calibrate(s.left, right, rectification="hartley")
    assert _bad2(r.disparity, s.disparity) <= calibrated + 3.0
    assert r.vertical_error_px < 1.0


def _bad2_aligned(d, gt):
    """bad-2.0 after fitting ``gt ≈ a·d + b`` (robust least squares): self-calibrated disparities
    are in rectified pixels, known up to scale and offset."""
    ok = np.isfinite(gt) & np.isfinite(d)
    A = np.c_[d[ok], np.ones(ok.sum())]
    keep = np.ones(ok.sum(), bool)
    for _ in range(5):
        p, *_ = np.linalg.lstsq(A[keep], gt[ok][keep], rcond=None)
        res = np.abs(A @ p - gt[ok])
        keep = res < max(2.0, float(np.percentile(res, 80)))
    return _bad2(p[0] * d + p[1], gt)


@pytest.mark.parametrize("warp", [dict(angle_deg=-0.8, ty=3.0, scale=1.01, persp=0.0),
                                  dict(angle_deg=1.0, ty=-2.0, scale=0.99, persp=0.0)])
def test_roll_scale_and_shift_within_three_points(motorcycle_half, warp):
    """Issue 17's goal: a larger hand-held warp (roll, zoom, vertical shift) stays within 3 points of
    bad-2.0 of the rectified pair once both are aligned to the ground truth by scale and offset
    (Hartley's maps were 31.5 and 21.5 % here against 8.1 %)."""
    s = motorcycle_half
    right, _ = _warp(s.right, **warp)
    rectified = _bad2_aligned(match(s.left, s.right, max_disparity=31), s.disparity)
    got = _bad2_aligned(self_calibrate(s.left, right).disparity, s.disparity)
    assert got <= rectified + 3.0, (got, rectified)
