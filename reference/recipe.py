"""Edit recipes: every parameter, mask and stroke of an edit, as JSON, replayable to the same pixels.

The interactive editor (``stereofx edit``, :mod:`editor`) exports a recipe next to
its result; ``stereofx fog LEFT RIGHT --recipe edit.json -o out.png`` replays it
(:mod:`reference.cli.recipe`). Both go
through the same functions here (:func:`load_depth`, :func:`render_fog`, …), so the same
recipe on the same pair gives the same pixels. This module never imports a web framework.

Format (``"stereofx_recipe": 1``; unknown keys are errors, so typos do not pass silently)::

    {
      "stereofx_recipe": 1,
      "effect": "fog" | "bokeh" | "star",          # what the editor exported
      "size": [width, height],                     # of LEFT; checked on replay
      "depth": {"disparity": PATH | null, "calib": PATH | null, "uncalibrated": false,
                "matcher": "default", "max_disparity": null, "refine": NAME | null},
      "fog":   {"density_per_m", "air": [r, g, b], "omega", "sigma_px": null | px,
                "distance": "ray" | "z", "sky_distance_m": null (= infinite) | m,
                "gamma_space", "arc": null | BezierArc.to_dict(), "height_fog": null | {HeightFog fields},
                "texture": null | PATH, "strokes": [Stroke.to_dict(), ...],
                "model": "thesis" | "physical", "visibility_m", "layer_top_m", "sun": null | [elev, azim],
                "exposure": "auto" | "keep"},      # the physical model's (issue 23)
      "bokeh": {"f_number", "aperture", "swirl", "focus_point": null | [x, y],
                "scribbles": [{"points": [[x, y], ...], "radius_px", "label": "fg" | "bg"}, ...]},
      "star":  {"texture", "strength", "variations", "seed", "disabled": [highlight index, ...]},
      "density_curve": {...}                       # informational (written by the editor)
    }

All coordinates and radii are in pixels of the full-resolution LEFT image; relative paths
are relative to the recipe's folder. Strokes paint the fog mask ``M`` with the depth-aware
brush (:func:`reference.fog.paint_mask`); bokeh scribbles are rasterised
(:func:`scribble_image`) and matted (:func:`reference.refine.matting.closed_form_matte`).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np

from .errors import StereofxError
from .params import DEFAULT_REFINE, BokehParams, FogParams, PhysicalFogParams, StarParams, default_of

__all__ = ["RECIPE_VERSION", "default_recipe", "validate_recipe", "read_recipe", "write_recipe", "depth_options",
           "load_depth", "fog_mask", "load_texture", "render_fog", "fog_camera", "scribble_image", "matte_from_scribbles",
           "render_bokeh_recipe", "render_star_recipe", "density_curve", "thesis_fog_params"]

RECIPE_VERSION = 1

# the sections' defaults are the effects' params defaults (reference.params), as plain JSON values
_DEPTH = {"disparity": None, "calib": None, "uncalibrated": False, "matcher": "default", "max_disparity": None,
          "refine": DEFAULT_REFINE["fog"]}
_FOG = {"density_per_m": default_of(FogParams, "density_per_m"), "air": list(default_of(FogParams, "air")),
        "omega": default_of(FogParams, "omega"), "sigma_px": None, "distance": default_of(FogParams, "distance"),
        "sky_distance_m": None, "gamma_space": False, "arc": None, "height_fog": None, "texture": None, "strokes": [],
        # issue 23: the physical model (reference.fog.physical_fog) and its photographer's parameters
        "model": "thesis", "visibility_m": default_of(PhysicalFogParams, "visibility_m"),
        "layer_top_m": default_of(PhysicalFogParams, "layer_top_m"), "sun": None,
        # "auto": re-exposed as a camera's metering would (reference.color.reexposed); "keep": the physical brightness
        "exposure": "auto"}
_BOKEH = {"f_number": default_of(BokehParams, "f_number"), "aperture": default_of(BokehParams, "aperture"),
          "swirl": default_of(BokehParams, "swirl"), "focus_point": None, "scribbles": []}
_STAR = {"texture": default_of(StarParams, "texture"), "strength": default_of(StarParams, "strength"),
         "variations": default_of(StarParams, "variations"), "seed": 0, "disabled": []}
_SECTIONS = {"depth": _DEPTH, "fog": _FOG, "bokeh": _BOKEH, "star": _STAR}
_TOP = {"stereofx_recipe", "effect", "size", "density_curve", *_SECTIONS}
EFFECTS = ("fog", "bokeh", "star")


def default_recipe() -> dict:
    """A recipe with every default filled in (a fresh copy)."""
    out = {"stereofx_recipe": RECIPE_VERSION, "effect": "fog", "size": None}
    out.update({k: copy.deepcopy(v) for k, v in _SECTIONS.items()})
    return out


def _num(section, key, value, *, low=None, high=None, allow_none=False, integer=False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise StereofxError(f"recipe {section}.{key} must be a finite number, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        rng = f"[{low if low is not None else '-inf'}, {high if high is not None else 'inf'}]"
        raise StereofxError(f"recipe {section}.{key} must be in {rng}, got {value!r}")
    if integer:
        if int(value) != value:
            raise StereofxError(f"recipe {section}.{key} must be an integer, got {value!r}")
        return int(value)
    return float(value)


def _str(section, key, value, *, allow_none=False, choices=None):
    if value is None and allow_none:
        return None
    if not isinstance(value, str) or not value or len(value) > 4096:
        raise StereofxError(f"recipe {section}.{key} must be a non-empty string, got {value!r}")
    if choices and value not in choices:
        raise StereofxError(f"recipe {section}.{key} must be one of {', '.join(choices)}, got {value!r}")
    return value


def _bool(section, key, value):
    if not isinstance(value, bool):
        raise StereofxError(f"recipe {section}.{key} must be true or false, got {value!r}")
    return value


def _point(section, key, value):
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise StereofxError(f"recipe {section}.{key} must be [x, y], got {value!r}")
    return [_num(section, key, v) for v in value]


def validate_recipe(recipe) -> dict:
    """Check a recipe and return a normalised copy with every default filled in.

    Raises :class:`StereofxError` naming the offending key, what was expected and what
    was found. Sections may be partial (missing keys take their defaults).
    """
    from .fog import BezierArc, HeightFog, Stroke

    if not isinstance(recipe, dict):
        raise StereofxError(f"a recipe must be a JSON object, got {type(recipe).__name__}")
    if recipe.get("stereofx_recipe") != RECIPE_VERSION:
        raise StereofxError(f"not a stereofx recipe version {RECIPE_VERSION} "
                            f"('stereofx_recipe' is {recipe.get('stereofx_recipe')!r})")
    unknown = set(recipe) - _TOP
    if unknown:
        raise StereofxError(f"recipe has unknown key(s) {sorted(unknown)}; valid: {sorted(_TOP)}")
    out = default_recipe()
    out["effect"] = _str("recipe", "effect", recipe.get("effect", "fog"), choices=EFFECTS)
    size = recipe.get("size")
    if size is not None:
        if not (isinstance(size, list) and len(size) == 2):
            raise StereofxError(f"recipe size must be [width, height], got {size!r}")
        out["size"] = [_num("recipe", "size", v, low=1, integer=True) for v in size]
    if "density_curve" in recipe:
        out["density_curve"] = recipe["density_curve"]
    for name, defaults in _SECTIONS.items():
        sec = recipe.get(name, {})
        if not isinstance(sec, dict):
            raise StereofxError(f"recipe {name} must be an object, got {type(sec).__name__}")
        bad = set(sec) - set(defaults)
        if bad:
            raise StereofxError(f"recipe {name} has unknown key(s) {sorted(bad)}; valid: {sorted(defaults)}")
        out[name].update(copy.deepcopy(sec))
    d = out["depth"]
    for k in ("disparity", "calib", "refine"):
        d[k] = _str("depth", k, d[k], allow_none=True)
    d["matcher"] = _str("depth", "matcher", d["matcher"])
    d["uncalibrated"] = _bool("depth", "uncalibrated", d["uncalibrated"])
    d["max_disparity"] = _num("depth", "max_disparity", d["max_disparity"], low=1, allow_none=True, integer=True)
    f = out["fog"]
    f["density_per_m"] = _num("fog", "density_per_m", f["density_per_m"])
    if not (isinstance(f["air"], list) and len(f["air"]) == 3):
        raise StereofxError(f"recipe fog.air must be [r, g, b], got {f['air']!r}")
    f["air"] = [_num("fog", "air", v) for v in f["air"]]
    f["omega"] = _num("fog", "omega", f["omega"])
    f["sigma_px"] = _num("fog", "sigma_px", f["sigma_px"], allow_none=True)
    f["distance"] = _str("fog", "distance", f["distance"])
    f["sky_distance_m"] = _num("fog", "sky_distance_m", f["sky_distance_m"], allow_none=True)
    f["gamma_space"] = _bool("fog", "gamma_space", f["gamma_space"])
    if f["arc"] is not None:
        f["arc"] = BezierArc.from_dict(f["arc"]).to_dict()  # validates
    if f["height_fog"] is not None:
        if not isinstance(f["height_fog"], dict):
            raise StereofxError(f"recipe fog.height_fog must be an object or null, got {f['height_fog']!r}")
        HeightFog.from_dict(f["height_fog"])
    f["texture"] = _str("fog", "texture", f["texture"], allow_none=True)
    f["model"] = _str("fog", "model", f["model"], choices=("thesis", "physical"))
    f["exposure"] = _str("fog", "exposure", f["exposure"], choices=("auto", "keep"))
    f["visibility_m"] = _num("fog", "visibility_m", f["visibility_m"])
    f["layer_top_m"] = _num("fog", "layer_top_m", f["layer_top_m"])
    if f["sun"] is not None:  # None: estimated from the photo ("auto"); else [elevation°, azimuth°]
        if not (isinstance(f["sun"], list) and len(f["sun"]) == 2):
            raise StereofxError(f"recipe fog.sun must be null or [elevation_deg, azimuth_deg], got {f['sun']!r}")
        f["sun"] = [_num("fog", "sun", v) for v in f["sun"]]
    if not isinstance(f["strokes"], list):
        raise StereofxError("recipe fog.strokes must be a list")
    f["strokes"] = [Stroke.from_dict(s).to_dict() for s in f["strokes"]]
    b = out["bokeh"]
    b["f_number"] = _num("bokeh", "f_number", b["f_number"])
    b["aperture"] = _str("bokeh", "aperture", b["aperture"])
    b["swirl"] = _num("bokeh", "swirl", b["swirl"])
    b["focus_point"] = None if b["focus_point"] is None else _point("bokeh", "focus_point", b["focus_point"])
    if not isinstance(b["scribbles"], list):
        raise StereofxError("recipe bokeh.scribbles must be a list")
    clean = []
    for i, s in enumerate(b["scribbles"]):
        if not isinstance(s, dict) or set(s) != {"points", "radius_px", "label"}:
            raise StereofxError(f"recipe bokeh.scribbles[{i}] must have exactly points, radius_px, label")
        pts = s["points"]
        if not isinstance(pts, list) or not pts or len(pts) > 100000:
            raise StereofxError(f"recipe bokeh.scribbles[{i}].points must be a non-empty list of [x, y]")
        clean.append({"points": [_point("bokeh", f"scribbles[{i}].points", p) for p in pts],
                      "radius_px": _num("bokeh", f"scribbles[{i}].radius_px", s["radius_px"], low=0.5, high=10000),
                      "label": _str("bokeh", f"scribbles[{i}].label", s["label"], choices=("fg", "bg"))})
    b["scribbles"] = clean
    s = out["star"]
    s["texture"] = _str("star", "texture", s["texture"])
    s["strength"] = _num("star", "strength", s["strength"])
    s["variations"] = _num("star", "variations", s["variations"], integer=True)
    s["seed"] = _num("star", "seed", s["seed"], low=0, integer=True)
    if not isinstance(s["disabled"], list):
        raise StereofxError("recipe star.disabled must be a list of highlight indices")
    s["disabled"] = sorted({_num("star", "disabled", v, low=0, integer=True) for v in s["disabled"]})
    # every bound of an effect parameter is its params class' (reference.params), checked there once
    _check_params("fog", lambda: thesis_fog_params(f))
    _check_params("fog", lambda: PhysicalFogParams(visibility_m=f["visibility_m"], layer_top_m=f["layer_top_m"],
                                                   sun="auto" if f["sun"] is None else tuple(f["sun"])))
    focus = None if b["focus_point"] is None else tuple(b["focus_point"])
    _check_params("bokeh", lambda: BokehParams(f_number=b["f_number"], aperture=b["aperture"], swirl=b["swirl"],
                                               focus_point=focus))
    _check_params("star", lambda: StarParams(texture=s["texture"], strength=s["strength"], variations=s["variations"]))
    return out


def _check_params(section: str, build) -> None:
    """Build a section's params; their one-line error, named as the recipe names the key."""
    try:
        build()
    except StereofxError as exc:
        import re

        raise StereofxError(re.sub(r"^\w+Params\.", f"recipe {section}.", str(exc))) from None


