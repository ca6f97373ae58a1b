"""The lamp's fluence by scattering orders (reference.fog.physical.point_fluence) and its use for the
view rays' in-scattered lamp light."""

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import exp1

from reference.fog.physical.medium import _box_exit, _segment_od
from reference.fog.physical.point_fluence import fluence_factor, scatter_probability, unit_orders


def test_orders_limits():
    t, G = unit_orders()
    np.testing.assert_allclose(G[0], np.exp(-t), rtol=1e-12)
    # the first order against an independent reduction of its volume integral (lamp-centred spherical
    # coordinates): 4πτ²φ₁ = (τ/2) ∫₀^∞ e^{−s}/s [E₁(|τ − s|) − E₁(τ + s)] ds
    for tau in (0.05, 0.3, 1.0, 3.0):
        f = lambda s: np.exp(-s) / s * (exp1(abs(tau - s)) - exp1(tau + s))
        want = 0.5 * tau * (quad(f, 0, tau, limit=200)[0] + quad(f, tau, np.inf, limit=200)[0])
        assert np.interp(tau, t, G[1]) == pytest.approx(want, rel=0.01)
    # and it starts as (π²/4)·τ (∫ d³x'/(|x'|²|x − x'|²) = π³/|x|), less an O(τ ln τ) attenuation
    assert 0.85 * math.pi ** 2 / 4 < np.interp(0.02, t, G[1]) / 0.02 < math.pi ** 2 / 4
    # every order is positive and vanishes at the source
    assert (G[1:] >= 0).all() and (G[1:, 0] < 1e-2).all()
    # the sum of all orders decays far away near the transport rate k of ϖ·artanh(k)/k = 1 (0.525 for ϖ = 0.9),
    # g ∝ τ e^{−kτ}; the table's far grid gives 0.549 (its first-order error, module docstring)
    tt, g = fluence_factor(0.9, 1.0)
    k = -(math.log(np.interp(22.0, tt, g) / np.interp(18.0, tt, g)) - math.log(22.0 / 18.0)) / 4.0
    assert 0.50 < k < 0.56
    # near the lamp the infinite fog's fluence exceeds the direct light, as 1 + (π²ϖ/4 − 1)τ to first order
    assert np.interp(0.05, tt, g) == pytest.approx(1 + (math.pi ** 2 * 0.9 / 4 - 1) * 0.05, rel=0.02)


def test_scatter_probability_weights_orders():
    t, g1 = fluence_factor(0.9, 1.0)
    _, g0 = fluence_factor(0.9, 0.0)
    _, gh = fluence_factor(0.9, 0.5)
    _, G = unit_orders()
    np.testing.assert_allclose(g0, G[0] + 0.9 * G[1], rtol=1e-12)  # P = 0: the direct and first-scattered light
    assert (g0 <= gh + 1e-12).all() and (gh <= g1 + 1e-12).all()
    _, none = fluence_factor(0.0, 0.7)
    np.testing.assert_allclose(none, G[0], rtol=1e-12)  # ϖ = 0: nothing scatters


def _prob(box_half, sigma, occluder=None, height=500.0):
    lo = np.array([-box_half, -box_half, height - box_half])
    hi = np.array([box_half, box_half, height + box_half])
    return scatter_probability((0.0, 0.0, height), 0.1, occluder=occluder,
                               box_exit=lambda q, w: _box_exit(q, w, lo, hi),
                               optical_depth=lambda q, w, tt: _segment_od(q[:, 2], w[:, 2], tt, sigma, 1e6, 0.0))


def test_scatter_probability_geometry():
    # a lamp at the centre of a fog cube: 1 − E[e^{−σℓ}] over directions, against 200 000 random directions
    rng = np.random.default_rng(3)
    w = rng.normal(size=(200_000, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    ell = 10.0 / np.abs(w).max(axis=1)
    for sigma in (0.01, 0.1, 1.0):
        assert _prob(10.0, sigma) == pytest.approx(float(np.mean(1 - np.exp(-sigma * ell))), rel=0.03)
    assert _prob(1e4, 0.1) > 0.999  # an unbounded fog: it always scatters again
    # a wall 1 m to one side (the depth map's surfaces, as the screen-space occluder says) stops half the paths
    wall = lambda X, seg: (X[..., 0] < -1.0, np.zeros(X.shape[:-1], np.int64))
    open_p, walled = _prob(50.0, 0.1), _prob(50.0, 0.1, occluder=wall)
    assert walled < 0.7 * open_p  # half the paths end within ~1/|w_x| m: 0.5 + 0.5·E[1 − e^{−0.1/|w_x|}]
    # the ground ends the downward paths of a lamp 1 m above it
    lo, hi = np.array([-50.0, -50.0, -50.0]), np.array([50.0, 50.0, 50.0])
    low = scatter_probability((0.0, 0.0, 1.0), 0.1, occluder=None, box_exit=lambda q, w: _box_exit(q, w, lo, hi),
                              optical_depth=lambda q, w, tt: _segment_od(q[:, 2], w[:, 2], tt, 0.1, 1e6, 0.0))
    assert low < 0.7 * _prob(50.0, 0.1, height=60.0)
