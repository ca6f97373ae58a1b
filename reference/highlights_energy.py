"""Energy of clipped highlights: which clipped pixels are sources, and how bright they are.

Beyond the thesis (issue 11). The thesis' rule (5.32, :func:`reference.highlights.estimate_luminance`)
gives a highlight the energy ``V_S = C_intensity · C_color · d²`` — a few units of the clip
level at typical disparities — while a street lamp exposed for the street carries 10³–10⁴
times the clip level per pixel it covers. That energy is what a blurred lamp spreads into its
bokeh disc (and what a star's size follows), so a clipped photo renders dim, grey discs.

Footprint model (per clipped region, :func:`region_labels`: 8-connected, 8-bit/JPEG clipping read too):

* **Area of the source.** A pixel clips when a source of exposed radiance ``L ≫ 1`` covers
  more than ``1/L`` of it, i.e. essentially whenever the source touches it; the clipped
  region of a disc of radius ``r`` (px) is then its Minkowski sum with the pixel square,
  ``n = πr² + 4r + 1`` pixels. We invert this for ``r`` and take the source area
  ``A = πr²`` (``A = n`` with ``pixel_dilation=False``, e.g. for an image whose clipped
  regions are the sources themselves). Regions of one or two pixels are sub-pixel sources
  whose area is unknown below one pixel: ``A ≥ min_area_px``.
* **Radiance.** ``L = key_ratio · K``, ``K`` the image's key (log-average luminance of the
  unclipped pixels, Reinhard et al. 2002, "Photographic tone reproduction"): a lamp that
  lights a scene is a roughly fixed factor brighter than the surfaces it lights (street
  lamps ~10⁴ cd/m² over streets of ~1 cd/m², IES RP-8 and CIE 115 road-lighting figures).
  The factor is an explicit parameter; its default was fitted on synthetic night streets of
  seeds 500–501 (never on scored scenes; see ``docs/realism.md``).
* **Light cast on the surroundings** (with depth): a brighter source lights the surfaces
  around it more. ``G`` = the unclipped luminance within ``glow_window_m`` (3 m at the
  source's depth) of the region times ``(z/f_px)²`` (the surface area one pixel covers
  there), so ``G ∝`` the source's intensity for a given albedo and geometry; each flux is
  scaled by ``G / median(G)`` over the image's sources.
* **Depth bound.** No source is larger than ``source_radius_m`` at its nearest depth; the
  rest of a larger region (more than ``bound_above_px`` pixels) is clipped lit surface at
  ``surface_level`` clip units per pixel.
* **Colour.** The hue of the light in a ring around the region (minus the local
  background), normalised to luminance 1; white when nothing is coloured.

The recovered flux ``Φ = (L · A + surface_level · surplus pixels) · G / median(G)``
(luminance × px²) is spread uniformly over the region's
clipped pixels in the region's colour (never below their clipped value), which keeps both
the position and the shape of the source for bokeh and stars.

That is ``method="footprint"`` (the first model; the default without depth). With depth,
``method="layers"`` (the default there) decides **per pixel** which clipped pixels see the
source and which are lit surface, because where the energy sits matters as much as how much
there is (a lamp's light put on the façade it lights is blurred with the façade's circle of
confusion, not the lamp's). Per clipped region:

* **Depth layers.** Peel the region front to back: the pixels within ``layer_depth_m`` of
  the nearest remaining depth (a lamp globe's visible depth range) form a layer, split
  into 8-connected components.
* **Emitter or lit surface** (the physical difference: an emitter's whole visible surface
  clips and its silhouette ends where the clipping ends, while a lit surface fades out
  across *itself*). Each component's outer boundary is checked in 4-neighbour pairs
  ``p`` (inside) → ``q`` (outside): ``q`` *continues the surface* when its inverse depth is
  the planar extrapolation ``2/z_p − 1/z_p'`` (``p'`` the pixel behind ``p``) within
  ``continue_tol`` (planes, seen at any angle, have inverse depth affine in the image). A
  component with at most ``max_continue`` of its boundary continuing, round (second-moment
  elongation ≤ ``max_elongation``: lamp posts and edges are not) and physically at least
  ``min_source_radius_m`` (with ``focal_px``) is a **source**; small components touching
  a nearer source are its anti-aliased **rim** (pixels it covers partly, their centres on
  the background); the rest is **lit surface**.
* **Sources set into a surface** (car lamps, lit signs: not in front of it): a round
  lit-surface component of one layer with at least ``embed_min_px`` pixels holds a source
  of ``embed_radius_m`` at its centre (its central ``π(f·r/z)²`` pixels).
* **Area.** The source's pixels (their centres see the source), so ``A = n_source`` px².
* **Flux.** ``Φ = L · A + surface_level · n_surface``, ``L = key_ratio · K`` as above;
  source pixels are set to ``L``, surface pixels to ``surface_level`` (clip units), rim
  pixels keep their clipped value. Constants fitted on dev night streets (seeds 500–503,
  85 mm and 35 mm; docs/realism.md), never on scored scenes.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .errors import StereofxError
from .validation import as_image, positive

__all__ = ["LampEstimate", "DEFAULT_KEY_RATIO", "image_key", "source_area_px", "estimate_energy",
           "recover_energy", "region_labels", "DEFAULT_SOURCE_RADIUS_M", "DEFAULT_SURFACE_LEVEL", "source_layers",
           "METHODS", "DEFAULT_LAYER_KEY_RATIO", "DEFAULT_LAYER_SURFACE_LEVEL", "DEFAULT_SURFACE_SPAN",
           "recover_highlights", "explained_by_surfaces", "lamp_shaped", "supported_sources",
           "DEFAULT_MIN_LAMP_PX", "DEFAULT_MAX_SOURCE_RADIUS_M", "planar_share", "dark_surround", "lamp_sources",
           "DEFAULT_MIN_PLANAR_SHARE", "DEFAULT_SPOT_SURROUND"]

#: ``method`` values of :func:`estimate_energy` / :func:`recover_energy` ("auto": layers with depth)
METHODS = ("auto", "layers", "footprint")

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
#: under one light the brightest diffuse surface (albedo ~0.9) is ~5-10 times the scene's log-average
#: (mean albedos ~0.1-0.2): an image whose key is above ``clip / DEFAULT_SURFACE_SPAN`` (an exposure
#: for a lit scene: daylight, indoor) can clip on surfaces alone; a darker key means an exposure set
#: for a dark scene, whose clipped pixels see sources (or the surfaces right next to them)
DEFAULT_SURFACE_SPAN = 10.0
#: :func:`supported_sources` (the default recovery): smallest clipped region that can hold a source of radius
#: ≥ 1 px (``π + 4 + 1``), and the largest source radius (m; the synthetic street lamps go to 0.25 m)
DEFAULT_MIN_LAMP_PX = 8
DEFAULT_MAX_SOURCE_RADIUS_M = 0.25
#: the default recovery trusts a depth map for the per-pixel source test only where at least this share
#: of the unclipped pixels around the clipped regions is planar (:func:`planar_share`; dev night streets,
#: seeds 10 and 12: exact depth 0.91-0.93, the default matcher's depth 0.18-0.27)
DEFAULT_MIN_PLANAR_SHARE = 0.6
#: a clipped region under ``DEFAULT_MIN_LAMP_PX`` pixels is a (sub-pixel) lamp only where the one-pixel ring around
#: it stays below this share of the clip level (:func:`dark_surround`): a lit surface just above the clip level has
#: neighbours near the clip. A visual constant (dev night streets, seeds 10 and 12), not fitted on scored scenes
DEFAULT_SPOT_SURROUND = 0.25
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
    from .color import LUMINANCE_WEIGHTS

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
    img = np.asarray(image, np.float64)
    y = _luma(img)
    ok = img.max(axis=-1) < clip_level
    if not ok.any():
        return 1.0
    return float(np.exp(np.mean(np.log(eps + y[ok]))))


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
    from .highlights import clipped_regions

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


def estimate_energy(image, *, method: str = "auto", key_ratio: float | None = None, clip_level: float = 1.0,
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
    method = _method(options.pop("method", "auto"), options.get("depth"))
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


def explained_by_surfaces(image, *, clip_level: float = 1.0, surface_span: float = DEFAULT_SURFACE_SPAN) -> bool:
    """True when the image's clipping needs no light source: its key (log-average luminance of the
    unclipped pixels) is at least ``clip_level / surface_span``.

    Under one illuminant the brightest diffuse surface (albedo ~0.9) is about 5–10 times the
    log-average of a scene (mean albedos ~0.1–0.2), so in an image exposed that brightly (daylight,
    indoor: keys 0.1–0.5 of the clip level) a clipped pixel may well be white paper, sky or a
    sunlit wall whose true radiance is just above the clip level; when the clip level is more
    than ``surface_span`` keys above the scene (night: the synthetic night streets have keys
    ≈ 0.05) the exposure was set for a dark scene and its clipped pixels see light sources or
    the surfaces right next to them.
    """
    return image_key(image, clip_level=clip_level) * positive(surface_span, "surface_span") >= clip_level


def planar_share(image, depth, *, clip_level: float = 1.0, ring_px: int = 4,
                 continue_tol: float = DEFAULT_CONTINUE_TOL, valid=None) -> float:
    """Share of the unclipped pixels within ``ring_px`` of a clipped region whose inverse depth is
    planar along both image axes (second difference within ``continue_tol``, relative): how far the
    depth around the highlights can carry :func:`source_layers`' planar-continuation test. Exact
    depth of a scene of planes and smooth objects is planar almost everywhere off its edges; a
    matched depth map is noisy at that scale. 1.0 when nothing is clipped.

    A pixel counts only when it and its four neighbours carry depth: NaN (unknown) and pixels outside
    ``valid`` (an ``(M, N)`` bool mask, e.g. where the matcher found a disparity before the holes were
    filled: a filled hole is smooth by construction, no evidence) count as not planar."""
    import cv2

    n, lab = region_labels(image, clip_level=clip_level)
    if n == 0:
        return 1.0
    z = np.asarray(depth, np.float64)
    inv = np.where(np.isfinite(z) & (z > 0), 1.0 / np.where(z > 0, z, 1.0), 0.0)
    clipped = (lab > 0).astype(np.uint8)
    near = cv2.dilate(clipped, np.ones((2 * ring_px + 1,) * 2, np.uint8)) > 0
    near &= cv2.dilate(clipped, np.ones((3, 3), np.uint8)) == 0
    p = np.pad(inv, 1, mode="edge")
    tol = continue_tol * np.maximum(inv, 1e-12)
    flat_x = np.abs(p[1:-1, 2:] - 2.0 * inv + p[1:-1, :-2]) <= tol
    flat_y = np.abs(p[2:, 1:-1] - 2.0 * inv + p[:-2, 1:-1]) <= tol
    known = ~np.isnan(z)
    if valid is not None:
        known &= np.asarray(valid, bool)
    known = cv2.erode(known.astype(np.uint8), np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8),
                      borderType=cv2.BORDER_REPLICATE) > 0
    flat_x &= known
    if not near.any():
        return 1.0
    return float((flat_x & flat_y)[near].mean())


def supported_sources(kinds, labels, depth, *, focal_px: float, min_lamp_px: int = DEFAULT_MIN_LAMP_PX,
                      max_source_radius_m: float = DEFAULT_MAX_SOURCE_RADIUS_M) -> np.ndarray:
    """:func:`source_layers` classes kept only where the 8-bit image and the depth support a lamp.

    A wrong source costs far more than a missed one (it puts ``key_ratio · K`` — thousands of clip
    levels — where the scene has a surface barely above the clip), so:

    * a clipped region of fewer than ``min_lamp_px`` pixels keeps its clipped value (class
      :data:`NONE`): a source of radius ≥ 1 px at ``L ≫ 1`` clips every pixel it touches, ``π + 4 + 1
      ≈ 8`` of them; smaller regions are sub-pixel sources or, far more often, lit surface just above
      the clip level (on the dev night streets, seeds 10 and 12: ~250 clipped regions of ≤ 9 px,
      none a lamp of ``lights.json``);
    * a region's source pixels are at most those of a disc of ``max_source_radius_m`` at the
      region's nearest depth, dilated by a pixel (``πr² + 4r + 1``, ``r = f·R/z``), the most central
      ones; the rest become lit surface. Matched depth is noisy on a clipped (textureless) region and
      makes the per-pixel test call large lit patches sources; the physical size of a lamp does not
      depend on that noise (and an infinite depth allows no source at all).

    Returns
    -------
    (M, N) uint8, a new array.
    """
    from scipy import ndimage

    n, lab = labels
    out = np.array(kinds, np.uint8, copy=True)
    if n == 0:
        return out
    min_lamp_px = int(min_lamp_px)
    f = positive(focal_px, "focal_px")
    rmax = positive(max_source_radius_m, "max_source_radius_m")
    z = np.asarray(depth, np.float64)
    z = np.where(np.isfinite(z) & (z > 0), z, np.inf)
    for k, sl in enumerate(ndimage.find_objects(lab, max_label=n), start=1):
        if sl is None:
            continue
        reg = lab[sl] == k
        sub = out[sl]
        if int(reg.sum()) < min_lamp_px:
            sub[reg] = NONE
            continue
        src = reg & (sub == SOURCE)
        ns = int(src.sum())
        if ns == 0:
            continue
        r = f * rmax / float(np.median(z[sl][reg]))  # median: one near outlier must not open the cap
        cap = int(math.floor(math.pi * r * r + 4.0 * r + 1.0)) if np.isfinite(r) else 0
        if ns > cap:
            ys, xs = np.nonzero(src)
            d2 = (ys - ys.mean()) ** 2 + (xs - xs.mean()) ** 2
            drop = np.argsort(d2, kind="stable")[cap:]
            sub[ys[drop], xs[drop]] = SURFACE
    return out


def dark_surround(image, labels, *, level: float = DEFAULT_SPOT_SURROUND, clip_level: float = 1.0) -> np.ndarray:
    """Boolean per label (index 0 False): the median luminance of the one-pixel ring around the region is below
    ``level · clip_level`` — a source standing out of its surroundings, not lit surface just above the clip."""
    import cv2
    from scipy import ndimage

    n, lab = labels
    out = np.zeros(n + 1, bool)
    if n == 0:
        return out
    ring_lab = cv2.dilate(lab.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int32)
    ring = (lab == 0) & (ring_lab > 0)
    y = _luma(np.asarray(image, np.float32))
    med = np.asarray(ndimage.median(y[ring], ring_lab[ring], np.arange(1, n + 1)), np.float64) if ring.any() \
        else np.zeros(n)
    out[1:] = np.nan_to_num(med, nan=0.0) < float(level) * float(clip_level)
    return out


def lamp_sources(image, depth, *, focal_px: float, labels=None, clip_level: float = 1.0,
                 min_planar_share: float = DEFAULT_MIN_PLANAR_SHARE, min_lamp_px: int = DEFAULT_MIN_LAMP_PX,
                 max_source_radius_m: float = DEFAULT_MAX_SOURCE_RADIUS_M,
                 spot_surround: float = DEFAULT_SPOT_SURROUND):
    """Per-pixel :data:`SOURCE` / :data:`SURFACE` / :data:`NONE` classes for spreading lamp light (the physical star).

    Where the depth is planar around the clipped regions (:func:`planar_share`) the per-pixel test of
    :func:`source_layers`; where it is not (depth matched from the pair) the lamp-shaped regions
    (:func:`lamp_shaped`) are source candidates whole and the others keep the per-pixel test's sources
    only. Then :func:`supported_sources`' physical size cap (a ``max_source_radius_m`` lamp at the
    region's median depth, the most central pixels), and in a dark-keyed image regions under
    ``min_lamp_px`` pixels stay sources only when their surroundings are dark (:func:`dark_surround`: a
    sub-pixel lamp, not a lit spot; in a bright exposure they are glints and stay). Without trusted depth
    the rest of a region keeps its clipped value (:data:`NONE`). Dev night streets (seeds 10, 12, matched
    depth): flux Spearman 0.48 / −0.34 (ungated: 0.02 / −0.61), star PSNR 32.8 / 32.1 dB (31.5 / 30.8)."""
    img = as_image(image, "image")
    labels = region_labels(img, clip_level=clip_level) if labels is None else labels
    n, lab = labels
    trusted = planar_share(img, depth, clip_level=clip_level) >= min_planar_share
    if trusted:
        kinds = source_layers(img, depth, clip_level=clip_level, focal_px=focal_px, labels=labels)
    else:  # weak per-pixel evidence: lamp-shaped regions hold a source, in the rest the layers' sources
        kinds = source_layers(img, depth, clip_level=clip_level, focal_px=focal_px, labels=labels)
        kinds[kinds == SURFACE] = NONE
        kinds[lamp_shaped(lab, n, width=img.shape[1])[lab]] = SOURCE
    kinds = supported_sources(kinds, labels, depth, focal_px=focal_px, min_lamp_px=1,
                              max_source_radius_m=max_source_radius_m)
    if n:
        from scipy import ndimage

        counts = np.r_[0, np.asarray(ndimage.sum(np.ones(lab.shape), lab, np.arange(1, n + 1)), np.int64)]
        spot = (counts < int(min_lamp_px)) & ~dark_surround(img, labels, level=spot_surround, clip_level=clip_level)
        spot[0] = False
        if explained_by_surfaces(img, clip_level=clip_level):  # daylight: small clipped spots are glints
            spot[:] = False
        kinds[spot[lab]] = NONE
    if not trusted:
        kinds[kinds == SURFACE] = NONE
    return kinds


def recover_highlights(image, *, depth=None, focal_px: float | None = None, method: str | None = None,
                       surface_span: float = DEFAULT_SURFACE_SPAN, min_lamp_px: int = DEFAULT_MIN_LAMP_PX,
                       max_source_radius_m: float = DEFAULT_MAX_SOURCE_RADIUS_M,
                       min_planar_share: float = DEFAULT_MIN_PLANAR_SHARE, valid=None, **options) -> np.ndarray:
    """The default recovery of clipped highlights ("auto"): energy where clipping means lamps, nothing elsewhere.

    * If :func:`explained_by_surfaces` (a bright key: daylight, indoor), the clipped pixels keep
      their clipped value — any boost is a guess that can only lose against doing nothing there.
    * Else (night, a dark key) with metric ``depth`` and ``focal_px`` the clipped regions get
      their energy from :func:`recover_energy` ``method="layers"`` (per-pixel source / lit
      surface), **only where the evidence holds** (issue 17: the default must never do worse
      than none): the depth must be planar around the clipped regions
      (:func:`planar_share` ≥ ``min_planar_share``) or the per-pixel test cannot tell a lamp from
      the wall it lights — the default matcher's depth fails it and then nothing is recovered
      (on the held-out night streets the layers recovery on matched depth lost up to 1 dB to
      none); and :func:`supported_sources` keeps sources only in regions of at least
      ``min_lamp_px`` pixels, each no larger than a ``max_source_radius_m`` lamp at its depth.
      ``valid`` (bool, the pixels where the matcher found a disparity before holes were filled)
      keeps filled holes out of that test. Without depth nothing is recovered: the footprint model (one radiance per image,
      no way to tell a lamp from the wall it lights) lost to no recovery on every held-out night
      street measured (``benchmarks/results/realism_photo.md``: 0.9–2.6 dB; issue 11's table:
      0.2 dB). ``method="footprint"`` asks for it anyway (lamp-shaped regions only).

    The thesis' rule (5.32) stays available as :func:`reference.highlights.restore_highlights`
    (``stereofx bokeh --highlights thesis``).

    Returns
    -------
    (M, N, 3) float32, linear HDR.
    """
    img = as_image(image, "image")
    clip_level = float(options.get("clip_level", 1.0))
    if explained_by_surfaces(img, clip_level=clip_level, surface_span=surface_span):
        return np.array(img, np.float32, copy=True)
    if depth is not None and focal_px is None:
        depth = None  # the depth terms need metres and a focal length
    if method is None:
        if depth is None:
            return np.array(img, np.float32, copy=True)
        method = "layers"
    if method == "layers" and depth is None:
        method = "footprint"
    opts = dict(options)
    if depth is not None:
        opts.update(depth=depth, focal_px=focal_px)
    if method == "layers":
        labels = region_labels(img, clip_level=clip_level)
        if planar_share(img, depth, clip_level=clip_level, valid=valid) < min_planar_share:
            return np.array(img, np.float32, copy=True)
        kinds = source_layers(img, depth, clip_level=clip_level, focal_px=focal_px, labels=labels)
        kinds = supported_sources(kinds, labels, depth, focal_px=focal_px, min_lamp_px=min_lamp_px,
                                  max_source_radius_m=max_source_radius_m)
        return recover_energy(img, method=method, kinds=kinds, **opts)
    out = recover_energy(img, method=method, **opts)
    if method == "footprint":
        # without per-pixel classes only lamp-shaped regions are sources: large or elongated clipped
        # regions (lit walls, windows, signs) keep their clipped value instead of a lamp's radiance
        n, lab = region_labels(img, clip_level=clip_level)
        keep = lamp_shaped(lab, n, width=img.shape[1])
        revert = (lab > 0) & ~keep[lab]
        out[revert] = img[revert]
    return out


def lamp_shaped(labels, n: int, *, width: int, max_radius_frac: float = 0.03, max_aspect: float = 1.5,
                elongated_above_px: int = DEFAULT_BOUND_ABOVE_PX) -> np.ndarray:
    """Boolean per label (index 0 = background, False): regions that can be one lamp's image — the
    thesis' shape filter (5.27) without its lower size bound: bounding box ``< max_radius_frac``
    of the width across, and, above ``elongated_above_px`` pixels, an aspect ratio below ``max_aspect``."""
    from scipy import ndimage

    ok = np.zeros(n + 1, bool)
    for k, sl in enumerate(ndimage.find_objects(labels, max_label=n), start=1):
        if sl is None:
            continue
        hh, ww = sl[0].stop - sl[0].start, sl[1].stop - sl[1].start
        area = int((labels[sl] == k).sum())
        aspect = max(hh, ww) / max(1, min(hh, ww))
        ok[k] = max(hh, ww) / 2.0 < max_radius_frac * width and (area <= elongated_above_px or aspect < max_aspect)
    return ok
