"""Fog model (SPEC §3, thesis (4.6)-(4.11)) against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from reference.camera import StereoCamera
from reference.color import linear_to_srgb, srgb_to_linear
from reference.errors import StereofxError
from reference.fog import BezierArc, FogRenderer, HeightFog, effective_length, fog, path_length

AIR = np.array([0.7, 0.8, 0.9], np.float32)


@pytest.fixture
def scene():
    rng = np.random.default_rng(7)
    h, w = 24, 36
    img = rng.random((h, w, 3), dtype=np.float32)
    cam = StereoCamera(focal_px=40.0, baseline_m=0.1, cx=17.0, cy=11.5, width=w, height=h)
    return img, cam


def ray_factor(cam, shape):
    y, x = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    return np.sqrt(1 + ((x - cam.cx) / cam.focal_px) ** 2 + ((y - cam.cy) / cam.focal_px) ** 2)


def test_constant_depth_exact_blend_z(scene):
    img, cam = scene
    D, rho = 3.5, 0.2
    depth = np.full(img.shape[:2], D, np.float32)
    out = fog(img, depth, camera=cam, density_per_m=rho, air=AIR, omega=0.0, distance="z")
    tau = np.exp(-rho * D)
    np.testing.assert_allclose(out, tau * img + (1 - tau) * AIR, rtol=1e-5, atol=1e-6)


def test_constant_depth_exact_blend_ray(scene):
    img, cam = scene
    D, rho = 3.5, 0.2
    depth = np.full(img.shape[:2], D, np.float32)
    out = fog(img, depth, camera=cam, density_per_m=rho, air=AIR, omega=0.0, distance="ray")
    tau = np.exp(-rho * D * ray_factor(cam, img.shape))[..., None]
    np.testing.assert_allclose(out, tau * img + (1 - tau) * AIR, rtol=1e-5, atol=1e-6)
    # The ray is longer than z off-axis: more fog in the corners than in the centre.
    z_out = fog(img, depth, camera=cam, density_per_m=rho, air=AIR, omega=0.0, distance="z")
    assert np.abs(out[0, 0] - AIR).max() < np.abs(z_out[0, 0] - AIR).max()


def test_fog_colour_with_blur_constant_image(scene):
    _, cam = scene
    img = np.full((24, 36, 3), [0.2, 0.4, 0.1], np.float32)
    depth = np.full(img.shape[:2], 2.0, np.float32)
    omega, rho = 0.6, 0.3
    out = fog(img, depth, camera=cam, density_per_m=rho, air=AIR, omega=omega, sigma_px=3, distance="z")
    c_fog = (AIR + omega * img[0, 0]) / (1 + omega)
    tau = np.exp(-rho * 2.0)
    np.testing.assert_allclose(out, np.broadcast_to(tau * img[0, 0] + (1 - tau) * c_fog, img.shape), rtol=1e-5)


def test_fog_colour_blur_matches_gaussian(scene):
    img, cam = scene
    depth = np.full(img.shape[:2], 1e9, np.float32)  # practically only fog colour
    omega, sigma = 1.5, 2.0
    out = fog(img, depth, camera=cam, density_per_m=1.0, air=AIR, omega=omega, sigma_px=sigma)
    blur = np.stack([ndimage.gaussian_filter(img[..., c].astype(np.float64), sigma, mode="mirror", truncate=4.0)
                     for c in range(3)], axis=-1)
    np.testing.assert_allclose(out, (AIR + omega * blur) / (1 + omega), atol=2e-3)


def test_zero_density_returns_input(scene):
    img, cam = scene
    depth = np.full(img.shape[:2], 5.0, np.float32)
    depth[:4] = np.inf  # even the sky stays clear without fog
    for camera in (cam, None):
        out = fog(img, depth, camera=camera, density_per_m=0.0, air=AIR, omega=0.5)
        np.testing.assert_array_equal(out, img)


def test_infinite_depth_gives_fog_colour(scene):
    img, cam = scene
    depth = np.full(img.shape[:2], np.inf, np.float32)
    out = fog(img, depth, camera=cam, density_per_m=0.05, air=AIR, omega=0.0)
    np.testing.assert_array_equal(out, np.broadcast_to(AIR, img.shape))
    r = FogRenderer(img, depth, camera=cam, sigma_px=2.0)
    out = r.render(density_per_m=0.05, air=AIR, omega=0.5)
    np.testing.assert_allclose(out, (AIR + 0.5 * r.blurred()) / 1.5, rtol=1e-6)


def test_sky_distance_makes_sky_finite(scene):
    img, cam = scene
    depth = np.full(img.shape[:2], np.inf, np.float32)
    out = fog(img, depth, camera=cam, density_per_m=0.1, air=AIR, omega=0.0, distance="z", sky_distance_m=10.0)
    tau = np.exp(-1.0)
    np.testing.assert_allclose(out, tau * img + (1 - tau) * AIR, rtol=1e-5)


def test_heterogeneous_with_unit_maps_and_identity_arc_is_homogeneous(scene):
    img, cam = scene
    rng = np.random.default_rng(3)
    depth = (rng.random(img.shape[:2]) * 20 + 1).astype(np.float32)
    depth[:3] = np.inf
    kw = dict(camera=cam, density_per_m=0.15, air=AIR, omega=0.4, sigma_px=2.0)
    homo = fog(img, depth, **kw)
    ones = np.ones(img.shape[:2], np.float32)
    het = fog(img, depth, texture=ones, mask=ones, arc=BezierArc.identity(), **kw)
    np.testing.assert_array_equal(het, homo)
    # An identity arc with other control positions goes through the LUT and still is the identity.
    diag = BezierArc((0, 0), (0.1, 0.1), (0.95, 0.95), (1, 1))
    assert not diag.is_identity
    np.testing.assert_allclose(fog(img, depth, texture=ones, mask=ones, arc=diag, **kw), homo, atol=1e-5)


def test_heterogeneous_closed_form(scene):
    img, cam = scene
    rng = np.random.default_rng(4)
    depth = (rng.random(img.shape[:2]) * 10 + 1).astype(np.float32)
    T = rng.random(img.shape[:2]).astype(np.float32)
    M = rng.random(img.shape[:2]).astype(np.float32)
    arc = BezierArc((0.0, 0.3), (0.2, 0.3), (0.5, 1.0), (0.9, 1.0))
    rho = 0.3
    out = fog(img, depth, camera=cam, density_per_m=rho, air=AIR, omega=0.0, texture=T, mask=M, arc=arc,
              distance="z")
    tau = arc(np.exp(-depth.astype(np.float64) * rho * T * M))[..., None]
    np.testing.assert_allclose(out, tau * img + (1 - tau) * AIR, atol=2e-5)
    r = FogRenderer(img, depth, camera=cam, distance="z")
    np.testing.assert_allclose(r.transmittance(density_per_m=rho, texture=T, mask=M, arc=arc), tau[..., 0], atol=2e-5)


def test_texture_integer_and_rgb_are_scaled(scene):
    img, cam = scene
    depth = np.full(img.shape[:2], 4.0, np.float32)
    t8 = np.full(img.shape[:2], 255, np.uint8)
    t8[:, :10] = 0
    out = fog(img, depth, camera=cam, density_per_m=0.3, texture=t8, omega=0.0)
    np.testing.assert_array_equal(out[:, :10], img[:, :10])  # T = 0: no fog
    np.testing.assert_array_equal(out[:, 10:], fog(img, depth, camera=cam, density_per_m=0.3, omega=0.0)[:, 10:])
    rgb = np.repeat(t8[..., None], 3, axis=2)
    np.testing.assert_array_equal(fog(img, depth, camera=cam, density_per_m=0.3, texture=rgb, omega=0.0), out)


def test_gamma_space_reproduces_thesis_maths(scene):
    img, cam = scene
    depth = np.full(img.shape[:2], 2.0, np.float32)
    out = fog(img, depth, camera=cam, density_per_m=0.4, air=AIR, omega=0.0, distance="z", gamma_space=True)
    tau = np.exp(-0.8)
    enc = tau * linear_to_srgb(img) + (1 - tau) * linear_to_srgb(AIR)
    np.testing.assert_allclose(out, srgb_to_linear(enc), rtol=1e-5, atol=1e-6)
    linear = fog(img, depth, camera=cam, density_per_m=0.4, air=AIR, omega=0.0, distance="z")
    assert np.abs(out - linear).max() > 1e-3  # the two really differ


def test_relative_depth_scale_is_the_median(scene):
    img, _ = scene
    rng = np.random.default_rng(5)
    depth = (rng.random(img.shape[:2]) * 50 + 10).astype(np.float32)
    depth[0, :5] = np.inf
    med = float(np.median(depth[np.isfinite(depth)]))
    length, scale = path_length(depth)
    assert scale == pytest.approx(med)
    # Units do not matter: depth in mm gives the same fog as depth in m.
    a = fog(img, depth, density_per_m=1.0, omega=0.0)
    b = fog(img, depth * 1000, density_per_m=1.0, omega=0.0)
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    k = np.unravel_index(np.argmin(np.abs(depth - med)), depth.shape)
    tau = np.exp(-depth[k] / med)
    np.testing.assert_allclose(a[k], tau * img[k] + (1 - tau) * np.float32(0.8), rtol=1e-5)


def test_height_fog_zero_falloff_equals_homogeneous(scene):
    img, cam = scene
    rng = np.random.default_rng(6)
    depth = (rng.random(img.shape[:2]) * 20 + 1).astype(np.float32)
    depth[:4] = np.inf
    kw = dict(camera=cam, density_per_m=0.2, air=AIR, omega=0.3, sigma_px=2.0)
    hf = HeightFog(falloff_per_m=0.0, camera_height_m=3.0, pitch_deg=12.0)
    np.testing.assert_array_equal(fog(img, depth, height_fog=hf, **kw), fog(img, depth, **kw))
    # ... and a tiny falloff is continuous with it.
    hf = HeightFog(falloff_per_m=1e-6, camera_height_m=0.0)
    np.testing.assert_allclose(fog(img, depth, height_fog=hf, **kw)[4:], fog(img, depth, **kw)[4:], atol=1e-4)


def test_height_fog_matches_numerical_integral(scene):
    _, cam = scene
    rng = np.random.default_rng(8)
    depth = (rng.random((24, 36)) * 30 + 1).astype(np.float32)
    hf = HeightFog(falloff_per_m=0.4, camera_height_m=1.5, h0_m=0.5, pitch_deg=-8.0, roll_deg=5.0)
    L = cam.ray_distance(depth).astype(np.float64)
    g = effective_length(L, cam, hf).astype(np.float64)
    up = hf.up_vector(cam)
    u = cam.rays().astype(np.float64) @ up
    s = np.linspace(0, 1, 4001)[None, None, :] * L[..., None]
    dens = np.exp(-hf.falloff_per_m * (hf.camera_height_m + s * u[..., None] - hf.h0_m))
    numeric = np.trapezoid(dens, s, axis=-1)
    np.testing.assert_allclose(g, numeric, rtol=1e-4)


def test_height_fog_sky(scene):
    img, cam = scene
    depth = np.full(img.shape[:2], np.inf, np.float32)
    hf = HeightFog(falloff_per_m=0.5, camera_height_m=1.0, horizon_row=12.0)
    r = FogRenderer(img, depth, camera=cam)
    tau = r.transmittance(density_per_m=0.5, height_fog=hf)
    u = cam.rays() @ hf.up_vector(cam)
    up_rows = u > 1e-3
    # Climbing rays leave the fog: finite optical depth exp(-k hc)/(k u), the closed form ...
    np.testing.assert_allclose(tau[up_rows], np.exp(-0.5 * np.exp(-0.5) / (0.5 * u[up_rows])), rtol=1e-4)
    # ... rays at or below the horizon never leave it: pure fog colour.
    assert np.all(tau[u <= 0] == 0)
    assert tau[0].min() > tau[11].max()  # the higher in the sky, the clearer


def test_height_fog_denser_near_the_ground(scene):
    img, cam = scene
    depth = np.full(img.shape[:2], 10.0, np.float32)
    r = FogRenderer(img, depth, camera=cam, distance="z")
    tau = r.transmittance(density_per_m=0.3, height_fog=HeightFog(falloff_per_m=1.0, camera_height_m=1.0))
    assert np.all(np.diff(tau.mean(axis=1)) < 0)  # rows further down look through denser fog


def test_renderer_caches_and_out(scene):
    img, cam = scene
    rng = np.random.default_rng(9)
    depth = (rng.random(img.shape[:2]) * 10 + 1).astype(np.float32)
    r = FogRenderer(img, depth, camera=cam)
    a = r.render(density_per_m=0.2, sigma_px=1.0).copy()
    b = r.render(density_per_m=0.5, sigma_px=3.0, height_fog=HeightFog(falloff_per_m=0.3), distance="z")
    out = np.empty_like(img)
    c = r.render(density_per_m=0.2, sigma_px=1.0, out=out)
    assert c is out
    np.testing.assert_array_equal(c, a)
    assert np.abs(a - b).max() > 1e-3
    np.testing.assert_array_equal(a, fog(img, depth, camera=cam, density_per_m=0.2, sigma_px=1.0))
    with pytest.raises(StereofxError, match="out must be"):
        r.render(out=np.empty((2, 2, 3), np.float32))


def test_hdr_values_survive(scene):
    img, cam = scene
    hdr = img * 8.0
    depth = np.full(img.shape[:2], 1.0, np.float32)
    out = fog(hdr, depth, camera=cam, density_per_m=0.1, omega=0.0)
    assert out.max() > 5.0 and out.dtype == np.float32


def test_fog_grows_with_depth_on_motorcycle(motorcycle_half):
    from reference.refine import refine

    s = motorcycle_half
    disp = refine(s.disparity, s.left, method="scanline")
    depth = s.camera.depth(disp)
    r = FogRenderer(s.left, depth, camera=s.camera)
    tau = r.transmittance(density_per_m=0.3)
    near = depth < np.percentile(depth, 20)
    far = depth > np.percentile(depth, 80)
    assert tau[near].mean() > tau[far].mean() + 0.1
    out = r.render(density_per_m=0.3, air=(1, 1, 1), omega=0.0)
    # Far pixels are closer to the air colour than near ones.
    dist_air = np.abs(out - 1.0).mean(axis=2)
    assert dist_air[far].mean() < dist_air[near].mean()


@pytest.mark.parametrize("bad, match", [
    (dict(depth="nan"), "NaN"),
    (dict(depth="neg"), "> 0"),
    (dict(depth="shape"), "depth is"),
    (dict(distance="euclid"), "distance must be"),
    (dict(density_per_m=-1), "density_per_m"),
    (dict(omega=-0.5), "omega"),
    (dict(sigma_px=0), "sigma_px"),
    (dict(air=(1, 2)), "air"),
    (dict(arc=[0, 0, 1, 1]), "8 numbers"),
    (dict(height_fog="high"), "height_fog"),
    (dict(mask="maskshape"), "mask is"),
    (dict(sky_distance_m=0), "sky_distance_m"),
])
def test_bad_input_raises(scene, bad, match):
    img, cam = scene
    depth = np.full(img.shape[:2], 2.0, np.float32)
    kw = dict(bad)
    d = kw.pop("depth", None)
    if d == "nan":
        depth[3, 3] = np.nan
    elif d == "neg":
        depth[3, 3] = -1
    elif d == "shape":
        depth = depth[:-1]
    if kw.get("mask") == "maskshape":
        kw["mask"] = np.ones((3, 3), np.float32)
    with pytest.raises(StereofxError, match=match):
        fog(img, depth, camera=cam, **kw)


@pytest.mark.parametrize("sigma", [3.0, 14.0, 30.0])
def test_blur_is_close_to_an_exact_gaussian(motorcycle_half, sigma):
    from reference.fog import gaussian_blur

    img = motorcycle_half.left
    exact = np.stack([ndimage.gaussian_filter(img[..., c].astype(np.float64), sigma, mode="mirror", truncate=4.0)
                      for c in range(3)], axis=-1)
    got = gaussian_blur(img, sigma)
    inner = (slice(int(2 * sigma), -int(2 * sigma)),) * 2  # the reduced path treats the border slightly differently
    assert np.abs(got - exact)[inner].max() < 0.01 * img.max()
    assert np.abs(got - exact).mean() < 0.002 * img.max()


@pytest.mark.parametrize("pitch, roll, height", [(-12.0, 0.0, 1.1), (5.0, 4.0, 2.5)])
def test_ground_fit_recovers_the_camera_pose(pitch, roll, height):
    cam = StereoCamera(focal_px=300.0, baseline_m=0.1, cx=159.5, cy=119.5, width=320, height=240)
    truth = HeightFog(pitch_deg=pitch, roll_deg=roll, camera_height_m=height)
    up = truth.up_vector(cam)
    rays = cam.rays().astype(np.float64)
    down = -(rays @ up)  # how fast each ray descends
    with np.errstate(divide="ignore"):
        s = np.where(down > 1e-6, height / np.where(down > 1e-6, down, 1), np.inf)  # ray distance to the ground
    z = (s * rays[..., 2]).astype(np.float32)
    z[~np.isfinite(z)] = np.inf
    fit = HeightFog.from_ground(z, cam, falloff_per_m=0.7)
    assert fit.pitch_deg == pytest.approx(pitch, abs=0.05)
    assert fit.roll_deg == pytest.approx(roll, abs=0.05)
    assert fit.camera_height_m == pytest.approx(height, rel=1e-3)
    assert fit.falloff_per_m == 0.7
    with pytest.raises(StereofxError, match="at least 50"):
        HeightFog.from_ground(np.full((240, 320), np.inf, np.float32), cam)


def test_height_fog_from_reference_params_and_dict_round_trip():
    hf = HeightFog.from_reference_params({"height_falloff_per_m": 0.08, "fog_base_height_m": 0.1,
                                          "camera_height_m": 1.8}, pitch_deg=2.0)
    assert (hf.falloff_per_m, hf.h0_m, hf.camera_height_m, hf.pitch_deg) == (0.08, 0.1, 1.8, 2.0)
    assert HeightFog.from_dict(hf.to_dict()) == hf
    with pytest.raises(StereofxError, match="camera_height_m"):
        HeightFog.from_reference_params({"height_falloff_per_m": 0.08})
    with pytest.raises(StereofxError, match="no option"):
        HeightFog.from_dict({"falloff": 1})


@pytest.mark.parametrize("gamma", [False, True])
def test_display_render_is_the_encoded_render(scene, gamma):
    img, cam = scene
    rng = np.random.default_rng(11)
    depth = (rng.random(img.shape[:2]) * 10 + 1).astype(np.float32)
    r = FogRenderer(img * 1.3, depth, camera=cam)  # some values above 1: clipped for display
    kw = dict(density_per_m=0.2, air=AIR, omega=0.4, arc=BezierArc((0, 0.2), (0.3, 0.3), (0.6, 0.9), (0.9, 1.0)),
              gamma_space=gamma)
    want = np.round(np.clip(linear_to_srgb(np.clip(r.render(**kw), 0, 1)), 0, 1) * 255).astype(int)
    got = r.render_srgb8(**kw)
    assert got.dtype == np.uint8 and got.shape == img.shape
    assert np.abs(got.astype(int) - want).max() <= 1
    out = np.empty(img.shape, np.uint8)
    assert r.render_srgb8(**kw, out=out) is out


def test_maps_outside_the_unit_range_are_clipped_and_nan_refused(scene):
    img, cam = scene
    depth = np.full(img.shape[:2], 3.0, np.float32)
    r = FogRenderer(img, depth, camera=cam)
    big = np.full(img.shape[:2], 7.0, np.float32)
    np.testing.assert_array_equal(r.render(mask=big, texture=-big), r.render(mask=np.ones_like(big),
                                                                                texture=np.zeros_like(big)))
    bad = np.ones(img.shape[:2], np.float32)
    bad[2, 2] = np.nan
    with pytest.raises(StereofxError, match="NaN"):
        r.render(mask=bad)
    with pytest.raises(StereofxError, match="NaN"):
        r.render(texture=bad.astype(np.float64))


def test_dense_fog_on_the_sky_is_the_fog_colour_without_warnings():
    # ρ times the sky's (capped) infinite length overflows to −inf on purpose: τ = 0, no RuntimeWarning
    import warnings

    img = np.full((6, 8, 3), 0.3, np.float32)
    depth = np.full((6, 8), 5.0, np.float32)
    depth[:2] = np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = fog(img, depth, density_per_m=2.5, air=(0.7, 0.75, 0.8), omega=0.0)
    np.testing.assert_allclose(out[:2], np.broadcast_to(np.float32([0.7, 0.75, 0.8]), (2, 8, 3)), atol=1e-6)
    assert (out[2:] < 0.8).all() and (out[2:] > 0.3).all()
