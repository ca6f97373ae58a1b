"""Argument checks shared by every module, raising :class:`~reference.errors.StereofxError`.

They convert where conversion is safe (any real dtype to float32, grey to RGB where asked)
and refuse where it is not (wrong rank, mismatched sizes, NaN in an image).
"""

from __future__ import annotations

import numpy as np

from .errors import StereofxError

__all__ = [
    "as_image",
    "as_disparity",
    "as_mask",
    "check_same_size",
    "size_text",
    "positive",
    "in_range",
    "check_pixels",
    "blur_sigma",
    "DEFAULT_MAX_PIXELS",
]


def size_text(shape) -> str:
    """``(rows, cols, ...)`` → ``"cols×rows"``, the way people name image sizes."""
    return f"{shape[1]}×{shape[0]}"


def as_image(image, name: str = "image", *, allow_gray: bool = False, min_size: int = 1) -> np.ndarray:
    """Return ``image`` as a C-contiguous float32 ``(M, N, 3)`` array (or ``(M, N)`` grey).

    Refuses non-numeric data, wrong ranks, NaN/inf and negative values (images are
    linear light ≥ 0; HDR values above 1 are fine).
    """
    a = np.asarray(image)
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise StereofxError(f"{name} must be a numeric array, got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim == 2 and not allow_gray:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim == 3 and a.shape[2] == 4:
        a = a[..., :3]
    if not ((a.ndim == 3 and a.shape[2] == 3) or (a.ndim == 2 and allow_gray)):
        want = "(M, N, 3) or (M, N)" if allow_gray else "(M, N, 3)"
        raise StereofxError(f"{name} must have shape {want}, got {a.shape}")
    if a.shape[0] < min_size or a.shape[1] < min_size:
        raise StereofxError(f"{name} must be at least {min_size}×{min_size} pixels, got {size_text(a.shape)}")
    if np.issubdtype(a.dtype, np.integer) or a.dtype == bool:
        a = a.astype(np.float32)
        if np.issubdtype(np.asarray(image).dtype, np.integer):
            a /= float(np.iinfo(np.asarray(image).dtype).max)
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(a).all():
        bad = int((~np.isfinite(a)).sum())
        raise StereofxError(f"{name} contains {bad} NaN or infinite values; images must be finite")
    if (a < 0).any():
        raise StereofxError(f"{name} contains negative values (min {float(a.min()):.3g}); images are linear light ≥ 0")
    return a


def as_disparity(disparity, name: str = "disparity", *, shape=None) -> np.ndarray:
    """Return ``disparity`` as float32 ``(M, N)``; NaN marks invalid, ``±inf`` become NaN."""
    d = np.asarray(disparity)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise StereofxError(f"{name} must have shape (M, N), got {d.shape}")
    if not np.issubdtype(d.dtype, np.number):
        raise StereofxError(f"{name} must be numeric, got dtype {d.dtype}")
    d = np.array(d, dtype=np.float32, copy=True)
    d[~np.isfinite(d)] = np.nan
    if shape is not None and d.shape != tuple(shape[:2]):
        raise StereofxError(f"{name} is {size_text(d.shape)} but the image is {size_text(shape)}")
    return d


def as_mask(mask, name: str = "mask", *, shape=None) -> np.ndarray:
    """Return a float32 ``(M, N)`` mask in ``[0, 1]`` (8/16-bit integers are scaled)."""
    m = np.asarray(mask)
    if m.ndim == 3:
        m = m[..., 0]
    if m.ndim != 2:
        raise StereofxError(f"{name} must have shape (M, N), got {m.shape}")
    if m.dtype == bool:
        m = m.astype(np.float32)
    elif np.issubdtype(m.dtype, np.integer):
        m = m.astype(np.float32) / float(np.iinfo(m.dtype).max)
    else:
        m = np.asarray(m, dtype=np.float32)
    if not np.isfinite(m).all():
        raise StereofxError(f"{name} contains NaN or infinite values")
    if shape is not None and m.shape != tuple(shape[:2]):
        raise StereofxError(f"{name} is {size_text(m.shape)} but the image is {size_text(shape)}")
    return np.clip(m, 0.0, 1.0)


def check_same_size(a, b, name_a: str = "left image", name_b: str = "right image") -> None:
    """Raise unless ``a`` and ``b`` have the same rows and columns."""
    if tuple(a.shape[:2]) != tuple(b.shape[:2]):
        raise StereofxError(f"{name_b} is {size_text(b.shape)} but {name_a} is {size_text(a.shape)}")


def positive(value, name: str, *, allow_zero: bool = False) -> float:
    """Return ``float(value)`` if it is finite and > 0 (≥ 0 with ``allow_zero``)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise StereofxError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise StereofxError(f"{name} must be {'≥' if allow_zero else '>'} 0, got {value!r}")
    return v


def in_range(value, name: str, low: float, high: float) -> float:
    """Return ``float(value)`` if ``low ≤ value ≤ high``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise StereofxError(f"{name} must be a number, got {value!r}") from None
    if not (low <= v <= high):
        raise StereofxError(f"{name} must be in [{low}, {high}], got {value!r}")
    return v


#: Largest image (width × height) read by default: above a 61 Mpx full-frame sensor, well below
#: what decoding alone would need gigabytes for. ``--max-pixels`` (``max_pixels=``) raises it.
DEFAULT_MAX_PIXELS = 64_000_000


def check_pixels(width: int, height: int, name: str, max_pixels: int | None = None) -> None:
    """Refuse a ``width × height`` image over ``max_pixels`` (default :data:`DEFAULT_MAX_PIXELS`).

    Called with the size read from a file's header, before anything is decoded or allocated.
    """
    limit = DEFAULT_MAX_PIXELS if max_pixels is None else int(max_pixels)
    w, h = int(width), int(height)
    if w <= 0 or h <= 0:
        raise StereofxError(f"{name}: the header declares an empty {w}×{h} image")
    if w * h > limit:
        raise StereofxError(f"{name} is {w}×{h} = {w * h / 1e6:.1f} Mpx, over the limit of {limit / 1e6:g} Mpx "
                            f"(raise it with --max-pixels N)")


def blur_sigma(sigma, shape, name: str = "sigma_px") -> float:
    """Return a blur σ in pixels if it is finite, > 0 and at most 4× the image's longer side.

    A Gaussian that wide is a flat colour already; a larger one only costs memory (its
    kernel grows with σ)."""
    s = positive(sigma, name)
    top = 4.0 * max(int(shape[0]), int(shape[1]), 1)
    if s > top:
        raise StereofxError(f"{name} {s:g} px is more than 4× the image's longer side ({top:g} px); "
                            "a blur that wide is a flat colour")
    return s
