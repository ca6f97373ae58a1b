"""Depth-aware bokeh with occlusion (thesis §5.4, SPEC §5).

``bokeh(image, depth, f_number=...)`` renders a shallow depth of field from one image
and its depth: restore clipped highlights (SPEC §4), compute each pixel's circle of
confusion from the thin lens (5.18–5.20), and scatter each pixel's light over its
aperture-shaped kernel (5.21, 5.33–5.38), compositing near to far with the occlusion
rule (5.22–5.25), in linear light.

Two implementations share one kernel model (:mod:`.kernels`):

- the fast path (:mod:`.scatter`): depth-binned scattering of sparse horizontal
  kernel derivatives with per-row prefix sums — cost grows with pixels × CoC
  diameter, not diameter²;
- the exact rule (:mod:`.scatter_exact`, ``exact=True``): per output pixel, sort every
  covering disc by depth; for tiny images and for measuring the fast path.

Beyond the thesis (on by default, ``occlusion="thesis", hidden=False`` reproduces it):
``occlusion="saturate"`` keeps only the fraction of the last layer needed to reach
weight 1, and ``hidden=True`` extends farther surfaces behind foreground edges
(:mod:`.hidden`) so a blurred foreground is see-through at its rim rather than
leaving a sharp or dark halo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import StereofxError
from ..highlights import DEFAULTS as _HIGHLIGHTS
from ..validation import as_image, as_mask, positive, size_text
from .coc import DEFAULTS as _COC
from .coc import FULL_FRAME_WIDTH_MM, coc_diameter_px, focus_depth, resolve_lens, signed_coc_px

__all__ = ["bokeh", "render_bokeh", "BokehResult", "coc_diameter_px", "signed_coc_px", "focus_depth",
           "OCCLUSION_RULES", "lens_from_camera", "DEFAULTS"]

OCCLUSION_RULES = ("saturate", "thesis")

#: Defaults of :func:`render_bokeh` / :func:`bokeh`, each written once (:class:`reference.params.BokehParams`
#: and the command line read them): a circular aperture, the beyond-the-thesis occlusion (``"saturate"``,
#: ``hidden``) and soft edges on (module doc), the scatter restoring highlights itself with the luminance
#: estimate's ``C_intensity`` (:data:`reference.highlights.DEFAULTS`), (5.20) as corrected
#: (:data:`reference.bokeh.coc.DEFAULTS`). The f-number has no default here: ``BokehParams.f_number``.
DEFAULTS = {"aperture": "circle", "swirl": 0.0, "secondary_scale": 1.25, "highlights": True,
            "highlight_strength": _HIGHLIGHTS["strength"], "exact": False, "occlusion": "saturate", "hidden": True,
            "gamma_space": False, "bin_width_px": 1.0, "thesis_form": _COC["thesis_form"], "soft_edges": True}


@dataclass
class BokehResult:
    """What :func:`render_bokeh` made.

    ``image`` linear HDR ``(M, N, 3)`` float32; ``coc_px`` the CoC diameters ``(M, N)``;
    ``signed_coc_px`` with sign (+ in front of focus); ``focus_depth_m``; ``lens``
    ``(f_mm, f_FF_mm, sensor_width_mm)``; ``highlights`` the restored highlights (list of
    :class:`reference.highlights.Highlight`, empty when off); ``hidden_pixels`` how many
    hidden-background sources were added.
    """

    image: np.ndarray
    coc_px: np.ndarray
    signed_coc_px: np.ndarray
    focus_depth_m: float
    lens: tuple
    highlights: list = field(default_factory=list)
    hidden_pixels: int = 0


def _fill_depth(depth: np.ndarray) -> np.ndarray:
    """NaN depths take the depth of the nearest valid pixel (Euclidean)."""
    bad = np.isnan(depth)
    if not bad.any():
        return depth
    if bad.all():
        raise StereofxError("depth has no valid value")
    from scipy import ndimage

    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return depth[idx[0], idx[1]]


def lens_from_camera(camera, width_px: int, *, focal_length_mm=None, equivalent_focal_length_mm=None,
                     sensor_width_mm=None):
    """``(f_mm, f_FF_mm, w_SS_mm)``: explicit values win; else the camera's field of view on a
    ``sensor_width_mm`` (camera's, else 36 mm) sensor; else a full-frame 50 mm lens."""
    if sensor_width_mm is None and camera is not None and getattr(camera, "sensor_width_mm", None):
        sensor_width_mm = camera.sensor_width_mm
    if focal_length_mm is None and equivalent_focal_length_mm is None:
        if camera is not None:
            w_ss = FULL_FRAME_WIDTH_MM if sensor_width_mm is None else positive(sensor_width_mm, "sensor_width_mm")
            # Same field of view at this image width as the calibrated camera.
            focal_length_mm = camera.focal_px / camera.width * w_ss
        else:
            equivalent_focal_length_mm = 50.0
    return resolve_lens(focal_length_mm=focal_length_mm, equivalent_focal_length_mm=equivalent_focal_length_mm,
                        sensor_width_mm=sensor_width_mm)


def render_bokeh(image, depth, *, f_number, focus_depth_m=None, focus_point=None, alpha=None, camera=None,
                 focal_length_mm=None, equivalent_focal_length_mm=None, sensor_width_mm=None,
                 aperture=DEFAULTS["aperture"], swirl: float = DEFAULTS["swirl"],
                 secondary_scale: float = DEFAULTS["secondary_scale"], highlights: bool = DEFAULTS["highlights"],
                 highlight_strength: float = DEFAULTS["highlight_strength"], disparity=None, rng=None,
                 seed: int | None = None, exact: bool = DEFAULTS["exact"], occlusion: str = DEFAULTS["occlusion"],
                 hidden: bool = DEFAULTS["hidden"], gamma_space: bool = DEFAULTS["gamma_space"],
                 bin_width_px: float = DEFAULTS["bin_width_px"], max_coc_px: float | None = None,
                 thesis_form: bool = DEFAULTS["thesis_form"], cat_eye: dict | None = None,
                 soft_edges: bool = DEFAULTS["soft_edges"]) -> BokehResult:
    """Depth-aware bokeh; see :func:`bokeh` for the parameters. Returns a :class:`BokehResult`."""
    from .. import color
    from ..progress import progress
    from .kernels import ApertureModel

    img = as_image(image, "image")
    h, w = img.shape[:2]
    z = np.array(depth, dtype=np.float32, copy=True)
    if z.ndim != 2:
        raise StereofxError(f"depth must have shape (M, N), got {z.shape}")
    if z.shape != (h, w):
        raise StereofxError(f"depth is {size_text(z.shape)} but the image is {size_text(img.shape)}")
    z[np.isfinite(z) & (z <= 0)] = np.nan
    z[np.isneginf(z)] = np.nan
    z = _fill_depth(z)
    if occlusion not in OCCLUSION_RULES:
        raise StereofxError(f"occlusion must be one of {', '.join(OCCLUSION_RULES)}, got {occlusion!r}")
    bin_width_px = positive(bin_width_px, "bin_width_px")
    if alpha is not None:
        alpha = as_mask(alpha, "alpha", shape=img.shape)
    lens = lens_from_camera(camera, w, focal_length_mm=focal_length_mm,
                            equivalent_focal_length_mm=equivalent_focal_length_mm, sensor_width_mm=sensor_width_mm)
    f_real, f_ff, w_ss = lens
    if cat_eye:
        if swirl:
            raise StereofxError("give swirl or cat_eye, not both")
        try:
            per_tan = float(cat_eye["offset_per_tan_theta"])
        except (KeyError, TypeError, ValueError):
            raise StereofxError(f"cat_eye needs a number 'offset_per_tan_theta', got {cat_eye!r}") from None
        secondary_scale = float(cat_eye.get("secondary_scale", secondary_scale))
        focal_px = camera.focal_px * w / camera.width if camera is not None else f_real / w_ss * w
        swirl = per_tan * float(np.hypot((w - 1) / 2.0, (h - 1) / 2.0)) / focal_px
    d_focus = focus_depth(z, focus_depth_m=focus_depth_m, focus_point=focus_point, alpha=alpha)
    signed = signed_coc_px(z, f_number=f_number, focus_depth_m=d_focus, width_px=w, focal_length_mm=f_real,
                           sensor_width_mm=w_ss, thesis_form=thesis_form).astype(np.float64)
    cap = 0.5 * min(h, w) if max_coc_px is None else positive(max_coc_px, "max_coc_px")
    signed = np.clip(signed, -cap, cap)
    if soft_edges:  # pixels at depth edges take the CoC their colour says (no sharp shards, issue 17)
        from .edges import soft_edge_coc

        signed = soft_edge_coc(signed, img)

    with progress(4, "bokeh") as bar:
        table = []
        work = img
        if highlights:
            from ..highlights import restore_highlights

            if disparity is not None:
                disp = np.asarray(disparity, dtype=np.float32)
                if disp.shape != (h, w):
                    raise StereofxError(f"disparity is {size_text(disp.shape)} but the image is {size_text(img.shape)}")
            elif camera is not None:
                disp = camera.disparity(z)
            else:
                # No stereo geometry: a nominal 10 cm baseline at this field of view.
                disp = (f_real / w_ss * w * 0.1 / z).astype(np.float32)
            work, table = restore_highlights(img, disp, strength=highlight_strength, rng=rng, seed=seed)
        bar.update(note="highlights")
        model = ApertureModel(aperture, (h, w), swirl=swirl, secondary_scale=secondary_scale)
        if cat_eye and cat_eye.get("vignetting", True):
            # a physical stop also dims what it cuts: every point's light × the open share of its pupil
            yy, xx = np.mgrid[0:h, 0:w]
            work = np.asarray(work, np.float64) * model.transmission(xx, yy)[..., None]
        if gamma_space:
            work = color.linear_to_srgb(work)
        # float32 light (the photo's type) stays float32: values are the same in float64, and a
        # float64 copy would be 12 bytes a pixel more at the peak (hidden layers, 12 MP)
        work = np.asarray(work, dtype=np.float32 if np.asarray(work).dtype == np.float32 else np.float64)

        ys, xs = np.indices((h, w), dtype=np.int32)
        ys = ys.ravel()
        xs = xs.ravel()
        near = signed.ravel()
        rgb = work.reshape(-1, 3)
        n_hidden = 0
        if hidden:
            from .hidden import extend_background

            hs, hrgb, _ = extend_background(work, signed, threshold_px=max(1.0, bin_width_px))
            m = ~np.isnan(hs)
            n_hidden = int(m.sum())
            if n_hidden:
                hy, hx = np.nonzero(m)
                ys = np.concatenate([ys, hy])
                xs = np.concatenate([xs, hx])
                near = np.concatenate([near, hs[m]])
                rgb = np.concatenate([rgb, hrgb[m]])
            del hs, hrgb, m  # full-size float64 layers, copied into the source list above
        bar.update(note="sources")
        coc = np.abs(near)
        if exact:
            from .scatter_exact import scatter_exact

            rgb = np.asarray(rgb, np.float64)
            kernels = [model.dense(float(c), float(x), float(y)) for c, x, y in zip(coc, xs, ys)]
            bar.update(note="kernels")
            acc = scatter_exact(ys, xs, rgb, near, kernels, shape=(h, w), rule=occlusion)
        else:
            from .scatter import scatter_binned

            # the photo's own precision for the sources' light and the uncovered-pixel fallback
            # (float32, the output's type; the scatter sums stay float64): 12 MP peak 3.4 -> 2 GB
            rgb = np.asarray(rgb, np.float32)
            work = np.asarray(work, np.float32)
            keys = model.keys(coc, xs, ys)
            bank = model.bank(keys)
            kidx = bank.index(keys).astype(np.int32)
            del keys, coc
            bins = np.floor((near.max() - near) / bin_width_px).astype(np.int32)
            del near
            order = np.argsort(bins, kind="stable")
            bins = bins[order]
            starts = np.searchsorted(bins, np.arange(int(bins[-1]) + 2))
            del bins
            bar.update(note=f"{bank.keys.size} kernels")
            # sorted one at a time, each replacing its source: one extra copy alive, not four;
            # positions and kernel indices as int32 (12 MP: 4 bytes a source each, not 8)
            ys = ys[order].astype(np.int32)
            xs = xs[order].astype(np.int32)
            rgb = rgb[order]
            kidx = kidx[order]
            del order
            coc = near = None
            acc = scatter_binned(ys, xs, rgb, kidx, starts, bank, shape=(h, w), rule=occlusion)
            del kidx
        del ys, xs, near, rgb, coc  # the sources (~50 bytes a pixel) are done with before compositing
        out = np.empty((h, w, 3), np.float32)
        for y0 in range(0, h, 256):  # composite in row blocks: no full-size float64 temporaries at 12 MP
            a = acc[y0:y0 + 256]
            wsum = a[..., 3]
            ok = wsum > 1e-9
            out[y0:y0 + 256] = np.maximum(np.where(ok[..., None], a[..., :3] / np.where(ok, wsum, 1.0)[..., None],
                                                   work[y0:y0 + 256]), 0.0)
        del acc
        if gamma_space:
            out = color.srgb_to_linear(out)  # not clipped: HDR values above 1 decode on the same curve
        bar.update(note="composited")
    return BokehResult(image=out, coc_px=np.abs(signed).astype(np.float32), signed_coc_px=signed.astype(np.float32),
                       focus_depth_m=float(d_focus), lens=lens, highlights=list(table), hidden_pixels=n_hidden)


def bokeh(image, depth, *, f_number, focus_depth_m=None, focus_point=None, alpha=None, camera=None,
          focal_length_mm=None, equivalent_focal_length_mm=None, sensor_width_mm=None, aperture=DEFAULTS["aperture"],
          swirl: float = DEFAULTS["swirl"], secondary_scale: float = DEFAULTS["secondary_scale"],
          highlights: bool = DEFAULTS["highlights"], highlight_strength: float = DEFAULTS["highlight_strength"],
          disparity=None, rng=None, seed: int | None = None, exact: bool = DEFAULTS["exact"],
          occlusion: str = DEFAULTS["occlusion"], hidden: bool = DEFAULTS["hidden"],
          gamma_space: bool = DEFAULTS["gamma_space"], bin_width_px: float = DEFAULTS["bin_width_px"],
          max_coc_px: float | None = None, thesis_form: bool = DEFAULTS["thesis_form"], cat_eye: dict | None = None,
          soft_edges: bool = DEFAULTS["soft_edges"]) -> np.ndarray:
    """Render a shallow depth of field (thesis §5.4).

    Parameters
    ----------
    image : (M, N, 3) float
        Linear RGB ≥ 0 (clipped highlights exactly 1).
    depth : (M, N) float
        z-depth in metres, ``+inf`` sky; NaN (invalid) takes the nearest valid depth.
    f_number : float
        ``F``: the only blur-strength control (5.20).
    focus_depth_m, focus_point, alpha
        Focus distance, a pixel ``(x, y)`` to focus on, or the main object's matte
        ``(M, N)`` in ``[0, 1]`` whose mean depth is focused (the thesis' default); see
        :func:`reference.bokeh.coc.focus_depth`.
    camera : StereoCamera, optional
        Gives the field of view (and sensor width, if set) and the disparity for the
        highlights' luminance.
    focal_length_mm, equivalent_focal_length_mm, sensor_width_mm
        Lens; see :func:`lens_from_camera` for the defaults.
    aperture : str or array
        Spec for :func:`reference.aperture.get_aperture` (``"circle"``, ``"blades:6"``,
        ``"heart"``, ``"star"``, ``"drip"``, a path, an array).
    swirl : float ≥ 0
        Cat's-eye shift at the frame corner in aperture diameters (5.37–5.38); 0 off.
    secondary_scale : float
        Diameter ratio of the secondary (vignetting) aperture.
    highlights : bool
        Restore clipped highlights first (SPEC §4) so light spots come out bright and
        coloured; ``highlight_strength`` is ``C_intensity`` of (5.32).
    disparity : (M, N), optional
        For the highlights' luminance; else from ``camera`` or a nominal 10 cm baseline.
    rng, seed
        Randomness of the highlight blur sizes; same seed → identical output.
    exact : bool
        Use the per-pixel reference implementation (tiny images only).
    occlusion : {"saturate", "thesis"}
        Occlusion rule; ``"thesis"`` keeps the whole disc that crosses weight 1 (5.25).
    hidden : bool
        Extend farther surfaces behind foreground edges (partial occlusion).
    gamma_space : bool
        Scatter sRGB-encoded values as the thesis did (default: linear light).
    bin_width_px : float
        Depth-bin width of the fast path, in pixels of signed CoC.
    max_coc_px : float, optional
        Cap on the CoC diameter (default half the shorter image side).
    thesis_form : bool
        Use the thesis' printed CoC formula (``w_SS²``) instead of the derived one.
    cat_eye : dict, optional
        A physical secondary stop as in a synthetic scene's ``meta.json``
        (``offset_per_tan_theta``: shift of the stop's disc in pupil diameters per unit
        ``tan θ``; ``secondary_scale``); turned into ``swirl = offset_per_tan_theta ·
        tan θ_corner``. Give it or ``swirl``, not both. Unlike the thesis' swirl, a physical
        stop also vignettes: each pixel's light is scaled by the share of the pupil the stop
        leaves open there (``ApertureModel.transmission``; ``"vignetting": False`` in the
        dict turns that off).
    soft_edges : bool
        Within a few pixels of a depth discontinuity, pixels whose colour belongs to the
        other side take that side's CoC (:func:`reference.bokeh.edges.soft_edge_coc`, issue
        17: no sharp background shards along silhouettes); ``False`` uses the depth as given.

    Returns
    -------
    (M, N, 3) float32 linear HDR image (tone-map or clip for display).

    Examples
    --------
    >>> img = np.full((32, 32, 3), 0.5, np.float32)
    >>> out = bokeh(img, np.full((32, 32), 3.0), f_number=2.0, focus_depth_m=1.0, highlights=False)
    >>> float(abs(out[16, 16] - 0.5).max()) < 1e-5
    True
    """
    return render_bokeh(image, depth, f_number=f_number, focus_depth_m=focus_depth_m, focus_point=focus_point,
                        alpha=alpha, camera=camera, focal_length_mm=focal_length_mm,
                        equivalent_focal_length_mm=equivalent_focal_length_mm, sensor_width_mm=sensor_width_mm,
                        aperture=aperture, swirl=swirl, secondary_scale=secondary_scale, highlights=highlights,
                        highlight_strength=highlight_strength, disparity=disparity, rng=rng, seed=seed, exact=exact,
                        occlusion=occlusion, hidden=hidden, gamma_space=gamma_space, bin_width_px=bin_width_px,
                        max_coc_px=max_coc_px, thesis_form=thesis_form, cat_eye=cat_eye,
                        soft_edges=soft_edges).image
