"""The physical fog of a photo: :func:`prepare_physical_fog` builds a :class:`PhysicalFogScene` (what
a parameter change does not touch) whose ``render`` applies visibility, colour and sun;
:func:`physical_fog` does both once."""

from __future__ import annotations

import math

import numpy as np

from ...camera import StereoCamera
from ...errors import StereofxError
from ...validation import as_image, positive

from .lamps import _lamp_light, _parse_lights
from .lighting import _FIT_PIXELS, _clipped, _expn, _lighting
from .medium import (KOSCHMIEDER, LAMP_MULTIPLE, PHYSICAL_DEFAULTS, SOLVERS, _OD_MAX, _frame, _segment_od, _shadow,
                     at_ground_height, column_depth, sun_vector)
from .normals import normal_posterior
from .transfer import _transfer_solve


def prepare_physical_fog(image, depth, *, camera: StereoCamera,
                         camera_height_m: float = PHYSICAL_DEFAULTS["camera_height_m"],
                         pitch_deg: float = PHYSICAL_DEFAULTS["pitch_deg"],
                         roll_deg: float = PHYSICAL_DEFAULTS["roll_deg"], ray_stride_px: int | None = None,
                         depth_precision_px: float | None = None) -> "PhysicalFogScene":
    """Prepare :func:`physical_fog` on one photo and depth map: what no fog, light or sun parameter
    changes (rays, distances, normals, the sky's edge, the lighting fits' samples) is computed once, and
    :meth:`PhysicalFogScene.render` takes the rest of :func:`physical_fog`'s keywords, caching between
    calls what a change leaves alone (the light shafts per sun and fog extent, the "auto" sun search).

    ``ray_stride_px``: the view-ray quadrature runs on every ``ray_stride_px``-th pixel in each
    direction and each pixel reads those around it at its own distance (see :func:`physical_fog`);
    default ``max(1, round(√(M·N / 20000)))`` (every pixel up to ~45 000 pixels).

    ``depth_precision_px``: the disparity precision (px) of a depth estimated from a stereo pair
    (:data:`reference.stereo.SUBPIXEL_PRECISION_PX` for the default matcher): the surfaces' irradiance is
    then an expectation over the normals the depth leaves possible (:mod:`.normals`); ``None`` (exact
    depth): the depth's normals as they are."""
    return PhysicalFogScene(image, depth, camera=camera, camera_height_m=camera_height_m, pitch_deg=pitch_deg,
                            roll_deg=roll_deg, ray_stride_px=ray_stride_px, depth_precision_px=depth_precision_px)


#: half-width (px) of the window the surface normals are averaged over (0: the raw central differences);
#: stereo depth is noisy at the matcher's window scale, a few pixels, whatever the image size
_NORMAL_RADIUS_PX = 2


_NORMAL_BLEND = False


#: coarse view rays aimed at (the default ``ray_stride_px`` keeps about this many)
_COARSE_RAYS = 20_000

#: a preview's scene (``render(preview=True)``): about this many pixels (every k-th of the photo's), this
#: many coarse view rays, and the given sun's irradiance fit on about this many samples
_PREVIEW_PIXELS, _PREVIEW_RAYS, _PREVIEW_FIT = 120_000, 2_500, 50_000
#: at most this many quadrature nodes along a preview's view rays (``steps``): a 2 Mpx re-render takes
#: 0.75–0.97 of the time, the preview 0.0–0.65 dB further from the exact render (still ≥ 38.7 dB on the dev
#: scenes; benchmarks/results/fog.md, seventh run)
_PREVIEW_STEPS = 16


