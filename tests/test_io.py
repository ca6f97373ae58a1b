"""reference.io: formats round-trip and follow the conventions of the files they mimic."""

import struct

import numpy as np
import pytest

from reference import io
from reference.errors import StereofxError


def _middlebury_pfm_bytes(a: np.ndarray, little=True) -> bytes:
    """A PFM exactly as Middlebury's C++ code writes it: header, scale sign = endianness, rows bottom to top."""
    h, w = a.shape[:2]
    kind = b"PF" if a.ndim == 3 else b"Pf"
    scale = b"-1.0" if little else b"1.0"
    fmt = "<f4" if little else ">f4"
    return kind + b"\n" + f"{w} {h}".encode() + b"\n" + scale + b"\n" + np.ascontiguousarray(a[::-1]).astype(fmt).tobytes()


@pytest.mark.parametrize("little", [True, False])
def test_pfm_reads_middlebury_layout(tmp_path, little):
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    a[0, 0] = np.inf
    p = tmp_path / "d.pfm"
    p.write_bytes(_middlebury_pfm_bytes(a, little))
    b = io.read_pfm(p)
    assert b.shape == (3, 4)
    assert np.isinf(b[0, 0]) and b[0, 1] == 1.0 and b[2, 3] == 11.0  # first row of memory = top row


def test_pfm_written_bytes_follow_middlebury(tmp_path):
    a = np.array([[1.0, 2.0], [3.0, np.inf]], np.float32)
    p = io.write_pfm(tmp_path / "x.pfm", a)
    raw = p.read_bytes()
    assert raw.startswith(b"Pf\n2 2\n-1\n")
    data = raw[len(b"Pf\n2 2\n-1\n"):]
    first_stored = struct.unpack("<ff", data[:8])
    assert first_stored == (3.0, np.inf)  # bottom row first


def test_pfm_colour_round_trip(tmp_path, rng):
    a = rng.random((5, 7, 3)).astype(np.float32)
    assert np.array_equal(io.read_pfm(io.write_pfm(tmp_path / "c.pfm", a)), a)


def test_disparity_nan_is_inf_on_disk(tmp_path):
    d = np.array([[np.nan, 1.5], [2.0, 3.0]], np.float32)
    p = io.write_disparity(tmp_path / "d.pfm", d)
    assert np.isinf(io.read_pfm(p)[0, 0])
    back = io.read_disparity(p)
    assert np.isnan(back[0, 0]) and back[1, 1] == 3.0


def test_kitti_png_disparity(tmp_path):
    raw = np.array([[0, 256], [512, 1000]], np.uint16)
    io.write_mask(tmp_path / "k.png", raw)
    d = io.read_disparity(tmp_path / "k.png")
    assert np.isnan(d[0, 0]) and d[0, 1] == 1.0 and d[1, 0] == 2.0 and d[1, 1] == pytest.approx(1000 / 256)


@pytest.mark.parametrize("ext,bits,tol", [(".png", 8, 0.5 / 255), (".png", 16, 0.5 / 65535), (".tif", 16, 0.5 / 65535),
                                          (".tif", 8, 0.5 / 255), (".jpg", 8, 12 / 255)])
def test_raster_round_trip(tmp_path, ext, bits, tol, rng):
    from reference.color import linear_to_srgb

    a = rng.random((16, 20, 3)).astype(np.float32)
    if ext == ".jpg":
        a = np.ones((16, 20, 3), np.float32) * rng.random(3).astype(np.float32)  # flat colour: JPEG-friendly
    p = io.write_image(tmp_path / f"im{ext}", a, bit_depth=bits)
    b = io.read_image(p)
    assert b.shape == a.shape and b.dtype == np.float32
    # compare in the encoded domain, where quantisation is uniform
    assert np.abs(linear_to_srgb(b) - linear_to_srgb(a)).max() <= tol + 1e-6


def test_clipped_pixels_decode_to_exactly_one(tmp_path):
    a = np.full((4, 4, 3), 255, np.uint8)
    a[0, 0] = (254, 255, 255)
    io.write_image(tmp_path / "w.png", a)
    b = io.read_image(tmp_path / "w.png")
    assert (b[1:, 1:] == 1.0).all() and b[0, 0, 0] < 1.0


def test_gamma_space_read(tmp_path):
    a = np.full((2, 2, 3), 128, np.uint8)
    io.write_image(tmp_path / "g.png", a)
    assert io.read_image(tmp_path / "g.png", linear=False)[0, 0, 0] == pytest.approx(128 / 255)
    assert io.read_image(tmp_path / "g.png")[0, 0, 0] == pytest.approx(0.2158605, abs=1e-5)


def test_gray_file_becomes_rgb(tmp_path):
    io.write_mask(tmp_path / "m.png", np.full((3, 5), 200, np.uint8))
    assert io.read_image(tmp_path / "m.png").shape == (3, 5, 3)
    assert io.read_image(tmp_path / "m.png", gray=True).shape == (3, 5)