def read_recipe(path) -> tuple[dict, Path]:
    """Read and validate a recipe; returns ``(recipe, folder)`` (relative paths resolve there)."""
    from . import io

    p = Path(path)
    if not p.is_file():
        raise StereofxError(f"recipe {p} does not exist")
    return validate_recipe(io.read_json(p)), p.resolve().parent


def write_recipe(path, recipe: dict) -> Path:
    """Validate and write a recipe (atomically)."""
    from . import io

    rec = validate_recipe(recipe)
    return io.write_json(path, rec)


def _resolve(path, base: Path | None):
    if path is None:
        return None
    p = Path(path)
    return p if p.is_absolute() or base is None else base / p


def depth_options(recipe: dict, *, base: Path | None = None) -> dict:
    """Keyword options of :func:`reference.pipeline.load_pair` from a recipe's depth section."""
    d = recipe["depth"]
    return {"disparity": _str_or_none(_resolve(d["disparity"], base)), "calib": _str_or_none(_resolve(d["calib"], base)),
            "uncalibrated": d["uncalibrated"], "matcher": d["matcher"], "max_disparity": d["max_disparity"],
            "refine": d["refine"] or "none"}


def _str_or_none(p):
    return None if p is None else str(p)


def load_depth(recipe: dict, left, right, *, base: Path | None = None):
    """Read the pair and compute depth exactly as the effect commands do; returns a
    :class:`reference.pipeline.PairInput`."""
    from .pipeline import load_pair

    return load_pair(str(left), str(right), **depth_options(recipe, base=base))


