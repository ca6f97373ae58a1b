"""Image-difference metrics for effect outputs: PSNR, SSIM, CIEDE2000 and FLIP.

All functions take two linear-light float RGB images ``(M, N, 3)`` (the project's
convention) and compare them **as displayed**: clipped to ``[0, 1]`` and sRGB-encoded,
because effects are judged on screen and the physically rendered references are
exposed for display the same way (the ``im0.png`` of a scene folder). Pass
``space="linear"`` to compare the linear values instead (PSNR/SSIM only).

* PSNR: ``10·log10(peak² / MSE)`` over all pixels and channels, ``peak = 1``; identical
  images give ``inf``.
* SSIM: Wang et al. 2004 (IEEE TIP 13(4)), scikit-image's implementation with a
  Gaussian window (σ = 1.5), the paper's K1/K2, channel-wise mean.
* CIEDE2000 (Sharma et al. 2005), mean ΔE00 over pixels, on CIE L*a*b* (D65) from
  :mod:`reference.color`.
* FLIP (Andersson et al. 2020, "FLIP: A Difference Evaluator for Alternating Images"),
  mean LDR-FLIP from NVIDIA's ``flip-evaluator`` package at 67 pixels per degree.
"""

from __future__ import annotations

import numpy as np

from reference.errors import StereofxError
from reference.validation import size_text

__all__ = ["psnr", "ssim", "ciede2000", "flip", "image_metrics", "IMAGE_METRICS", "HIGHER_IS_BETTER"]

IMAGE_METRICS = ("psnr", "ssim", "ciede2000", "flip")
HIGHER_IS_BETTER = {"psnr": True, "ssim": True, "ciede2000": False, "flip": False}


def _pair(a, b):
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if b.ndim == 2:
        b = np.repeat(b[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] != 3:
        raise StereofxError(f"image must be (M, N, 3), got {a.shape}")
    if a.shape != b.shape:
        raise StereofxError(f"test image is {size_text(b.shape)} but the reference is {size_text(a.shape)}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise StereofxError("images to compare contain NaN or infinite values")
    return a, b


def _display(a):
    from reference.color import linear_to_srgb

    return np.clip(linear_to_srgb(np.clip(a, 0.0, 1.0)), 0.0, 1.0).astype(np.float32)


def _space(a, b, space):
    if space == "display":
        return _display(a), _display(b)
    if space == "linear":
        return a, b
    raise StereofxError(f"space must be 'display' or 'linear', got {space!r}")


def psnr(reference, test, *, space: str = "display", peak: float | None = None) -> float:
    """Peak signal-to-noise ratio in dB (``inf`` for identical images).

    ``peak`` defaults to 1 (display space) or the reference's maximum (linear space).
    """
    a, b = _space(*_pair(reference, test), space)
    if peak is None:
        peak = 1.0 if space == "display" else float(max(a.max(), 1e-12))
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    if mse == 0.0:
        return float("inf")
    return float(10.0 * np.log10(peak * peak / mse))


def ssim(reference, test, *, space: str = "display") -> float:
    """Structural similarity (Wang et al. 2004), mean over pixels and channels, in ``[-1, 1]``."""
    from skimage.metrics import structural_similarity

    a, b = _space(*_pair(reference, test), space)
    if min(a.shape[:2]) < 7:
        raise StereofxError(f"SSIM needs images of at least 7×7 pixels, got {size_text(a.shape)}")
    rng = 1.0 if space == "display" else float(max(a.max() - a.min(), 1e-12))
    return float(structural_similarity(a, b, channel_axis=2, data_range=rng, gaussian_weights=True, sigma=1.5,
                                       use_sample_covariance=False))


def ciede2000(reference, test) -> float:
    """Mean CIEDE2000 colour difference ΔE00 between the displayed images."""
    from skimage.color import deltaE_ciede2000

    from reference.color import rgb_to_lab

    a, b = _pair(reference, test)
    la = rgb_to_lab(np.clip(a, 0.0, 1.0))
    lb = rgb_to_lab(np.clip(b, 0.0, 1.0))
    return float(np.mean(deltaE_ciede2000(la, lb, channel_axis=-1)))


def flip(reference, test, *, ppd: float = 67.0) -> float:
    """Mean LDR-FLIP error in ``[0, 1]`` (0 = indistinguishable when flipped between)."""
    import flip_evaluator

    a, b = _pair(reference, test)
    da = np.ascontiguousarray(_display(a))
    db = np.ascontiguousarray(_display(b))
    _, mean, _ = flip_evaluator.evaluate(da, db, "LDR", inputsRGB=True, applyMagma=False, computeMeanError=True,
                                         parameters={"ppd": float(ppd)})
    return float(mean)


def image_metrics(reference, test, *, metrics=IMAGE_METRICS) -> dict:
    """All (or the named) image metrics of ``test`` against ``reference`` as a dict."""
    funcs = {"psnr": psnr, "ssim": ssim, "ciede2000": ciede2000, "flip": flip}
    unknown = [m for m in metrics if m not in funcs]
    if unknown:
        raise StereofxError(f"unknown image metric {unknown[0]!r}; choose from {', '.join(funcs)}")
    return {m: funcs[m](reference, test) for m in metrics}
