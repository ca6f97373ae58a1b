"""Mitsuba passes: scene conversion, radiance renders through our own camera model, GT rays.

All camera rays are generated here (pinhole, thin lens with a circular or textured
aperture, optional secondary stop for cat-eye vignetting) and handed to the Mitsuba
integrator's ``sample``; pixel values are box-filtered means over ``spp`` jittered rays,
reduced in numpy (deterministic for a seed). A plain :func:`mitsuba.render` of the same
scene (:func:`render_plain`) is kept for cross-checks and the benchmark baseline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from reference.errors import StereofxError

from .rig import Rig
from .variants import choose_variant

__all__ = ["MitsubaScene", "load_scene", "render_view", "render_plain", "cast_rays", "Lens", "aperture_samples", "SAMPLERS"]


def _mi():
    choose_variant()
    import drjit as dr
    import mitsuba as mi

    return mi, dr


def _is_scalar(mi) -> bool:
    return mi.variant().startswith("scalar")


# ----------------------------------------------------------------------------- conversion
def _texture(mi, value):
    if isinstance(value, np.ndarray):
        return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(value, dtype=np.float32)),
                "raw": True, "filter_type": "bilinear", "wrap_mode": "repeat"}
    return {"type": "rgb", "value": [float(c) for c in value]}


def _bsdf(mi, material):
    kind = material.get("type", "diffuse")
    if kind != "diffuse":
        raise StereofxError(f"unknown material type {kind!r} (only 'diffuse')")
    refl = material["texture"] if "texture" in material else material.get("color", (0.5, 0.5, 0.5))
    return {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": _texture(mi, refl)}}


def _mesh(mi, dr, shape, props_extra):
    V, F, UV = shape["vertices"], shape["faces"], shape.get("uv")
    props = mi.Properties()
    for k, v in props_extra.items():
        props[k] = v
    m = mi.Mesh(shape["name"], len(V), len(F), props, has_vertex_texcoords=UV is not None)
    p = mi.traverse(m)
    # flat buffers, built with the parameter's own array type (JIT or scalar variants alike)
    p["vertex_positions"] = type(p["vertex_positions"])(np.ascontiguousarray(V, dtype=np.float32).ravel())
    p["faces"] = type(p["faces"])(np.ascontiguousarray(F, dtype=np.uint32).ravel())
    if UV is not None:
        p["vertex_texcoords"] = type(p["vertex_texcoords"])(np.ascontiguousarray(UV, dtype=np.float32).ravel())
    p.update()
    return m


def _fog_medium(mi, fog: dict):
    """Homogeneous (``height_falloff_per_m == 0``) or height-varying medium for ``fog``."""
    sigma = float(fog["density_per_m"])
    albedo = float(fog.get("albedo", 0.8))
    falloff = float(fog.get("height_falloff_per_m", 0.0))
    if falloff <= 0:
        return mi.load_dict({"type": "homogeneous", "sigma_t": sigma, "albedo": albedo, "sample_emitters": True})
    lo, hi = np.asarray(fog["box"], np.float64)
    heights, density = height_profile(fog)
    grid = np.repeat(np.repeat(density[:, None, None, None], 2, axis=1), 2, axis=2).astype(np.float32)
    to_world = mi.ScalarTransform4f().translate(lo.tolist()).scale((hi - lo).tolist())
    vol = {"type": "gridvolume", "grid": mi.VolumeGrid(grid), "filter_type": "trilinear", "to_world": to_world}
    return mi.load_dict({"type": "heterogeneous", "sigma_t": vol, "scale": sigma, "albedo": albedo,
                         "sample_emitters": True})


GRID_Z = 256
#: the height profile is held constant more than this far below ``fog_base_height_m``
#: (keeps the medium's majorant, hence the render time, bounded; only rays that go that
#: far below the base — under the terrain in our scenes — see the difference)
CLAMP_BELOW_M = 10.0


def height_profile(fog: dict, n: int = GRID_Z):
    """Node heights (voxel centres, m) and relative density of the height-varying fog grid.

    Density relative to ``density_per_m`` is ``exp(−falloff·(h − fog_base_height_m))``
    (as :class:`reference.fog.HeightFog` has it), held constant below
    ``fog_base_height_m − CLAMP_BELOW_M``; the medium's grid stores it at ``n`` voxel centres
    ``zmin + (k + ½)·(zmax − zmin)/n`` with trilinear interpolation (clamped beyond the
    end nodes), exactly what :func:`synth.references.optical_depth` integrates.
    """
    lo, hi = np.asarray(fog["box"], np.float64)
    h = lo[2] + (np.arange(n) + 0.5) / n * (hi[2] - lo[2])
    base = float(fog.get("fog_base_height_m", 0.0))
    fall = float(fog.get("height_falloff_per_m", 0.0))
    return h, np.exp(-fall * (np.maximum(h, base - CLAMP_BELOW_M) - base))


@dataclass
class MitsubaScene:
    """A loaded Mitsuba scene with what the passes need."""

    desc: dict
    rig: Rig
    scene: object
    medium: object = None
    fog: dict | None = None
    shape_index: dict = field(default_factory=dict)  # shape name -> pointer id
    variant: str = ""


def load_scene(desc: dict, *, fog: dict | None = None, integrator: str | None = None, max_depth: int = 4,
               emitters_only: bool = False) -> MitsubaScene:
    """Turn a scene description into a Mitsuba scene.

    Parameters
    ----------
    desc : dict
        From :func:`synth.scenes.build_scene`.
    fog : dict, optional
        Fog parameters (``density_per_m``, ``albedo``, ``height_falloff_per_m``,
        ``fog_base_height_m``, ``box``); the medium fills ``box`` (a null-BSDF cube with the
        medium inside) and the camera rays start in it (the "sensor carries the medium":
        without that the fog would be silently ignored).
    integrator : str
        ``"path"`` (default without fog) or ``"volpath"`` (default with fog).
    """
    mi, dr = _mi()
    rig = Rig(**desc["rig"])
    d = {"type": "scene"}
    env = desc.get("environment", (0, 0, 0))
    if any(float(c) > 0 for c in env):
        d["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": [float(c) for c in env]}}
    sun = desc.get("sun")
    if sun:
        d["sun"] = {"type": "directional", "direction": [float(c) for c in sun["direction"]],
                    "irradiance": {"type": "rgb", "value": [float(c) for c in sun["irradiance"]]}}
    # next-event estimation picks an emitter with probability ∝ sampling_weight: weight the
    # spherical lamps by their power (radiance · area), the dim night sky hardly at all
    lamp_w = {s["name"]: float(np.mean(s["emission"])) * s["radius"] ** 2 for s in desc["shapes"]
              if s["kind"] == "sphere" and s.get("emission") is not None}
    mean_w = float(np.mean(list(lamp_w.values()))) if lamp_w else 1.0
    if lamp_w and "sky" in d:
        d["sky"]["sampling_weight"] = 0.02
    for s in desc["shapes"]:
        extra = {}
        em = s.get("emission")
        if emitters_only and em is None:
            continue
        if em is not None:
            ed = {"type": "area", "radiance": _texture(mi, em)}
            if s["name"] in lamp_w:
                ed["sampling_weight"] = max(lamp_w[s["name"]] / mean_w, 1e-3)
            extra["emitter"] = mi.load_dict(ed)
        extra["bsdf"] = mi.load_dict(_bsdf(mi, s["material"]))
        if s["kind"] == "mesh":
            d[s["name"]] = _mesh(mi, dr, s, extra)
        elif s["kind"] == "sphere":
            sd = {"type": "sphere", "center": s["center"], "radius": s["radius"]}
            sd.update(extra)
            d[s["name"]] = sd
        else:
            raise StereofxError(f"shape {s['name']!r}: unknown kind {s['kind']!r}")
    medium = None
    if fog is not None:
        lo, hi = np.asarray(fog["box"], np.float64)
        for view in (0, 1):
            if not np.all((rig.centre(view) > lo) & (rig.centre(view) < hi)):
                raise StereofxError(f"fog box {fog['box']} must contain both cameras "
                                    f"(camera {view} is at {rig.centre(view).round(3).tolist()})")
        medium = _fog_medium(mi, fog)
        d["fogbox"] = {"type": "cube", "bsdf": {"type": "null"}, "interior": medium,
                       "to_world": mi.ScalarTransform4f().translate(((lo + hi) / 2).tolist()).scale(((hi - lo) / 2).tolist())}
    integ = integrator or ("volpath" if fog is not None else "path")
    d["integrator"] = {"type": integ, "max_depth": int(max_depth)}
    c = rig.centre(0)
    sensor = {"type": "perspective", "fov": rig.fov_x_deg, "fov_axis": "x", "near_clip": 0.01,
              "to_world": mi.ScalarTransform4f().look_at(origin=c.tolist(), target=(c + rig.forward).tolist(),
                                                         up=rig.up.tolist()),
              "film": {"type": "hdrfilm", "width": int(rig.width), "height": int(rig.height),
                       "rfilter": {"type": "box"}, "pixel_format": "rgb"},
              "sampler": {"type": "independent", "sample_count": 4}}
    if medium is not None:
        sensor["medium"] = medium
    d["sensor"] = sensor
    scene = mi.load_dict(d)
    index = {}
    for k, sh in enumerate(scene.shapes()):
        if _is_scalar(mi):
            index[sh.id()] = k + 1  # cast_rays numbers shapes by their position in scene.shapes()
        else:
            pid = dr.reinterpret_array(mi.UInt32, mi.ShapePtr(sh))
            index[sh.id()] = int(np.asarray(pid).ravel()[0])
    return MitsubaScene(desc=desc, rig=rig, scene=scene, medium=medium, fog=fog, shape_index=index,
                        variant=mi.variant())


# ----------------------------------------------------------------------------- lens
@dataclass(frozen=True)
class Lens:
    """A thin lens for :func:`render_view`.

    ``radius_m`` is the entrance-pupil radius, ``focus_m`` the focused z-distance.
    ``samples`` is ``None`` for a circular aperture (exact disc sampling) or a ``(K, 2)``
    table of points in the unit square ``[-1, 1]²`` drawn from an aperture texture (x
    right, y down in the image). ``stop`` is ``(distance_m, radius_m)`` of a secondary stop
    in front of the lens (cat-eye vignetting) or ``None``.
    """

    radius_m: float
    focus_m: float
    samples: np.ndarray | None = None
    stop: tuple | None = None


def aperture_samples(texture: np.ndarray, *, count: int = 65536, seed: int = 0) -> np.ndarray:
    """Points distributed ∝ an aperture transmission texture ``(S, S)`` in ``[0, 1]``.

    Returns ``(count, 2)`` float32 in ``[-1, 1]²``: column → x (right), row → y (down).
    """
    t = np.asarray(texture, np.float64)
    if t.ndim != 2 or t.shape[0] != t.shape[1] or not np.isfinite(t).all() or t.min() < 0 or t.sum() <= 0:
        raise StereofxError(f"aperture texture must be a square (S, S) array in [0, 1] with some light, got {t.shape}")
    rng = np.random.default_rng(seed)
    p = (t / t.sum()).ravel()
    idx = rng.choice(p.size, size=count, p=p)
    s = t.shape[0]
    rows, cols = np.divmod(idx, s)
    x = (cols + rng.random(count)) / s * 2 - 1
    y = (rows + rng.random(count)) / s * 2 - 1
    return np.stack([x, y], -1).astype(np.float32)


# ----------------------------------------------------------------------------- radiance
#: Mitsuba samplers :func:`render_view` accepts. ``ldsampler`` (Kollig & Keller's padded
#: (0,2)-sequences) stratifies every dimension — pixel, lens point, emitter choice, BSDF —
#: per pixel: at the same spp its renders are 5–10 dB cleaner than ``independent`` on the
#: daylight families and ~3 dB on night streets, where choosing one of ~15 lamps per path
#: dominates the noise (benchmarks/results/sampler.md). Both are unbiased.
SAMPLERS = ("ldsampler", "independent")


def _wavefront_spp(spp: int, limit: int) -> int:
    """Samples per pixel in one wavefront: the largest power of two ≤ ``limit`` dividing ``spp``
    (stratified samplers need the pass offsets to be whole multiples of it)."""
    k = 1
    while k * 2 <= limit and spp % (k * 2) == 0:
        k *= 2
    return k


def render_view(ms: MitsubaScene, view: int = 0, *, spp: int = 16, seed: int = 0, lens: Lens | None = None,
                chunk: int = 1 << 20, sampler: str = "ldsampler") -> np.ndarray:
    """Render the left (``view=0``) or right (``view=1``) camera image, linear radiance.

    Rays: pixel jitter uniform over the pixel (box filter); with ``lens`` a lens point
    uniform over the aperture and the ray through the in-focus point at ``lens.focus_m``;
    rays blocked by the secondary stop carry zero. Same ``seed`` → identical image.
    ``sampler`` (one of :data:`SAMPLERS`) draws every random number of a pixel's ``spp``
    paths from one per-pixel scrambled sequence, so the samples of a pixel stay stratified
    across the passes the image is split into.

    Returns
    -------
    ndarray float32 ``(M, N, 3)``
    """
    mi, dr = _mi()
    rig = ms.rig
    w, h = int(rig.width), int(rig.height)
    spp = int(spp)
    if spp < 1:
        raise StereofxError(f"spp must be ≥ 1, got {spp}")
    if sampler not in SAMPLERS:
        raise StereofxError(f"unknown sampler {sampler!r}; choose from {', '.join(SAMPLERS)}")
    if _is_scalar(mi):
        return _render_view_scalar(mi, ms, view, spp=spp, seed=seed, lens=lens)
    npix = w * h
    limit = max(1, min(spp, chunk // npix)) if npix < chunk else 1
    per = limit if sampler == "independent" else _wavefront_spp(spp, limit)
    rows_per = h if npix * per <= chunk or per > 1 else max(1, chunk // w)
    acc = np.zeros((h * w, 3), np.float64)
    c = rig.centre(view)
    fwd, right, up = rig.forward, rig.right, rig.up
    f = rig.focal_px
    table = None
    if lens is not None and lens.samples is not None:
        table = mi.Point2f(np.ascontiguousarray(np.asarray(lens.samples, np.float32).T))
    integ = ms.scene.integrator()
    passes = []
    done = 0
    while done < spp:
        k = min(per, spp - done)
        for r0 in range(0, h, rows_per):
            passes.append((done, k, r0, min(h, r0 + rows_per)))
        done += k
    base_seed = (int(seed) * 1000003 + view * 104729) & 0x7FFFFFFF
    for pi, (s0, k, r0, r1) in enumerate(passes):
        n = (r1 - r0) * w * k
        if sampler == "independent":
            smp = mi.load_dict({"type": "independent"})
            smp.seed(dr.opaque(mi.UInt32, (base_seed + pi * 7919) & 0x7FFFFFFF), n)
        else:
            # one scrambled sequence per pixel (seeded by its global index), sample s0.. of it
            count = 4  # ldsampler sequences come in powers of four; the first spp points are used
            while count < spp:
                count *= 4
            smp = mi.load_dict({"type": sampler, "sample_count": count, "seed": base_seed})
            smp.set_samples_per_wavefront(k)
            smp.seed(r0 * w * k, n)
            for _ in range(s0 // k):
                smp.advance()
        idx = dr.arange(mi.UInt32, n)
        pix = idx // k
        px = mi.Float(pix % w)
        py = mi.Float(pix // w + r0)
        jit = smp.next_2d()
        u = (px + jit.x - w / 2.0) / f
        v = (py + jit.y - h / 2.0) / f
        F = mi.Vector3f(*fwd.tolist())
        R = mi.Vector3f(*right.tolist())
        U = mi.Vector3f(*up.tolist())
        C = mi.Point3f(*c.tolist())
        d = F + R * u - U * v
        weight = mi.Float(1.0)
        if lens is None or lens.radius_m <= 0:
            o = C
            dirn = dr.normalize(d)
        else:
            if table is None:
                lp = mi.warp.square_to_uniform_disk_concentric(smp.next_2d())
            else:
                j = mi.UInt32(dr.minimum(smp.next_1d() * len(lens.samples), len(lens.samples) - 1))
                lp = dr.gather(mi.Point2f, table, j)
            o = C + R * (lp.x * lens.radius_m) - U * (lp.y * lens.radius_m)
            target = C + d * lens.focus_m
            dirn = dr.normalize(target - o)
            if lens.stop is not None:
                dist, rad = lens.stop
                q = o + dirn * (dist / dr.dot(dirn, F))
                lat = (q - C) - F * dr.dot(q - C, F)
                weight = dr.select(dr.squared_norm(lat) <= rad * rad, 1.0, 0.0)
        ray = mi.RayDifferential3f(mi.Ray3f(o, dirn))
        L, valid, _ = integ.sample(ms.scene, smp, ray, ms.medium, weight > 0)
        L = L * weight
        arr = np.asarray(L, dtype=np.float64).T.reshape(-1, k, 3)
        arr = np.nan_to_num(arr, nan=0.0, posinf=0.0, neginf=0.0)
        acc[r0 * w: r1 * w] += arr.sum(axis=1)
    img = (acc / spp).reshape(h, w, 3).astype(np.float32)
    return np.maximum(img, 0.0)


def _sensor_dict(mi, ms: MitsubaScene, view: int, lens: Lens | None = None, spp: int = 4) -> dict:
    rig = ms.rig
    c = rig.centre(view)
    sensor = {"type": "perspective", "fov": rig.fov_x_deg, "fov_axis": "x", "near_clip": 0.01,
              "to_world": mi.ScalarTransform4f().look_at(origin=c.tolist(), target=(c + rig.forward).tolist(),
                                                         up=rig.up.tolist()),
              "film": {"type": "hdrfilm", "width": int(rig.width), "height": int(rig.height),
                       "rfilter": {"type": "box"}, "pixel_format": "rgb"},
              "sampler": {"type": "independent", "sample_count": int(spp)}}
    if lens is not None and lens.radius_m > 0:
        sensor.update(type="thinlens", aperture_radius=float(lens.radius_m), focus_distance=float(lens.focus_m))
    if ms.medium is not None:
        sensor["medium"] = ms.medium
    return sensor


def _render_view_scalar(mi, ms: MitsubaScene, view: int, *, spp: int, seed: int, lens: Lens | None):
    """Last-resort path for ``scalar_rgb``: Mitsuba's own ``perspective``/``thinlens`` sensors
    (same geometry, box filter). Shaped apertures and the secondary stop need the vectorised
    ray generation of the JIT variants."""
    if lens is not None and (lens.samples is not None or lens.stop is not None):
        raise StereofxError(f"shaped apertures and cat-eye stops need a JIT variant (llvm_ad_rgb or cuda_ad_rgb), "
                            f"but Mitsuba runs {mi.variant()}")
    sensor = mi.load_dict(_sensor_dict(mi, ms, view, lens, spp))
    img = mi.render(ms.scene, sensor=sensor, spp=int(spp), seed=int(seed) * 2 + int(view))
    return np.maximum(np.asarray(img, dtype=np.float32)[..., :3], 0.0)


def render_plain(ms: MitsubaScene, *, spp: int = 16, seed: int = 0) -> np.ndarray:
    """A plain :func:`mitsuba.render` of the left view through the scene's perspective sensor."""
    mi, dr = _mi()
    return np.maximum(np.asarray(mi.render(ms.scene, spp=int(spp), seed=int(seed)), dtype=np.float32)[..., :3], 0)


