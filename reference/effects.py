"""One contract for every effect: a registry keyed by (effect, model).

Every entry takes the same inputs — the linear image, its z-depth (metres, ``+inf`` sky;
relative without a camera), the keyword-only ``camera``, ``params`` (the model's frozen
dataclass from :mod:`reference.params`), ``rng`` and the optional per-pixel maps ``alpha``
(matte of the main object), ``disparity`` (px, for the models that size by disparity; derived
from the depth through the camera when omitted), ``mask`` (the fog mask ``M``), ``texture``
(the fog's density texture ``T``), ``highlights`` (the star's highlights, e.g. a user's edited
list from :func:`reference.highlights.find_highlights`) and ``emitters`` (the emitted light
itself, linear RGB: an oracle input for studies — no photo has it) — and
returns one :class:`EffectResult`: a linear float32 ``(M, N, 3)`` image plus an ``info``
mapping (what the model measured on the way: highlights, circles of confusion, lamps). An
input a model has no use for is ignored, so a caller can pass the same inputs to every
entry. Front ends (CLI, recipes, editor, evaluation, study stimuli) build params and call
:func:`render`; they do not call the effect modules.

A front end that re-renders one photo for many parameters (the editor's previews, a fit)
calls :func:`prepare` once and :meth:`Prepared.render` per frame: what no render parameter
changes (path lengths, rays, normals) is computed once, and the frames equal :func:`render`'s.

>>> import numpy as np
>>> img = np.full((8, 8, 3), 0.5, np.float32)
>>> out = render("fog", img, np.full((8, 8), np.inf, np.float32), params=FogParams(omega=0.0))
>>> out.image.dtype, round(float(out.image.max()), 6)  # the sky is pure fog colour
(dtype('float32'), 0.8)
>>> sorted(MODELS)[:3]
[('bokeh', 'layered'), ('bokeh', 'thesis'), ('fog', 'physical')]
>>> fog = prepare("fog", img, np.full((8, 8), 2.0, np.float32))
>>> a, b = fog.render(FogParams(density_per_m=0.1)), fog.render(FogParams(density_per_m=0.5))
>>> bool(b.image.mean() > a.image.mean())  # denser fog: closer to the bright fog colour
True
"""

from __future__ import annotations

import types
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from .errors import StereofxError
from .params import BokehParams, FogParams, PhysicalFogParams, PhysicalStarParams, StarParams

__all__ = ["EffectResult", "Model", "MODELS", "EFFECTS", "INPUTS", "render", "prepare", "Prepared", "model_of",
           "params_class", "depth_free_blur_px", "FogParams", "PhysicalFogParams", "BokehParams", "StarParams",
           "PhysicalStarParams"]


@dataclass(frozen=True)
class EffectResult:
    """What every registered model returns: ``image`` linear float32 ``(M, N, 3)`` (HDR
    unless the params' ``tone`` clips it) and ``info``, a read-only mapping."""

    image: np.ndarray
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        img = np.asarray(self.image, dtype=np.float32)
        object.__setattr__(self, "image", img)
        object.__setattr__(self, "info", types.MappingProxyType(dict(self.info)))


@dataclass(frozen=True)
class Model:
    """A registered (effect, model): its params class, one line of doc and the function.

    A model that can be prepared also has ``prepare(image, depth, camera=, params=)`` → its
    engine (what no render changes, built from the params fields named in ``prepared_by``) and
    ``draw(engine, params, inputs)`` → ``(image, info)``; its ``run`` is the two in a row."""

    effect: str
    name: str
    params: type
    doc: str
    run: Callable
    prepare: Callable | None = None
    prepared_by: tuple[str, ...] = ()
    draw: Callable | None = None
    draw_srgb8: Callable | None = None


#: the per-pixel (and per-photo) inputs every entry accepts besides image, depth, camera, params, rng
INPUTS = ("alpha", "disparity", "mask", "texture", "highlights", "emitters")


