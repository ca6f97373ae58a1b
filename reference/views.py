"""Both views: the effects rendered on the left *and* the right image of a pair, consistently (issue 22).

A stereo display or a VR viewer shows both images; the effect must then agree between
them — the same fog thickness on the same surface, the same lens focused at the same
distance, the same star on the same lamp. Applied to each view on its own it does not:
the two depth maps, mattes and detected highlights differ, which shows as shimmer or
binocular rivalry. Here everything is decided once, in the left (base) view, and carried
to the right view through the disparity:

* **depth of the right view** (:func:`right_disparity`): the left disparity
  forward-warped to the right view with a z-buffer (``x_right = x_left − d``, the nearer
  surface wins); holes are the pixels the left camera cannot see. The left-right check
  resolves them: a matched right disparity (if given) is kept there when it is consistent
  with being hidden in the left view (its left correspondent shows something nearer);
  otherwise the hole takes the farther of its row neighbours (a disocclusion is
  background).
* **maps** (fog density/texture masks, brush strokes, the bokeh matte:
  :func:`carry_to_right`): backward-warped from the left view at ``x_right + d_right``;
  right pixels hidden in the left view take the value of the row neighbour of the same
  depth.
* **highlights** (:func:`match_highlights`): registered on the left with their luminance,
  matched to the clipped regions of the right image near ``x − d``; a matched lamp keeps
  the left one's colour, luminance and random draws, so it gets the same star (pattern,
  size, colour) and the same restored energy under bokeh. Lamps seen only by the right
  camera get their own.
* **lens**: one focus distance (from the left view's focus point or matte) and one
  aperture for both; each view is blurred with its own depth, so occlusion at its
  silhouettes is its own.

:func:`fog_views`, :func:`bokeh_views` and :func:`star_views` return a :class:`Views`
pair; ``mode="independent"`` renders each view on its own with the same options instead
(the comparison of :mod:`evaluation.consistency` and ``benchmarks/views.py``).
Output forms (side-by-side, red-cyan anaglyph, MPO) are written by
:func:`reference.io.write_views`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .errors import StereofxError
from .highlights import DEFAULTS as _HIGHLIGHTS
from .validation import as_disparity, as_image, as_mask, check_same_size

__all__ = ["Views", "MODES", "match_right", "forward_warp_disparity", "local_correspondence", "right_disparity",
           "carry_to_right",
           "warp_to_left", "match_highlights", "fog_views", "bokeh_views", "star_views"]

#: how the right view is made: ``"both"`` (decided once, carried through the disparity) or
#: ``"independent"`` (each view on its own, the naive way)
MODES = ("both", "independent")


@dataclass
class Views:
    """A left and a right result (linear float32 ``(M, N, 3)``) and what the right view used."""

    left: np.ndarray
    right: np.ndarray
    disparity_right: np.ndarray
    info: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- geometry
def match_right(left, right, *, method: str = "default", max_disparity: int) -> np.ndarray:
    """Disparity of the *right* view by matching the mirrored pair (px, NaN invalid).

    Mirroring both images turns the right view into a base view with the usual sign, so
    any matcher of :data:`reference.stereo.MATCHERS` works; the right pixel ``x`` sees the
    point the left pixel ``x + d_right`` sees.
    """
    from . import stereo

    left = as_image(left, "left image")
    right = as_image(right, "right image")
    check_same_size(left, right)
    d = stereo.match(np.ascontiguousarray(right[:, ::-1]), np.ascontiguousarray(left[:, ::-1]), method=method,
                     max_disparity=int(max_disparity))
    return np.ascontiguousarray(d[:, ::-1]).astype(np.float32)


def forward_warp_disparity(disparity, *, tol_px: float = 1.0) -> np.ndarray:
    """The left disparity splatted into the right view (``x_right = round(x − d)``), nearer wins
    (the values landing on a pixel within ``tol_px`` of the largest are averaged).

    Returns ``(M, N)`` float32 with NaN where no left pixel lands (occluded in the left
    view, or cracks of at most a pixel on surfaces stretched in the right view).
    """
    d = np.asarray(disparity, np.float32)
    if d.ndim != 2:
        raise StereofxError(f"disparity must have shape (M, N), got {d.shape}")
    h, w = d.shape
    ys, xs = np.nonzero(np.isfinite(d))
    vals = d[ys, xs]
    xr = np.rint(xs - vals).astype(np.int64)
    ok = (xr >= 0) & (xr < w)
    flat, vals = ys[ok] * w + xr[ok], vals[ok]
    top = np.full(h * w, -np.inf, np.float32)
    np.maximum.at(top, flat, vals)  # z-buffer: the largest disparity is the nearest surface
    # pixels of that surface (within tol_px of the nearest) are averaged rather than the largest
    # kept: on a noisy estimate the maximum of colliding values is biased towards the camera
    same = vals >= top[flat] - np.float32(tol_px)
    acc = np.zeros(h * w, np.float64)
    cnt = np.zeros(h * w, np.float64)
    np.add.at(acc, flat[same], vals[same])
    np.add.at(cnt, flat[same], 1.0)
    out = np.full(h * w, np.nan, np.float32)
    hit = cnt > 0
    out[hit] = (acc[hit] / cnt[hit]).astype(np.float32)
    return out.reshape(h, w)


def _neighbours(valid: np.ndarray):
    """Column index of the nearest valid pixel to the left and to the right in each row (−1: none)."""
    h, w = valid.shape
    cols = np.broadcast_to(np.arange(w), (h, w))
    prev = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(valid, cols, w)[:, ::-1], axis=1)[:, ::-1]
    nxt = np.where(nxt >= w, -1, nxt)
    return prev, nxt


def _fill_background(d: np.ndarray) -> np.ndarray:
    """NaN pixels take the smaller (farther) of their nearest valid row neighbours."""
    valid = np.isfinite(d)
    if valid.all() or not valid.any():
        return d
    prev, nxt = _neighbours(valid)
    rows = np.arange(d.shape[0])[:, None]
    a = np.where(prev >= 0, d[rows, np.maximum(prev, 0)], np.nan)
    b = np.where(nxt >= 0, d[rows, np.maximum(nxt, 0)], np.nan)
    fill = np.fmin(a, b)  # fmin ignores a missing side
    return np.where(valid, d, fill).astype(np.float32)


def local_correspondence(left, right, *, max_disparity: int, window_px: int = 5, ratio: float = 0.85,
                         max_pixels: int = 1_500_000):
    """Where each right pixel is in the left image, by a plain window match (no aggregation).

    For every right pixel the integer disparity ``d ∈ [0, max_disparity]`` minimising the
    mean absolute sRGB difference over a ``window_px`` square between the right image and
    the left one at ``x + d``; kept only where it is distinct — its cost below ``ratio`` ×
    the best cost at least 2 px away (textureless or repeated content is ambiguous). Two
    streaming passes over the disparities, so memory stays a few images whatever the range;
    a pair larger than ``max_pixels`` is matched at that size (area-downscaled) and the
    result scaled back (Motorcycle, 0.37 MP, 62 disparities: 0.8 s on the 2-core VM under load 7).

    Unlike a matcher made to give a good *depth* (SGM smooths along paths and fattens
    foreground over background), this asks only which left pixel shows the same content,
    which is what carrying a left decision needs.

    Returns ``(disparity, confident)``: float32 ``(M, N)`` (NaN where not confident) and a bool mask.
    """
    import cv2

    from .color import linear_to_srgb

    il, ir = (np.ascontiguousarray(linear_to_srgb(np.clip(as_image(im, name), 0.0, 1.0)), np.float32)
              for im, name in ((left, "left image"), (right, "right image")))
    check_same_size(il, ir)
    h0, w0 = ir.shape[:2]
    scale = min(1.0, float(np.sqrt(max_pixels / float(h0 * w0))))
    if scale < 1.0:
        size = (max(1, int(round(w0 * scale))), max(1, int(round(h0 * scale))))
        il, ir = (cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in (il, ir))
    h, w = ir.shape[:2]
    n_d = int(np.ceil(int(max_disparity) * scale)) + 1
    ones = np.ones((1, 3), np.float32)
    big = np.float32(np.inf)

    def cost(d):
        c = np.full((h, w), big, np.float32)
        if d < w:
            e = cv2.transform(cv2.absdiff(il[:, d:], ir[:, : w - d]), ones)
            c[:, : w - d] = cv2.boxFilter(e, -1, (int(window_px),) * 2, borderType=cv2.BORDER_REFLECT)
        return c

    best = np.full((h, w), big, np.float32)
    arg = np.zeros((h, w), np.int32)
    for d in range(n_d):
        c = cost(d)
        np.copyto(arg, d, where=c < best)
        np.minimum(best, c, out=best)
    second = np.full((h, w), big, np.float32)
    for d in range(n_d):
        np.minimum(second, cost(d), out=second, where=np.abs(arg - d) > 1)
    ok = np.isfinite(second) & (best < np.float32(ratio) * second)  # one candidate is no evidence
    disp = np.where(ok, arg, np.nan).astype(np.float32)
    if scale < 1.0:
        disp = cv2.resize(disp, (w0, h0), interpolation=cv2.INTER_NEAREST) / np.float32(scale)
        ok = np.isfinite(disp)
    return disp, ok


def right_disparity(disparity, *, matched_right=None, tol_px: float = 1.0, images=None,
                    color_tol: float = 0.06) -> np.ndarray:
    """Disparity of the right view from the left one (px; ``x_left = x_right + d_right``).

    Parameters
    ----------
    disparity : (M, N) float
        Left disparity, px, NaN invalid (dense after refinement).
    matched_right : (M, N) float, optional
        A right disparity matched on its own (:func:`match_right`), used only in the holes
        of the forward warp, and only where the left-right check says the pixel is hidden
        in the left view: its left correspondent ``x + d`` carries a left disparity larger
        by more than ``tol_px`` (something nearer covers it there), or lies beyond the left
        image's edge with a disparity within the left map's range.
    tol_px : float
        Tolerance of that check (px).
    images : (left, right) pair of (M, N, 3) linear images, optional
        With ``matched_right``: where the matched correspondence ``x + d_matched`` shows the
        same colour in both images (sRGB difference ≤ ``color_tol`` in every channel) and
        falls inside the left image, the right pixel takes the *left disparity at that
        correspondent* — the left view's decision about that surface point, right or wrong —
        instead of the forward warp. A left estimate that is wrong somewhere (a foreground
        halo over the background, a lamp given the wall's depth) is then wrong in the same
        way on the same point of the right view, which is what consistency needs; the
        forward warp would move the error by the wrong disparity. With ``images`` (matched or
        not) the same is done first at the correspondences of :func:`local_correspondence`
        wherever it is distinct: a plain window match does not fatten foreground over background as
        an aggregated matcher does, so a left estimate's halo over the background (hair, twigs)
        is carried with the background it lies on.

    Returns
    -------
    (M, N) float32, NaN only where the left disparity had no valid pixel in that row.
    """
    dl = as_disparity(disparity, "disparity")
    warped = forward_warp_disparity(dl)
    holes = np.isnan(warped)
    if matched_right is not None and holes.any():
        dm = as_disparity(matched_right, "matched right disparity", shape=dl.shape)
        h, w = dl.shape
        ys, xs = np.nonzero(holes & np.isfinite(dm))
        xl = np.rint(xs + dm[ys, xs]).astype(np.int64)
        inside = (xl >= 0) & (xl < w)
        hidden = np.zeros(ys.shape, bool)
        dl_at = dl[ys[inside], xl[inside]]
        hidden[inside] = np.isfinite(dl_at) & (dl_at > dm[ys[inside], xs[inside]] + tol_px)
        # beyond the left image's right edge no left pixel sees it: keep a value in the left map's range
        hidden |= (xl >= w) & (dm[ys, xs] <= np.nanmax(dl) + tol_px)
        warped[ys[hidden], xs[hidden]] = dm[ys[hidden], xs[hidden]]
    out = _fill_background(warped)
    if matched_right is not None and images is not None:
        from .color import linear_to_srgb

        dm = as_disparity(matched_right, "matched right disparity", shape=dl.shape)
        il, ir = (linear_to_srgb(np.clip(as_image(im, name), 0.0, 1.0)) for im, name in
                  zip(images, ("left image", "right image")))
        h, w = dl.shape
        xs = np.broadcast_to(np.arange(w, dtype=np.float32), (h, w))
        xl = xs + np.nan_to_num(dm, nan=-1e6)
        inside = np.isfinite(dm) & (xl >= 0) & (xl <= w - 1)
        seen = _remap(il, np.where(inside, xl, 0.0))
        same = inside & (np.abs(seen - ir).max(axis=-1) <= color_tol)
        d_at = _remap(np.nan_to_num(dl, nan=np.nan), np.where(inside, xl, 0.0), nearest=True)
        same &= np.isfinite(d_at)
        out = np.where(same, d_at, out).astype(np.float32)
    if images is not None and np.isfinite(dl).any():
        h, w = dl.shape
        dc, sure = local_correspondence(images[0], images[1], max_disparity=int(np.ceil(np.nanmax(dl))) + 2)
        xl = np.arange(w, dtype=np.float32)[None, :] + np.nan_to_num(dc, nan=0.0)
        d_at = _remap(dl, np.clip(xl, 0, w - 1), nearest=True)
        take = sure & (xl <= w - 1) & np.isfinite(d_at)
        out = np.where(take, d_at, out).astype(np.float32)
    return out


def _remap(values: np.ndarray, map_x: np.ndarray, *, nearest: bool = False) -> np.ndarray:
    import cv2

    h, w = map_x.shape
    map_y = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w))
    v = np.ascontiguousarray(values, np.float32)
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    out = cv2.remap(v, np.ascontiguousarray(map_x, np.float32), np.ascontiguousarray(map_y), flags,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(v.shape)


def carry_to_right(values, disparity, disparity_right, *, tol_px: float = 1.0) -> np.ndarray:
    """A left-view map (mask, texture, matte; ``(M, N)`` or ``(M, N, C)``) seen from the right camera.

    Each right pixel samples the left map at ``x + d_right`` (bilinear) where the left view
    sees the same surface there (left and right disparities agree within ``tol_px``);
    a right pixel hidden in the left view takes the value of its nearest row neighbour
    whose disparity is closest to its own (the surface it belongs to).
    """
    v = np.asarray(values, np.float32)
    dl = as_disparity(disparity, "disparity")
    dr = as_disparity(disparity_right, "right disparity", shape=dl.shape)
    if v.shape[:2] != dl.shape:
        raise StereofxError(f"map to carry is {v.shape[1]}×{v.shape[0]} but the disparity is "
                            f"{dl.shape[1]}×{dl.shape[0]}")
    h, w = dl.shape
    xs = np.broadcast_to(np.arange(w, dtype=np.float32), (h, w))
    map_x = xs + np.nan_to_num(dr, nan=0.0)
    out = _remap(v, map_x)
    dl_at = _remap(np.nan_to_num(dl, nan=-1e9), map_x, nearest=True)
    ok = np.isfinite(dr) & (map_x >= -0.5) & (map_x <= w - 0.5) & (np.abs(dl_at - dr) <= tol_px)
    if ok.all() or not ok.any():
        return out
    prev, nxt = _neighbours(ok)
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    big = np.float32(1e9)
    dp = np.where(prev >= 0, np.abs(dr[rows, np.maximum(prev, 0)] - dr), big)
    dn = np.where(nxt >= 0, np.abs(dr[rows, np.maximum(nxt, 0)] - dr), big)
    src = np.where(dp <= dn, prev, nxt)
    bad = ~ok & (src >= 0)
    out[bad] = out[rows[bad], src[bad]]
    return out


def warp_to_left(image_right, disparity) -> np.ndarray:
    """The right image resampled in the left view: left pixel ``x`` takes right ``x − d`` (bilinear)."""
    d = as_disparity(disparity, "disparity")
    h, w = d.shape
    xs = np.broadcast_to(np.arange(w, dtype=np.float32), (h, w))
    return _remap(np.asarray(image_right, np.float32), xs - np.nan_to_num(d, nan=0.0))


# ----------------------------------------------------------------------------- highlights
def _disc(shape, x, y, r):
    h, w = shape
    x0, x1 = max(0, int(np.floor(x - r))), min(w, int(np.ceil(x + r)) + 1)
    y0, y1 = max(0, int(np.floor(y - r))), min(h, int(np.ceil(y + r)) + 1)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    m = (xx - x) ** 2 + (yy - y) ** 2 <= r * r
    return yy[m], xx[m]


def _visible(d_other, x, y, disparity) -> bool:
    """A point at ``(x, y)`` of the other view with ``disparity`` is in its frame and nothing nearer covers it."""
    h, w = d_other.shape
    xi, yi = int(round(x)), int(round(y))
    if not (0 <= xi < w and 0 <= yi < h):
        return False
    v = d_other[yi, xi]
    return not (np.isfinite(v) and v > disparity + 1.0)


def _moved(hh, x, *, luminance=None):
    dx = int(round(x - hh.x))
    x0, y0, x1, y1 = hh.bbox
    kw = {} if luminance is None else {"luminance": luminance, "depth_source": "none"}
    return dataclasses.replace(hh, x=float(x), bbox=(x0 + dx, y0, x1 + dx, y1), **kw)


def match_highlights(left, right, disparity, disparity_right, *, strength: float = _HIGHLIGHTS["strength"],
                     fallback: str = _HIGHLIGHTS["fallback"],
                     max_offset_px: float = 2.0, **find_options):
    """Highlights registered once for both views and matched across them.

    Returns ``(left_highlights, right_highlights, info)``: two lists of the same length,
    entry ``k`` of both the same lamp, so both views draw the same random variations for
    it. First the left image's highlights (5.26–5.32, luminance from ``disparity``), each
    placed in the right view at the centroid of the right image's clipped region nearest
    ``(x − d, y)`` (within ``max(max_offset_px, R_S)``), else at ``(x − d, y)`` itself when
    it is in the right frame and nothing nearer covers it there, else kept with no
    luminance (hidden: no star, but its place and draws are kept). Then the right image's
    clipped regions that matched none (a lamp whose left region failed the shape filter,
    or one only the right camera sees), luminance from ``disparity_right``, placed in the
    left view at ``x + d`` likewise. Colour, class and luminance of a lamp are the same in
    both lists, so it gets one star (texture, size, colour) in both views. ``info``
    counts ``matched``, ``projected`` (placed by its disparity in the other view),
    ``hidden``, ``right_only`` (detected in the right image only) and ``left_found`` (the
    first ``left_found`` entries are the left image's highlights in the order found).
    """
    from .highlights import estimate_luminance, find_highlights

    left = as_image(left, "left image")
    right = as_image(right, "right image")
    check_same_size(left, right)
    dl = as_disparity(disparity, "disparity", shape=left.shape)
    dr = as_disparity(disparity_right, "right disparity", shape=left.shape)
    hs_l = estimate_luminance(find_highlights(left, **find_options), dl, strength=strength, fallback=fallback)
    det_r = find_highlights(right, **find_options)
    used = set()
    out_l, out_r = [], []
    info = {"matched": 0, "projected": 0, "hidden": 0, "right_only": 0, "left_found": len(hs_l)}
    for hl in hs_l:
        out_l.append(hl)
        if not np.isfinite(hl.disparity):
            out_r.append(hl)
            info["hidden"] += 1
            continue
        px, py = hl.x - hl.disparity, hl.y
        best, best_d = None, max(max_offset_px, hl.radius_px)
        for k, hr in enumerate(det_r):
            dist = float(np.hypot(hr.x - px, hr.y - py))
            if k not in used and dist <= best_d:
                best, best_d = k, dist
        if best is not None:
            used.add(best)
            r = det_r[best]
            out_r.append(dataclasses.replace(hl, x=r.x, y=r.y, radius_px=r.radius_px, area_px=r.area_px,
                                             aspect=r.aspect, bbox=r.bbox))
            info["matched"] += 1
        elif _visible(dr, px, py, hl.disparity):
            out_r.append(_moved(hl, px))
            info["projected"] += 1
        else:
            out_r.append(_moved(hl, px, luminance=float("nan")))
            info["hidden"] += 1
    extra = estimate_luminance([hr for k, hr in enumerate(det_r) if k not in used], dr, strength=strength,
                               fallback=fallback)
    info["right_only"] = len(extra)
    for hr in extra:
        out_r.append(hr)
        if np.isfinite(hr.disparity) and _visible(dl, hr.x + hr.disparity, hr.y, hr.disparity):
            out_l.append(_moved(hr, hr.x + hr.disparity))
            info["projected"] += 1
        else:
            out_l.append(_moved(hr, hr.x + (hr.disparity if np.isfinite(hr.disparity) else 0.0),
                                luminance=float("nan")))
            info["hidden"] += 1
    renum = [dataclasses.replace(hh, index=i) for i, hh in enumerate(out_l)]
    return renum, [dataclasses.replace(hh, index=i) for i, hh in enumerate(out_r)], info


def _disparity_for(highlights, disparity):
    """``disparity`` with each highlight's disc set to its own disparity, so that
    :func:`reference.highlights.restore_highlights` recomputes exactly its luminance."""
    d = np.array(disparity, np.float32, copy=True)
    for hh in highlights:
        if np.isfinite(hh.disparity):
            ys, xs = _disc(d.shape, hh.x, hh.y, max(hh.radius_px, 1.0) + 1.0)
            d[ys, xs] = hh.disparity
    return d


# ----------------------------------------------------------------------------- effects
def _check_mode(mode):
    if mode not in MODES:
        raise StereofxError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")


def _right_geometry(left, right, disparity, disparity_right, mode):
    """(left image, right image, left disparity, the right view's disparity)."""
    left = as_image(left, "left image")
    right = as_image(right, "right image")
    check_same_size(left, right)
    dl = as_disparity(disparity, "disparity", shape=left.shape)
    if mode == "independent":
        if disparity_right is None:
            raise StereofxError("mode='independent' needs the right view's own disparity (disparity_right)")
        dr = as_disparity(disparity_right, "right disparity", shape=left.shape)
        return left, right, dl, _fill_background(dr)
    return left, right, dl, right_disparity(dl, matched_right=disparity_right, images=(left, right))


def _depth(camera, d):
    if camera is None:
        from .camera import StereoCamera

        camera = StereoCamera.relative(d.shape[1], d.shape[0])
    z = camera.depth(np.maximum(d, 0.0) if camera.doffs == 0 else d)
    return np.where(np.isnan(z), np.inf, z).astype(np.float32)


def _apply_to(apply_to, left, right):
    """The images the effect operators are applied to: ``(left, right)`` or the given pair."""
    if apply_to is None:
        return left, right
    try:
        al, ar = apply_to
    except (TypeError, ValueError):
        raise StereofxError("apply_to must be a pair of images (left, right)") from None
    al, ar = as_image(al, "apply_to left image"), as_image(ar, "apply_to right image")
    check_same_size(left, al)
    check_same_size(left, ar)
    return al, ar


def fog_views(left, right, disparity, *, disparity_right=None, camera=None, mode: str = "both", mask=None,
              texture=None, strokes=None, apply_to=None, **fog_options) -> Views:
    """Fog (:func:`reference.fog.fog`) on both views.

    Parameters
    ----------
    left, right : (M, N, 3) float32 linear RGB
    disparity : (M, N) float
        Left disparity (px, dense).
    disparity_right : (M, N) float, optional
        ``mode="both"``: a matched right disparity for the left-right check of
        :func:`right_disparity` (optional). ``mode="independent"``: the right view's own
        disparity (required).
    camera : StereoCamera, optional
        Metric depth and rays; without one depth is relative and the right view's density
        is rescaled to the left view's median depth (the unit of relative fog), so the same
        surface gets the same fog.
    mask, texture : (M, N) arrays, optional
        Painted in the left view; carried to the right through the disparity (``"both"``)
        or used at the same pixels (``"independent"``).
    strokes : list of Stroke or dict, optional
        Depth-aware brush strokes painted on the left view (:func:`reference.fog.paint_mask`,
        onto ``mask`` if given); the painted mask is carried. ``"independent"`` paints the
        same strokes on the right view with its own depth.
    apply_to : (left, right) pair of images, optional
        Apply the two views' fog to these images instead of ``left``/``right``; every
        decision (depth, masks, correspondences) is still made on ``left``/``right``. For
        measuring consistency (:func:`evaluation.consistency.consistent_right`): fed one
        scene content in both views, the results differ only by what the effect decided.
    **fog_options
        The other keywords of :func:`reference.fog.fog` (``density_per_m``, ``air``, …).
    """
    from .fog import fog, paint_mask

    _check_mode(mode)
    left, right, dl, dr = _right_geometry(left, right, disparity, disparity_right, mode)
    zl, zr = _depth(camera, dl), _depth(camera, dr)
    ml, mr = mask, mask
    if strokes:
        ml = paint_mask(mask if mask is not None else left.shape[:2], zl, strokes)
        mr = paint_mask(mask if mask is not None else left.shape[:2], zr, strokes) if mode == "independent" else ml
    tl, tr = texture, texture
    if mode == "both":
        if ml is not None:
            ml = as_mask(ml, "mask", shape=left.shape)
            mr = np.clip(carry_to_right(ml, dl, dr), 0.0, 1.0)
        if texture is not None:
            t = np.asarray(texture)
            t = t.astype(np.float32) / float(np.iinfo(t.dtype).max) if t.dtype.kind == "u" else t.astype(np.float32)
            tr = carry_to_right(t, dl, dr)
    opts_r = dict(fog_options)
    if camera is None and "density_per_m" in fog_options and mode == "both":
        # relative fog measures lengths in median depths of its own view: keep the left's unit
        fl, fr = zl[np.isfinite(zl)], zr[np.isfinite(zr)]
        if fl.size and fr.size:
            opts_r["density_per_m"] = float(fog_options["density_per_m"]) * float(np.median(fr) / np.median(fl))
    al, ar = _apply_to(apply_to, left, right)
    out_l = fog(al, zl, camera=camera, mask=ml, texture=tl, **fog_options)
    out_r = fog(ar, zr, camera=camera, mask=mr, texture=tr, **opts_r)
    return Views(out_l, out_r, dr, {"mode": mode, "mask_right": mr})


def bokeh_views(left, right, disparity, *, disparity_right=None, camera=None, mode: str = "both", f_number,
                focus_depth_m=None, focus_point=None, alpha=None, highlights: bool = True,
                highlight_strength: float = _HIGHLIGHTS["strength"], seed: int = 0, apply_to=None,
                **bokeh_options) -> Views:
    """Bokeh (:func:`reference.bokeh.render_bokeh`) on both views.

    ``"both"``: one focus distance (``focus_depth_m``, or from ``focus_point``/``alpha``
    in the left view), the left matte carried to the right, the clipped highlights matched
    across the views (:func:`match_highlights`) and restored with the same energy and
    spread; each view is then blurred with its own depth (its own occlusions).
    ``"independent"``: the same options applied to each view on its own (``focus_point``
    and ``alpha`` at the same pixels). ``apply_to``: blur this ``(left, right)`` pair instead,
    every decision (depth, focus, matte, highlights and their energy) made on ``left``/``right``
    as without it (see :func:`fog_views`). Other keywords go to ``render_bokeh``.
    """
    from .bokeh import render_bokeh
    from .bokeh.coc import focus_depth
    from .highlights import restore_highlights

    _check_mode(mode)
    left, right, dl, dr = _right_geometry(left, right, disparity, disparity_right, mode)
    zl, zr = _depth(camera, dl), _depth(camera, dr)
    kw = dict(f_number=f_number, camera=camera, **bokeh_options)
    al, ar = _apply_to(apply_to, left, right)
    if mode == "independent":
        common = dict(focus_depth_m=focus_depth_m, focus_point=focus_point, alpha=alpha,
                      highlight_strength=highlight_strength, seed=seed, **kw)
        if apply_to is None:
            rl = render_bokeh(left, zl, disparity=dl, highlights=highlights, **common)
            rr = render_bokeh(right, zr, disparity=dr, highlights=highlights, **common)
        else:  # each view's own highlights, found in its own image, restored in the image blurred
            from .highlights import find_highlights

            res = []
            for img, work, z, d in ((left, al, zl, dl), (right, ar, zr, dr)):
                if highlights:
                    work, _ = restore_highlights(work, d, strength=highlight_strength, seed=seed,
                                                 highlights=find_highlights(img))
                res.append(render_bokeh(work, z, disparity=d, highlights=False, **common))
            rl, rr = res
        return Views(rl.image, rr.image, dr, {"mode": mode, "focus_depth_m": [rl.focus_depth_m, rr.focus_depth_m]})
    fin = np.where(np.isfinite(zl), zl, np.nan)
    d_focus = focus_depth(fin, focus_depth_m=focus_depth_m, focus_point=focus_point, alpha=alpha)
    alpha_r = None if alpha is None else np.clip(carry_to_right(np.asarray(alpha, np.float32), dl, dr), 0.0, 1.0)
    work_l, work_r, info = al, ar, {}
    if highlights:
        hs_l, hs_r, info = match_highlights(left, right, dl, dr, strength=highlight_strength)
        work_l, _ = restore_highlights(al, _disparity_for(hs_l, dl), strength=highlight_strength,
                                       highlights=hs_l, seed=seed)
        work_r, _ = restore_highlights(ar, _disparity_for(hs_r, dr), strength=highlight_strength,
                                       highlights=hs_r, seed=seed)
    rl = render_bokeh(work_l, zl, focus_depth_m=d_focus, alpha=alpha, highlights=False, **kw)
    rr = render_bokeh(work_r, zr, focus_depth_m=d_focus, alpha=alpha_r, highlights=False, **kw)
    return Views(rl.image, rr.image, dr, {"mode": mode, "focus_depth_m": d_focus, "alpha_right": alpha_r,
                                          "highlights": info})


def _scaled(highlights, strength, largest_star_px):
    """``strength`` rescaled so the largest star among ``highlights`` has edge ``largest_star_px``
    (size ∝ sqrt(C·V), 6.6); unchanged without stars or a target."""
    lum = [hh.luminance for hh in highlights if np.isfinite(hh.luminance) and hh.luminance > 0]
    if largest_star_px is None or not lum:
        return strength
    return float(strength) * float(largest_star_px) ** 2 / max(lum)


def star_views(left, right, disparity, *, disparity_right=None, mode: str = "both",
               strength: float = _HIGHLIGHTS["strength"], fallback: str = _HIGHLIGHTS["fallback"], seed: int = 0,
               largest_star_px: float | None = None, exclude=(), **star_options) -> Views:
    """Stars (:func:`reference.star.star`, the thesis model) on both views.

    ``"both"``: highlights registered once and matched (:func:`match_highlights`), so a
    lamp seen by both cameras gets one star — same texture, size (its left luminance),
    colour and variation draws — at its own position in each view.
    ``"independent"``: each view detects its highlights and sizes them from its own
    disparity. Other keywords (``texture``, ``variations``, ``tone``, …) go to ``star``.
    ``info["highlights"]`` holds the two highlight lists. ``largest_star_px`` rescales
    ``strength`` so that the largest star is that many pixels wide (``stereofx star``'s
    default): one scale for both views (``"both"``), each view its own (``"independent"``).
    ``exclude``: positions in :func:`reference.highlights.find_highlights` of the left image
    (the editor's disabled highlights) that get no star in either view (``"both"`` only).
    """
    from .star import star

    _check_mode(mode)
    left, right, dl, dr = _right_geometry(left, right, disparity, disparity_right, mode)
    opts = dict(strength=strength, seed=seed, **star_options)
    if mode == "independent":
        outs, lists = [], []
        for img, d in ((left, dl), (right, dr)):
            _, hs = star(img, d, fallback=fallback, return_highlights=True, **opts)
            opts_v = dict(opts, strength=_scaled(hs, strength, largest_star_px))
            out, hs = star(img, d, fallback=fallback, return_highlights=True, **opts_v)
            outs.append(out)
            lists.append(hs)
        return Views(outs[0], outs[1], dr, {"mode": mode, "highlights": tuple(lists)})
    hs_l, hs_r, info = match_highlights(left, right, dl, dr, strength=strength, fallback=fallback)
    off = {int(k) for k in exclude}
    if off:  # the same lamp leaves both lists (entry k of both is one lamp)
        keep = [k for k in range(len(hs_l)) if not (k < info["left_found"] and k in off)]
        hs_l, hs_r = [hs_l[k] for k in keep], [hs_r[k] for k in keep]
    c = _scaled(hs_l + hs_r, strength, largest_star_px)
    if c != strength:  # V ∝ C (5.32): rescale the matched luminances, keep everything else
        k = c / strength
        hs_l = [dataclasses.replace(hh, luminance=hh.luminance * k) for hh in hs_l]
        hs_r = [dataclasses.replace(hh, luminance=hh.luminance * k) for hh in hs_r]
    out_l = star(left, None, highlights=hs_l, **opts)
    out_r = star(right, None, highlights=hs_r, **opts)
    return Views(out_l, out_r, dr, {"mode": mode, "highlights": (hs_l, hs_r), "matching": info, "strength": c})