# ----------------------------------------------------------------------------- GT rays
def cast_rays(ms: MitsubaScene, origins: np.ndarray, directions: np.ndarray) -> dict:
    """Intersect rays ``(n, 3)`` with the scene.

    Returns a dict of numpy arrays: ``t`` (distance along the unit direction, ``inf`` on a
    miss), ``p`` (hit points ``(n, 3)``), ``shape`` (pointer id, 0 on a miss), ``emitter``
    (bool: hit an emitting shape), ``radiance`` (emitted radiance towards the ray, ``(n, 3)``).
    """
    mi, dr = _mi()
    o = np.ascontiguousarray(np.broadcast_to(origins, directions.shape).T, dtype=np.float32)
    dd = np.asarray(directions, np.float64)
    dd = dd / np.linalg.norm(dd, axis=1, keepdims=True)
    if _is_scalar(mi):
        return _cast_rays_scalar(mi, ms, o.T, dd)
    ray = mi.Ray3f(mi.Point3f(o), mi.Vector3f(np.ascontiguousarray(dd.T, dtype=np.float32)))
    si = ms.scene.ray_intersect(ray)
    valid = np.asarray(si.is_valid(), dtype=bool)
    t = np.where(valid, np.asarray(si.t, np.float64), np.inf)
    shape = np.where(valid, np.asarray(dr.reinterpret_array(mi.UInt32, si.shape)), 0)
    em = si.emitter(ms.scene)
    is_em = np.asarray(dr.neq(dr.reinterpret_array(mi.UInt32, em), 0) if hasattr(dr, "neq")
                       else dr.reinterpret_array(mi.UInt32, em) != 0, dtype=bool) & valid
    rad = np.asarray(em.eval(si, valid), np.float64).T
    p = np.asarray(si.p, np.float64).T
    return {"t": t, "p": p, "shape": shape, "emitter": is_em, "radiance": np.where(is_em[:, None], rad, 0.0),
            "directions": dd}


