import numpy as np
import pytest

from reference.errors import StereofxError
from reference.refine.matting import (closed_form_matte, matting_laplacian, matting_laplacian_apply,
                                      scribble_masks)


def _naive_laplacian(img, eps=1e-7):
    """Levin et al. (2008) eq. (12) written out window by window."""
    m, n = img.shape[:2]
    L = np.zeros((m * n, m * n))
    for y in range(1, m - 1):
        for x in range(1, n - 1):
            idx = [yy * n + xx for yy in range(y - 1, y + 2) for xx in range(x - 1, x + 2)]
            w = img[y - 1:y + 2, x - 1:x + 2].reshape(9, 3)
            mu = w.mean(0)
            cov = (w - mu).T @ (w - mu) / 9 + eps / 9 * np.eye(3)
            g = np.eye(9) - (1 + (w - mu) @ np.linalg.inv(cov) @ (w - mu).T) / 9
            L[np.ix_(idx, idx)] += g
    return L


def test_laplacian_matches_definition(rng):
    img = rng.random((6, 7, 3))
    L = _naive_laplacian(img)
    p = rng.random((6, 7))
    np.testing.assert_allclose(matting_laplacian_apply(img, p).ravel(), L @ p.ravel(), atol=1e-9)
    np.testing.assert_allclose(matting_laplacian(img).toarray(), L, atol=1e-9)
    np.testing.assert_allclose(L.sum(axis=1), 0, atol=1e-9)  # constants are in the null space


def test_two_colour_image_gives_binary_matte():
    img = np.zeros((20, 30, 3), np.float32)
    img[:, 15:] = [0.8, 0.6, 0.2]
    img[:, :15] = [0.05, 0.1, 0.4]
    s = np.full((20, 30), 128, np.uint8)
    s[10, 25] = 255
    s[10, 3] = 0
    a = closed_form_matte(img, s)
    assert a.dtype == np.float32 and a.shape == (20, 30)
    assert np.abs(a[:, 16:] - 1).max() < 0.02 and np.abs(a[:, :14]).max() < 0.02


def test_cg_matches_direct_solve(rng):
    # coarse-to-fine CG against the exact sparse solve on a small natural-like image
    from scipy.ndimage import gaussian_filter
    base = gaussian_filter(rng.random((60, 80, 3)), (3, 3, 0)).astype(np.float32)
    base[:, 40:] += 0.3
    s = np.full((60, 80), 128, np.uint8)
    s[20:40, 60:70] = 255
    s[20:40, 5:15] = 0
    exact = closed_form_matte(base, s, coarse_to_fine=False, tol=1e-10, max_iter=20000)
    from reference.refine.matting import _direct
    from reference.refine._common import guide_of
    direct = np.clip(_direct(guide_of(base).astype(np.float64), s == 255, s == 0, 1, 1e-7), 0, 1)
    assert np.abs(exact - direct).max() < 1e-3
    fast = closed_form_matte(base, s, min_coarse_pixels=500)
    assert np.abs(fast - direct).mean() < 0.01


def test_soft_constraints_reproduce_levin(rng):
    img = rng.random((12, 14, 3)).astype(np.float32)
    s = np.full((12, 14), 128, np.uint8)
    s[:, :3] = 0
    s[:, -3:] = 255
    a = closed_form_matte(img, s, lam=100.0, coarse_to_fine=False, tol=1e-8, max_iter=3000)
    assert np.all((a >= 0) & (a <= 1))
    assert a[:, -3:].mean() > 0.95 and a[:, :3].mean() < 0.05


def test_degenerate_scribbles():
    img = np.ones((5, 5, 3), np.float32)
    only_fg = np.full((5, 5), 128, np.uint8)
    only_fg[2, 2] = 255
    assert (closed_form_matte(img, only_fg) == 1).all()
    only_fg[2, 2] = 0
    assert (closed_form_matte(img, only_fg) == 0).all()
    with pytest.raises(StereofxError, match="no pixel"):
        closed_form_matte(img, np.full((5, 5), 128, np.uint8))
    tiny = np.array([[255, 128, 0]], np.uint8)
    a = closed_form_matte(np.ones((1, 3, 3), np.float32), tiny)
    assert a.tolist() == [[1.0, 1.0, 0.0]] or a.tolist() == [[1.0, 0.0, 0.0]]


def test_scribble_formats():
    fg, bg = scribble_masks(np.array([[255, 0, 128]], np.uint8), (1, 3))
    assert fg.tolist() == [[True, False, False]] and bg.tolist() == [[False, True, False]]
    fg, bg = scribble_masks(np.array([[1.0, 0.0, 0.5]]), (1, 3))
    assert fg.tolist() == [[True, False, False]]
    with pytest.raises(StereofxError, match="shape"):
        scribble_masks(np.zeros((2, 2), np.uint8), (3, 3))
