"""Colour conversions: sRGB ↔ linear, CIE L*a*b* (D65), HSV, luminance.

Domain/range: linear RGB is float, ≥ 0 (HDR may exceed 1); sRGB-encoded values are in
``[0, 1]``; L* in ``[0, 100]``; HSV hue in degrees ``[0, 360)``, saturation and value in
``[0, 1]`` (value may exceed 1 for HDR input). Formulas: IEC 61966-2-1 (sRGB), CIE 15
(L*a*b*, D65 white), thesis (3.6–3.10) for HSV.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "srgb_to_linear",
    "linear_to_srgb",
    "linear_to_srgb8",
    "rgb_to_xyz",
    "xyz_to_rgb",
    "rgb_to_lab",
    "lab_to_rgb",
    "rgb_to_hsv",
    "hsv_to_rgb",
    "luminance",
    "LUMINANCE_WEIGHTS",
]

#: Rec. 709 / sRGB weights of relative luminance Y from linear R, G, B (Python floats, so that
#: ``w * float32_array`` stays float32).
LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)

# Linear sRGB (Rec. 709 primaries, D65) to CIE XYZ.
_RGB_TO_XYZ = np.array(
    [[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750], [0.0193339, 0.1191920, 0.9503041]],
    dtype=np.float64,
)
_XYZ_TO_RGB = np.linalg.inv(_RGB_TO_XYZ)
_WHITE_D65 = _RGB_TO_XYZ.sum(axis=1)


def srgb_to_linear(encoded) -> np.ndarray:
    """Decode sRGB values in ``[0, 1]`` to linear light (IEC 61966-2-1).

    >>> float(srgb_to_linear(np.float32(0.5)))  # doctest: +ELLIPSIS
    0.214...
    """
    v = np.asarray(encoded)
    # float64 input (e.g. a decoding table) is decoded in float64; anything else in float32
    v = v.astype(np.float64 if v.dtype == np.float64 else np.float32, copy=False)
    return np.where(v <= 0.04045, v / 12.92, ((np.maximum(v, 0.04045) + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(linear) -> np.ndarray:
    """Encode linear light to sRGB; values above 1 are *not* clipped (clip before quantising)."""
    v = np.maximum(np.asarray(linear, dtype=np.float32), 0.0)
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * np.power(np.maximum(v, 0.0031308), 1 / 2.4) - 0.055).astype(
        np.float32
    )


def linear_to_srgb8(linear) -> np.ndarray:
    """Linear light → display image: clipped to [0, 1], sRGB-encoded, rounded to uint8."""
    return np.round(np.clip(linear_to_srgb(np.clip(linear, 0, 1)), 0, 1) * 255).astype(np.uint8)


def rgb_to_xyz(rgb) -> np.ndarray:
    """Linear RGB ``(..., 3)`` → CIE XYZ (D65, Y of white = 1)."""
    return (np.asarray(rgb, dtype=np.float64) @ _RGB_TO_XYZ.T).astype(np.float32)


def xyz_to_rgb(xyz) -> np.ndarray:
    """CIE XYZ → linear RGB (may leave the gamut; not clipped)."""
    return (np.asarray(xyz, dtype=np.float64) @ _XYZ_TO_RGB.T).astype(np.float32)


def _f_lab(t):
    d = 6 / 29
    return np.where(t > d**3, np.cbrt(t), t / (3 * d * d) + 4 / 29)


def _f_lab_inv(t):
    d = 6 / 29
    return np.where(t > d, t**3, 3 * d * d * (t - 4 / 29))


def rgb_to_lab(rgb) -> np.ndarray:
    """Linear RGB ``(..., 3)`` → CIE L*a*b* (D65). L* in ``[0, 100]`` for ``rgb`` in ``[0, 1]``."""
    xyz = np.asarray(rgb, dtype=np.float64) @ _RGB_TO_XYZ.T / _WHITE_D65
    f = _f_lab(xyz)
    lab = np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], axis=-1)
    return lab.astype(np.float32)


def lab_to_rgb(lab) -> np.ndarray:
    """CIE L*a*b* (D65) → linear RGB."""
    lab = np.asarray(lab, dtype=np.float64)
    fy = (lab[..., 0] + 16) / 116
    fx = fy + lab[..., 1] / 500
    fz = fy - lab[..., 2] / 200
    xyz = np.stack([_f_lab_inv(fx), _f_lab_inv(fy), _f_lab_inv(fz)], axis=-1) * _WHITE_D65
    return (xyz @ _XYZ_TO_RGB.T).astype(np.float32)


def rgb_to_hsv(rgb) -> np.ndarray:
    """RGB ``(..., 3)`` → HSV (thesis 3.6–3.10): hue in degrees ``[0, 360)``, S and V.

    Hue is 0 for grey pixels (undefined hue); S = (max − min)/max, V = max.
    """
    rgb = np.asarray(rgb, dtype=np.float32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mx = rgb.max(axis=-1)
    mn = rgb.min(axis=-1)
    c = mx - mn
    safe = np.where(c > 0, c, 1.0)
    h = np.where(
        mx == r, ((g - b) / safe) % 6.0, np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0)
    ) * 60.0
    h = np.where(c > 0, h, 0.0) % 360.0
    s = np.where(mx > 0, c / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([h, s, mx], axis=-1).astype(np.float32)


def hsv_to_rgb(hsv) -> np.ndarray:
    """HSV (hue in degrees) → RGB."""
    hsv = np.asarray(hsv, dtype=np.float32)
    h, s, v = hsv[..., 0] % 360.0, hsv[..., 1], hsv[..., 2]
    c = v * s
    hp = h / 60.0
    x = c * (1 - np.abs(hp % 2 - 1))
    z = np.zeros_like(c)
    sector = np.floor(hp).astype(int) % 6
    choices_r = [c, x, z, z, x, c]
    choices_g = [x, c, c, x, z, z]
    choices_b = [z, z, x, c, c, x]
    r = np.choose(sector, choices_r)
    g = np.choose(sector, choices_g)
    b = np.choose(sector, choices_b)
    m = v - c
    return np.stack([r + m, g + m, b + m], axis=-1).astype(np.float32)


def luminance(rgb) -> np.ndarray:
    """Relative luminance Y of linear RGB (Rec. 709 weights), shape ``rgb.shape[:-1]``."""
    rgb = np.asarray(rgb, dtype=np.float32)
    wr, wg, wb = LUMINANCE_WEIGHTS
    return (wr * rgb[..., 0] + wg * rgb[..., 1] + wb * rgb[..., 2]).astype(np.float32)


def reexposed(image, reference):
    """``image`` scaled so that its median luminance is ``reference``'s: a camera's metering of a scene
    whose light changed (the physical fog's ``exposure="auto"``: a dense fog under a thick layer takes
    most of the daylight). The medians over every 4th pixel in each direction (memory at 12 Mpx); a
    float32 ``image`` is scaled in place. Unchanged when either median is 0 (nothing to meter)."""
    def median_luma(a):
        return float(np.median(luminance(np.asarray(a)[::4, ::4])))

    y_out, y_ref = median_luma(image), median_luma(reference)
    if not (y_out > 0 and y_ref > 0):
        return image
    out = image if isinstance(image, np.ndarray) and image.dtype == np.float32 else np.asarray(image, np.float32)
    out *= np.float32(y_ref / y_out)
    return out
