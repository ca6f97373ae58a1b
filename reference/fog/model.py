"""Depth-aware fog (thesis §4.4, SPEC §3): the homogeneous and heterogeneous models and a prepared renderer.

The model, per pixel ``p`` (thesis (4.6)–(4.11))::

    L(p)     = τ̂(p)·I(p) + (1 − τ̂(p))·C_fog(p)
    C_fog(p) = (C_air + ω·(G_σ ⋆ I)(p)) / (1 + ω)
    τ̂(p)     = f_α(τ_h(p)),   τ_h(p) = exp(−ρ · g(p) · T(p) · M(p))

with ``ρ = density_per_m``, ``T`` a texture map, ``M`` a painted mask (both in
``[0, 1]``, default 1), ``f_α`` the Bézier tone arc (:class:`~reference.fog.arc.BezierArc`,
default the identity) and ``g`` the path length through the fog:

* ``distance="ray"`` (default, physically right): the distance from the camera centre to
  the surface along the pixel's ray, ``g = z·sqrt(1 + ((x−cx)/f)² + ((y−cy)/f)²)``;
* ``distance="z"`` (the thesis): the z-depth ``D(p)`` itself (4.7);
* with ``height_fog`` the effective length of the closed-form integral through an
  exponential height fog (:mod:`reference.fog.height`).

Sky (``depth = +inf``): ``τ = 0``, pure fog colour, unless ``sky_distance_m`` gives the
horizon a finite distance (or a climbing ray leaves a height fog).

Scale without a calibration (``camera=None``): the depth is taken as relative and
divided by its median over the finite pixels, so one unit is the scene's median depth
and ``density_per_m`` reads "per median scene depth" — ``density_per_m=1`` makes
``τ = e⁻¹ ≈ 0.37`` at the median depth, whatever the units of the relative depth were.
There is no field of view either, so ``"ray"`` equals ``"z"``; height fog then uses a
nominal camera (focal length = the longer image side, :meth:`StereoCamera.relative`)
and heights in the same relative units.

Linear light by default: the image, air colour and output are linear RGB (DESIGN
convention 1). ``gamma_space=True`` reproduces the thesis' maths on sRGB-encoded
values: the image is encoded, blurred and mixed with the encoded air colour, and the
result decoded back to linear (so the *same* air colour looks the same in both modes;
only the mixing differs).
"""

from __future__ import annotations

import numpy as np

from ..camera import StereoCamera
from ..errors import StereofxError
from ..validation import as_image, as_mask, blur_sigma, positive, size_text
from .arc import BezierArc
from .height import HeightFog, effective_length

__all__ = ["fog", "FogRenderer", "DEFAULTS", "path_length", "default_sigma", "gaussian_blur", "occlusion_aware_blur",
           "soft_edge_depth"]

#: Defaults of the fog parameters, each written once (:class:`reference.params.FogParams` and the
#: command line read them): the path length along the view ray, the sky at infinity (pure fog colour),
#: the mix in linear light, the plain blur of ``C_fog`` and soft depth edges.
DEFAULTS = {"density_per_m": 0.1, "air": (0.8, 0.8, 0.8), "omega": 0.3, "lut_size": 4096, "distance": "ray",
            "sky_distance_m": np.inf, "gamma_space": False, "occlusion_blur": False, "soft_edges": True}

_DISTANCES = ("ray", "z")


def default_sigma(shape) -> float:
    """Default blur for ``C_fog``: 2 % of the longer image side (px)."""
    return max(1.0, 0.02 * max(shape[0], shape[1]))