def _seed(rng) -> int | None:
    # the effects take an integer seed; a Generator gives one so the same Generator state repeats
    if rng is None or isinstance(rng, (int, np.integer)):
        return None if rng is None else int(rng)
    if isinstance(rng, np.random.Generator):
        return int(rng.integers(0, 2**31 - 1))
    raise StereofxError(f"rng must be an integer seed or a numpy Generator, got {type(rng).__name__}")


def _disparity(depth, camera, disparity):
    if disparity is not None:
        return np.asarray(disparity, dtype=np.float32)
    if camera is None:
        raise StereofxError("this model sizes by disparity: give disparity= or a camera to derive it from the depth")
    return camera.disparity(depth)


# ----------------------------------------------------------------------------- fog
#: FogParams fields the thesis fog's prepared renderer is built from (the rest are per frame; the
#: distance fields also fix the depth scale it reports)
_FOG_PREPARED = ("occlusion_blur", "soft_edges", "distance", "sky_distance_m")


def _fog_thesis_prepare(image, depth, *, camera, params: FogParams):
    from .fog import FogRenderer

    p = params
    return FogRenderer(image, depth, camera=camera, sigma_px=p.sigma_px, distance=p.distance,
                       sky_distance_m=p.sky_distance_m, gamma_space=p.gamma_space, occlusion_blur=p.occlusion_blur,
                       soft_edges=p.soft_edges)


def _fog_thesis_frame(r, p: FogParams, inputs) -> dict:
    from .fog import default_sigma

    # every field explicit: a frame never falls back on what the renderer was prepared with
    sigma = default_sigma(r.image.shape) if p.sigma_px is None else p.sigma_px
    return dict(density_per_m=p.density_per_m, air=p.air, omega=p.omega, sigma_px=sigma,
                texture=inputs.get("texture"), mask=inputs.get("mask"), arc=p.arc, height_fog=p.height_fog,
                distance=p.distance, sky_distance_m=p.sky_distance_m, gamma_space=p.gamma_space)


def _fog_thesis_draw(r, params: FogParams, inputs):
    return r.render(**_fog_thesis_frame(r, params, inputs)), {"scale": r.scale}


def _fog_thesis_srgb8(r, params: FogParams, inputs, out):
    return r.render_srgb8(out=out, **_fog_thesis_frame(r, params, inputs))


#: PhysicalFogParams fields the physical fog's prepared scene is built from
_PHYSICAL_PREPARED = ("camera_height_m", "pitch_deg", "roll_deg", "depth_precision_px")


def _fog_physical_prepare(image, depth, *, camera, params: PhysicalFogParams):
    from .fog import prepare_physical_fog

    if camera is None:
        raise StereofxError("the physical fog needs metric depth: give a camera (a calibration)")
    p = params
    return prepare_physical_fog(image, depth, camera=camera, camera_height_m=p.camera_height_m,
                                pitch_deg=p.pitch_deg, roll_deg=p.roll_deg, depth_precision_px=p.depth_precision_px)


def _fog_physical_run(image, depth, *, camera, params: PhysicalFogParams, rng=None, **inputs):
    """One render: the scene keeps no per-pixel tables for a next one (memory at 12 Mpx)."""
    scene = _fog_physical_prepare(image, depth, camera=camera, params=params)
    scene.keep_tables = False
    return _fog_physical_draw(scene, params, inputs)


def _fog_physical_draw(scene, params: PhysicalFogParams, inputs):
    p = params
    out = scene.render(visibility_m=p.visibility_m, albedo=p.albedo, layer_top_m=p.layer_top_m,
                       height_falloff_per_m=p.height_falloff_per_m, sun=p.sun, sun_irradiance=p.sun_irradiance,
                       sky_radiance=p.sky_radiance, glow=p.glow, multiple_scattering=p.multiple_scattering,
                       solver=p.solver, scattering_orders=p.scattering_orders, lamp_multiple=p.lamp_multiple,
                       medium_box_m=p.medium_box_m, ground_extent_m=p.ground_extent_m,
                       lights=None if p.lights is None else list(p.lights))
    return out, {}


