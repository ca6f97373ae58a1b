"""Refinement strategies: raw disparity with missing values + base image → dense disparity.

Every strategy has one signature, ``f(disparity, image, **options)`` → float32 ``(M, N)``
without NaN (SPEC §2, DESIGN convention 4). :data:`REFINERS` maps names to them and
:func:`refine` dispatches by name, listing the valid names when given a wrong one.

Extras shared by the family are keyword options: ``scribbles=`` (uint8 ``(M, N)``:
255 foreground, 0 background, 128 unmarked), ``alpha=`` (matte in ``[0, 1]``),
``disparity_right=`` and ``confidence=``. A strategy that has no use for one of these
ignores it (so an evaluation can pass the same extras to every method); any other
unknown option is an error that names the valid ones. Each entry of the table lists the
options its strategy takes (``tests/test_effect_contract.py`` checks the lists against the
functions), so dispatching needs no signature inspection.
"""

from __future__ import annotations

from ..errors import StereofxError

__all__ = ["REFINERS", "refine", "refine_name", "EXTRAS", "options_of", "segment", "segment_preview"]

#: Options every strategy accepts (and ignores when it has no use for them).
EXTRAS = ("scribbles", "alpha", "disparity_right", "confidence")

# name -> (module, function, the options it takes); modules are imported when first used.
_TABLE: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "gaussian": ("gaussian", "refine_gaussian", ("sigma",)),
    "joint-bilateral": ("joint_bilateral", "refine_joint_bilateral",
                        ("radius", "sigma_spatial", "sigma_color", "iterations", "stride", "confidence")),
    "segment-median": ("segment_median", "refine_segment_median",
                       ("k", "sky", "sky_threshold", "sky_encoded", "left_band", "relax", "outlier", "bin_size",
                        "bandwidth", "segments", "confidence")),
    "matting-layered": ("matting_layered", "refine_matting_layered",
                        ("scribbles", "alpha", "iterations", "radius", "sigma_spatial", "sigma_color",
                         "fringe_factor", "n_sigma", "left_band", "relax", "outlier", "stride", "alpha_tolerance",
                         "matting_options", "info")),
    "weighted-median": ("weighted_median", "refine_weighted_median", ("radius", "sigma", "max_passes")),
    "wls": ("wls", "refine_wls", ("lam", "exponent", "eps", "disparity_right", "confidence", "lr_threshold")),
    "guided": ("guided", "refine_guided", ("radius", "eps")),
    "bilateral-solver": ("bilateral_solver", "refine_bilateral_solver",
                         ("lam", "sigma_spatial", "sigma_luma", "sigma_chroma", "cg_iterations", "confidence")),
    "scanline": ("scanline", "refine_scanline", ()),
    "fog-transmittance": ("fog_transmittance", "refine_fog_transmittance",
                          ("extinction_px", "doffs_px", "radius", "sigma_color", "sky_min_fraction", "presmooth",
                           "right", "work_pixels", "confidence")),
}


def _implementation(name: str):
    import importlib

    module, func, _ = _TABLE[name]
    return getattr(importlib.import_module(f"{__name__}.{module}"), func)


def options_of(name: str) -> tuple[str, ...]:
    """The options strategy ``name`` takes (besides the disparity and the image)."""
    if name not in _TABLE:
        raise StereofxError(f"unknown refine method {name!r}; choose from {', '.join(sorted(_TABLE))}")
    return _TABLE[name][2]


def _call(name: str, disparity, image, options: dict):
    import numpy as np

    d = np.asarray(disparity)
    if d.dtype.kind in "fiu" and d.size and not np.isfinite(d).any():
        # nothing to propagate: a strategy would return zeros or NaN, never a disparity
        raise StereofxError(f"the disparity has no valid (finite) value; refine method {name!r} needs some to "
                            "fill the rest from")
    if d.ndim == 3 and d.shape[2] != 1:
        raise StereofxError(f"a disparity has one channel, got shape {d.shape} (an image passed as the disparity?)")
    func = _implementation(name)
    accepted = set(options_of(name))
    kwargs = {}
    for key, value in options.items():
        if key in accepted:
            kwargs[key] = value
        elif key in EXTRAS:
            continue  # a shared extra this strategy has no use for
        else:
            valid = ", ".join(sorted(accepted | set(EXTRAS))) or "none"
            raise StereofxError(f"refine method {name!r} has no option {key!r}; valid options: {valid}")
    return func(disparity, image, **kwargs)


def _entry(name: str):
    def run(disparity, image=None, **options):
        return _call(name, disparity, image, options)

    run.__name__ = f"refine_{name.replace('-', '_')}"
    run.__qualname__ = run.__name__
    run.__doc__ = f"Refinement strategy {name!r}; see ``reference.refine.{_TABLE[name][0]}``."
    return run


class _Registry(dict):
    """name → strategy with the signature ``f(disparity, image, **options)``."""


REFINERS: dict = _Registry({name: _entry(name) for name in _TABLE})


def refine(disparity, image=None, *, method: str, **options):
    """Refine ``disparity`` with the strategy named ``method``.

    Parameters
    ----------
    disparity : array_like, shape (M, N)
        Raw disparity in pixels, NaN where missing.
    image : array_like, shape (M, N, 3), optional
        Base (left) image, linear RGB ≥ 0; needed by every guided strategy.
    method : str
        One of :data:`REFINERS` (``sorted(REFINERS)`` lists them).
    **options
        Strategy options and the shared extras (see the module docstring).

    Returns
    -------
    ndarray, float32, shape (M, N)
        Dense disparity (no NaN).

    Raises
    ------
    StereofxError
        Unknown method (the message lists the valid names), unknown option, bad input.

    Examples
    --------
    >>> import numpy as np
    >>> d = np.array([[2, np.nan, np.nan, 7]], np.float32)
    >>> refine(d, None, method="scanline")
    array([[2., 2., 2., 7.]], dtype=float32)
    """
    if not isinstance(method, str) or method not in REFINERS:
        raise StereofxError(f"unknown refine method {method!r}; choose from {', '.join(sorted(REFINERS))}")
    return REFINERS[method](disparity, image, **options)


def refine_name(name, *, option: str = "--refine") -> str | None:
    """The one check of a refinement's name, for every front end: ``None`` for no refinement
    (``None``, ``""`` or ``"none"``, how the CLI, recipes and the editor spell it), else a
    name of :data:`REFINERS`; anything else is a :class:`StereofxError` naming ``option``.

    >>> refine_name("none") is None, refine_name("scanline")
    (True, 'scanline')
    """
    if name is None or name == "" or name == "none":
        return None
    if not isinstance(name, str) or name not in REFINERS:
        raise StereofxError(f"unknown {option} {name!r}; choose from none, {', '.join(sorted(REFINERS))}")
    return name


def segment(image, **options):
    """Mean-shift L*a*b* histogram segmentation; see :func:`reference.refine.segmentation.segment`."""
    from .segmentation import segment as _segment

    return _segment(image, **options)


def segment_preview(image, labels):
    """Segments coloured by their mean colour; see :func:`reference.refine.segmentation.segment_preview`."""
    from .segmentation import segment_preview as _preview

    return _preview(image, labels)


def register(name: str, module: str, function: str, options: tuple[str, ...] = ()) -> None:
    """Add a strategy ``reference.refine.<module>.<function>`` taking ``options``."""
    _TABLE[name] = (module, function, tuple(options))
    REFINERS[name] = _entry(name)


