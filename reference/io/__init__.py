"""The only place files are read or written.

Formats: PNG/TIFF/JPEG at 8 or 16 bits (sRGB-encoded on disk, linear float32 in memory),
float TIFF, OpenEXR (linear), PFM exactly as Middlebury writes it, Middlebury 2014
``calib.txt``, JSON, and the scene folder of DESIGN.md (real Middlebury scenes as
distributed load unchanged).

Every writer writes to a temporary name beside the target and renames it, so a failure
never leaves a partial file. Every reader turns unreadable, missing or corrupt files into
a one-line :class:`~reference.errors.StereofxError`.

One module per kind of file; everything is importable from here:

* :mod:`reference.io.files` — the atomic-write rule (:func:`atomic_path`) and JSON;
* :mod:`reference.io.images` — images, PFM, EXR, disparity maps, masks, the pixel limit;
* :mod:`reference.io.calibration` — ``calib.txt`` and :class:`~reference.camera.StereoCamera`;
* :mod:`reference.io.scenes` — the scene folder (:class:`Scene`, :func:`read_scene`);
* :mod:`reference.io.views` — both views of an effect (pair, side by side, anaglyph, MPO).
"""

from .calibration import calib_from_camera, camera_from_calib, read_calib, write_calib
from .files import atomic_path, read_json, write_json, write_text
# _decode_integer is re-exported for reference.data (the bundled scene is decoded with it)
from .images import (_decode_integer, encoded_size, image_size, raster_size, read_disparity, read_exr, read_image,
                     read_mask, read_pfm, set_max_pixels, write_disparity, write_exr, write_image, write_mask,
                     write_pfm)
from .scenes import Scene, read_scene, write_scene
from .views import VIEW_FORMATS, anaglyph, side_by_side, view_paths, views_format, write_mpo, write_views

__all__ = [
    "read_image",
    "write_image",
    "read_pfm",
    "write_pfm",
    "read_exr",
    "write_exr",
    "read_disparity",
    "write_disparity",
    "read_mask",
    "write_mask",
    "read_calib",
    "write_calib",
    "camera_from_calib",
    "calib_from_camera",
    "read_json",
    "write_json",
    "write_text",
    "Scene",
    "read_scene",
    "write_scene",
    "atomic_path",
    "image_size",
    "encoded_size",
    "raster_size",
    "set_max_pixels",
    "VIEW_FORMATS",
    "side_by_side",
    "anaglyph",
    "write_mpo",
    "views_format",
    "view_paths",
    "write_views",
]
