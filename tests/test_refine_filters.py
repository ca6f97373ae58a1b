"""The filter building blocks against direct definitions or OpenCV."""

import numpy as np
import pytest

from reference.refine._common import guide_of
from reference.refine.gaussian import normalized_gaussian
from reference.refine.guided import guided_filter
from reference.refine.joint_bilateral import joint_bilateral_filter, refine_joint_bilateral, thesis_parameters
from reference.refine.weighted_median import weighted_median_filter
from reference.refine.wls import lr_consistency

nan = np.nan


def _jbf_direct(d, g, r, ss, sc):
    m, n = d.shape
    out = np.full(d.shape, nan)
    for y in range(m):
        for x in range(n):
            num = den = 0.0
            for yy in range(max(0, y - r), min(m, y + r + 1)):
                for xx in range(max(0, x - r), min(n, x + r + 1)):
                    if np.isnan(d[yy, xx]):
                        continue
                    w = np.exp(-((yy - y) ** 2 + (xx - x) ** 2) / (2 * ss * ss)) * \
                        np.exp(-((g[yy, xx] - g[y, x]) ** 2).sum() / (2 * sc * sc))
                    num += w * d[yy, xx]
                    den += w
            if den > 0:
                out[y, x] = num / den
    return out


def test_joint_bilateral_exact_matches_definition(rng):
    g = rng.random((14, 17, 3)).astype(np.float32)
    d = (rng.random((14, 17)) * 10).astype(np.float32)
    d[rng.random((14, 17)) < 0.2] = nan
    ours = joint_bilateral_filter(d, g, radius=3, sigma_spatial=1.5, sigma_color=0.3, stride=1)
    ref = _jbf_direct(d, g, 3, 1.5, 0.3)
    np.testing.assert_allclose(ours, ref, rtol=3e-3, atol=3e-3)


def test_joint_bilateral_strided_approximation_error(motorcycle_half):
    s = motorcycle_half
    img = s.left[:120, :180]
    d = s.disparity[:120, :180]
    g = guide_of(img)
    p = thesis_parameters((120, 741), g)  # the thesis' window at full Motorcycle width: m = 25
    exact = joint_bilateral_filter(d, g, radius=p["radius"], sigma_spatial=p["sigma_spatial"],
                                   sigma_color=p["sigma_color"], stride=1)
    fast = joint_bilateral_filter(d, g, radius=p["radius"], sigma_spatial=p["sigma_spatial"],
                                  sigma_color=p["sigma_color"])  # default stride 2 at m = 25
    ok = np.isfinite(exact) & np.isfinite(fast)
    err = np.abs(exact - fast)[ok]
    assert ok.mean() > 0.99 and np.mean(err) < 0.3 and np.quantile(err, 0.99) < 2.0


def test_layer_mask_stops_bleeding():
    g = np.zeros((5, 8, 3), np.float32)
    d = np.full((5, 8), 2.0, np.float32)
    d[:, 4:] = 10.0
    layer = np.zeros((5, 8), bool)
    layer[:, :4] = True
    out = joint_bilateral_filter(d, g, radius=3, sigma_spatial=5.0, sigma_color=1.0, mask=layer)
    assert np.allclose(out[:, :4], 2.0) and np.isnan(out[:, 4:]).all()


def test_joint_bilateral_closes_wide_holes():
    img = np.full((6, 40, 3), 0.5, np.float32)
    d = np.full((6, 40), nan, np.float32)
    d[:, 0] = 3.0
    out = refine_joint_bilateral(d, img, radius=2)
    np.testing.assert_allclose(out, 3.0)


def test_normalized_gaussian_by_hand():
    d = np.array([[2.0, nan, 4.0]], np.float32)
    out = normalized_gaussian(d, sigma=1.0)
    assert out[0, 1] == pytest.approx(3.0, abs=1e-5)  # symmetric neighbours, equal weights


def test_guided_filter_matches_opencv(rng):
    import cv2
    g = rng.random((30, 40, 3)).astype(np.float32)
    p = rng.random((30, 40)).astype(np.float32)
    ours = guided_filter(g, p, radius=3, eps=1e-2)
    ref = cv2.ximgproc.guidedFilter(g, p, 3, 1e-2)
    inner = (slice(4, -4), slice(4, -4))  # border handling differs
    np.testing.assert_allclose(ours[inner], ref[inner], atol=2e-3)


def test_weighted_median_by_hand():
    g = np.zeros((1, 3, 3), np.float32)
    g[0, 2] = 1.0  # third pixel has a very different colour → tiny weight
    d = np.array([[1.0, 2.0, 100.0]], np.float32)
    out = weighted_median_filter(d, g, radius=1, sigma=0.1)
    assert out[0, 1] == 1.0 or out[0, 1] == 2.0
    assert out[0, 0] in (1.0, 2.0) and out[0, 2] == 100.0


def test_lr_consistency():
    dl = np.array([[0, 1, 1, 5]], np.float32)
    dr = np.array([[1, 1, 0, 0]], np.float32)
    # x=0: d=0 → right x=0: dr=1 → |0−1| ≤ 1 ok; x=1: → x=0: 1 ok; x=2 → x=1: 1 ok; x=3: 5 → x=−2 outside
    assert lr_consistency(dl, dr).tolist() == [[True, True, True, False]]


def test_weighted_median_matches_sorting_definition(rng):
    g = rng.random((9, 11, 3)).astype(np.float32)
    d = np.round(rng.random((9, 11)) * 6).astype(np.float32)  # ties on purpose
    d[rng.random((9, 11)) < 0.2] = nan
    out = weighted_median_filter(d, g, radius=2, sigma=0.3)
    for y in range(9):
        for x in range(11):
            ys, xs = slice(max(0, y - 2), y + 3), slice(max(0, x - 2), x + 3)
            v = d[ys, xs].ravel()
            w = np.exp(-((g[ys, xs] - g[y, x]) ** 2).sum(axis=2).ravel() / (2 * 0.09))
            ok = ~np.isnan(v)
            if not ok.any():
                assert np.isnan(out[y, x])
                continue
            order = np.argsort(v[ok], kind="stable")
            cw = np.cumsum(w[ok][order])
            expect = v[ok][order][np.searchsorted(cw, 0.5 * cw[-1] * (1 - 1e-6))]
            assert out[y, x] == expect


def test_weighted_median_subsampled_window_stays_close_to_exact(motorcycle_half, rng):
    from reference.refine.weighted_median import default_stride

    # The default radius is exact up to r = 14 (every Middlebury-size pair) ...
    assert default_stride(14) == 1 and default_stride(42) == 4
    # ... and a wide window sampled every 2nd offset stays close to the exact median on real data.
    s = motorcycle_half
    d = s.disparity[60:180, 100:260].copy()
    d[rng.random(d.shape) < 0.2] = nan
    g = guide_of(s.left[60:180, 100:260])
    exact = weighted_median_filter(d, g, radius=20, sigma=0.1)
    fast = weighted_median_filter(d, g, radius=20, sigma=0.1, stride=2)
    both = np.isfinite(exact) & np.isfinite(fast)
    assert both.mean() > 0.95
    err = np.abs(exact - fast)[both]
    assert np.median(err) < 0.1
    assert err.mean() < 0.3 and (err > 2).mean() < 0.02
    # stride 1 is the exact filter itself
    np.testing.assert_array_equal(weighted_median_filter(d, g, radius=3, sigma=0.1, stride=1),
                                  weighted_median_filter(d, g, radius=3, sigma=0.1))
