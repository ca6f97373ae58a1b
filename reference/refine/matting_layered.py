"""Matting-guided layered joint bilateral refinement for bokeh (thesis §5.3).

Steps (SPEC §2):

1. left-band pre-filter (4.2)–(4.3) → ``d¹``;
2. closed-form matte α from scribbles (3.41)–(3.50) — or a ready matte;
   Ω_o = {α > 0}, Ω_s = {α < 1} (5.1)–(5.4);
3. fringes of width ``T_fringe = 1.1·d̄¹_o`` (5.5)–(5.7);
4. unreliable values removed in both fringes (5.8)–(5.12);
5. joint bilateral on each layer separately, window ``(2m+1)²`` with ``m = Ncols/30``,
   ``σc² = Var(I)`` (5.15), ``σs = (m+0.5)/3`` (5.16), three iterations → ``d³_o``, ``d³_s``;
6. merge ``d = α·d³_o + (1−α)·d³_s`` (5.17).

Defined where the thesis is silent: holes a layer's three passes do not close are closed
by further passes on the missing pixels of that layer; a layer without any valid
disparity borrows the other layer's result; an all-missing map gives 0.
"""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError
from ..validation import as_mask
from ._common import finish, guide_of, inputs, int_option
from .joint_bilateral import _iterate, thesis_parameters
from .rules import C_RELAX, T_OUTLIER, remove_fringe_outliers, remove_left_band_outliers

__all__ = ["refine_matting_layered", "layered_joint_bilateral"]


def _fill_layer(layer_d, layer):
    """Remaining NaN inside a layer → the layer's median (unreachable islands)."""
    hole = layer & ~np.isfinite(layer_d)
    if hole.any():
        vals = layer_d[layer & np.isfinite(layer_d)]
        if vals.size:
            layer_d = layer_d.copy()
            layer_d[hole] = np.median(vals)
    return layer_d


def layered_joint_bilateral(d_object, d_surroundings, alpha, guide, *, radius, sigma_spatial, sigma_color,
                            iterations: int = 3, stride=None, alpha_tolerance: float = 0.0):
    """Steps 5–6: joint bilateral per layer (no bleeding across the silhouette), α merge (5.17).

    Layers are Ω_o = {α > tol}, Ω_s = {α < 1 − tol}; returns ``(merged, d3_object,
    d3_surroundings)``, the layer maps NaN outside their layer.
    """
    a = np.asarray(alpha, np.float32)
    obj, sur = a > alpha_tolerance, a < 1 - alpha_tolerance
    kw = dict(radius=radius, sigma_spatial=sigma_spatial, sigma_color=sigma_color, iterations=iterations,
              stride=stride)
    d3o = _fill_layer(_iterate(d_object, guide, mask=obj, **kw), obj) if obj.any() else np.full(a.shape, np.nan)
    d3s = _fill_layer(_iterate(d_surroundings, guide, mask=sur, **kw), sur) if sur.any() else np.full(a.shape, np.nan)
    o_ok = np.isfinite(d3o[obj]).all()
    s_ok = np.isfinite(d3s[sur]).all()
    if not o_ok and s_ok:  # object layer without any valid disparity: borrow the surroundings
        d3o = np.where(obj, finish(np.where(sur, d3s, np.nan)), np.nan)
    elif not s_ok and o_ok:
        d3s = np.where(sur, finish(np.where(obj, d3o, np.nan)), np.nan)
    elif not o_ok and not s_ok:
        z = np.zeros(a.shape, np.float32)
        return z, z.copy(), z.copy()
    # (5.17); where α is within the tolerance of 0 or 1 only one layer is defined: it gets the whole weight.
    w = np.where(obj & sur, a, np.where(obj, 1.0, 0.0)).astype(np.float32)
    merged = w * np.nan_to_num(d3o, nan=0.0) + (1 - w) * np.nan_to_num(d3s, nan=0.0)
    return merged.astype(np.float32), d3o.astype(np.float32), d3s.astype(np.float32)


