"""How bright clipped highlights are: which clipped pixels are sources (per-pixel layers or
the footprint model), their flux, and the recovered radiance (see :mod:`reference.highlights_energy`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import StereofxError
from ..validation import as_image, positive


#: ``method`` values of :func:`estimate_energy` / :func:`recover_energy` ("auto": layers with depth)
METHODS = ("auto", "layers", "footprint")
#: the ``method`` when none is given (:class:`reference.params.PhysicalStarParams`' ``recovery`` reads it)
DEFAULT_METHOD = "auto"


#: exposed lamp luminance / image key; fitted on synth night streets, seeds 500–501 (docs/realism.md)
DEFAULT_KEY_RATIO = 2.0e4


#: largest plausible source radius (m): a street-lamp globe
DEFAULT_SOURCE_RADIUS_M = 0.1


#: exposed luminance of clipped lit surface around a source (clip level = 1)
DEFAULT_SURFACE_LEVEL = 20.0


#: regions of at most this many pixels (a 3×3 block) are one source: no depth bound on them
DEFAULT_BOUND_ABOVE_PX = 9


#: window (m) and exponent of the light a source casts on its surroundings (with depth)
DEFAULT_GLOW_WINDOW_M = 3.0


DEFAULT_GLOW_EXPONENT = 1.0


#: ``method="layers"``: exposed source luminance / image key (fitted on dev seeds 500–503)
DEFAULT_LAYER_KEY_RATIO = 4.0e4


#: ``method="layers"``: exposed luminance given to clipped lit-surface pixels (clip = 1)
DEFAULT_LAYER_SURFACE_LEVEL = 2.0


#: depth range of one source (m): a street-lamp globe of radius ≤ 0.25 m
DEFAULT_LAYER_DEPTH_M = 0.25


#: planar-continuation tolerance (relative, inverse depth) and the largest continuing share
DEFAULT_CONTINUE_TOL = 0.03


DEFAULT_MAX_CONTINUE = 0.35


#: sources are round: largest second-moment elongation (lamp posts and edges are ≥ 4.5)
DEFAULT_MAX_ELONGATION = 4.0


#: smallest physical source radius (m): one clipped pixel on a surface 9 m away is no lamp
DEFAULT_MIN_SOURCE_RADIUS_M = 0.02


#: components of at most this many pixels touching a nearer source are its anti-aliased rim
DEFAULT_RIM_PX = 3


#: sources set into a lit surface (car lamps): radius (m), smallest patch (px), largest elongation
DEFAULT_EMBED_RADIUS_M = 0.06


DEFAULT_EMBED_MIN_PX = 50


DEFAULT_EMBED_MAX_ELONGATION = 2.0

#: per-pixel classes of :func:`source_layers`
NONE, SOURCE, SURFACE, RIM = 0, 1, 2, 3


@dataclass(frozen=True)
class LampEstimate:
    """One clipped region's recovered source.

    ``label`` (in :func:`region_labels`), centroid ``x, y`` (px), ``pixels`` (clipped),
    ``radius_px`` and ``area_px`` (source disc), ``radiance`` (luminance, exposed units,
    1 = clip), ``flux`` (``radiance · area_px``), ``color`` (linear RGB, luminance 1),
    ``glow`` (ring excess luminance); with ``method="layers"`` also ``source_px`` and
    ``surface_px`` (clipped pixels classed as source and as lit surface).
    """

    label: int
    x: float
    y: float
    pixels: int
    radius_px: float
    area_px: float
    radiance: float
    flux: float
    color: tuple
    glow: float
    source_px: int = 0
    surface_px: int = 0
    method: str = "footprint"

    def as_dict(self) -> dict:
        d = asdict(self)
        d["color"] = [float(c) for c in self.color]
        return d


def _luma(a):
    from ..color import LUMINANCE_WEIGHTS

    wr, wg, wb = LUMINANCE_WEIGHTS
    return wr * a[..., 0] + wg * a[..., 1] + wb * a[..., 2]


def _method(method, depth) -> str:
    if method not in METHODS:
        raise StereofxError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    if method == "auto":
        return "layers" if depth is not None else "footprint"
    if method == "layers" and depth is None:
        raise StereofxError("method='layers' needs depth (z in metres, the shape of the image)")
    return method


def image_key(image, *, clip_level: float = 1.0, eps: float = 1e-4) -> float:
    """Log-average luminance of the pixels with no channel clipped (Reinhard et al. 2002)."""
    img = np.asarray(image)
    if img.dtype != np.float32:
        img = img.astype(np.float64)
    y = _luma(img)  # float32 for a float32 photo: no full-size float64 copy (12 MP: 290 MB)
    ok = np.maximum(np.maximum(img[..., 0], img[..., 1]), img[..., 2]) < clip_level  # 5× img.max(axis=-1)
    if not ok.any():
        return 1.0
    return float(np.exp(np.mean(np.log(eps + y[ok].astype(np.float64)))))


def source_area_px(pixels, *, pixel_dilation: bool = True, min_area_px: float = 0.5) -> np.ndarray:
    """Area (px²) of a disc whose clipped footprint has ``pixels`` pixels (``πr² + 4r + 1 = n``)."""
    n = np.asarray(pixels, np.float64)
    if not pixel_dilation:
        return np.maximum(n, min_area_px)
    # π r² + 4 r + (1 − n) = 0
    r = (-4.0 + np.sqrt(16.0 + 4.0 * math.pi * np.maximum(n - 1.0, 0.0))) / (2.0 * math.pi)
    return np.maximum(math.pi * r * r, min_area_px)


def region_labels(image, *, clip_level: float = 1.0, clip_rule: str = "auto"):
    """``(n, labels)``: the clipped regions, :func:`reference.highlights.clipped_regions` (one
    definition for highlights, lamp energy and stars; 8-bit/JPEG clipping read too)."""
    from ..highlights import clipped_regions

    return clipped_regions(np.asarray(image, np.float32), clip_level=clip_level, clip_rule=clip_rule)


def source_layers(image, depth, *, clip_level: float = 1.0, focal_px: float | None = None,
                  layer_depth_m: float = DEFAULT_LAYER_DEPTH_M, continue_tol: float = DEFAULT_CONTINUE_TOL,
                  max_continue: float = DEFAULT_MAX_CONTINUE, max_elongation: float = DEFAULT_MAX_ELONGATION,
                  min_source_radius_m: float = DEFAULT_MIN_SOURCE_RADIUS_M, rim_px: int = DEFAULT_RIM_PX,
                  embed_radius_m: float = DEFAULT_EMBED_RADIUS_M, embed_min_px: int = DEFAULT_EMBED_MIN_PX,
                  embed_max_elongation: float = DEFAULT_EMBED_MAX_ELONGATION, labels=None) -> np.ndarray:
    """Class of every clipped pixel: :data:`SOURCE`, :data:`SURFACE` or :data:`RIM` (module doc).

    Parameters
    ----------
    image : (M, N, 3) float
        Linear RGB, clipped pixels at ``clip_level``.
    depth : (M, N) float
        z-depth (m); NaN/≤ 0 count as infinitely far.
    focal_px : float, optional
        Focal length (px); without it the ``min_source_radius_m`` test is skipped.
    layer_depth_m : float
        Depth range (m) of one layer (one source's visible depth range).
    continue_tol : float
        Relative tolerance of the planar inverse-depth continuation across the boundary.
    max_continue : float
        Largest share of a source's boundary pairs that may continue its surface.
    max_elongation : float
        Largest ``sqrt(λ_max / λ_min)`` of a source's pixel covariance.
    min_source_radius_m : float
        Smallest physical radius ``sqrt(n/π)·z/f`` (m) of a source.
    rim_px : int
        Components of at most this many pixels touching a nearer source are its rim.
    embed_radius_m, embed_min_px, embed_max_elongation
        A lit-surface component of one layer with at least ``embed_min_px`` pixels and an
        elongation ≤ ``embed_max_elongation`` is the glow of a source set into the surface
        (car lights, lit signs: not in front of it); its central ``π(f·r/z)²`` pixels
        (``r = embed_radius_m``) become source. Needs ``focal_px``; ``embed_radius_m=0``
        turns it off.
    labels : (n, labels), optional
        Precomputed :func:`region_labels`.

    Returns
    -------
    kinds : (M, N) uint8
        :data:`NONE` (0, not clipped), :data:`SOURCE`, :data:`SURFACE`, :data:`RIM`.
    """
    from scipy import ndimage

    img = as_image(image, "image")
    n, lab = region_labels(img, clip_level=clip_level) if labels is None else labels
    z = np.asarray(depth, np.float64)
    if z.shape != lab.shape:
        raise StereofxError(f"depth has shape {z.shape}, the image {lab.shape}")
    layer_depth_m = positive(layer_depth_m, "layer_depth_m")
    continue_tol = positive(continue_tol, "continue_tol")
    if not 0.0 <= float(max_continue) <= 1.0:
        raise StereofxError(f"max_continue must be in [0, 1], got {max_continue}")
    z = np.where(np.isfinite(z) & (z > 0), z, np.inf)
    inv = np.where(np.isfinite(z), 1.0 / z, 0.0)
    h, w = lab.shape
    kinds = np.zeros(lab.shape, np.uint8)
    s8 = np.ones((3, 3), bool)
    pad = 2
    for k, sl in enumerate(ndimage.find_objects(lab), start=1):
        if sl is None:
            continue
        y0, y1 = max(0, sl[0].start - pad), min(h, sl[0].stop + pad)
        x0, x1 = max(0, sl[1].start - pad), min(w, sl[1].stop + pad)
        reg = lab[y0:y1, x0:x1] == k
        zz = z[y0:y1, x0:x1]
        # inverse depth with a 2-px frame of edge values: W[i + 2, j + 2] is pixel (y0 + i, x0 + j)
        W = np.pad(inv, pad, mode="edge")[y0:y1 + 2 * pad, x0:x1 + 2 * pad]
        out = np.zeros(reg.shape, np.uint8)
        rem = reg.copy()
        while rem.any():
            zmin = float(zz[rem].min())
            layer = rem.copy() if not np.isfinite(zmin) else rem & (zz <= zmin + layer_depth_m)
            cl, m = ndimage.label(layer, structure=s8)
            sources = out == SOURCE
            for c in range(1, m + 1):
                C = cl == c
                ys, xs = np.nonzero(C)
                tot = cont = 0
                for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
                    qy, qx = ys + dy, xs + dx
                    ok = (qy >= 0) & (qy < C.shape[0]) & (qx >= 0) & (qx < C.shape[1])
                    q_in = np.zeros(len(ys), bool)
                    q_in[ok] = C[qy[ok], qx[ok]]
                    b = ~q_in
                    if not b.any():
                        continue
                    wp = W[ys[b] + pad, xs[b] + pad]
                    wq = W[ys[b] + dy + pad, xs[b] + dx + pad]
                    wb = W[ys[b] - dy + pad, xs[b] - dx + pad]
                    tot += int(b.sum())
                    cont += int((np.abs(wq - (2.0 * wp - wb)) <= continue_tol * np.maximum(wp, 1e-12)).sum())
                kind = SOURCE if (cont / tot if tot else 0.0) <= max_continue else SURFACE
                if kind == SOURCE and len(ys) <= rim_px and sources.any() and \
                        (ndimage.binary_dilation(C, structure=s8) & sources).any():
                    kind = RIM
                if kind == SOURCE and len(ys) >= 3:
                    ev = np.linalg.eigvalsh(np.cov(np.vstack([ys, xs]).astype(np.float64)) + np.eye(2) / 12.0)
                    if math.sqrt(ev[1] / ev[0]) > max_elongation:
                        kind = SURFACE
                zc = float(zz[C].min())
                if kind == SOURCE and focal_px is not None and np.isfinite(zc) and \
                        math.sqrt(len(ys) / math.pi) * zc / float(focal_px) < min_source_radius_m:
                    kind = SURFACE
                out[C] = kind
                if kind == SURFACE and embed_radius_m > 0 and focal_px is not None and np.isfinite(zc) \
                        and len(ys) >= embed_min_px:
                    ev = np.linalg.eigvalsh(np.cov(np.vstack([ys, xs]).astype(np.float64)) + np.eye(2) / 12.0)
                    if math.sqrt(ev[1] / ev[0]) <= embed_max_elongation:
                        # a source set into the surface: a disc of embed_radius_m at the patch's centre
                        a = min(len(ys), max(1, int(round(math.pi * (float(focal_px) * embed_radius_m / zc) ** 2))))
                        d2 = (ys - ys.mean()) ** 2 + (xs - xs.mean()) ** 2
                        pick = np.argsort(d2, kind="stable")[:a]
                        out[ys[pick], xs[pick]] = SOURCE
            rem &= ~layer
        sub = kinds[y0:y1, x0:x1]
        sub[reg] = out[reg]
    return kinds


def _ring_colours(img, lab, n, ring_px):
    """Hue of the light in a ring around each region over the local background (luminance 1)."""
    from scipy import ndimage

    idx = np.arange(1, n + 1)
    ones = np.ones(lab.shape)
    grown = ndimage.grey_dilation(lab, footprint=np.ones((2 * ring_px + 1,) * 2, bool))
    ring = (lab == 0) & (grown > 0)
    outer = ndimage.grey_dilation(grown, footprint=np.ones((2 * ring_px + 3,) * 2, bool))
    back = np.where((grown == 0) & (outer > 0), outer, 0)
    ring_lab = np.where(ring, grown, 0)
    ring_n = np.maximum(np.asarray(ndimage.sum(ones, ring_lab, idx), np.float64), 1.0)
    back_n = np.asarray(ndimage.sum(ones, back, idx), np.float64)
    excess = np.zeros((n, 3))
    for c in range(3):
        bm = np.asarray(ndimage.sum(img[..., c], back, idx), np.float64) / np.maximum(back_n, 1.0)
        excess[:, c] = np.maximum(np.asarray(ndimage.sum(img[..., c], ring_lab, idx)) / ring_n - bm, 0.0)
    cols, glows = [], []
    for i in range(n):
        c = excess[i]
        lc = float(_luma(c))
        cols.append(c / lc if lc > 1e-6 else np.ones(3))
        glows.append(lc)
    return cols, glows


def _layer_estimates(img, n, lab, kinds, *, key_ratio, surface_level, ring_px, min_pixels, color):
    from scipy import ndimage

    idx = np.arange(1, n + 1)
    ones = np.ones(lab.shape)
    counts = np.asarray(ndimage.sum(ones, lab, idx), np.float64)
    n_src = np.asarray(ndimage.sum(kinds == SOURCE, lab, idx), np.float64)
    n_srf = np.asarray(ndimage.sum(kinds == SURFACE, lab, idx), np.float64)
    cy, cx = (np.array(c) for c in zip(*ndimage.center_of_mass(ones, lab, idx)))
    radiance = key_ratio * image_key(img)
    cols, glows = _ring_colours(img, lab, n, ring_px) if color == "ring" else ([np.ones(3)] * n, [0.0] * n)
    out = []
    for i in range(n):
        if counts[i] < min_pixels:
            continue
        a = float(n_src[i])
        out.append(LampEstimate(label=i + 1, x=float(cx[i]), y=float(cy[i]), pixels=int(counts[i]),
                                radius_px=math.sqrt(a / math.pi), area_px=a, radiance=float(radiance),
                                flux=float(radiance * a + surface_level * n_srf[i]),
                                color=tuple(float(v) for v in cols[i]), glow=float(glows[i]),
                                source_px=int(n_src[i]), surface_px=int(n_srf[i]), method="layers"))
    return out


def estimate_energy(image, *, method: str = DEFAULT_METHOD, key_ratio: float | None = None, clip_level: float = 1.0,
                    depth=None, focal_px: float | None = None, source_radius_m: float = DEFAULT_SOURCE_RADIUS_M,
                    surface_level: float | None = None, pixel_dilation: bool = True,
                    min_area_px: float = 0.5, ring_px: int = 2, min_pixels: int = 1,
                    bound_above_px: int = DEFAULT_BOUND_ABOVE_PX, glow_window_m: float = DEFAULT_GLOW_WINDOW_M,
                    glow_exponent: float = DEFAULT_GLOW_EXPONENT, color: str | None = None,
                    labels=None, kinds=None, **layer_options) -> list[LampEstimate]:
    """Recover the source of every clipped region (module doc).

    Parameters
    ----------
    image : (M, N, 3) float
        Linear RGB, clipped pixels at ``clip_level`` (1.0 for decoded 8-bit images).
    method : {"auto", "layers", "footprint"}
        ``"layers"`` (needs ``depth``): per-pixel source / lit-surface classes of
        :func:`source_layers`; ``"footprint"``: the first model (region size, depth bound,
        glow); ``"auto"``: layers when ``depth`` is given, else footprint.
    key_ratio : float, optional
        Exposed source luminance over the image key (default :data:`DEFAULT_LAYER_KEY_RATIO`
        for layers, :data:`DEFAULT_KEY_RATIO` for footprint).
    clip_level : float
        ``Gmax``.
    depth : (M, N) float, optional
        z-depth (m) for the source-size bound; with ``focal_px`` (px).
    source_radius_m : float
        Largest plausible source radius (m): a region larger than a disc of this size at its
        (nearest) depth is the source plus the surface it lights.
    bound_above_px : int
        Only regions of more pixels get that bound (smaller ones are a single, possibly
        sub-pixel source: their footprint is all there is to go by).
    surface_level : float, optional
        Exposed luminance of clipped lit surface (units of the clip level; default
        :data:`DEFAULT_LAYER_SURFACE_LEVEL` for layers, :data:`DEFAULT_SURFACE_LEVEL` for
        footprint).
    pixel_dilation : bool
        Clipped regions are the source dilated by one pixel (a sharp camera at high
        source radiance); ``False``: the region is the source.
    min_area_px : float
        Smallest source area (sub-pixel sources).
    ring_px : int
        Width of the ring whose light (over the local background) gives the colour.
    glow_window_m, glow_exponent : float
        With ``depth``: the light a source casts on its surroundings. ``G`` = unclipped
        luminance within ``glow_window_m`` (m, at the source's depth) of the region, times
        ``(z/f_px)²`` (the area it covers: ``G ∝`` the source's intensity for surfaces at
        a given distance); each flux is scaled by ``(G / median G)^glow_exponent`` over
        the image's regions. ``glow_exponent=0`` turns it off.
    min_pixels : int
        Smaller regions are ignored.
    color : {"ring", "white"}, optional
        Colour of the recovered light (``"layers"`` only; default white: the ring's hue is
        unreliable on textured surroundings and white scored better on the dev scenes).
    labels : (n, labels), optional
        Precomputed :func:`region_labels`.
    kinds : (M, N) uint8, optional
        Precomputed :func:`source_layers` (``"layers"``).
    **layer_options
        ``"layers"``: passed to :func:`source_layers` (``layer_depth_m``, ``continue_tol``,
        ``max_continue``, ``max_elongation``, ``min_source_radius_m``, ``rim_px``).

    Returns
    -------
    list of LampEstimate, one per region (in label order).
    """
    from scipy import ndimage

    method = _method(method, depth)
    img = as_image(image, "image").astype(np.float64)
    layers = method == "layers"
    key_ratio = positive((DEFAULT_LAYER_KEY_RATIO if layers else DEFAULT_KEY_RATIO) if key_ratio is None
                         else key_ratio, "key_ratio")
    clip_level = positive(clip_level, "clip_level")
    surface_level = positive((DEFAULT_LAYER_SURFACE_LEVEL if layers else DEFAULT_SURFACE_LEVEL)
                             if surface_level is None else surface_level, "surface_level", allow_zero=True)
    color = "white" if color is None else color
    if color not in ("ring", "white"):
        raise StereofxError(f"color must be 'ring' or 'white', got {color!r}")
    if layer_options and not layers:
        raise StereofxError(f"{sorted(layer_options)} apply to method='layers' only")
    n, lab = region_labels(img, clip_level=clip_level) if labels is None else labels
    if n == 0:
        return []
    if layers:
        if focal_px is not None:
            positive(focal_px, "focal_px")
        if kinds is None:
            kinds = source_layers(img, depth, clip_level=clip_level, focal_px=focal_px, labels=(n, lab),
                                  **layer_options)
        return _layer_estimates(img, n, lab, kinds, key_ratio=key_ratio, surface_level=surface_level,
                                ring_px=ring_px, min_pixels=min_pixels, color=color)
    key = image_key(img, clip_level=clip_level)
    radiance = key_ratio * key
    idx = np.arange(1, n + 1)
    ones = np.ones(lab.shape)
    counts = np.asarray(ndimage.sum(ones, lab, idx), np.float64)
    cy, cx = (np.array(c) for c in zip(*ndimage.center_of_mass(ones, lab, idx)))
    area = source_area_px(counts, pixel_dilation=pixel_dilation, min_area_px=min_area_px)
    if depth is not None:
        if focal_px is None:
            raise StereofxError("depth needs focal_px (the camera's focal length in pixels)")
        z = np.asarray(depth, np.float64)
        if z.shape != lab.shape:
            raise StereofxError(f"depth has shape {z.shape}, the image {lab.shape}")
        zr = np.where(np.isfinite(z) & (z > 0), z, np.inf)
        zmin = np.asarray(ndimage.minimum(zr, lab, idx), np.float64)
        r_max = positive(focal_px, "focal_px") * positive(source_radius_m, "source_radius_m") / zmin
        bounded = np.minimum(area, np.maximum(math.pi * r_max ** 2, min_area_px))
        area = np.where(counts > bound_above_px, bounded, area)
    glow_scale = np.ones(n)
    if depth is not None and glow_exponent > 0:
        yy, xx = np.mgrid[:lab.shape[0], :lab.shape[1]]
        ylum = _luma(img)
        free = lab == 0
        g = np.zeros(n)
        for i in range(n):
            zi = zmin[i] if np.isfinite(zmin[i]) else np.nan
            if not np.isfinite(zi):
                continue
            rp = max(2.0, focal_px * glow_window_m / zi)
            y0, y1 = max(0, int(cy[i] - rp)), min(lab.shape[0], int(cy[i] + rp) + 2)
            x0, x1 = max(0, int(cx[i] - rp)), min(lab.shape[1], int(cx[i] + rp) + 2)
            m = ((yy[y0:y1, x0:x1] - cy[i]) ** 2 + (xx[y0:y1, x0:x1] - cx[i]) ** 2 <= rp * rp) & free[y0:y1, x0:x1]
            g[i] = float(ylum[y0:y1, x0:x1][m].sum()) * (zi / focal_px) ** 2
        ok = g > 0
        if ok.any():
            ref = float(np.median(g[ok]))
            glow_scale = np.where(ok, (np.maximum(g, 1e-30) / ref) ** float(glow_exponent), 1.0)
    r = np.sqrt(area / math.pi)
    footprint = (math.pi * r * r + 4.0 * r + 1.0) if pixel_dilation else area
    surface = np.maximum(counts - footprint, 0.0)
    flux = (radiance * area + surface_level * surface) * glow_scale
    # colour: light in a ring around the region over the local background
    cols, glows = _ring_colours(img, lab, n, ring_px)
    out = []
    for i in range(n):
        if counts[i] < min_pixels:
            continue
        col, lc = cols[i], glows[i]
        out.append(LampEstimate(label=i + 1, x=float(cx[i]), y=float(cy[i]), pixels=int(counts[i]),
                                radius_px=float(r[i]), area_px=float(area[i]),
                                radiance=float(radiance * glow_scale[i]),
                                flux=float(flux[i]), color=tuple(float(v) for v in col), glow=lc))
    return out


def recover_energy(image, *, return_estimates: bool = False, return_emitters: bool = False, kinds=None,
                   **options):
    """HDR image with every clipped region carrying its recovered flux (module doc).

    Parameters
    ----------
    image : (M, N, 3) float
        Linear RGB with clipped highlights.
    return_estimates : bool
        Also return the list of :class:`LampEstimate`.
    return_emitters : bool
        Also return the emitter image: the recovered *source* light only (lit surface is no
        emitter), e.g. for a physical star (source ⊛ PSF).
    kinds : (M, N) uint8, optional
        Precomputed (possibly edited) :func:`source_layers` classes for ``method="layers"``.
    **options
        Passed to :func:`estimate_energy` (``method``, ``depth``, ``focal_px`` …).

    Returns
    -------
    hdr : (M, N, 3) float32
    estimates : list of LampEstimate (with ``return_estimates``)
    emitters : (M, N, 3) float32 (with ``return_emitters``)

    Notes
    -----
    ``method="layers"``: source pixels get ``L · colour``, lit-surface pixels
    ``surface_level · colour`` (never below their clipped value), rim pixels stay as they
    are. ``method="footprint"``: each region's flux is spread uniformly over its pixels.

    Examples
    --------
    >>> img = np.full((20, 20, 3), 0.01, np.float32)
    >>> img[8:11, 8:11] = 1.0
    >>> hdr, est = recover_energy(img, key_ratio=1000.0, return_estimates=True)
    >>> len(est), round(float(hdr[..., 1].sum() - 0.01 * 391) / est[0].flux, 3)
    (1, 1.0)
    >>> z = np.full((20, 20), 20.0); z[8:11, 8:11] = 10.0      # a lamp 10 m away, a wall behind
    >>> hdr, est = recover_energy(img, depth=z, focal_px=500.0, key_ratio=1000.0, return_estimates=True)
    >>> est[0].method, est[0].source_px, round(float(hdr[9, 9, 1]) / est[0].radiance, 3)
    ('layers', 9, 1.0)
    """
    img = as_image(image, "image")
    clip_level = float(options.get("clip_level", 1.0))
    labels = region_labels(img, clip_level=clip_level)
    method = _method(options.pop("method", DEFAULT_METHOD), options.get("depth"))
    hdr = np.array(img, dtype=np.float32, copy=True)
    em = np.zeros_like(hdr)
    lab = labels[1]
    if method == "layers" and labels[0] > 0:
        layer_keys = ("layer_depth_m", "continue_tol", "max_continue", "max_elongation", "min_source_radius_m",
                      "rim_px", "embed_radius_m", "embed_min_px", "embed_max_elongation")
        lopts = {k: options[k] for k in layer_keys if k in options}
        if kinds is None:
            kinds = source_layers(img, options["depth"], clip_level=clip_level, focal_px=options.get("focal_px"),
                                  labels=labels, **lopts)
        est = estimate_energy(img, method="layers", labels=labels, kinds=kinds, **options)
        level = positive(options.get("surface_level", DEFAULT_LAYER_SURFACE_LEVEL), "surface_level",
                         allow_zero=True)
        for e in est:
            m = lab == e.label
            col = np.asarray(e.color, np.float64)
            src = m & (kinds == SOURCE)
            srf = m & (kinds == SURFACE)
            val = (e.radiance * col).astype(np.float32)
            hdr[src] = np.maximum(hdr[src], val[None, :])
            em[src] = val[None, :]
            hdr[srf] = np.maximum(hdr[srf], (level * col).astype(np.float32)[None, :])
    else:
        est = estimate_energy(img, method=method, labels=labels, **options)
        for e in est:
            m = lab == e.label
            per = e.flux / float(m.sum())
            val = (per * np.asarray(e.color, np.float64)).astype(np.float32)
            hdr[m] = np.maximum(hdr[m], val[None, :])
            em[m] = (e.radiance * e.area_px / float(m.sum())) * np.asarray(e.color, np.float32)
    if not np.isfinite(hdr).all():
        raise StereofxError("energy recovery produced non-finite values")
    out = (hdr,) + ((est,) if return_estimates else ()) + ((em,) if return_emitters else ())
    return out if len(out) > 1 else hdr
