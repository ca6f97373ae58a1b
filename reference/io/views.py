"""Both views of an effect (issue 22): two files, side by side, red-cyan anaglyph, or MPO."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..color import linear_to_srgb
from ..errors import StereofxError
from .files import atomic_path
from .images import write_image


#: output forms of a left/right result pair (:func:`write_views`)
VIEW_FORMATS = ("pair", "sbs", "anaglyph", "mpo")

def _two_views(left, right):
    a = np.asarray(left, dtype=np.float32)
    b = np.asarray(right, dtype=np.float32)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape != b.shape:
        raise StereofxError(f"left and right views must be two (M, N, 3) images of one size, got {a.shape} and "
                            f"{b.shape}")
    return a, b


def side_by_side(left, right) -> np.ndarray:
    """Left | right in one image ``(M, 2N, 3)`` (parallel viewing; the half-SBS input of 3D TVs and VR players)."""
    a, b = _two_views(left, right)
    return np.concatenate([a, b], axis=1)


def anaglyph(left, right) -> np.ndarray:
    """Red-cyan anaglyph ``(M, N, 3)``: red from the left view, green and blue from the right.

    A channel is taken whole, so it does not matter whether the values are linear or
    encoded (red filter over the left eye, as red-cyan glasses have it).
    """
    a, b = _two_views(left, right)
    out = b.copy()
    out[..., 0] = a[..., 0]
    return out


def write_mpo(path, left, right, *, quality: int = 95) -> Path:
    """The CIPA DC-007 multi-picture format 3D cameras write: two baseline JPEG frames, left first.

    Linear float views are clipped, sRGB-encoded and quantised to 8 bits (as :func:`write_image`).
    Written by Pillow (``save_all`` with ``format="MPO"``); any MPO reader (Pillow's
    ``Image.open(...).n_frames == 2``, 3D viewers) opens it.
    """
    from PIL import Image

    a, b = _two_views(left, right)
    frames = []
    for v in (a, b):
        v = np.clip(np.nan_to_num(v, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
        frames.append(Image.fromarray(np.round(linear_to_srgb(v) * 255.0).astype(np.uint8), "RGB"))
    p = Path(path)
    with atomic_path(p) as tmp:
        frames[0].save(str(tmp), format="MPO", save_all=True, append_images=frames[1:], quality=int(quality))
    return p


def views_format(path, form: str | None = None) -> str:
    """The output form of :func:`write_views`: ``form`` if given, else ``"mpo"`` for a ``.mpo``
    file and ``"pair"`` for anything else."""
    if form is None:
        return "mpo" if Path(path).suffix.lower() == ".mpo" else "pair"
    if form not in VIEW_FORMATS:
        raise StereofxError(f"views format must be one of {', '.join(VIEW_FORMATS)}, got {form!r}")
    if form == "mpo" and Path(path).suffix.lower() not in (".mpo", ".jpg", ".jpeg"):
        raise StereofxError(f"an MPO file is a JPEG container: name it .mpo (or .jpg), got {Path(path).name}")
    return form


def view_paths(path, form: str | None = None) -> list[Path]:
    """The files :func:`write_views` writes: ``OUT_left.EXT`` and ``OUT_right.EXT`` for ``"pair"``, else ``OUT``."""
    p = Path(path)
    if views_format(p, form) == "pair":
        return [p.with_name(f"{p.stem}_left{p.suffix}"), p.with_name(f"{p.stem}_right{p.suffix}")]
    return [p]


def write_views(path, left, right, *, form: str | None = None, **write_options) -> list[Path]:
    """Write a left/right result pair in one of :data:`VIEW_FORMATS` (see :func:`views_format`).

    ``"pair"``: two files ``OUT_left.EXT``, ``OUT_right.EXT`` (any format of
    :func:`write_image`); ``"sbs"``: one side-by-side image; ``"anaglyph"``: one red-cyan
    image; ``"mpo"``: one multi-picture file. Nothing is left behind when a write fails.
    Returns the paths written.
    """
    form = views_format(path, form)
    a, b = _two_views(left, right)
    paths = view_paths(path, form)
    if form == "mpo":
        return [write_mpo(paths[0], a, b, **write_options)]
    if form == "sbs":
        return [write_image(paths[0], side_by_side(a, b), **write_options)]
    if form == "anaglyph":
        return [write_image(paths[0], anaglyph(a, b), **write_options)]
    write_image(paths[0], a, **write_options)
    try:
        write_image(paths[1], b, **write_options)
    except BaseException:
        paths[0].unlink(missing_ok=True)  # no half-written pair
        raise
    return paths
