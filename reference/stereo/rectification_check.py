"""Is a stereo pair rectified? The vertical disparity of matched features says (issue 17).

A rectified pair has its matches on the same row (vertical disparity 0 up to the keypoints'
sub-pixel noise, ≈ 0.3–0.5 px for ORB). Two hand-held shots do not: a roll of θ moves the
rows at the image's edges by ``θ·N/2``, a vertical shift moves all of them, a zoom moves the
top and bottom. Matching such a pair as if it were rectified gives blotchy, mostly invalid
disparity with no hint of why, so the effect commands check first.

The check fits ``Δy = y_m − y_b = a + b·x + c·y`` (the first-order field a small roll, zoom
and shift give) to the feature pairs by iteratively reweighted least squares, and reports
the largest ``|Δy|`` the fit predicts anywhere in the image. A pair is unrectified when that
exceeds :data:`T_VERTICAL_PX` by more than :data:`Z_CONFIDENCE` standard errors of the fit
(a small image's few pairs extrapolate noisily to its corners; there it is "cannot tell"): one pixel of vertical disparity already costs census SGM
several points of bad-2.0 (tested on Motorcycle), and the keypoints' noise averages out in
the fit to well below it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RectificationCheck", "check_rectified", "T_VERTICAL_PX", "MIN_PAIRS", "Z_CONFIDENCE"]

#: Largest predicted vertical disparity (pixels) a pair may have and still count as rectified.
T_VERTICAL_PX = 1.0
#: Standard errors below the estimate that the largest vertical disparity must still exceed
#: the threshold by, to call a pair unrectified (one-sided, about 99.9 %).
Z_CONFIDENCE = 3.0
#: Fewer feature pairs than this and the check does not decide (``rectified`` is then None).
MIN_PAIRS = 30
#: Vertical search window for the check's pairs: wider than self-calibration's 1 % of the
#: rows, since the point is to measure how far off the rows are (fraction of Nrows, ≥ 16 px).
_WINDOW = 0.05


@dataclass
class RectificationCheck:
    """Result of :func:`check_rectified`.

    ``rectified`` is True/False, or None when the pairs cannot tell: too few of them
    (textureless images), or a fitted field past the threshold only within its own
    uncertainty (small images with few pairs); ``max_vertical_px`` the largest ``|Δy|`` of the fitted field over
    the image corners; ``median_vertical_px`` the median ``|Δy|`` of the pairs; ``pairs``
    their number; ``coefficients`` ``(a, b, c)`` of ``Δy = a + b·x + c·y``.
    """

    rectified: bool | None
    max_vertical_px: float
    median_vertical_px: float
    pairs: int
    coefficients: tuple[float, float, float]

    def message(self) -> str:
        return (f"the pair is not rectified: matched features are up to {self.max_vertical_px:.1f} px apart "
                f"vertically (median {self.median_vertical_px:.1f} px over {self.pairs} pairs; a rectified pair "
                f"has < {T_VERTICAL_PX:g} px)")


def check_rectified(left, right, *, threshold_px: float = T_VERTICAL_PX, n_features: int | None = None
                    ) -> RectificationCheck:
    """Measure the vertical disparity of ORB feature pairs between ``left`` and ``right``.

    Parameters
    ----------
    left, right : (M, N, 3) float32 linear RGB, the same size
    threshold_px : float
        Largest predicted vertical disparity of a rectified pair (default :data:`T_VERTICAL_PX`).
    n_features : int, optional
        ORB features per image (default as :func:`reference.stereo.selfcalib.feature_pairs`).
    """
    from .selfcalib import T_CROSS_X, feature_pairs

    m, n = np.asarray(left).shape[:2]
    pl, pr = feature_pairs(left, right, n_features=n_features, cross_x=T_CROSS_X, cross_y=_WINDOW,
                           min_cross_y_px=16.0)
    k = len(pl)
    if k < MIN_PAIRS:
        return RectificationCheck(None, float("nan"), float("nan"), k, (float("nan"),) * 3)
    dy = pr[:, 1] - pl[:, 1]
    A = np.c_[np.ones(k), pl[:, 0], pl[:, 1]]
    # IRLS with Tukey's biweight (wrong pairs get weight 0), started from the median shift:
    # started from least squares, a few far-off wrong pairs on a small image can pull the
    # fit to a tilted field that then calls the right pairs the outliers.
    coef = np.array([float(np.median(dy)), 0.0, 0.0])
    r = dy - A @ coef
    for _ in range(10):
        s = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 0.25)
        u = r / (4.685 * s)
        w = np.sqrt(np.clip(1 - u * u, 0, None) ** 2)
        coef, *_ = np.linalg.lstsq(A * w[:, None], dy * w, rcond=None)
        r = dy - A @ coef
    corners = np.array([[1, 0, 0], [1, n - 1, 0], [1, 0, m - 1], [1, n - 1, m - 1]], np.float64)
    predicted = np.abs(corners @ coef)
    worst = float(predicted.max())
    # A few dozen pairs on a small image extrapolate noisily to the corners: call the pair
    # unrectified only when even the fit's lower confidence bound is past the threshold
    # (a false alarm self-calibrates a good pair), and undecided when only the estimate is.
    lower = float((predicted - Z_CONFIDENCE * _prediction_se(A, w, r, corners)).max())
    rectified = True if worst <= threshold_px else (False if lower > threshold_px else None)
    return RectificationCheck(rectified=rectified, max_vertical_px=worst,
                              median_vertical_px=float(np.median(np.abs(dy))), pairs=k,
                              coefficients=tuple(float(c) for c in coef))


def _prediction_se(A: np.ndarray, w: np.ndarray, r: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Standard error of the weighted least-squares fit's prediction at ``points`` (rows of A's form)."""
    w2 = w * w
    dof = max(float(w2.sum()) - A.shape[1], 1.0)
    sigma2 = float((w2 * r * r).sum()) / dof
    cov = sigma2 * np.linalg.pinv((A * w2[:, None]).T @ A)
    return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", points, cov, points), 0.0))