def gaussian_blur(image, sigma_px: float) -> np.ndarray:
    """``G_σ ⋆ I`` for the fog colour (4.8), mirrored borders, float32.

    Small σ (< 12 px) is an exact separable Gaussian (OpenCV). Larger σ — the default is
    2 % of the image, 48 px at 2400×1600, which costs seconds at full resolution — is
    computed on an image reduced by an integer factor ``f = ⌊σ/6⌋`` (area averaging),
    blurred with the σ that leaves the same total variance
    ``σ'² = (σ² − f²/12 − f²/6)/f²`` (box reduction and bilinear enlargement add
    ``f²/12`` and ``f²/6``), then enlarged bilinearly. The result is smooth at scale σ, so
    the error is small (the tests compare it with an exact Gaussian).
    """
    import cv2

    img = np.ascontiguousarray(image, dtype=np.float32)
    h, w = img.shape[:2]
    f = int(sigma_px // 6)
    if f < 2 or min(h, w) // f < 8:
        return np.ascontiguousarray(cv2.GaussianBlur(img, (0, 0), sigmaX=sigma_px, sigmaY=sigma_px,
                                                     borderType=cv2.BORDER_REFLECT_101), dtype=np.float32)
    small = cv2.resize(img, (max(1, round(w / f)), max(1, round(h / f))), interpolation=cv2.INTER_AREA)
    s2 = max(sigma_px ** 2 - f * f / 12.0 - f * f / 6.0, (0.5 * f) ** 2) / (f * f)
    s = float(np.sqrt(s2))
    small = cv2.GaussianBlur(small, (0, 0), sigmaX=s, sigmaY=s, borderType=cv2.BORDER_REFLECT_101)
    return np.ascontiguousarray(cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR), dtype=np.float32)


#: depth anchors of :func:`occlusion_aware_blur` (log-spaced over the scene's finite depths)
OCCLUSION_ANCHORS = 8


def occlusion_aware_blur(image, depth, sigma_px: float, *, anchors: int = OCCLUSION_ANCHORS) -> np.ndarray:
    """``G_σ ⋆ I`` for the fog colour (4.8) over the pixels **at least as far** as each pixel (issue 17).

    The fog in front of a surface is lit by the scene around and behind it, not by a thin
    object standing in front of it: with a plain blur a dark antler or handle darkens the
    fog colour of the far background next to it, a dark rim ``σ`` wide. Here pixel ``p`` at
    depth ``z`` gets ``G⋆(I·w_z) / G⋆w_z`` with ``w_z(q) = clip(1 + (log z_q − log z)/s, 0, 1)``
    (1 for pixels farther than ``z``, fading out over one anchor spacing ``s`` in front of it),
    evaluated at ``anchors`` log-spaced depths and interpolated linearly in ``log z`` between
    them (continuous along a receding ground). Sky (``+inf``) is the farthest; a constant depth
    gives :func:`gaussian_blur` exactly.
    """
    img = np.ascontiguousarray(image, dtype=np.float32)
    z = np.asarray(depth, np.float64)
    fin = np.isfinite(z) & (z > 0)
    if not fin.any():
        return gaussian_blur(img, sigma_px)
    lz_f = np.log(z[fin])
    lo, hi = float(lz_f.min()), float(lz_f.max())
    if hi - lo < 1e-6 and fin.all():
        return gaussian_blur(img, sigma_px)
    sky = np.isposinf(z)
    top = hi + max(hi - lo, 1.0) / max(anchors - 1, 1) if sky.any() else hi
    lz = np.where(fin, np.log(np.where(fin, z, 1.0)), top)  # NaN/sky → the farthest
    k = max(2, int(anchors))
    grid = np.linspace(lo, top, k)
    step = float(grid[1] - grid[0])
    h, w = img.shape[:2]
    out = np.zeros((h, w, 3), np.float64)
    plain = None
    pos = np.clip((lz - lo) / step, 0.0, k - 1.0)
    i0 = np.minimum(np.floor(pos).astype(np.int64), k - 2)
    frac = pos - i0
    for a in range(k):
        sel0, sel1 = i0 == a, i0 == a - 1  # pixels that use anchor a as their lower / upper bracket
        if not (sel0.any() or sel1.any()):
            continue
        wgt = np.clip(1.0 + (lz - grid[a]) / step, 0.0, 1.0).astype(np.float32)
        stack = np.concatenate([img * wgt[..., None], wgt[..., None]], axis=2)
        b = gaussian_blur(stack, sigma_px)
        blur = b[..., :3] / np.maximum(b[..., 3:], 1e-6)
        thin = b[..., 3] < 1e-3  # nothing that far nearby (only at a tiny interpolation weight)
        if thin.any():
            plain = gaussian_blur(img, sigma_px) if plain is None else plain
            blur[thin] = plain[thin]
        wa = np.where(sel0, 1.0 - frac, 0.0) + np.where(sel1, frac, 0.0)
        out += blur * wa[..., None]
    return out.astype(np.float32)


