"""The editor's state: the pair, its depth, the preview, the recipe being edited and its history.

One :class:`EditSession` per ``stereofx edit`` process. Everything the user changes lives
in a recipe (:mod:`reference.recipe`) in full-resolution pixel coordinates; the preview
works on a reduced copy (at most ``max_preview_px`` pixels) and the export re-renders at
full resolution through the very functions ``stereofx fog --recipe`` uses, so a replayed
recipe gives the same pixels.

Long work (depth, refinement, matting, bokeh, stars, export) runs in :class:`Job` threads
that report a stage and a fraction; the page polls them and stays interactive. At most
:data:`MAX_CONCURRENT_JOBS` of them compute at once (the others report that they wait), and
every request's work is bounded before it starts (texture size from its header, σ, stroke
count, length and radius), so a hostile or careless request never stalls the others. The
matte is cached per scribble set (preview and full resolution), so bokeh, the
``matting-layered`` refinement and the export reuse it. Fog
re-renders synchronously on the preview (one fused pass of
:meth:`reference.effects.Prepared.render_srgb8`).

This module holds what every panel shares (the pair and its depth, refinement, the recipe and
its undo history, export, the state the page polls); each effect's own edits are a mixin of
their own: :mod:`editor.fog_editing`, :mod:`editor.bokeh_editing`, :mod:`editor.star_editing`
(the jobs in :mod:`editor.jobs`, the preview encodings in :mod:`editor.preview`).
"""

from __future__ import annotations

import copy
import math
import threading
from pathlib import Path

import numpy as np

from reference.errors import StereofxError
from reference.recipe import (EFFECTS, default_recipe, fog_camera, load_depth, load_texture, render_bokeh_recipe,
                              render_fog, render_star_recipe, scribble_image, validate_recipe)

from .bokeh_editing import MATTE_CACHE, BokehEditing
from .fog_editing import FogEditing
from .jobs import MAX_CONCURRENT_JOBS, Job
from .preview import encode_jpeg, encode_png, preview_scale, to_srgb8
from .star_editing import StarEditing

# the names tests and the server import from here (the session's parts live in the modules above)
__all__ = ["EditSession", "Job", "MAX_CONCURRENT_JOBS", "MATTE_CACHE", "preview_scale", "encode_jpeg", "encode_png"]

MAX_HISTORY = 200


