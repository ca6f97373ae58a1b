"""The depth-aware brush and eraser that paint the fog mask ``M`` of thesis (4.11).

The thesis' brush "controls its opacity automatically according to the underlying
depth" (§4.4) but gives no formula. What is built here, as an API (strokes in, mask out,
no hidden state, same strokes → same mask):

* A :class:`Stroke` is a polyline of ``(x, y)`` pixel positions (x = column, y = row,
  pixel centres at integers), a radius, a strength (the opacity it paints with), an
  eraser flag, a feather (soft edge) and a depth tolerance.
* The stroke's *reference depth* is the depth under its first point (median of the 3×3
  pixels there): the surface it starts on. The polyline is resampled every half
  radius, and the reference follows the surface along the way: at each sample the
  depth under the brush centre replaces the reference when it is within the tolerance
  of it (the same surface, e.g. a receding ground plane), and is ignored otherwise (the
  brush has slid onto something nearer or farther, which it must not paint).
* Opacity at a pixel = footprint × depth weight. The footprint is 1 inside
  ``radius·(1 − feather)`` of the polyline and falls to 0 at ``radius`` (smoothstep;
  at least one pixel of anti-aliasing). The depth weight compares log-depths, so it is
  the same for metric and relative depth: with ``Δ = |ln D(p) − ln D_ref|`` and
  tolerance ``t`` it is 1 for ``Δ ≤ t`` and ``exp(−½((Δ − t)/t)²)`` beyond — a feathered
  fade across depth edges (at ``Δ = 4t`` it is 1 %). The sky (``D = inf``) is one
  surface; invalid depth (NaN) is never painted.
* Work is bounded (hostile or careless input, issue 19): at most :data:`MAX_STROKES` strokes
  of :data:`MAX_POINTS` points each, every point within one image size of the image, a
  radius at most the image's diagonal, and at most :data:`MAX_WORK_PASSES` image-sized
  passes of painting per stroke; points closer than radius/8 to the previous one are
  skipped (a mouse drag's dense points change the footprint by a sub-step amount).
* Within a stroke, coverage is the maximum over its segments (a stroke does not build
  up over itself); strokes are applied in order: a brush composites
  ``M ← M + s·c·(1 − M)``, an eraser ``M ← M·(1 − s·c)`` (``s`` strength, ``c``
  coverage).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import StereofxError
from ..validation import as_mask, positive

__all__ = ["Stroke", "paint_mask", "stroke_coverage", "check_stroke", "MAX_STROKES", "MAX_POINTS", "MAX_WORK_PASSES"]

#: Limits that keep one request's work bounded (refused in one line beyond them).
MAX_STROKES = 10_000
MAX_POINTS = 20_000
MAX_SAMPLES = 200_000
MAX_WORK_PASSES = 256


@dataclass(frozen=True)
class Stroke:
    """One brush or eraser stroke (JSON-serialisable via :meth:`to_dict`).

    Parameters
    ----------
    points : sequence of (x, y)
        Polyline in pixel coordinates (x column, y row); one point is a dab.
    radius_px : float
        Brush radius, pixels (> 0).
    strength : float
        Opacity painted (or erased) at full coverage, in ``[0, 1]``.
    erase : bool
        Eraser instead of brush.
    feather : float
        Soft edge as a fraction of the radius, ``[0, 1]`` (0 = hard, 1-px anti-aliased).
    depth_tolerance : float
        ``t`` > 0, in log-depth (≈ relative depth difference) that still counts as the
        same surface; see the module docstring.
    """

    points: tuple
    radius_px: float
    strength: float = 1.0
    erase: bool = False
    feather: float = 0.5
    depth_tolerance: float = 0.1

    def __post_init__(self):
        try:
            pts = np.asarray(self.points, dtype=np.float64)
        except (TypeError, ValueError):
            raise StereofxError(f"stroke points must be (x, y) pairs, got {self.points!r}") from None
        if pts.ndim == 1 and pts.size == 2:
            pts = pts[None]
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
            raise StereofxError(f"stroke points must be a non-empty list of (x, y) pairs, got shape {pts.shape}")
        if not np.isfinite(pts).all():
            raise StereofxError("stroke points must be finite")
        object.__setattr__(self, "points", tuple((float(x), float(y)) for x, y in pts))
        object.__setattr__(self, "radius_px", positive(self.radius_px, "stroke radius_px"))
        for name in ("strength", "feather"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise StereofxError(f"stroke {name} must be a number in [0, 1], got {v!r}") from None
            if not 0 <= v <= 1:
                raise StereofxError(f"stroke {name} must be in [0, 1], got {v!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "depth_tolerance", positive(self.depth_tolerance, "stroke depth_tolerance"))
        object.__setattr__(self, "erase", bool(self.erase))

    def to_dict(self) -> dict:
        return {"points": [list(p) for p in self.points], "radius_px": self.radius_px, "strength": self.strength,
                "erase": self.erase, "feather": self.feather, "depth_tolerance": self.depth_tolerance}

    @classmethod
    def from_dict(cls, data: dict) -> "Stroke":
        names = set(cls.__dataclass_fields__)
        if not isinstance(data, dict):
            raise StereofxError(f"a stroke must be a dict with keys {sorted(names)}, got {type(data).__name__}")
        unknown = set(data) - names
        if unknown:
            raise StereofxError(f"stroke has no field(s) {sorted(unknown)}; valid: {sorted(names)}")
        if "points" not in data or "radius_px" not in data:
            raise StereofxError("a stroke needs 'points' and 'radius_px'")
        return cls(**data)


def _log_depth(depth) -> np.ndarray:
    """Log-depth (NaN where invalid); computed per window so a stroke costs what it covers."""
    d = np.asarray(depth, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, np.log(np.where(d > 0, d, 1.0)), np.nan)


def _sample(depth: np.ndarray, x: float, y: float) -> float:
    """Median log-depth of the 3×3 pixels around (x, y) (nan if none valid or outside)."""
    h, w = depth.shape
    xi, yi = int(round(x)), int(round(y))
    if not (0 <= xi < w and 0 <= yi < h):
        return np.nan
    win = _log_depth(depth[max(0, yi - 1): yi + 2, max(0, xi - 1): xi + 2]).ravel()
    win = win[~np.isnan(win)]
    return float(np.median(win)) if win.size else np.nan


def _thin(points: np.ndarray, min_gap: float) -> np.ndarray:
    """Drop points closer than ``min_gap`` to the last kept one (the last point is always kept)."""
    if len(points) < 3 or min_gap <= 0.5:
        return points
    keep = [0]
    last = points[0]
    for i in range(1, len(points) - 1):
        if np.hypot(*(points[i] - last)) >= min_gap:
            keep.append(i)
            last = points[i]
    keep.append(len(points) - 1)
    return points[keep]


def check_stroke(stroke: "Stroke", shape) -> None:
    """Refuse a stroke whose painting on an image of ``shape`` would cost unbounded work.

    Limits: :data:`MAX_POINTS` points, each within one image size of the image; a radius
    at most 10× the image's diagonal (a larger brush covers it evenly anyway); at most
    :data:`MAX_SAMPLES` samples along the polyline and :data:`MAX_WORK_PASSES` image-sized
    passes of painting (the sum of its segments' boxes)."""
    h, w = int(shape[0]), int(shape[1])
    pts = np.asarray(stroke.points, dtype=np.float64)
    if len(pts) > MAX_POINTS:
        raise StereofxError(f"a stroke may have at most {MAX_POINTS} points, got {len(pts)}")
    span = float(max(h, w))
    out = (pts[:, 0] < -span) | (pts[:, 0] > w + span) | (pts[:, 1] < -span) | (pts[:, 1] > h + span)
    if out.any():
        x, y = pts[int(np.argmax(out))]
        raise StereofxError(f"stroke point ({x:g}, {y:g}) lies more than the image size outside the {w}×{h} image; "
                            "points must be within one image width/height of it")
    diag = float(np.hypot(h, w))
    r = stroke.radius_px
    if r > 10 * diag:
        raise StereofxError(f"stroke radius_px {r:g} is over 10× the image's diagonal ({10 * diag:.0f} px); "
                            "a brush that big covers the whole image evenly")
    step = max(0.5, r / 2)
    pts = _thin(pts, r / 8)
    seg = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
    n = int(np.ceil(seg / step).clip(min=1).sum()) + 1
    if n > MAX_SAMPLES:
        raise StereofxError(f"stroke is too long for its radius: {n} samples at {step:g} px spacing, the limit is "
                            f"{MAX_SAMPLES} (fewer or closer points, or a larger radius)")
    reach = r + 1.0
    bw = np.minimum(np.minimum(step, seg.max(initial=0.0)) + 2 * reach, w)  # each resampled segment's box
    bh = np.minimum(np.minimum(step, seg.max(initial=0.0)) + 2 * reach, h)
    passes = n * float(bw * bh) / float(w * h)
    if passes > MAX_WORK_PASSES:
        raise StereofxError(f"stroke would cost {passes:.0f} image-sized passes of painting, the limit is "
                            f"{MAX_WORK_PASSES} (a shorter stroke or a smaller radius)")


def _resample(points: np.ndarray, step: float) -> np.ndarray:
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:]):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step)))
        for i in range(1, n + 1):
            out.append(a + (b - a) * (i / n))
    return np.array(out)