def _prepared_run(prepare_fn, draw_fn):
    """A model's one-shot ``run``: prepare, then draw once."""
    def run(image, depth, *, camera, params, rng=None, **inputs):
        return draw_fn(prepare_fn(image, depth, camera=camera, params=params), params, inputs)
    return run


# ----------------------------------------------------------------------------- bokeh
def _lens(p: BokehParams) -> dict:
    return dict(focal_length_mm=p.focal_length_mm, equivalent_focal_length_mm=p.equivalent_focal_length_mm,
                sensor_width_mm=p.sensor_width_mm)


def _restored(image, depth, *, camera, params: BokehParams, disparity, seed):
    """The image with its clipped highlights restored as ``params.highlights`` says (not "thesis"
    inside the thesis scatter, which restores them itself)."""
    mode = params.highlights
    if mode == "none":
        return image, []
    if mode in ("auto", "energy"):
        from .highlights_energy import recover_energy, recover_highlights

        kw = {} if camera is None else {"depth": depth, "focal_px": camera.focal_px}
        return (recover_highlights(image, **kw) if mode == "auto" else recover_energy(image, **kw)), []
    from .highlights import restore_highlights

    disp = disparity if disparity is not None else (camera.disparity(depth) if camera is not None else None)
    if disp is None:
        raise StereofxError("highlights='thesis' outside the thesis scatter needs disparity= or a camera")
    return restore_highlights(image, disp, strength=params.highlight_strength, seed=seed)


def _f_number(p: BokehParams, depth, camera, alpha) -> float:
    """``p.f_number``, or the f-number whose largest circle of confusion is ``p.max_blur_px``."""
    if p.max_blur_px is None:
        return p.f_number
    from .bokeh import lens_from_camera
    from .bokeh.coc import f_number_for_max_blur, focus_depth

    w = depth.shape[1]
    f_real, _, w_ss = lens_from_camera(camera, w, **_lens(p))
    d_focus = focus_depth(depth, focus_depth_m=p.focus_depth_m, focus_point=p.focus_point, alpha=alpha)
    return f_number_for_max_blur(depth, max_blur_px=p.max_blur_px, focus_depth_m=d_focus, width_px=w,
                                 focal_length_mm=f_real, sensor_width_mm=w_ss, thesis_form=p.thesis_form)


def _common_bokeh(p: BokehParams, depth, camera, alpha) -> dict:
    return dict(f_number=_f_number(p, depth, camera, alpha), focus_depth_m=p.focus_depth_m, focus_point=p.focus_point,
                aperture=p.aperture, swirl=p.swirl, occlusion=p.occlusion, hidden=p.hidden,
                gamma_space=p.gamma_space, thesis_form=p.thesis_form, soft_edges=p.soft_edges, **_lens(p))


def _bokeh_thesis(image, depth, *, camera, params: BokehParams, rng, alpha=None, disparity=None, **_):
    from .bokeh import render_bokeh

    p = params
    seed = _seed(rng)
    if p.highlights == "thesis":
        res = render_bokeh(image, depth, alpha=alpha, camera=camera, cat_eye=p.cat_eye, highlights=True,
                           highlight_strength=p.highlight_strength, disparity=disparity, seed=seed,
                           **_common_bokeh(p, depth, camera, alpha))
    else:
        work, _ = _restored(image, depth, camera=camera, params=p, disparity=disparity, seed=seed)
        res = render_bokeh(work, depth, alpha=alpha, camera=camera, cat_eye=p.cat_eye, highlights=False,
                           seed=seed, **_common_bokeh(p, depth, camera, alpha))
    return res.image, {"coc_px": res.coc_px, "signed_coc_px": res.signed_coc_px, "focus_depth_m": res.focus_depth_m,
                       "lens": res.lens, "highlights": res.highlights, "hidden_pixels": res.hidden_pixels}