def fog_camera(pair):
    """The camera fog uses: the calibration's, or None for relative depth (as ``stereofx fog``)."""
    calibrated = pair.calib is not None and not getattr(pair, "uncalibrated", False)
    return pair.result.camera if calibrated else None


def fog_mask(shape, depth, strokes) -> np.ndarray | None:
    """The painted mask ``M`` (None without strokes): :func:`reference.fog.paint_mask` on an empty mask."""
    from .fog import paint_mask

    if not strokes:
        return None
    return paint_mask(tuple(int(v) for v in shape[:2]), depth, strokes)


def load_texture(path, shape) -> np.ndarray:
    """A texture map ``T``: grey values as stored, resized (area/bilinear) to ``shape``, float32 in [0, 1]."""
    import cv2

    from . import io

    t = io.read_image(path, linear=False, gray=True)
    if t.shape != tuple(shape[:2]):
        t = cv2.resize(t, (shape[1], shape[0]), interpolation=cv2.INTER_AREA if t.shape[0] > shape[0]
                       else cv2.INTER_LINEAR)
    return np.ascontiguousarray(np.clip(t, 0.0, 1.0), dtype=np.float32)


def fog_params(fog_section: dict) -> dict:
    """Keyword arguments of :meth:`reference.fog.FogRenderer.render` (those that are not maps)."""
    from .fog import BezierArc, HeightFog

    f = fog_section
    return {"density_per_m": f["density_per_m"], "air": tuple(f["air"]), "omega": f["omega"],
            "sigma_px": f["sigma_px"], "arc": None if f["arc"] is None else BezierArc.from_dict(f["arc"]),
            "height_fog": None if f["height_fog"] is None else HeightFog.from_dict(f["height_fog"])}


