"""Effect parameters: one frozen dataclass per (effect, model), owning units, defaults and bounds.

Every front end (the CLI, recipes, the editor, evaluation, the study's stimuli, synth's
reference defaults) builds one of these and hands it to :func:`reference.effects.render`.
Each bound is written here once, and each default once: a default the effect function shares
is read from the effect module's own table (``reference.fog.DEFAULTS``, ``reference.bokeh.DEFAULTS``,
``reference.star.DEFAULTS``, ``reference.star_physical.DEFAULTS``, ``PHYSICAL_DEFAULTS`` …), which the
function's signature reads too (``tests/test_effect_contract.py`` checks both sides by their source);
the command line reads its argparse defaults from :func:`default_of`.

Validation runs in ``__post_init__``: a bad value raises :class:`StereofxError` naming the
field (``BokehParams.f_number must be ≥ 0.5 …``), so no caller checks a value a second time.

>>> BokehParams().f_number
2.0
>>> BokehParams(f_number=0.3)
Traceback (most recent call last):
...
reference.errors.StereofxError: BokehParams.f_number must be ≥ 0.5 (the fastest a lens in air can be), got 0.3
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

from .errors import StereofxError
# the effect modules' own tables stay their defaults' one home; the params and the functions read them
from .bokeh import DEFAULTS as _BOKEH
from .fog.model import DEFAULTS as _FOG
from .fog.physical import LAMP_MULTIPLE as _LAMP_MULTIPLE
from .fog.physical import PHYSICAL_DEFAULTS as _PHYS
from .fog.physical import SOLVERS as _FOG_SOLVERS
from .highlights_energy import DEFAULT_METHOD as _RECOVERY
from .highlights_energy import METHODS as _RECOVERY_METHODS
from .star import DEFAULTS as _STAR
from .star_physical import DEFAULTS as _PSTAR

__all__ = ["FogParams", "PhysicalFogParams", "BokehParams", "StarParams", "PhysicalStarParams", "default_of",
           "params_from_dict", "params_to_dict", "F_NUMBER_MIN", "MAX_VARIATIONS", "BOKEH_HIGHLIGHTS",
           "COMMAND_BOKEH_HIGHLIGHTS", "DEFAULT_REFINE"]

#: no lens in air is faster than f/0.5; a smaller f-number would only grow the kernels without end
F_NUMBER_MIN = 0.5
#: rotated copies merged per star (6.8): beyond a few dozen they add nothing visible, only time
MAX_VARIATIONS = 64
#: how the bokeh restores clipped highlights before blurring (see :class:`BokehParams`)
BOKEH_HIGHLIGHTS = ("thesis", "energy", "auto", "none")
#: the bokeh *command's* recovery by default (issue 17: on an 8-bit photo never worse than none); the
#: library's BokehParams keeps the thesis' rule, so thesis reproductions and studies stay the thesis'
COMMAND_BOKEH_HIGHLIGHTS = "auto"
#: the refinement each effect command uses by default ("none" keeps the raw disparity); bokeh's
#: default depends on a matte being given (reference.cli.bokeh); the physical fog model's is the
#: refinement made for it (issue 23: on fresh dev scenes 3.6 dB ahead of segment-median on portraits,
#: 1.4 on night streets, 0.2–0.3 behind on landscapes; benchmarks/results/realism_fog_fast.md, sixth pass)
DEFAULT_REFINE = {"fog": "segment-median", "fog-physical": "fog-transmittance", "star": "joint-bilateral",
                  "bokeh": "matting-layered", "bokeh-without-matte": "joint-bilateral"}


def _fail(cls, name: str, expected: str, value) -> None:
    raise StereofxError(f"{cls.__name__}.{name} must be {expected}, got {value!r}")


def _number(p, name: str, *, low=None, high=None, low_open=False, allow_inf=False, allow_none=False):
    v = getattr(p, name)
    if v is None and allow_none:
        return
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _fail(type(p), name, "a number", v)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        _fail(type(p), name, "a finite number" if not allow_inf else "a number", v)
    if low is not None and (v < low or (low_open and v == low)):
        _fail(type(p), name, f"{'>' if low_open else '≥'} {low:g}", v)
    if high is not None and v > high:
        _fail(type(p), name, f"≤ {high:g}", v)
    object.__setattr__(p, name, float(v))


def _choice(p, name: str, choices) -> None:
    v = getattr(p, name)
    if v not in choices:
        _fail(type(p), name, f"one of {', '.join(map(str, choices))}", v)


def _auto_or_floats(p, name: str, n: int, *, nonnegative: bool) -> None:
    v = getattr(p, name)
    if isinstance(v, str) and v == "auto":  # (an array compared with a string has no truth value)
        return
    try:
        vals = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        _fail(type(p), name, f"'auto' or {n} numbers", v)
    if len(vals) != n or not all(math.isfinite(x) and (x >= 0 or not nonnegative) for x in vals):
        _fail(type(p), name, f"'auto' or {n} finite numbers" + (" ≥ 0" if nonnegative else ""), v)
    object.__setattr__(p, name, vals)


def _corners(p, name: str, n: int) -> None:
    """``None`` or two corners of ``n`` finite numbers (a box in metres), kept as nested tuples."""
    v = getattr(p, name)
    if v is None:
        return
    try:
        box = tuple(tuple(float(x) for x in corner) for corner in v)
    except (TypeError, ValueError):
        box = ()
    if len(box) != 2 or not all(len(c) == n and all(math.isfinite(x) for x in c) for c in box):
        _fail(type(p), name, f"two corners of {n} finite numbers (metres)", v)
    object.__setattr__(p, name, box)


@dataclass(frozen=True)
class FogParams:
    """The thesis' fog (4.6)–(4.11), :func:`reference.fog.fog`.

    ``density_per_m`` is the extinction ρ per metre with a calibration; without one the
    depth is relative and ρ is per median scene depth (the CLI's default there is
    :data:`reference.cli.fog.RELATIVE_DENSITY`). ``air`` is linear RGB; ``sigma_px`` the fog
    colour's blur (``None``: 2 % of the longer side); ``sky_distance_m`` the distance given
    to ``depth = inf``; ``arc`` / ``height_fog`` as :func:`reference.fog.fog` takes them.
    """

    density_per_m: float = _FOG["density_per_m"]
    air: tuple = tuple(_FOG["air"])
    omega: float = _FOG["omega"]
    sigma_px: float | None = None
    distance: str = _FOG["distance"]
    sky_distance_m: float = _FOG["sky_distance_m"]
    gamma_space: bool = _FOG["gamma_space"]
    arc: Any = None
    height_fog: Any = None
    occlusion_blur: bool = _FOG["occlusion_blur"]
    soft_edges: bool = _FOG["soft_edges"]

    def __post_init__(self):
        _number(self, "density_per_m", low=0.0)
        _number(self, "omega", low=0.0)
        _number(self, "sigma_px", low=0.0, low_open=True, allow_none=True)
        _number(self, "sky_distance_m", low=0.0, low_open=True, allow_inf=True)
        _choice(self, "distance", ("ray", "z"))
        try:
            air = tuple(float(v) for v in self.air)
        except (TypeError, ValueError):
            air = ()
        if len(air) != 3 or not all(math.isfinite(v) and v >= 0 for v in air):
            _fail(type(self), "air", "3 finite numbers ≥ 0 (linear RGB)", self.air)
        object.__setattr__(self, "air", air)


@dataclass(frozen=True)
class PhysicalFogParams:
    """The fog layer lit by the sun and the sky, :func:`reference.fog.physical.physical_fog` (issue 11).

    The layer's density is given as ``visibility_m`` (meteorological visibility at the
    ground: extinction ``3.912 / V`` per metre) — the one density name of this model. Heights
    in metres above the fog base, angles in degrees; ``sun`` is ``"auto"`` or ``(elevation,
    azimuth)``; ``sun_irradiance`` / ``sky_radiance`` ``"auto"`` or linear RGB. Needs metric
    depth (a camera). The scene's extent and lamps, in the model's frame (x right, y forward
    from the camera, z up from the fog base, metres): ``medium_box_m`` ``((x0, y0, z0), (x1,
    y1, z1))`` the fog box, ``ground_extent_m`` ``((x0, y0), (x1, y1))``, ``lights`` point lamps
    ``{"position_m", "intensity"[, "radius_m"]}``; ``solver``, ``scattering_orders`` (``None``:
    all) and ``lamp_multiple`` as :func:`reference.fog.physical.physical_fog` takes them.
    ``depth_precision_px``: the depth's disparity precision when it was estimated from the pair
    (:data:`reference.stereo.SUBPIXEL_PRECISION_PX`), ``None`` for an exact depth
    (:mod:`reference.fog.physical.normals`).
    """

    visibility_m: float = _PHYS["visibility_m"]
    layer_top_m: float = _PHYS["layer_top_m"]
    height_falloff_per_m: float = _PHYS["height_falloff_per_m"]
    camera_height_m: float = _PHYS["camera_height_m"]
    pitch_deg: float = _PHYS["pitch_deg"]
    roll_deg: float = _PHYS["roll_deg"]
    albedo: float = _PHYS["albedo"]
    sun: Any = _PHYS["sun"]
    sun_irradiance: Any = _PHYS["sun_irradiance"]
    sky_radiance: Any = _PHYS["sky_radiance"]
    glow: bool = _PHYS["glow"]
    multiple_scattering: bool = _PHYS["multiple_scattering"]
    solver: str = _PHYS["solver"]
    scattering_orders: int | None = None
    lamp_multiple: str = _PHYS["lamp_multiple"]
    medium_box_m: Any = None
    ground_extent_m: Any = None
    lights: Any = None
    #: the disparity precision (px) of a depth estimated from a stereo pair (the command that matched
    #: it sets it): normals then an expectation over their uncertainty; None: exact depth
    depth_precision_px: float | None = None

    def __post_init__(self):
        _number(self, "depth_precision_px", low=0, low_open=True, allow_none=True)
        _choice(self, "solver", _FOG_SOLVERS)
        _choice(self, "lamp_multiple", _LAMP_MULTIPLE)
        n = self.scattering_orders
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            _fail(type(self), "scattering_orders", "None (all) or an integer ≥ 1", n)
        _corners(self, "medium_box_m", 3)
        _corners(self, "ground_extent_m", 2)
        if self.lights is not None:
            try:
                lamps = tuple(dict(L) for L in self.lights)
                ok = all(len(tuple(float(v) for v in L["position_m"])) == 3
                         and len(tuple(float(v) for v in L["intensity"])) == 3 for L in lamps)
            except (TypeError, ValueError, KeyError):
                ok = False
            if not ok:
                _fail(type(self), "lights", "point lamps {'position_m': (x, y, z), 'intensity': (r, g, b)}",
                      self.lights)
            object.__setattr__(self, "lights", lamps)
        _number(self, "visibility_m", low=0.0, low_open=True)
        _number(self, "layer_top_m", low=0.0, low_open=True)
        _number(self, "height_falloff_per_m", low=0.0)
        _number(self, "camera_height_m", low=0.0)
        _number(self, "pitch_deg", low=-90.0, high=90.0)
        _number(self, "roll_deg", low=-180.0, high=180.0)
        _number(self, "albedo", low=0.0, high=1.0)
        if not (isinstance(self.sun, str) and self.sun == "auto"):
            _auto_or_floats(self, "sun", 2, nonnegative=False)
            el, az = self.sun
            if not 0 < el <= 90:
                _fail(type(self), "sun", "an elevation in (0, 90] degrees above the horizon", el)
            if not -360 <= az <= 360:
                _fail(type(self), "sun", "an azimuth in [-360, 360] degrees", az)
        _auto_or_floats(self, "sun_irradiance", 3, nonnegative=True)
        _auto_or_floats(self, "sky_radiance", 3, nonnegative=True)


@dataclass(frozen=True)
class BokehParams:
    """Depth-aware bokeh, thesis §5.4 (:func:`reference.bokeh.render_bokeh`; layered: partial occlusion).

    ``f_number`` is the blur-strength control (5.20), ≥ :data:`F_NUMBER_MIN`; ``max_blur_px``
    instead gives the blur in image terms (the largest circle of confusion, px) and the
    f-number that yields it is derived from the depth and the lens (any value > 0). Focus:
    ``focus_depth_m`` (metres), ``focus_point`` (pixel ``(x, y)``) or, with neither, the
    matte's mean depth. ``highlights``: how clipped highlights get their light back first —
    ``"thesis"`` (5.32, ``highlight_strength`` is ``C_intensity``), ``"energy"`` / ``"auto"``
    (:mod:`reference.highlights_energy`), ``"none"``. Lens in millimetres (``None``: from
    the camera, see :func:`reference.bokeh.lens_from_camera`).
    """

    f_number: float = 2.0
    max_blur_px: float | None = None
    focus_depth_m: float | None = None
    focus_point: tuple | None = None
    aperture: Any = _BOKEH["aperture"]
    swirl: float = _BOKEH["swirl"]
    cat_eye: Mapping | None = None
    # a choice of BOKEH_HIGHLIGHTS, the params' own: render_bokeh's bool only switches its scatter's
    # thesis restoration (its default True is this "thesis")
    highlights: str = "thesis"
    highlight_strength: float = _BOKEH["highlight_strength"]
    occlusion: str = _BOKEH["occlusion"]
    hidden: bool = _BOKEH["hidden"]
    gamma_space: bool = _BOKEH["gamma_space"]
    thesis_form: bool = _BOKEH["thesis_form"]
    soft_edges: bool = _BOKEH["soft_edges"]
    focal_length_mm: float | None = None
    equivalent_focal_length_mm: float | None = None
    sensor_width_mm: float | None = None

    def __post_init__(self):
        f = self.f_number
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not math.isfinite(f) or f < F_NUMBER_MIN:
            _fail(type(self), "f_number", f"≥ {F_NUMBER_MIN:g} (the fastest a lens in air can be)", f)
        object.__setattr__(self, "f_number", float(f))
        _number(self, "max_blur_px", low=0.0, low_open=True, allow_none=True)
        _number(self, "focus_depth_m", low=0.0, low_open=True, allow_none=True)
        _number(self, "swirl", low=0.0)
        _number(self, "highlight_strength", low=0.0)
        for name in ("focal_length_mm", "equivalent_focal_length_mm", "sensor_width_mm"):
            _number(self, name, low=0.0, low_open=True, allow_none=True)
        _choice(self, "highlights", BOKEH_HIGHLIGHTS)
        _choice(self, "occlusion", ("saturate", "thesis"))
        if self.focus_point is not None:
            try:
                fp = tuple(float(v) for v in self.focus_point)
            except (TypeError, ValueError):
                fp = ()
            if len(fp) != 2 or not all(math.isfinite(v) for v in fp):
                _fail(type(self), "focus_point", "a pixel (x, y)", self.focus_point)
            object.__setattr__(self, "focus_point", fp)
        if self.cat_eye and self.swirl:
            raise StereofxError("BokehParams: give swirl or cat_eye, not both")


@dataclass(frozen=True)
class StarParams:
    """The thesis' diffraction stars (6.6)–(6.8), :func:`reference.star.star`.

    ``texture`` as :func:`reference.star.get_texture` reads it; ``strength`` is
    ``C_intensity`` of (5.32) (size ∝ √strength); ``variations`` rotated copies per star
    (seeded by the render's ``rng``); ``tone`` the output mapping (``"none"`` keeps HDR);
    ``fallback`` the depth of highlights without disparity; ``luminance`` the sizing rule.
    """

    texture: Any = _STAR["texture"]
    strength: float = _STAR["strength"]
    variations: int = _STAR["variations"]
    tone: str = _STAR["tone"]
    fallback: str = _STAR["fallback"]
    gamma_space: bool = _STAR["gamma_space"]
    luminance: str = _STAR["luminance"]
    c_star: float = _STAR["c_star"]
    max_rotation_deg: float = _STAR["max_rotation_deg"]

    def __post_init__(self):
        _number(self, "strength", low=0.0)
        _number(self, "c_star", low=0.0, low_open=True)
        _number(self, "max_rotation_deg", low=0.0, high=180.0)
        v = self.variations
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_VARIATIONS:
            _fail(type(self), "variations", f"an integer in [0, {MAX_VARIATIONS}]", v)
        _choice(self, "tone", ("clip", "reinhard", "none"))
        _choice(self, "fallback", ("median", "far", "none"))
        _choice(self, "luminance", ("depth", "thesis", "energy"))


@dataclass(frozen=True)
class PhysicalStarParams:
    """Physical diffraction stars, :func:`reference.star_physical.physical_star` (issue 11).

    An ``blades``-blade aperture at ``f_number``, rotated ``rotation_deg``; the sensor's
    ``pixel_pitch_um`` (``None``: the camera's sensor width / image width); ``psf_size`` the
    pattern's window edge in px (``None``: ``max(15, width/8)``); ``recovery`` the
    lamps' energy model (:func:`reference.highlights_energy.recover_energy`'s ``method``:
    ``"auto"`` is ``"layers"`` with depth, else ``"footprint"``). The result is linear HDR
    (``tone="none"``) unless ``tone`` says otherwise.
    """

    f_number: float = _PSTAR["f_number"]
    blades: int = _PSTAR["blades"]
    rotation_deg: float = _PSTAR["rotation_deg"]
    pixel_pitch_um: float | None = None
    psf_size: int | None = None
    recovery: str = _RECOVERY
    tone: str = _PSTAR["tone"]

    def __post_init__(self):
        _number(self, "f_number", low=0.0, low_open=True)
        _number(self, "rotation_deg")
        _number(self, "pixel_pitch_um", low=0.0, low_open=True, allow_none=True)
        b = self.blades
        if isinstance(b, bool) or not isinstance(b, int) or b < 3:
            _fail(type(self), "blades", "an integer ≥ 3", b)
        s = self.psf_size
        if s is not None and (isinstance(s, bool) or not isinstance(s, int) or s < 3):
            _fail(type(self), "psf_size", "an integer ≥ 3 px", s)
        _choice(self, "recovery", _RECOVERY_METHODS)
        _choice(self, "tone", ("clip", "reinhard", "none"))


def default_of(cls, name: str):
    """The default of field ``name`` of params class ``cls`` (what a CLI option defaults to)."""
    f = cls.__dataclass_fields__[name]
    if f.default is dataclasses.MISSING:
        raise StereofxError(f"{cls.__name__}.{name} has no default")
    return f.default


def params_from_dict(cls, values: Mapping) -> tuple[Any, list[str]]:
    """``(cls(**known), unknown_keys)``: a params object from a plain mapping (a recipe section,
    a synthetic scene's ``meta.json`` reference, :func:`params_to_dict`'s output), and the keys
    ``cls`` has no field for. ``None`` for a field whose default is not ``None`` (JSON has no
    infinity) takes the default."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    known = {k: v for k, v in values.items() if k in fields
             and not (v is None and fields[k].default is not None)}
    return cls(**known), sorted(k for k in values if k not in fields)


def _plain(value, name: str):
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (tuple, list)):
        return [_plain(v, name) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v, name) for k, v in value.items()}
    if hasattr(value, "to_dict"):  # BezierArc, HeightFog
        return _plain(value.to_dict(), name)
    raise StereofxError(f"{name} holds a {type(value).__name__}, which has no plain-data form")


def params_to_dict(params) -> dict:
    """The params as plain JSON values — tuples become lists, an infinite distance ``None``,
    objects with ``to_dict`` (a BezierArc, a HeightFog) their dict — so a recipe or a
    ``meta.json`` can store them; :func:`params_from_dict` reads them back. An array (a star
    texture image) has no plain form and is refused: store its name or path instead.

    >>> params_to_dict(FogParams(density_per_m=0.2))["sky_distance_m"] is None
    True
    >>> params_from_dict(FogParams, params_to_dict(FogParams(density_per_m=0.2)))[0] == FogParams(density_per_m=0.2)
    True
    """
    cls = type(params)
    return {f.name: _plain(getattr(params, f.name), f"{cls.__name__}.{f.name}") for f in dataclasses.fields(cls)}
