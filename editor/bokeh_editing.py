"""The bokeh panel of the editor: matting scribbles, the matte (cached per scribble set and
resolution, shared with the ``matting-layered`` refinement and the export) and the bokeh preview job."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np

from reference.errors import StereofxError
from reference.recipe import matte_from_scribbles, render_bokeh_recipe, scribble_image, validate_recipe

from .preview import encode_jpeg, encode_png, to_srgb8

#: Mattes kept (per scribble set and resolution).
MATTE_CACHE = 6


class BokehEditing:
    """The bokeh edits of :class:`~editor.session.EditSession` (a mixin: it uses the session's lock, recipe, depth and jobs)."""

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
            jpeg = encode_jpeg(to_srgb8(img))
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
