"""Circle of confusion from the thin lens (thesis (5.18)–(5.20), SPEC §5) and the focus distance."""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError
from ..validation import positive

__all__ = ["coc_diameter_px", "signed_coc_px", "focus_depth", "FULL_FRAME_WIDTH_MM", "resolve_lens",
           "scale_relative_depth", "f_number_for_max_blur", "MAX_BLUR_PERCENTILE", "DEFAULTS"]

#: ``w_FF``: width of a full-frame (35 mm) sensor.
FULL_FRAME_WIDTH_MM = 36.0
#: Defaults of the CoC options, each written once (:data:`reference.bokeh.DEFAULTS` reads them):
#: ``thesis_form`` False is (5.20) with the errata's ``w_SS`` (the printed form has ``w_SS²``).
DEFAULTS = {"thesis_form": False}


def resolve_lens(*, focal_length_mm=None, equivalent_focal_length_mm=None, sensor_width_mm=None):
    """Return ``(f_real_mm, f_FF_mm, w_SS_mm)`` from whichever of the focal lengths is given."""
    w_ss = FULL_FRAME_WIDTH_MM if sensor_width_mm is None else positive(sensor_width_mm, "sensor_width_mm")
    if (focal_length_mm is None) == (equivalent_focal_length_mm is None):
        raise StereofxError("give exactly one of focal_length_mm (actual) and equivalent_focal_length_mm "
                            f"(full-frame equivalent), got {focal_length_mm!r} and {equivalent_focal_length_mm!r}")
    if focal_length_mm is not None:
        f = positive(focal_length_mm, "focal_length_mm")
        return f, f * FULL_FRAME_WIDTH_MM / w_ss, w_ss
    f_ff = positive(equivalent_focal_length_mm, "equivalent_focal_length_mm")
    return f_ff * w_ss / FULL_FRAME_WIDTH_MM, f_ff, w_ss


def signed_coc_px(depth, *, f_number, focus_depth_m, width_px, focal_length_mm=None,
                  equivalent_focal_length_mm=None, sensor_width_mm=None,
                  thesis_form: bool = DEFAULTS["thesis_form"]) -> np.ndarray:
    """CoC diameter with a sign: positive in front of the focus plane, negative behind it.

    The sign orders surfaces: a larger signed value is nearer the camera, for every
    pixel of one image (it is affine in ``1/D``). See :func:`coc_diameter_px`.
    """
    F = positive(f_number, "f_number")
    n_cols = positive(width_px, "width_px")
    f_real, f_ff, w_ss = resolve_lens(focal_length_mm=focal_length_mm,
                                      equivalent_focal_length_mm=equivalent_focal_length_mm,
                                      sensor_width_mm=sensor_width_mm)
    d_focus = positive(focus_depth_m, "focus_depth_m") * 1000.0  # mm
    if d_focus <= f_real:
        raise StereofxError(f"focus_depth_m must be beyond the focal length ({f_real / 1000:.4g} m), "
                            f"got {focus_depth_m!r}")
    w_ff = FULL_FRAME_WIDTH_MM
    sensor_term = w_ss * w_ss if thesis_form else w_ss
    k = n_cols * f_ff * f_ff * sensor_term / (w_ff * F * (d_focus * w_ff - f_ff * w_ss))
    z = np.asarray(depth, dtype=np.float64) * 1000.0
    with np.errstate(divide="ignore", invalid="ignore"):
        # (D_f − D)/D = D_f/D − 1; D = +inf gives −1 (the largest blur behind focus).
        ratio = np.where(np.isinf(z), -1.0, d_focus / np.where(z > 0, z, np.nan) - 1.0)
    return (k * ratio).astype(np.float32)


def coc_diameter_px(depth, *, f_number, focus_depth_m, width_px, focal_length_mm=None,
                    equivalent_focal_length_mm=None, sensor_width_mm=None,
                    thesis_form: bool = DEFAULTS["thesis_form"]) -> np.ndarray:
    """Circle-of-confusion diameter in pixels (5.20), thin lens, full-frame-equivalent focal length.

    ``φ̂ = | N_cols · f_FF² · w_SS · (D_focus − D) / (w_FF · F · D · (D_focus·w_FF − f_FF·w_SS)) |``
    with ``f_FF = f·w_FF / w_SS``, ``w_FF = 36 mm``. This is the thin-lens blur
    ``f²·|D_f − D| / (F·D·(D_f − f))`` on the sensor, converted to pixels.

    Parameters
    ----------
    depth : array or float
        z-depth in metres; ``+inf`` (sky) gives the limit for infinity; NaN stays NaN.
    f_number : float
        ``F``.
    focus_depth_m : float
        ``D_focus`` in metres, beyond the focal length.
    width_px : int
        ``N_cols``: image width in pixels.
    focal_length_mm, equivalent_focal_length_mm : float
        Give one: the lens' actual focal length ``f`` or its full-frame equivalent ``f_FF``.
    sensor_width_mm : float, default 36
        ``w_SS``.
    thesis_form : bool
        Use the thesis' printed ``w_SS²`` (SPEC §5 erratum) instead of the derived ``w_SS``.

    Returns
    -------
    float32 array of the shape of ``depth``, pixels ≥ 0.

    >>> float(coc_diameter_px(4.0, f_number=2.0, focus_depth_m=2.0, width_px=1000, focal_length_mm=50))
    8.903...
    """
    return np.abs(signed_coc_px(depth, f_number=f_number, focus_depth_m=focus_depth_m, width_px=width_px,
                                focal_length_mm=focal_length_mm, equivalent_focal_length_mm=equivalent_focal_length_mm,
                                sensor_width_mm=sensor_width_mm, thesis_form=thesis_form))


