"""Images and arrays: PNG/TIFF/JPEG at 8 or 16 bits (sRGB on disk, linear float32 in memory),
float TIFF, OpenEXR, PFM as Middlebury writes it, disparity maps and masks.

Every reader checks the pixel count from the file's header before decoding (the process-wide
limit :func:`set_max_pixels`, or a reader's ``max_pixels=``) and turns unreadable or corrupt
files into one line; the native decoders' own stderr chatter is captured into that line."""

from __future__ import annotations

import os
import re
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..color import linear_to_srgb, srgb_to_linear
from ..errors import StereofxError
from ..validation import DEFAULT_MAX_PIXELS, check_pixels
from .files import _existing, atomic_path


_RASTER = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".ppm", ".pgm", ".bmp"}

# The process-wide pixel limit of every reader (``stereofx --max-pixels`` sets it, like --quiet);
# a reader's ``max_pixels=`` overrides it for one call.
_MAX_PIXELS = [DEFAULT_MAX_PIXELS]


def set_max_pixels(n: int | None) -> None:
    """Set the largest image (width × height) the readers accept (``None``: the default)."""
    if n is not None and (isinstance(n, bool) or int(n) < 1):
        raise StereofxError(f"--max-pixels must be a pixel count ≥ 1, got {n!r}")
    _MAX_PIXELS[0] = DEFAULT_MAX_PIXELS if n is None else int(n)


def _limit(max_pixels):
    return _MAX_PIXELS[0] if max_pixels is None else int(max_pixels)


def _be16(b, i):
    return (b[i] << 8) | b[i + 1]


def raster_size(data, name: str = "image") -> tuple[int, int]:
    """``(width, height)`` from the header of an encoded PNG, JPEG, TIFF, BMP or PNM, nothing decoded.

    ``data`` is the file's bytes (or a prefix long enough to hold the header). Raises
    :class:`StereofxError` for anything else or a header cut short, so a caller can refuse
    a huge or bogus image before the decoder allocates for it.
    """
    b = memoryview(data).cast("B") if not isinstance(data, (bytes, bytearray)) else data
    n = len(b)
    try:
        if bytes(b[:8]) == b"\x89PNG\r\n\x1a\n":
            if n < 24 or bytes(b[12:16]) != b"IHDR":
                raise IndexError
            return int.from_bytes(b[16:20], "big"), int.from_bytes(b[20:24], "big")
        if bytes(b[:2]) == b"\xff\xd8":
            i = 2
            while i + 9 <= n:
                if b[i] != 0xFF:
                    raise IndexError
                m = b[i + 1]
                if m == 0xFF:  # fill byte
                    i += 1
                    continue
                if m == 0x01 or 0xD0 <= m <= 0xD8:  # markers without a length
                    i += 2
                    continue
                if 0xC0 <= m <= 0xCF and m not in (0xC4, 0xC8, 0xCC):  # a start-of-frame: the size
                    return _be16(b, i + 7), _be16(b, i + 5)
                i += 2 + _be16(b, i + 2)
            raise IndexError
        if bytes(b[:4]) in (b"II*\x00", b"MM\x00*"):
            import io as _io

            import tifffile

            with tifffile.TiffFile(_io.BytesIO(bytes(b))) as tf:
                page = tf.pages[0]
                return int(page.imagewidth), int(page.imagelength)
        if bytes(b[:2]) == b"BM":
            if n < 26:
                raise IndexError
            return (abs(int.from_bytes(b[18:22], "little", signed=True)),
                    abs(int.from_bytes(b[22:26], "little", signed=True)))
        if n >= 2 and b[0] == ord("P") and chr(b[1]) in "123456":
            head = bytes(b[2:4096]).decode("latin-1")
            head = re.sub(r"#[^\n]*", " ", head).split()
            return int(head[0]), int(head[1])
    except (IndexError, ValueError, OSError):
        raise StereofxError(f"{name}: not a readable image (corrupt or truncated header)") from None
    except Exception as exc:  # tifffile's own errors
        raise StereofxError(f"{name}: not a readable image ({exc.__class__.__name__} in the header)") from None
    raise StereofxError(f"{name}: not a readable image (not PNG, JPEG, TIFF, BMP or PNM)")


def encoded_size(data, name: str = "image", *, max_pixels: int | None = None) -> tuple[int, int]:
    """``(width, height)`` of an encoded image in memory (an upload) from its header, within the pixel limit."""
    w, h = raster_size(data, name)
    check_pixels(w, h, name, _limit(max_pixels))
    return w, h


