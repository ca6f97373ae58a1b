"""Helpers shared by the refinement strategies (not public API)."""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError
from ..validation import as_disparity, as_image, check_same_size


def inputs(disparity, image, *, need_image: bool = True):
    """Validate ``(disparity, image)`` → float32 copies; image may be None when not needed."""
    d = as_disparity(disparity)
    if image is None:
        if need_image:
            raise StereofxError("image is required by this refinement method (the base image, (M, N, 3))")
        return d, None
    img = as_image(image)
    check_same_size(img, d, "image", "disparity")
    return d, img


def guide_of(image) -> np.ndarray:
    """The colour guide used by edge-aware filters: sRGB-encoded values clipped to ``[0, 1]``.

    The thesis filters 8-bit encoded photos; encoded values make colour distances roughly
    perceptual, so edges in shadows count as much as edges in highlights.
    """
    from ..color import linear_to_srgb

    return np.ascontiguousarray(np.clip(linear_to_srgb(np.minimum(image, 1.0)), 0.0, 1.0), dtype=np.float32)


def finish(d: np.ndarray) -> np.ndarray:
    """Guarantee the dense-output contract: remaining NaN → scanline background fill."""
    from .scanline import scanline_fill

    d = np.asarray(d, dtype=np.float32)
    if np.isfinite(d).all():
        return d
    return scanline_fill(d)




def int_option(value, name: str, *, low: int = 0) -> int:
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise StereofxError(f"{name} must be an integer ≥ {low}, got {value!r}") from None
    if v != float(value) or v < low:
        raise StereofxError(f"{name} must be an integer ≥ {low}, got {value!r}")
    return v
