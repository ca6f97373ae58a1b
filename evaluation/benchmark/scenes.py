"""The benchmark's scenes: discovering scene folders in a data set and loading them at a scale."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reference.errors import StereofxError


CACHE_VERSION = "2"  # 2: rows record the effect's changed fraction; star strength per scene


@dataclass(frozen=True)
class SceneRef:
    """Where a scene lives and how to load it (``scale`` resizes on load).

    ``layout`` is one of :data:`evaluation.datasets.LAYOUTS` (``frame``: the KITTI frame);
    ``effects``, when not empty, limits the effects the scene is scored on (the quick set
    scores each scene only on effects that change it).
    """

    dataset: str
    name: str
    path: str
    scale: float = 1.0
    layout: str = "middlebury-2014"
    frame: str = ""
    effects: tuple = ()

    @property
    def key(self) -> str:
        from ..datasets import layout_files

        stamp = []
        for q in layout_files(self.path, self.layout, self.frame):
            st = q.stat()
            stamp.append(f"{q.name}:{st.st_size}:{int(st.st_mtime)}")
        p = Path(self.path)
        h = hashlib.sha1(("|".join([CACHE_VERSION, str(p.resolve()), self.frame, str(self.scale), *stamp])).encode()
                         ).hexdigest()[:10]
        return f"{self.dataset}__{self.name}__{h}"


def discover_scenes(data, *, scale: float = 1.0) -> list[SceneRef]:
    """Scenes in each data-set folder of ``data`` (a path or a list of paths), in any layout
    of :data:`evaluation.datasets.LAYOUTS`.

    A data-set folder may be a scene itself (or a KITTI ``training`` folder), hold scene
    folders, or hold data-set folders (two levels: ``data/middlebury/Motorcycle``). Sorted
    by data set, then name.
    """
    from ..datasets import LAYOUTS, find_scenes

    roots = [data] if isinstance(data, (str, os.PathLike)) else list(data)
    found: list[SceneRef] = []
    for root in roots:
        got = find_scenes(root)
        if not got:
            raise StereofxError(f"{root}: no scene folders found (recognised layouts: "
                                f"{'; '.join(LAYOUTS.values())})")
        found += [SceneRef(f.dataset, f.name, f.path, scale, f.layout, f.frame) for f in got]
    return found


def describe_layouts(scenes) -> list[str]:
    """One line per data set: which layout(s) were recognised, how many scenes."""
    from ..datasets import LAYOUTS

    by: dict = {}
    for s in scenes:
        by.setdefault(s.dataset, {}).setdefault(s.layout, []).append(s.name)
    lines = []
    for ds, lay in by.items():
        for name, names in lay.items():
            lines.append(f"{ds}: {len(names)} scene(s) in layout {name} — {LAYOUTS.get(name, name)}")
    return lines


def load_scene(ref: SceneRef):
    """Read the scene, resized by ``ref.scale`` (area for images, nearest for maps)."""
    from ..datasets import read_layout_scene

    s = read_layout_scene(ref.path, ref.layout, ref.frame, name=ref.name)
    s.name = ref.name
    if ref.scale == 1.0:
        return s
    import cv2

    h, w = s.left.shape[:2]
    nw, nh = max(8, round(w * ref.scale)), max(8, round(h * ref.scale))
    area = lambda a: cv2.resize(a, (nw, nh), interpolation=cv2.INTER_AREA)  # noqa: E731
    near = lambda a: cv2.resize(a, (nw, nh), interpolation=cv2.INTER_NEAREST)  # noqa: E731
    fx = nw / w
    s.left, s.right = area(s.left), area(s.right)
    for name in ("hdr_left", "hdr_right"):
        if getattr(s, name) is not None:
            setattr(s, name, area(getattr(s, name)))
    for name in ("disparity", "disparity_right"):
        if getattr(s, name) is not None:
            setattr(s, name, (near(getattr(s, name)) * fx).astype(np.float32))
    for name in ("mask_nocc", "alpha", "scribbles", "depth"):
        if getattr(s, name) is not None:
            setattr(s, name, near(getattr(s, name)))
    s.camera = s.camera.scaled(fx)
    s.calib = {**s.calib, "ndisp": int(np.ceil(int(s.calib.get("ndisp", 0)) * fx)) if s.calib.get("ndisp") else 0}
    return s