def image_size(path, *, max_pixels: int | None = None) -> tuple[int, int]:
    """``(width, height)`` of an image file from its header (nothing decoded), within the pixel limit.

    The effect commands call it first, so size checks (``--focus-point``, σ, the pixel
    limit) happen before any work.
    """
    p = _existing(path)
    ext = p.suffix.lower()
    if ext == ".exr":
        w, h = _exr_size(p)
    elif ext == ".pfm":
        w, h, _, _ = _pfm_header(p)
    elif ext in _RASTER:
        with open(p, "rb") as fh:
            head = fh.read(1 << 16)
            if head[:2] == b"\xff\xd8" or head[:4] in (b"II*\x00", b"MM\x00*"):
                head += fh.read()  # JPEG/TIFF headers may sit after large metadata blocks
        w, h = raster_size(head, p.name)
    else:
        raise StereofxError(f"{p.name}: unsupported image format {ext!r} (use PNG, JPEG, TIFF, EXR or PFM)")
    check_pixels(w, h, p.name, _limit(max_pixels))
    return w, h


_STDERR_LOCK = threading.Lock()


@contextmanager
def _native_stderr():
    """Collect what native decoders (libpng, libjpeg, OpenCV's log) print on fd 2 meanwhile.

    They write straight to the process's stderr, which would add lines to a one-line
    error; the text is yielded (a one-element list, filled on exit) for the message."""
    out = [""]
    with _STDERR_LOCK:  # fd 2 is process-wide: one capture at a time
        try:
            saved = os.dup(2)
        except OSError:  # no stderr at all
            yield out
            return
        with tempfile.TemporaryFile() as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                yield out
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                tmp.seek(0)
                out[0] = tmp.read(4000).decode("utf-8", errors="replace")


def _decoder_note(text: str) -> str:
    """The decoder's own complaint (``libpng error: IDAT: CRC error``) as a short clause."""
    lines = [ln.strip() for ln in text.splitlines() if "error" in ln.lower()]
    return ("; " + " / ".join(lines)[:160]) if lines else ""


def _imdecode(data: np.ndarray, name: str, flags=None):
    """``cv2.imdecode`` with native stderr chatter captured; ``None`` when it cannot decode."""
    import cv2

    with _native_stderr() as said:
        a = cv2.imdecode(data, cv2.IMREAD_UNCHANGED if flags is None else flags) if data.size else None
    if a is None:
        raise StereofxError(f"{name}: not a readable image (corrupt or wrong format{_decoder_note(said[0])})")
    return a


def _srgb_lut(bits: int) -> np.ndarray:
    n = 2**bits
    v = np.arange(n, dtype=np.float64) / (n - 1)
    lut = srgb_to_linear(v)  # decoded in float64, stored as float32
    lut[-1] = 1.0  # a clipped pixel decodes to exactly 1.0: highlight detection relies on it
    return lut


_LUTS: dict[int, np.ndarray] = {}


def _decode_integer(a: np.ndarray, linear: bool) -> np.ndarray:
    bits = 8 if a.dtype == np.uint8 else 16
    if not linear:
        return (a.astype(np.float32) / (2**bits - 1)).astype(np.float32)
    if bits not in _LUTS:
        _LUTS[bits] = _srgb_lut(bits)
    return _LUTS[bits][a]


# ----------------------------------------------------------------------------- images
def read_image(path, *, linear: bool = True, gray: bool = False, max_pixels: int | None = None) -> np.ndarray:
    """Read an image file as float32.

    Parameters
    ----------
    path : str or Path
        PNG, JPEG, TIFF (8/16-bit or float), PPM/PGM, BMP, EXR or PFM.
    linear : bool
        Decode 8/16-bit sRGB to linear light (default). ``False`` returns the encoded
        values scaled to ``[0, 1]`` (the thesis' gamma-space maths). Float formats
        (EXR, PFM, float TIFF) are linear already and returned unchanged.
    gray : bool
        Return ``(M, N)`` instead of ``(M, N, 3)``: the first channel of a grey file, the
        luminance-free mean of RGB otherwise.
    max_pixels : int, optional
        Largest width × height accepted, checked from the header before decoding
        (default: the process limit, :data:`reference.validation.DEFAULT_MAX_PIXELS` unless
        ``--max-pixels`` / :func:`set_max_pixels` changed it).

    Returns
    -------
    ndarray, float32, ``(M, N, 3)`` RGB (or ``(M, N)`` with ``gray``).
    """
    p = _existing(path)
    ext = p.suffix.lower()
    if ext == ".exr":
        a = read_exr(p, max_pixels=max_pixels)
    elif ext == ".pfm":
        a = read_pfm(p, max_pixels=max_pixels)
    elif ext in _RASTER:
        a = _read_raster(p, max_pixels=max_pixels)
        if a.dtype in (np.uint8, np.uint16):
            a = _decode_integer(a, linear)
        else:
            a = np.asarray(a, dtype=np.float32)
    else:
        raise StereofxError(f"{p.name}: unsupported image format {ext!r} (use PNG, JPEG, TIFF, EXR or PFM)")
    if a.ndim == 3 and a.shape[2] == 4:
        a = a[..., :3]
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if gray:
        return np.ascontiguousarray(a if a.ndim == 2 else a.mean(axis=2), dtype=np.float32)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] != 3:
        raise StereofxError(f"{p.name}: expected 1, 3 or 4 channels, got shape {a.shape}")
    return np.ascontiguousarray(a, dtype=np.float32)