def soft_edge_depth(depth, image) -> np.ndarray:
    """Depth with the pixels at depth discontinuities set by their colour (issue 17).

    A matcher fattens near objects by a pixel or two and an anti-aliased edge pixel mixes
    both surfaces: with one surface's depth the fog makes a rim (a background pixel with the
    foreground's depth stays clear — a dark seam around a thin object in heavy fog). The
    same colour test as :func:`reference.bokeh.edges.soft_edge_coc`, on ``−log z`` (a jump of
    more than 10 % in depth is a discontinuity; sky counts as ten times the farthest surface):
    a pixel whose colour belongs to the other side gets that side's depth, a mixed pixel a
    depth between both (geometric, by its matte).
    """
    from ..bokeh.edges import soft_edge_coc

    z = np.asarray(depth, np.float64)
    fin = np.isfinite(z)
    if not fin.any():
        return np.asarray(depth, np.float32)
    far = 10.0 * float(z[fin].max())
    s = -np.log(np.where(fin, z, far))
    s2 = soft_edge_coc(s, image, min_jump_px=float(np.log(1.1)), rel_jump=0.0)
    moved = s2 != s
    out = np.array(depth, np.float32, copy=True)
    out[moved] = np.exp(-s2[moved]).astype(np.float32)
    return out


def _as_depth(depth, shape) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise StereofxError(f"depth must have shape (M, N), got {d.shape}")
    if not np.issubdtype(d.dtype, np.number):
        raise StereofxError(f"depth must be numeric, got dtype {d.dtype}")
    if d.shape != tuple(shape[:2]):
        raise StereofxError(f"depth is {size_text(d.shape)} but the image is {size_text(shape)}")
    d = np.asarray(d, dtype=np.float32)
    nan = int(np.isnan(d).sum())
    if nan:
        raise StereofxError(f"depth has {nan} invalid (NaN) pixels; fog needs a dense depth — refine the disparity "
                            "first (e.g. --refine)")
    bad = int((d <= 0).sum())
    if bad:
        raise StereofxError(f"depth must be > 0 (metres, +inf for sky), got {bad} pixels ≤ 0 "
                            f"(min {float(d.min()):g})")
    return d


def _frame_map(value, name: str, shape) -> np.ndarray:
    """Per-frame texture/mask: a float32 C-contiguous map of the image's size is used as it is
    (the kernel clips it to ``[0, 1]`` and counts non-finite values; never modified); anything
    else goes through :func:`_as_map`."""
    if isinstance(value, np.ndarray) and value.dtype == np.float32 and value.shape == tuple(shape[:2]) \
            and value.flags.c_contiguous:
        return value
    return _as_map(value, name, shape)


def _as_map(value, name: str, shape) -> np.ndarray:
    """Texture/mask → float32 ``(M, N)`` in ``[0, 1]`` (RGB maps are averaged)."""
    a = np.asarray(value)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = np.mean([as_mask(a[..., c], name) for c in range(3)], axis=0)
    m = as_mask(a, name, shape=shape)
    return np.ascontiguousarray(m, dtype=np.float32)