class PhysicalFogScene:
    """A photo and its depth prepared for :func:`physical_fog` (:func:`prepare_physical_fog`)."""

    def __init__(self, image, depth, *, camera, camera_height_m, pitch_deg, roll_deg, ray_stride_px,
                 depth_precision_px=None):
        from scipy.ndimage import binary_dilation

        from .._physical_kernels import normals, robust_normals, world_rays

        img = as_image(image, "image")
        z = np.asarray(depth, np.float32)
        if z.shape != img.shape[:2]:
            raise StereofxError(f"depth is {z.shape} but image is {img.shape[:2]}")
        if not isinstance(camera, StereoCamera):
            raise StereofxError("physical fog needs a metric camera (camera=StereoCamera)")
        self.img = np.ascontiguousarray(img, np.float32)
        self.z, self.camera = z, camera
        self.hc = float(camera_height_m)
        self.pitch_deg, self.roll_deg = float(pitch_deg), float(roll_deg)
        h, w = z.shape
        if ray_stride_px is None:
            ray_stride_px = max(1, int(round(math.sqrt(h * w / _COARSE_RAYS))))
        if int(ray_stride_px) != ray_stride_px or ray_stride_px < 1:
            raise StereofxError(f"ray_stride_px must be an integer ≥ 1, got {ray_stride_px!r}")
        self.stride = int(ray_stride_px)
        self.frame = _frame(camera, pitch_deg, roll_deg)
        up, fwd, right = self.frame
        self.R = np.stack([right, fwd, up])  # camera → world rotation (rows)
        self.sky = ~np.isfinite(z)
        # world-frame rays (x right, y forward, z up), distances and normals: float32, one pass each
        self.rw, self.dist = world_rays(z, float(camera.focal_px), float(camera.cx), float(camera.cy), self.R)
        raw = normals(self.rw, self.dist, self.sky)
        raw[self.sky.ravel()] = (0.0, 0.0, 1.0)  # the sky: only its "up" is used
        # the lighting fits ("auto" sun) keep the raw normals: their pixel-scale detail is the shading
        # the fit explains (averaged normals lost 0.5–1 dB of auto light on a dev landscape); they are
        # dropped once the fits' samples are taken (the first render)
        self.nw_fit = raw
        self.nw = raw
        if _NORMAL_RADIUS_PX > 0:  # the surfaces' irradiance: robust to an estimated depth's noise (robust_normals)
            self.nw = robust_normals(raw, self.rw, self.dist, self.sky, _NORMAL_RADIUS_PX, _NORMAL_BLEND)
            self.nw[self.sky.ravel()] = (0.0, 0.0, 1.0)
        #: the normals' mean resultant length per pixel (None: all 1, a sharp lobe): an estimated
        #: depth's normals are a distribution (:mod:`.normals`), an exact depth's are not
        self.spread = None
        if depth_precision_px is not None:
            p = float(depth_precision_px)
            if not (math.isfinite(p) and p > 0):
                raise StereofxError(f"depth_precision_px must be a number > 0 (px) or None, got {depth_precision_px!r}")
            self.nw, self.spread = normal_posterior(
                self.nw, self.rw, self.dist, self.sky, z, baseline_m=camera.baseline_m, precision_px=p,
                radius_px=max(_NORMAL_RADIUS_PX, 1), ground=at_ground_height(self.rw, self.dist, self.sky, self.hc))
        band = binary_dilation(self.sky) & binary_dilation(~self.sky)
        self.band = np.nonzero(band)
        self.pure_sky = self.sky & ~band
        self.cache = {}
        #: keep the per-pixel tables that make a colour or sun change cheap (prepared scenes that are
        #: re-rendered); physical_fog's one render does not need them (memory at 12 Mpx)
        self.keep_tables = True
        #: render(preview=None) previews (:meth:`_render_preview`): set by a live preview (the editor)
        self.live_preview = False

    # arrays the numpy parts (diffusion solver, lamps, shadows) take, in float64 (made on demand)
    def _geometry64(self):
        if "geo64" not in self.cache:
            shape = self.z.shape + (3,)
            rays = (self.rw.astype(np.float64) @ self.R).reshape(shape)  # world → camera frame
            n = (self.nw.astype(np.float64) @ self.R).reshape(shape)
            dist = self.dist.astype(np.float64)
            self.cache["geo64"] = (rays, dist, rays * dist[..., None], n)
        return self.cache["geo64"]

    def render(self, *, visibility_m: float | None = None, density_per_m: float | None = None,
               albedo: float = PHYSICAL_DEFAULTS["albedo"], layer_top_m: float = PHYSICAL_DEFAULTS["layer_top_m"],
               height_falloff_per_m: float = PHYSICAL_DEFAULTS["height_falloff_per_m"], sun=PHYSICAL_DEFAULTS["sun"],
               sun_irradiance=PHYSICAL_DEFAULTS["sun_irradiance"], sky_radiance=PHYSICAL_DEFAULTS["sky_radiance"],
               ground_albedo="auto", multiple_scattering: bool = PHYSICAL_DEFAULTS["multiple_scattering"],
               upwelling: str = "ground", shadows: bool = False, glow: bool = PHYSICAL_DEFAULTS["glow"],
               steps: int = PHYSICAL_DEFAULTS["steps"], solver: str = PHYSICAL_DEFAULTS["solver"], medium_box_m=None,
               ground: bool = True, ground_extent_m=None, directions: int = PHYSICAL_DEFAULTS["directions"],
               iterations: int = PHYSICAL_DEFAULTS["iterations"], occlusion: bool = True,
               scattering_orders: int | None = None, sky_edges: bool = True, lights=None, lamp_shadows: bool = True,
               lamp_multiple: str = PHYSICAL_DEFAULTS["lamp_multiple"], return_info: bool = False,
               preview: bool | None = None):
        """The fogged image for these parameters (:func:`physical_fog`'s keywords, less the prepared ones).

        ``preview=True`` (a live preview's re-renders; transfer solver, else ignored): the light — the
        surfaces' irradiance ratio and the in-scattered light — is solved on every ``k``-th pixel and
        upsampled with depth guidance (:meth:`_render_preview`); each pixel's transmittance stays exact.
        Not the exact render's image (8-bit PSNR against it: benchmarks/results/fog.md, sixth run).
        Default (None): the scene's ``live_preview`` (False unless a caller such as the editor sets it)."""
        from .. import _physical_kernels as K

        if preview is None:
            preview = self.live_preview
        if preview and solver == "transfer":
            kw = {n: v for n, v in locals().items() if n not in ("self", "K", "preview", "return_info")}
            return self._render_preview(kw, return_info=return_info)

        img, z, camera, sky = self.img, self.z, self.camera, self.sky
        if density_per_m is None:
            v = PHYSICAL_DEFAULTS["visibility_m"] if visibility_m is None else positive(visibility_m, "visibility_m")
            sigma0 = KOSCHMIEDER / float(v)
        else:
            sigma0 = float(density_per_m)
            if not sigma0 >= 0:
                raise StereofxError(f"density_per_m must be ≥ 0, got {density_per_m!r}")
        if not 0 <= float(albedo) <= 1:
            raise StereofxError(f"albedo must be in [0, 1], got {albedo!r}")
        top = positive(layer_top_m, "layer_top_m")
        k = float(height_falloff_per_m)
        if k < 0:
            raise StereofxError(f"height_falloff_per_m must be ≥ 0, got {height_falloff_per_m!r}")
        if upwelling not in ("ground", "fog"):
            raise StereofxError(f"upwelling must be 'ground' or 'fog', got {upwelling!r}")
        if solver not in SOLVERS:
            raise StereofxError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
        if lamp_multiple not in LAMP_MULTIPLE:
            raise StereofxError(f"lamp_multiple must be one of {', '.join(LAMP_MULTIPLE)}, got {lamp_multiple!r}")
        if lamp_multiple == "solver" and solver != "transfer":
            raise StereofxError("lamp_multiple='solver' needs solver='transfer'")
        lamps = _parse_lights(lights)
        light = _lighting(img, sky, self.nw_fit, self.R, self.frame, sun=sun, sky_radiance=sky_radiance,
                          sun_irradiance=sun_irradiance, cache=self.cache)
        if "surf" in self.cache:
            self.nw_fit = self.nw  # the fits' samples are taken: the raw normals are not needed again
        Es, Ls = light["sun_irradiance"], light["sky_radiance"]
        up, fwd, right = self.frame
        s = sun_vector(light["sun"][0], light["sun"][1], up, fwd, right)
        mu_s = max(float(s @ up), 0.02)
        hc = self.hc
        rho_g = self._ground_albedo(ground_albedo, s, Es, Ls)
        w_alb = float(albedo)
        lamp = None
        if lamps:
            rays, dist, pts, n = self._geometry64()
            lamp = _lamp_light(lamps, img=img.astype(np.float64), z=z.astype(np.float64), camera=camera, rays=rays,
                               dist=dist, pts=pts, n=n, sky=sky, frame=self.frame, hc=hc, sigma0=sigma0, top=top,
                               falloff=k, albedo=w_alb,
                               multiple=multiple_scattering and lamp_multiple != "solver",
                               mode=lamp_multiple, steps=steps,
                               box=medium_box_m if solver == "transfer" else None, shadows=lamp_shadows,
                               spread=self.spread)
            lamp["solver"] = lamp_multiple == "solver"
        if solver == "transfer":
            L_in, T, ratio, vis = _transfer_solve(
                self, s=s, sigma0=sigma0, top=top, falloff=k, mu_s=mu_s, Es=Es, Ls=Ls, rho_g=rho_g, albedo=w_alb,
                multiple=multiple_scattering, shadows=shadows, box=medium_box_m, ground=ground,
                ground_extent=ground_extent_m, directions=directions, steps=steps, iterations=iterations,
                occlusion=occlusion, orders=scattering_orders, lamp=lamp)
        else:
            L_in, T, ratio, vis = self._diffusion(s=s, sigma0=sigma0, top=top, k=k, mu_s=mu_s, Es=Es, Ls=Ls,
                                                  rho_g=rho_g, w_alb=w_alb, multiple=multiple_scattering,
                                                  upwelling=upwelling, shadows=shadows, steps=steps, lamp=lamp)
        if lamp is not None:
            L_in = L_in + lamp["inscatter"].reshape(img.shape)
        out = np.empty(img.shape, np.float32)
        K.composite(img, T, ratio, L_in, out)
        if sky_edges and self.band[0].size:
            out = _unmix_sky_edges(img, sky, self.band, self.pure_sky, T, ratio, L_in, out)
        if glow and lamp is None:
            if "img_max" not in self.cache:  # the brightest channel of the photo, once
                self.cache["img_max"] = float(img.max()) if img.size else 0.0
            if self.cache["img_max"] > _GLOW_FACTOR * max(float(np.max(Ls)), 1e-6):  # else _glow adds 0
                out += _glow(img, z, T, Ls, w_alb, camera)
        out = np.maximum(out, 0.0, out=out)
        if return_info:
            return out, {"transmittance": T.astype(np.float32), "inscatter": L_in.astype(np.float32),
                         "irradiance_ratio": ratio.astype(np.float32), "sun_visible": vis, "sun": light["sun"],
                         "sun_irradiance": Es, "sky_radiance": Ls, "sigma0": sigma0}
        return out

    def _preview_scene(self):
        """The preview's scene: every ``k``-th pixel of this one (``k`` so that it has about
        ``_PREVIEW_PIXELS``, at least 2), its camera scaled to match, this scene's normals, fewer
        coarse view rays (about ``_PREVIEW_RAYS``); made once."""
        if "preview" not in self.cache:
            h, w = self.z.shape
            k = max(2, int(round(math.sqrt(h * w / _PREVIEW_PIXELS))))
            c = self.camera
            # sample (a, b) is pixel (a·k, b·k): its ray (k·b − cx)/f = (b − cx/k)/(f/k)
            cam = StereoCamera(focal_px=c.focal_px / k, baseline_m=c.baseline_m, cx=c.cx / k, cy=c.cy / k,
                               width=(w + k - 1) // k, height=(h + k - 1) // k, doffs=c.doffs / k)
            img, z = self.img[::k, ::k], self.z[::k, ::k]
            stride = max(1, int(round(math.sqrt(img.shape[0] * img.shape[1] / _PREVIEW_RAYS))))
            sub = PhysicalFogScene(img, z, camera=cam, camera_height_m=self.hc, pitch_deg=self.pitch_deg,
                                   roll_deg=self.roll_deg, ray_stride_px=stride)
            # this scene's (full-resolution) normals at the samples, not the subsampled depth's
            sub.nw = np.ascontiguousarray(self.nw.reshape(h, w, 3)[::k, ::k].reshape(-1, 3))
            if self.spread is not None:
                sub.spread = np.ascontiguousarray(self.spread.reshape(h, w)[::k, ::k].ravel())
            sub.nw_fit = sub.nw  # its light is given (this scene's fits), never fitted
            self.cache["preview"] = (k, sub)
        return self.cache["preview"]

    def _render_preview(self, kw, *, return_info):
        """:meth:`render` with ``preview=True``: the light of the :meth:`_preview_scene` (the same sun,
        sun irradiance and sky, this scene's fits — the given sun's irradiance fit on a subsample; an "auto"
        ground albedo from the samples' surfaces), upsampled
        to every pixel (:func:`reference.fog._physical_kernels.upsample_preview`) and composited with every
        pixel's exact transmittance; the sky's edge unmixed at full resolution, a glow from the samples."""
        from .. import _physical_kernels as K
        from .medium import _OD_MAX
        from .transfer import _box_bounds

        k, sub = self._preview_scene()
        img, sky = self.img, self.sky
        lamps = _parse_lights(kw["lights"])  # (a generator of lamps is read once: here)
        if kw["lights"] is not None:
            kw = dict(kw, lights=[{"position_m": p, "intensity": i, "radius_m": r} for p, i, r in lamps])
        light = _lighting(img, sky, self.nw_fit, self.R, self.frame, sun=kw["sun"], sky_radiance=kw["sky_radiance"],
                          sun_irradiance=kw["sun_irradiance"], cache=self.cache,
                          fit_samples=_PREVIEW_FIT)
        if "surf" in self.cache:
            self.nw_fit = self.nw
        glow = kw["glow"]
        sub_kw = dict(kw, sun=light["sun"], sun_irradiance=light["sun_irradiance"], sky_radiance=light["sky_radiance"],
                      glow=False, sky_edges=False, steps=min(int(kw["steps"]), _PREVIEW_STEPS))
        _, info = sub.render(**sub_kw, return_info=True)
        sigma0 = info["sigma0"]
        cam = np.array([0.0, 0.0, self.hc])
        top, fall = positive(kw["layer_top_m"], "layer_top_m"), float(kw["height_falloff_per_m"])
        lo, hi = _box_bounds(kw["medium_box_m"], top, cam)
        tkey = ("preview_T", sigma0, top, fall, tuple(lo), tuple(hi))
        if self.cache.get("preview_T", (None,))[0] != tkey:  # every pixel's exact transmittance: per layer
            self.cache.pop("preview_T", None)
            _, od, Dcap = K.view_extent(self.rw, self.dist, sky, cam, lo, hi, sigma0, top, fall, _OD_MAX)
            self.cache["preview_T"] = (tkey, np.exp(-od), Dcap, np.ascontiguousarray(Dcap[::k, ::k]))
        T, Dcap, Ds = self.cache["preview_T"][1:]
        if "preview_buf" not in self.cache:
            # the full-resolution light, reused from frame to frame; written only where it is read again:
            # next to the sky's edge (_unmix_sky_edges' window), or everywhere for return_info
            from scipy.ndimage import binary_dilation

            near = np.zeros(sky.shape, bool)
            if self.band[0].size:
                near[self.band] = True
                near = binary_dilation(near, np.ones((7, 7), bool))
            self.cache["preview_buf"] = (np.empty(img.shape, np.float32), np.empty(img.shape, np.float32), near,
                                         np.ones(sky.shape, bool))
        L_in, ratio, near, every = self.cache["preview_buf"]
        out = np.empty(img.shape, np.float32)
        K.upsample_preview(k, img, T, Dcap, sky, self.nw, Ds, sub.sky, sub.nw.reshape(sub.img.shape), info["transmittance"],
                           info["inscatter"], info["irradiance_ratio"], every if return_info else near, L_in, ratio,
                           out)
        if kw["sky_edges"] and self.band[0].size:
            out = _unmix_sky_edges(img, sky, self.band, self.pure_sky, T, ratio, L_in, out)
        if glow and not lamps:  # as the exact path: no glow beside lamps
            Ls = light["sky_radiance"]
            if "img_max" not in self.cache:
                self.cache["img_max"] = float(img.max()) if img.size else 0.0
            if self.cache["img_max"] > _GLOW_FACTOR * max(float(np.max(Ls)), 1e-6):
                import cv2

                g = _glow(sub.img, sub.z, info["transmittance"], Ls, float(kw["albedo"]), sub.camera)
                if not np.isscalar(g):
                    out += cv2.resize(np.asarray(g, np.float32), (img.shape[1], img.shape[0]),
                                      interpolation=cv2.INTER_LINEAR)
        out = np.maximum(out, 0.0, out=out)
        if return_info:
            vis = np.repeat(np.repeat(info["sun_visible"], k, 0), k, 1)[: img.shape[0], : img.shape[1]]
            return out, dict(info, transmittance=T.copy(), inscatter=L_in.copy(), irradiance_ratio=ratio.copy(),
                             sun_visible=vis, preview_stride_px=k)
        return out

    def _ground_albedo(self, ground_albedo, s, Es, Ls):
        if not isinstance(ground_albedo, str):
            return np.broadcast_to(np.asarray(ground_albedo, np.float64), (3,)).copy()
        key = ("rho_g", tuple(np.round(s, 12)), tuple(Es), tuple(Ls))
        if key not in self.cache:
            nc, vf, icT, clipped = self._ground_candidates()
            skey = ("rho_g_sun", tuple(np.round(s, 12)))
            if self.cache.get("rho_g_sun", (None,))[0] != skey:  # n·s at the samples: per sun
                self.cache["rho_g_sun"] = (skey, np.maximum(nc @ (self.R @ s), 0.0))
            cs0 = self.cache["rho_g_sun"][1]
            # per channel, contiguous (the same numbers as the (n, 3) form, a few times faster)
            e0 = [cs0 * Es[c] + vf * Ls[c] for c in range(3)]
            ok = (np.minimum(np.minimum(e0[0], e0[1]), e0[2]) > 1e-6) & ~clipped
            if ok.sum() >= 10:  # Lambertian: ρ = πL/E
                every = bool(ok.all())
                val = np.clip(np.array([np.median(math.pi * icT[c] / e0[c] if every else math.pi * icT[c][ok] / e0[c][ok])
                                        for c in range(3)]), 0.0, 1.0)
            else:
                val = np.full(3, PHYSICAL_DEFAULTS["ground_albedo"])
            for old in [kk for kk in self.cache if isinstance(kk, tuple) and kk[0] == "rho_g"][:-7]:
                del self.cache[old]  # a slider's trail of colours: keep the latest few
            self.cache[key] = val
        return self.cache[key].copy()

    def _ground_candidates(self):
        """The "auto" ground albedo's samples (geometry and image only, once): normals, the sky's share
        ``π(1 + n·up)/2``, clear radiance per channel (3, n) and whether it is clipped, at the surfaces
        facing up near the fog base."""
        if "ground_cand" not in self.cache:
            # "auto": the clear image over its clear-day irradiance on surfaces facing up
            nu = self.nw[:, 2]  # n · up (world frame)
            up_facing = ~self.sky.ravel() & (nu > 0.8)
            # the ground lies at the fog base: a surface facing up well above it (a table, or a wall
            # whose noisy estimated depth tilts its normals up) is not the ground that lights the fog
            near_base = at_ground_height(self.rw, self.dist, self.sky, self.hc)
            cand = np.flatnonzero(up_facing & near_base)
            if cand.size < 10:  # no ground at the given camera height (a guessed one): any up-facing surface
                cand = np.flatnonzero(up_facing)
            if cand.size > _FIT_PIXELS:
                cand = cand[:: int(math.ceil(cand.size / _FIT_PIXELS))]
            nc = self.nw[cand].astype(np.float64)
            ic = self.img.reshape(-1, 3)[cand].astype(np.float64)
            vf = math.pi * 0.5 * (1 + nu[cand].astype(np.float64))
            self.cache["ground_cand"] = (nc, vf, np.ascontiguousarray(ic.T), _clipped(ic))
        return self.cache["ground_cand"]

    def _diffusion(self, *, s, sigma0, top, k, mu_s, Es, Ls, rho_g, w_alb, multiple, upwelling, shadows, steps, lamp):
        """The earlier solver (the module docstring): numpy, per pixel."""
        rays, dist, pts, n = self._geometry64()
        up = self.frame[0]
        z, sky, img, hc = self.z, self.sky, self.img, self.hc
        u = rays @ up
        with np.errstate(divide="ignore", invalid="ignore"):
            t_top = np.where(u > 1e-6, (top - hc) / np.where(u > 1e-6, u, 1.0), np.inf)
        D = np.where(sky, np.maximum(t_top, 0.0), dist)
        od_D = _segment_od(hc, u, D, sigma0, top, k)
        # cap the quadrature where the view ray's optical depth reaches _OD_MAX (bisection)
        Dcap = np.where(np.isfinite(D), D, 1e6)
        need = od_D > _OD_MAX
        if need.any():
            lo = np.zeros(int(need.sum()))
            hi = Dcap[need].copy()
            uu = u[need]
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                big = _segment_od(hc, uu, mid, sigma0, top, k) > _OD_MAX
                hi = np.where(big, mid, hi)
                lo = np.where(big, lo, mid)
            Dcap[need] = hi
        F0 = Es * mu_s + math.pi * Ls  # horizontal irradiance entering the layer's top (3,)
        kd = math.sqrt(max(3.0 * (1.0 - w_alb), 0.0)) if multiple else None

        def light_at(h):
            """Direct sun beam (normal irradiance) and diffuse downward irradiance at heights h (…, 3)."""
            C = column_depth(h, sigma0=sigma0, top=top, falloff=k)
            beam = np.exp(-C / mu_s)[..., None] * Es
            if kd is None:  # single scattering: the sky only through its direct transmittance
                diffuse = (math.pi * 2.0 * _expn(3, C))[..., None] * Ls
            else:  # diffusion: total flux decays as e^{−k C}, what leaves the beam becomes diffuse
                diffuse = np.maximum(np.exp(-kd * C)[..., None] * F0 - beam * mu_s, 0.0)
            return beam, diffuse

        # diffuse reflectance of the fog below a point: a semi-infinite isotropic medium reflects
        # A = (1 − s)/(1 + s), s = √(1 − ϖ) (two-stream, e.g. Bohren & Clothiaux 2006 §6); a
        # slab of optical depth τ_b over the ground blends towards ρ_g as e^{−2κτ_b}
        s2 = math.sqrt(max(1.0 - w_alb, 0.0))
        A_fog = (1.0 - s2) / (1.0 + s2)
        C_ground = float(column_depth(0.0, sigma0=sigma0, top=top, falloff=k))

        def mean_radiance(h):
            beam, diffuse = light_at(h)
            if upwelling == "fog" and kd is not None:
                tb = np.maximum(C_ground - column_depth(np.maximum(h, 0.0), sigma0=sigma0, top=top, falloff=k), 0.0)
                w = np.exp(-2.0 * kd * tb)[..., None]
                beta = w * rho_g[None, :] + (1.0 - w) * A_fog
            else:
                beta = rho_g[None, :]
            # sun beam through the isotropic phase function; diffuse light from above (radiance
            # diffuse/π over the upper hemisphere) and from below (β of it)
            return beam / (4.0 * math.pi) + diffuse / math.pi * (0.5 * (1.0 + beta))

        M = img.shape[0] * img.shape[1]
        uf, Df = u.ravel(), Dcap.ravel()
        L_in = np.zeros((M, 3))
        Kq = int(steps)
        od_prev = np.zeros(M)
        for j in range(Kq):
            t1 = Df * (j + 1) / Kq
            tm = Df * (j + 0.5) / Kq
            od1 = _segment_od(hc, uf, t1, sigma0, top, k)
            seg = np.exp(-od_prev) - np.exp(-od1)  # = ∫ σ e^{−OD} dt over the segment
            L_in += w_alb * seg[:, None] * mean_radiance(hc + uf * tm)
            od_prev = od1
        L_in = L_in.reshape(img.shape)
        T = np.exp(-od_D)
        # surfaces: clear-day irradiance → fogged irradiance, same reflectance
        hs = hc + u * D
        cos_s = np.maximum(np.sum(n * s, axis=-1), 0.0)
        vis = _shadow(pts, np.where(sky, np.inf, z), self.camera, s) if shadows else np.ones(z.shape, bool)
        vf = 0.5 * (1 + np.sum(n * up, axis=-1))
        direct = cos_s * vis
        E_clear = direct[..., None] * Es + (math.pi * vf)[..., None] * Ls
        beam, diffuse = light_at(hs)
        E_fog = direct[..., None] * beam + vf[..., None] * diffuse
        if lamp is not None:  # the lamps' irradiance beside the sun's and the sky's
            E_clear = E_clear + lamp["E_clear"].reshape(E_clear.shape)
            E_fog = E_fog + lamp["E_fog"].reshape(E_fog.shape)
        ratio = np.where(E_clear > 1e-9, E_fog / np.maximum(E_clear, 1e-9), 1.0)
        ratio = np.where(sky[..., None], 1.0, ratio)
        if lamp is not None:
            ratio = np.where(lamp["emitter"].reshape(z.shape)[..., None], 1.0, ratio)
        return L_in, T, ratio, vis


def physical_fog(image, depth, *, camera: StereoCamera, visibility_m: float | None = None,
                 density_per_m: float | None = None, albedo: float = PHYSICAL_DEFAULTS["albedo"],
                 layer_top_m: float = PHYSICAL_DEFAULTS["layer_top_m"],
                 height_falloff_per_m: float = PHYSICAL_DEFAULTS["height_falloff_per_m"],
                 camera_height_m: float = PHYSICAL_DEFAULTS["camera_height_m"],
                 pitch_deg: float = PHYSICAL_DEFAULTS["pitch_deg"], roll_deg: float = PHYSICAL_DEFAULTS["roll_deg"],
                 sun=PHYSICAL_DEFAULTS["sun"], sun_irradiance=PHYSICAL_DEFAULTS["sun_irradiance"],
                 sky_radiance=PHYSICAL_DEFAULTS["sky_radiance"], ground_albedo="auto",
                 multiple_scattering: bool = PHYSICAL_DEFAULTS["multiple_scattering"], upwelling: str = "ground",
                 shadows: bool = False, glow: bool = PHYSICAL_DEFAULTS["glow"], steps: int = PHYSICAL_DEFAULTS["steps"],
                 solver: str = PHYSICAL_DEFAULTS["solver"], medium_box_m=None, ground: bool = True, ground_extent_m=None,
                 directions: int = PHYSICAL_DEFAULTS["directions"], iterations: int = PHYSICAL_DEFAULTS["iterations"],
                 occlusion: bool = True, scattering_orders: int | None = None, sky_edges: bool = True,
                 lights=None, lamp_shadows: bool = True, lamp_multiple: str = PHYSICAL_DEFAULTS["lamp_multiple"],
                 ray_stride_px: int | None = None, depth_precision_px: float | None = None, return_info: bool = False):
    """Physically grounded fog on a clear photo from its depth (see the module docstring).

    Parameters
    ----------
    image : (M, N, 3) array
        Clear image, linear RGB ≥ 0 (HDR allowed).
    depth : (M, N) array
        Dense z-depth (m), ``+inf`` for the sky.
    camera : StereoCamera
        Metric calibration (focal length, principal point): gives each pixel's ray.
    visibility_m : float, optional
        Meteorological visibility at the fog base (m): ``σ₀ = 3.912 / V``. Default 200 m.
    density_per_m : float, optional
        Extinction σ₀ (1/m) at the fog base instead of ``visibility_m``.
    albedo : float
        Single-scattering albedo ϖ in ``[0, 1]`` (fog droplets: ~0.9–1).
    layer_top_m : float
        Height of the layer's top above the fog base (m).
    height_falloff_per_m : float
        ``k ≥ 0``: density ``σ₀·e^{−k h}`` (0 = homogeneous up to the top).
    camera_height_m : float
        Camera height above the fog base (m).
    pitch_deg, roll_deg : float
        Camera orientation (upward tilt, roll), degrees; world "up" as in
        :class:`reference.fog.HeightFog`.
    sun : "auto" or (elevation_deg, azimuth_deg)
        Direction towards the sun; azimuth from the view direction, positive to the right.
    sun_irradiance, sky_radiance : "auto" or (3,) floats
        In the image's linear units (the clear image's exposure); see :func:`estimate_lighting`.
    ground_albedo : "auto", float or (3,) floats
        Reflectance of the ground (light bounced up into the fog); "auto": the median of
        ``π·I/E_clear`` over the surfaces that face up (0.15 where there are none).
    multiple_scattering : bool
        Diffusion approximation of the scattered light (default) or single scattering only.
    upwelling : {"ground", "fog"}
        What lights the fog from below: the ground's reflection of the diffuse light
        (default), or also the fog column below each point, reflecting as a two-stream slab
        (``A = (1 − √(1−ϖ))/(1 + √(1−ϖ))`` blended with the ground by ``e^{−2κτ_below}``);
        "fog" brightens the sky seen through a height fog, darkens nothing.
    shadows : bool
        Screen-space sun shadows in the clear-day irradiance (otherwise every surface
        that faces the sun counts as lit).
    glow : bool
        Scatter the light of sources far brighter than the sky (lamps, the sun disc).
    steps : int
        Quadrature steps along each view ray for the in-scattered light.
    solver : {"transfer", "diffusion"}
        How the fog's scattered light is found (module docstring): discrete-ordinates source
        iteration in the fog box (default) or the earlier diffusion approximation of an
        unbounded layer (``medium_box_m``, ``ground_extent_m``, ``occlusion``,
        ``directions`` and ``iterations`` are then unused; ``upwelling`` is used by it only).
    medium_box_m : ((x0, y0, z0), (x1, y1, z1)), optional
        The box the fog fills, metres: x to the right and y forward (both horizontal, from
        the camera), z up from the fog base; must contain the camera. Default: unbounded
        sideways, from below the ground to ``layer_top_m``.
    ground : bool
        A Lambertian ground (``ground_albedo``) at the fog base; False: the environment's
        light also comes from below.
    ground_extent_m : ((x0, y0), (x1, y1)), optional
        Horizontal extent of the ground (same frame); default unbounded.
    occlusion : bool
        Screen-space occlusion of the fog's light and the sun by the scene in the depth map.
    directions : int
        Number of discrete directions (Fibonacci lattice) of the transfer solver.
    iterations : int
        Most source iterations of the transfer solver before the remaining scattering orders
        are summed as a geometric tail (Aitken).
    scattering_orders : int, optional
        Keep exactly the first ``n`` scattering orders (no tail), as a path tracer limited to
        ``max_depth = n + 1`` path vertices does; default: all orders.
    sky_edges : bool
        Unmix the pixels on the sky's edge (thin branches, outlines) into foreground and sky
        and fog each at its own distance (see :func:`_unmix_sky_edges`).
    lights : list of dict, optional
        Point lamps (night fog; see :func:`_lamp_light`): each ``{"position_m": (x, y, z),
        "intensity": (r, g, b)}`` with the position in the frame of ``medium_box_m`` (x right,
        y forward from the camera, z up from the fog base, metres) and the radiant intensity
        in the image's linear units per steradian (a sphere lamp of radiance ``L`` and radius
        ``r`` seen from outside: ``I = L·π r²``); optional ``"radius_m"`` (surface pixels
        within 1.5 radii of the centre are the lamp itself: emitters, not lit surfaces).
        Their light lands on the surfaces (dimmed along lamp → surface) and is scattered
        into every view ray. The image-space ``glow`` is then left out (the lamps' own
        in-scattering is their halo). Default: no lamps.
    lamp_shadows : bool
        Screen-space visibility of each lamp from each surface point (the depth map's scene
        in the way), used by both the clear and the fogged lamp irradiance.
    lamp_multiple : {"orders", "diffusion", "absorption", "solver"}
        Multiple scattering of the lamps' light (with ``multiple_scattering``):
        ``"orders"`` (default) — the view rays' fog lit by the lamp's fluence order by order of
        scattering, those beyond the first weighted by the probability of scattering again
        before leaving the fog (:mod:`.point_fluence`), the surfaces as ``"diffusion"``;
        ``"diffusion"`` (the eighth pass' default) — lamp → point paths dimmed at the diffusion
        decay rate ``σ√(3(1−ϖ))``; ``"absorption"`` (the earlier default) — dimmed by absorption only (see
        :func:`_lamp_light`); ``"solver"`` (transfer solver only) — their first-scattered light
        is a source of the transfer solver on its grid, which adds the higher orders (to the
        view rays and, through the fog's radiance, to the surfaces). On the dev night streets
        "solver" over-brightens the surfaces next to the lamps (the grid is coarse against
        the lamps' 1/d² fields): docs/fog.md.
    ray_stride_px : int, optional
        Run the view-ray quadrature on every ``ray_stride_px``-th pixel (each direction); every
        pixel then reads the cumulative in-scattered light of the four rays around it at its own
        distance, through its own exact transmittance, leaving out rays stopped by a nearer
        surface (:func:`prepare_physical_fog`; default: every pixel up to ~45 000 pixels).
    depth_precision_px : float, optional
        The disparity precision (px) of a depth estimated from a stereo pair: the surfaces'
        irradiance is then an expectation over the normals it leaves possible (:mod:`.normals`);
        default ``None``, an exact depth (its normals as they are).
    return_info : bool
        Also return a dict with the transmittance, in-scattered light and lighting used.

    Returns
    -------
    (M, N, 3) float32 linear RGB (and the info dict with ``return_info``).
    """
    prep = prepare_physical_fog(image, depth, camera=camera, camera_height_m=camera_height_m, pitch_deg=pitch_deg,
                                roll_deg=roll_deg, ray_stride_px=ray_stride_px, depth_precision_px=depth_precision_px)
    prep.keep_tables = False  # one render: nothing to keep for the next
    return prep.render(visibility_m=visibility_m, density_per_m=density_per_m, albedo=albedo, layer_top_m=layer_top_m,
                       height_falloff_per_m=height_falloff_per_m, sun=sun, sun_irradiance=sun_irradiance,
                       sky_radiance=sky_radiance, ground_albedo=ground_albedo, multiple_scattering=multiple_scattering,
                       upwelling=upwelling, shadows=shadows, glow=glow, steps=steps, solver=solver,
                       medium_box_m=medium_box_m, ground=ground, ground_extent_m=ground_extent_m, directions=directions,
                       iterations=iterations, occlusion=occlusion, scattering_orders=scattering_orders,
                       sky_edges=sky_edges, lights=lights, lamp_shadows=lamp_shadows, lamp_multiple=lamp_multiple,
                       return_info=return_info)


def _unmix_sky_edges(img, sky, band, pure_sky, T, ratio, L_in, out, *, r: int = 3):
    """Pixels on the sky's edge mix a foreground surface and the sky, ``I = αF + (1 − α)B``,
    while the depth map gives them one distance. With the sky's clear colour ``B`` known
    (the nearest pure-sky pixels within ``r`` pixels) and ``F`` the most foreground-like
    surface pixel there, ``α`` is the projection of ``B − I`` on ``B − F`` (matting against
    a known backing, Smith & Blinn 1996, "Blue screen matting"); the foreground part is
    fogged at the surface's distance and the sky part as the sky next to it."""
    from .._physical_kernels import unmix_sky_edges

    res = out.copy()
    unmix_sky_edges(img, sky, band[0].astype(np.int64), band[1].astype(np.int64), pure_sky, T, ratio, L_in, out, res, r)
    return res


#: a glow source is brighter than this many times the sky (:func:`_glow`)
_GLOW_FACTOR = 4.0


def _glow(img, z, T, Ls, albedo, camera, *, factor: float = _GLOW_FACTOR):
    """Forward-scattered halo of sources much brighter than the sky (lamps): the part of their
    light the fog scatters, ``ϖ(1 − T)``, spread with an energy-normalised ``1/(γ² + γ₀²)``
    kernel (small-angle point-source single scattering, Sun et al. 2005), γ₀ one pixel."""
    from scipy.signal import fftconvolve

    thresh = factor * max(float(np.max(Ls)), 1e-6)
    src = np.where((img.max(axis=-1) > thresh)[..., None], img, 0.0)
    if not src.any():
        return 0.0
    h, w = z.shape
    r = max(8, min(h, w) // 4)
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    ker = 1.0 / (x * x + y * y + 1.0)
    ker[r, r] = 0.0
    ker /= ker.sum()
    energy = src * (albedo * (1.0 - T))[..., None]
    out = np.stack([fftconvolve(energy[..., c], ker, mode="same") for c in range(3)], -1)
    return np.maximum(out, 0.0)  # what left the sources (T already removed it) lands around them
