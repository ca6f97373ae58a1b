"""Gallery of both-view effects (issue 22) on the Middlebury Motorcycle pair: docs/img/views/.

Half size (370×250), the left view's ground-truth disparity (holes filled from the
background), a right disparity matched from the pair for the left-right check — what
``stereofx bokeh|fog|star --views both`` does with ``--disparity``:

* ``bokeh_sbs.png`` — bokeh (f/1.4, focus on the engine), side by side (left | right);
* ``fog_anaglyph.png`` — fog, red-cyan anaglyph;
* ``bokeh_anaglyph.png`` — the bokeh pair as an anaglyph;
* ``star_both.mpo`` is not kept in the repository (a JPEG container); the command below writes one.

Run: ``.venv/bin/python benchmarks/gallery_views.py`` (a few seconds).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    import cv2

    from evaluation.disparity_metrics import interpolate_background
    from reference import io, views
    from reference.data import motorcycle

    os.environ.setdefault("STEREOFX_QUIET", "1")
    sc = motorcycle()
    h, w = sc.left.shape[0] // 2, sc.left.shape[1] // 2
    left = cv2.resize(sc.left, (w, h), interpolation=cv2.INTER_AREA)
    right = cv2.resize(sc.right, (w, h), interpolation=cv2.INTER_AREA)
    disp = interpolate_background(sc.disparity)[::2, ::2][:h, :w] / 2.0
    cam = sc.camera.scaled(0.5)
    matched = views.match_right(left, right, max_disparity=64)
    out = ROOT / "docs" / "img" / "views"
    out.mkdir(parents=True, exist_ok=True)
    b = views.bokeh_views(left, right, disp, disparity_right=matched, camera=cam, f_number=1.4,
                          focus_point=(185, 125))
    io.write_views(out / "bokeh_sbs.png", b.left, b.right, form="sbs")
    io.write_views(out / "bokeh_anaglyph.png", b.left, b.right, form="anaglyph")
    z = cam.depth(disp)
    f = views.fog_views(left, right, disp, disparity_right=matched, camera=cam,
                        density_per_m=float(np.log(2.0) / np.median(z[np.isfinite(z)])), air=(0.8, 0.82, 0.86))
    io.write_views(out / "fog_anaglyph.png", f.left, f.right, form="anaglyph")
    io.write_views(out / "fog_sbs.png", f.left, f.right, form="sbs")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