def _read_raster(p: Path, *, max_pixels: int | None = None) -> np.ndarray:
    """Raw pixel values (uint8/uint16/float) in RGB order; the size is checked from the header first."""
    data = np.fromfile(str(p), dtype=np.uint8)
    if not data.size:
        raise StereofxError(f"{p.name}: not a readable image (empty file)")
    w, h = raster_size(data, p.name)
    check_pixels(w, h, p.name, _limit(max_pixels))
    if p.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        try:
            a = tifffile.imread(str(p))
        except Exception as exc:  # corrupt, not a TIFF, or a compression tifffile lacks: try OpenCV
            try:
                a = _imdecode(data, p.name)
            except StereofxError:
                raise StereofxError(f"{p.name}: not a readable TIFF ({exc.__class__.__name__})") from None
            return np.ascontiguousarray(a[..., ::-1] if a.ndim == 3 else a)
        if a.ndim == 3 and a.shape[0] in (3, 4) and a.shape[2] not in (3, 4):
            a = np.moveaxis(a, 0, -1)
        return a
    a = _imdecode(data, p.name)
    if a.ndim == 3:
        a = a[..., [2, 1, 0, 3][: a.shape[2]]] if a.shape[2] == 4 else a[..., ::-1]
    return np.ascontiguousarray(a)


def write_image(path, image, *, bit_depth: int = 8, encoded: bool = False, quality: int = 95) -> Path:
    """Write an image; the format follows the file extension.

    Linear float input is clipped to ``[0, 1]``, sRGB-encoded and quantised for
    PNG/JPEG/TIFF (``bit_depth`` 8 or 16; JPEG is always 8). EXR and PFM store the linear
    float values unclipped. ``encoded=True`` says the values are already sRGB-encoded.
    """
    p = Path(path)
    ext = p.suffix.lower()
    a = np.asarray(image)
    if a.ndim not in (2, 3):
        raise StereofxError(f"image to write must be (M, N) or (M, N, 3), got {a.shape}")
    if ext == ".exr":
        return write_exr(p, a)
    if ext == ".pfm":
        return write_pfm(p, a)
    if ext not in _RASTER:
        raise StereofxError(f"{p.name}: unsupported output format {ext!r} (use PNG, JPEG, TIFF, EXR or PFM)")
    if bit_depth not in (8, 16):
        raise StereofxError(f"bit_depth must be 8 or 16, got {bit_depth}")
    if ext in (".jpg", ".jpeg", ".bmp", ".ppm", ".pgm"):
        bit_depth = 8
    if np.issubdtype(a.dtype, np.integer):
        q = a
    else:
        top = 255 if bit_depth == 8 else 65535
        q = np.empty(a.shape, np.uint8 if bit_depth == 8 else np.uint16)
        for y0 in range(0, a.shape[0], 256):  # row blocks: no full-size float temporaries at 12 MP
            v = np.nan_to_num(np.asarray(a[y0:y0 + 256], dtype=np.float32), nan=0.0, posinf=1.0, neginf=0.0)
            v = np.clip(v, 0.0, 1.0)
            if not encoded:
                v = linear_to_srgb(v)
            q[y0:y0 + 256] = np.round(np.clip(v, 0, 1) * top)
    _write_raster(p, q, quality=quality)
    return p