def thesis_fog_params(fog_section: dict, *, sigma_px: float | None = None) -> FogParams:
    """The :class:`reference.params.FogParams` of a recipe's fog section (thesis model);
    ``sigma_px`` replaces the section's blur (the editor's preview scales it)."""
    f = fog_section
    kw = fog_params(f)
    if sigma_px is not None:
        kw["sigma_px"] = sigma_px
    return FogParams(distance=f["distance"], gamma_space=f["gamma_space"],
                     sky_distance_m=math.inf if f["sky_distance_m"] is None else f["sky_distance_m"], **kw)


def render_fog(image, depth, recipe: dict, *, camera=None, base: Path | None = None, mask=None,
               texture=None) -> np.ndarray:
    """Full-resolution fog of a recipe; linear RGB float32 ``(M, N, 3)``.

    ``mask``/``texture`` may be given when already computed (they must equal
    :func:`fog_mask` / :func:`load_texture` of the recipe; the editor passes its own).
    """
    from .effects import render

    f = recipe["fog"]
    if f.get("model", "thesis") == "physical":
        return physical_fog_of(f, camera=camera, depth_precision_px=depth_precision(recipe)).render(image, depth)
    shape = np.shape(image)
    if mask is None:
        mask = fog_mask(shape, depth, f["strokes"])
    if texture is None and f["texture"]:
        texture = load_texture(_resolve(f["texture"], base), shape)
    return render("fog", image, depth, camera=camera, params=thesis_fog_params(f), mask=mask, texture=texture).image


