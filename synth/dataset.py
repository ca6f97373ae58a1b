"""Scene-folder writer and batches on Dask distributed.

:func:`generate_scene` renders one scene with all ground truth and references and writes
it with :func:`reference.io.write_scene` (+ ``gt/``); ``meta.json`` is written last with
``"complete": true``, so a folder without it is unfinished and is re-rendered. :func:`generate`
runs many scenes on a Dask cluster (a local one by default, or an existing scheduler)
and skips complete folders (resumable).
"""

from __future__ import annotations

import copy
import os
import time
import uuid
from pathlib import Path

import numpy as np

from reference.errors import StereofxError
from reference.params import BokehParams, PhysicalStarParams, default_of

__all__ = ["GENERATOR_VERSION", "generate_scene", "generate", "is_complete", "scene_name", "plan"]

GENERATOR_VERSION = "stereofx-synth 0.1.0"


def scene_name(family: str, seed: int) -> str:
    return f"{family}-{int(seed):05d}"


def is_complete(folder) -> bool:
    """True when ``folder`` holds a finished scene: ``meta.json`` with ``complete`` and every file it lists."""
    folder = Path(folder)
    meta = folder / "meta.json"
    if not meta.exists():
        return False
    try:
        import json

        m = json.loads(meta.read_text())
    except (OSError, ValueError):
        return False
    if not m.get("complete"):
        return False
    return all((folder / f).exists() for f in m.get("files", []))


def _exposure(hdr: np.ndarray, emitter_cov: np.ndarray, rule: dict | None = None) -> float:
    """Camera exposure from the non-emitter pixels of the left HDR image.

    ``{"rule": "percentile", "percentile": 99, "value": 0.9}`` (default; day scenes): that
    percentile of luminance maps to ``value``. ``{"rule": "key", "key": 0.1}`` (night
    scenes, exposed for the dark street as a photographer would): the log-average
    luminance maps to ``key`` (Reinhard et al. 2002), so lamps clip by a wide margin.
    """
    from reference.color import luminance

    rule = dict(rule or {})
    lum = luminance(hdr)
    m = emitter_cov < 0.01
    vals = lum[m] if m.any() else lum.ravel()
    if not vals.size:
        return 1.0
    if rule.get("rule", "percentile") == "key":
        ref = float(np.exp(np.mean(np.log(vals + 1e-6))))
        return float(rule.get("key", 0.1)) / ref if ref > 0 else 1.0
    ref = float(np.percentile(vals, float(rule.get("percentile", 99.0))))
    return float(rule.get("value", 0.9)) / ref if ref > 0 else 1.0


