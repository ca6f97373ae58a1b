"""The fluence of a point lamp in fog, order by order of scattering: what lights each view ray's fog.

For isotropic scattering the in-scattered radiance at a point is ``ϖσ φ/(4π)``, ``φ`` the fluence
(the radiance integrated over directions). For an isotropic point source of intensity ``I`` in an
infinite homogeneous medium (optical distance ``τ = σr``), write ``φ = I·g(τ)/r²``. The orders of
scattering follow from the direct term by the transport kernel reduced to spherical symmetry
(Case & Zweifel 1967, *Linear Transport Theory*, ch. 2; in optical units, ``E₁`` the exponential
integral):

    φ₀(τ) = e^{−τ}/(4πτ²),
    φ_{n+1}(τ) = ϖ/(2τ) ∫₀^∞ τ' φ_n(τ') [E₁(|τ − τ'|) − E₁(τ + τ')] dτ',

so ``g = 4πτ²·Σ φ_n`` and each order scales as ``ϖⁿ``: the orders are tabulated once for ϖ = 1
(:func:`unit_orders`) and combined for any albedo (:func:`fluence_factor`). Checks (the tests): the
first order against an independent quadrature of its volume integral (≤ 0.2 %) and its start
``(π²ϖ/4)·τ`` (``∫ d³x'/(|x'|²|x − x'|²) = π³/|x|``); the sum of all orders for ϖ = 0.9 decays far
away at 0.549 per optical depth on this grid, against the transport equation's exact 0.525 (root of
``ϖ·artanh(k)/k = 1``) — the far grid's first-order error (0.539 / 0.532 at twice / four times its
density), which the ``P^{n−1}`` weights below make immaterial (their high orders are damped).

**In a street, not an infinite fog.** Beyond the first, an order needs the scattered photon to
scatter again before it leaves the fog, through a wall, the road or the layer's top. With ``P`` the
probability of that (the lamp's mean of ``1 − e^{−τ_exit}`` over directions, :func:`scatter_probability`),
order ``n ≥ 2`` is weighted by ``P^{n−1}``. ``P = 1`` is the infinite fog; a street 14 m wide in a
fog of σ = 0.03/m has ``P ≈ 0.3``. The first order is kept whole: its light scatters near the lamp
and the point (within a few ``r``), inside the fog for the points the view rays reach.
"""

from __future__ import annotations

import functools
import math

import numpy as np

#: the tabulated optical distances reach this far (the fluence beyond it is taken as 0)
TAU_MAX = 60.0
#: orders tabulated: ϖⁿPⁿ⁻¹ below 1e-4 of the first for every albedo below 0.99 at P = 1 (ϖ = 1
#: with P = 1 — a conservative infinite fog — is cut there)
ORDERS = 120


@functools.lru_cache(maxsize=1)
def unit_orders() -> tuple:
    """``(τ, G)``: the grid (fine near the source) and ``G[n] = 4πτ²φ_n`` for ϖ = 1, ``n = 0 … ORDERS``."""
    from scipy.special import exp1

    t = np.concatenate([np.geomspace(1e-4, 1.0, 300)[:-1], np.linspace(1.0, 8.0, 350)[:-1],
                        np.linspace(8.0, TAU_MAX, 260)])
    w = np.gradient(t)  # trapezoid-like weights of the nodes
    T, Tp = np.meshgrid(t, t, indexing="ij")
    d = np.abs(T - Tp)
    with np.errstate(divide="ignore"):
        E = exp1(d)
    # E₁'s log singularity on the diagonal: its mean over the node's cell, ∫₀^h E₁ = h·E₁(h) + 1 − e^{−h}
    h = 0.5 * w
    E[np.diag_indices_from(E)] = (h * exp1(h) + 1.0 - np.exp(-h)) / h
    K = Tp / (2.0 * T) * (E - exp1(T + Tp)) * w[None, :]
    phi = np.exp(-t) / (4.0 * math.pi * t * t)
    G = [4.0 * math.pi * t * t * phi]
    for _ in range(ORDERS):
        phi = K @ phi
        G.append(4.0 * math.pi * t * t * phi)
    return t, np.stack(G)


def fluence_factor(albedo: float, scatter_probability: float = 1.0) -> tuple:
    """``(τ, g)``: the lamp's fluence over its direct one in clear air, ``φ·r²/I``, against optical
    distance, for single-scattering ``albedo`` and the probability of scattering again before leaving
    the fog (orders ``n ≥ 2`` weighted by ``P^{n−1}``, see the module docstring)."""
    t, G = unit_orders()
    a, p = float(albedo), float(scatter_probability)
    n = np.arange(G.shape[0], dtype=np.float64)
    weight = a ** n * np.where(n >= 2, p ** np.maximum(n - 1, 0), 1.0)
    return t, weight @ G


def scatter_probability(lamp_position, lamp_radius, *, occluder, optical_depth, box_exit, directions: int = 64
                        ) -> float:
    """The probability that light leaving the lamp scatters in the fog before it leaves it: the mean
    over ``directions`` (Fibonacci) of ``1 − e^{−τ}``, ``τ`` the optical depth to the first of the
    scene's surfaces (``occluder``, the depth map's screen-space test), the ground (height 0) or the
    fog's box (``box_exit(p, w)``). ``optical_depth(p, w, t)`` as :meth:`_Medium.od`."""
    k = int(directions)
    i = np.arange(k) + 0.5
    zc = 1.0 - 2.0 * i / k
    ph = i * math.pi * (3.0 - math.sqrt(5.0))
    rr = np.sqrt(np.maximum(1.0 - zc * zc, 0.0))
    wdir = np.stack([rr * np.cos(ph), rr * np.sin(ph), zc], -1)
    p = np.asarray(lamp_position, np.float64)[None, :]
    t_end = box_exit(p, wdir)[0]
    down = wdir[:, 2] < -1e-9
    if p[0, 2] > 0:
        t_end = np.where(down, np.minimum(t_end, p[0, 2] / np.where(down, -wdir[:, 2], 1.0)), t_end)
    t_end = np.minimum(t_end, 1e4)
    if occluder is not None:
        # march out from just off the lamp: the first step inside a surface ends the path there
        a0 = 1.5 * float(lamp_radius) + 0.05
        fr = np.geomspace(1.0, 1e3, 48)[None, :] / 1e3
        ts = a0 + np.maximum(t_end - a0, 0.0)[:, None] * fr
        seg = np.diff(np.concatenate([np.full((k, 1), a0), ts], 1), axis=1)
        X = p[:, None, :] + ts[..., None] * wdir[:, None, :]
        inside, _ = occluder(X, seg)
        first = np.where(inside.any(1), np.argmax(inside, 1), -1)
        t_end = np.where(first >= 0, ts[np.arange(k), np.maximum(first, 0)], t_end)
    tau = optical_depth(np.broadcast_to(p, (k, 3)), wdir, t_end)
    return float(np.mean(1.0 - np.exp(-tau)))