def depth_precision(recipe: dict) -> float | None:
    """The disparity precision of the recipe's depth: the default matcher's when it is matched from the
    pair (:data:`reference.stereo.SUBPIXEL_PRECISION_PX`), None when it is read from a disparity file."""
    from .stereo import SUBPIXEL_PRECISION_PX

    return SUBPIXEL_PRECISION_PX if recipe.get("depth", {}).get("disparity") is None else None


class physical_fog_of:  # noqa: N801 (a small callable holder, named for its use)
    """The physical fog of a recipe's fog section (``model: "physical"``): ``visibility_m``,
    ``layer_top_m``, ``sun`` (None = estimated from the photo) and the sky's colour — estimated from
    the sky pixels, or the section's ``air`` colour where the depth has no sky. The mask, texture,
    arc and the thesis' ρ/ω/σ do not apply to it. ``render(image, depth)`` renders; ``params(depth)``
    gives the :class:`reference.params.PhysicalFogParams` keywords (``depth_precision_px``: the depth's,
    :func:`depth_precision`)."""

    def __init__(self, fog_section: dict, *, camera=None, depth_precision_px: float | None = None):
        from .camera import StereoCamera

        if not isinstance(camera, StereoCamera):
            raise StereofxError("the physical fog model needs a calibrated pair (metric depth)")
        self.f, self.camera, self.depth_precision_px = fog_section, camera, depth_precision_px

    def params(self, depth) -> dict:
        f = self.f
        sky = "auto" if np.isinf(np.asarray(depth)).sum() >= 10 else tuple(f["air"])
        return {"visibility_m": f["visibility_m"], "layer_top_m": f["layer_top_m"],
                "sun": "auto" if f["sun"] is None else tuple(f["sun"]), "sky_radiance": sky,
                "depth_precision_px": self.depth_precision_px}

    def render(self, image, depth) -> np.ndarray:
        from .effects import render

        out = render("fog", image, depth, model="physical", camera=self.camera,
                     params=PhysicalFogParams(**self.params(depth))).image
        return self.exposed(out, image)

    def exposed(self, out, image):
        """The section's ``exposure``: ``"auto"`` (default) re-exposes as a camera would
        (:func:`reference.color.reexposed`), ``"keep"`` the clear photo's exposure."""
        from .color import reexposed

        return reexposed(out, image) if self.f.get("exposure", "auto") == "auto" else out


