"""The star panel of the editor: the preview job and the list of detected highlights."""

from __future__ import annotations

from reference.recipe import render_star_recipe

from .preview import encode_jpeg, to_srgb8


class StarEditing:
    """The star edits of :class:`~editor.session.EditSession` (a mixin: it uses the session's lock, recipe, depth and jobs)."""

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
            jpeg = encode_jpeg(to_srgb8(small))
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