def _depth_weight(ld: np.ndarray, ref: float, tol: float) -> np.ndarray:
    if np.isinf(ref):
        return np.where(np.isinf(ld) & (ld > 0), 1.0, 0.0)
    with np.errstate(invalid="ignore"):
        delta = np.abs(ld - ref)
    delta = np.where(np.isnan(delta), np.inf, delta)
    excess = np.maximum(delta - tol, 0.0) / tol
    with np.errstate(over="ignore"):
        return np.exp(-0.5 * excess * excess)


def stroke_coverage(shape, depth, stroke: Stroke, *, depth_aware: bool = True) -> np.ndarray:
    """Coverage ``c ∈ [0, 1]`` of one stroke, float32 ``(M, N)`` (before strength)."""
    h, w = shape[:2]
    full = np.zeros((h, w), np.float32)
    cov, (y0, y1, x0, x1) = _coverage_box((h, w), depth, stroke, depth_aware=depth_aware)
    full[y0:y1, x0:x1] = cov
    return full


def _coverage_box(shape, depth, stroke: Stroke, *, depth_aware: bool = True):
    """Coverage inside the stroke's bounding box (clipped to the image) and that box."""
    h, w = shape[:2]
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise StereofxError(f"depth must have shape (M, N), got {depth.shape}")
    check_stroke(stroke, (h, w))
    r = stroke.radius_px
    soft = max(r * stroke.feather, 1.0)  # width of the soft edge (at least 1 px of anti-aliasing)
    pts = _resample(_thin(np.asarray(stroke.points, dtype=np.float64), r / 8), max(0.5, r / 2))
    reach = r + 1.0
    bx0 = max(0, int(np.floor(pts[:, 0].min() - reach)))
    bx1 = min(w, int(np.ceil(pts[:, 0].max() + reach)) + 1)
    by0 = max(0, int(np.floor(pts[:, 1].min() - reach)))
    by1 = min(h, int(np.ceil(pts[:, 1].max() + reach)) + 1)
    bx1, by1 = max(bx0, bx1), max(by0, by1)
    box = (by0, by1, bx0, bx1)
    cov = np.zeros((by1 - by0, bx1 - bx0), np.float64)
    # Reference depth: the surface under the first sample that has a valid depth, then tracked.
    refs = np.full(len(pts), np.nan)
    if depth_aware:
        ref = np.nan
        for i, (x, y) in enumerate(pts):
            c = _sample(depth, x, y)
            if np.isnan(ref):
                ref = c
            elif not np.isnan(c):
                same = (np.isinf(ref) and np.isinf(c)) or (np.isfinite(ref) and np.isfinite(c)
                                                           and abs(c - ref) <= stroke.depth_tolerance)
                if same:
                    ref = c
            refs[i] = ref
        if np.isnan(refs).all():
            return cov.astype(np.float32), box  # the stroke never touches valid depth
        first = int(np.argmax(~np.isnan(refs)))
        refs[:first] = refs[first]
    segs = [(pts[0], pts[0], refs[0])] if len(pts) == 1 else [
        (pts[i], pts[i + 1], refs[i + 1] if np.isinf(refs[i + 1]) or np.isinf(refs[i]) or not depth_aware
         else 0.5 * (refs[i] + refs[i + 1])) for i in range(len(pts) - 1)]
    for a, b, ref in segs:
        x0 = max(0, int(np.floor(min(a[0], b[0]) - reach)))
        x1 = min(w, int(np.ceil(max(a[0], b[0]) + reach)) + 1)
        y0 = max(0, int(np.floor(min(a[1], b[1]) - reach)))
        y1 = min(h, int(np.ceil(max(a[1], b[1]) + reach)) + 1)
        if x0 >= x1 or y0 >= y1:
            continue
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        ab = b - a
        L2 = float(ab @ ab)
        if L2 > 0:
            t = np.clip(((xx - a[0]) * ab[0] + (yy - a[1]) * ab[1]) / L2, 0.0, 1.0)
        else:
            t = np.zeros_like(xx)
        dist = np.hypot(xx - (a[0] + t * ab[0]), yy - (a[1] + t * ab[1]))
        u = np.clip((r - dist) / soft, 0.0, 1.0)
        fp = u * u * (3.0 - 2.0 * u)
        if depth_aware:
            fp = fp * _depth_weight(_log_depth(depth[y0:y1, x0:x1]), ref, stroke.depth_tolerance)
        win = cov[y0 - by0:y1 - by0, x0 - bx0:x1 - bx0]
        np.maximum(win, fp, out=win)
    return cov.astype(np.float32), box


