"""PSNR on the 8-bit sRGB outputs: the one definition the synthetic references' noise floor,
the realism studies and the benchmarks share.

What is compared is what gets saved: linear RGB clipped to ``[0, 1]``, sRGB-encoded and
rounded to 8 bits. (:func:`evaluation.image_metrics.psnr` is the unquantised metric with
a choice of display or linear space; it lives above ``synth``, which needs this one.)

>>> import numpy as np
>>> a = np.full((4, 4, 3), 0.5, np.float32)
>>> psnr_8bit(a, a)
inf
>>> round(psnr_8bit(a, a + 0.01), 2)  # one code value apart everywhere: 20·log10(255)
48.13
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["quantise_8bit", "mse_8bit", "psnr_8bit", "psnr_of_mse"]


def quantise_8bit(image) -> np.ndarray:
    """Linear RGB → the 8-bit sRGB code values a PNG stores (float64, 0…255)."""
    from .color import linear_to_srgb

    return np.round(linear_to_srgb(np.clip(np.asarray(image, np.float64), 0, 1)) * 255.0)


def mse_8bit(a, b, mask=None) -> float:
    """Mean squared difference of the 8-bit outputs, as a fraction of 255² (NaN for an empty ``mask``)."""
    d = (quantise_8bit(a) - quantise_8bit(b)) ** 2
    if mask is not None:
        m = np.asarray(mask, bool)
        if not m.any():
            return float("nan")
        d = d[m]
    return float(np.mean(d)) / 255.0 ** 2


def psnr_8bit(a, b, mask=None) -> float:
    """PSNR (dB) between two linear images on their 8-bit sRGB outputs, over ``mask`` if given
    (``inf`` when the outputs are equal, NaN for an empty mask)."""
    return psnr_of_mse(mse_8bit(a, b, mask))


def psnr_of_mse(mse: float) -> float:
    """PSNR (dB) of a mean squared error given as a fraction of the peak²: ``−10·log10(mse)``,
    ``inf`` at 0, NaN for NaN."""
    if not math.isfinite(mse):
        return float("nan")
    return float("inf") if mse <= 0 else -10.0 * math.log10(mse)
