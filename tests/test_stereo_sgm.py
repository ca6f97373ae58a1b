"""SGM aggregation against a brute-force evaluation of the path recursion; checks; sub-pixel; matchers."""

from __future__ import annotations

import numpy as np
import pytest

from reference.errors import StereofxError
from reference.stereo import MATCHERS, match
from reference.stereo.checks import left_right_check, remove_speckles, uniqueness_mask
from reference.stereo.sgm import DIRECTIONS, aggregate
from reference.stereo.subpixel import refine_subpixel


def _brute_sgm(cost, gray, dirs, weights, c1, p2, edge):
    """Hirschmüller's recursion L_r(p,d) = C + min(L(p−r,d), L(p−r,d±1)+c1, min L(p−r)+P2) − min L(p−r),
    with the (3.24) edge-reduced P2, evaluated pixel by pixel in plain Python."""
    m, n, nd = cost.shape
    total = np.zeros((m, n, nd), np.int64)
    for (dy, dx), w in zip(dirs, weights):
        L = np.zeros((m, n, nd), np.int64)
        ys = range(m) if dy >= 0 else range(m - 1, -1, -1)
        xs = list(range(n)) if dx >= 0 else list(range(n - 1, -1, -1))
        for y in ys:
            for x in xs:
                py, px = y - dy, x - dx
                if not (0 <= py < m and 0 <= px < n):
                    L[y, x] = cost[y, x]
                    continue
                prev = L[py, px]
                diff = np.float32(abs(np.float32(gray[y, x]) - np.float32(gray[py, px])) * np.float32(255.0))
                pen = max(int(np.float32(p2) * np.float32(edge) / max(diff, np.float32(edge)) + np.float32(0.5)), c1)
                for d in range(nd):
                    cands = [prev[d], prev.min() + pen]
                    if d > 0:
                        cands.append(prev[d - 1] + c1)
                    if d < nd - 1:
                        cands.append(prev[d + 1] + c1)
                    L[y, x, d] = cost[y, x, d] + min(cands) - prev.min()
        total += w * L
    return total


@pytest.mark.parametrize("paths,weights", [(4, None), (8, None), (8, (2, 1, 1))])
def test_aggregation_matches_brute_force(paths, weights):
    rng = np.random.default_rng(3)
    cost = rng.integers(0, 40, size=(6, 7, 5)).astype(np.float32)
    gray = rng.random((6, 7)).astype(np.float32)
    gray[:, :3] = 0.5  # a flat region: full p2
    got = aggregate(cost, gray, paths=paths, c1=5, p2=60, edge_threshold=8.0, path_weights=weights)
    w = (1, 1, 1) if weights is None else weights
    per_dir = [w[0] if dy == 0 else (w[1] if dx == 0 else w[2]) for dy, dx in DIRECTIONS[:paths]]
    want = _brute_sgm(cost.astype(np.int64), gray, DIRECTIONS[:paths], per_dir, 5, 60, 8.0)
    np.testing.assert_array_equal(got, want.astype(np.float32))


def test_aggregation_rejects_bad_penalties():
    cost = np.zeros((4, 4, 3), np.float32)
    gray = np.zeros((4, 4), np.float32)
    with pytest.raises(StereofxError, match="paths must be 4 or 8"):
        aggregate(cost, gray, paths=6)
    with pytest.raises(StereofxError, match="c1 ≤ p2"):
        aggregate(cost, gray, c1=10, p2=5)
    with pytest.raises(StereofxError, match="path_weights"):
        aggregate(cost, gray, path_weights=(1, 1))


def test_left_right_check_and_uniqueness():
    dl = np.array([[2.0, 2.0, 2.0, 2.0, np.nan]], np.float32)
    dr = np.array([[2.0, 2.0, 0.0, np.nan, 2.0]], np.float32)
    # x=0,1: x−d < 0 (no match point); x=2 → xr=0 agrees; x=3 → xr=1 agrees; x=4: left NaN
    np.testing.assert_array_equal(left_right_check(dl, dr), [[False, False, True, True, False]])
    dr2 = dr.copy()
    dr2[0, 1] = 5.0
    assert not left_right_check(dl, dr2)[0, 3]
    vol = np.array([[[10, 1, 9, 9], [5, 6, 6, 5.1]]], np.float32)
    best = np.argmin(vol, axis=2)
    np.testing.assert_array_equal(uniqueness_mask(vol, best, ratio=0.1), [[True, False]])