def refine_matting_layered(disparity, image, *, scribbles=None, alpha=None, iterations: int = 3,
                           radius: int | None = None, sigma_spatial: float | None = None,
                           sigma_color: float | None = None, fringe_factor: float = 1.1, n_sigma: float = 3.0,
                           left_band: bool = True, relax: float = C_RELAX, outlier: float = T_OUTLIER,
                           stride: int | None = None, alpha_tolerance: float = 0.02,
                           matting_options: dict | None = None,
                           info: dict | None = None) -> np.ndarray:
    """Matting-guided layered joint bilateral refinement (bokeh, thesis §5.3).

    Parameters
    ----------
    disparity : array_like, (M, N)
        Raw disparity in pixels, NaN missing.
    image : array_like, (M, N, 3)
        Base image, linear RGB.
    scribbles : array_like, (M, N), optional
        uint8 strokes: 255 foreground (main object), 0 background, 128 unmarked.
    alpha : array_like, (M, N), optional
        A ready matte in ``[0, 1]`` (used instead of matting the scribbles).
    iterations : int
        Joint bilateral passes per layer (thesis: 3).
    radius, sigma_spatial, sigma_color : optional
        Override the thesis' ``m = Ncols/30``, ``σs = (m+0.5)/3``, ``σc = std(I)``.
    fringe_factor, n_sigma : float
        ``T_fringe = fringe_factor·d̄_o`` (5.5) and the ``3σ`` of (5.8)–(5.12).
    left_band, relax, outlier :
        Step 1 switch and constants (4.2)–(4.3).
    stride : int, optional
        Joint-bilateral window sub-sampling (1 = exact).
    alpha_tolerance : float
        Ω_o = {α > tol}, Ω_s = {α < 1 − tol}. The thesis' (5.1)–(5.2) are ``tol = 0``; a
        computed matte has faint non-zero tails almost everywhere, which would put nearly
        every pixel in both layers, so the default ignores α below 2 %. ``0`` reproduces
        the thesis.
    matting_options : dict, optional
        Passed to :func:`reference.refine.matting.closed_form_matte`.
    info : dict, optional
        Filled with ``alpha``, the layer maps and the fringe statistics.

    Returns
    -------
    ndarray, float32 (M, N), dense.
    """
    from ..progress import progress

    d, img = inputs(disparity, image)
    iterations = int_option(iterations, "iterations", low=1)
    if alpha is None and scribbles is None:
        raise StereofxError("matting-layered needs scribbles= (255 object, 0 background, 128 unmarked) or alpha=")
    with progress(3, "matting-layered") as bar:
        a, merged, d3o, d3s, fr = _run(d, img, scribbles, alpha, bar, iterations=iterations, radius=radius,
                                       sigma_spatial=sigma_spatial, sigma_color=sigma_color,
                                       fringe_factor=fringe_factor, n_sigma=n_sigma, left_band=left_band,
                                       relax=relax, outlier=outlier, stride=stride, alpha_tolerance=alpha_tolerance,
                                       matting_options=matting_options)
    if info is not None:
        info.update(alpha=a, d_object=d3o, d_surroundings=d3s, **fr)
    return finish(merged)


def _run(d, img, scribbles, alpha, bar, *, iterations, radius, sigma_spatial, sigma_color, fringe_factor, n_sigma,
         left_band, relax, outlier, stride, alpha_tolerance, matting_options):
    if alpha is not None:
        a = as_mask(alpha, "alpha", shape=d.shape)
    else:
        from .matting import closed_form_matte

        a = closed_form_matte(img, scribbles, **(matting_options or {}))
    bar.update(note="matte")
    d1 = remove_left_band_outliers(d, relax=relax, outlier=outlier) if left_band else d
    tol = float(alpha_tolerance)
    if not 0.0 <= tol < 0.5:
        raise StereofxError(f"alpha_tolerance must be in [0, 0.5), got {alpha_tolerance!r}")
    # Snap the matte's faint tails so the layers (5.1)–(5.2) and fringes use Ω_o = {α > tol}.
    a = np.where(a <= tol, 0.0, np.where(a >= 1 - tol, 1.0, a)).astype(np.float32)
    d_o, d_s, fr = remove_fringe_outliers(d1, a, fringe_factor=fringe_factor, n_sigma=n_sigma)
    guide = guide_of(img)
    p = thesis_parameters(d.shape, guide)
    radius = p["radius"] if radius is None else int_option(radius, "radius", low=0)
    sigma_spatial = (radius + 0.5) / 3.0 if sigma_spatial is None else sigma_spatial
    sigma_color = p["sigma_color"] if sigma_color is None else sigma_color
    bar.update(note="fringes")
    merged, d3o, d3s = layered_joint_bilateral(d_o, d_s, a, guide, radius=radius, sigma_spatial=sigma_spatial,
                                               sigma_color=sigma_color, iterations=iterations, stride=stride)
    bar.update(note="layers")
    return a, merged, d3o, d3s, fr