def test_exr_round_trip_keeps_hdr(tmp_path, rng):
    a = (rng.random((9, 11, 3)) * 50).astype(np.float32)
    b = io.read_exr(io.write_exr(tmp_path / "h.exr", a))
    assert np.array_equal(a, b)
    y = rng.random((4, 6)).astype(np.float32)
    assert np.array_equal(io.read_exr(io.write_exr(tmp_path / "y.exr", y)), y)


@pytest.mark.parametrize("name,content", [("bad.png", b"not an image"), ("bad.pfm", b"PX\n1 1\n-1\n"),
                                          ("trunc.pfm", b"Pf\n10 10\n-1\n\x00\x00"), ("bad.exr", b"\x76\x2f\x31\x01junk"),
                                          ("empty.png", b""), ("bad.tif", b"II*\x00garbage")])
def test_corrupt_files_give_one_line_errors(tmp_path, name, content):
    p = tmp_path / name
    p.write_bytes(content)
    with pytest.raises(StereofxError) as e:
        io.read_image(p) if not name.endswith(".pfm") else io.read_pfm(p)
    assert "\n" not in str(e.value) and name in str(e.value)


def test_missing_and_unsupported(tmp_path):
    with pytest.raises(StereofxError, match="not found"):
        io.read_image(tmp_path / "nope.png")
    (tmp_path / "x.gif").write_bytes(b"GIF89a")
    with pytest.raises(StereofxError, match="unsupported"):
        io.read_image(tmp_path / "x.gif")


def test_failed_write_leaves_no_partial_file(tmp_path):
    with pytest.raises(StereofxError):
        io.write_pfm(tmp_path / "x.pfm", np.zeros((2, 2, 2)))
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(StereofxError, match="does not exist"):
        io.write_image(tmp_path / "no" / "x.png", np.zeros((2, 2, 3)))


MIDDLEBURY_CALIB = """cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]
cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]
doffs=131.111
baseline=193.001
width=2964
height=1988
ndisp=280
isint=0
vmin=31
vmax=257
dyavg=0.918
dymax=1.516
"""


def test_calib_reads_middlebury_2014(tmp_path):
    p = tmp_path / "calib.txt"
    p.write_text(MIDDLEBURY_CALIB)
    c = io.read_calib(p)
    assert c["cam0"].shape == (3, 3) and c["ndisp"] == 280 and c["dymax"] == 1.516
    cam = io.camera_from_calib(c)
    assert cam.focal_px == 3997.684 and cam.baseline_m == pytest.approx(0.193001) and cam.doffs == 131.111
    assert (cam.width, cam.height) == (2964, 1988)
    # Middlebury: Z = baseline * f / (d + doffs), in the baseline's unit
    assert float(cam.depth(np.float32(100.0))) == pytest.approx(0.193001 * 3997.684 / 231.111, rel=1e-6)
    back = io.read_calib(io.write_calib(tmp_path / "c2.txt", io.calib_from_camera(cam, ndisp=280)))
    assert io.camera_from_calib(back) == cam


def test_calib_errors(tmp_path):
    p = tmp_path / "calib.txt"
    p.write_text("cam0=[1 2; 3 4]\nbaseline=1\n")
    with pytest.raises(StereofxError, match="line 1"):
        io.read_calib(p)
    p.write_text("width=10\n")
    with pytest.raises(StereofxError, match="missing cam0"):
        io.read_calib(p)


def test_scene_folder_as_middlebury_distributes_it(tmp_path, motorcycle):
    from reference.data import write_motorcycle

    folder = write_motorcycle(tmp_path / "Motorcycle")
    s = io.read_scene(folder)
    assert s.left.shape == (500, 741, 3) and s.camera.doffs == pytest.approx(31.086)
    valid = np.isfinite(motorcycle.disparity)
    assert np.array_equal(np.isfinite(s.disparity), valid)
    assert np.allclose(s.disparity[valid], motorcycle.disparity[valid])
    assert s.alpha is None and s.meta == {} and s.max_disparity() == 64


def test_scene_folder_2014_names_and_errors(tmp_path, planes_pair):
    from reference.camera import StereoCamera

    left, right, disp, occ = planes_pair
    cam = StereoCamera(focal_px=100, baseline_m=0.1, cx=47.5, cy=31.5, width=96, height=64)
    folder = io.write_scene(tmp_path / "s", left=left, right=right, camera=cam, ndisp=16, disparity=disp,
                            mask_nocc=np.where(occ, 128, 255).astype(np.uint8), meta={"family": "test"})
    (folder / "disp0GT.pfm").rename(folder / "disp0.pfm")  # Middlebury 2014 full-size naming
    s = io.read_scene(folder)
    assert np.array_equal(s.disparity, disp) and s.meta["family"] == "test" and (s.mask_nocc == 128).sum() == occ.sum()
    (folder / "calib.txt").unlink()
    with pytest.raises(StereofxError, match="calib.txt"):
        io.read_scene(folder)
    with pytest.raises(StereofxError, match="not found"):
        io.read_scene(tmp_path / "missing")
