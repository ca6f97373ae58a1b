"""Preview images of the editor: the preview's size and its JPEG/PNG encodings."""

from __future__ import annotations

import math

import numpy as np

from reference.errors import StereofxError


def preview_scale(width: int, height: int, max_pixels: int) -> float:
    """Factor ≤ 1 that brings a ``width × height`` image to at most ``max_pixels``."""
    return min(1.0, math.sqrt(max_pixels / float(width * height)))


def encode_jpeg(rgb8: np.ndarray, quality: int = 88) -> bytes:
    import cv2

    # cvtColor is a vectorised pass; a numpy channel flip + copy costs more than the encoding itself
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb8, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise StereofxError("could not encode the preview")
    return buf.tobytes()


def encode_png(img: np.ndarray) -> bytes:
    import cv2

    a = np.ascontiguousarray(img[..., ::-1] if img.ndim == 3 and img.shape[2] == 3 else
                             (img[..., [2, 1, 0, 3]] if img.ndim == 3 else img))
    ok, buf = cv2.imencode(".png", a, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise StereofxError("could not encode the preview")
    return buf.tobytes()


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    from reference.color import linear_to_srgb8

    return linear_to_srgb8(linear)