def _write_raster(p: Path, q: np.ndarray, *, quality: int = 95) -> None:
    import cv2

    ext = p.suffix.lower()
    if ext in (".tif", ".tiff"):
        import tifffile

        with atomic_path(p) as tmp:
            tifffile.imwrite(str(tmp), np.ascontiguousarray(q), photometric="rgb" if q.ndim == 3 else "minisblack")
        return
    if q.ndim == 3:
        q = q[..., ::-1]  # RGB → BGR at the OpenCV boundary
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if ext in (".jpg", ".jpeg") else []
    ok, buf = cv2.imencode(ext if ext != ".tiff" else ".tif", np.ascontiguousarray(q), params)
    if not ok:
        raise StereofxError(f"could not encode {p.name}")
    with atomic_path(p) as tmp:
        buf.tofile(str(tmp))


# ----------------------------------------------------------------------------- PFM
def _pfm_header(p: Path, raw: bytes | None = None):
    """``(width, height, channels, data offset)`` of a PFM file, or a one-line error."""
    if raw is None:
        with open(p, "rb") as fh:
            raw = fh.read(256)
    try:
        tokens = []
        pos = 0
        while len(tokens) < 4:
            m = re.compile(rb"\s*(\S+)").match(raw, pos)
            if not m:
                raise ValueError
            tokens.append(m.group(1))
            pos = m.end()
        pos += 1  # exactly one whitespace byte after the scale
        kind = tokens[0]
        if kind not in (b"PF", b"Pf"):
            raise ValueError
        w, h, scale = int(tokens[1]), int(tokens[2]), float(tokens[3])
        channels = 3 if kind == b"PF" else 1
        if w <= 0 or h <= 0 or scale == 0 or not np.isfinite(scale):
            raise ValueError
    except (ValueError, IndexError):
        raise StereofxError(f"{p.name}: not a PFM file (bad header)") from None
    return w, h, channels, (pos, scale)


def read_pfm(path, *, max_pixels: int | None = None) -> np.ndarray:
    """Read a PFM file as Middlebury writes it.

    Header ``PF`` (3 channels) or ``Pf`` (1), ``width height``, then a scale whose sign
    gives the byte order (negative = little-endian); rows run bottom to top. ``inf``
    values (Middlebury's "unknown") are kept; convert with :func:`read_disparity`.
    """
    p = _existing(path)
    w, h, channels, (pos, scale) = _pfm_header(p)
    check_pixels(w, h, p.name, _limit(max_pixels))
    with open(p, "rb") as fh:
        raw = fh.read()
    dtype = "<f4" if scale < 0 else ">f4"
    n = w * h * channels
    if len(raw) - pos < 4 * n:
        raise StereofxError(f"{p.name}: PFM data is truncated ({len(raw) - pos} bytes, expected {4 * n})")
    a = np.frombuffer(raw, dtype=dtype, count=n, offset=pos).astype(np.float32)
    a = a.reshape((h, w, channels) if channels == 3 else (h, w))
    return np.ascontiguousarray(a[::-1])


def write_pfm(path, array) -> Path:
    """Write float32 data as PFM, little-endian (scale −1), rows bottom to top."""
    a = np.asarray(array, dtype=np.float32)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise StereofxError(f"PFM holds (M, N) or (M, N, 3) arrays, got {a.shape}")
    header = f"{'PF' if a.ndim == 3 else 'Pf'}\n{a.shape[1]} {a.shape[0]}\n-1\n".encode("ascii")
    p = Path(path)
    with atomic_path(p) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header)
            fh.write(np.ascontiguousarray(a[::-1]).astype("<f4").tobytes())
    return p


def read_disparity(path, *, max_pixels: int | None = None) -> np.ndarray:
    """Read a disparity map (PFM, EXR, or 16-bit PNG scaled by 1/256 as KITTI does).

    Returns float32 ``(M, N)`` with NaN for unknown (Middlebury ``inf``, KITTI 0). A file
    with several channels (an image saved as PFM/EXR) is refused: a disparity has one.
    """
    p = _existing(path)
    ext = p.suffix.lower()
    if ext == ".pfm":
        d = read_pfm(p, max_pixels=max_pixels)
    elif ext == ".exr":
        d = read_exr(p, max_pixels=max_pixels)
    elif ext == ".png":
        raw = _read_raster(p, max_pixels=max_pixels)
        if raw.dtype != np.uint16:
            raise StereofxError(f"{p.name}: a PNG disparity must be 16-bit (KITTI: value/256, 0 = unknown)")
        d = raw.astype(np.float32) / 256.0
        d[raw == 0] = np.nan
    else:
        raise StereofxError(f"{p.name}: unsupported disparity format {ext!r} (use PFM, EXR or 16-bit PNG)")
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise StereofxError(f"{p.name}: a disparity has one channel but this file has {d.shape[2]} "
                            "(an image, not a disparity?)")
    d = np.array(d, dtype=np.float32)
    d[~np.isfinite(d)] = np.nan
    return d


