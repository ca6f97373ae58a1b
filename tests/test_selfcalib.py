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
    assert (np.abs(pl[:, 0] - pr[:, 0]) < 0.15 * w).all() and (np.abs(pl[:, 1] - pr[:, 1]) < 0.01 * h).all()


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


def test_quasi_euclidean_alternative(motorcycle_half, calibrated):
    s = motorcycle_half
    right, _ = _warp(s.right, angle_deg=0.3, ty=1.5, scale=1.003, persp=2e-6)
    r = self_calibrate(s.left, right, rectification="quasi-euclidean")
    assert _bad2(r.disparity, s.disparity) <= calibrated + 2.0
    assert r.vertical_error_px < 1.0
