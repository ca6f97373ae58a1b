"""Ground truth from rays we cast ourselves (never from Mitsuba's filtered ``depth`` AOV).

* disparity and z-depth from one ray per pixel centre: ``z = (p − o)·forward``,
  ``d = f·b/z`` (``doffs = 0``); no hit → ``z = +inf``, ``d = 0`` (infinitely far, known).
* occlusion: a left pixel's hit point is occluded in the right view when the ray from the
  right centre towards it hits something nearer, or it projects outside the right image.
* alpha matte of the subject: coverage of an ``ss × ss`` stratified grid of rays per pixel
  whose first hit is a subject shape (anti-aliased, hair strands give fractional alpha).
* emitter pass: the directly seen emitted radiance, same supersampling (the stars' input).
* scribbles from the matte: a foreground skeleton inside the opaque core, background strokes
  on a band around the subject.
"""

from __future__ import annotations

import numpy as np

from .render import MitsubaScene, cast_rays

__all__ = ["view_geometry", "occlusion_mask", "coverage_passes", "scribbles_from_alpha",
           "lights_in_view"]


def _strata(ss: int):
    g = (np.arange(ss) + 0.5) / ss
    return [(x, y) for y in g for x in g]


def view_geometry(ms: MitsubaScene, view: int = 0) -> dict:
    """Pixel-centre rays of one view: z-depth ``(M, N)`` (+inf miss), disparity (px), hit
    points ``(M, N, 3)``, shape ids, emitter flags."""
    rig = ms.rig
    dirs = rig.pixel_directions()[0].reshape(-1, 3)
    c = rig.centre(view)
    hit = cast_rays(ms, c[None, :], dirs)
    h, w = int(rig.height), int(rig.width)
    z = np.where(np.isfinite(hit["t"]), (hit["p"] - c) @ rig.forward, np.inf)
    cam = rig.camera()
    disp = cam.disparity(z.reshape(h, w))
    return {"z": z.reshape(h, w).astype(np.float32), "disparity": disp.astype(np.float32),
            "p": hit["p"].reshape(h, w, 3), "shape": hit["shape"].reshape(h, w), "hit": np.isfinite(hit["t"]).reshape(h, w),
            "emitter": hit["emitter"].reshape(h, w), "directions": hit["directions"].reshape(h, w, 3)}


def occlusion_mask(ms: MitsubaScene, left: dict, *, view_from: int = 0) -> np.ndarray:
    """Middlebury-style mask for ``view_from``'s pixels: 255 visible in the other view, 128 occluded.

    ``left`` is :func:`view_geometry` of ``view_from``. Pixels whose point projects outside
    the other image count as occluded (no correspondence exists).
    """
    rig = ms.rig
    other = 1 - view_from
    co = rig.centre(other)
    h, w = left["z"].shape
    p = left["p"].reshape(-1, 3)
    hitmask = left["hit"].ravel()
    dirs = np.where(hitmask[:, None], p - co, left["directions"].reshape(-1, 3))
    dist = np.where(hitmask, np.linalg.norm(p - co, axis=1), np.inf)
    hit = cast_rays(ms, co[None, :], dirs)
    tol = 1e-4 * np.where(np.isfinite(dist), dist, 1.0) + 1e-4
    blocked = np.where(hitmask, hit["t"] < dist - tol, np.isfinite(hit["t"]))
    xy, zz = rig.project(np.where(hitmask[:, None], p, co + dirs * 1e6), other)
    outside = (xy[:, 0] < -0.5) | (xy[:, 0] > w - 0.5) | (xy[:, 1] < -0.5) | (xy[:, 1] > h - 0.5) | (zz <= 0)
    occ = blocked | outside
    return np.where(occ, 128, 255).astype(np.uint8).reshape(h, w)


