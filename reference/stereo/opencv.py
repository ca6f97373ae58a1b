"""OpenCV's StereoSGBM (all four modes) behind the project's disparity convention.

OpenCV returns int16 disparities scaled by 16, marks invalid pixels with
``(minDisparity − 1)·16`` and leaves a band of ``numDisparities`` columns at the left
border invalid; its ``numDisparities`` must be a multiple of 16. This wrapper converts
the images to 8-bit sRGB (what SGBM expects), rounds the range up to a multiple of 16,
divides by 16 and turns every invalid value, and the left band, into NaN.

Parameters follow the OpenCV documentation's recommendation for ``P1``/``P2``
(``8·cn·w²`` and ``32·cn·w²``, ``cn`` channels, ``w`` block size).

Reference: H. Hirschmüller, TPAMI 2008; OpenCV ``cv::StereoSGBM``.
"""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError

__all__ = ["opencv_sgbm", "MODES"]

#: matcher name suffix → OpenCV mode attribute.
MODES = {"sgbm": "STEREO_SGBM_MODE_SGBM", "sgbm-3way": "STEREO_SGBM_MODE_SGBM_3WAY", "hh": "STEREO_SGBM_MODE_HH",
         "hh4": "STEREO_SGBM_MODE_HH4"}


def _to_u8(image) -> np.ndarray:
    from ..color import linear_to_srgb
    from ..validation import as_image

    a = as_image(image, allow_gray=True)
    enc = linear_to_srgb(np.minimum(a, 1.0))
    u8 = np.round(enc * 255.0).astype(np.uint8)
    if u8.ndim == 3:
        u8 = np.ascontiguousarray(u8[..., ::-1])  # RGB → BGR at the OpenCV boundary
    return u8


def opencv_sgbm(left, right, *, max_disparity: int = 64, mode: str = "sgbm", block_size: int = 5, p1=None, p2=None,
                uniqueness: int = 10, speckle_size: int = 100, speckle_range: int = 2, disp12_max_diff: int = 1,
                pre_filter_cap: int = 63, gray: bool = False, cost=None) -> np.ndarray:
    """Disparity from OpenCV StereoSGBM in the project's convention.

    Parameters
    ----------
    left, right : (M, N, 3) float32 linear RGB
    max_disparity : int
        Largest disparity wanted; OpenCV searches ``0 … numDisparities − 1`` with
        ``numDisparities`` the next multiple of 16 above ``max_disparity``.
    mode : {"sgbm", "sgbm-3way", "hh", "hh4"}
        ``MODE_SGBM`` (5 paths), ``MODE_SGBM_3WAY`` (faster 5-path variant), ``MODE_HH``
        (full 8 paths), ``MODE_HH4`` (4 paths).
    block_size : int
        Odd matching block size.
    p1, p2 : int, optional
        Penalties; default ``8·cn·w²`` and ``32·cn·w²``.
    uniqueness, speckle_size, speckle_range, disp12_max_diff, pre_filter_cap : int
        OpenCV's parameters of the same meaning.
    gray : bool
        Match on grey instead of colour.
    cost : None
        OpenCV has its own cost (Birchfield–Tomasi on Sobel-prefiltered images); any
        other value raises.

    Returns
    -------
    (M, N) float32
        Disparity, NaN invalid (including OpenCV's left band).
    """
    import cv2

    if cost not in (None, "opencv", "bt"):
        raise StereofxError(f"OpenCV SGBM uses its own cost; cost must be None, got {cost!r}")
    if mode not in MODES:
        raise StereofxError(f"unknown OpenCV SGBM mode {mode!r}; choose from {', '.join(MODES)}")
    if block_size < 1 or block_size % 2 == 0:
        raise StereofxError(f"block_size must be an odd number ≥ 1, got {block_size!r}")
    a, b = _to_u8(left), _to_u8(right)
    if a.shape != b.shape:
        from ..validation import size_text

        raise StereofxError(f"right image is {size_text(b.shape)} but left image is {size_text(a.shape)}")
    if gray and a.ndim == 3:
        a, b = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY), cv2.cvtColor(b, cv2.COLOR_BGR2GRAY)
    n = a.shape[1]
    if not (0 < int(max_disparity) < n):
        raise StereofxError(f"max_disparity must be in [1, image width − 1 = {n - 1}], got {max_disparity!r}")
    num = int(np.ceil((int(max_disparity) + 1) / 16.0) * 16)
    cn = 1 if a.ndim == 2 else 3
    p1 = 8 * cn * block_size**2 if p1 is None else int(p1)
    p2 = 32 * cn * block_size**2 if p2 is None else int(p2)
    matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num, blockSize=block_size, P1=p1, P2=p2,
                                    disp12MaxDiff=disp12_max_diff, preFilterCap=pre_filter_cap,
                                    uniquenessRatio=uniqueness, speckleWindowSize=speckle_size,
                                    speckleRange=speckle_range, mode=getattr(cv2, MODES[mode]))
    raw = matcher.compute(a, b)
    d = raw.astype(np.float32) / 16.0
    d[raw < 0] = np.nan
    d[:, : min(num, n)] = np.nan  # OpenCV's left band (it marks x < numDisparities invalid; keep that explicit)
    return d
