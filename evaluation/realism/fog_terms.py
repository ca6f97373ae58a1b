"""Where the physical fog loses with estimated depth: its error split into the model's terms.

The physical fog is ``out = T·I·r + L_in`` (transmittance ``T``, the surfaces' irradiance ratio ``r``,
in-scattered light ``L_in``; :mod:`reference.fog.physical`). Rendered once on the scene's exact depth
and once on the depth its command computes from the pair (the default matcher, then
``DEFAULT_REFINE["fog-physical"]``), each term of the exact render is put in turn into the
estimated one (and each term of the estimated one into the exact render), and so are the exact
depth's surface normals (which ``r`` reads) — over the whole frame, the far half and the near half of
the exact depth (split at the geometric mean of its 5th and 95th percentiles). The PSNR of each
composite against the reference says how much of the loss each term carries. The swapped rows are
bare composites (no unmixing at the sky's edge, no glow): compare them with the ``(T·I·r + L_in)`` rows.

:func:`physical_term_split` does one scene folder; ``benchmarks/fog_terms.py`` runs it on many and
writes the table (benchmarks/results/realism_fog_fast.md, seventh pass).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["physical_term_split", "TERM_ROWS", "LIGHT_ROWS"]

#: the rows of :func:`physical_term_split`, in order
TERM_ROWS = ("exact depth", "own depth", "exact (T·I·r + L_in)", "own (T·I·r + L_in)",
             "own + exact T", "own + exact r", "own + exact L_in",
             "exact + own T", "exact + own r", "exact + own L_in",
             "own + exact normals", "own + exact normals (far)", "own + exact normals (near)")

#: the rows ``light=True`` adds: the exact depth with the light estimated from the image (NaN where refused)
LIGHT_ROWS = ("exact depth, auto sky radiance", "exact depth, auto sun", "exact depth, auto sun and sky")

_PREPARED = ("camera_height_m", "pitch_deg", "roll_deg")
_LIGHT_KEYS = {"exact depth, auto sky radiance": ("sky_radiance",), "exact depth, auto sun": ("sun", "sun_irradiance"),
               "exact depth, auto sun and sky": ("sun", "sun_irradiance", "sky_radiance")}


def physical_term_split(folder, *, refine: str | None = None, depth=None, light: bool = False) -> list[dict]:
    """Rows ``{scene, family, reference, row, psnr_db}`` (``row`` in :data:`TERM_ROWS`) for every fog
    reference of one synth scene folder (:func:`synth.dataset.generate_scene`'s layout) that has a
    right image.

    "own" depth: the default matcher's on the scene's 8-bit pair refined with ``refine`` (a
    :data:`reference.refine.REFINERS` name; default ``DEFAULT_REFINE["fog-physical"]``, what
    ``stereofx fog --model physical`` does, its normals as uncertain as the matcher's precision), or
    ``depth`` (metres, ``+inf`` sky) when given (taken as exact, as the command takes a ``--disparity``).
    ``light=True`` adds :data:`LIGHT_ROWS`: the scene's true sun or sky (or both) replaced by the
    estimate from the image (``"auto"``, as ``--sun auto`` / ``--sky-radiance auto``)."""
    import json

    from reference.effects import prepare
    from reference.errors import StereofxError
    from reference.io import read_scene
    from reference.params import DEFAULT_REFINE, PhysicalFogParams
    from reference.pipeline import fog_refine_options
    from reference.stereo import SUBPIXEL_PRECISION_PX

    from . import RealismContext, psnr_8bit
    from .fog import physical_params

    folder = Path(folder)
    meta = json.loads((folder / "meta.json").read_text())
    ctx = RealismContext(folder=folder, meta=meta, family=meta["family"])
    ctx.scene = scene = read_scene(folder)
    if scene.right is None:
        raise StereofxError(f"{folder}: the term split needs the scene's right image")
    cam, clear, z_exact = scene.camera, ctx.clear_hdr(), ctx.gt_depth()
    zl = np.log(np.where(np.isfinite(z_exact), z_exact, np.nanmax(np.where(np.isfinite(z_exact), z_exact, 0)) * 10))
    far = (z_exact > np.exp(0.5 * (np.percentile(zl, 5) + np.percentile(zl, 95)))).ravel()
    rows = []
    for ref in ctx.references("fog"):
        R = ctx.reference(ref["id"])
        pk = physical_params(ref["params"], ctx.desc(), ctx.exposure)
        kw = {k: v for k, v in pk.items() if k not in _PREPARED}
        pre = {k: pk[k] for k in _PREPARED if k in pk}
        if depth is not None:
            z_own = np.asarray(depth, np.float32)
            if z_own.shape != z_exact.shape:
                raise StereofxError(f"depth is {z_own.shape} but the scene is {z_exact.shape}")
        else:
            name = refine or DEFAULT_REFINE["fog-physical"]
            opts = fog_refine_options(cam, pk["density_per_m"]) if name == "fog-transmittance" else None
            z_own = ctx.estimated_depth(refine=name, refine_options=opts)

        def scene_of(z, normals=None, mask=None, estimated=False):
            # the registry's prepared physical fog; its engine is the model's prepared scene. An estimated
            # depth is marked as the command marks it (its normals a distribution); exact normals put
            # in it are sharp again
            p = PhysicalFogParams(**pre, depth_precision_px=SUBPIXEL_PRECISION_PX if estimated else None)
            s = prepare("fog", clear, z, model="physical", camera=cam, params=p).engine
            if normals is not None:
                s.nw = s.nw.copy()
                s.nw[mask] = normals[mask]
                if s.spread is not None:
                    s.spread = s.spread.copy()
                    s.spread[mask] = 1.0
            return s

        exact = scene_of(z_exact)
        img_e, info_e = exact.render(**kw, return_info=True)
        img_o, info_o = scene_of(z_own, estimated=depth is None).render(**kw, return_info=True)
        terms_e = [info_e[k] for k in ("transmittance", "irradiance_ratio", "inscatter")]
        terms_o = [info_o[k] for k in ("transmittance", "irradiance_ratio", "inscatter")]

        def mix(terms):  # out = T·I·r + L_in, as the model composites
            T, r, L = terms
            return np.maximum(T[..., None] * clear * r + L, 0.0)

        images = {"exact depth": img_e, "own depth": img_o, "exact (T·I·r + L_in)": mix(terms_e),
                  "own (T·I·r + L_in)": mix(terms_o)}
        for i, t in enumerate(("T", "r", "L_in")):
            images[f"own + exact {t}"] = mix([terms_e[j] if j == i else terms_o[j] for j in range(3)])
            images[f"exact + own {t}"] = mix([terms_o[j] if j == i else terms_e[j] for j in range(3)])
        for label, mask in (("", np.ones_like(far)), (" (far)", far), (" (near)", ~far)):
            images[f"own + exact normals{label}"] = scene_of(z_own, exact.nw, mask, estimated=depth is None).render(**kw)
        if light:
            for row, keys in _LIGHT_KEYS.items():
                try:
                    images[row] = scene_of(z_exact).render(**{k: v for k, v in kw.items() if k not in keys})
                except StereofxError:  # nothing to estimate it from
                    images[row] = None
        for row in TERM_ROWS + (LIGHT_ROWS if light else ()):
            rows.append({"scene": folder.name, "family": meta["family"], "reference": ref["id"], "row": row,
                         "psnr_db": float("nan") if images[row] is None else float(psnr_8bit(R, images[row]))})
    return rows