def paint_mask(mask_or_shape, depth, strokes, *, depth_aware: bool = True) -> np.ndarray:
    """Paint brush/eraser strokes into a fog mask ``M`` (thesis §4.4, (4.11)).

    Parameters
    ----------
    mask_or_shape : (M, N) array or shape tuple
        Mask to paint on (values in ``[0, 1]``, integers scaled; not modified), or the
        shape ``(M, N[, 3])`` of an empty (all-zero) mask.
    depth : (M, N) array
        Depth (metres or relative; only ratios matter), ``+inf`` sky, NaN invalid.
    strokes : sequence of Stroke or dict
        Applied in order (dicts as from :meth:`Stroke.to_dict`, e.g. a JSON recipe).
    depth_aware : bool
        False gives an ordinary (depth-blind) brush, for comparison.

    Returns
    -------
    (M, N) float32 in ``[0, 1]``.

    Examples
    --------
    >>> import numpy as np
    >>> depth = np.full((20, 40), 2.0); depth[:, 20:] = 8.0   # two planes
    >>> m = paint_mask((20, 40), depth, [Stroke([(5, 10), (35, 10)], radius_px=6)])
    >>> float(m[10, 10]), float(m[10, 30]) < 1e-6            # paints the near plane only
    (1.0, True)
    """
    if isinstance(mask_or_shape, tuple) and all(isinstance(v, (int, np.integer)) for v in mask_or_shape):
        if len(mask_or_shape) < 2:
            raise StereofxError(f"mask shape must be (M, N), got {mask_or_shape!r}")
        mask = np.zeros(mask_or_shape[:2], np.float32)
    else:
        mask = as_mask(mask_or_shape, "mask").copy()
    d = np.asarray(depth)
    if d.shape[:2] != mask.shape or d.ndim != 2:
        raise StereofxError(f"depth has shape {d.shape} but the mask is {mask.shape}")
    if isinstance(strokes, (Stroke, dict)):
        strokes = [strokes]
    if len(strokes) > MAX_STROKES:
        raise StereofxError(f"at most {MAX_STROKES} strokes can be painted, got {len(strokes)}")
    out = mask  # a fresh float32 copy
    for s in strokes:
        s = Stroke.from_dict(s) if isinstance(s, dict) else s
        if not isinstance(s, Stroke):
            raise StereofxError(f"strokes must be Stroke objects or dicts, got {type(s).__name__}")
        cov, (y0, y1, x0, x1) = _coverage_box(mask.shape, d, s, depth_aware=depth_aware)
        a = s.strength * cov.astype(np.float64)
        win = out[y0:y1, x0:x1].astype(np.float64)
        if s.erase:
            win *= 1.0 - a
        else:
            win += a * (1.0 - win)
        out[y0:y1, x0:x1] = np.clip(win, 0.0, 1.0)
    return out
