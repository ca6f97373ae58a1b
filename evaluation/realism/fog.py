"""Fog realism study: the thesis model (best fit) beside the physically grounded model.

For every fog reference of a scene (``gt/fog_k.exr``: Mitsuba ``volpath`` through the
fog medium), both models run on the **exact** input — the exposed HDR left image and the
ground-truth depth — and are scored by PSNR on the 8-bit sRGB output:

* ``thesis`` — the thesis fog (:func:`reference.fog.fog`: (4.6)–(4.8), exact ray distances, height fog
  when the reference has one), with ρ, ω, σ and the air colour **fitted to the reference
  itself** (least squares on the display values): the best the thesis model can do, an
  upper bound that favours it;
* ``thesis (recorded)`` — the same with the reference's own density and the
  least-squares airlight synth records (its Koschmieder twin), through
  :func:`reference.effects.render` (the fit re-renders one :func:`reference.effects.prepare`d scene);
* ``physical`` — the registry's ``("fog", "physical")`` (:func:`reference.fog.physical.physical_fog`;
  every variant below a :class:`reference.params.PhysicalFogParams`) with the fog's recorded
  physical parameters (visibility from σt, albedo, layer top, falloff, camera height)
  and the scene's true sun and sky (from the scene description, as a photographer would
  set them), the fog's box (``medium_box_m``) and the ground's extent (``ground_extent_m``)
  — **nothing fitted on these scenes**; on night streets also the scene's true lamps
  (``lights``: position and intensity ``L·π r²`` from the scene description, as the sun is
  passed for daylight), lamp light multiply scattered at the diffusion decay rate;
* ``physical (lamps, single scattering)`` / ``physical (lamps, solver orders)`` — night streets:
  the same with single scattering only / with the lamps' higher orders from the transfer
  solver's grid; ``physical (lamps, absorption only, before)`` — lamp paths dimmed by absorption
  only (the default before the diffusion decay rate); ``physical (lamps from the image)`` — lamps recovered from the clipped image and
  the depth (:func:`reference.fog.physical.lamps_from_image`); ``physical (no lamps, before)`` —
  without the lamps (the model before them);
* ``physical (orders as the reference)`` — the same with the scattering series cut where the
  reference's path tracer cuts it (``scattering_orders = max_depth − 1``): the like-for-like
  check of the physics, not the library default (which sums all orders);
* ``physical (diffusion, before)`` — the earlier solver (``solver="diffusion"``: a
  horizontally infinite layer, diffuse light by the diffusion approximation), for before/after;
* ``physical (auto light)`` — the same with sun direction, sun irradiance and sky radiance
  estimated from the image ("auto").

Parts: ``overall`` and ``surfaces`` (pixels with finite depth).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from reference.errors import StereofxError
from reference.params import DEFAULT_REFINE
from reference.pipeline import fog_refine_options
from reference.stereo import SUBPIXEL_PRECISION_PX

from . import Row, corrected_psnr, psnr_8bit, register

FAMILIES = ("landscape", "portrait", "night_street", "planes")
#: the recommended default per family (docs/fog.md): the physical model where it wins on the
#: dev scenes and the held-out table — sunlit fog layers (landscape: 30.5 / 33.6 dB against the
#: thesis' 24.5 / 30.2 best fit) — and the thesis model elsewhere: the portrait's fog box (physical
#: 28.7 dB with all scattering orders vs the thesis' 29.5 best fit / 28.3 recorded, and far more
#: sensitive to estimated depth: 24.8 vs 29.3 dB total) and lamp-lit night fog (with the true lamps,
#: physical 23.6 / 26.2 dB dev / held-out vs the thesis' best fit 24.2 / 26.1: not a win on both,
#: and behind with estimated depth, 14.1 vs 16.2 held-out total). Issue 23's second pass
#: (realism_fog_fast.md) put the portrait with exact depth ahead (+0.8 / +1.1 dB) but left it
#: behind with estimated depth (−1.8 / −2.6) and the night street behind the best fit (−0.5), so
#: the per-family defaults stand.
DEFAULT_MODEL = {"landscape": "physical"}
#: also run both models on the depth estimated from the 8-bit pair (the depth/total split)
ESTIMATED_DEPTH = True


def _light_from_desc(desc: dict, exposure: float) -> dict:
    """True sun (elevation, azimuth from the view direction, + right) and sky radiance, exposed units."""
    rig = desc["rig"]
    fwd = np.asarray(rig.get("forward", (0.0, 1.0, 0.0)), np.float64)
    fwd = fwd / np.linalg.norm(fwd)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(fwd, up)
    out = {"sky_radiance": exposure * np.asarray(desc.get("environment", (0, 0, 0)), np.float64)}
    sun = desc.get("sun")
    if sun:
        s = -np.asarray(sun["direction"], np.float64)
        s /= np.linalg.norm(s)
        el = math.degrees(math.asin(max(-1.0, min(1.0, s[2]))))
        fh = fwd - up * fwd[2]
        fh /= np.linalg.norm(fh)
        az = math.degrees(math.atan2(s @ right, s @ fh))
        out["sun"] = (el, az)
        out["sun_irradiance"] = exposure * np.asarray(sun["irradiance"], np.float64)
    else:
        out["sun"] = (45.0, 0.0)
        out["sun_irradiance"] = np.zeros(3)
    out["pitch_deg"] = math.degrees(math.asin(max(-1.0, min(1.0, fwd[2]))))
    return out


def _looks_along_y(desc: dict) -> bool:
    """The model's box frame is the camera's (x right, y forward): the world box maps onto it
    by a translation when the rig looks along +y (yaw 0), as every synth family does."""
    rig = desc["rig"]
    if "forward" in rig:
        f = np.asarray(rig["forward"], np.float64)
        return bool(abs(f[0]) < 1e-9 and f[1] > 0)
    return abs(float(rig.get("yaw_deg", 0.0))) < 1e-9


def physical_params(params: dict, desc: dict, exposure: float) -> dict:
    """Keywords of :func:`physical_fog` for a synth fog reference (recorded params + true light)."""
    base = float(params.get("fog_base_height_m", 0.0))
    box = params.get("medium_box_m") or [[0, 0, -40.0], [0, 0, 60.0]]
    light = _light_from_desc(desc, exposure)
    cam = np.asarray(desc["rig"].get("position", (0.0, 0.0, float(params["camera_height_m"]))), np.float64)
    origin = np.array([cam[0], cam[1], base])  # the model's frame: x right, y forward from the camera, z from the base
    return {"density_per_m": float(params["density_per_m"]), "albedo": float(params.get("albedo", 0.9)),
            "medium_box_m": (np.asarray(box, np.float64) - origin).tolist() if _looks_along_y(desc) else None,
            "layer_top_m": float(box[1][2]) - base, "height_falloff_per_m": float(params.get("height_falloff_per_m", 0)),
            "camera_height_m": float(params["camera_height_m"]) - base, "pitch_deg": light["pitch_deg"],
            "sun": light["sun"], "sun_irradiance": light["sun_irradiance"], "sky_radiance": light["sky_radiance"],
            "ground_extent_m": _ground_extent(desc, origin) if _looks_along_y(desc) else None,
            "lights": _lights_from_desc(desc, origin, exposure) if _looks_along_y(desc) else None}


def _lights_from_desc(desc: dict, origin, exposure: float) -> list | None:
    """The scene's true lamps (``desc["lights"]``, as lights.json has them) for ``physical_fog(lights=…)``:
    position in the model's frame (x right, y forward from the camera, z up from the fog base) and the
    intensity of a uniformly emitting sphere seen from outside, ``I = L·π r²`` (exposed units);
    None for a scene without lamps (daylight: the sun is passed instead)."""
    lamps = desc.get("lights") or []
    if not lamps:
        return None
    return [{"position_m": (np.asarray(lamp["center"], np.float64) - origin).tolist(),
             "intensity": (exposure * np.asarray(lamp["radiance"], np.float64) * math.pi
                           * float(lamp["radius_m"]) ** 2).tolist(),
             "radius_m": float(lamp["radius_m"])} for lamp in lamps]


def _ground_extent(desc: dict, origin) -> list | None:
    """Horizontal extent (x, y from the camera) of the scene's ground mesh ("ground" or "terrain"):
    beyond it the light from below is the environment's (the scene's true geometry, as the sun is)."""
    for sh in desc.get("shapes", []):
        if sh.get("name") in ("ground", "terrain") and sh.get("vertices") is not None:
            V = np.asarray(sh["vertices"], np.float64).reshape(-1, 3)
            return [(V[:, :2].min(0) - origin[:2]).tolist(), (V[:, :2].max(0) - origin[:2]).tolist()]
    return None


def reference_orders() -> int:
    """Scattering orders the fog references hold: ``FOG_MAX_DEPTH − 1`` of :func:`synth.references.fog_render`
    (Mitsuba's volpath counts every scattering or surface vertex of a path against ``max_depth``)."""
    from synth.references import FOG_MAX_DEPTH

    return FOG_MAX_DEPTH - 1


def _thesis_kwargs(params: dict, scene) -> dict:
    from ..effects import translate_params

    kw, _ = translate_params("fog", params, scene)
    kw.pop("air", None)
    kw.pop("omega", None)
    kw.pop("density_per_m", None)
    kw.pop("distance", None)
    return kw


def thesis_fog(image, depth, camera, **options) -> np.ndarray:
    """The registry's thesis fog with :class:`reference.params.FogParams` ``options``: the linear image."""
    from reference.effects import render
    from reference.params import FogParams

    return render("fog", image, depth, camera=camera, params=FogParams(**options)).image


def physical_model(image, depth, camera, **options) -> np.ndarray:
    """The registry's physical fog for :func:`physical_params`' keywords ``options``; the recorded
    extinction becomes the model's one density name, the visibility ``3.912 / σ``."""
    from reference.effects import render
    from reference.fog.physical import KOSCHMIEDER
    from reference.params import PhysicalFogParams

    kw = dict(options)
    kw["visibility_m"] = KOSCHMIEDER / float(kw.pop("density_per_m"))
    return render("fog", image, depth, model="physical", camera=camera, params=PhysicalFogParams(**kw)).image


def fit_thesis(clear, depth, camera, reference, *, params: dict, scene, max_iter: int = 300) -> tuple:
    """Best-fit thesis fog: ρ, ω, σ (px) and air colour minimising the display-space MSE to ``reference``.

    Returns ``(image, fitted)``. Nelder–Mead on log ρ, log ω, log σ and the air colour,
    started from the recorded density and airlight; pixels subsampled for speed.
    """
    from scipy.optimize import minimize

    from reference.color import linear_to_srgb
    from reference.effects import prepare
    from reference.params import FogParams

    kw = _thesis_kwargs(params, scene)
    base = FogParams(distance="ray", **kw)
    r = prepare("fog", clear, depth, camera=camera, params=base)  # one preparation for every step
    target = linear_to_srgb(np.clip(reference, 0, 1))
    rho0 = float(params["density_per_m"])
    air0 = np.asarray(params.get("air", (0.8, 0.8, 0.8)), np.float64)

    def render(x):
        rho, om, sg = math.exp(x[0]), math.exp(x[1]), math.exp(x[2])
        air = tuple(float(v) for v in np.maximum(x[3:6], 0.0))
        return r.render(replace(base, density_per_m=rho, air=air, omega=om, sigma_px=min(max(sg, 0.5), 200.0))).image

    def loss(x):
        out = linear_to_srgb(np.clip(render(x), 0, 1))
        return float(np.mean((out - target) ** 2))

    x0 = np.array([math.log(rho0), math.log(0.05), math.log(max(2.0, 0.02 * max(clear.shape))), *air0])
    res = minimize(loss, x0, method="Nelder-Mead", options={"maxiter": max_iter, "xatol": 1e-3, "fatol": 1e-7})
    x = res.x if res.fun <= loss(x0) else x0
    fitted = {"density_per_m": math.exp(x[0]), "omega": math.exp(x[1]), "sigma_px": math.exp(x[2]),
              "air": [float(v) for v in np.maximum(x[3:6], 0)]}
    return render(x), fitted


@register("fog", families=FAMILIES, order=10)
def fog_study(scene, ctx) -> list:
    """Thesis fog (best fit) vs physical fog against every fog reference of the scene."""
    refs = ctx.references("fog")
    if not refs:
        return []
    clear = ctx.clear_hdr()
    depth = ctx.gt_depth()
    desc = ctx.desc()
    surf = np.isfinite(depth)
    rows = []
    default_model = DEFAULT_MODEL.get(ctx.family, "thesis")
    for ref in refs:
        R = ctx.reference(ref["id"])
        floor = ref.get("noise_floor_db")
        floor = float(floor) if floor is not None else float("nan")
        params = ref["params"]
        images = {}
        fit_img, fitted = fit_thesis(clear, depth, scene.camera, R, params=params, scene=scene)
        images["thesis (best fit)"] = (fit_img, "fitted to this reference: " + ", ".join(
            f"{k}={v:.3g}" if not isinstance(v, list) else f"{k}=({', '.join(f'{c:.3g}' for c in v)})"
            for k, v in fitted.items()), default_model == "thesis")
        kw = _thesis_kwargs(params, scene)
        images["thesis (recorded)"] = (thesis_fog(clear, depth, scene.camera, density_per_m=params["density_per_m"],
                                                  air=tuple(params["air"]), omega=0.0, distance="ray", **kw),
                                       "recorded density and least-squares airlight, ω = 0", False)
        pk = physical_params(params, desc, ctx.exposure)
        images["physical"] = (physical_model(clear, depth, scene.camera, **pk),
                              "recorded fog params, true sun and sky (and lamps), fog box and ground extent; "
                              "nothing fitted",
                              default_model == "physical")
        n_ref = reference_orders()
        images["physical (orders as the reference)"] = (
            physical_model(clear, depth, scene.camera, scattering_orders=n_ref, **pk),
            f"the same, keeping the first {n_ref} scattering orders, as the volpath reference "
            f"(max_depth {n_ref + 1}) does", False)
        if pk.get("lights"):
            images["physical (lamps, single scattering)"] = (
                physical_model(clear, depth, scene.camera, multiple_scattering=False,
                             **{k: v for k, v in pk.items()}),
                "the same, single scattering only (lamp light and the sky's; lamp paths dimmed by e^-tau)", False)
            images["physical (lamps, solver orders)"] = (
                physical_model(clear, depth, scene.camera, lamp_multiple="solver", **pk),
                "the same, the lamps' higher scattering orders from the transfer solver's grid", False)
            images["physical (lamps, diffusion rate, before)"] = (
                physical_model(clear, depth, scene.camera, lamp_multiple="diffusion", **pk),
                "the same, the view rays' lamp paths dimmed at the diffusion rate e^-kappa tau (the default "
                "before the lamps' fluence by orders)", False)
            images["physical (lamps, absorption only, before)"] = (
                physical_model(clear, depth, scene.camera, lamp_multiple="absorption", **pk),
                "the same, lamp paths dimmed by absorption only (the default before issue 23's diffusion rate)", False)
            from reference.fog.physical import lamps_from_image

            found = lamps_from_image(clear, depth, camera=scene.camera, camera_height_m=pk["camera_height_m"],
                                     pitch_deg=pk["pitch_deg"])
            images["physical (lamps from the image)"] = (
                physical_model(clear, depth, scene.camera, **{**pk, "lights": found}),
                f"the same with the {len(found)} lamps recovered from the clipped image and the depth "
                "(reference.highlights_energy; only lamps in view)", False)
            images["physical (no lamps, before)"] = (
                physical_model(clear, depth, scene.camera, **{k: v for k, v in pk.items() if k != "lights"}),
                "the same without the scene's lamps (sky light only, image-space glow): the model before", False)
        before = {k: v for k, v in pk.items() if k not in ("medium_box_m", "ground_extent_m", "lights")}
        images["physical (diffusion, before)"] = (
            physical_model(clear, depth, scene.camera, solver="diffusion", **before),
            "the earlier solver: horizontally infinite layer, diffusion approximation", False)
        auto = {k: v for k, v in pk.items() if k not in ("sun", "sun_irradiance", "sky_radiance")}
        try:
            images["physical (auto light)"] = (physical_model(clear, depth, scene.camera, **auto),
                                               "sun direction, sun and sky light estimated from the image", False)
        except StereofxError as exc:  # not applicable, e.g. no sky pixels to estimate the sky from
            rows.append(Row("fog", ctx.family, scene.name, ref["id"], "physical (auto light)", status="skipped",
                            note=str(exc)).as_dict())
        if ESTIMATED_DEPTH and scene.right is not None:
            rows += _depth_split(ctx, scene, clear, R, floor, ref, fitted, pk, default_model)
        for model, (img, note, default) in images.items():
            for part, mask in (("overall", None), ("surfaces", surf)):
                if mask is not None and not mask.any():
                    continue
                rows.append(Row("fog", ctx.family, scene.name, ref["id"], model, part=part, split="model",
                                psnr_db=psnr_8bit(R, img, mask), noise_floor_db=floor,
                                psnr_vs_clean_db=corrected_psnr(R, img, floor, mask), default=default,
                                note=note).as_dict())
    return rows


def _depth_split(ctx, scene, clear, R, floor, ref, fitted, pk, default_model="physical") -> list:
    """``depth`` (E(estimated) vs E(exact)) and ``total`` (E(estimated) vs R) rows of the
    best-fit thesis (its parameters as fitted on the exact depth), the recorded thesis and the
    physical model."""

    try:
        z_est = ctx.estimated_depth()
    except Exception as exc:  # a failing matcher must not hide the model rows
        return [Row("fog", ctx.family, scene.name, ref["id"], "", split="total", status="error",
                    note=f"depth estimation failed: {exc}").as_dict()]
    depth = ctx.gt_depth()
    # an estimated depth's normals are uncertain: the physical model is told so, as its command does
    pk_est = dict(pk, depth_precision_px=SUBPIXEL_PRECISION_PX)
    kw = _thesis_kwargs(ref["params"], scene)
    th = dict(density_per_m=fitted["density_per_m"], omega=fitted["omega"], sigma_px=fitted["sigma_px"],
              air=tuple(fitted["air"]), distance="ray", **kw)
    rec = dict(density_per_m=ref["params"]["density_per_m"], air=tuple(ref["params"]["air"]), omega=0.0,
               distance="ray", **kw)
    pairs = {"thesis (best fit)": (thesis_fog(clear, depth, scene.camera, **th),
                                   thesis_fog(clear, z_est, scene.camera, **th), default_model == "thesis"),
             "thesis (recorded)": (thesis_fog(clear, depth, scene.camera, **rec),
                                   thesis_fog(clear, z_est, scene.camera, **rec), False),
             "physical": (physical_model(clear, depth, scene.camera, **pk),
                          physical_model(clear, z_est, scene.camera, **pk_est), default_model == "physical")}
    rows = []
    for model, (exact, est, default) in pairs.items():
        rows.append(Row("fog", ctx.family, scene.name, ref["id"], model, split="depth", psnr_db=psnr_8bit(exact, est),
                        noise_floor_db=float("nan"), default=default,
                        note="E(estimated depth) vs E(exact depth); default matcher, holes filled").as_dict())
        rows.append(Row("fog", ctx.family, scene.name, ref["id"], model, split="total", psnr_db=psnr_8bit(R, est),
                        noise_floor_db=floor, psnr_vs_clean_db=corrected_psnr(R, est, floor), default=default,
                        note="estimated depth (default matcher) vs the reference").as_dict())
    # each model with the depth its own command computes from the pair (issue 23): `stereofx fog`
    # refines with DEFAULT_REFINE["fog"] (segment-median), `stereofx fog --model physical` with
    # DEFAULT_REFINE["fog-physical"] (fog-transmittance, this fog's extinction); the physical model
    # with segment-median beside it (its command's default before the sixth pass), not a default
    thesis_refine, physical_refine = DEFAULT_REFINE["fog"], DEFAULT_REFINE["fog-physical"]

    def own(name):
        opts = fog_refine_options(scene.camera, pk["density_per_m"]) if name == "fog-transmittance" else None
        return ctx.estimated_depth(refine=name, refine_options=opts)

    try:
        z_thesis, z_physical = own(thesis_refine), own(physical_refine)
    except Exception as exc:  # a failing refinement must not hide the other rows
        return rows + [Row("fog", ctx.family, scene.name, ref["id"], "", split="total (own pipeline)", status="error",
                           note=f"depth estimation failed: {exc}").as_dict()]
    runs = {"thesis (best fit)": (thesis_fog, th, z_thesis, thesis_refine),
            "thesis (recorded)": (thesis_fog, rec, z_thesis, thesis_refine),
            "physical": (physical_model, pk_est, z_physical, physical_refine),
            f"physical ({thesis_refine}, before)": (physical_model, pk_est, z_thesis, thesis_refine),
            # the depth's normals taken as measured (the eighth pass' change undone)
            "physical (normals as estimated, before)": (physical_model, pk, z_physical, physical_refine)}
    for model, (fn, kwm, z_own, name) in runs.items():
        exact, _, default = pairs["physical" if model.startswith("physical") else model]
        default = default and model in pairs  # the "before" rows are a comparison, not the default
        est = fn(clear, z_own, scene.camera, **kwm)
        rows.append(Row("fog", ctx.family, scene.name, ref["id"], model, split="depth (own pipeline)",
                        psnr_db=psnr_8bit(exact, est), noise_floor_db=float("nan"), default=default,
                        note=f"E(estimated depth) vs E(exact depth); default matcher, refined by {name}").as_dict())
        rows.append(Row("fog", ctx.family, scene.name, ref["id"], model, split="total (own pipeline)",
                        psnr_db=psnr_8bit(R, est), noise_floor_db=floor, psnr_vs_clean_db=corrected_psnr(R, est, floor),
                        default=default, note=f"estimated depth (default matcher, refined by {name}) vs the "
                                              "reference").as_dict())
    return rows