def _bokeh_layered(image, depth, *, camera, params: BokehParams, rng, alpha=None, disparity=None, **_):
    from .bokeh.partial_occlusion import layered_bokeh

    if alpha is None:
        raise StereofxError("the layered bokeh (partial occlusion) needs the main object's matte: give alpha=")
    p = params
    seed = _seed(rng)
    work, table = _restored(image, depth, camera=camera, params=p, disparity=disparity, seed=seed)
    # both layers go through render_bokeh, which takes a physical stop (cat_eye) as the thesis model does
    out, info = layered_bokeh(work, depth, alpha=alpha, camera=camera, cat_eye=p.cat_eye, return_info=True,
                              **_common_bokeh(p, depth, camera, alpha))
    return out, {**info, "highlights": list(table)}


def depth_free_blur_px(depth, *, camera=None, params: BokehParams | None = None, alpha) -> float:
    """The one blur size of the depth-free bokeh baseline (SPEC §7,
    :func:`reference.baselines.bokeh.depth_free`): the median circle of confusion, px, that
    this lens (``params``) gives the background (``alpha < 0.5``) of ``depth``; 0 without one."""
    from .bokeh import focus_depth, lens_from_camera, signed_coc_px

    p = BokehParams() if params is None else params
    z = np.asarray(depth, dtype=np.float32)
    a = np.asarray(alpha)
    w = z.shape[1]
    f_real, _, w_ss = lens_from_camera(camera, w, **_lens(p))
    d_focus = focus_depth(z, focus_depth_m=p.focus_depth_m, focus_point=p.focus_point, alpha=a)
    coc = np.abs(signed_coc_px(z, f_number=_f_number(p, z, camera, a), focus_depth_m=d_focus, width_px=w,
                               focal_length_mm=f_real, sensor_width_mm=w_ss, thesis_form=p.thesis_form))
    bg = (a < 0.5) & np.isfinite(coc)
    return float(np.median(coc[bg])) if bg.any() else 0.0


# ----------------------------------------------------------------------------- star
def _star_thesis(image, depth, *, camera, params: StarParams, rng, disparity=None, highlights=None,
                 luminance=None, **_):
    from .star import star

    p = params
    lum = luminance or p.luminance
    disp = None if lum == "energy" and disparity is None and camera is None else _disparity(depth, camera, disparity)
    seed = _seed(rng)
    out, hs = star(image, disp, texture=p.texture, strength=p.strength, variations=p.variations,
                   seed=0 if seed is None else seed, tone=p.tone, fallback=p.fallback, gamma_space=p.gamma_space,
                   luminance=lum, c_star=p.c_star, max_rotation_deg=p.max_rotation_deg, highlights=highlights,
                   return_highlights=True)
    return out, {"highlights": hs}


def _star_energy(image, depth, **kw):
    return _star_thesis(image, depth, luminance="energy", **kw)


def _star_physical(image, depth, *, camera, params: PhysicalStarParams, rng, emitters=None, **_):
    from .star import tone_map
    from .star_physical import default_psf_size, physical_star

    p = params
    size = default_psf_size(image.shape[1]) if p.psf_size is None else p.psf_size
    # emitters (an oracle's true emitted light) replace the recovery's on the clipped regions
    out, est = physical_star(image, depth=depth, camera=camera, f_number=p.f_number, blades=p.blades,
                             rotation_deg=p.rotation_deg, pixel_pitch_um=p.pixel_pitch_um, psf_size=size,
                             method=p.recovery, emitters=emitters, return_estimates=True)
    return tone_map(out, p.tone), {"lamps": est, "psf_size": size | 1}


