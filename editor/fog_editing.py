"""The fog panel of the editor: depth-aware brush strokes, the mask, a density texture, the
preview render (prepared once by :func:`reference.effects.prepare`; thesis model: one fused pass,
:meth:`reference.effects.Prepared.render_srgb8`; physical model: its prepared scene re-rendered)
and the fog-vs-distance curve."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from reference.errors import StereofxError
from reference.recipe import density_curve, load_texture

from .preview import encode_jpeg, to_srgb8


class FogEditing:
    """The fog edits of :class:`~editor.session.EditSession` (a mixin: it uses the session's lock, recipe, depth and preview)."""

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

    def _preview_params(self):
        """The recipe's thesis fog params on the preview: its blur scaled to the preview's size."""
        from reference.fog import default_sigma
        from reference.recipe import thesis_fog_params

        f = self.recipe["fog"]
        return thesis_fog_params(f, sigma_px=(f["sigma_px"] or default_sigma(self.left.shape)) * self.scale)

    def _prepare_fog(self):
        """The thesis fog prepared on the preview (:func:`reference.effects.prepare`)."""
        from reference.effects import prepare

        return prepare("fog", self.left_p, self.depth_p, camera=self.camera_p, params=self._preview_params())

    def render_fog_preview(self) -> tuple[bytes, float]:
        """The fog preview as JPEG and the render time in ms (render_srgb8 only)."""
        self._need_ready()
        if self.recipe["fog"].get("model") == "physical":
            return self._render_physical_preview()
        mask, texture = self.mask_preview(), self.texture_preview()  # the slow parts, before taking the lock
        with self.lock:
            p = self._preview_params()
            mask, texture = self.mask_preview(), self.texture_preview()  # up to date (cheap now)
            if self._frame is None or self._frame.shape != self.left_p.shape:
                self._frame = np.empty(self.left_p.shape, np.uint8)
            # The renderer caches one blurred image per σ and one length map per height fog (each a
            # full preview-sized array): dragging σ or the height-fog sliders through many values would
            # pile them up, so start a fresh renderer after a few distinct ones (costs one preparation).
            self._variants.add((p.sigma_px, p.height_fog, p.distance, p.sky_distance_m, p.gamma_space))
            if len(self._variants) > 6:
                self.renderer = self._prepare_fog()
                self._variants = set()
            t0 = time.perf_counter()
            self.renderer.render_srgb8(p, mask=mask, texture=texture, out=self._frame)
            ms = (time.perf_counter() - t0) * 1000
            return encode_jpeg(self._frame), ms

    def _render_physical_preview(self) -> tuple[bytes, float]:
        """The physical model's preview (issue 23): prepared once per depth on the preview
        (:func:`reference.effects.prepare`), re-rendered for each visibility / layer top / sun."""
        from reference.effects import prepare
        from reference.params import PhysicalFogParams
        from reference.recipe import depth_precision, physical_fog_of

        with self.lock:
            f = dict(self.recipe["fog"])
            holder = physical_fog_of(f, camera=self.camera_p,  # refuses relative depth
                                     depth_precision_px=depth_precision(self.recipe))
            params = PhysicalFogParams(**holder.params(self.depth_p))
            if getattr(self, "_phys", None) is None:
                self._phys = prepare("fog", self.left_p, self.depth_p, model="physical", camera=self.camera_p,
                                     params=params)
            phys = self._phys
            # live: the light solved on every k-th pixel and upsampled (render(preview=True)); the export
            # renders the full image exactly
            phys.engine.live_preview = True
        t0 = time.perf_counter()
        out = holder.exposed(phys.render(params).image, self.left_p)  # as the export: re-exposed (recipe "exposure")
        ms = (time.perf_counter() - t0) * 1000
        return encode_jpeg(to_srgb8(out)), ms

    def curve(self, n: int = 96) -> dict:
        """Fog amount vs distance for the plot beside the arc (0 … the 98th percentile of the distances)."""
        self._need_ready()
        with self.lock:
            f = self.recipe["fog"]
            g = self.renderer.engine.length(distance=f["distance"])  # the thesis fog's path lengths
            finite = g[np.isfinite(g)]
            top = float(np.percentile(finite, 98)) if finite.size else 1.0
            lengths = np.linspace(0.0, max(top, 1e-6), n)
            out = density_curve(f, lengths, scale=self.renderer.engine.scale)
            out["unit"] = "m" if self.camera is not None else "depth units"
            return out