def _cast_rays_scalar(mi, ms: MitsubaScene, origins: np.ndarray, dirs: np.ndarray) -> dict:
    """One ray at a time (``scalar_rgb`` fallback; slow but exact)."""
    n = len(dirs)
    shapes = {id(sh): k + 1 for k, sh in enumerate(ms.scene.shapes())}
    ids = {sh.id(): k + 1 for k, sh in enumerate(ms.scene.shapes())}
    t = np.full(n, np.inf)
    p = np.zeros((n, 3))
    shape = np.zeros(n, np.int64)
    is_em = np.zeros(n, bool)
    rad = np.zeros((n, 3))
    for i in range(n):
        si = ms.scene.ray_intersect(mi.Ray3f(mi.Point3f(*map(float, origins[i])), mi.Vector3f(*map(float, dirs[i]))))
        if not si.is_valid():
            continue
        t[i] = float(si.t)
        p[i] = [float(v) for v in si.p]
        shape[i] = ids.get(si.shape.id(), shapes.get(id(si.shape), 0))
        em = si.shape.emitter()
        if em is not None:
            is_em[i] = True
            rad[i] = [float(v) for v in em.eval(si)]
    return {"t": t, "p": p, "shape": shape, "emitter": is_em, "radiance": rad, "directions": dirs}