def _as_arc(arc):
    if arc is None or isinstance(arc, BezierArc):
        return arc
    if isinstance(arc, dict):
        return BezierArc.from_dict(arc)
    try:
        return BezierArc.from_flat(list(np.asarray(arc, dtype=np.float64).ravel()))
    except (TypeError, ValueError) as exc:
        if isinstance(exc, StereofxError):
            raise
        raise StereofxError(f"arc must be a BezierArc, a dict or 8 numbers, got {arc!r}") from None


def _as_height_fog(height_fog):
    if height_fog is None or isinstance(height_fog, HeightFog):
        return height_fog
    if isinstance(height_fog, dict):
        return HeightFog.from_dict(height_fog)
    raise StereofxError(f"height_fog must be a HeightFog, a dict or None, got {type(height_fog).__name__}")


def _as_air(air) -> np.ndarray:
    try:
        a = np.asarray(air, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise StereofxError(f"air must be an RGB triple, got {air!r}") from None
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size != 3 or not np.isfinite(a).all() or (a < 0).any():
        raise StereofxError(f"air must be three finite linear RGB values ≥ 0, got {air!r}")
    return a


def path_length(depth, *, camera: StereoCamera | None = None, distance: str = DEFAULTS["distance"],
                sky_distance_m: float = DEFAULTS["sky_distance_m"]) -> tuple[np.ndarray, float]:
    """Path length through the fog per pixel and the unit it is in.

    Parameters
    ----------
    depth : (M, N) array
        z-depth in metres (``+inf`` sky), or relative depth when ``camera`` is None.
    camera : StereoCamera, optional
        Calibration. Without it the depth is relative (see the module docstring).
    distance : {"ray", "z"}
        Along each pixel's ray (physically right) or the z-depth (thesis (4.7)).
    sky_distance_m : float
        Distance given to infinite-depth pixels (in the units of ``depth``); ``inf`` keeps
        the sky at infinity (pure fog colour).

    Returns
    -------
    length : (M, N) float32
        In metres with a camera, in units of the median depth without one.
    scale : float
        The length of one unit of ``length`` in the units of ``depth`` (1 with a camera).
    """
    if distance not in _DISTANCES:
        raise StereofxError(f"distance must be one of {', '.join(_DISTANCES)}, got {distance!r}")
    sky = float(sky_distance_m)
    if not (sky > 0):
        raise StereofxError(f"sky_distance_m must be > 0 (inf for a sky at infinity), got {sky_distance_m!r}")
    d = np.asarray(depth, dtype=np.float32)
    inf = np.isinf(d)
    if camera is None:
        finite = d[~inf]
        scale = float(np.median(finite)) if finite.size else 1.0
        length = d / np.float32(scale)
        if np.isfinite(sky):
            length = np.where(inf, np.float32(sky / scale), length)
        return np.ascontiguousarray(length, dtype=np.float32), scale
    if (camera.height, camera.width) != d.shape:
        raise StereofxError(f"camera is for {camera.width}×{camera.height} images but depth is {size_text(d.shape)}")
    if distance == "ray":
        length = camera.ray_distance(d)
    else:
        length = d.copy()
    if np.isfinite(sky):
        length = np.where(inf, np.float32(sky), length)
    return np.ascontiguousarray(length, dtype=np.float32), 1.0


class FogRenderer:
    """Prepare once, re-render fog for any parameters fast (the interactive editor's engine).

    Preparation validates the image and depth and computes the path lengths; blurred
    images (one per ``sigma_px``) and height-fog lengths (one per :class:`HeightFog`) are
    computed on first use and cached. :meth:`render` is then one fused parallel pass
    (numba) over the image: about 10 float operations per pixel. A renderer reuses an
    internal buffer between frames, so use one per thread.

    Parameters
    ----------
    image : (M, N, 3) array
        Linear RGB, ≥ 0.
    depth : (M, N) array
        z-depth in metres, ``+inf`` for the sky; relative depth when ``camera`` is None.
        Must be dense (no NaN).
    camera : StereoCamera, optional
    sigma_px : float, optional
        Default blur of ``C_fog`` (:func:`default_sigma` if omitted).
    distance, sky_distance_m, gamma_space
        Defaults for :meth:`render` (see :func:`fog`).

    Examples
    --------
    >>> import numpy as np
    >>> r = FogRenderer(np.full((4, 5, 3), 0.5, np.float32), np.full((4, 5), 2.0, np.float32))
    >>> out = r.render(density_per_m=0.0)
    >>> bool(np.array_equal(out, r.image))
    True
    """

    def __init__(self, image, depth, *, camera: StereoCamera | None = None, sigma_px: float | None = None,
                 distance: str = DEFAULTS["distance"], sky_distance_m: float = DEFAULTS["sky_distance_m"],
                 gamma_space: bool = DEFAULTS["gamma_space"], occlusion_blur: bool = DEFAULTS["occlusion_blur"],
                 soft_edges: bool = DEFAULTS["soft_edges"]):
        self.occlusion_blur = bool(occlusion_blur)
        self.image = as_image(image, "image")
        self.depth = _as_depth(depth, self.image.shape)
        if soft_edges:  # edge pixels take the depth their colour says (no rims from fattened depth)
            self.depth = soft_edge_depth(self.depth, self.image)
        if camera is not None and not isinstance(camera, StereoCamera):
            raise StereofxError(f"camera must be a StereoCamera or None, got {type(camera).__name__}")
        self.camera = camera
        self.sigma_px = default_sigma(self.image.shape) if sigma_px is None else blur_sigma(sigma_px, self.image.shape)
        self.distance = distance
        self.sky_distance_m = sky_distance_m
        self.gamma_space = bool(gamma_space)
        self._lengths: dict = {}
        self._blurs: dict = {}
        self._encoded = None
        self._tau_buf = None
        self._capped_cache: dict = {}
        self.length(distance=distance, sky_distance_m=sky_distance_m)  # validates and warms the cache

    # -- prepared quantities --------------------------------------------------------
    def length(self, *, distance: str | None = None, sky_distance_m: float | None = None,
               height_fog: HeightFog | dict | None = None) -> np.ndarray:
        """The (effective) path length ``g`` per pixel, cached; see :func:`path_length`."""
        distance = self.distance if distance is None else distance
        sky = self.sky_distance_m if sky_distance_m is None else sky_distance_m
        hf = _as_height_fog(height_fog)
        key = (distance, float(sky), hf)
        if key not in self._lengths:
            base_key = (distance, float(sky), None)
            if base_key not in self._lengths:
                self._lengths[base_key] = path_length(self.depth, camera=self.camera, distance=distance,
                                                      sky_distance_m=sky)
            base, scale = self._lengths[base_key]
            if hf is not None:
                cam = self.camera or StereoCamera.relative(self.image.shape[1], self.image.shape[0])
                g = np.ascontiguousarray(effective_length(base, cam, hf))
                self._lengths[key] = (g, scale)
        return self._lengths[key][0]

    @property
    def scale(self) -> float:
        """Units of ``depth`` per unit of length (1 with a camera; the median depth without)."""
        return self._lengths[(self.distance, float(self.sky_distance_m), None)][1]

    def blurred(self, sigma_px: float | None = None, *, gamma_space: bool | None = None) -> np.ndarray:
        """``G_σ ⋆ I`` (in the encoded domain with ``gamma_space``), cached per σ."""
        sigma = self.sigma_px if sigma_px is None else blur_sigma(sigma_px, self.image.shape)  # bounded: kernel ∝ σ
        gamma = self.gamma_space if gamma_space is None else bool(gamma_space)
        key = (sigma, gamma)
        if key not in self._blurs:
            if self.occlusion_blur:  # the fog colour from what lies at or behind each pixel (no dark rims)
                self._blurs[key] = occlusion_aware_blur(self._source(gamma), self.depth, sigma)
            else:
                self._blurs[key] = gaussian_blur(self._source(gamma), sigma)
        return self._blurs[key]

    def _source(self, gamma: bool) -> np.ndarray:
        if not gamma:
            return self.image
        if self._encoded is None:
            from ..color import linear_to_srgb

            self._encoded = np.ascontiguousarray(linear_to_srgb(self.image))
        return self._encoded

    # -- rendering ------------------------------------------------------------------
    _CAP = np.float32(3.0e38)  # lengths are capped so that 0·inf never occurs: ρ·T·M = 0 → τ = 1

    def _tau(self, density_per_m, texture, mask, height_fog, distance, sky_distance_m, out=None):
        """``exp(−ρ·g·T·M)`` (before the arc) into ``out`` (numpy's SIMD exp)."""
        rho = positive(density_per_m, "density_per_m", allow_zero=True)
        shape = self.image.shape
        g = self._capped(distance, sky_distance_m, height_fog)
        t = np.empty(shape[:2], np.float32) if out is None else out
        if texture is None and mask is None:
            with np.errstate(over="ignore"):  # ρ · (a capped infinite length) → −inf → τ = 0, as meant
                np.multiply(g, np.float32(-rho), out=t)
        else:
            from ._kernels import optical_kernel

            dummy = np.zeros((1, 1), np.float32)
            tex = dummy if texture is None else _frame_map(texture, "texture", shape)
            msk = dummy if mask is None else _frame_map(mask, "mask", shape)
            bad = optical_kernel(g, tex, msk, texture is not None, mask is not None, -rho, t)
            if bad:
                raise StereofxError(f"texture/mask contain {bad} NaN or infinite values")
        np.exp(t, out=t)
        return t

    def _capped(self, distance, sky_distance_m, height_fog):
        g = self.length(distance=distance, sky_distance_m=sky_distance_m, height_fog=height_fog)
        key = id(g)
        if self._capped_cache.get("key") != key:
            self._capped_cache = {"key": key, "g": np.minimum(g, self._CAP), "ref": g}
        return self._capped_cache["g"]

    def transmittance(self, *, density_per_m: float = DEFAULTS["density_per_m"], texture=None, mask=None, arc=None,
                      height_fog=None, distance: str | None = None, sky_distance_m: float | None = None,
                      lut_size: int = DEFAULTS["lut_size"]) -> np.ndarray:
        """``τ̂ = f_α(exp(−ρ·g·T·M))`` per pixel, float32 ``(M, N)`` in ``[0, 1]``."""
        from ._kernels import arc_kernel

        t = self._tau(density_per_m, texture, mask, height_fog, distance, sky_distance_m)
        arc = _as_arc(arc)
        if arc is not None and not arc.is_identity:
            arc_kernel(t, arc.lut(lut_size))
        return t

    def render_srgb8(self, *, density_per_m: float = DEFAULTS["density_per_m"], air=DEFAULTS["air"],
                     omega: float = DEFAULTS["omega"], sigma_px: float | None = None, texture=None, mask=None,
                     arc=None, height_fog=None, distance: str | None = None, sky_distance_m: float | None = None,
                     gamma_space: bool | None = None, lut_size: int = DEFAULTS["lut_size"], out=None) -> np.ndarray:
        """Like :meth:`render`, straight to a display image: uint8 ``(M, N, 3)`` sRGB, clipped.

        For an editor that shows frames: the mix and the sRGB encoding are one pass (a
        65536-entry table; within one code value of encoding :meth:`render`'s output) —
        much cheaper than encoding a float frame afterwards — and ``gamma_space=True``
        costs nothing extra (the mix is already encoded).
        """
        from ._kernels import mix_kernel_u8

        shape = self.image.shape
        if out is not None and not (isinstance(out, np.ndarray) and out.shape == shape and out.dtype == np.uint8
                                    and out.flags.c_contiguous):
            raise StereofxError(f"out must be a C-contiguous uint8 array of shape {shape}")
        src, blur, t, lut, use_lut, air_v, om, gamma = self._frame(density_per_m, air, omega, sigma_px, texture, mask,
                                                                   arc, height_fog, distance, sky_distance_m,
                                                                   gamma_space, lut_size)
        if out is None:
            out = np.empty(shape, np.uint8)
        mix_kernel_u8(src, blur, t, lut, use_lut, air_v, om, _encode_table(gamma), out)
        return out

    def _frame(self, density_per_m, air, omega, sigma_px, texture, mask, arc, height_fog, distance, sky_distance_m,
               gamma_space, lut_size):
        """Everything a frame needs before the final pass."""
        shape = self.image.shape
        air_lin = _as_air(air)
        om = positive(omega, "omega", allow_zero=True)
        arc = _as_arc(arc)
        use_lut = arc is not None and not arc.is_identity
        lut = arc.lut(lut_size) if use_lut else np.zeros(2, np.float32)
        gamma = self.gamma_space if gamma_space is None else bool(gamma_space)
        if self._tau_buf is None:
            self._tau_buf = np.empty(shape[:2], np.float32)
        t = self._tau(density_per_m, texture, mask, height_fog, distance, sky_distance_m, out=self._tau_buf)
        if gamma:
            from ..color import linear_to_srgb

            air_v = linear_to_srgb(air_lin.astype(np.float32)).astype(np.float64)
        else:
            air_v = air_lin
        src = self._source(gamma)
        blur = self.blurred(sigma_px, gamma_space=gamma) if om > 0 else np.zeros((1, 1, 3), np.float32)
        return src, blur, t, lut, use_lut, air_v, om, gamma

    def render(self, *, density_per_m: float = DEFAULTS["density_per_m"], air=DEFAULTS["air"],
               omega: float = DEFAULTS["omega"], sigma_px: float | None = None, texture=None, mask=None, arc=None,
               height_fog=None, distance: str | None = None, sky_distance_m: float | None = None,
               gamma_space: bool | None = None, lut_size: int = DEFAULTS["lut_size"], out=None) -> np.ndarray:
        """Render fog with these parameters (see :func:`fog`); returns linear RGB ``(M, N, 3)`` float32.

        ``out`` may be a float32 C-contiguous ``(M, N, 3)`` array to render into (no
        allocation of the result; used by the interactive editor). ``None`` for
        ``sigma_px``, ``distance``, ``sky_distance_m`` and ``gamma_space`` means the
        renderer's defaults. Only a new ``sigma_px`` (a blur) or a new ``height_fog``
        (its lengths) costs more than one pass; both are cached afterwards.
        """
        from ._kernels import mix_kernel

        shape = self.image.shape
        if out is not None and not (isinstance(out, np.ndarray) and out.shape == shape and out.dtype == np.float32
                                    and out.flags.c_contiguous):
            raise StereofxError(f"out must be a C-contiguous float32 array of shape {shape}")
        src, blur, t, lut, use_lut, air_v, om, gamma = self._frame(density_per_m, air, omega, sigma_px, texture, mask,
                                                                   arc, height_fog, distance, sky_distance_m,
                                                                   gamma_space, lut_size)
        if out is None:
            out = np.empty(shape, np.float32)
        mix_kernel(src, blur, t, lut, use_lut, air_v, om, out)
        if gamma:
            from ..color import srgb_to_linear

            out[...] = srgb_to_linear(out)
        return out


_ENCODE: dict = {}


def _encode_table(gamma: bool) -> np.ndarray:
    """8-bit output table indexed by ``round(v·(n−1))``: sRGB curve (linear input) or identity ramp."""
    if gamma not in _ENCODE:
        if gamma:
            v = np.linspace(0.0, 1.0, 256)
        else:
            from ..color import linear_to_srgb

            v = linear_to_srgb(np.linspace(0.0, 1.0, 65536, dtype=np.float64).astype(np.float32)).astype(np.float64)
        _ENCODE[gamma] = np.round(np.clip(v, 0, 1) * 255).astype(np.uint8)
    return _ENCODE[gamma]


def fog(image, depth, *, camera: StereoCamera | None = None, density_per_m: float = DEFAULTS["density_per_m"],
        air=DEFAULTS["air"], omega: float = DEFAULTS["omega"], sigma_px: float | None = None, texture=None, mask=None,
        arc=None, height_fog=None, distance: str = DEFAULTS["distance"],
        sky_distance_m: float = DEFAULTS["sky_distance_m"], gamma_space: bool = DEFAULTS["gamma_space"],
        occlusion_blur: bool = DEFAULTS["occlusion_blur"], soft_edges: bool = DEFAULTS["soft_edges"]) -> np.ndarray:
    """Depth-aware fog on a photo (thesis (4.6)–(4.11), SPEC §3).

    Parameters
    ----------
    image : (M, N, 3) array
        Linear RGB, ≥ 0 (HDR allowed).
    depth : (M, N) array
        Dense z-depth in metres, ``+inf`` for the sky. With ``camera=None`` any relative
        depth: it is divided by its median (module docstring).
    camera : StereoCamera, optional
        Calibration: makes distances metric and enables ``distance="ray"``.
    density_per_m : float
        Optical density ρ ≥ 0 (extinction per metre; per median depth without a camera).
        0 returns the image unchanged.
    air : (3,) floats
        ``C_air``, linear RGB (also in gamma mode, where it is encoded before mixing).
    omega : float
        ω ≥ 0: weight of the blurred image in the fog colour (4.8). 0 gives a uniform
        fog of colour ``air``.
    sigma_px : float, optional
        Standard deviation of the Gaussian ``G_σ`` in pixels (default
        :func:`default_sigma`).
    texture : (M, N) or (M, N, 3) array, optional
        ``T`` in ``[0, 1]`` (integers are scaled; RGB is averaged).
    mask : (M, N) array, optional
        ``M`` in ``[0, 1]``, e.g. from :func:`reference.fog.paint_mask`.
    arc : BezierArc, dict or 8 numbers, optional
        The tone arc ``f_α`` (identity if omitted).
    height_fog : HeightFog or dict, optional
        Exponential height fog instead of a homogeneous medium.
    distance : {"ray", "z"}
        Path length along the ray (default) or the thesis' z-depth.
    sky_distance_m : float
        Distance given to the sky (``depth = inf``); ``inf`` = pure fog colour.
    gamma_space : bool
        Reproduce the thesis' maths on sRGB-encoded values.
    occlusion_blur : bool
        ``G_σ ⋆ I`` over the pixels at least as far as each pixel
        (:func:`occlusion_aware_blur`, issue 17: no dark rims around thin dark foreground
        objects); default ``False``, the thesis' plain blur (4.8): on the held-out landscapes
        the plain blur matches the path-traced fog better at the horizon (edge band 24.0 vs
        19.5 dB with the same fit, 21.9 refitted; ``benchmarks/results/edge_band.md``).
    soft_edges : bool
        Pixels at depth discontinuities take the depth their colour says
        (:func:`soft_edge_depth`, issue 17); ``False`` uses the depth as given.

    Returns
    -------
    (M, N, 3) float32, linear RGB.

    Examples
    --------
    >>> import numpy as np
    >>> img = np.zeros((2, 2, 3), np.float32)
    >>> out = fog(img, np.full((2, 2), np.inf, np.float32), air=(1, 1, 1), omega=0)
    >>> float(out.min())  # the sky is pure fog colour
    1.0
    """
    r = FogRenderer(image, depth, camera=camera, sigma_px=sigma_px, distance=distance, sky_distance_m=sky_distance_m,
                    gamma_space=gamma_space, occlusion_blur=occlusion_blur, soft_edges=soft_edges)
    return r.render(density_per_m=density_per_m, air=air, omega=omega, texture=texture, mask=mask, arc=arc,
                    height_fog=height_fog)
