"""reference.camera and reference.color against closed forms."""

import numpy as np
import pytest

from reference import color
from reference.camera import StereoCamera, depth_to_disparity, disparity_to_depth
from reference.errors import StereofxError


def test_disparity_depth_round_trip_with_doffs():
    d = np.array([1.0, 10.0, 55.5], np.float32)
    z = disparity_to_depth(d, focal_px=1000, baseline_m=0.2, doffs=5.0)
    assert np.allclose(z, 200.0 / (d + 5.0))
    assert np.allclose(depth_to_disparity(z, focal_px=1000, baseline_m=0.2, doffs=5.0), d, rtol=1e-6)


def test_infinity_and_invalid_are_explicit():
    z = disparity_to_depth(np.array([0.0, -1.0, np.nan]), focal_px=100, baseline_m=1)
    assert np.isinf(z[0]) and np.isnan(z[1]) and np.isnan(z[2])
    d = depth_to_disparity(np.array([np.inf, 0.0, -3.0, np.nan]), focal_px=100, baseline_m=1, doffs=2.0)
    assert d[0] == -2.0 and np.isnan(d[1:]).all()


def test_ray_distance_is_z_on_axis_and_longer_off_axis():
    cam = StereoCamera(focal_px=100, baseline_m=0.1, cx=50, cy=40, width=101, height=81)
    r = cam.ray_distance(np.full((81, 101), 2.0, np.float32))
    assert r[40, 50] == pytest.approx(2.0)
    assert r[0, 0] == pytest.approx(2.0 * np.sqrt(1 + 0.25 + 0.16), rel=1e-6)
    rays = cam.rays()
    assert np.allclose(np.linalg.norm(rays, axis=-1), 1, atol=1e-6)


def test_camera_from_physical_and_errors():
    cam = StereoCamera.from_physical(width=640, height=480, focal_length_mm=50, sensor_width_mm=36, baseline_m=0.1)
    assert cam.focal_px == pytest.approx(50 / 36 * 640) and cam.focal_length_mm == pytest.approx(50)
    with pytest.raises(StereofxError, match="baseline_m"):
        StereoCamera(focal_px=1, baseline_m=0, cx=0, cy=0, width=1, height=1)
    half = cam.scaled(0.5)
    assert half.width == 320 and half.focal_px == pytest.approx(cam.focal_px / 2)


def test_srgb_round_trip_and_known_values(rng):
    v = rng.random(1000).astype(np.float32)
    assert np.allclose(color.srgb_to_linear(color.linear_to_srgb(v)), v, atol=1e-6)
    assert float(color.linear_to_srgb(np.float32(0.0031308))) == pytest.approx(0.0404500, abs=1e-6)


def test_lab_white_black_and_round_trip(rng):
    assert np.allclose(color.rgb_to_lab(np.ones(3)), [100, 0, 0], atol=1e-3)
    assert np.allclose(color.rgb_to_lab(np.zeros(3)), [0, 0, 0], atol=1e-6)
    rgb = rng.random((50, 3)).astype(np.float32)
    assert np.allclose(color.lab_to_rgb(color.rgb_to_lab(rgb)), rgb, atol=1e-4)


def test_hsv_known_values_and_round_trip(rng):
    hsv = color.rgb_to_hsv(np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0.5, 0.5, 0.5]], np.float32))
    assert np.allclose(hsv[:, 0], [0, 120, 240, 60, 0])
    assert np.allclose(hsv[:, 1], [1, 1, 1, 1, 0]) and hsv[4, 2] == pytest.approx(0.5)
    rgb = rng.random((200, 3)).astype(np.float32)
    assert np.allclose(color.hsv_to_rgb(color.rgb_to_hsv(rgb)), rgb, atol=1e-5)


def test_luminance_weights():
    assert float(color.luminance(np.ones(3))) == pytest.approx(1.0, abs=1e-6)
    assert float(color.luminance(np.array([0, 1, 0]))) == pytest.approx(0.7152)