def density_curve(fog_section: dict, lengths, *, scale: float = 1.0) -> dict:
    """Transmittance after the arc ``f_α(exp(−ρ·g))`` and fog amount ``1 − τ̂`` at path lengths ``g``.

    ``lengths`` are in the renderer's units (metres, or median depths without a camera;
    ``scale`` converts them back to depth units for the plot's axis).
    """
    from .fog import BezierArc

    g = np.asarray(lengths, dtype=np.float64)
    tau = np.exp(-fog_section["density_per_m"] * g)
    arc = fog_section["arc"]
    t_hat = BezierArc.from_dict(arc)(tau) if arc is not None else tau
    return {"distance": [float(v) for v in g * scale], "tau": [float(v) for v in tau],
            "transmittance": [float(v) for v in t_hat], "fog": [float(1 - v) for v in t_hat]}


def scribble_image(shape, scribbles) -> np.ndarray:
    """Rasterise bokeh scribbles into the refine family's format: uint8 255 fg, 0 bg, 128 unmarked.

    Each scribble is a polyline drawn with round caps of its radius (later ones on top).
    """
    import cv2

    h, w = int(shape[0]), int(shape[1])
    img = np.full((h, w), 128, np.uint8)
    for s in scribbles:
        pts = np.round(np.asarray(s["points"], dtype=np.float64) * 16).astype(np.int32)  # 4 fractional bits
        thick = max(1, int(round(2 * s["radius_px"])))
        val = 255 if s["label"] == "fg" else 0
        if len(pts) == 1:
            cv2.circle(img, tuple(int(v) for v in pts[0]), int(round(s["radius_px"] * 16)), val, -1, cv2.LINE_8, 4)
        else:
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, val, thick, cv2.LINE_8, 4)
    return img


def matte_from_scribbles(image, scribbles) -> np.ndarray | None:
    """Closed-form matte (Levin et al. 2008) of the main subject from fg/bg scribbles; None without both kinds."""
    if not any(s["label"] == "fg" for s in scribbles) or not any(s["label"] == "bg" for s in scribbles):
        return None
    from .refine.matting import closed_form_matte

    return np.asarray(closed_form_matte(image, scribble_image(np.shape(image), scribbles)), dtype=np.float32)


def render_bokeh_recipe(image, depth, recipe: dict, *, camera=None, disparity=None, matte=None, progress_cb=None):
    """Full-resolution bokeh of a recipe; returns ``(image, matte)`` (linear RGB, matte or None)."""
    from .effects import render

    b = recipe["bokeh"]
    if matte is None:
        matte = matte_from_scribbles(image, b["scribbles"])
    fp = None if b["focus_point"] is None else tuple(b["focus_point"])
    params = BokehParams(f_number=b["f_number"], focus_point=fp, aperture=b["aperture"], swirl=b["swirl"])
    res = render("bokeh", image, depth, camera=camera, params=params, rng=0, alpha=matte if fp is None else None,
                 disparity=disparity)
    return res.image, matte


def render_star_recipe(image, disparity, recipe: dict, *, highlights=None):
    """Full-resolution stars of a recipe; returns ``(image, highlights)`` (all found, with the disabled ones off)."""
    from .effects import render
    from .highlights import find_highlights

    s = recipe["star"]
    found = find_highlights(image) if highlights is None else list(highlights)
    off = set(s["disabled"])
    use = [h for h in found if h.index not in off]
    params = StarParams(texture=s["texture"], strength=s["strength"], variations=s["variations"])
    z = np.zeros(np.shape(image)[:2], np.float32)  # the thesis star sizes by the disparity; only the shape is read
    out = render("star", image, z, params=params, rng=s["seed"], disparity=disparity, highlights=use).image
    return out, found
