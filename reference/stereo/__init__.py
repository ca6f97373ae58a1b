"""Stereo matching (SPEC §1, thesis §3.2): data costs, SGM, iSGM, OpenCV SGBM, self-calibration.

Every matcher maps a rectified pair (linear float32 RGB, left = base) to a float32
disparity ``(M, N)`` in pixels with ``x_right = x_left − d`` and **NaN for invalid**
(occluded, inconsistent, ambiguous, or no match point in the right image).

>>> import numpy as np
>>> from reference.stereo import match, MATCHERS
>>> sorted(MATCHERS)[:3]
['default', 'isgm', 'opencv-hh']

Registry :data:`MATCHERS` (name → function), dispatcher :func:`match`; data costs
:data:`COSTS` and :func:`cost_volume`; :func:`self_calibrate` for unrectified pairs.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from ..errors import StereofxError
from .costs import COSTS, cost_volume

__all__ = ["match", "MATCHERS", "DEFAULT_MATCHER", "COSTS", "cost_volume", "self_calibrate", "SelfCalibration",
           "matcher_names", "SUBPIXEL_PRECISION_PX"]

#: the default matcher's sub-pixel precision (px): RMS error 0.24 px (robust σ 0.21) over the pixels within
#: 1 px of the ground truth, on Middlebury Motorcycle (skimage.data.stereo_motorcycle) at full and half
#: size; what an effect that reads the depth's local shape (the physical fog's normals) should expect
SUBPIXEL_PRECISION_PX = 0.25


def _sgm(left, right, *, cost=None, max_disparity=64, **options):
    from .sgm import sgm

    return sgm(left, right, cost=cost or "census", max_disparity=max_disparity, **options)


def _isgm(left, right, *, cost=None, max_disparity=64, **options):
    from .isgm import isgm

    return isgm(left, right, cost=cost or "census", max_disparity=max_disparity, **options)


def _opencv(left, right, *, cost=None, max_disparity=64, mode="sgbm", **options):
    from .opencv import opencv_sgbm

    return opencv_sgbm(left, right, cost=cost, max_disparity=max_disparity, mode=mode, **options)


#: The matcher "default" stands for (the best one measured in benchmarks/results/stereo.md).
DEFAULT_MATCHER = "sgm"

#: name → ``f(left, right, *, cost=None, max_disparity=64, **options) -> (M, N) float32``.
MATCHERS = {
    "sgm": _sgm,
    "sgm4": partial(_sgm, paths=4),
    "isgm": _isgm,
    "opencv-sgbm": partial(_opencv, mode="sgbm"),
    "opencv-sgbm-3way": partial(_opencv, mode="sgbm-3way"),
    "opencv-hh": partial(_opencv, mode="hh"),
    "opencv-hh4": partial(_opencv, mode="hh4"),
}
MATCHERS["default"] = MATCHERS[DEFAULT_MATCHER]


def matcher_names() -> list[str]:
    """Valid ``method`` names for :func:`match`."""
    return sorted(MATCHERS)


def match(left, right, *, method: str = "default", cost: str | None = None, max_disparity: int = 64,
          scale: float = 1.0, **options) -> np.ndarray:
    """Disparity of a rectified stereo pair with a named matcher.

    Parameters
    ----------
    left, right : array_like, shape (M, N, 3)
        Rectified pair, linear RGB ≥ 0 (grey ``(M, N)`` accepted); ``left`` is the base image.
    method : str
        A name from :data:`MATCHERS` (``"default"`` = :data:`DEFAULT_MATCHER`).
    cost : str, optional
        Data cost for our matchers (:data:`COSTS`: ssd, zssd, zncc, census; default census).
        OpenCV matchers have their own cost and accept only ``None``.
    max_disparity : int
        Largest disparity searched (labels ``0 … max_disparity``), ``1 ≤ max_disparity < N``.
    scale : float
        In ``(0, 1]``: match the pair downscaled by ``scale`` (area averaging, range
        ``ceil(max_disparity·scale)``) and bring the disparity back to full size with a
        joint bilateral upsampling guided by the full-resolution left image
        (:func:`reference.stereo.upsample.upsample_disparity`), values × ``1/scale``.
        A fast, small-memory preview of a big pair.
    **options
        Passed to the matcher (e.g. ``paths=4``, ``p2=…``, ``uniqueness=…``; see
        :func:`reference.stereo.sgm.sgm`, :func:`reference.stereo.isgm.isgm`,
        :func:`reference.stereo.opencv.opencv_sgbm`).

    Returns
    -------
    ndarray, float32, shape (M, N)
        Disparity in pixels (``x_right = x_left − d``), NaN invalid.
    """
    from ..validation import as_image, check_same_size

    if method not in MATCHERS:
        raise StereofxError(f"unknown matcher {method!r}; choose from {', '.join(matcher_names())}")
    if cost is not None and cost not in COSTS and not method.startswith("opencv"):
        raise StereofxError(f"unknown cost {cost!r}; choose from {', '.join(sorted(COSTS))}")
    a = as_image(left, "left image", min_size=2)
    b = as_image(right, "right image", min_size=2)
    check_same_size(a, b)
    n = a.shape[1]
    try:
        dmax = int(max_disparity)
    except (TypeError, ValueError):
        raise StereofxError(f"max_disparity must be an integer, got {max_disparity!r}") from None
    if dmax != max_disparity or not (1 <= dmax < n):
        raise StereofxError(f"max_disparity must be an integer between 1 and the image width − 1 ({n - 1}), "
                            f"got {max_disparity!r}")
    try:
        sc = float(scale)
    except (TypeError, ValueError):
        raise StereofxError(f"scale must be a number in (0, 1], got {scale!r}") from None
    if not (0 < sc <= 1):
        raise StereofxError(f"scale must be in (0, 1] (0.5 matches at half size), got {scale!r}")
    try:
        if sc < 1:
            return _match_scaled(a, b, method=method, cost=cost, max_disparity=dmax, scale=sc, **options)
        return MATCHERS[method](a, b, cost=cost, max_disparity=dmax, **options)
    except TypeError as exc:
        if "unexpected keyword" in str(exc):
            bad = str(exc).split("argument")[-1].strip()
            raise StereofxError(f"matcher {method!r} has no option {bad}") from None
        raise


def _match_scaled(a, b, *, method, cost, max_disparity, scale, **options):
    """Match at ``scale`` times the size, then guided upsampling to full size (see :func:`match`)."""
    import cv2

    from .costs import to_gray
    from .upsample import upsample_disparity

    m, n = a.shape[:2]
    ns, ms = max(2, int(round(n * scale))), max(2, int(round(m * scale)))
    dlow = int(np.ceil(max_disparity * ns / n))
    if not (1 <= dlow < ns):
        raise StereofxError(f"--scale {scale:g} leaves a {ns}×{ms} pair, too small for {max_disparity} disparities")
    sa = cv2.resize(a, (ns, ms), interpolation=cv2.INTER_AREA)
    sb = cv2.resize(b, (ns, ms), interpolation=cv2.INTER_AREA)
    del b
    if not method.startswith("opencv") and options.get("radius") is None:
        # the cost window keeps its footprint in full-resolution pixels (5×5 → 3×3 at half size)
        from .costs import DEFAULT_RADIUS

        ry, rx = DEFAULT_RADIUS[cost or "census"]
        options = dict(options, radius=(max(1, round(ry * scale)), max(1, round(rx * scale))))
    low = MATCHERS[method](sa, sb, cost=cost, max_disparity=dlow, **options)
    guide = to_gray(a, "left image")
    d = upsample_disparity(low, guide, guide_low=to_gray(sa, "left image"))
    d[d > max_disparity] = np.nan  # the low-resolution range, rounded up, may reach past the asked one
    return d


def __getattr__(name):
    if name in ("self_calibrate", "SelfCalibration"):
        from . import selfcalib

        return getattr(selfcalib, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
