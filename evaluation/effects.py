"""Run each effect from a depth map with the parameters of a reference, and split its error.

For one scene, one effect and one parameter set (a physically rendered reference of a
synthetic scene, or default parameters for a real scene), three images are compared:

* ``E(refined)`` — the effect computed from the refined (estimated) disparity,
* ``E(gt)`` — the same effect computed from the ground-truth depth,
* ``R`` — the physical reference (``gt/<effect>_<id>.exr``), when the scene has one.

and the error is split into its parts::

    depth  = metric(E(gt),  E(refined))   what the depth error costs (needs only GT depth)
    model  = metric(R,      E(gt))        what the effect model costs (needs R)
    total  = metric(R,      E(refined))   what the user sees (needs R)

Each reference's ``noise_floor_db`` (the PSNR between two renders of the reference with
different seeds, from ``meta.json``) is reported beside every number: a model or total
PSNR near the floor is as good as the reference can tell.

The effects are called through the registry (:func:`reference.effects.render`, the thesis
model of each effect): a reference's parameters become the model's params dataclass
(:func:`reference.params.params_from_dict`), and a parameter the dataclass has no field for
is dropped with a note rather than failing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reference.errors import StereofxError

__all__ = ["EFFECTS", "available_effects", "EffectJob", "effect_jobs", "scored_effects", "star_strength",
           "run_effect", "gt_depth", "gt_disparity", "error_split", "default_params", "translate_params"]

#: the effects scored (the thesis model of each, :data:`reference.effects.MODELS`) -> which map
#: the registry gets besides the depth: the star sizes by disparity, so it is passed as given
EFFECTS: dict[str, str] = {"fog": "depth", "bokeh": "depth", "star": "disparity"}


def _check(effect: str) -> None:
    if effect not in EFFECTS:
        raise StereofxError(f"unknown effect {effect!r}; choose from {', '.join(EFFECTS)}")


def available_effects() -> dict[str, str]:
    """Effects whose implementation imports: ``{name: ""}``; missing ones map to the reason."""
    from reference.effects import model_of

    out = {}
    for name in EFFECTS:
        try:
            model_of(name, "thesis")
            out[name] = ""
        except (ImportError, StereofxError) as exc:
            out[name] = f"not available: {exc}"
    return out


@dataclass
class EffectJob:
    """One effect evaluation on a scene: parameters, and the reference image if any."""

    effect: str
    id: str
    params: dict
    reference_path: str | None = None
    noise_floor_db: float = float("nan")
    notes: list = field(default_factory=list)
    #: further references of the same parameters: ``{"analytic": path}`` for synth's noise-free
    #: fog twin (Koschmieder's law on the HDR image with exact ray distances)
    extra_references: dict = field(default_factory=dict)


def _floor(v) -> float:
    try:
        return float(v) if v is not None else float("nan")
    except (TypeError, ValueError):
        return float("nan")


def _finite_depth(scene):
    d = gt_depth(scene)
    f = d[np.isfinite(d)]
    return f if f.size else None


def default_params(effect: str, scene) -> dict:
    """Parameters for a scene without references, chosen from its own depth range (no tuning).

    fog: density so that transmittance is ½ at the median depth (``ρ = ln 2 / median``);
    bokeh: f/2 focused at the 25th-percentile depth (near subject, blurred background);
    star: the implementation's defaults (a 6-blade aperture) with the strength of
    :func:`star_strength`.
    """
    if effect == "star":
        s = star_strength(scene)
        return {} if s is None else {"strength": s}
    z = _finite_depth(scene)
    if effect == "fog":
        med = float(np.median(z)) if z is not None else 10.0
        return {"density_per_m": float(np.log(2.0) / max(med, 1e-6))}
    if effect == "bokeh":
        focus = float(np.percentile(z, 25)) if z is not None else None
        from reference.params import BokehParams, default_of

        p = {"f_number": default_of(BokehParams, "f_number")}
        if focus is not None:
            p["focus_depth_m"] = focus
        return p
    return {}


#: star size of a highlight at the highlights' median ground-truth disparity, as a fraction
#: of the image width (see :func:`star_strength`)
STAR_SIZE_FRAC = 0.08


def star_strength(scene) -> float | None:
    """``C_intensity`` for a benchmark star: a highlight at the median ground-truth disparity
    of the scene's highlights (the scene's median without any) gets a star
    :data:`STAR_SIZE_FRAC` of the image width across.

    The thesis' (5.32) star size is ``√(C_intensity)·d`` px, so with ``C_intensity = 1`` a
    160-px-wide scene (lamp disparities of 1–2 px) gets 1-px stars that change nothing; a
    size relative to the frame keeps the benchmark's stars alike at every resolution while
    each star still grows with its own (estimated) disparity.
    """
    try:
        d = gt_disparity(scene)
    except StereofxError:
        return None
    at = []
    try:
        from reference.highlights import find_highlights

        for h in find_highlights(scene.left):
            v = d[int(round(h.y)), int(round(h.x))]
            if np.isfinite(v) and v > 0:
                at.append(float(v))
    except (ImportError, StereofxError):
        pass
    f = np.asarray(at) if at else d[np.isfinite(d) & (d > 0)]
    if not f.size:
        return None
    return float((STAR_SIZE_FRAC * scene.left.shape[1] / float(np.median(f))) ** 2)


def scored_effects(scene, effects) -> list[str]:
    """The effects a scene is scored on: ``meta.json``'s ``"effects"`` list when it has one;
    for a synthetic scene (one with physical references) the effects it has references of —
    its family was built for them (no star without lamps); otherwise every one asked for."""
    meta = scene.meta or {}
    if meta.get("effects") is not None:
        allowed = set(meta["effects"])
        return [e for e in effects if e in allowed]
    refs = meta.get("references") or []
    if refs:
        have = {r.get("effect") for r in refs}
        return [e for e in effects if e in have]
    return list(effects)


def effect_jobs(scene, effects) -> list[EffectJob]:
    """The effect evaluations a scene supports: one per reference in ``meta.json``, else defaults.

    Only the effects of :func:`scored_effects` are evaluated. A scene without a physical
    reference gets a job with default parameters (only the depth part can be scored) and a
    note saying so.
    """
    refs = list((scene.meta or {}).get("references", []) or [])
    effects = scored_effects(scene, effects)

    def path_of(r):
        if r.get("file") and scene.path is not None:
            p = scene.path / r["file"]
            if p.exists():
                return str(p)
        stem = Path(str(r.get("file", ""))).stem or str(r.get("id", ""))
        return str(scene.references[stem]) if stem in scene.references else None

    jobs = []
    for effect in effects:
        mine = [r for r in refs if r.get("effect") == effect]
        if mine:
            for r in mine:
                path = path_of(r)
                params = dict(r.get("params", {}))
                if effect == "star" and "strength" not in params and star_strength(scene) is not None:
                    params["strength"] = star_strength(scene)  # the reference fixes the shape, not C_intensity
                job = EffectJob(effect, str(r.get("id", f"{effect}_{len(jobs)}")), params, path,
                                _floor(r.get("noise_floor_db")))
                if path is None:
                    job.notes.append(f"reference file {r.get('file')!r} missing: model/total not scored")
                for t in refs:
                    if t.get("twin_of") == r.get("id") and str(t.get("effect", "")).endswith("-analytic"):
                        tp = path_of(t)
                        if tp is not None:
                            job.extra_references["analytic"] = tp
                jobs.append(job)
        else:
            job = EffectJob(effect, "default", default_params(effect, scene))
            job.notes.append("no physical reference in this scene: only the depth part is scored")
            jobs.append(job)
    return jobs


def gt_depth(scene) -> np.ndarray:
    """Ground-truth z-depth (m): ``depth0.pfm`` when present, else from ``disp0GT.pfm`` via the camera.

    Unknown ground-truth disparities are filled by background interpolation first (an effect
    needs a dense map), as KITTI fills estimates before scoring.
    """
    from .disparity_metrics import interpolate_background

    if scene.depth is not None:
        d = np.array(scene.depth, dtype=np.float32)
        if d.ndim == 3:
            d = d[..., 0]
        return d
    if scene.disparity is None:
        raise StereofxError(f"scene {scene.name} has no ground-truth disparity or depth")
    return scene.camera.depth(interpolate_background(scene.disparity))


def gt_disparity(scene) -> np.ndarray:
    """Dense ground-truth disparity (background-interpolated)."""
    from .disparity_metrics import interpolate_background

    if scene.disparity is None:
        return scene.camera.disparity(scene.depth)
    return interpolate_background(scene.disparity)


#: reference parameters that describe how the reference was *rendered* and have no effect
#: keyword (consumed by :func:`translate_params` or meaningless for the 2-D effect)
_RENDER_ONLY = {"albedo", "medium_box_m", "fog_base_height_m", "camera_height_m", "height_falloff_per_m",
                "pixel_pitch_um", "psf_size", "wavelengths_nm"}


def translate_params(effect: str, params: dict, scene) -> tuple[dict, list]:
    """Map a reference's render parameters onto the effect function's keywords.

    fog: a height falloff ``k > 0`` becomes ``height_fog={"falloff_per_m": k,
    "camera_height_m", "h0_m": fog_base_height_m, "pitch_deg"}`` (pitch from the camera's
    forward vector in ``meta.json``, z up); bokeh: a cat's-eye spec passes through as ``cat_eye``;
    star: ``blades=n`` (and ``rotation_deg``) becomes ``texture="blades:n:rotation"`` (the physical
    pattern of that aperture).
    Returns ``(keywords, notes)``.
    """
    p = dict(params)
    notes = []
    if effect == "fog":
        k = float(p.get("height_falloff_per_m", 0.0) or 0.0)
        if k > 0:
            fwd = ((scene.meta or {}).get("camera") or {}).get("forward")
            pitch = math.degrees(math.asin(max(-1.0, min(1.0, float(fwd[2]))))) if fwd and len(fwd) == 3 else 0.0
            p["height_fog"] = {"falloff_per_m": k, "camera_height_m": float(p.get("camera_height_m", 1.6)),
                               "h0_m": float(p.get("fog_base_height_m", 0.0)), "pitch_deg": pitch}
    if effect == "star" and "blades" in p:
        # the reference's n-blade aperture → star's physical Fraunhofer texture of that aperture
        n, rot = int(p.pop("blades")), float(p.pop("rotation_deg", 0.0) or 0.0)
        p.setdefault("texture", f"blades:{n}:{rot:g}" if rot else f"blades:{n}")
        p.pop("f_number", None)  # the pattern's shape does not depend on it; its scale is star's own (6.6)
    for k in _RENDER_ONLY:
        p.pop(k, None)
    return p, notes


def run_effect(effect: str, scene, disparity, params: dict, *, seed: int = 0):
    """Apply ``effect`` to the scene's left image from ``disparity`` (px, dense) with ``params``.

    Returns ``(image, notes)``: linear float32 ``(M, N, 3)`` and a list of notes (dropped
    parameters). The scene's camera, matte (``alpha``, as ``[0, 1]``) and ``seed`` go to
    :func:`reference.effects.render` as the contract's inputs; the models that have no use
    for one ignore it.
    """
    from reference.effects import params_class, render
    from reference.params import params_from_dict

    _check(effect)
    disp = np.asarray(disparity, dtype=np.float32)
    z = scene.camera.depth(np.maximum(disp, 0.0) if scene.camera.doffs == 0 else disp)
    if not np.isfinite(z).all():
        # negative d + doffs (behind the camera) is invalid: treat as infinitely far
        z = np.where(np.isnan(z), np.inf, z).astype(np.float32)
    alpha = None
    if scene.alpha is not None:
        a = np.asarray(scene.alpha)
        alpha = (a.astype(np.float32) / float(np.iinfo(a.dtype).max)) if a.dtype.kind == "u" else a
    kw, notes = translate_params(effect, params, scene)
    if effect == "star":
        kw.pop("disparity", None)
    p, dropped = params_from_dict(params_class(effect, "thesis"), kw)
    out = render(effect, scene.left, z, model="thesis", camera=scene.camera, params=p, rng=seed, alpha=alpha,
                 disparity=disp if EFFECTS[effect] == "disparity" else None)
    notes += [f"parameter {k!r} not accepted by {effect}; dropped" for k in dropped]
    return out.image, notes


def error_split(effect_refined, effect_gt, reference=None, *, metrics=None, extra_references=None) -> dict:
    """``{"depth": {...}, "model": {...}, "total": {...}}`` of image metrics (see module doc).

    ``model`` and ``total`` are absent without a reference. Each entry of
    ``extra_references`` (``{name: image}``) adds ``model-<name>`` and ``total-<name>``.
    """
    from .image_metrics import IMAGE_METRICS, image_metrics

    metrics = IMAGE_METRICS if metrics is None else metrics
    out = {"depth": image_metrics(effect_gt, effect_refined, metrics=metrics)}
    if reference is not None:
        out["model"] = image_metrics(reference, effect_gt, metrics=metrics)
        out["total"] = image_metrics(reference, effect_refined, metrics=metrics)
    for name, img in (extra_references or {}).items():
        out[f"model-{name}"] = image_metrics(img, effect_gt, metrics=metrics)
        out[f"total-{name}"] = image_metrics(img, effect_refined, metrics=metrics)
    return out
