"""Self-calibration of an uncalibrated stereo pair (thesis §6.3, SPEC §1).

Two hand-held shots are not rectified; this finds how they relate and matches them anyway:

1. ORB features (Rublee et al. 2011) in both images (sRGB-encoded 8-bit grey);
2. kNN matching (k = 2, Hamming) both ways; a pair is kept when
   (a) the distance-ratio test ``δ1/δ2 < T_distance = 0.8`` holds (Lowe 2004), and
   (b) the cross-symmetry test holds — **Open** in the thesis (the formula was lost):
   it is a mutual best match and its displacement satisfies
   ``|x_b − x_m| < 0.15·Ncols`` and ``|y_b − y_m| < max(0.01·Nrows, 8 px)`` (SPEC §1; the floor
   is ours, for small images);
3. RANSAC fundamental matrix ``F`` (OpenCV's MAGSAC++ variant of RANSAC, inlier
   threshold ``ransac_px``; plain RANSAC's ``F`` wanders for nearly rectified pairs);
4. rectifying homographies ``Hb, Hm``: by default quasi-Euclidean rectification
   (:func:`quasi_euclidean_rectification`: rotations and the match image's zoom,
   regularised; more robust on hand-held pairs, issue 17), or, with
   ``rectification="hartley"``, Hartley's uncalibrated rectification from ``F``
   (:func:`hartley_rectification`, the thesis' choice; OpenCV's ``stereoRectifyUncalibrated``
   returns wildly projective maps for pairs that are nearly rectified already).
   They are composed with one common affine map that keeps the rectified base image in
   the frame at its original scale, and a horizontal shift of the match image: the
   rectification fixes rows but not the disparities' offset, so the shift gives the
   inliers the median horizontal displacement they have in the photos (and keeps them
   ≥ 0 px);
5. SGM (any matcher of :data:`reference.stereo.MATCHERS`) on the rectified pair;
6. the disparity warped back into the *unrectified* base image with ``Hb⁻¹`` (nearest
   neighbour, so invalid NaN never mixes with valid values), leaving the photo's
   composition untouched.

The disparity is in rectified pixels, i.e. relative inverse depth: the baseline is
unknown, so depth is relative (enough for stars, §6.3).

Reported: the number of inlier pairs, and the rectification's residual vertical error
(median ``|y'_b − y'_m|`` of the inlier pairs after rectification, pixels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import StereofxError

__all__ = ["SelfCalibration", "self_calibrate", "feature_pairs", "hartley_rectification",
           "quasi_euclidean_rectification", "RECTIFICATIONS", "T_DISTANCE", "T_CROSS_X", "T_CROSS_Y"]

T_DISTANCE = 0.8  #: distance-ratio threshold (thesis §6.3)
T_CROSS_X = 0.15  #: largest horizontal displacement, fraction of Ncols (SPEC §1, Open)
T_CROSS_Y = 0.01  #: largest vertical displacement, fraction of Nrows (SPEC §1, Open)
#: ... but never below this many pixels: at small sizes 1 % of the rows (2.5 px at 250 rows) is less
#: than a hand-held half-degree roll moves the image's edges, and the pairs left are then all from
#: one band of the image (a biased ``F``); MAGSAC removes the wrong pairs a wider window lets in.
T_CROSS_Y_MIN_PX = 8.0


@dataclass
class SelfCalibration:
    """Result of :func:`self_calibrate`.

    Attributes
    ----------
    disparity : (M, N) float32
        Disparity in the unrectified base image (rectified-pixel units), NaN invalid.
    inliers : int
        Feature pairs consistent with ``F`` (RANSAC inliers).
    vertical_error_px : float
        Median residual vertical offset of the inlier pairs after rectification.
    F, H_left, H_right : (3, 3) float64
        Fundamental matrix (``x_mᵀ F x_b = 0``) and the rectifying homographies
        (unrectified → rectified pixel coordinates), including the framing and shift.
    pairs : int
        Pairs that passed the ratio and cross-symmetry tests (before RANSAC).
    max_disparity : int
        Search range used on the rectified pair.
    rectified_left, rectified_right : (M, N, 3) float32
        The rectified pair.
    rectified_disparity : (M, N) float32
        Disparity on the rectified base image.
    shift_px : float
        Horizontal shift of the match image after Hartley's maps (included in ``H_right``):
        it gives the inliers' disparities the median of their horizontal displacement in
        the photos, and keeps them ≥ 0 px.
    """

    disparity: np.ndarray
    inliers: int
    vertical_error_px: float
    F: np.ndarray
    H_left: np.ndarray
    H_right: np.ndarray
    pairs: int
    max_disparity: int
    rectified_left: np.ndarray
    rectified_right: np.ndarray
    rectified_disparity: np.ndarray
    shift_px: float = 0.0


def _gray_u8(image) -> np.ndarray:
    from ..color import linear_to_srgb, luminance

    return np.round(linear_to_srgb(np.minimum(luminance(image), 1.0)) * 255.0).astype(np.uint8)


def feature_pairs(left, right, *, n_features: int | None = None, ratio: float = T_DISTANCE,
                  cross_x: float = T_CROSS_X, cross_y: float = T_CROSS_Y, min_cross_y_px: float = T_CROSS_Y_MIN_PX):
    """ORB pairs passing the ratio test and the cross-symmetry test.

    The vertical window is ``max(cross_y·Nrows, min_cross_y_px)`` pixels.

    Returns
    -------
    pts_left, pts_right : (K, 2) float64
        Pixel coordinates ``(x, y)`` of the kept pairs.
    """
    import cv2

    gl, gr = _gray_u8(left), _gray_u8(right)
    m, n = gl.shape
    if n_features is None:
        n_features = int(np.clip(m * n / 10, 2000, 12000))
    orb = cv2.ORB_create(nfeatures=int(n_features), fastThreshold=7)
    kl, dl = orb.detectAndCompute(gl, None)
    kr, dr = orb.detectAndCompute(gr, None)
    if dl is None or dr is None or len(kl) < 2 or len(kr) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    max_dy = max(cross_y * m, float(min_cross_y_px))
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    fwd = bf.knnMatch(dl, dr, k=2)
    bwd = bf.knnMatch(dr, dl, k=2)
    best_back = {mm[0].queryIdx: mm[0].trainIdx for mm in bwd if len(mm) >= 1}
    pl, pr = [], []
    for mm in fwd:
        if len(mm) < 2:
            continue
        a, b = mm
        if not a.distance < ratio * b.distance:  # (a) distance-ratio test
            continue
        if best_back.get(a.trainIdx) != a.queryIdx:  # (b) mutual best match ...
            continue
        xb, yb = kl[a.queryIdx].pt
        xm, ym = kr[a.trainIdx].pt
        if abs(xb - xm) < cross_x * n and abs(yb - ym) < max_dy:  # ... with a plausible displacement
            pl.append((xb, yb))
            pr.append((xm, ym))
    return np.array(pl, np.float64).reshape(-1, 2), np.array(pr, np.float64).reshape(-1, 2)


def _apply(h, pts):
    p = np.c_[pts, np.ones(len(pts))] @ h.T
    return p[:, :2] / p[:, 2:3]


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]], np.float64)


def hartley_rectification(F, pts_left, pts_right, shape):
    """Rectifying homographies ``(H_left, H_right)`` after Hartley (1999), §3–§5.

    The match image's epipole ``e'`` (``Fᵀe' = 0``) is moved to the x axis by a rotation
    about the image centre (at most ±90°, so the image is not turned over) and sent to
    infinity by ``G = [[1,0,0],[0,1,0],[−w/r,0,1]]`` written homogeneously, which stays
    stable when the pair is already nearly rectified (``e'`` at or near infinity, where
    dividing by its third coordinate would blow up). The base image gets the matching
    transform ``H = H_A · H' · M`` with ``M = [e']ₓF + e'vᵀ`` (eq. 11–13 of the paper) and
    an x-affine ``H_A`` fitted by least squares — **deviation**: to the base image's own x
    coordinates (least distortion of the photo) rather than to the match points' x
    (Hartley's least disparity, which rescales the depth wherever disparity varies with x).
    ``pts_left``/``pts_right`` are accepted for that variant's sake and not used otherwise.

    Reference: R. Hartley, "Theory and practice of projective rectification", IJCV 35(2), 1999.
    """
    m, n = shape[:2]
    Fn = F / np.linalg.norm(F)
    _, _, vt = np.linalg.svd(Fn.T)
    e2 = vt[-1] / np.linalg.norm(vt[-1])
    c = np.array([(n - 1) / 2.0, (m - 1) / 2.0])
    Tc = np.array([[1, 0, -c[0]], [0, 1, -c[1]], [0, 0, 1.0]])
    e = Tc @ e2
    if e[0] < 0:  # same point; pick the representative needing the smaller rotation
        e = -e
    r = float(np.hypot(e[0], e[1]))
    if r < 1e-12:
        raise StereofxError("self-calibration: the epipole lies at the image centre (camera moved forward); "
                            "such a pair cannot be rectified")
    cs, sn = e[0] / r, e[1] / r
    R = np.array([[cs, sn, 0], [-sn, cs, 0], [0, 0, 1.0]])
    w = float(e[2])
    G = np.array([[1, 0, 0], [0, 1, 0], [-w / r, 0, 1.0]])
    H2 = np.linalg.inv(Tc) @ G @ R @ Tc
    M = _skew(e2) @ Fn + np.outer(e2, [1.0, 1.0, 1.0])
    H0 = H2 @ M
    # H_A: Hartley fits it to minimise the matched points' disparities, which also shrinks
    # and shears the base image horizontally wherever disparity correlates with x (the
    # depth then comes out distorted). We fit it to keep the rectified base image's x
    # closest to the original x over a grid of the whole image instead: least distortion
    # of the photo, disparities in natural pixel units.
    # The same x-affine freedom exists for the match image (rows stay aligned): use it to
    # undo the x-stretch of G there too, so both images keep their own x as well as possible.
    return _x_affine(H0, m, n) @ H0, _x_affine(H2, m, n) @ H2


def _x_affine(H, m, n):
    """``[[a,b,c],[0,1,0],[0,0,1]]`` making ``x`` of ``H_A·H`` closest to the original ``x`` (least squares on a grid)."""
    gx, gy = np.meshgrid(np.linspace(0, n - 1, 24), np.linspace(0, m - 1, 16))
    grid = np.c_[gx.ravel(), gy.ravel()]
    xh = _apply(H, grid)
    abc, *_ = np.linalg.lstsq(np.c_[xh, np.ones(len(xh))], grid[:, 0], rcond=None)
    return np.array([[abc[0], abc[1], abc[2]], [0, 1, 0], [0, 0, 1.0]])


def _rot(ax, ay, az):
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _qe_homographies(params, m, n):
    ayl, azl, axr, ayr, azr, logf = params[:6]
    zoom = np.exp(params[6]) if len(params) > 6 else 1.0
    f = (m + n) * np.exp(logf)
    K = np.array([[f, 0, (n - 1) / 2.0], [0, f, (m - 1) / 2.0], [0, 0, 1.0]])
    Ki = np.linalg.inv(K)
    # The match image's own focal length may differ by ``zoom`` (hand-held shots: a step forward,
    # or a phone refocusing); its map rescales it to the base image's focal length.
    cx, cy, s = (n - 1) / 2.0, (m - 1) / 2.0, 1.0 / zoom
    S = np.array([[s, 0, cx * (1 - s)], [0, s, cy * (1 - s)], [0, 0, 1.0]])  # scaling about the centre
    return K @ _rot(0.0, ayl, azl) @ Ki, K @ _rot(axr, ayr, azr) @ Ki @ S


def quasi_euclidean_rectification(pts_left, pts_right, shape, *, regularization: float = 0.03):
    """Rectifying homographies ``(H_left, H_right)`` by quasi-Euclidean rectification (Fusiello & Irsara 2011).

    Each image is turned by a camera rotation ``H = K R K⁻¹`` (left: about y and z; right:
    about x, y and z; the common rotation about the baseline is a free choice and fixed at
    0), with one unknown focal length in ``K`` (principal point at the image centre), and
    the match image is first rescaled about its centre by an unknown zoom (extension: two
    hand-held shots rarely share the magnification exactly; a 1 % zoom misaligns the rows at
    the top and bottom by 1 % of the half-height, which no rotation undoes). The
    seven parameters minimise the rectified vertical offsets ``y'_b − y'_m`` of the pairs with
    a robust (soft-L1, 1 px) loss, starting from no rotation, plus a weak pull towards no
    rotation (``regularization``): directions the pairs cannot pin down (for a pair that is
    nearly rectified already, where the epipole is almost at infinity) stay undistorted
    instead of following the noise, which is what makes Hartley's projective maps bend
    the depth.

    Reference: A. Fusiello, L. Irsara, "Quasi-Euclidean epipolar rectification of
    uncalibrated images", Machine Vision and Applications 22(4), 2011.
    """
    from scipy.optimize import least_squares

    m, n = shape[:2]
    sc = np.sqrt(len(pts_left)) * regularization

    def residual(p):
        hl, hr = _qe_homographies(p, m, n)
        return np.r_[_apply(hl, pts_left)[:, 1] - _apply(hr, pts_right)[:, 1], sc * (m + n) * p[[0, 1, 2, 3, 4, 6]]]

    sol = least_squares(residual, np.zeros(7), loss="soft_l1", f_scale=1.0,
                        x_scale=np.r_[np.full(5, 0.01), 0.3, 0.01])
    return _qe_homographies(sol.x, m, n)


#: Rectification methods of :func:`self_calibrate`.
RECTIFICATIONS = ("hartley", "quasi-euclidean")


def self_calibrate(left, right, *, max_disparity: int | None = None, matcher: str = "default", cost=None,
                   min_pairs: int = 20, ransac_px: float = 1.0, n_features: int | None = None,
                   rectification: str = "quasi-euclidean", **match_options) -> SelfCalibration:
    """Rectify an uncalibrated pair from its own features, match it, and map the disparity back.

    Parameters
    ----------
    left, right : (M, N, 3) float32
        Linear RGB; ``left`` is the base image (its composition is kept).
    max_disparity : int, optional
        Search range on the rectified pair; default from the inlier pairs' disparities
        (their 99th percentile + 10 %, at least 16), never above ``N − 1``.
    matcher : str
        A name from :data:`reference.stereo.MATCHERS`.
    cost : str, optional
        Data cost for the matcher.
    min_pairs : int
        Fewer inlier pairs than this raise :class:`~reference.errors.StereofxError`.
    ransac_px : float
        RANSAC inlier distance to the epipolar line, pixels.
    n_features : int, optional
        ORB features per image (default ``M·N/10`` within 2000…12000; brute-force matching is quadratic in it).
    rectification : {"quasi-euclidean", "hartley"}
        How the rectifying homographies are found from the RANSAC inliers:
        :func:`quasi_euclidean_rectification` (default: rotations and a zoom only,
        regularised) or :func:`hartley_rectification` from ``F`` (the thesis' choice). On
        half-size Motorcycle with the right view rolled 0.3–1°, shifted 1–3 px and scaled
        ±1 %, bad-2.0 after a scale-and-offset fit to the ground truth is 8.8–10.7 % with
        the default and 9.6–31.5 % with Hartley's maps (rectified pair: 8.1 %), issue 17.
    **match_options
        Passed to :func:`reference.stereo.match`.

    Returns
    -------
    SelfCalibration

    Raises
    ------
    StereofxError
        Too few feature pairs (textureless images, or images of different scenes).
    """
    import cv2

    from . import match
    from ..validation import as_image, check_same_size

    if rectification not in RECTIFICATIONS:
        raise StereofxError(f"unknown rectification {rectification!r}; choose from {', '.join(RECTIFICATIONS)}")
    a = as_image(left, "left image", min_size=2)
    b = as_image(right, "right image", min_size=2)
    check_same_size(a, b)
    m, n = a.shape[:2]
    pl, pr = feature_pairs(a, b, n_features=n_features)
    pairs = len(pl)
    if pairs < max(8, min_pairs):
        raise StereofxError(f"self-calibration found only {pairs} feature pairs passing the ratio and "
                            f"cross-symmetry tests (need at least {max(8, min_pairs)}); the images may be "
                            f"textureless, too different, or not a stereo pair")
    F, mask = cv2.findFundamentalMat(pl, pr, cv2.USAC_MAGSAC, float(ransac_px), 0.999, 10000)
    if F is None or F.shape != (3, 3) or mask is None:
        raise StereofxError(f"self-calibration could not estimate a fundamental matrix from {pairs} pairs")
    inl = mask.ravel().astype(bool)
    ninl = int(inl.sum())
    if ninl < min_pairs:
        raise StereofxError(f"self-calibration found only {ninl} inlier pairs (of {pairs}); need at least {min_pairs}")
    if rectification == "hartley":
        h1, h2 = hartley_rectification(F, pl[inl], pr[inl], (m, n))
    else:
        h1, h2 = quasi_euclidean_rectification(pl[inl], pr[inl], (m, n))
    # One common affine map keeps the rectified base image framed like the original (same
    # centre, same area, rows kept horizontal): applied to both, rows stay aligned.
    corners = np.array([[0, 0], [n - 1, 0], [n - 1, m - 1], [0, m - 1]], np.float64)
    wc = _apply(h1, corners)
    if (wc[1, 0] - wc[0, 0]) < 0:  # Hartley's map may mirror the x axis: undo it for both
        flip = np.diag([-1.0, 1.0, 1.0])
        h1, h2, wc = flip @ h1, flip @ h2, wc * [-1, 1]
    if (wc[3, 1] - wc[0, 1]) < 0:
        flip = np.diag([1.0, -1.0, 1.0])
        h1, h2, wc = flip @ h1, flip @ h2, wc * [1, -1]
    d1, d2 = wc[2] - wc[0], wc[3] - wc[1]
    area = 0.5 * abs(d1[0] * d2[1] - d1[1] * d2[0])
    s = np.sqrt((n - 1) * (m - 1) / max(area, 1e-9))
    c_img = np.array([(n - 1) / 2, (m - 1) / 2])
    c_w = _apply(h1, c_img[None])[0]
    T = np.array([[s, 0, c_img[0] - s * c_w[0]], [0, s, c_img[1] - s * c_w[1]], [0, 0, 1.0]])
    h1, h2 = T @ h1, T @ h2
    ql, qr = _apply(h1, pl[inl]), _apply(h2, pr[inl])
    vertical = float(np.median(np.abs(ql[:, 1] - qr[:, 1])))
    # Rectification fixes rows, not the disparities' offset; move the match image horizontally
    # so the inliers' median disparity equals their median horizontal displacement in the
    # photos (exact for a pair that was nearly rectified), and further if needed so that
    # their disparities stay ≥ 0 (the matchers search 0 … D). Not more: a margin moves
    # far, textureless regions (sky) off the disparity a matcher gives them (issue 17: a
    # 2 px margin cost held-out landscapes 17 points of aligned bad-2.0).
    disp_in = ql[:, 0] - qr[:, 0]
    shift = float(np.median(pl[inl, 0] - pr[inl, 0]) - np.median(disp_in))
    lo, hi = np.percentile(disp_in + shift, [1, 99])
    if lo < 0.0:
        shift -= lo
        hi -= lo
    h2 = np.array([[1, 0, -shift], [0, 1, 0], [0, 0, 1.0]]) @ h2
    if max_disparity is None:
        max_disparity = int(np.ceil(max(16.0, 1.1 * hi + 4)))
    max_disparity = int(min(max_disparity, n - 1))
    # Rectify, match, and warp back.
    rl = cv2.warpPerspective(a, h1, (n, m), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    rr = cv2.warpPerspective(b, h2, (n, m), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inside = cv2.warpPerspective(np.ones((m, n), np.float32), h1, (n, m), flags=cv2.INTER_NEAREST,
                                 borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0.5
    rl, rr = np.maximum(rl, 0), np.maximum(rr, 0)
    rd = match(rl, rr, method=matcher, cost=cost, max_disparity=max_disparity, **match_options)
    rd = np.where(inside, rd, np.nan).astype(np.float32)
    back = cv2.warpPerspective(np.where(np.isfinite(rd), rd, -1.0).astype(np.float32), h1, (n, m),
                               flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                               borderValue=-1.0)
    back[back < 0] = np.nan
    return SelfCalibration(disparity=back.astype(np.float32), inliers=ninl, vertical_error_px=vertical, F=F,
                           H_left=h1, H_right=h2, pairs=pairs, max_disparity=max_disparity, rectified_left=rl,
                           rectified_right=rr, rectified_disparity=rd, shift_px=float(shift))