def focus_depth(depth, *, focus_depth_m=None, focus_point=None, alpha=None) -> float:
    """The focus distance ``D_focus`` in metres.

    In order of precedence: ``focus_depth_m`` as given; the median finite depth in the
    5×5 window around ``focus_point = (x, y)`` (pixels); the ``alpha``-weighted mean of
    the finite depths of the matted main object (the thesis' default); and, with none of
    these, the median finite depth of the central 20 % × 20 % of the frame (a documented
    stand-in for an autofocus point).
    """
    z = np.asarray(depth, dtype=np.float64)
    if focus_depth_m is not None:
        return positive(focus_depth_m, "focus_depth_m")
    h, w = z.shape[:2]
    if focus_point is not None:
        try:
            x, y = (float(v) for v in focus_point)
        except (TypeError, ValueError):
            raise StereofxError(f"focus_point must be (x, y), got {focus_point!r}") from None
        if not (0 <= x < w and 0 <= y < h):
            raise StereofxError(f"focus_point {x:g},{y:g} is outside the {w}×{h} image")
        xi, yi = int(x), int(y)
        win = z[max(0, yi - 2):yi + 3, max(0, xi - 2):xi + 3]
        win = win[np.isfinite(win) & (win > 0)]
        if win.size == 0:
            raise StereofxError(f"focus_point {x:g},{y:g} has no finite depth (sky or invalid); pick another point")
        return float(np.median(win))
    if alpha is not None:
        a = np.asarray(alpha, dtype=np.float64)
        ok = np.isfinite(z) & (z > 0) & (a > 0)
        if not ok.any() or a[ok].sum() <= 0:
            raise StereofxError("the main object's matte covers no pixel with finite depth; "
                                "give focus_depth_m or focus_point")
        return float((a[ok] * z[ok]).sum() / a[ok].sum())
    c = z[int(h * 0.4):max(int(h * 0.6), int(h * 0.4) + 1), int(w * 0.4):max(int(w * 0.6), int(w * 0.4) + 1)]
    c = c[np.isfinite(c) & (c > 0)]
    if c.size == 0:
        raise StereofxError("no finite depth in the image centre to focus on; give focus_depth_m or focus_point")
    return float(np.median(c))


def scale_relative_depth(depth, *, focus_distance_m, focus_point=None, alpha=None) -> tuple[np.ndarray, float]:
    """Relative depth → metres, so that the focused point sits at ``focus_distance_m`` (issue 17).

    Relative depth (an uncalibrated pair: baseline 1) fixes the depth *ratios* but not the
    magnification. The thin lens needs metres: the point :func:`focus_depth` picks
    (``focus_point``, else the matte, else the frame's centre) is put at
    ``focus_distance_m`` and every depth scaled by the same factor, so the CoC's
    ``(D_f − D)/D`` keeps its ratios and ``f²/(F·(D_f − f))`` gets the real focus distance.

    Returns ``(depth_m, factor)``.
    """
    d_f = positive(focus_distance_m, "focus_distance_m")
    rel = focus_depth(depth, focus_point=focus_point, alpha=alpha)
    factor = d_f / rel
    return (np.asarray(depth, dtype=np.float32) * np.float32(factor)).astype(np.float32), float(factor)


#: Percentile of ``|CoC|`` that :func:`f_number_for_max_blur` calls the largest (a few stray
#: depths from matching should not set the blur of the whole image).
MAX_BLUR_PERCENTILE = 99.5


def f_number_for_max_blur(depth, *, max_blur_px, focus_depth_m, width_px, focal_length_mm, sensor_width_mm,
                          thesis_form: bool = DEFAULTS["thesis_form"]) -> float:
    """The f-number whose largest circle of confusion over ``depth`` is ``max_blur_px`` pixels.

    A blur control in image terms, as BokehMe's blur parameter (Peng et al. 2022): the CoC
    is ``k/F · (D_f − D)/D`` (5.20), so for one focus and lens it scales as ``1/F`` and
    ``F = max|CoC(F = 1)| / max_blur_px``. "Largest" is the :data:`MAX_BLUR_PERCENTILE`-th
    percentile of ``|CoC|`` over the finite depths.
    """
    target = positive(max_blur_px, "max_blur_px")
    c1 = np.abs(signed_coc_px(depth, f_number=1.0, focus_depth_m=focus_depth_m, width_px=width_px,
                              focal_length_mm=focal_length_mm, sensor_width_mm=sensor_width_mm,
                              thesis_form=thesis_form))
    c1 = c1[np.isfinite(c1)]
    top = float(np.percentile(c1, MAX_BLUR_PERCENTILE)) if c1.size else 0.0
    if not top > 0:
        raise StereofxError("the whole image is at the focus distance: no f-number gives it a blur; "
                            "focus elsewhere (--focus-point)")
    return top / target
