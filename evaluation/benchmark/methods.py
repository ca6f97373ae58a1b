"""The matchers and refinement strategies a benchmark run can use, and the selection of those asked for."""

from __future__ import annotations

import numpy as np

from reference.errors import StereofxError


RAW = "none"  # the refiner name for "raw matcher output, unrefined"


def _fallback_match(left, right, *, max_disparity: int, **_):
    """OpenCV SGBM (Hirschmüller 2008) with its usual settings: used only while
    :mod:`reference.stereo` has no matcher registry."""
    import cv2

    from reference.color import linear_to_srgb

    g = lambda im: (np.clip(linear_to_srgb(im.mean(axis=2)), 0, 1) * 255).astype(np.uint8)  # noqa: E731
    nd = int(np.ceil(max(16, max_disparity) / 16.0) * 16)
    sg = cv2.StereoSGBM_create(minDisparity=0, numDisparities=nd, blockSize=5, P1=8 * 25, P2=32 * 25,
                               uniquenessRatio=10, disp12MaxDiff=1, mode=cv2.STEREO_SGBM_MODE_SGBM)
    d = sg.compute(g(left), g(right)).astype(np.float32) / 16.0
    d[d < 0] = np.nan
    return d


def available_matchers() -> dict:
    """``{name: callable(left, right, *, max_disparity)}``: the registry of :mod:`reference.stereo`,
    or an OpenCV SGBM fallback named ``opencv-sgbm`` while that registry does not exist."""
    try:
        from reference.stereo import MATCHERS, match  # noqa: F401
    except ImportError:
        return {"opencv-sgbm": _fallback_match}
    out, seen = {}, []
    for name, fn in MATCHERS.items():
        if any(fn is f for f in seen):
            continue  # an alias ("default" = the default matcher): run it once, under its own name
        seen.append(fn)
        out[name] = (lambda n: (lambda left, right, *, max_disparity, **kw: match(left, right, method=n,
                                                                                  max_disparity=max_disparity, **kw)))(name)
    return out


def available_refiners() -> list[str]:
    """Names of :data:`reference.refine.REFINERS` (``none``, the raw disparity, comes first)."""
    try:
        from reference.refine import REFINERS
    except ImportError:
        return [RAW]
    return [RAW] + [n for n in REFINERS if n != RAW]


def _select(requested, available, what):
    if requested is None or list(requested) == ["all"]:
        return list(available)
    bad = [r for r in requested if r not in available]
    if bad:
        raise StereofxError(f"unknown {what} {bad[0]!r}; choose from {', '.join(available)}")
    return list(requested)