def coverage_passes(ms: MitsubaScene, view: int = 0, *, ss: int = 6, subject_ids=()) -> dict:
    """Supersampled passes: ``alpha`` (subject coverage, float32 ``[0, 1]``) and ``emitted``
    (mean directly-seen emitted radiance, ``(M, N, 3)``) and ``emitter_coverage``."""
    rig = ms.rig
    h, w = int(rig.height), int(rig.width)
    c = rig.centre(view)
    ids = np.asarray(sorted(subject_ids), dtype=np.int64)
    alpha = np.zeros(h * w, np.float64)
    emitted = np.zeros((h * w, 3), np.float64)
    emcov = np.zeros(h * w, np.float64)
    offs = _strata(ss)
    step = max(1, (1 << 20) // (h * w))
    for s0 in range(0, len(offs), step):
        dirs = rig.pixel_directions(offsets=offs[s0:s0 + step]).reshape(-1, 3)
        hit = cast_rays(ms, c[None, :], dirs)
        n = len(offs[s0:s0 + step])
        sub = np.isin(hit["shape"], ids) if len(ids) else np.zeros(len(dirs), bool)
        alpha += sub.reshape(n, -1).sum(0)
        emitted += hit["radiance"].reshape(n, -1, 3).sum(0)
        emcov += hit["emitter"].reshape(n, -1).sum(0)
    k = len(offs)
    return {"alpha": (alpha / k).reshape(h, w).astype(np.float32),
            "emitted": (emitted / k).reshape(h, w, 3).astype(np.float32),
            "emitter_coverage": (emcov / k).reshape(h, w).astype(np.float32)}


def scribbles_from_alpha(alpha: np.ndarray, *, width_px: int = 1) -> np.ndarray:
    """User-style strokes from a matte: 255 foreground, 0 background, 128 unmarked.

    Foreground: the skeleton of the opaque core (``alpha ≥ 0.99`` eroded by ~3 % of the
    image size). Background: the outline of the subject dilated by ~8 % of the image size
    (a loop around it), and the image border where no subject touches it.
    """
    import cv2
    from skimage.morphology import skeletonize

    a = np.asarray(alpha, np.float32)
    h, w = a.shape
    out = np.full((h, w), 128, np.uint8)
    if not (a > 0).any():
        out[:] = 0
        return out
    r_in = max(1, int(round(0.03 * min(h, w))))
    r_out = max(2, int(round(0.08 * min(h, w))))
    k_in = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r_in + 1, 2 * r_in + 1))
    k_out = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r_out + 1, 2 * r_out + 1))
    core = cv2.erode((a >= 0.99).astype(np.uint8), k_in)
    if not core.any():
        core = (a >= 0.99).astype(np.uint8)
    fg = skeletonize(core.astype(bool)).astype(np.uint8)
    grown = cv2.dilate((a > 0).astype(np.uint8), k_out)
    ring = grown - cv2.erode(grown, np.ones((3, 3), np.uint8))
    border = np.zeros((h, w), np.uint8)
    border[[0, -1], :] = 1
    border[:, [0, -1]] = 1
    bg = ((ring > 0) | ((border > 0) & (grown == 0))).astype(np.uint8)
    if width_px > 1:
        kk = np.ones((width_px, width_px), np.uint8)
        fg, bg = cv2.dilate(fg, kk), cv2.dilate(bg, kk)
    out[bg > 0] = 0
    out[(fg > 0) & (a >= 0.99)] = 255
    return out


def lights_in_view(ms: MitsubaScene, geometry: dict) -> list:
    """``lights.json`` records for the lamps of the scene, as seen from the left camera.

    Each: ``centroid_px [x, y]`` (projection of the lamp centre in im0), ``depth_m`` (z),
    ``radiance`` (linear RGB), ``radius_m``, ``radius_px`` (``f·r/z``), ``color_name``,
    ``visible`` (the ray from the left camera to the lamp's centre hits this lamp first) and
    ``in_frame``.
    """
    rig = ms.rig
    out = []
    h, w = geometry["z"].shape
    lamps = ms.desc.get("lights", [])
    seen = np.zeros(len(lamps), bool)
    if lamps:
        c = rig.centre(0)
        centres = np.array([lamp["center"] for lamp in lamps], np.float64)
        hit = cast_rays(ms, c[None, :], centres - c)
        seen = np.array([hit["shape"][i] == ms.shape_index.get(lamp["name"], -1) for i, lamp in enumerate(lamps)])
    for k, lamp in enumerate(lamps):
        (xy, z) = rig.project(np.asarray(lamp["center"], np.float64), 0)
        x, y = float(xy[0]), float(xy[1])
        in_frame = bool(z > 0 and -0.5 <= x < w - 0.5 and -0.5 <= y < h - 0.5)
        visible = bool(in_frame and seen[k])
        out.append({"name": lamp["name"], "centroid_px": [x, y], "depth_m": float(z),
                    "radiance": list(lamp["radiance"]), "radius_m": float(lamp["radius_m"]),
                    "radius_px": float(rig.focal_px * lamp["radius_m"] / z) if z > 0 else 0.0,
                    "color_name": lamp["color_name"], "visible": visible, "in_frame": in_frame})
    return out
