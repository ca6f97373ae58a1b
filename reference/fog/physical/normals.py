"""Surface normals from an estimated depth that know their own uncertainty.

A stereo pair with a phone's baseline resolves a surface's orientation only close to the camera: a
plane's normal follows the disparity's gradient, ``tan θ ≈ f·∂d/∂x / d``, and a disparity precision
``σd`` over a window of radius ``r`` px gives ``σ(tan θ) ≈ f·σd / (2r·d) = σd·Z / (2r·B)`` (``f`` cancels: the
same at any image size). At 2 m with 6.5 cm that is ~1.5 for ``σd`` = 0.1 px: the normal is not measured.
The irradiance a surface receives is then an expectation over the normals it may have, not the value at a
noisy estimate (whose error picks sun or shade at random).

The normal's distribution is a von Mises–Fisher one, the product of
* the depth's estimate ``n̂`` with concentration ``κ_d = 1/σ(tan θ)²`` (the likelihood), and
* a prior: surfaces at the ground's height face up; any other visible surface faces the viewer, its
  normals spread as the projected area weights them (``p(n) ∝ max(n·v, 0)``, whose mean resultant
  length 2/3 is a vMF's with κ₀ ≈ 2.9),

a vMF again, with mean direction along ``κ_d·n̂ + κ₀·m₀`` and concentration its length. Its mean resultant
length ``g₁ = coth κ − 1/κ`` scales the irradiance's first SH band and ``g₂ ≈ 2g₁²/(3 − g₁²)`` (from
Banerjee et al. 2005's ``κ ≈ g₁(3 − g₁²)/(1 − g₁²)`` and ``g₂ = 1 − 3g₁/κ``) the second: the expected
irradiance for an order-2 SH light (Ramamoorthi & Hanrahan 2001's clamped-cosine bands, blurred by the
vMF). A sun or lamp's ``max(n·s, 0)`` becomes ``E[max(x, 0)]`` for ``x = n·s`` taken as Gaussian with the
vMF's mean and variance (:func:`expected_clamped_cosine`).

Exact depth (``precision_px=None``) keeps its normals and a sharp lobe (``g₁ = 1``): the model's
output does not change. The transfer solver (the default) and the lamps take the spread; the earlier
``solver="diffusion"`` reads the mean direction only.
"""

from __future__ import annotations

import numpy as np

#: the prior's concentration: a vMF whose mean resultant length is that of ``p(n) ∝ max(n·v, 0)`` (2/3)
PRIOR_KAPPA = 2.9


def mean_resultant_length(kappa):
    """``A(κ) = coth κ − 1/κ`` (vMF on the sphere), ``κ/3`` near 0, 1 at ``κ = ∞``."""
    k = np.asarray(kappa, np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a = 1.0 / np.tanh(np.minimum(k, 50.0)) - 1.0 / k
    return np.where(k < 1e-3, k / 3.0, np.where(np.isfinite(k), a, 1.0))


def expected_clamped_cosine(c, g1):
    """``E[max(n·s, 0)]`` for a normal of mean resultant length ``g1`` whose mean direction makes
    ``cos = c`` with ``s`` (arrays, broadcast): ``n·s`` taken as Gaussian with the vMF's mean and
    variance — the kernel the surfaces' sun term uses (:func:`.._physical_kernels.clamped_cosine_one`);
    ``max(c, 0)`` for ``g₁ = 1``."""
    from .._physical_kernels import clamped_cosine

    c, g1 = np.broadcast_arrays(np.asarray(c, np.float64), np.asarray(g1, np.float64))
    out = np.empty(c.size, np.float64)
    clamped_cosine(np.ascontiguousarray(c).ravel(), np.ascontiguousarray(g1).ravel(), out)
    return out.reshape(c.shape)


def normal_posterior(nw, rw, dist, sky, z, *, baseline_m, precision_px, radius_px, ground, chunk=1 << 20):
    """The normals' posterior (module docstring): unit mean directions (M, 3, float32, world frame)
    and mean resultant lengths ``g₁`` (M, float32). ``nw`` the depth's normals over a window of
    ``radius_px``, ``rw`` the unit rays, ``ground`` (M,) bool: surfaces at the ground's height (prior
    "up"), the others' prior faces the viewer. In blocks of ``chunk`` pixels (memory at 12 Mpx)."""
    M = nw.shape[0]
    m_out = np.empty((M, 3), np.float32)
    g_out = np.empty(M, np.float32)
    zf, skyf = np.asarray(z).ravel(), np.asarray(sky).ravel()
    scale = float(precision_px) / (2.0 * max(float(radius_px), 0.5) * float(baseline_m))
    for a in range(0, M, chunk):
        b = min(M, a + chunk)
        zz = np.where(np.isfinite(zf[a:b]), zf[a:b], 0.0).astype(np.float64)
        kd = 1.0 / np.maximum(scale * zz, 1e-9) ** 2  # 1/σ(tan θ)²
        m0 = -rw[a:b].astype(np.float64)
        m0[ground[a:b]] = (0.0, 0.0, 1.0)
        m = kd[:, None] * nw[a:b] + PRIOR_KAPPA * m0
        kappa = np.linalg.norm(m, axis=1)
        m /= np.maximum(kappa, 1e-12)[:, None]
        s = skyf[a:b]
        m[s] = (0.0, 0.0, 1.0)
        g = mean_resultant_length(kappa)
        g[s] = 1.0
        m_out[a:b], g_out[a:b] = m, g
    return m_out, g_out