def write_disparity(path, disparity) -> Path:
    """Write a disparity map; NaN (invalid) is stored as ``inf`` in PFM, Middlebury-style."""
    d = np.array(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise StereofxError(f"disparity must be (M, N), got {d.shape}")
    d[~np.isfinite(d)] = np.inf
    p = Path(path)
    if p.suffix.lower() == ".pfm":
        return write_pfm(p, d)
    if p.suffix.lower() == ".exr":
        return write_exr(p, d)
    raise StereofxError(f"{p.name}: write disparities as .pfm or .exr")


# ----------------------------------------------------------------------------- EXR
def _exr_size(p: Path) -> tuple[int, int]:
    import OpenEXR

    try:
        with OpenEXR.File(str(p), header_only=True) as f:
            lo, hi = f.header()["dataWindow"]
    except Exception as exc:
        raise StereofxError(f"{p.name}: not a readable OpenEXR file ({exc.__class__.__name__})") from None
    return int(hi[0]) - int(lo[0]) + 1, int(hi[1]) - int(lo[1]) + 1


def read_exr(path, *, max_pixels: int | None = None) -> np.ndarray:
    """Read an OpenEXR file as float32 ``(M, N, 3)`` (RGB) or ``(M, N)`` (one channel)."""
    import OpenEXR

    p = _existing(path)
    check_pixels(*_exr_size(p), p.name, _limit(max_pixels))
    try:
        with OpenEXR.File(str(p), separate_channels=True) as f:
            ch = f.channels()
            names = list(ch.keys())
            if all(c in ch for c in "RGB"):
                a = np.stack([ch[c].pixels for c in "RGB"], axis=-1)
            elif len(names) == 1:
                a = ch[names[0]].pixels
            elif "Y" in ch:
                a = ch["Y"].pixels
            else:
                a = np.stack([ch[c].pixels for c in sorted(names)[:3]], axis=-1)
    except StereofxError:
        raise
    except Exception as exc:
        raise StereofxError(f"{p.name}: not a readable OpenEXR file ({exc.__class__.__name__})") from None
    return np.ascontiguousarray(a, dtype=np.float32)


def write_exr(path, array) -> Path:
    """Write float32 data as OpenEXR (ZIP compressed): RGB for ``(M, N, 3)``, Y for ``(M, N)``."""
    import OpenEXR

    a = np.ascontiguousarray(np.asarray(array, dtype=np.float32))
    if a.ndim == 3 and a.shape[2] == 3:
        channels = {c: np.ascontiguousarray(a[..., i]) for i, c in enumerate("RGB")}
    elif a.ndim == 2:
        channels = {"Y": a}
    else:
        raise StereofxError(f"EXR holds (M, N) or (M, N, 3) arrays, got {a.shape}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    p = Path(path)
    with atomic_path(p) as tmp:
        with OpenEXR.File(header, channels) as f:
            f.write(str(tmp))
    return p


# ----------------------------------------------------------------------------- masks
def read_mask(path, *, max_pixels: int | None = None) -> np.ndarray:
    """Read a mask or matte as stored: uint8 or uint16 ``(M, N)`` (first channel)."""
    p = _existing(path)
    a = _read_raster(p, max_pixels=max_pixels)
    if a.ndim == 3:
        a = a[..., 0]
    if a.dtype not in (np.uint8, np.uint16):
        raise StereofxError(f"{p.name}: a mask must be an 8- or 16-bit image, got {a.dtype}")
    return a


def write_mask(path, mask, *, bit_depth: int = 8) -> Path:
    """Write a mask: integer arrays as they are; floats in ``[0, 1]`` scaled to 8/16 bits."""
    m = np.asarray(mask)
    if m.dtype == bool:
        m = m.astype(np.uint8) * 255
    elif not np.issubdtype(m.dtype, np.integer):
        top = 255 if bit_depth == 8 else 65535
        m = np.round(np.clip(np.nan_to_num(m.astype(np.float32)), 0, 1) * top).astype(
            np.uint8 if bit_depth == 8 else np.uint16
        )
    p = Path(path)
    _write_raster(p, np.ascontiguousarray(m))
    return p
