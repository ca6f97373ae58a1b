"""Clipped-highlight registration and recovery (thesis §5.4, eqs. 5.26–5.32; SPEC §4).

Shared by the bokeh and the star effects. Three steps:

1. :func:`find_highlights` — regions of clipped pixels (:func:`clipped_regions`: the thesis'
   4-connected ``R = G = B = Gmax``, 5.26, with ``clip_rule="exact"``; by default also 8-bit/JPEG
   clipping a few codes below 255, 8-connected), the shape filter (5.27), the centroid (5.28, with the erratum fixed: the
   thesis prints ``µ01/µ10`` for y, the centroid is ``µ01/µ00``), the colour from the most
   saturated neighbour (5.29) and the colour class (5.31) with its weight (5.30).
2. :func:`estimate_luminance` — ``V_S = C_intensity · C_color(S) · d(p_S)²`` (5.32) from the
   disparity sampled at the highlight, with a fallback to the disparity of the
   surrounding valid pixels when the highlight itself has none (occlusion, thesis
   Fig. 6.14); each highlight says where its disparity came from (``depth_source``).
3. :func:`restore_highlights` — an HDR image: the highlight's colour painted back onto its
   clipped pixels and its energy ``V_S`` placed at ``p_S`` and spread by a Gaussian of
   random (seeded) window 2–5 px.

Units and conventions
---------------------
Images are float32 ``(M, N, 3)`` linear RGB; a clipped pixel is exactly ``1.0`` in all
three channels (``reference.io`` decodes 8-bit 255 to 1.0 exactly). Disparity is float32
``(M, N)`` in pixels, NaN invalid. Hue and saturation are measured on the sRGB-encoded
values, like the thesis (its hue limits 30°/75°/165°/330° are perceptual categories set on
encoded values); the restored ``color`` is the linear RGB whose sRGB encoding has exactly
that hue and saturation and HSV value 1 (max channel 1). ``V_S`` is an HSV value in units
of ``Gmax = 1``: the restored point carries ``V_S · color`` in total.

Example
-------
>>> import numpy as np
>>> img = np.full((40, 300, 3), 0.05, np.float32)
>>> yy, xx = np.mgrid[:40, :300]
>>> img[(xx - 30) ** 2 + (yy - 20) ** 2 <= 25] = 1.0          # a clipped disc, r = 5
>>> img[(xx - 30) ** 2 + (yy - 20) ** 2 == 36] = (1.0, 0.5, 0.1)  # an orange fringe
>>> [h.color_class for h in find_highlights(img)]
['yellow']
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .color import linear_to_srgb, rgb_to_hsv, srgb_to_linear, hsv_to_rgb
from .errors import StereofxError
from .validation import as_disparity, as_image, positive

__all__ = [
    "Highlight",
    "CLASS_WEIGHTS",
    "FALLBACKS",
    "DEFAULTS",
    "color_class",
    "find_highlights",
    "estimate_luminance",
    "restore_highlights",
    "highlights_table",
    "clipped_mask",
    "clipped_regions",
    "CLIP_RULES",
]

#: Colour-class weights ``C_color`` (5.30).
CLASS_WEIGHTS: dict[str, float] = {"red": 0.3, "yellow": 1.0, "green": 0.4, "other": 0.2}

#: What to do with a highlight whose own disparity is invalid (see :func:`estimate_luminance`).
FALLBACKS = ("median", "far", "none")
#: Defaults of the luminance estimate (5.32), each written once: ``strength`` is its ``C_intensity``
#: (1 in the thesis), ``fallback`` one of :data:`FALLBACKS`. The bokeh's and the star's defaults read these.
DEFAULTS = {"strength": 1.0, "fallback": "median"}

#: Rules for a clipped pixel (:func:`clipped_regions`): "auto" reads 8-bit/JPEG clipping, "exact" is 5.26.
CLIP_RULES = ("auto", "exact")
#: 8-bit tolerance (sRGB codes below the brightest): JPEG q90 rings a clipped core down to 247–254
JPEG_CLIP_CODES = 10
#: a tolerant region's surroundings must fall this many codes further (a core, not a bright surface)
PLATEAU_DROP_CODES = 20

#: Below this (encoded) saturation a highlight has no hue to speak of: class "other".
GREY_SATURATION = 0.05


@dataclass(frozen=True)
class Highlight:
    """One registered highlight (a clipped region of :func:`clipped_regions` that passed the shape filter).

    Attributes
    ----------
    index : int
        Position in the list returned by :func:`find_highlights`.
    x, y : float
        Centroid ``p_S`` (5.28) in pixels, ``x`` the column, ``y`` the row (pixel centres
        at integers).
    radius_px : float
        Circumradius ``R_S``: radius of the smallest circle centred at ``p_S`` that covers
        every pixel of the region (distance to the farthest pixel centre + 0.5 px).
    area_px : int
        Number of clipped pixels ``µ00``.
    aspect : float
        Bounding-box aspect ratio ``λ_S ≥ 1`` (long side / short side).
    bbox : tuple of int
        ``(x0, y0, x1, y1)``, end exclusive.
    hue_deg, saturation : float
        HSV hue (degrees) and saturation of the most saturated pixel within
        ``1.5·R_S`` of ``p_S`` (5.29), on sRGB-encoded values.
    color : tuple of float
        Recovered colour, linear RGB with max channel 1.
    color_class : str
        ``"red"``, ``"yellow"``, ``"green"`` or ``"other"`` (5.31).
    c_color : float
        Class weight ``C_color`` (5.30).
    disparity : float
        Disparity used for ``V_S`` (px); NaN until :func:`estimate_luminance` ran, or when
        none was found.
    depth_source : str
        ``"region"`` (valid disparity inside the highlight), ``"fallback"`` (from the
        surrounding valid pixels), ``"none"`` (no disparity: no luminance) or
        ``"unset"`` (not estimated yet).
    luminance : float
        ``V_S`` (5.32), HSV value in units of Gmax; NaN until estimated.
    blur_px : float
        Window of the Gaussian that spread the restored point (px); NaN until restored.
    """

    index: int
    x: float
    y: float
    radius_px: float
    area_px: int
    aspect: float
    bbox: tuple
    hue_deg: float
    saturation: float
    color: tuple
    color_class: str
    c_color: float
    disparity: float = float("nan")
    depth_source: str = "unset"
    luminance: float = float("nan")
    blur_px: float = float("nan")

    def as_dict(self) -> dict:
        """Plain dict (JSON-friendly: tuples become lists)."""
        d = dataclasses.asdict(self)
        d["bbox"] = [int(v) for v in self.bbox]
        d["color"] = [float(v) for v in self.color]
        return d


def highlights_table(highlights) -> list[dict]:
    """The highlights as a list of dicts, one per highlight (``pandas.DataFrame(table)`` works)."""
    return [h.as_dict() for h in highlights]


def color_class(hue_deg: float, saturation: float = 1.0) -> str:
    """Colour class of a hue (5.31): red ``H<30 ∨ H≥330``, yellow ``30≤H<75``,
    green ``75≤H<165``, other otherwise.

    A hue-less (grey, ``saturation < GREY_SATURATION``) highlight is "other": its hue is
    undefined (HSV gives 0°, which the thesis' rule would call red).
    """
    h = float(hue_deg) % 360.0
    if saturation < GREY_SATURATION:
        return "other"
    if h < 30.0 or h >= 330.0:
        return "red"
    if h < 75.0:
        return "yellow"
    if h < 165.0:
        return "green"
    return "other"


def clipped_mask(image, *, clip_level: float = 1.0, clip_rule: str = "auto") -> np.ndarray:
    """Boolean ``(M, N)``: the clipped pixels (:func:`clipped_regions`; ``clip_rule="exact"``:
    ``R = G = B ≥ clip_level``, 5.26)."""
    img = as_image(image)
    return _clip_mask(img, float(positive(clip_level, "clip_level")), clip_rule) > 0


def checked_image(image) -> np.ndarray:
    """:func:`reference.validation.as_image`, with a fast path for float32 ``(M, N, 3)``
    input (one OpenCV pass for finiteness and sign, no copy)."""
    import cv2

    a = image
    if isinstance(a, np.ndarray) and a.dtype == np.float32 and a.ndim == 3 and a.shape[2] == 3 \
            and a.flags.c_contiguous and a.size:
        # one pass: no NaN/inf and nothing below 0
        if cv2.checkRange(a.reshape(-1, 1), True, 0.0, float(np.finfo(np.float32).max))[0]:
            return a
    return as_image(image)


def _on_8bit_grid(v: np.ndarray, clip_level: float, encoded: bool) -> bool:
    """True when the values are 8-bit codes (decoded or not): an 8-bit/JPEG photo, not float HDR."""
    flat = v.reshape(-1)
    sample = flat[:: max(1, flat.size // 4096)][:4096] / clip_level
    codes = 255.0 * (sample if encoded else linear_to_srgb(np.clip(sample, 0.0, 1.0)))
    return bool(np.all(np.abs(codes - np.round(codes)) < 0.02))


def _clip_mask(img: np.ndarray, clip_level: float, clip_rule: str = "auto", encoded: bool = False) -> np.ndarray:
    """The one rule for a clipped pixel (uint8 mask, 0/1); see :func:`clipped_regions`."""
    import cv2

    if clip_rule not in CLIP_RULES:
        raise StereofxError(f"clip_rule must be one of {', '.join(CLIP_RULES)}, got {clip_rule!r}")
    big = float(np.finfo(np.float32).max)
    exact = (cv2.inRange(img, (clip_level,) * 3, (big,) * 3) > 0).view(np.uint8)
    if clip_rule == "exact" or img.size == 0:
        return exact
    v = np.minimum(np.minimum(img[..., 0], img[..., 1]), img[..., 2])  # many times img.min(axis=2)
    vmax = float(v.max())
    if vmax > clip_level * (1.0 + 1e-6) or not _on_8bit_grid(v, clip_level, encoded):
        return exact  # float HDR input: its clipping (if any) is exact
    top = 255.0 * (vmax / clip_level if encoded else float(linear_to_srgb(np.float32(vmax / clip_level))))
    if top < 255.0 - JPEG_CLIP_CODES - 0.5:
        return exact  # the brightest pixel is far from the top code: nothing clipped near 255
    level = top - JPEG_CLIP_CODES - 0.5
    to_lin = (lambda c: c / 255.0) if encoded else (lambda c: float(srgb_to_linear(np.float32(c / 255.0))))
    near = (v >= to_lin(level) * clip_level).view(np.uint8)
    n, lab = cv2.connectedComponents(near, connectivity=8, ltype=cv2.CV_32S)
    if n <= 1:
        return exact
    # plateau condition: a clipped core ends in a fall-off; a bright surface thresholded near its
    # top continues just below the level (its outer ring's median within PLATEAU_DROP_CODES of it)
    ring_lab = cv2.dilate(lab.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int32)
    ring = (near == 0) & (ring_lab > 0)
    from scipy import ndimage

    idx = np.arange(1, n)
    ring_med = np.asarray(ndimage.median(v[ring], ring_lab[ring], idx), np.float64) if ring.any() \
        else np.full(n - 1, np.nan)
    falls = np.nan_to_num(ring_med, nan=big) <= to_lin(level - PLATEAU_DROP_CODES) * clip_level
    has_exact = np.zeros(n, bool)
    has_exact[np.unique(lab[exact > 0])] = True
    # a region with exactly clipped pixels grows to its near-max pixels only where the codec broke its
    # plateau: a pixel below 255 with all four neighbours near-max (JPEG ringing). A lossless 8-bit
    # image's near-max pixels around a 255 core are its anti-aliased rim: that core stays as it is
    inner = cv2.erode(near, np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8), borderType=cv2.BORDER_REPLICATE)
    broken = np.zeros(n, bool)
    broken[np.unique(lab[(inner > 0) & (exact == 0)])] = True
    keep = np.r_[False, np.where(has_exact[1:], broken[1:], falls)]
    return (keep[lab] | (exact > 0)).view(np.uint8)


def _components(mask: np.ndarray, connectivity: int = 8):
    """Connected components: labels, stats (x, y, w, h, area), centroids (µ10/µ00, µ01/µ00)."""
    import cv2

    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=connectivity,
                                                                    ltype=cv2.CV_32S)
    return n, labels, stats, centroids


#: connectivity of a clipped region per rule: the thesis' 4 (5.26) with "exact", 8 otherwise (a lamp's
#: anti-aliased or JPEG-ringed core touches diagonally). The one definition: every caller goes through
#: :func:`_clipped_components` / :func:`clipped_regions`
CLIP_CONNECTIVITY = {"auto": 8, "exact": 4}


def _clipped_components(img, clip_level: float, clip_rule: str = "auto", encoded: bool = False):
    """:func:`_components` of the clipped pixels under ``clip_rule`` (:data:`CLIP_CONNECTIVITY`)."""
    mask = _clip_mask(img, float(clip_level), clip_rule, encoded)
    return _components(mask, CLIP_CONNECTIVITY[clip_rule])


def clipped_regions(image, *, clip_level: float = 1.0, clip_rule: str = "auto"):
    """``(n, labels)``: the clipped regions of an image — the one definition that highlight
    registration, lamp-energy recovery and the stars share (label 0 = not clipped).

    ``clip_rule="exact"`` is the thesis' (5.26): pixels with ``R = G = B ≥ clip_level``,
    4-connected. ``"auto"`` (the default) also reads 8-bit/JPEG clipping: JPEG's ringing keeps
    a clipped lamp's core a few codes below 255 (a one-pixel lamp at quality 90 comes out at
    247–254), so when the image is 8-bit (its values on the 256 codes) and its brightest pixel
    (smallest channel) is within ``JPEG_CLIP_CODES`` of 255, the pixels within
    ``JPEG_CLIP_CODES`` of that brightest code also clip — 8-connected, and only in regions
    that are a plateau with a fall-off: the median of the ring just outside the region is at
    least ``PLATEAU_DROP_CODES`` further below (a bright wall thresholded near its top goes on
    just below the level and does not pass). A region that holds exactly clipped pixels keeps
    just those unless its plateau is broken — a pixel below 255 whose four neighbours are all
    near-max (JPEG ringing inside a core); in a lossless image the near-max pixels around a
    255 core are its anti-aliased rim, so PNG lamps are registered as by the exact rule.
    Float HDR input (values off the 8-bit grid, or above ``clip_level``) keeps the exact rule.
    """
    img = checked_image(image)
    n, labels, _, _ = _clipped_components(img, float(positive(clip_level, "clip_level")), clip_rule)
    return int(n - 1), labels


def find_highlights(image, *, clip_level: float = 1.0, max_aspect: float = 1.5, min_radius_px: float = 2.0,
                    max_radius_frac: float = 0.03, neighborhood: float = 1.5, shape_filter: bool = True,
                    gamma_space: bool = False, clip_rule: str = "auto") -> list[Highlight]:
    """Register the clipped highlights of an image (5.26–5.31).

    Parameters
    ----------
    image : (M, N, 3) float array
        Linear RGB; clipped pixels are ``>= clip_level`` in all channels (exactly 1.0 for
        decoded 8-bit photos).
    clip_level : float
        ``Gmax``; 1.0 for images read by :mod:`reference.io`.
    max_aspect : float
        Keep regions whose bounding box has ``λ_S < max_aspect`` (5.27, 1.5). A region cut by
        the frame's edge (not considered by the thesis) is judged as if mirrored across it, so
        a lamp half out of the frame still counts as round.
    min_radius_px, max_radius_frac : float
        Keep ``min_radius_px < R_S < max_radius_frac · Ncols`` (5.27: 2 and 0.03).
    neighborhood : float
        Colour search radius in units of ``R_S`` (5.29: 1.5).
    shape_filter : bool
        ``False`` keeps every clipped region (any size and shape): what the Photoshop
        tutorials use (the uniform-star baseline, SPEC §7).
    gamma_space : bool
        ``image`` holds sRGB-encoded values already (the thesis' maths); hue and
        saturation are then read off directly and ``color`` is encoded too.
    clip_rule : {"auto", "exact"}
        Which pixels clip (:func:`clipped_regions`): ``"auto"`` also reads 8-bit/JPEG clipping
        (8-connected); ``"exact"`` is the thesis' ``R = G = B ≥ clip_level``, 4-connected.

    Returns
    -------
    list of Highlight
        Ordered by row-major position of the regions' first pixel.
    """
    return _find_highlights(checked_image(image), clip_level=clip_level, max_aspect=max_aspect,
                            min_radius_px=min_radius_px, max_radius_frac=max_radius_frac, neighborhood=neighborhood,
                            shape_filter=shape_filter, gamma_space=gamma_space, clip_rule=clip_rule)


def _find_highlights(img, *, clip_level, max_aspect, min_radius_px, max_radius_frac, neighborhood, shape_filter,
                     gamma_space, clip_rule="auto") -> list[Highlight]:
    """:func:`find_highlights` on an already checked float32 image."""
    positive(clip_level, "clip_level")
    if max_aspect < 1:
        raise StereofxError(f"max_aspect must be ≥ 1, got {max_aspect!r}")
    positive(neighborhood, "neighborhood")
    h_img, w_img = img.shape[:2]
    n, labels, stats, centroids = _clipped_components(img, float(clip_level), clip_rule, gamma_space)
    if n <= 1:
        return []
    bw = stats[1:, 2].astype(np.float64)
    bh = stats[1:, 3].astype(np.float64)
    aspect = np.maximum(bw, bh) / np.minimum(bw, bh)
    # A lamp cut by the frame's edge is a partial disc: judge its shape by the part that would
    # mirror into a whole one (a half disc counts as round, a streak along the edge does not).
    x0, y0 = stats[1:, 0], stats[1:, 1]
    cut_x = (x0 == 0) | (x0 + stats[1:, 2] == w_img)
    cut_y = (y0 == 0) | (y0 + stats[1:, 3] == h_img)
    aspect = np.where(cut_x & ~cut_y, np.maximum(bw / bh, bh / (2.0 * bw)), aspect)
    aspect = np.where(cut_y & ~cut_x, np.maximum(bh / bw, bw / (2.0 * bh)), aspect)
    aspect = np.maximum(np.where(cut_x & cut_y, np.maximum(bw / (2.0 * bh), bh / (2.0 * bw)), aspect), 1.0)
    max_r = max_radius_frac * w_img
    if shape_filter:
        # Cheap bounds before the exact radius: max(w, h)/2 ≤ R ≤ hypot(w, h) + 0.5 (the centroid
        # lies in the bounding box, so no pixel centre is farther than its diagonal).
        cand = (aspect < max_aspect) & (np.maximum(bw, bh) / 2.0 < max_r) & (np.hypot(bw, bh) + 0.5 > min_radius_px)
    else:
        cand = np.ones(n - 1, bool)
    if not cand.any():
        return []
    # Exact circumradius about the centroid for the candidates.
    r2 = np.zeros(n, np.float64)
    cand_idx = np.nonzero(cand)[0]
    if cand_idx.size <= 4096:  # few candidates: their bounding boxes only
        for k in cand_idx:
            x0, y0, ww, hh = stats[k + 1, :4]
            yy, xx = np.nonzero(labels[y0:y0 + hh, x0:x0 + ww] == k + 1)
            r2[k + 1] = float(((xx + (x0 - centroids[k + 1, 0])) ** 2 + (yy + (y0 - centroids[k + 1, 1])) ** 2).max())
    else:  # many: one pass over all clipped pixels
        ys, xs = np.nonzero(labels)
        lab = labels[ys, xs]
        keep_pix = cand[lab - 1]
        ys, xs, lab = ys[keep_pix], xs[keep_pix], lab[keep_pix]
        np.maximum.at(r2, lab, (xs - centroids[lab, 0]) ** 2 + (ys - centroids[lab, 1]) ** 2)
    radius = np.sqrt(r2[1:]) + 0.5
    if shape_filter:
        cand &= (radius > min_radius_px) & (radius < max_r)
    keep = np.nonzero(cand)[0]
    cx_all, cy_all = centroids[keep + 1, 0], centroids[keep + 1, 1]
    hue, sat, col = _neighbour_colours(img, cx_all, cy_all, neighborhood * radius[keep], gamma_space)
    out: list[Highlight] = []
    for i, k in enumerate(keep):
        label = k + 1
        cls = color_class(float(hue[i]), float(sat[i]))
        x0, y0, ww, hh = (int(v) for v in stats[label, :4])
        out.append(Highlight(index=len(out), x=float(cx_all[i]), y=float(cy_all[i]), radius_px=float(radius[k]),
                             area_px=int(stats[label, 4]), aspect=float(aspect[k]), bbox=(x0, y0, x0 + ww, y0 + hh),
                             hue_deg=float(hue[i]), saturation=float(sat[i]),
                             color=tuple(float(v) for v in col[i]), color_class=cls, c_color=CLASS_WEIGHTS[cls]))
    return out


def _disc_pixels(shape, cx, cy, radius):
    """Row, column and owner index of the pixels within ``radius[i]`` of ``(cx[i], cy[i])``,
    owners ascending. Vectorised: highlights are grouped by their integer half-size."""
    rows, cols = shape[:2]
    cx, cy, radius = (np.asarray(v, np.float64).reshape(-1) for v in (cx, cy, radius))
    n = cx.size
    if n == 0:
        z = np.zeros(0, np.int64)
        return z, z, z
    half = np.ceil(radius).astype(np.int64) + 1
    parts = []
    for k in np.unique(half):
        idx = np.nonzero(half == k)[0]
        d = np.arange(-k, k + 1)
        dy, dx = (a.reshape(-1) for a in np.meshgrid(d, d, indexing="ij"))
        y = np.floor(cy[idx]).astype(np.int64)[:, None] + dy[None, :]
        x = np.floor(cx[idx]).astype(np.int64)[:, None] + dx[None, :]
        ok = ((x - cx[idx, None]) ** 2 + (y - cy[idx, None]) ** 2 <= radius[idx, None] ** 2)
        ok &= (y >= 0) & (y < rows) & (x >= 0) & (x < cols)
        own = np.broadcast_to(idx[:, None], ok.shape)
        parts.append((y[ok], x[ok], own[ok]))
    ys = np.concatenate([p[0] for p in parts])
    xs = np.concatenate([p[1] for p in parts])
    owner = np.concatenate([p[2] for p in parts])
    order = np.argsort(owner, kind="stable")
    return ys[order], xs[order], owner[order]


def _neighbour_colours(img, cx, cy, radius, gamma_space):
    """Hue, saturation (encoded HSV) and linear colour of the most saturated pixel within
    ``radius`` of each centroid (5.29), vectorised over the highlights. Ties go to the
    brighter pixel (a fringe rather than a dark noisy one)."""
    n = len(cx)
    if n == 0:
        return np.zeros(0), np.zeros(0), np.zeros((0, 3))
    ys, xs, owner = _disc_pixels(img.shape, cx, cy, radius)
    px = np.minimum(img[ys, xs], 1.0)
    r, g, b = px[:, 0], px[:, 1], px[:, 2]
    mx, mn = np.maximum(np.maximum(r, g), b), np.minimum(np.minimum(r, g), b)  # faster than axis=1
    if not gamma_space:  # the encoding is monotonic: encode just the extremes
        mx, mn = linear_to_srgb(mx), linear_to_srgb(mn)
    sat = np.where(mx > 0, (mx - mn) / np.where(mx > 0, mx, 1.0), 0.0)
    score = sat * 4.0 + mx * 1e-3
    # owners are contiguous and ascending: the first pixel reaching its owner's best score
    starts = np.r_[0, np.nonzero(np.diff(owner))[0] + 1]
    counts = np.diff(np.r_[starts, owner.size])
    top = np.repeat(np.maximum.reduceat(score, starts), counts)
    hits = np.flatnonzero(score >= top)
    _, first = np.unique(owner[hits], return_index=True)
    best = hits[first]
    sel = px[best]
    hsv = rgb_to_hsv(sel if gamma_space else linear_to_srgb(sel))
    hue, s = hsv[:, 0].astype(np.float64), hsv[:, 1].astype(np.float64)
    enc_col = hsv_to_rgb(np.stack([hue, s, np.ones(n)], axis=1).astype(np.float32))
    col = enc_col if gamma_space else srgb_to_linear(enc_col)
    return hue, s, np.asarray(col, np.float64)


def _sample_disparity(disp, h: Highlight, fallback: str, min_valid: int):
    """Median valid disparity on the highlight's disc; else from growing rings around it."""
    rows, cols = disp.shape
    r = max(h.radius_px, 1.0)

    def window(rad):
        x0, x1 = max(0, int(np.floor(h.x - rad))), min(cols, int(np.ceil(h.x + rad)) + 1)
        y0, y1 = max(0, int(np.floor(h.y - rad))), min(rows, int(np.ceil(h.y + rad)) + 1)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        return disp[y0:y1, x0:x1], (xx - h.x) ** 2 + (yy - h.y) ** 2

    vals, dist2 = window(r)
    own = vals[(dist2 <= r * r) & np.isfinite(vals)]
    if own.size:
        return float(np.median(own)), "region"
    if fallback == "none":
        return float("nan"), "none"
    inner = r
    outer = 2.0 * r + 2.0
    limit = float(np.hypot(rows, cols))
    while inner < limit:
        vals, dist2 = window(outer)
        ring = vals[(dist2 > inner * inner) & (dist2 <= outer * outer) & np.isfinite(vals)]
        if ring.size >= min_valid or outer >= limit:
            if ring.size == 0:
                inner, outer = outer, outer * 2.0
                continue
            if fallback == "far":
                return float(np.percentile(ring, 10.0)), "fallback"
            return float(np.median(ring)), "fallback"
        outer *= 2.0
    return float("nan"), "none"


def estimate_luminance(highlights, disparity, *, strength: float = DEFAULTS["strength"],
                       fallback: str = DEFAULTS["fallback"], min_valid: int = 8) -> list[Highlight]:
    """Fill in each highlight's disparity and luminance ``V_S`` (5.32).

    ``V_S = C_intensity · C_color(S) · d(p_S)²`` with ``C_intensity = strength``, ``d(p_S)``
    the median valid disparity on the highlight's disc (negative disparities count as 0).

    Parameters
    ----------
    highlights : list of Highlight
        From :func:`find_highlights`.
    disparity : (M, N) float array
        Pixels, NaN invalid (relative disparity of a self-calibrated pair is fine:
        ``strength`` absorbs the unknown scale).
    strength : float
        ``C_intensity`` ≥ 0.
    fallback : {"median", "far", "none"}
        For a highlight without valid disparity (occluded, unmatched): ``"median"`` of the
        valid disparities in the nearest ring around it holding at least ``min_valid``
        of them (rings double in radius); ``"far"`` their 10th percentile (an occluded
        region belongs to the farther surface); ``"none"`` gives it no luminance and so no
        star — the thesis' behaviour (Fig. 6.14). Highlights that used it have
        ``depth_source == "fallback"``.
    min_valid : int
        Valid pixels a ring needs before its disparities are trusted.

    Returns
    -------
    list of Highlight
        New objects; ``luminance`` is NaN where no disparity was found.
    """
    strength = positive(strength, "strength", allow_zero=True)
    if fallback not in FALLBACKS:
        raise StereofxError(f"fallback must be one of {', '.join(FALLBACKS)}, got {fallback!r}")
    disp = np.asarray(disparity, dtype=np.float32)
    if disp.ndim != 2:
        raise StereofxError(f"disparity must have shape (M, N), got {disp.shape}")
    hs = list(highlights)
    own = _region_medians(disp, hs)
    out = []
    for h, d in zip(hs, own):
        if np.isfinite(d):
            source = "region"
        else:
            d, source = _sample_disparity(disp, h, fallback, int(min_valid))
        v = strength * h.c_color * max(d, 0.0) ** 2 if np.isfinite(d) else float("nan")
        out.append(dataclasses.replace(h, disparity=float(d), depth_source=source, luminance=float(v)))
    return out


def _region_medians(disp, hs) -> np.ndarray:
    """Median valid disparity on each highlight's disc (radius ``max(R_S, 1)``), NaN if none."""
    n = len(hs)
    med = np.full(n, np.nan)
    if n == 0:
        return med
    cx = np.array([h.x for h in hs])
    cy = np.array([h.y for h in hs])
    r = np.maximum(np.array([h.radius_px for h in hs]), 1.0)
    ys, xs, owner = _disc_pixels(disp.shape, cx, cy, r)
    vals = disp[ys, xs]
    ok = np.isfinite(vals)
    vals, owner = vals[ok].astype(np.float64), owner[ok]
    if vals.size == 0:
        return med
    order = np.lexsort((vals, owner))
    vals, owner = vals[order], owner[order]
    starts = np.r_[0, np.nonzero(np.diff(owner))[0] + 1]
    ends = np.r_[starts[1:], owner.size]
    lo = starts + (ends - starts - 1) // 2
    hi = starts + (ends - starts) // 2
    med[owner[starts]] = 0.5 * (vals[lo] + vals[hi])
    return med


def _window_sigma(window_px: float) -> float:
    """Gaussian σ for a window edge length, OpenCV's rule ``0.3·((w−1)/2 − 1) + 0.8``."""
    return 0.3 * ((window_px - 1.0) * 0.5 - 1.0) + 0.8


def restore_highlights(image, disparity, *, strength: float = DEFAULTS["strength"], rng=None,
                       seed: int | None = None, highlights=None, fallback: str = DEFAULTS["fallback"],
                       blur_px=(2.0, 5.0), paint_color: bool = True, **find_options):
    """HDR image with the clipped highlights restored (5.29–5.32).

    For each highlight: its clipped pixels get the recovered colour (max channel 1) when
    ``paint_color``; then the energy ``V_S · color`` is put at the centroid ``p_S`` (a
    sub-pixel point) and spread by a normalised Gaussian whose window is drawn uniformly
    from ``blur_px`` (2–5 px; σ from OpenCV's window rule), so the restored light is a
    small bright blob like a real lamp's image.

    Parameters
    ----------
    image : (M, N, 3) float array
        Linear RGB, clipped pixels exactly 1.
    disparity : (M, N) float array
        Pixels, NaN invalid.
    strength : float
        ``C_intensity`` of (5.32).
    rng : numpy.random.Generator, optional
        Source of the blur sizes; else ``seed`` (default 0) seeds a new one. Same seed →
        identical output.
    highlights : list of Highlight, optional
        Use these instead of :func:`find_highlights` (their luminance is recomputed).
    fallback : {"median", "far", "none"}
        See :func:`estimate_luminance`.
    blur_px : (float, float)
        Range of the random Gaussian window.
    **find_options
        Passed to :func:`find_highlights`.

    Returns
    -------
    hdr : (M, N, 3) float32
        Linear RGB, values above 1 at the highlights.
    highlights : list of Highlight
        With ``disparity``, ``depth_source``, ``luminance`` and ``blur_px`` filled in.
    """
    img = as_image(image)
    disp = as_disparity(disparity, shape=img.shape)
    if rng is None:
        rng = np.random.default_rng(0 if seed is None else seed)
    lo, hi = (float(v) for v in blur_px)
    if not (0 < lo <= hi):
        raise StereofxError(f"blur_px must be (low, high) with 0 < low ≤ high, got {blur_px!r}")
    hs = find_highlights(img, **find_options) if highlights is None else list(highlights)
    hs = estimate_luminance(hs, disp, strength=strength, fallback=fallback)
    hdr = img.copy()
    rows, cols = img.shape[:2]
    clip_level = float(find_options.get("clip_level", 1.0))
    clip_all = _clip_mask(checked_image(img), clip_level, find_options.get("clip_rule", "auto"),
                          bool(find_options.get("gamma_space", False))) > 0
    out = []
    for h in hs:
        window = float(rng.uniform(lo, hi))
        out.append(dataclasses.replace(h, blur_px=window))
        col = np.asarray(h.color, np.float32)
        if paint_color:
            x0, y0, x1, y1 = h.bbox
            sub = hdr[y0:y1, x0:x1]
            clipped = clip_all[y0:y1, x0:x1].copy()
            yy, xx = np.mgrid[y0:y1, x0:x1]
            clipped &= (xx - h.x) ** 2 + (yy - h.y) ** 2 <= h.radius_px ** 2
            sub[clipped] = col
        if not (np.isfinite(h.luminance) and h.luminance > 0):
            continue
        sigma = _window_sigma(window)
        rad = int(np.ceil(3.0 * sigma)) + 1
        cx, cy = int(round(h.x)), int(round(h.y))
        x0, x1 = max(0, cx - rad), min(cols, cx + rad + 1)
        y0, y1 = max(0, cy - rad), min(rows, cy + rad + 1)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        g = np.exp(-((xx - h.x) ** 2 + (yy - h.y) ** 2) / (2.0 * sigma * sigma))
        total = g.sum()
        if total <= 0:
            continue
        hdr[y0:y1, x0:x1] += (h.luminance * g / total)[..., None].astype(np.float32) * col
    return hdr, out
