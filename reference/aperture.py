"""Aperture (pupil) transmission textures: discs, n-blade polygons, shapes, cat's eyes.

Bokeh (thesis §5.4, (5.33)–(5.38)) replaces the uniform disc of confusion by any
``N×N`` transmission texture ``α_t ∈ [0, 1]``; the star effect computes Fraunhofer
patterns ``|FFT(pupil)|²`` from the same pupils, and the synthetic renderer uses them
for thin-lens references. One definition serves all three.

Conventions
-----------
- A texture is a float32 ``(size, size)`` array in ``[0, 1]``, rows top to bottom
  (image orientation), anti-aliased by 4×4 supersampling. The shape is inscribed in
  the square: its circumscribed circle has diameter ``size`` (shapes are centred on
  the square's centre ``((size−1)/2, (size−1)/2)`` in pixel indices).
- Polygons: the first vertex points **up** at ``rotation_deg = 0``; positive rotation
  turns the shape counter-clockwise as seen in the image. ``curvature`` blends the
  blade edges from straight (0) to the circumscribed circle (1): the boundary radius
  is ``(1 − c)·r_polygon(θ) + c``.
- ``heart``, ``star`` (five points, inner radius 0.4) and ``drip`` (a tear drop, tip
  up) are upright.

:data:`APERTURES` maps names to ``f(size)``; :func:`get_aperture` parses a spec
(``"circle"``, ``"blades:6"``, ``"blades:6:15:0.3"``, ``"heart"``, ``"star"``,
``"drip"`` or a path to a grayscale image). :func:`scale_to_coc` applies the
mean-transmission rule (5.36); :func:`cat_eye` intersects a texture with a shifted
secondary disc (5.37–5.38).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .errors import StereofxError

__all__ = [
    "APERTURES",
    "get_aperture",
    "disc",
    "polygon",
    "heart",
    "star",
    "drip",
    "from_image",
    "scale_to_coc",
    "cat_eye",
    "mean_transmission",
]

_SS = 4  # supersampling per axis


def _check_size(size) -> int:
    try:
        n = int(size)
    except (TypeError, ValueError):
        raise StereofxError(f"aperture size must be an integer, got {size!r}") from None
    if n < 1 or n != size:
        raise StereofxError(f"aperture size must be a positive integer, got {size!r}")
    return n


def _grid(size: int):
    """Supersampled coordinates in ``[−1, 1]``: ``u`` right, ``v`` up; shape ``(size·SS, size·SS)``."""
    t = (np.arange(size * _SS, dtype=np.float64) + 0.5) / (size * _SS) * 2.0 - 1.0
    u = t[None, :]
    v = -t[:, None]
    return np.broadcast_to(u, (t.size, t.size)), np.broadcast_to(v, (t.size, t.size))


def _reduce(inside: np.ndarray, size: int) -> np.ndarray:
    a = inside.astype(np.float32).reshape(size, _SS, size, _SS).mean(axis=(1, 3))
    return np.ascontiguousarray(a, dtype=np.float32)


def disc(size) -> np.ndarray:
    """Uniform disc of diameter ``size`` px (thesis (5.21)), anti-aliased.

    >>> disc(5).shape
    (5, 5)
    """
    n = _check_size(size)
    u, v = _grid(n)
    return _reduce(u * u + v * v <= 1.0, n)


def _polygon_radius(theta, n: int, theta0: float):
    """Boundary radius of a regular n-gon with circumradius 1 and a vertex at ``theta0``."""
    sector = 2.0 * math.pi / n
    phi = np.mod(theta - theta0, sector) - sector / 2.0
    return math.cos(math.pi / n) / np.cos(phi)


def polygon(n_blades, size, *, rotation_deg: float = 0.0, curvature: float = 0.0) -> np.ndarray:
    """Regular ``n_blades``-gon pupil (iris blades), circumscribed diameter ``size`` px.

    Parameters
    ----------
    n_blades : int ≥ 3
    size : int
    rotation_deg : float
        Counter-clockwise rotation; at 0 a vertex points up.
    curvature : float in [0, 1]
        0 straight blades, 1 a circle (rounded blades in between).
    """
    n = _check_size(size)
    try:
        k = int(n_blades)
    except (TypeError, ValueError):
        raise StereofxError(f"n_blades must be an integer ≥ 3, got {n_blades!r}") from None
    if k < 3 or k != n_blades:
        raise StereofxError(f"n_blades must be an integer ≥ 3, got {n_blades!r}")
    c = float(curvature)
    if not (0.0 <= c <= 1.0):
        raise StereofxError(f"curvature must be in [0, 1], got {curvature!r}")
    u, v = _grid(n)
    rho = np.hypot(u, v)
    theta = np.arctan2(v, u)
    r = (1.0 - c) * _polygon_radius(theta, k, math.pi / 2 + math.radians(float(rotation_deg))) + c
    return _reduce(rho <= r, n)


def _star_polygon_inside(u, v, radii, angles):
    """Inside test for a star-shaped polygon given by vertices in polar form (angles increasing)."""
    rho = np.hypot(u, v)
    theta = np.mod(np.arctan2(v, u), 2 * math.pi)
    radii = np.asarray(radii, float)
    angles = np.mod(np.asarray(angles, float), 2 * math.pi)
    order = np.argsort(angles)
    radii, angles = radii[order], angles[order]
    a_ext = np.concatenate([angles, angles[:1] + 2 * math.pi])
    r_ext = np.concatenate([radii, radii[:1]])
    th = np.where(theta < a_ext[0], theta + 2 * math.pi, theta)
    i = np.clip(np.searchsorted(a_ext, th, side="right") - 1, 0, len(angles) - 1)
    t1, t2, r1, r2 = a_ext[i], a_ext[i + 1], r_ext[i], r_ext[i + 1]
    # Polar equation of the straight segment between (r1, t1) and (r2, t2).
    denom = r1 * np.sin(th - t1) + r2 * np.sin(t2 - th)
    boundary = r1 * r2 * np.sin(t2 - t1) / np.where(np.abs(denom) < 1e-12, 1e-12, denom)
    return rho <= boundary


def star(size, *, points: int = 5, inner: float = 0.4) -> np.ndarray:
    """A ``points``-pointed star (one point up), outer radius = half of ``size``."""
    n = _check_size(size)
    if int(points) < 3:
        raise StereofxError(f"star points must be ≥ 3, got {points!r}")
    p = int(points)
    angles = math.pi / 2 + np.arange(2 * p) * math.pi / p
    radii = np.where(np.arange(2 * p) % 2 == 0, 1.0, float(inner))
    u, v = _grid(n)
    return _reduce(_star_polygon_inside(u, v, radii, angles), n)


def heart(size) -> np.ndarray:
    """A heart, from the implicit curve ``(x² + y² − 1)³ − x² y³ ≤ 0`` fitted into the square."""
    n = _check_size(size)
    u, v = _grid(n)
    x = u * 1.2
    y = v * 1.2 + 0.12
    return _reduce((x * x + y * y - 1.0) ** 3 - x * x * y ** 3 <= 0.0, n)


def drip(size) -> np.ndarray:
    """A tear drop, tip up: half-width ``sin t · sin(t/2)`` at height ``cos t``, ``t ∈ [0, π]``."""
    n = _check_size(size)
    u, v = _grid(n)
    t = np.arccos(np.clip(v, -1.0, 1.0))
    half = np.sin(t) * np.sin(t / 2.0) * 1.25
    return _reduce(np.abs(u) <= half, n)


def from_image(path, size) -> np.ndarray:
    """A grayscale transmission texture from an image file (stored values, not sRGB-decoded).

    The image is padded to a square with zeros (centred) and resampled to ``size``.
    """
    import cv2

    from . import io

    n = _check_size(size)
    m = io.read_mask(path)
    a = m.astype(np.float32) / float(np.iinfo(m.dtype).max)
    h, w = a.shape
    s = max(h, w)
    sq = np.zeros((s, s), np.float32)
    sq[(s - h) // 2:(s - h) // 2 + h, (s - w) // 2:(s - w) // 2 + w] = a
    if float(sq.max()) <= 0.0:
        raise StereofxError(f"aperture image {path} is black everywhere; it would pass no light")
    interp = cv2.INTER_AREA if n < s else cv2.INTER_LINEAR
    out = cv2.resize(sq, (n, n), interpolation=interp)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


#: name → ``f(size)`` returning a ``(size, size)`` float32 transmission texture.
APERTURES: dict = {
    "circle": disc,
    "heart": heart,
    "star": star,
    "drip": drip,
    "blades": lambda size: polygon(6, size),
}


def get_aperture(spec, size) -> np.ndarray:
    """Transmission texture ``(size, size)`` float32 in ``[0, 1]`` for an aperture spec.

    Parameters
    ----------
    spec : str or array
        ``"circle"``, ``"blades:N"`` or ``"blades:N:rotation_deg:curvature"`` (trailing
        parts optional), ``"heart"``, ``"star"``, ``"drip"``, a path to a grayscale image,
        or a 2-D array (resampled to ``size``).
    size : int
        Edge length in pixels.

    >>> get_aperture("blades:5:0:0.2", 32).shape
    (32, 32)
    """
    n = _check_size(size)
    if isinstance(spec, np.ndarray):
        import cv2

        a = np.asarray(spec, dtype=np.float32)
        if a.ndim != 2 or not np.isfinite(a).all() or a.min() < 0 or a.max() > 1 or a.max() == 0:
            raise StereofxError("an aperture array must be 2-D, finite, in [0, 1] and not all zero")
        s = max(a.shape)
        sq = np.zeros((s, s), np.float32)
        y0, x0 = (s - a.shape[0]) // 2, (s - a.shape[1]) // 2
        sq[y0:y0 + a.shape[0], x0:x0 + a.shape[1]] = a
        return np.clip(cv2.resize(sq, (n, n), interpolation=cv2.INTER_AREA if n < s else cv2.INTER_LINEAR), 0, 1)
    if not isinstance(spec, (str, Path)):
        raise StereofxError(f"aperture must be a name, a path or an array, got {type(spec).__name__}")
    text = str(spec)
    name = text.split(":", 1)[0].strip().lower()
    if name == "blades":
        parts = text.split(":")[1:]
        if not parts or len(parts) > 3:
            raise StereofxError(f"aperture 'blades' needs 'blades:N[:rotation_deg[:curvature]]', got {text!r}")
        try:
            k = int(parts[0])
            rot = float(parts[1]) if len(parts) > 1 else 0.0
            curv = float(parts[2]) if len(parts) > 2 else 0.0
        except ValueError:
            raise StereofxError("aperture 'blades' needs 'blades:N[:rotation_deg[:curvature]]' with numbers, "
                                f"got {text!r}") from None
        return polygon(k, n, rotation_deg=rot, curvature=curv)
    if ":" not in text and name in APERTURES:
        return APERTURES[name](n)
    p = Path(text)
    if p.suffix and p.exists():
        return from_image(p, n)
    valid = ", ".join(["circle", "blades:N[:rotation_deg[:curvature]]", "heart", "star", "drip", "PATH to an image"])
    if p.suffix:
        raise StereofxError(f"aperture image {text!r} does not exist; valid apertures: {valid}")
    raise StereofxError(f"unknown aperture {text!r}; valid apertures: {valid}")


def mean_transmission(texture) -> float:
    """``ᾱ_t``: mean of a transmission texture over its square (5.36)."""
    return float(np.mean(np.asarray(texture, dtype=np.float64)))


def scale_to_coc(texture, coc_px, *, mean: float | None = None) -> np.ndarray:
    """Point-spread kernel of a shaped aperture for a circle of confusion ``coc_px`` (5.33–5.36).

    The texture is scaled to width ``w = φ̂·sqrt(π / (4·ᾱ_t))`` so its light-carrying area
    equals that of the disc of diameter ``φ̂`` it replaces, resampled (anti-aliased) onto an
    odd-sized pixel grid centred on the texture's centre, and normalised to sum 1 — the
    weights ``α_c · α_t(q − p)`` of (5.35) with ``α_c = 4/(π φ̂²)`` up to discretisation.

    Parameters
    ----------
    texture : (N, N) array in [0, 1]
    coc_px : float ≥ 0
        Disc-equivalent diameter in pixels; below about one pixel the kernel is the
        identity (an in-focus pixel maps to itself).
    mean : float, optional
        Use this ``ᾱ_t`` instead of the texture's own mean (e.g. the unvignetted main
        aperture's, for a cat's-eye texture that should keep the main aperture's scale).

    Returns
    -------
    (k, k) float32, ``k`` odd, sum 1.
    """
    import cv2

    t = np.asarray(texture, dtype=np.float32)
    if t.ndim != 2 or t.shape[0] != t.shape[1]:
        raise StereofxError(f"texture must be a square (N, N) array, got {t.shape}")
    phi = float(coc_px)
    if not np.isfinite(phi) or phi < 0:
        raise StereofxError(f"coc_px must be a finite number ≥ 0, got {coc_px!r}")
    mean = mean_transmission(t) if mean is None else float(mean)
    if mean <= 0:
        raise StereofxError("texture passes no light (mean transmission 0)")
    w = phi * math.sqrt(math.pi / (4.0 * mean))
    half = int(math.ceil(w / 2.0 + 0.5))
    k = 2 * half + 1
    if w < 1e-6:
        out = np.zeros((1, 1), np.float32)
        out[0, 0] = 1.0
        return out
    n = t.shape[0]
    s = _SS
    # Pre-filter the texture to roughly the sampling rate, then sample bilinearly.
    target = max(8, int(math.ceil(w * s)))
    if target < n:
        t = cv2.resize(t, (target, target), interpolation=cv2.INTER_AREA)
        n = target
    sub = (np.arange(k * s, dtype=np.float64) + 0.5) / s - k / 2.0  # kernel px, centre 0
    coord = (sub / w + 0.5) * n - 0.5  # texture px
    c = coord.astype(np.float32)
    mx = np.broadcast_to(c[None, :], (c.size, c.size)).astype(np.float32)
    my = np.broadcast_to(c[:, None], (c.size, c.size)).astype(np.float32)
    samp = cv2.remap(t, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    ker = samp.reshape(k, s, k, s).mean(axis=(1, 3)).astype(np.float64)
    total = ker.sum()
    if total <= 0:
        out = np.zeros((1, 1), np.float32)
        out[0, 0] = 1.0
        return out
    return (ker / total).astype(np.float32)


def cat_eye(texture, offset, *, direction=(1.0, 0.0), secondary_scale: float = 1.25) -> np.ndarray:
    """Working aperture of a vignetted lens: ``texture`` ∩ a shifted secondary disc (5.37–5.38).

    Parameters
    ----------
    texture : (N, N) array in [0, 1]
        The main aperture.
    offset : float ≥ 0
        Distance between the centres of the main aperture and the secondary disc, in
        units of the main aperture's diameter ``N`` (``d_block / φ(A)``).
    direction : (dx, dy)
        Image-plane direction of the shift (x right, y down), typically the radial
        direction from the image centre to the pixel; the result is then a cat's eye
        elongated perpendicular to it (tangentially).
    secondary_scale : float > 0
        ``φ(A2) / φ(A)``; larger than 1 in a real lens.

    Returns
    -------
    (N, N) float32 in [0, 1].
    """
    t = np.asarray(texture, dtype=np.float32)
    if t.ndim != 2 or t.shape[0] != t.shape[1]:
        raise StereofxError(f"texture must be a square (N, N) array, got {t.shape}")
    off = float(offset)
    if not np.isfinite(off) or off < 0:
        raise StereofxError(f"offset must be ≥ 0, got {offset!r}")
    sc = float(secondary_scale)
    if not (np.isfinite(sc) and sc > 0):
        raise StereofxError(f"secondary_scale must be > 0, got {secondary_scale!r}")
    dx, dy = float(direction[0]), float(direction[1])
    norm = math.hypot(dx, dy)
    if norm == 0:
        dx, dy, norm = 1.0, 0.0, 1.0
    dx, dy = dx / norm, dy / norm
    n = t.shape[0]
    u, v = _grid(n)  # v up; image y down → centre at (dx, −dy)·2·off in [−1,1] units
    cu, cv = 2.0 * off * dx, -2.0 * off * dy
    second = _reduce((u - cu) ** 2 + (v - cv) ** 2 <= sc * sc, n)
    return (t * second).astype(np.float32)