def _two_seeds(render, spp: int, seed: int, noise_floor: bool):
    """A stochastic reference as the mean of two half-``spp`` renders with different seeds;
    its noise floor is the PSNR between the two halves (8-bit sRGB), i.e. the floor at
    ``spp/2`` — the full reference is about 3 dB cleaner. Returns ``(image, floor_db)``."""
    from .references import psnr_8bit

    if not noise_floor or spp < 2:
        return render(spp, seed), None
    a = render(spp // 2, seed)
    b = render(spp - spp // 2, seed + 1000)
    return (0.5 * (a + b)).astype(np.float32), psnr_8bit(a, b)


def _write_ref(gt: Path, rid: str, image: np.ndarray, files: list) -> str:
    from reference.io import write_exr, write_image

    write_exr(gt / f"{rid}.exr", image)
    write_image(gt / f"{rid}.png", image)
    files += [f"gt/{rid}.exr", f"gt/{rid}.png"]
    return f"gt/{rid}.exr"


def generate_scene(folder, *, family: str, seed: int = 0, width: int = 320, height: int = 240, spp: int = 32,
                   references=None, noise_floor: bool = True, ss: int = 4, scene_options=None,
                   right_view: bool = False) -> dict:
    """Render one synthetic scene with all ground truth and references into ``folder``.

    Parameters
    ----------
    folder : path
        Output scene folder (created).
    family : str
        A family of :data:`synth.scenes.FAMILIES`.
    seed : int
        Layout and render seed; same arguments → identical files.
    width, height : int
        Image size (px).
    spp : int
        Samples per pixel of every radiance render (HDR pair and references).
    references : list of dict, optional
        ``{"id", "effect", "params"}`` specs; default: the family's list.
    noise_floor : bool
        Render every stochastic reference as two half-``spp`` renders with different seeds
        (the reference is their mean) and record the PSNR between the two 8-bit outputs as
        ``noise_floor_db`` (with ``noise_floor_spp``).
    ss : int
        Supersampling (``ss × ss`` rays per pixel) of the alpha matte and emitter pass.
    right_view : bool
        Also render every reference through the right camera (same parameters, same lens
        and focus, its own seeds) as ``gt/<id>_right.exr`` + ``.png``, recorded in the
        left reference's ``meta.json`` entry under ``"right"``, plus ``mask1nocc.png``
        (right pixels visible in the left view) and ``alpha1.png`` (the subject's matte in
        the right view). Off by default: it doubles the reference renders; the left-view
        files are the same either way.

    Returns
    -------
    dict
        The ``meta.json`` content plus per-pass ``timings_s`` (written to ``timings.json``).
    """
    from reference.io import write_scene

    from .ground_truth import coverage_passes, lights_in_view, occlusion_mask, scribbles_from_alpha, view_geometry
    from .references import bokeh_render, fit_air, fog_render, fog_twin, optical_depth, star_render
    from .render import load_scene, render_view
    from .scenes import build_scene

    from reference.progress import progress

    t_all = time.perf_counter()
    timings: dict = {}
    bar = progress(16, f"synth {family}-{seed}")

    def timed(name, fn, *a, **k):
        t0 = time.perf_counter()
        out = fn(*a, **k)
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - t0
        bar.update(1, name)
        return out

    folder = Path(folder)
    desc = timed("build", build_scene, family, seed=seed, width=width, height=height, **(scene_options or {}))
    ms = timed("load", load_scene, desc)
    rig = ms.rig
    cam = rig.camera()
    g0 = timed("gt_rays", view_geometry, ms, 0)
    g1 = timed("gt_rays", view_geometry, ms, 1)
    occ = timed("gt_rays", occlusion_mask, ms, g0)
    subject_ids = [ms.shape_index[s["name"]] for s in desc["shapes"] if s.get("subject") and s["name"] in ms.shape_index]
    cov = timed("gt_coverage", coverage_passes, ms, 0, ss=ss, subject_ids=subject_ids)
    hdr0 = timed("hdr", render_view, ms, 0, spp=spp, seed=seed)
    hdr1 = timed("hdr", render_view, ms, 1, spp=spp, seed=seed)
    samples = 2 * spp * width * height
    exposure = _exposure(hdr0, cov["emitter_coverage"], desc.get("exposure"))
    alpha = cov["alpha"] if subject_ids else None
    scribbles = scribbles_from_alpha(alpha) if alpha is not None else None
    lights = lights_in_view(ms, g0)
    if alpha is not None and (alpha >= 0.5).any():
        focus = float(np.mean(g0["z"][(alpha >= 0.5) & np.isfinite(g0["z"])]))
    else:
        zf = g0["z"][np.isfinite(g0["z"])]
        focus = float(np.median(zf)) if zf.size else 10.0
    finite = np.isfinite(g0["disparity"])
    ndisp = int(np.ceil(np.nanmax(g0["disparity"][finite]))) + 2 if finite.any() else 16
    files = ["im0.png", "im1.png", "calib.txt", "disp0GT.pfm", "mask0nocc.png", "disp1GT.pfm", "depth0.pfm",
             "hdr0.exr", "hdr1.exr", "lights.json"]
    if alpha is not None:
        files += ["alpha0.png", "scribbles0.png"]
    cov1 = None
    if right_view:
        from reference.io import write_mask

        cov1 = timed("gt_coverage", coverage_passes, ms, 1, ss=ss, subject_ids=subject_ids)
        folder.mkdir(parents=True, exist_ok=True)
        write_mask(folder / "mask1nocc.png", occlusion_mask(ms, g1, view_from=1))
        files.append("mask1nocc.png")
        if alpha is not None:
            write_mask(folder / "alpha1.png", cov1["alpha"], bit_depth=16)
            files.append("alpha1.png")
    if (folder / "meta.json").exists():  # a stale meta from an unfinished run must not mark it complete
        (folder / "meta.json").unlink()
    timed("write", write_scene, folder, left=exposure * hdr0, right=exposure * hdr1, camera=cam, ndisp=ndisp,
          disparity=g0["disparity"], mask_nocc=occ, disparity_right=g1["disparity"], depth=g0["z"],
          hdr_left=hdr0, hdr_right=hdr1, alpha=alpha, scribbles=scribbles, lights=lights, meta=None)
    gt = folder / "gt"
    gt.mkdir(exist_ok=True)
    refs_out = []
    clear = exposure * hdr0
    specs = copy.deepcopy(desc["references"] if references is None else references)
    t_pix = None
    for spec in specs:
        rid, effect = spec["id"], spec["effect"]
        params = dict(spec.get("params", {}))
        rseed = seed * 7 + 1 + len(refs_out)
        if effect == "fog":
            fogp = dict(desc["fog"])
            fogp.update(params)
            img, floor = _two_seeds(lambda n, sd: exposure * timed("fog", fog_render, desc, fogp, spp=n, seed=sd),
                                    spp, rseed, noise_floor)
            samples += spp * width * height
            if t_pix is None:
                t_pix = np.where(g0["hit"], np.linalg.norm(g0["p"] - rig.centre(0), axis=-1), np.inf)
            tau = np.exp(-optical_depth(fogp, rig.centre(0), g0["directions"].reshape(-1, 3),
                                        t_pix.ravel())).reshape(g0["z"].shape).astype(np.float32)
            air = fit_air(img, clear, tau, valid=(clear.max(axis=-1) < 1.0) & (cov["emitter_coverage"] == 0))
            fparams = {"density_per_m": float(fogp["density_per_m"]), "albedo": float(fogp["albedo"]),
                       "height_falloff_per_m": float(fogp.get("height_falloff_per_m", 0.0)),
                       "fog_base_height_m": float(fogp.get("fog_base_height_m", 0.0)),
                       "air": [float(a) for a in air], "omega": 0.0, "distance": "ray",
                       "medium_box_m": fogp["box"], "camera_height_m": float(rig.centre(0)[2])}
            refs_out.append({"id": rid, "effect": "fog", "file": _write_ref(gt, rid, img, files), "params": fparams,
                             "noise_floor_db": floor, "noise_floor_spp": spp // 2, "spp": spp,
                             "renderer": "mitsuba volpath"})
            if right_view:
                img1, floor1 = _two_seeds(lambda n, sd: exposure * timed("fog", fog_render, desc, fogp, spp=n, seed=sd,
                                                                         view=1), spp, rseed + 500, noise_floor)
                samples += spp * width * height
                refs_out[-1]["right"] = {"file": _write_ref(gt, f"{rid}_right", img1, files),
                                         "noise_floor_db": floor1, "noise_floor_spp": spp // 2}
            twin_id = rid.replace("fog", "fogtwin", 1)
            twin = fog_twin(clear, tau, air)
            refs_out.append({"id": twin_id, "effect": "fog-analytic", "file": _write_ref(gt, twin_id, twin, files),
                             "params": fparams, "noise_floor_db": None, "spp": spp, "twin_of": rid,
                             "renderer": "Koschmieder on hdr0, exact ray distance"})
        elif effect == "bokeh":
            bp = {"f_number": default_of(BokehParams, "f_number"), "focus_depth_m": focus,
                  "focal_length_mm": rig.focal_length_mm,
                  "sensor_width_mm": rig.sensor_width_mm, "aperture": "circle", "cat_eye": None}
            bp.update(params)
            if bp["cat_eye"]:
                ce = dict(bp["cat_eye"])
                f_m = rig.focal_length_mm / 1000.0
                radius = 0.5 * (f_m / bp["f_number"]) * bp["focus_depth_m"] / (bp["focus_depth_m"] - f_m)
                # offset of the secondary disc in units of the pupil diameter, per unit tan θ
                ce["offset_per_tan_theta"] = float(ce["stop_distance_mm"] / 1000.0 / (2 * radius))
                bp["cat_eye"] = ce
            img, floor = _two_seeds(lambda n, sd: exposure * timed("bokeh", bokeh_render, ms, bp, spp=n, seed=sd),
                                    spp, rseed, noise_floor)
            samples += spp * width * height
            refs_out.append({"id": rid, "effect": "bokeh", "file": _write_ref(gt, rid, img, files), "params": bp,
                             "noise_floor_db": floor, "noise_floor_spp": spp // 2, "spp": spp,
                             "renderer": "mitsuba path, thin lens (synth.render)"})
            if right_view:  # the same lens focused at the same distance on the right camera
                img1, floor1 = _two_seeds(lambda n, sd: exposure * timed("bokeh", bokeh_render, ms, bp, spp=n, seed=sd,
                                                                         view=1), spp, rseed + 500, noise_floor)
                samples += spp * width * height
                refs_out[-1]["right"] = {"file": _write_ref(gt, f"{rid}_right", img1, files),
                                         "noise_floor_db": floor1, "noise_floor_spp": spp // 2}
        elif effect == "star":
            sp = {**{k: default_of(PhysicalStarParams, k) for k in ("blades", "f_number", "rotation_deg")},
                  "pixel_pitch_um": rig.pixel_pitch_um}
            sp.update(params)
            psf_size = int(sp.pop("psf_size", max(15, (width // 8) | 1)))
            img = timed("star", star_render, clear, exposure * cov["emitted"], sp,
                        pixel_pitch_um=float(sp["pixel_pitch_um"]), psf_size=psf_size)
            sp["psf_size"] = psf_size
            sp["wavelengths_nm"] = "reference.diffraction default"
            refs_out.append({"id": rid, "effect": "star", "file": _write_ref(gt, rid, img, files), "params": sp,
                             "noise_floor_db": None, "spp": spp,
                             "renderer": "hdr0 with its emitter pass convolved with reference.diffraction.star_psf"})
            if right_view:
                img1 = timed("star", star_render, exposure * hdr1, exposure * cov1["emitted"], sp,
                             pixel_pitch_um=float(sp["pixel_pitch_um"]), psf_size=psf_size)
                refs_out[-1]["right"] = {"file": _write_ref(gt, f"{rid}_right", img1, files), "noise_floor_db": None}
        else:
            raise StereofxError(f"reference {rid!r}: unknown effect {effect!r} (fog, bokeh, star)")
    from .variants import current_variant
    from reference.io import write_json

    timings["total"] = time.perf_counter() - t_all
    meta = {
        "generator": GENERATOR_VERSION, "family": family, "seed": int(seed), "variant": current_variant(),
        "size": [int(width), int(height)], "spp": int(spp),
        "camera": {"sensor_width_mm": rig.sensor_width_mm, "focal_length_mm": rig.focal_length_mm,
                   "exposure": float(exposure), "baseline_m": rig.baseline_m, "focal_px": rig.focal_px,
                   "position_m": [float(v) for v in rig.centre(0)], "forward": [float(v) for v in rig.forward],
                   "pixel_pitch_um": rig.pixel_pitch_um},
        "units": {"hdr": "linear radiance before exposure", "gt": "exposed linear (1.0 = clip)",
                  "depth": "z along the optical axis, m, +inf sky", "disparity": "px, x_right = x_left - d"},
        "focus_depth_m": focus, "subject": [s["name"] for s in desc["shapes"] if s.get("subject")],
        "references": refs_out, "samples": int(samples), "files": files + ["timings.json"], "complete": True,
    }
    if scene_options:
        meta["scene_options"] = dict(scene_options)  # build_scene(family, seed=…, **these) rebuilds the scene
    if "plane_depths_m" in desc:
        meta["plane_depths_m"] = [float(z) for z in desc["plane_depths_m"]]
    # timings vary from run to run: kept out of meta.json so same seed → identical meta.json
    write_json(folder / "timings.json", {"timings_s": {k: round(v, 4) for k, v in timings.items()},
                                         "samples": int(samples), "variant": current_variant()})
    write_json(folder / "meta.json", meta)
    bar.update(bar.total, "done")
    bar.close()
    meta["timings_s"] = timings
    return meta


# ----------------------------------------------------------------------------- batches
def plan(families, count: int, seed: int = 0) -> list:
    """``[(family, seed), …]``: ``count`` scenes cycling through ``families``, seeds ``seed, seed+1, …``."""
    fams = list(families)
    if not fams:
        raise StereofxError("families must name at least one scene family")
    from .scenes import FAMILIES

    for f in fams:
        if f not in FAMILIES:
            raise StereofxError(f"unknown scene family {f!r}; choose from {', '.join(FAMILIES)}")
    if int(count) < 1:
        raise StereofxError(f"count must be ≥ 1, got {count}")
    return [(fams[i % len(fams)], int(seed) + i) for i in range(int(count))]


def _task(folder: str, family: str, seed: int, width: int, height: int, spp: int, noise_floor: bool,
          scene_options: dict | None = None) -> dict:
    os.environ.setdefault("STEREOFX_QUIET", "1")
    t0 = time.perf_counter()
    meta = generate_scene(folder, family=family, seed=seed, width=width, height=height, spp=spp,
                          noise_floor=noise_floor, scene_options=scene_options)
    return {"folder": folder, "status": "rendered", "seconds": time.perf_counter() - t0,
            "samples": meta["samples"], "variant": meta["variant"], "pid": os.getpid()}


def generate(out, *, families=("planes", "landscape", "portrait", "night_street"), count: int = 4,
             width: int = 320, height: int = 240, spp: int = 32, seed: int = 0, scheduler: str | None = None,
             workers: int = 1, noise_floor: bool = True, connect_timeout_s: float = 20.0,
             scene_options: dict | None = None, family_spp: dict | None = None) -> list:
    """Render a batch of scenes into ``out/<family>-<seed>/`` on Dask distributed.

    ``scene_options`` maps a family to the options of its builder (e.g.
    ``{"night_street": {"lens": "tele"}}``), ``family_spp`` a family to its own spp.

    A local cluster (``workers`` processes, one thread each: each render already uses all
    cores through drjit) unless ``scheduler`` gives the address of a running one
    (``tcp://host:port``). Complete folders are skipped, so an interrupted batch resumes.

    Returns
    -------
    list of dict
        One per scene: ``folder``, ``status`` (``"rendered"``/``"skipped"``), ``seconds``.
    """
    from reference.progress import progress

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = plan(families, count, seed)
    results, todo = [], []
    for fam, s in jobs:
        folder = out / scene_name(fam, s)
        if is_complete(folder):
            results.append({"folder": str(folder), "status": "skipped", "seconds": 0.0})
        else:
            todo.append((str(folder), fam, s))
    if not todo:
        return results
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=f"{float(connect_timeout_s)}s")
            except OSError as exc:
                raise StereofxError(f"cannot reach Dask scheduler {scheduler!r}: {exc}") from None
        else:
            cluster = LocalCluster(n_workers=max(1, int(workers)), threads_per_worker=1, processes=True,
                                   dashboard_address=":0")
            client = Client(cluster)
        with client:
            opts, fspp = dict(scene_options or {}), dict(family_spp or {})
            futures = [client.submit(_task, f, fam, s, int(width), int(height), int(fspp.get(fam, spp)),
                                     bool(noise_floor), opts.get(fam),
                                     key=f"synth-{Path(f).name}-{width}x{height}-{spp}-{uuid.uuid4().hex[:8]}",
                                     pure=False)
                       for f, fam, s in todo]
            with progress(len(futures), "synth") as bar:
                for fut in as_completed(futures):
                    res = fut.result()
                    results.append(res)
                    bar.update(1, Path(res["folder"]).name)
    finally:
        if cluster is not None:
            cluster.close()
    return sorted(results, key=lambda r: r["folder"])
