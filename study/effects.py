"""Ours vs the depth-free baseline for one scene and effect: the stimuli of a thesis-style study.

The one place the study kit calls the effects — through the registry
(:func:`reference.effects.render`, each effect's thesis model with its params' defaults) — and
their depth-free baselines (:mod:`reference.baselines`, SPEC.md §7). Depth comes from the
scene's ground-truth disparity when it has one, else from stereo matching with the default
matcher and a scanline refinement (:func:`reference.pipeline.depth_from_pair`).
"""

from __future__ import annotations

import numpy as np

from reference.errors import StereofxError

EFFECTS = ("bokeh", "fog", "star")


def _downscale(scene, max_size: int):
    """(left, right, disparity or None, camera, alpha or None) with the longer side ≤ max_size."""
    h, w = scene.left.shape[:2]
    f = min(1.0, max_size / max(h, w))
    left, right = scene.left, scene.right
    disp, alpha, camera = scene.disparity, scene.alpha, scene.camera
    if alpha is not None:
        alpha = np.asarray(alpha, dtype=np.float32)
        alpha = alpha / (65535.0 if alpha.max() > 255 else 255.0 if alpha.max() > 1 else 1.0)
    if f < 1.0:
        import cv2

        size = (max(2, round(w * f)), max(2, round(h * f)))
        left = cv2.resize(left, size, interpolation=cv2.INTER_AREA)
        right = cv2.resize(right, size, interpolation=cv2.INTER_AREA)
        if disp is not None:
            disp = cv2.resize(disp, size, interpolation=cv2.INTER_NEAREST) * np.float32(f)
        if alpha is not None:
            alpha = cv2.resize(alpha, size, interpolation=cv2.INTER_AREA)
        camera = camera.scaled(f)
    return left, right, disp, camera, alpha


def _depth(scene, left, right, disp, camera):
    from reference.pipeline import depth_from_pair

    if disp is not None and np.isfinite(disp).mean() > 0.5:
        from reference.refine import refine

        dense = refine(disp, left, method="scanline") if np.isnan(disp).any() else disp
        return dense, camera.depth(dense)
    max_d = max(2, min(left.shape[1] - 1, int(np.ceil(scene.max_disparity() * left.shape[1] / scene.left.shape[1]))))
    r = depth_from_pair(left, right, camera=camera, max_disparity=max_d, refine="scanline")
    return r.disparity, r.depth


def _main_object(depth: np.ndarray) -> np.ndarray:
    """A matte of the nearest object when the scene has none: depths below the 25th percentile."""
    finite = np.isfinite(depth)
    if not finite.any():
        raise StereofxError("the scene has no valid depth to find a main object in")
    return (np.where(finite, depth, np.inf) <= np.percentile(depth[finite], 25)).astype(np.float32)


def render_pair(scene, effect: str, *, seed: int = 0, max_size: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    """(ours, baseline) for ``scene``: linear float32 images of the same size, clipped to [0, 1].

    Parameters
    ----------
    scene : reference.io.Scene
    effect : {"bokeh", "fog", "star"}
    seed : int
        Seed of randomised variations (stars, highlight blur).
    max_size : int
        Longest side of the output.
    """
    if effect not in EFFECTS:
        raise StereofxError(f"unknown effect {effect!r}; choose from {', '.join(EFFECTS)}")
    left, right, disp, camera, alpha = _downscale(scene, max_size)
    disparity, depth = _depth(scene, left, right, disp, camera)
    from reference.effects import BokehParams, depth_free_blur_px, render

    if effect == "fog":
        from reference.baselines.fog import baseline

        ours = render("fog", left, depth, camera=camera).image
        base = baseline(left, method="gradient")
    elif effect == "bokeh":
        from reference.baselines.bokeh import baseline

        if alpha is None:
            alpha = _main_object(depth)
        params = BokehParams()  # f/2 focused on the main object, the thesis' highlights
        ours = render("bokeh", left, depth, camera=camera, params=params, rng=seed, alpha=alpha,
                      disparity=disparity).image
        base = baseline(left, method="depth-free", alpha=alpha,
                        coc_px=depth_free_blur_px(depth, camera=camera, params=params, alpha=alpha))
    else:
        from reference.baselines.star import baseline

        ours = render("star", left, depth, camera=camera, rng=seed, disparity=disparity).image
        base = baseline(left, method="uniform", seed=seed)
    ours = np.clip(np.asarray(ours, dtype=np.float32), 0.0, 1.0)
    base = np.clip(np.asarray(base, dtype=np.float32), 0.0, 1.0)
    return ours, base
