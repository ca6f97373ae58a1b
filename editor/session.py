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
:meth:`reference.fog.FogRenderer.render_srgb8`).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import threading
import time
from pathlib import Path

import numpy as np

from reference.errors import StereofxError
from reference.recipe import (EFFECTS, default_recipe, density_curve, fog_camera, load_depth, load_texture,
                              matte_from_scribbles, render_bokeh_recipe, render_fog, render_star_recipe,
                              scribble_image, validate_recipe)

__all__ = ["EditSession", "Job", "preview_scale", "encode_jpeg", "encode_png"]

MAX_HISTORY = 200
#: Background computations running at once (matching, matting, bokeh, export); more wait their turn.
MAX_CONCURRENT_JOBS = 2
_JOB_SLOTS = threading.BoundedSemaphore(MAX_CONCURRENT_JOBS)
#: Mattes kept (per scribble set and resolution).
MATTE_CACHE = 6


def preview_scale(width: int, height: int, max_pixels: int) -> float:
    """Factor ≤ 1 that brings a ``width × height`` image to at most ``max_pixels``."""
    return min(1.0, math.sqrt(max_pixels / float(width * height)))


def encode_jpeg(rgb8: np.ndarray, quality: int = 88) -> bytes:
    import cv2

    # cvtColor is a vectorised pass; a numpy channel flip + copy costs more than the encoding itself
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb8, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise StereofxError("could not encode the preview")
    return buf.tobytes()