#: (effect, model) → :class:`Model`. A new model goes here (and its params in reference.params).
MODELS: dict[tuple[str, str], Model] = {(m.effect, m.name): m for m in (
    Model("fog", "thesis", FogParams, "Koschmieder mix with one fog colour, thesis (4.6)-(4.11)",
          _prepared_run(_fog_thesis_prepare, _fog_thesis_draw), _fog_thesis_prepare, _FOG_PREPARED, _fog_thesis_draw,
          _fog_thesis_srgb8),
    Model("fog", "physical", PhysicalFogParams, "a fog layer lit by the sun and the sky (issue 11)",
          _fog_physical_run, _fog_physical_prepare, _PHYSICAL_PREPARED,
          _fog_physical_draw),
    Model("bokeh", "thesis", BokehParams, "the thesis' single-layer scatter (5.21)-(5.25)", _bokeh_thesis),
    Model("bokeh", "layered", BokehParams, "matte and background as two layers: partial occlusion (issue 11)",
          _bokeh_layered),
    Model("star", "thesis", StarParams, "a star texture sized by the highlight's depth, (5.32), (6.6)-(6.7)",
          _star_thesis),
    Model("star", "energy", StarParams, "stars sized by each lamp's recovered flux (issue 17)", _star_energy),
    Model("star", "physical", PhysicalStarParams, "each lamp's light spread by the aperture's Fraunhofer PSF "
          "(issue 11)", _star_physical),
)}

#: the effects, in the registry's order
EFFECTS = tuple(dict.fromkeys(e for e, _ in MODELS))


def model_of(effect: str, model: str = "thesis") -> Model:
    """The registered :class:`Model`; an unknown name lists the valid ones."""
    if effect not in EFFECTS:
        raise StereofxError(f"unknown effect {effect!r}; choose from {', '.join(EFFECTS)}")
    if (effect, model) not in MODELS:
        names = ", ".join(m for e, m in MODELS if e == effect)
        raise StereofxError(f"unknown {effect} model {model!r}; choose from {names}")
    return MODELS[effect, model]


def params_class(effect: str, model: str = "thesis") -> type:
    """The params dataclass of (effect, model)."""
    return model_of(effect, model).params


def _entry_and_params(effect: str, model: str | None, params):
    """The registered model (``None``: the one whose params class ``params`` is, else "thesis") and
    its params (``None``: the class' defaults)."""
    if model is None:
        model = "thesis"
        if params is not None and not isinstance(params, model_of(effect, "thesis").params):
            model = next((m for (e, m), entry in MODELS.items() if e == effect and isinstance(params, entry.params)),
                         model)
    entry = model_of(effect, model)
    if params is None:
        params = entry.params()
    elif not isinstance(params, entry.params):
        raise StereofxError(f"{effect} model {model!r} takes {entry.params.__name__}, got {type(params).__name__}")
    return entry, params


def _checked_inputs(shape, inputs: dict) -> dict:
    """The optional inputs (:data:`INPUTS`), the ``None`` ones dropped, the matte checked."""
    from .validation import as_mask

    unknown = sorted(set(inputs) - set(INPUTS))
    if unknown:
        raise StereofxError(f"unknown effect input {unknown[0]!r}; the inputs are {', '.join(INPUTS)}")
    inputs = {k: v for k, v in inputs.items() if v is not None}
    if "alpha" in inputs:
        inputs["alpha"] = as_mask(inputs["alpha"], "alpha", shape=shape)
    return inputs


def _checked(image, depth, inputs: dict):
    """The image, its depth and the inputs, checked once: one-line errors naming what is wrong."""
    from .validation import as_image, size_text

    img = as_image(image, "image")
    z = np.asarray(depth, dtype=np.float32)
    if z.shape != img.shape[:2]:
        raise StereofxError(f"depth is {size_text(z.shape)} but the image is {size_text(img.shape)}")
    return img, z, _checked_inputs(img.shape, inputs)


