"""Stimuli: a study made for you.

* :func:`make_effect_study` renders, for every input scene, the depth-aware effect (ours) and
  the depth-free baseline (SPEC.md §7) and writes a study with the thesis' defaults.
* :func:`make_demo_study` writes a small synthetic study (smooth random images, no effects)
  to try the server and front end, and for tests and the load benchmark.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reference.errors import StereofxError
from study.design import THESIS_PARTS, thesis_manifest, write_manifest


def _smooth_image(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    from scipy.ndimage import zoom

    coarse = rng.random((4, 6, 3)).astype(np.float32)
    img = zoom(coarse, (height / 4, width / 6, 1), order=3)[:height, :width]
    return np.clip(img, 0.0, 1.0).astype(np.float32)


def make_demo_study(out_dir: str | Path, *, parts=THESIS_PARTS, items: int = 3, conditions: int = 2,
                    width: int = 160, seed: int = 0, **options) -> Path:
    """Write a synthetic study: per item, a smooth random image and (conditions − 1) variants.

    Parameters
    ----------
    out_dir : path
        Study folder to create (may exist; ``study.json`` is overwritten).
    parts : sequence of str
        Part names (default the thesis': bokeh, fog, star).
    items : int
        Items per part.
    conditions : int
        Conditions per item; the first is ``ours``, the second ``baseline``, then ``alt2``, ...
    width : int
        Image width in pixels (height is 2/3 of it).
    **options
        Further manifest options (``catch_trials``, ``repeats``, ``access``, ...).

    Returns
    -------
    Path
        The study folder.
    """
    from reference.io import write_image

    if not 1 <= items <= 100 or not 2 <= conditions <= 10 or not 16 <= width <= 4096:
        raise StereofxError(f"items must be in [1, 100], conditions in [2, 10], width in [16, 4096]; "
                            f"got {items}, {conditions}, {width}")
    out = Path(out_dir)
    rng = np.random.default_rng(seed)
    h = max(8, width * 2 // 3)
    labels = ["ours", "baseline"] + [f"alt{i}" for i in range(2, conditions)]
    manifest_parts = []
    for part in parts:
        its = []
        for i in range(items):
            base = _smooth_image(rng, h, width)
            conds = {}
            for c, label in enumerate(labels):
                img = base if c == 0 else np.clip(base * (1 - 0.25 * c) + 0.1 * c * rng.random(3).astype(np.float32),
                                                  0, 1)
                rel = f"{part}/{i}_{label}.png"
                (out / part).mkdir(parents=True, exist_ok=True)
                write_image(out / rel, img.astype(np.float32))
                conds[label] = rel
            its.append({"id": str(i), "conditions": conds})
        manifest_parts.append({"name": part, "items": its})
    write_manifest(out, {"title": "stereofx demo study", "method": "ours", "parts": manifest_parts, **options})
    return out


def make_effect_study(inputs: str | Path, out_dir: str | Path, *, effects=("bokeh", "fog", "star"), seed: int = 0,
                      max_size: int = 1024, **options) -> Path:
    """Render ours vs the depth-free baseline for every input scene; write a thesis-style study.

    Parameters
    ----------
    inputs : path
        A folder of scene folders (the scene-folder format of DESIGN.md), or one scene folder.
    out_dir : path
        The study folder to write.
    effects : sequence of {"fog", "bokeh", "star"}
        One part per effect, in this order (the thesis: bokeh, fog, star).
    seed : int
        Seed of randomised effect variations.
    max_size : int
        Longest side of the written stimuli (larger inputs are downscaled first).
    """
    from study import effects as fx

    inputs = Path(inputs)
    if not inputs.is_dir():
        raise StereofxError(f"--inputs must be a folder, got {inputs}")
    scenes = [inputs] if (inputs / "im0.png").is_file() else sorted(
        p for p in inputs.iterdir() if p.is_dir() and (p / "im0.png").is_file())
    if not scenes:
        raise StereofxError(f"no scene folders (with im0.png) in {inputs}")
    bad = [e for e in effects if e not in fx.EFFECTS]
    if bad:
        raise StereofxError(f"unknown effect(s) {bad}; choose from {', '.join(fx.EFFECTS)}")
    out = Path(out_dir)
    from reference.io import read_scene, write_image
    from reference.progress import progress

    pairs: dict[str, list[tuple[str, str]]] = {e: [] for e in effects}
    with progress(len(scenes) * len(effects), "stimuli") as bar:
        for si, folder in enumerate(scenes):
            scene = read_scene(folder)
            for e in effects:
                ours, base = fx.render_pair(scene, e, seed=seed + si, max_size=max_size)
                if np.array_equal(ours, base):
                    import sys

                    print(f"note: {e} on {folder.name}: ours and the baseline are identical "
                          "(no clipped highlights for stars?)", file=sys.stderr)
                (out / e).mkdir(parents=True, exist_ok=True)
                a, b = f"{e}/{si}_{folder.name}_ours.png", f"{e}/{si}_{folder.name}_baseline.png"
                write_image(out / a, ours)
                write_image(out / b, base)
                pairs[e].append((a, b))
                bar.update()
    write_manifest(out, thesis_manifest(pairs, **options))
    return out