def encode_png(img: np.ndarray) -> bytes:
    import cv2

    a = np.ascontiguousarray(img[..., ::-1] if img.ndim == 3 and img.shape[2] == 3 else
                             (img[..., [2, 1, 0, 3]] if img.ndim == 3 else img))
    ok, buf = cv2.imencode(".png", a, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise StereofxError("could not encode the preview")
    return buf.tobytes()


def _to_srgb8(linear: np.ndarray) -> np.ndarray:
    from reference.color import linear_to_srgb

    return np.round(np.clip(linear_to_srgb(np.clip(linear, 0, 1)), 0, 1) * 255).astype(np.uint8)


class Job:
    """A background computation with a stage message and a fraction done (for the page's progress bar)."""

    def __init__(self, name: str):
        self.name = name
        self.state = "idle"  # idle | running | done | error
        self.message = ""
        self.fraction = 0.0
        self.error = None
        self.result = None
        self.started = None
        self.finished = None
        self.generation = 0
        self._thread = None
        self._lock = threading.Lock()

    def status(self) -> dict:
        elapsed = None
        if self.started is not None:
            elapsed = (self.finished or time.monotonic()) - self.started
        return {"name": self.name, "state": self.state, "message": self.message, "fraction": round(self.fraction, 3),
                "error": self.error, "generation": self.generation,
                "elapsed_s": None if elapsed is None else round(elapsed, 2),
                "result": self.result if isinstance(self.result, (dict, type(None))) else None}

    def report(self, fraction: float, message: str) -> None:
        self.fraction = float(fraction)
        self.message = message

    def start(self, fn) -> int:
        """Run ``fn(job)`` in a thread; a newer start supersedes an older run's result."""
        with self._lock:
            self.generation += 1
            gen = self.generation
            self.state, self.error, self.fraction, self.message = "running", None, 0.0, "starting"
            self.started, self.finished = time.monotonic(), None

        def target():
            try:
                if not _JOB_SLOTS.acquire(blocking=False):
                    self.message = f"waiting: {MAX_CONCURRENT_JOBS} other computations are running"
                    _JOB_SLOTS.acquire()
                try:
                    if gen != self.generation:  # superseded while it waited: nothing to do
                        return
                    result = fn(self)
                finally:
                    _JOB_SLOTS.release()
            except StereofxError as exc:
                with self._lock:
                    if gen == self.generation:
                        self.state, self.error, self.finished = "error", str(exc), time.monotonic()
                return
            except Exception as exc:  # reported to the page, never a traceback
                with self._lock:
                    if gen == self.generation:
                        self.state, self.error = "error", f"{type(exc).__name__}: {str(exc)[:300]}"
                        self.finished = time.monotonic()
                return
            with self._lock:
                if gen == self.generation:
                    self.state, self.result, self.fraction, self.message = "done", result, 1.0, "done"
                    self.finished = time.monotonic()

        t = threading.Thread(target=target, name=f"stereofx-edit-{self.name}", daemon=True)
        self._thread = t
        t.start()
        return gen

    def wait(self, timeout: float | None = None) -> None:
        t = self._thread
        if t is not None:
            t.join(timeout)


class EditSession:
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
        self.original_jpeg = encode_jpeg(_to_srgb8(self.left_p))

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

        from reference.fog import FogRenderer, default_sigma

        depth = pair.result.camera.depth(disparity) if disparity is not pair.result.disparity else pair.result.depth
        pw, ph = self.preview_size
        depth_p = cv2.resize(depth, (pw, ph), interpolation=cv2.INTER_NEAREST) if self.scale < 1 else depth
        if np.isnan(depth_p).any() or np.isnan(depth).any():
            raise StereofxError("the depth has invalid pixels; choose a refinement strategy (not 'none')")
        cam = fog_camera(pair)
        cam_p = None if cam is None else (cam.scaled(self.scale) if self.scale < 1 else cam)
        with self.lock:
            f = self.recipe["fog"]
            sigma_full = f["sigma_px"] or default_sigma(self.left.shape)
            self.pair, self.depth, self.disparity, self.camera = pair, depth, disparity, cam
            self.depth_p = np.ascontiguousarray(depth_p, dtype=np.float32)
            self._renderer_args = dict(camera=cam_p, sigma_px=sigma_full * self.scale, distance=f["distance"],
                                       sky_distance_m=math.inf if f["sky_distance_m"] is None else f["sky_distance_m"],
                                       gamma_space=f["gamma_space"])
            self.renderer = FogRenderer(self.left_p, self.depth_p, **self._renderer_args)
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

    # -- fog ------------------------------------------------------------------------
    def add_stroke(self, stroke: dict) -> None:
        from reference.fog import Stroke

        self._need_ready()
        from reference.fog.brush import MAX_STROKES, check_stroke

        if isinstance(stroke, dict) and isinstance(stroke.get("points"), list) and len(stroke["points"]) > 20000:
            raise StereofxError("a stroke may have at most 20000 points")  # before converting them
        obj = Stroke.from_dict(stroke)
        h, w = self.left.shape[:2]
        check_stroke(obj, (h, w))  # points near the image, radius, samples, painting work
        if len(self.recipe["fog"]["strokes"]) >= MAX_STROKES:
            raise StereofxError(f"at most {MAX_STROKES} strokes; clear some first")
        s = obj.to_dict()
        if not any(-s["radius_px"] <= x < w + s["radius_px"] and -s["radius_px"] <= y < h + s["radius_px"]
                   for x, y in s["points"]):
            raise StereofxError(f"the stroke lies outside the {w}×{h} image")
        with self.lock:
            self._commit(lambda r: r["fog"].__setitem__("strokes", r["fog"]["strokes"] + [s]))

    def clear_strokes(self) -> None:
        with self.lock:
            self._commit(lambda r: r["fog"].__setitem__("strokes", []))

    def mask_preview(self) -> np.ndarray | None:
        """The fog mask at preview size (strokes scaled), painted incrementally."""
        from reference.fog import paint_mask

        with self.lock:
            strokes = self.recipe["fog"]["strokes"]
            if not strokes:
                return None
            if self._mask_p is None or self._mask_n > len(strokes):
                self._mask_p, self._mask_n = np.zeros(self.depth_p.shape, np.float32), 0
            base, done, depth_p = self._mask_p, self._mask_n, self.depth_p
            new = strokes[done:]
            if not new:
                return base
        # painted without the lock (it can take a while): other requests go on meanwhile
        scaled = [{**s, "points": self.to_preview(s["points"]).tolist(),
                   "radius_px": max(0.5, s["radius_px"] * self.scale)} for s in new]
        painted = paint_mask(base, depth_p, scaled)
        with self.lock:
            if self._mask_p is base and self._mask_n == done and self.depth_p is depth_p:
                self._mask_p, self._mask_n = painted, done + len(new)
            return painted

    def set_texture(self, data: bytes, suffix: str) -> None:
        import cv2

        from reference.io import encoded_size

        if len(data) == 0:
            raise StereofxError("the texture upload is empty")
        if data[:8] != b"\x89PNG\r\n\x1a\n" and data[:2] != b"\xff\xd8":
            raise StereofxError("the texture is not a PNG or JPEG image")
        encoded_size(data, "the texture")  # size from the header, refused before any decoding
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise StereofxError("the texture is not a PNG or JPEG image OpenCV can read")
        name = f"texture{suffix}"
        path = self.out_dir / name
        from reference.io import atomic_path

        with atomic_path(path) as tmp:
            Path(tmp).write_bytes(data)
        load_texture(path, self.left_p.shape)  # readable the way the replay reads it
        with self.lock:
            self._commit(lambda r: r["fog"].__setitem__("texture", name))
            self._texture_key = None

    def clear_texture(self) -> None:
        with self.lock:
            self._commit(lambda r: r["fog"].__setitem__("texture", None))

    def texture_preview(self):
        with self.lock:
            name = self.recipe["fog"]["texture"]
            if name is None:
                return None
            key = (name, (self.out_dir / name).stat().st_mtime_ns)
            if self._texture_key != key:
                self._texture_p = load_texture(self.out_dir / name, self.left_p.shape)
                self._texture_key = key
            return self._texture_p

    def render_fog_preview(self) -> tuple[bytes, float]:
        """The fog preview as JPEG and the render time in ms (render_srgb8 only)."""
        from reference.recipe import fog_params

        self._need_ready()
        if self.recipe["fog"].get("model") == "physical":
            return self._render_physical_preview()
        mask, texture = self.mask_preview(), self.texture_preview()  # the slow parts, before taking the lock
        with self.lock:
            f = self.recipe["fog"]
            p = fog_params(f)
            sigma = p.pop("sigma_px")
            if sigma is not None:
                sigma *= self.scale
            mask, texture = self.mask_preview(), self.texture_preview()  # up to date (cheap now)
            if self._frame is None or self._frame.shape != self.left_p.shape:
                self._frame = np.empty(self.left_p.shape, np.uint8)
            # The renderer caches one blurred image per σ and one length map per height fog (each a
            # full preview-sized array): dragging σ or the height-fog sliders through many values would
            # pile them up, so start a fresh renderer after a few distinct ones (costs one preparation).
            self._variants.add((sigma, None if p["height_fog"] is None else p["height_fog"], f["distance"],
                                f["sky_distance_m"], f["gamma_space"]))
            if len(self._variants) > 6:
                from reference.fog import FogRenderer

                self.renderer = FogRenderer(self.left_p, self.depth_p, **self._renderer_args)
                self._variants = set()
            t0 = time.perf_counter()
            self.renderer.render_srgb8(sigma_px=sigma, mask=mask, texture=texture, distance=f["distance"],
                                       sky_distance_m=math.inf if f["sky_distance_m"] is None else f["sky_distance_m"],
                                       gamma_space=f["gamma_space"], out=self._frame, **p)
            ms = (time.perf_counter() - t0) * 1000
            return encode_jpeg(self._frame), ms

    def _render_physical_preview(self) -> tuple[bytes, float]:
        """The physical model's preview (issue 23): prepared once per depth on the preview
        (:func:`reference.fog.prepare_physical_fog`), re-rendered for each visibility / layer top / sun."""
        from reference.fog import prepare_physical_fog
        from reference.recipe import physical_fog_of

        with self.lock:
            f = dict(self.recipe["fog"])
            cam_p = self._renderer_args["camera"]
            if getattr(self, "_phys", None) is None:
                holder = physical_fog_of(f, camera=cam_p)  # refuses relative depth
                self._phys = (holder, prepare_physical_fog(self.left_p, self.depth_p, camera=cam_p))
            phys = self._phys
        holder, scene = phys
        holder.f = f
        t0 = time.perf_counter()
        out = scene.render(**holder.params(self.depth_p))
        ms = (time.perf_counter() - t0) * 1000
        return encode_jpeg(_to_srgb8(out)), ms

    def curve(self, n: int = 96) -> dict:
        """Fog amount vs distance for the plot beside the arc (0 … the 98th percentile of the distances)."""
        self._need_ready()
        with self.lock:
            f = self.recipe["fog"]
            g = self.renderer.length(distance=f["distance"])
            finite = g[np.isfinite(g)]
            top = float(np.percentile(finite, 98)) if finite.size else 1.0
            lengths = np.linspace(0.0, max(top, 1e-6), n)
            out = density_curve(f, lengths, scale=self.renderer.scale)
            out["unit"] = "m" if self.camera is not None else "depth units"
            return out

    # -- bokeh ----------------------------------------------------------------------
    def add_scribble(self, scribble: dict) -> None:
        self._need_ready()
        if isinstance(scribble, dict) and isinstance(scribble.get("points"), list) and len(scribble["points"]) > 20000:
            raise StereofxError("a scribble may have at most 20000 points")
        checked = validate_recipe({"stereofx_recipe": 1, "bokeh": {"scribbles": [scribble]}})["bokeh"]["scribbles"][0]
        h, w = self.left.shape[:2]
        span, diag = float(max(h, w)), math.hypot(h, w)
        pts = np.asarray(checked["points"], dtype=np.float64).reshape(-1, 2)
        if ((pts[:, 0] < -span) | (pts[:, 0] > w + span) | (pts[:, 1] < -span) | (pts[:, 1] > h + span)).any():
            raise StereofxError(f"a scribble's points must be within one image size of the {w}×{h} image")
        if checked["radius_px"] > diag:
            raise StereofxError(f"a scribble's radius_px must be at most the image's diagonal ({diag:.0f} px), "
                                f"got {checked['radius_px']:g}")
        if len(self.recipe["bokeh"]["scribbles"]) >= 10_000:
            raise StereofxError("at most 10000 scribbles; clear some first")
        with self.lock:
            self._commit(lambda r: r["bokeh"].__setitem__("scribbles", r["bokeh"]["scribbles"] + [checked]))

    def clear_scribbles(self) -> None:
        with self.lock:
            self._commit(lambda r: r["bokeh"].__setitem__("scribbles", []))

    def _preview_scribbles(self, scribbles):
        return [{**s, "points": self.to_preview(s["points"]).tolist(), "radius_px": max(0.5, s["radius_px"] * self.scale)}
                for s in scribbles]

    def matte(self, scribbles, *, full: bool = False):
        """The closed-form matte of ``scribbles`` (full-resolution coordinates) at preview size or full size,
        cached per scribble set: the matte job, bokeh, the matting-layered refinement and the export share it."""
        key = (full, hashlib.sha256(json.dumps(scribbles, sort_keys=True).encode()).hexdigest())
        with self.lock:
            if key in self._mattes:
                return self._mattes[key]
        m = (matte_from_scribbles(self.left, scribbles) if full else
             matte_from_scribbles(self.left_p, self._preview_scribbles(scribbles)))
        with self.lock:
            self._mattes[key] = m
            while len(self._mattes) > MATTE_CACHE:
                self._mattes.pop(next(iter(self._mattes)))
        return m

    def start_matte(self) -> None:
        """Matte at preview size from the scribbles (background job)."""
        self._need_ready()
        with self.lock:
            scr = self.recipe["bokeh"]["scribbles"]

        def work(job):
            job.report(0.1, "matting (closed form)")
            m = self.matte(scr)
            with self.lock:
                self.matte_preview = m
                self.version += 1
            return {"has_matte": m is not None}

        self.jobs["matte"].start(work)

    def start_bokeh(self) -> None:
        """Bokeh at preview size (background job): matte, then the lens blur."""
        self._need_ready()
        with self.lock:
            rec = self.recipe

        def work(job):
            b = rec["bokeh"]
            job.report(0.1, "matting the subject")
            matte = self.matte(b["scribbles"])  # cached: usually the matte job's
            with self.lock:
                self.matte_preview = matte
            job.report(0.4, "rendering bokeh")
            prec = rec
            if b["focus_point"] is not None:
                prec = {**rec, "bokeh": {**b, "focus_point": self.to_preview(b["focus_point"]).tolist()}}
            cam = self.pair.result.camera
            import cv2

            pw, ph = self.preview_size
            disp_p = (cv2.resize(self.disparity, (pw, ph), interpolation=cv2.INTER_NEAREST) * self.scale
                      if self.scale < 1 else self.disparity)
            img, _ = render_bokeh_recipe(self.left_p, self.depth_p, prec, matte=matte if matte is not None else None,
                                         camera=cam.scaled(self.scale) if self.scale < 1 else cam,
                                         disparity=disp_p)
            jpeg = encode_jpeg(_to_srgb8(img))
            with self.lock:
                self.bokeh_preview = jpeg
                self.version += 1
            return {"matte": matte is not None}

        self.jobs["bokeh"].start(work)

    def matte_png(self) -> bytes | None:
        with self.lock:
            m = self.matte_preview
            scr = self._preview_scribbles(self.recipe["bokeh"]["scribbles"])
        h, w = self.left_p.shape[:2]
        rgba = np.zeros((h, w, 4), np.uint8)
        if m is not None:  # subject tinted, background dimmed
            a = np.clip(m, 0, 1)
            rgba[..., 0] = 40
            rgba[..., 1] = 200
            rgba[..., 2] = 255
            rgba[..., 3] = np.round((1 - a) * 120).astype(np.uint8)
        s = scribble_image((h, w), scr)
        rgba[s == 255] = (60, 255, 60, 230)
        rgba[s == 0] = (255, 60, 60, 230)
        return encode_png(rgba)

    # -- star -----------------------------------------------------------------------
    def start_star(self) -> None:
        self._need_ready()
        with self.lock:
            rec = self.recipe

        def work(job):
            job.report(0.2, f"rendering stars on {len(self.highlights)} highlights (full resolution)")
            img, _ = render_star_recipe(self.left, self.disparity, rec, highlights=self.highlights)
            import cv2

            pw, ph = self.preview_size
            small = cv2.resize(img, (pw, ph), interpolation=cv2.INTER_AREA) if self.scale < 1 else img
            jpeg = encode_jpeg(_to_srgb8(small))
            with self.lock:
                self.star_preview = jpeg
                self.version += 1
            return {"highlights": len(self.highlights)}

        self.jobs["star"].start(work)

    def highlight_list(self) -> list[dict]:
        with self.lock:
            off = set(self.recipe["star"]["disabled"])
            return [{"index": h.index, "x": round(float(h.x), 1), "y": round(float(h.y), 1),
                     "radius_px": round(float(h.radius_px), 1), "color_class": h.color_class,
                     "enabled": h.index not in off} for h in self.highlights]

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