def render(effect: str, image, depth, *, model: str | None = None, camera=None, params=None, rng=None,
           **inputs) -> EffectResult:
    """Apply (effect, model) to ``image`` with ``depth``: see the module docstring.

    ``model`` defaults to the one whose params class ``params`` is (``"thesis"`` when both are
    left out, or when several models share the class); ``params`` to that class' defaults.
    ``inputs`` are the optional maps of :data:`INPUTS` (``alpha=``, ``mask=`` …).
    """
    entry, params = _entry_and_params(effect, model, params)
    img, z, inputs = _checked(image, depth, inputs)
    out, info = entry.run(img, z, camera=camera, params=params, rng=rng, **inputs)
    return EffectResult(out, {"effect": entry.effect, "model": entry.name, **info})


class Prepared:
    """(effect, model) prepared on one image and depth (:func:`prepare`); :meth:`render` per frame.

    Each frame equals :func:`render` of the same inputs and params. A params change to a field
    the preparation was built from (the model's ``prepared_by``) prepares again, transparently;
    other changes only re-render. ``engine`` is the model's own prepared object (for
    model-specific queries, e.g. the thesis fog's path lengths), ``None`` for a model that has no
    preparation (then every frame is a full :func:`render`). Not thread-safe: one per thread.
    """

    def __init__(self, entry: Model, image, depth, *, camera, params, rng, inputs: dict):
        self.model, self.camera, self.rng = entry, camera, rng
        self.image, self.depth, self.inputs = _checked(image, depth, inputs)
        self.params = params
        self.engine = None
        self._key = None
        self._engine_for(params)

    def _engine_for(self, params):
        key = tuple(getattr(params, f) for f in self.model.prepared_by)
        if self.model.prepare is not None and (self.engine is None or key != self._key):
            self.engine = self.model.prepare(self.image, self.depth, camera=self.camera, params=params)
            self._key = key
        return self.engine

    def _frame(self, params, inputs: dict):
        _, params = _entry_and_params(self.model.effect, self.model.name, self.params if params is None else params)
        if not inputs:
            return params, self.inputs
        given = _checked_inputs(self.image.shape, inputs)
        # an input given as None removes the prepared one for this frame
        merged = {k: v for k, v in self.inputs.items() if k not in inputs}
        return params, {**merged, **given}

    def render(self, params=None, *, rng=None, **inputs) -> EffectResult:
        """The frame for ``params`` (default: those given to :func:`prepare`); ``inputs`` replace
        the prepared ones for this frame (``mask=`` of a new stroke; ``mask=None``: no mask)."""
        params, inputs = self._frame(params, inputs)
        m = self.model
        if m.draw is None:
            out, info = m.run(self.image, self.depth, camera=self.camera, params=params,
                              rng=self.rng if rng is None else rng, **inputs)
        else:
            out, info = m.draw(self._engine_for(params), params, inputs)
        return EffectResult(out, {"effect": m.effect, "model": m.name, **info})

    def render_srgb8(self, params=None, *, out=None, **inputs) -> np.ndarray:
        """The frame as a display image, uint8 sRGB ``(M, N, 3)`` clipped (into ``out`` when given,
        a C-contiguous uint8 array of that shape): one fused pass where the model has one (the
        thesis fog), else :meth:`render` encoded."""
        params, inputs = self._frame(params, inputs)
        if self.model.draw_srgb8 is not None:
            return self.model.draw_srgb8(self._engine_for(params), params, inputs, out)
        from .color import linear_to_srgb8

        enc = linear_to_srgb8(self.render(params, **inputs).image)
        if out is None:
            return enc
        out[...] = enc
        return out


def prepare(effect: str, image, depth, *, model: str | None = None, camera=None, params=None, rng=None,
            **inputs) -> Prepared:
    """Prepare (effect, model) on ``image`` and ``depth`` for many frames (the editor's previews,
    a fit): :class:`Prepared`. Arguments as :func:`render`; ``params`` are the first frame's
    and those the preparation is built from."""
    entry, params = _entry_and_params(effect, model, params)
    return Prepared(entry, image, depth, camera=camera, params=params, rng=rng, inputs=inputs)
