"""Stereo pair → camera, raw disparity, refined disparity, depth: the front half every effect shares.

This is the glue the effect commands use; each step is also callable on its own
(:func:`reference.stereo.match`, :func:`reference.stereo.self_calibrate`,
:func:`reference.refine.refine`, :meth:`reference.camera.StereoCamera.depth`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .camera import StereoCamera
from .errors import StereofxError
from .validation import as_disparity, as_image, check_same_size

__all__ = ["DepthResult", "depth_from_pair", "fog_refine_options", "default_max_disparity", "PairInput", "load_pair", "pair_size",
           "check_depth_options"]


@dataclass
class DepthResult:
    """What :func:`depth_from_pair` found.

    ``raw`` is the matcher's disparity (NaN invalid), ``disparity`` the refined dense one
    (equal to ``raw`` when no refinement was asked), ``depth`` the z-depth from ``camera``
    (relative units when ``camera.baseline_m`` is 1 for an uncalibrated pair), ``report``
    notes such as the self-calibration's inlier count.
    """

    camera: StereoCamera
    raw: np.ndarray
    disparity: np.ndarray
    depth: np.ndarray
    report: dict = field(default_factory=dict)


def default_max_disparity(width: int, camera: StereoCamera | None = None, calib: dict | None = None) -> int:
    """Search range when none is given: ``ndisp`` from a calib, else a quarter of the width
    rounded up to a multiple of 16 (and always below the width)."""
    if calib and int(calib.get("ndisp", 0)) > 0:
        return min(int(calib["ndisp"]), width - 1)
    q = int(np.ceil(width / 4 / 16.0) * 16)
    return max(1, min(q, width - 1))


def depth_from_pair(left, right, *, camera: StereoCamera | None = None, disparity=None, matcher: str = "default",
                    max_disparity: int | None = None, uncalibrated: bool = False, refine: str | None = None,
                    refine_options: dict | None = None, check_rectified: str | None = None,
                    scale: float = 1.0) -> DepthResult:
    """Disparity and depth for the left image of a stereo pair.

    Parameters
    ----------
    left, right : (M, N, 3) float32 linear RGB
    camera : StereoCamera, optional
        Calibration; without one (or with ``uncalibrated``) depth is relative
        (:meth:`StereoCamera.relative`).
    disparity : (M, N) array, optional
        A known disparity (NaN invalid): skips matching.
    matcher : str
        A name from :data:`reference.stereo.MATCHERS`.
    max_disparity : int, optional
        Search range; see :func:`default_max_disparity`.
    uncalibrated : bool
        The pair is not rectified (two hand-held shots): self-calibrate first
        (thesis §6.3); the disparity is returned in the unrectified left image.
    refine : str, optional
        A name from :data:`reference.refine.REFINERS`; ``None`` keeps the raw disparity.
    refine_options : dict, optional
        Keyword options for the refinement (``scribbles=``, ``alpha=``, …). A strategy that
        takes the right image (``right=``) gets this pair's, unless the pair was self-calibrated.
    check_rectified : {None, "self-calibrate", "refuse"}
        Before matching a pair taken as rectified, measure its features' vertical disparity
        (:func:`reference.stereo.rectification_check.check_rectified`); when it is not
        rectified, self-calibrate as with ``uncalibrated`` (``report["auto_uncalibrated"]``
        says so) or raise :class:`StereofxError` with a hint. ``None`` (default) matches as given.
    scale : float
        Match at ``scale`` times the size and upsample guided by ``left`` (see
        :func:`reference.stereo.match`); rectified pairs only (ignored when self-calibrating).
    """
    left = as_image(left, "left image")
    right = as_image(right, "right image")
    check_same_size(left, right)
    h, w = left.shape[:2]
    if w < 2 or h < 2:
        raise StereofxError(f"images must be at least 2×2 pixels, got {w}×{h}")
    report: dict = {}
    if check_rectified not in (None, "self-calibrate", "refuse"):
        raise StereofxError(f"check_rectified must be None, 'self-calibrate' or 'refuse', got {check_rectified!r}")
    if check_rectified and disparity is None and not uncalibrated:
        from .stereo.rectification_check import check_rectified as measure

        rc = measure(left, right)
        report["rectification"] = rc
        if rc.rectified is False:
            if check_rectified == "refuse":
                raise StereofxError(f"{rc.message()}; give --uncalibrated to self-calibrate it (relative depth), "
                                    f"or --assume-rectified to match it as it is")
            uncalibrated = True
            report["auto_uncalibrated"] = True
    if camera is None or uncalibrated:
        camera = StereoCamera.relative(w, h, focal_px=None if camera is None else camera.focal_px,
                                       sensor_width_mm=None if camera is None else camera.sensor_width_mm)
    if disparity is not None:
        raw = as_disparity(disparity, "disparity", shape=left.shape)
    else:
        from . import stereo

        if max_disparity is None:
            max_disparity = default_max_disparity(w)
        if not (0 < int(max_disparity) < w):
            raise StereofxError(f"max disparity must be between 1 and the image width − 1 ({w - 1}), got {max_disparity}")
        if uncalibrated:
            cal = stereo.self_calibrate(left, right, max_disparity=int(max_disparity), matcher=matcher)
            raw = cal.disparity
            report.update(inliers=int(cal.inliers), vertical_error_px=float(cal.vertical_error_px))
        else:
            raw = stereo.match(left, right, method=matcher, max_disparity=int(max_disparity), scale=scale)
    if not np.isfinite(raw).any():
        raise StereofxError("the disparity has no valid (finite) value: there is no depth to use"
                            + ("" if disparity is not None else "; check the pair and --max-disparity"))
    if refine:
        from .refine import options_of, refine as run_refine

        options = dict(refine_options or {})
        if "right" in options_of(refine) and not uncalibrated:  # a rectified pair: the right view lines up
            options.setdefault("right", right)
        dense = run_refine(raw, left, method=refine, **options)
    else:
        dense = raw
    return DepthResult(camera=camera, raw=raw, disparity=dense, depth=camera.depth(dense), report=report)


def fog_refine_options(camera: StereoCamera, extinction_per_m: float) -> dict:
    """Options of the fog-made refinement (``--refine fog-transmittance``,
    :mod:`reference.refine.fog_transmittance`; the physical fog command's default,
    ``DEFAULT_REFINE["fog-physical"]``: see benchmarks/results/realism_fog_fast.md) for a fog of
    extinction ``extinction_per_m`` (at the ground) seen by ``camera``."""
    sigma = float(extinction_per_m)
    if not (np.isfinite(sigma) and sigma > 0):
        raise StereofxError(f"the fog's extinction must be a finite number > 0 per metre, got {extinction_per_m!r}")
    return {"extinction_px": sigma * float(camera.focal_px) * float(camera.baseline_m), "doffs_px": float(camera.doffs)}


@dataclass
class PairInput:
    """A stereo pair read from files with its depth (:func:`load_pair`)."""

    left: np.ndarray
    right: np.ndarray
    calib: dict | None
    result: DepthResult
    #: depth is relative (no calibration, or self-calibrated): effects read it in relative terms
    relative: bool = False
    #: where the camera of a pair without calibration came from (EXIF or the phone default)
    camera_note: str = ""
    exif: object = None  # reference.exif.ExifCamera of LEFT, when it has one


def check_depth_options(*, refine: str | None = None, matcher: str | None = None, max_disparity: int | None = None,
                        disparity=None) -> None:
    """The depth options checked before anything is read or matched (messages name the CLI's options)."""
    from .refine import refine_name

    refine_name(refine)
    if matcher is not None and disparity is None:
        from .stereo import matcher_names

        names = matcher_names()
        if matcher != "default" and matcher not in names:
            raise StereofxError(f"unknown matcher {matcher!r} (--matcher); choose from default, {', '.join(names)}")
    if max_disparity is not None and max_disparity < 1:
        raise StereofxError(f"--max-disparity must be ≥ 1, got {max_disparity}")


def pair_size(left, right) -> tuple[int, int]:
    """``(width, height)`` of the image file ``left`` from its header, ``right`` checked to match.

    Nothing is decoded; :func:`reference.io.image_size` applies the pixel limit, so a huge
    or bogus image is refused before any allocation."""
    from . import io

    w, h = io.image_size(left)
    wr, hr = io.image_size(right)
    if (wr, hr) != (w, h):
        raise StereofxError(f"right image is {wr}×{hr} but left image is {w}×{h}")
    return w, h


def load_pair(left, right, *, calib=None, disparity=None, uncalibrated: bool = False, assume_rectified: bool = False,
              matcher: str = "default", max_disparity: int | None = None, scale: float = 1.0,
              refine: str | None = None, refine_options: dict | None = None) -> PairInput:
    """Read the image files ``left``/``right`` (and ``calib``, ``disparity`` paths) and compute depth.

    ``calib`` defaults to ``calib.txt`` beside ``left`` when that exists, so a scene folder
    (``im0.png``, ``im1.png``, ``calib.txt``) works unchanged. Without a calibration the
    camera comes from the EXIF of ``left`` (else the documented phone default). Unless
    ``assume_rectified``, the pair is checked for rectification first: self-calibrated
    without a calibration (one line on stderr), refused with one.
    """
    from pathlib import Path

    from . import io

    check_depth_options(refine=refine, matcher=matcher, max_disparity=max_disparity, disparity=disparity)
    pair_size(left, right)
    calib_path = calib
    if calib_path is None:
        beside = Path(left).parent / "calib.txt"
        calib_path = beside if beside.exists() else None
    cal = io.read_calib(calib_path) if calib_path else None  # checked before the images are decoded
    left_img = io.read_image(left)
    right_img = io.read_image(right)
    check_same_size(left_img, right_img)
    h, w = left_img.shape[:2]
    camera = io.camera_from_calib(cal, width=w, height=h) if cal else None
    if camera is not None and (camera.width, camera.height) != (w, h):
        raise StereofxError(f"calib.txt is for {camera.width}×{camera.height} images but LEFT is {w}×{h}")
    known = io.read_disparity(disparity) if disparity else None
    if max_disparity is None and cal and int(cal.get("ndisp", 0)) > 0:
        max_disparity = min(int(cal["ndisp"]), w - 1)
    method = None if refine in (None, "", "none") else refine
    from .exif import read_exif

    exif = read_exif(left)
    note = ""
    if camera is None:  # no calibration: the camera the EXIF names, else the documented phone (issue 17)
        from .camera import camera_without_calibration

        camera, note = camera_without_calibration(w, h, exif=exif)
    check = None if assume_rectified else ("refuse" if cal else "self-calibrate")
    result = depth_from_pair(left_img, right_img, camera=camera, disparity=known, matcher=matcher,
                             max_disparity=max_disparity, uncalibrated=bool(uncalibrated), refine=method,
                             refine_options=refine_options, check_rectified=check, scale=scale)
    if result.report.get("auto_uncalibrated"):
        import sys

        print(f"stereofx: {result.report['rectification'].message()}: self-calibrated it as with --uncalibrated "
              f"(relative depth; --assume-rectified skips the check)", file=sys.stderr)
    return PairInput(left=left_img, right=right_img, calib=cal, result=result,
                     relative=cal is None or bool(uncalibrated) or bool(result.report.get("auto_uncalibrated")),
                     camera_note=note, exif=exif)
