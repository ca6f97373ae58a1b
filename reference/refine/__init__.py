"""Refinement strategies: raw disparity with missing values + base image → dense disparity.

Every strategy has one signature, ``f(disparity, image, **options)`` → float32 ``(M, N)``
without NaN (SPEC §2, DESIGN convention 4). :data:`REFINERS` maps names to them and
:func:`refine` dispatches by name, listing the valid names when given a wrong one.

Extras shared by the family are keyword options: ``scribbles=`` (uint8 ``(M, N)``:
255 foreground, 0 background, 128 unmarked), ``alpha=`` (matte in ``[0, 1]``),
``disparity_right=`` and ``confidence=``. A strategy that has no use for one of these
ignores it (so an evaluation can pass the same extras to every method); any other
unknown option is an error that names the valid ones.
"""

from __future__ import annotations

import inspect

from ..errors import StereofxError

__all__ = ["REFINERS", "refine", "EXTRAS", "segment", "segment_preview"]

#: Options every strategy accepts (and ignores when it has no use for them).
EXTRAS = ("scribbles", "alpha", "disparity_right", "confidence")

# name -> (module, function); modules are imported when the strategy is first used.
_TABLE: dict[str, tuple[str, str]] = {
    "gaussian": ("gaussian", "refine_gaussian"),
    "joint-bilateral": ("joint_bilateral", "refine_joint_bilateral"),
    "segment-median": ("segment_median", "refine_segment_median"),
    "matting-layered": ("matting_layered", "refine_matting_layered"),
    "weighted-median": ("weighted_median", "refine_weighted_median"),
    "wls": ("wls", "refine_wls"),
    "guided": ("guided", "refine_guided"),
    "bilateral-solver": ("bilateral_solver", "refine_bilateral_solver"),
    "scanline": ("scanline", "refine_scanline"),
}


def _implementation(name: str):
    import importlib

    module, func = _TABLE[name]
    return getattr(importlib.import_module(f"{__name__}.{module}"), func)


def _options_of(func) -> tuple[set[str], bool]:
    params = inspect.signature(func).parameters
    names = {p.name for p in params.values()
             if p.kind in (inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)}
    names -= {"disparity", "image"}
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    return names, takes_any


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
    accepted, takes_any = _options_of(func)
    kwargs = {}
    for key, value in options.items():
        if key in accepted or takes_any:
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


def segment(image, **options):
    """Mean-shift L*a*b* histogram segmentation; see :func:`reference.refine.segmentation.segment`."""
    from .segmentation import segment as _segment

    return _segment(image, **options)


def segment_preview(image, labels):
    """Segments coloured by their mean colour; see :func:`reference.refine.segmentation.segment_preview`."""
    from .segmentation import segment_preview as _preview

    return _preview(image, labels)


def register(name: str, module: str, function: str) -> None:  # used while the package grows
    _TABLE[name] = (module, function)
    REFINERS[name] = _entry(name)