class EditSession(FogEditing, BokehEditing, StarEditing):
    """State of one editing session (thread-safe: every change holds :attr:`lock`).

    Parameters
    ----------
    left, right : path
        The stereo pair (a scene folder's ``calib.txt`` beside LEFT is used, as by the CLI).
    out_dir : path
        Where exports (result, recipe, mask, matte, texture) are written.
    disparity, calib, uncalibrated, matcher, max_disparity, refine
        How depth is obtained (as the effect commands' options).
    max_preview_px : int
        Preview size cap (pixels); 2 Mpx by default.
    views, views_format : str
        ``views="both"``: the export renders the edit on both views (:mod:`reference.views`)
        and writes them as ``views_format`` (:func:`reference.io.write_views`).
    """

    def __init__(self, left, right, *, out_dir, disparity=None, calib=None, uncalibrated: bool = False,
                 matcher: str = "default", max_disparity: int | None = None, refine: str | None = "segment-median",
                 max_preview_px: int = 2_000_000, views: str = "left", views_format: str = "pair"):
        from reference import io

        self.left_path, self.right_path = str(Path(left).resolve()), str(Path(right).resolve())
        if views not in ("left", "both"):
            raise StereofxError(f"views must be 'left' or 'both', got {views!r}")
        io.views_format(f"x.{'mpo' if views_format == 'mpo' else 'png'}", views_format)  # a clear error early
        self.views, self.views_format = views, views_format
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.lock = threading.RLock()
        rec = default_recipe()
        rec["depth"].update(disparity=None if disparity is None else str(Path(disparity).resolve()),
                            calib=None if calib is None else str(Path(calib).resolve()), uncalibrated=bool(uncalibrated),
                            matcher=matcher, max_disparity=max_disparity,
                            refine=None if refine in (None, "", "none") else refine)
        self.left = io.read_image(self.left_path)  # fails early on a bad path
        h, w = self.left.shape[:2]
        rec["size"] = [w, h]
        self.recipe = validate_recipe(rec)
        self.history = [self.recipe]
        self.pos = 0
        self.scale = preview_scale(w, h, int(max_preview_px))
        self.preview_size = (max(1, round(w * self.scale)), max(1, round(h * self.scale)))
        self.jobs = {n: Job(n) for n in ("depth", "refine", "matte", "bokeh", "star", "export")}
        self.pair = None
        self.depth = None
        self.camera = None
        self.renderer = None
        self.highlights = []
        self.matte_preview = None
        self.bokeh_preview = None
        self.star_preview = None
        self._mask_p = None
        self._mask_n = 0
        self._texture_p = None
        self._texture_key = None
        self._frame = None
        self._mattes: dict = {}
        self.version = 0
        import cv2

        pw, ph = self.preview_size
        self.left_p = np.ascontiguousarray(cv2.resize(self.left, (pw, ph), interpolation=cv2.INTER_AREA)
                                           if self.scale < 1 else self.left)
        self.original_jpeg = encode_jpeg(to_srgb8(self.left_p))

    # -- coordinates ------------------------------------------------------------------
    def to_preview(self, pts) -> np.ndarray:
        p = np.asarray(pts, dtype=np.float64)
        return (p + 0.5) * self.scale - 0.5

    # -- depth ------------------------------------------------------------------------
    def start_depth(self) -> None:
        def work(job):
            job.report(0.05, "computing depth (matching and refinement)")
            with self.lock:
                rec = self.recipe
            pair = load_depth(rec, self.left_path, self.right_path)
            pair.uncalibrated = rec["depth"]["uncalibrated"]
            job.report(0.8, "preparing the preview")
            self._set_depth(pair, pair.result.disparity)
            job.report(0.9, "finding highlights")
            from reference.highlights import find_highlights

            hs = find_highlights(pair.left)
            with self.lock:
                self.highlights = hs
            return {"size": rec["size"], "preview": list(self.preview_size)}

        self.jobs["depth"].start(work)

    @property
    def ready(self) -> bool:
        return self.renderer is not None

    def _need_ready(self):
        if not self.ready:
            raise StereofxError("depth is not ready yet")

    def _set_depth(self, pair, disparity) -> None:
        import cv2

        depth = pair.result.camera.depth(disparity) if disparity is not pair.result.disparity else pair.result.depth
        pw, ph = self.preview_size
        depth_p = cv2.resize(depth, (pw, ph), interpolation=cv2.INTER_NEAREST) if self.scale < 1 else depth
        if np.isnan(depth_p).any() or np.isnan(depth).any():
            raise StereofxError("the depth has invalid pixels; choose a refinement strategy (not 'none')")
        cam = fog_camera(pair)
        cam_p = None if cam is None else (cam.scaled(self.scale) if self.scale < 1 else cam)
        with self.lock:
            self.pair, self.depth, self.disparity, self.camera = pair, depth, disparity, cam
            self.depth_p = np.ascontiguousarray(depth_p, dtype=np.float32)
            self.camera_p = cam_p
            self.renderer = self._prepare_fog()
            self._variants = set()
            self._phys = None  # the physical model's prepared preview (made when first chosen)
            self._mask_p, self._mask_n = None, 0
            self.version += 1

    def start_refine(self, method: str | None, *, commit: bool = True) -> None:
        from reference.refine import refine_name

        method = refine_name(method, option="refinement")
        self._need_ready()
        with self.lock:
            scr = self.recipe["bokeh"]["scribbles"]

        def work(job):
            job.report(0.1, f"refining the disparity ({method or 'none'})")
            pair = self.pair
            if method is None:
                disp = pair.result.raw
            else:
                from reference.refine import refine

                extras = {}
                if scr:  # the editor's scribbles (and their cached matte) for the strategies that use them
                    h, w = pair.left.shape[:2]
                    extras["scribbles"] = scribble_image((h, w), scr)
                    if method == "matting-layered":
                        job.report(0.15, "matting the scribbled subject (full resolution)")
                        matte = self.matte(scr, full=True)
                        if matte is not None:
                            extras["alpha"] = matte
                disp = refine(pair.result.raw, pair.left, method=method, **extras)
            job.report(0.8, "preparing the preview")
            # a fresh PairInput view with this refinement, as load_pair would have made it
            from reference.pipeline import DepthResult

            res = DepthResult(camera=pair.result.camera, raw=pair.result.raw, disparity=disp,
                              depth=pair.result.camera.depth(disp), report=pair.result.report)
            new = copy.copy(pair)
            new.result = res
            self._set_depth(new, disp)
            if commit:  # recorded only once it worked: a failed choice leaves the recipe (and menu) as it was
                with self.lock:
                    self._commit(lambda r: r["depth"].__setitem__("refine", method))
            return {"refine": method}

        self.jobs["refine"].start(work)

    # -- history ------------------------------------------------------------------------
    # Recipes are treated as immutable values (copy on write): a change makes new section dicts
    # and new lists, so history entries are shared, never copied, and a slider move costs no
    # deep copy or re-validation of hundreds of stroke points. Callers validate what they add.
    def _copy(self) -> dict:
        return {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.recipe.items()}

    def _commit(self, change) -> None:
        """Apply ``change(shallow_copy)`` (already validated values) and record it as one undo step."""
        rec = self._copy()
        change(rec)
        self._apply(rec)
        del self.history[self.pos + 1:]
        self.history.append(rec)
        if len(self.history) > MAX_HISTORY:
            self.history.pop(0)
        self.pos = len(self.history) - 1

    def _apply(self, rec: dict) -> None:
        old = self.recipe
        self.recipe = rec
        if rec["fog"]["strokes"][:self._mask_n] != old["fog"]["strokes"][:self._mask_n]:
            self._mask_p, self._mask_n = None, 0
        self.version += 1

    def _validated(self, section: str, values: dict) -> dict:
        """``values`` checked against the recipe schema (with the section's other scalar keys)."""
        cur = {k: v for k, v in self.recipe[section].items() if k not in ("strokes", "scribbles")}
        cur.update(values)
        checked = validate_recipe({"stereofx_recipe": 1, section: cur})[section]
        return {k: checked[k] for k in values}

    def set_section(self, section: str, values: dict, *, commit: bool) -> None:
        """Update keys of the fog/bokeh/star section (validated); ``commit`` records an undo step."""
        if section not in EFFECTS:
            raise StereofxError(f"section must be one of {', '.join(EFFECTS)}, got {section!r}")
        protected = {"fog": {"strokes", "texture"}, "bokeh": {"scribbles"}, "star": set()}[section]
        bad = set(values) & protected
        if bad:
            raise StereofxError(f"{sorted(bad)} cannot be set here; use their own requests")
        if section == "fog" and values.get("sigma_px") is not None:
            from reference.validation import blur_sigma

            blur_sigma(values["sigma_px"], self.left.shape, "sigma_px")  # before it is stored (kernel ∝ σ)
        with self.lock:
            checked = self._validated(section, values)
            if commit:
                self._commit(lambda r: r[section].update(checked))
            else:
                rec = self._copy()
                rec[section].update(checked)
                self._apply(rec)

    def undo(self) -> bool:
        return self._step(-1)

    def redo(self) -> bool:
        return self._step(+1)

    def _step(self, d: int) -> bool:
        with self.lock:
            new = self.pos + d
            if not 0 <= new < len(self.history):
                return False
            refine_before = self.recipe["depth"]["refine"]
            self.pos = new
            self._apply(self.history[new])
            refine_after = self.recipe["depth"]["refine"]
        if refine_after != refine_before and self.ready:
            # re-run the refinement the restored state names (without a new undo step)
            self.start_refine(refine_after, commit=False)
        return True



















    # -- depth view -----------------------------------------------------------------
    def depth_png(self, kind: str) -> bytes:
        import cv2

        self._need_ready()
        if kind not in ("raw", "refined"):
            raise StereofxError(f"depth view must be 'raw' or 'refined', got {kind!r}")
        d = self.pair.result.raw if kind == "raw" else self.disparity
        pw, ph = self.preview_size
        d = cv2.resize(d, (pw, ph), interpolation=cv2.INTER_NEAREST) if self.scale < 1 else d
        finite = d[np.isfinite(d)]
        lo, hi = (float(np.percentile(finite, 1)), float(np.percentile(finite, 99))) if finite.size else (0, 1)
        v = np.clip((np.nan_to_num(d, nan=lo) - lo) / max(hi - lo, 1e-6), 0, 1)
        col = cv2.applyColorMap(np.round(v * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1].copy()
        col[~np.isfinite(d)] = 0
        return encode_png(col)

    # -- export ---------------------------------------------------------------------
    def start_export(self, effect: str) -> None:
        """Full-resolution result + recipe (+ mask, matte) into :attr:`out_dir` (background job)."""
        from reference import io
        from reference.output import write_result
        from reference.recipe import write_recipe

        if effect not in EFFECTS:
            raise StereofxError(f"export effect must be one of {', '.join(EFFECTS)}, got {effect!r}")
        self._need_ready()
        with self.lock:
            rec = dict(self.recipe)
            rec["effect"] = effect
            if effect == "fog":
                rec["density_curve"] = self.curve()
        if self.views == "both":
            return self._start_export_both(effect, rec)

        def work(job):
            out = self.out_dir
            files = {}
            if effect == "fog":
                job.report(0.1, "painting the mask at full resolution")
                from reference.recipe import fog_mask

                mask = fog_mask(self.left.shape, self.depth, rec["fog"]["strokes"])
                if mask is not None:
                    io.write_mask(out / "mask.png", mask, bit_depth=16)
                    files["mask"] = "mask.png"
                job.report(0.4, "rendering fog at full resolution")
                img = render_fog(self.left, self.depth, rec, camera=self.camera, base=out, mask=mask)
            elif effect == "bokeh":
                job.report(0.1, "matting at full resolution")
                matte = self.matte(rec["bokeh"]["scribbles"], full=True)
                if matte is not None:
                    io.write_mask(out / "matte.png", matte, bit_depth=16)
                    files["matte"] = "matte.png"
                job.report(0.4, "rendering bokeh at full resolution")
                img, _ = render_bokeh_recipe(self.left, self.depth, rec, camera=self.pair.result.camera,
                                             disparity=self.disparity, matte=matte)
            else:
                job.report(0.3, "rendering stars at full resolution")
                img, _ = render_star_recipe(self.left, self.disparity, rec, highlights=self.highlights)
            job.report(0.9, "writing files")
            write_result(out / f"{effect}.png", img)
            write_recipe(out / "edit.json", rec)
            files.update(result=f"{effect}.png", recipe="edit.json")
            return {"effect": effect, "folder": str(out.resolve()), "files": files}

        self.jobs["export"].start(work)

    def _start_export_both(self, effect: str, rec: dict) -> None:
        """``--views both``: the edit on both views by :mod:`reference.views` (depth, mask, matte,
        focus and highlights decided on the left view and carried to the right), written as
        :attr:`views_format`, with the recipe."""
        from reference import io, views
        from reference.pipeline import default_max_disparity
        from reference.recipe import fog_mask, fog_params, write_recipe

        if effect == "fog" and rec["fog"].get("model", "thesis") == "physical":
            raise StereofxError("--views both renders the thesis fog; choose the thesis model to export both views")

        def work(job):
            out, pair, d = self.out_dir, self.pair, self.disparity
            d_right = None
            if not rec["depth"]["disparity"]:  # a given left disparity: the right one comes from it alone
                job.report(0.05, "matching the right view")
                max_d = rec["depth"]["max_disparity"] or default_max_disparity(pair.left.shape[1], calib=pair.calib)
                d_right = views.match_right(pair.left, pair.right, method=rec["depth"]["matcher"],
                                            max_disparity=int(max_d))
            files = {}
            job.report(0.3, f"rendering {effect} on both views at full resolution")
            if effect == "fog":
                f = rec["fog"]
                mask = fog_mask(self.left.shape, self.depth, f["strokes"])
                if mask is not None:
                    io.write_mask(out / "mask.png", mask, bit_depth=16)
                    files["mask"] = "mask.png"
                tex = None if not f["texture"] else load_texture(
                    Path(f["texture"]) if Path(f["texture"]).is_absolute() else out / f["texture"], self.left.shape)
                v = views.fog_views(pair.left, pair.right, d, disparity_right=d_right, camera=self.camera, mask=mask,
                                    texture=tex, distance=f["distance"], gamma_space=f["gamma_space"],
                                    sky_distance_m=math.inf if f["sky_distance_m"] is None else f["sky_distance_m"],
                                    **fog_params(f))
            elif effect == "bokeh":
                b = rec["bokeh"]
                matte = self.matte(b["scribbles"], full=True)
                if matte is not None:
                    io.write_mask(out / "matte.png", matte, bit_depth=16)
                    files["matte"] = "matte.png"
                fp = None if b["focus_point"] is None else tuple(b["focus_point"])
                v = views.bokeh_views(pair.left, pair.right, d, disparity_right=d_right, camera=pair.result.camera,
                                      f_number=b["f_number"], focus_point=fp, alpha=matte if fp is None else None,
                                      aperture=b["aperture"], swirl=b["swirl"], seed=0)
            else:
                s = rec["star"]
                v = views.star_views(pair.left, pair.right, d, disparity_right=d_right, texture=s["texture"],
                                     strength=s["strength"], variations=s["variations"], seed=s["seed"],
                                     exclude=s["disabled"])
            job.report(0.9, "writing files")
            name = f"{effect}.mpo" if self.views_format == "mpo" else f"{effect}.png"
            paths = io.write_views(out / name, v.left, v.right, form=self.views_format)
            write_recipe(out / "edit.json", rec)
            files.update(views=[p.name for p in paths], recipe="edit.json")
            return {"effect": effect, "folder": str(out.resolve()), "files": files, "views": self.views_format}

        self.jobs["export"].start(work)

    # -- state for the page ------------------------------------------------------------
    def state(self) -> dict:
        with self.lock:
            from reference.refine import REFINERS

            return {"ready": self.ready, "version": self.version, "recipe": self.recipe,
                    "size": self.recipe["size"], "preview": list(self.preview_size), "scale": self.scale,
                    "undo": self.pos > 0, "redo": self.pos < len(self.history) - 1,
                    "jobs": {n: j.status() for n, j in self.jobs.items()},
                    "refiners": sorted(REFINERS), "calibrated": self.camera is not None,
                    "highlights": self.highlight_list() if self.ready else []}
