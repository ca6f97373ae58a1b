"""numba kernels for the fog renderer.

The transmittance ``exp(−ρ·g·T·M)`` is computed with numpy's SIMD ``exp`` (several times
faster than numba's scalar ``expf``); the arc and the mix are then one fused parallel
pass over the image here.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(inline="always")
def _arc(tv, lut, n, n1):
    f = min(max(tv, np.float32(0.0)), np.float32(1.0)) * n1
    i = min(int(f), n - 2)
    fr = f - np.float32(i)
    return lut[i] + fr * (lut[i + 1] - lut[i])


@njit(parallel=True, cache=True)
def mix_kernel(image, blur, tau, lut, use_lut, air, omega, out):
    """``out = C + τ̂·(I − C)``, ``C = (air + ω·blur)/(1 + ω)``, ``τ̂ = lut(τ)`` or ``τ``.

    ``blur`` is not read when ``omega == 0``, ``lut`` (the arc sampled evenly on
    ``[0, 1]``, linearly interpolated) only with ``use_lut``.
    """
    h, w = tau.shape
    inv = np.float32(1.0 / (1.0 + omega))
    a0 = np.float32(air[0] / (1.0 + omega))
    a1 = np.float32(air[1] / (1.0 + omega))
    a2 = np.float32(air[2] / (1.0 + omega))
    wb = np.float32(omega) * inv
    use_blur = omega != 0
    n = lut.shape[0]
    n1 = np.float32(n - 1)
    for y in prange(h):
        for x in range(w):
            t = tau[y, x]
            if use_lut:
                t = _arc(t, lut, n, n1)
            if use_blur:
                c0 = a0 + wb * blur[y, x, 0]
                c1 = a1 + wb * blur[y, x, 1]
                c2 = a2 + wb * blur[y, x, 2]
            else:
                c0 = a0
                c1 = a1
                c2 = a2
            out[y, x, 0] = c0 + t * (image[y, x, 0] - c0)
            out[y, x, 1] = c1 + t * (image[y, x, 1] - c1)
            out[y, x, 2] = c2 + t * (image[y, x, 2] - c2)
    return out


@njit(parallel=True, cache=True)
def arc_kernel(tau, lut):
    """Apply the arc LUT to ``tau`` in place."""
    h, w = tau.shape
    n = lut.shape[0]
    n1 = np.float32(n - 1)
    for y in prange(h):
        for x in range(w):
            tau[y, x] = _arc(tau[y, x], lut, n, n1)
    return tau


@njit(parallel=True, cache=True)
def mix_kernel_u8(image, blur, tau, lut, use_lut, air, omega, encode, out):
    """As :func:`mix_kernel`, but clipped to ``[0, 1]`` and written as 8-bit through ``encode``.

    ``encode`` maps ``round(v·(len−1))`` to the 8-bit code (the sRGB curve for linear
    mixing, the identity ramp when the mix already happened on encoded values).
    """
    h, w = tau.shape
    inv = np.float32(1.0 / (1.0 + omega))
    a0 = np.float32(air[0] / (1.0 + omega))
    a1 = np.float32(air[1] / (1.0 + omega))
    a2 = np.float32(air[2] / (1.0 + omega))
    wb = np.float32(omega) * inv
    use_blur = omega != 0
    n = lut.shape[0]
    n1 = np.float32(n - 1)
    m1 = np.float32(encode.shape[0] - 1)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    half = np.float32(0.5)
    for y in prange(h):
        for x in range(w):
            t = tau[y, x]
            if use_lut:
                t = _arc(t, lut, n, n1)
            if use_blur:
                c0 = a0 + wb * blur[y, x, 0]
                c1 = a1 + wb * blur[y, x, 1]
                c2 = a2 + wb * blur[y, x, 2]
            else:
                c0 = a0
                c1 = a1
                c2 = a2
            v0 = min(max(c0 + t * (image[y, x, 0] - c0), zero), one)
            v1 = min(max(c1 + t * (image[y, x, 1] - c1), zero), one)
            v2 = min(max(c2 + t * (image[y, x, 2] - c2), zero), one)
            out[y, x, 0] = encode[int(v0 * m1 + half)]
            out[y, x, 1] = encode[int(v1 * m1 + half)]
            out[y, x, 2] = encode[int(v2 * m1 + half)]
    return out


@njit(parallel=True, cache=True)
def optical_kernel(length, texture, mask, use_texture, use_mask, neg_rho, out):
    """``out = −ρ·g·clip(T)·clip(M)`` (the exponent of τ) in one parallel pass.

    Returns the number of non-finite texture/mask values met (the caller raises), so
    float32 maps need no separate validation pass per frame.
    """
    h, w = length.shape
    r = np.float32(neg_rho)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    bad = 0
    for y in prange(h):
        nb = 0
        for x in range(w):
            k = r * length[y, x]
            if use_texture:
                tv = texture[y, x]
                if not np.isfinite(tv):
                    nb += 1
                k *= min(max(tv, zero), one)
            if use_mask:
                mv = mask[y, x]
                if not np.isfinite(mv):
                    nb += 1
                k *= min(max(mv, zero), one)
            out[y, x] = k
        bad += nb
    return bad