def test_subpixel_recovers_vertex():
    d = np.arange(8, dtype=np.float32)
    true = 3.3
    vol_q = ((d - true) ** 2)[None, None, :]
    vol_v = np.abs(d - true)[None, None, :]
    best = np.array([[3]])
    assert refine_subpixel(vol_q, best, method="parabola")[0, 0] == pytest.approx(true, abs=1e-5)
    assert refine_subpixel(vol_v, best, method="equiangular")[0, 0] == pytest.approx(true, abs=1e-5)
    assert refine_subpixel(vol_q, best, method="none")[0, 0] == 3
    with pytest.raises(StereofxError, match="parabola"):
        refine_subpixel(vol_q, best, method="cubic")


def test_remove_speckles():
    d = np.full((20, 20), 5.0, np.float32)
    d[3:5, 3:5] = 15.0  # a 4-pixel blob
    out = remove_speckles(d, max_size=10)
    assert np.isnan(out[3:5, 3:5]).all() and np.isfinite(out[10:, 10:]).all()
    assert np.isfinite(remove_speckles(d, max_size=0)).all()


@pytest.mark.parametrize("method", sorted(MATCHERS))
def test_every_matcher_on_planes(planes_pair, method):
    left, right, disp, occ = planes_pair
    d = match(left, right, method=method, max_disparity=16)
    assert d.shape == disp.shape and d.dtype == np.float32
    ok = np.isfinite(d)
    assert ok.mean() > 0.5
    # Invalid is NaN, never 0 or negative.
    assert (d[ok] >= 0).all()
    good = ok & ~occ
    assert np.mean(np.abs(d[good] - disp[good]) <= 1) > 0.95
    # Most occluded pixels (and the left band) are flagged rather than guessed.
    assert np.isnan(d[occ]).mean() > 0.5


@pytest.mark.parametrize("cost", ["ssd", "zssd", "zncc", "census"])
def test_sgm_with_each_cost(planes_pair, cost):
    left, right, disp, occ = planes_pair
    d = match(left, right, method="sgm", cost=cost, max_disparity=16, paths=4)
    good = np.isfinite(d) & ~occ
    assert good.mean() > 0.5
    assert np.mean(np.abs(d[good] - disp[good]) <= 1) > 0.95


def test_match_errors(planes_pair):
    left, right, _, _ = planes_pair
    with pytest.raises(StereofxError, match="unknown matcher 'bm'.*opencv-sgbm.*sgm"):
        match(left, right, method="bm")
    with pytest.raises(StereofxError, match="unknown cost 'sad'"):
        match(left, right, cost="sad")
    with pytest.raises(StereofxError, match="width − 1"):
        match(left, right, max_disparity=left.shape[1])
    with pytest.raises(StereofxError, match="95×64 but left image is 96×64"):
        match(left, right[:, 1:], max_disparity=8)
    with pytest.raises(StereofxError, match="OpenCV SGBM uses its own cost"):
        match(left, right, method="opencv-sgbm", cost="census", max_disparity=16)
    with pytest.raises(StereofxError, match="at least 2×2"):
        match(left[:1, :1], right[:1, :1], max_disparity=1)


def test_opencv_wrapper_convention(planes_pair):
    """The wrapper equals raw OpenCV /16 where valid, NaN where OpenCV says invalid and in the left band."""
    import cv2

    from reference.stereo.opencv import _to_u8

    left, right, disp, occ = planes_pair
    d = match(left, right, method="opencv-sgbm", max_disparity=16)
    m = cv2.StereoSGBM_create(minDisparity=0, numDisparities=32, blockSize=5, P1=600, P2=2400, disp12MaxDiff=1,
                              preFilterCap=63, uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                              mode=cv2.STEREO_SGBM_MODE_SGBM)
    raw = m.compute(_to_u8(left), _to_u8(right))
    assert np.isnan(d[:, :32]).all()
    valid = raw[:, 32:] >= 0
    np.testing.assert_array_equal(np.isfinite(d[:, 32:]), valid)
    np.testing.assert_allclose(d[:, 32:][valid], raw[:, 32:][valid] / 16.0)


def test_deterministic(planes_pair):
    left, right, _, _ = planes_pair
    a = match(left, right, max_disparity=16)
    b = match(left, right, max_disparity=16)
    np.testing.assert_array_equal(a, b)


def test_median3_matches_nanmedian(rng):
    from reference.stereo.checks import median3

    d = rng.random((30, 40)).astype(np.float32) * 50
    d[rng.random(d.shape) < 0.2] = np.nan
    got = median3(d)
    pad = np.pad(d, 1, constant_values=np.nan)
    win = np.lib.stride_tricks.sliding_window_view(pad, (3, 3)).reshape(30, 40, 9)
    want = np.where(np.isfinite(d), np.nanmedian(np.where(np.isfinite(d)[..., None], win, 0), axis=2), np.nan)
    np.testing.assert_allclose(got, want.astype(np.float32), rtol=1e-6)
