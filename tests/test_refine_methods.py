"""Every registered strategy: defined, dense, warning-free results on awkward inputs."""

import numpy as np
import pytest

from reference.errors import StereofxError
from reference.refine import REFINERS, refine

nan = np.nan
METHODS = sorted(REFINERS)


def _image(m, n, seed=0):
    rng = np.random.default_rng(seed)
    img = np.zeros((m, n, 3), np.float32)
    img[:, : n // 2] = [0.1, 0.2, 0.6]
    img[:, n // 2:] = [0.7, 0.5, 0.1]
    return img + 0.02 * rng.random((m, n, 3)).astype(np.float32)


def _extras(m, n):
    s = np.full((m, n), 128, np.uint8)
    s[:, -1] = 255
    s[:, 0] = 0
    return {"scribbles": s}


def _run(method, d, img):
    out = refine(d, img, method=method, **_extras(*d.shape))
    assert out.shape == d.shape and out.dtype == np.float32
    assert np.isfinite(out).all()
    return out


def _steps(m, n):
    d = np.full((m, n), 4.0, np.float32)
    d[:, n // 2:] = 12.0
    return d


@pytest.mark.parametrize("method", METHODS)
def test_all_nan_is_refused(method):
    # nothing to fill from: zeros would be a made-up disparity (issue 19), so every strategy refuses
    with pytest.raises(StereofxError, match="no valid"):
        refine(np.full((12, 16), nan, np.float32), _image(12, 16), method=method, **_extras(12, 16))


@pytest.mark.parametrize("method", METHODS)
def test_no_nan_piecewise_constant_is_kept_nearly(method):
    d = _steps(16, 20)
    out = _run(method, d, _image(16, 20))
    # far from the step every method must return the plane's value; gaussian blurs everything
    tol = 2.5 if method == "gaussian" else 0.5
    assert np.abs(out[:, :3] - 4).max() < tol and np.abs(out[:, -3:] - 12).max() < tol


@pytest.mark.parametrize("method", METHODS)
def test_nan_at_borders(method):
    d = _steps(16, 24)
    d[:, :3] = nan
    d[0, :] = nan
    d[:, -2:] = nan
    d[-1, -1] = nan
    out = _run(method, d, _image(16, 24))
    assert out.min() >= 0 and out.max() <= 12 + 1e-3


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("shape", [(1, 1), (1, 6), (5, 1), (2, 3)])
def test_tiny_images(method, shape):
    d = np.full(shape, 3.0, np.float32)
    d.flat[-1] = nan
    if d.size == 1:  # its one pixel is invalid: nothing to fill from, refused (issue 19)
        with pytest.raises(StereofxError, match="no valid"):
            refine(d, _image(*shape), method=method, **_extras(*shape))
        return
    out = _run(method, d, _image(*shape))
    np.testing.assert_allclose(out, 3.0, atol=1e-3)


@pytest.mark.parametrize("method", METHODS)
def test_single_segment_image(method):
    img = np.full((10, 14, 3), 0.4, np.float32)
    d = np.full((10, 14), 6.0, np.float32)
    d[3:7, 4:9] = nan
    out = refine(d, img, method=method, alpha=np.full((10, 14), 0.0, np.float32))
    np.testing.assert_allclose(out, 6.0, atol=1e-3)


@pytest.mark.parametrize("method", METHODS)
def test_fills_a_hole_from_its_own_side(method, planes_pair):
    left, _, gt, occ = planes_pair
    d = gt.copy()
    d[occ] = nan
    out = refine(d, left, method=method, alpha=(gt > 8).astype(np.float32))
    err = np.abs(out - gt)
    # the large majority of pixels stay within 1 px of the truth
    assert np.mean(err < 1) > (0.6 if method == "gaussian" else 0.85)


def test_dispatcher_errors():
    d = np.zeros((4, 4), np.float32)
    with pytest.raises(StereofxError, match="choose from"):
        refine(d, _image(4, 4), method="median")
    with pytest.raises(StereofxError, match="no option 'sigma'"):
        refine(d, _image(4, 4), method="segment-median", sigma=3)
    with pytest.raises(StereofxError, match="image is required"):
        refine(d, None, method="joint-bilateral")
    with pytest.raises(StereofxError, match="but image"):
        refine(d, _image(5, 4), method="guided")
    with pytest.raises(StereofxError, match="scribbles"):
        refine(d, _image(4, 4), method="matting-layered")
    with pytest.raises(StereofxError, match="k must be"):
        refine(d, _image(4, 4), method="segment-median", k=-1)


def test_wls_uses_right_disparity(planes_pair):
    left, right, gt, occ = planes_pair
    d = gt.copy()
    d[occ] = 30.0  # wrong values in the occluded band; the LR check must reject them
    # right disparity: the true one seen from the right view
    dr = np.full_like(gt, 4.0)
    for y in range(gt.shape[0]):
        for x in range(gt.shape[1]):
            if gt[y, x] == 12.0 and x - 12 >= 0:
                dr[y, x - 12] = 12.0
    with_lr = refine(d, left, method="wls", disparity_right=dr)
    without = refine(d, left, method="wls")
    assert np.abs(with_lr - gt)[occ].mean() < np.abs(without - gt)[occ].mean()
