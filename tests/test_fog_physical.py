"""Physically grounded fog (reference.fog.physical): closed forms and numerical quadrature."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from reference.camera import StereoCamera
from reference.errors import StereofxError
from reference.fog.physical import FOG_MODELS, column_depth, estimate_lighting, fog_model, physical_fog


def _camera(w=24, h=18, f=20.0):
    return StereoCamera(focal_px=f, cx=(w - 1) / 2, cy=(h - 1) / 2, baseline_m=0.1, width=w, height=h)


def test_column_depth_matches_quadrature():
    for k in (0.0, 0.08):
        for h in (-3.0, 0.0, 7.5, 40.0, 70.0):
            num, _ = quad(lambda x: 0.03 * (math.exp(-k * x) if k else 1.0), min(h, 60.0), 60.0)
            assert column_depth(h, sigma0=0.03, top=60.0, falloff=k) == pytest.approx(num, rel=1e-9, abs=1e-12)


def test_zero_density_returns_the_image():
    cam = _camera()
    rng = np.random.default_rng(0)
    img = rng.uniform(0.05, 0.8, (18, 24, 3)).astype(np.float32)
    depth = rng.uniform(2, 50, (18, 24)).astype(np.float32)
    out = physical_fog(img, depth, camera=cam, density_per_m=0.0, sun=(40, 10), sun_irradiance=(2, 2, 2),
                       sky_radiance=(0.3, 0.4, 0.6), glow=False)
    np.testing.assert_allclose(out, img, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("falloff", [0.0, 0.08])
def test_single_scattering_equals_numerical_quadrature(falloff):
    """Black scene, sun only: L = ∫ σ ϖ e^{−OD(t)} E e^{−C(h(t))/μ}/(4π) dt, integrated by scipy."""
    cam = _camera()
    depth = np.full((18, 24), 80.0, np.float32)
    img = np.zeros((18, 24, 3), np.float32)
    sigma, top, hc, alb, el = 0.03, 25.0, 1.7, 0.9, 35.0
    E = np.array([3.0, 2.0, 1.0])
    out, info = physical_fog(img, depth, camera=cam, density_per_m=sigma, layer_top_m=top, height_falloff_per_m=falloff,
                             camera_height_m=hc, albedo=alb, sun=(el, 20.0), sun_irradiance=E, sky_radiance=(0, 0, 0),
                             ground_albedo=0.0, multiple_scattering=False, glow=False, steps=400, occlusion=False,
                             return_info=True)
    mu = math.sin(math.radians(el))
    dens = lambda h: sigma * (math.exp(-falloff * h) if falloff else 1.0) if h <= top else 0.0  # noqa: E731
    rays = cam.rays().astype(np.float64)
    up = np.array([0.0, -1.0, 0.0])
    for (y, x) in [(0, 0), (9, 12), (17, 23), (3, 20)]:
        r = rays[y, x]
        u = float(r @ up)
        D = float(cam.ray_distance(depth)[y, x])

        def od(t):
            return quad(lambda s: dens(hc + u * s), 0.0, t, limit=200)[0]

        def integrand(t):
            h = hc + u * t
            return dens(h) * alb * math.exp(-od(t)) * math.exp(-column_depth(h, sigma0=sigma, top=top,
                                                                              falloff=falloff) / mu) / (4 * math.pi)

        want = quad(integrand, 0.0, D, limit=200)[0] * E
        np.testing.assert_allclose(out[y, x], want, rtol=0.01)
        assert info["transmittance"][y, x] == pytest.approx(math.exp(-od(D)), rel=1e-6)


def test_fog_dims_sunlit_surfaces_and_brightens_far_ones():
    cam = _camera()
    img = np.full((18, 24, 3), 0.3, np.float32)
    depth = np.full((18, 24), 3.0, np.float32)
    depth[:, 12:] = 300.0
    kw = dict(camera=cam, density_per_m=0.02, layer_top_m=60.0, sun=(30, 0), sun_irradiance=(3, 3, 3),
              sky_radiance=(0.5, 0.6, 0.8), glow=False)
    out = physical_fog(img, depth, **kw)
    koschmieder_near = math.exp(-0.02 * 3.0) * 0.3
    # near: hardly any fog along the ray, but less light reaches the surface through the layer
    assert out[9, 2].mean() < 0.95 * koschmieder_near
    # far: the in-scattered light dominates and is brighter than the surface
    assert out[9, 20].mean() > out[9, 2].mean()
    # no diffusion term: the surfaces get darker still (only the directly transmitted light)
    single = physical_fog(img, depth, multiple_scattering=False, **kw)
    assert single[9, 2].mean() < out[9, 2].mean()


def test_glow_spreads_lamp_light():
    cam = _camera(48, 36, 40.0)
    img = np.full((36, 48, 3), 0.01, np.float32)
    img[18, 24] = 50.0
    depth = np.full((36, 48), 30.0, np.float32)
    kw = dict(camera=cam, density_per_m=0.03, sun=(30, 0), sun_irradiance=(0, 0, 0), sky_radiance=(0.02, 0.02, 0.02))
    with_glow = physical_fog(img, depth, glow=True, **kw)
    without = physical_fog(img, depth, glow=False, **kw)
    halo = with_glow - without
    assert halo[18, 26].min() > 0 and halo[18, 26].mean() > halo[18, 31].mean() > 0
    lost = 50.0 * 0.9 * (1 - math.exp(-0.03 * 30.0))
    assert halo.sum(axis=(0, 1)).mean() == pytest.approx(lost, rel=0.2)  # energy the fog scattered


def test_auto_lighting_estimates():
    cam = _camera(40, 30, 30.0)
    rng = np.random.default_rng(1)
    depth = np.full((30, 40), np.inf, np.float32)
    depth[15:] = 2.0 * 29.0 / np.maximum(np.arange(15, 30) - 14.5, 0.5)[:, None] / 30.0 * 15  # ground plane-ish
    img = np.full((30, 40, 3), 0.2, np.float32)
    img[:15] = rng.normal((0.4, 0.5, 0.7), 0.01, (15, 40, 3))
    light = estimate_lighting(img, depth, camera=cam, sun=(40.0, 0.0), sun_irradiance=(1, 1, 1))
    np.testing.assert_allclose(light["sky_radiance"], (0.4, 0.5, 0.7), atol=0.01)
    # no sky in view (a wall at 5 m): the brightest surfaces' colour stands for the sky's light
    wall = np.full((30, 40), 5.0, np.float32)
    lit = estimate_lighting(img, wall, camera=cam, sun=(40.0, 0.0), sun_irradiance=(1, 1, 1))
    np.testing.assert_allclose(lit["sky_radiance"], img[:15].reshape(-1, 3)[
        np.argsort(img[:15].reshape(-1, 3) @ (0.2126, 0.7152, 0.0722))[-12:]].mean(0), atol=0.01)
    assert lit["sky_radiance"][2] > lit["sky_radiance"][0]  # the bluish top half, not the grey bottom
    with pytest.raises(StereofxError, match="sky_radiance"):  # no sky and nothing unclipped to read
        estimate_lighting(np.ones_like(img), wall, camera=cam)


def test_user_errors_and_registry():
    img = np.zeros((18, 24, 3), np.float32)
    depth = np.ones((18, 24), np.float32)
    with pytest.raises(StereofxError, match="camera"):
        physical_fog(img, depth, camera=None)
    with pytest.raises(StereofxError, match="albedo"):
        physical_fog(img, depth, camera=_camera(), albedo=1.5, sky_radiance=(0, 0, 0), sun=(30, 0),
                     sun_irradiance=(1, 1, 1))
    with pytest.raises(StereofxError, match="visibility_m"):
        physical_fog(img, depth, camera=_camera(), visibility_m=-3)
    assert set(FOG_MODELS) == {"thesis", "physical"}
    assert fog_model("physical") is physical_fog
    with pytest.raises(StereofxError, match="thesis, physical"):
        fog_model("nope")


def test_upwelling_from_the_fog_below_brightens_the_sky_only():
    cam = _camera()
    img = np.full((18, 24, 3), 0.3, np.float32)
    depth = np.full((18, 24), np.inf, np.float32)
    depth[9:] = 40.0
    kw = dict(camera=cam, density_per_m=0.04, height_falloff_per_m=0.08, layer_top_m=60.0, camera_height_m=1.7,
              sun=(35, 0), sun_irradiance=(3, 3, 3), sky_radiance=(0.5, 0.6, 0.8), ground_albedo=0.1, glow=False)
    ground = physical_fog(img, depth, solver="diffusion", **kw)
    fog_up = physical_fog(img, depth, upwelling="fog", solver="diffusion", **kw)
    assert (fog_up >= ground - 1e-6).all()
    assert fog_up[0].mean() > ground[0].mean() * 1.02  # sky rays climb over fog that reflects light up
    with pytest.raises(StereofxError, match="upwelling"):
        physical_fog(img, depth, upwelling="sky", solver="diffusion", **kw)


def test_transfer_conservative_fog_in_a_uniform_environment_stays_at_its_radiance():
    """ϖ = 1, no ground, no sun, the environment's radiance L from every direction: the fog is in
    radiative equilibrium, every ray sees exactly L (all scattering orders summed by the solver)."""
    cam = _camera()
    img = np.full((18, 24, 3), 0.4, np.float32)
    depth = np.full((18, 24), np.inf, np.float32)
    L = np.array([0.4, 0.5, 0.7])
    img[:] = L
    kw = dict(camera=cam, density_per_m=0.05, albedo=1.0, layer_top_m=20.0, camera_height_m=5.0,
              medium_box_m=((-15, -10, -10), (15, 30, 20)), ground=False, sun=(40, 0), sun_irradiance=(0, 0, 0),
              sky_radiance=L, occlusion=False, glow=False)
    out = physical_fog(img, depth, **kw)
    np.testing.assert_allclose(out, np.broadcast_to(L, out.shape), rtol=0.03)
    single = physical_fog(img, depth, multiple_scattering=False, **kw)
    assert (single.mean(axis=(0, 1)) < 0.97 * L).all()  # single scattering alone loses light


def test_transfer_box_ground_and_occlusion():
    cam = _camera()
    img = np.full((18, 24, 3), 0.2, np.float32)
    depth = np.full((18, 24), 12.0, np.float32)  # a wall across the view
    kw = dict(camera=cam, density_per_m=0.06, albedo=0.85, layer_top_m=25.0, camera_height_m=1.6,
              medium_box_m=((-40, -5, -5), (40, 60, 25)), sun=(50, 0), sun_irradiance=(3, 3, 3),
              sky_radiance=(0.5, 0.6, 0.7), ground_albedo=0.1, glow=False)
    base = physical_fog(img, depth, **kw)
    assert np.isfinite(base).all() and (base >= 0).all()
    # the sun behind the wall: its shadow darkens the fog in front of it
    assert physical_fog(img, depth, occlusion=False, **kw).mean() > base.mean()
    # a dark ground only under the scene: more light from below than an unbounded one
    assert physical_fog(img, depth, ground_extent_m=((-3, -1), (3, 13)), **kw).mean() > base.mean()
    with pytest.raises(StereofxError, match="medium_box_m"):
        physical_fog(img, depth, **dict(kw, medium_box_m=((-1, 2, 0), (1, 5, 3))))
    with pytest.raises(StereofxError, match="solver"):
        physical_fog(img, depth, solver="montecarlo", **kw)


def test_sky_edge_pixels_are_unmixed_and_fogged_part_by_part():
    """A thin pole against the sky: pixels that are 30 % / 60 % pole get 30 % / 60 % of the
    fogged pole and the rest of the fogged sky (the depth map gives them one distance only)."""
    cam = _camera()
    B, F = np.array([0.5, 0.6, 0.8]), np.array([0.05, 0.04, 0.03])
    pure = np.broadcast_to(B, (18, 24, 3)).astype(np.float32).copy()
    depth = np.full((18, 24), np.inf, np.float32)
    pure[:, 11:13] = F
    depth[:, 11:13] = 10.0
    kw = dict(camera=cam, density_per_m=0.03, layer_top_m=60.0, sun=(35, 20), sun_irradiance=(2, 2, 2),
              sky_radiance=B, ground_albedo=0.1, occlusion=False, glow=False)
    ref = physical_fog(pure, depth, sky_edges=False, **kw)
    mixed = pure.copy()
    mixed[:, 10] = 0.3 * F + 0.7 * B  # labelled sky
    mixed[:, 13] = 0.6 * F + 0.4 * B
    depth_m = depth.copy()
    depth_m[:, 13] = 10.0  # labelled pole
    out = physical_fog(mixed, depth_m, **kw)
    rows = np.r_[2:7, 12:17]  # away from the horizon (rows 8–9), where the sky's fog jumps within the window
    np.testing.assert_allclose(out[rows, 10], 0.3 * ref[rows, 11] + 0.7 * ref[rows, 9], rtol=0.02)
    np.testing.assert_allclose(out[rows, 13], 0.6 * ref[rows, 12] + 0.4 * ref[rows, 14], rtol=0.02)
    plain = physical_fog(mixed, depth_m, sky_edges=False, **kw)
    assert np.abs(plain[rows, 10] - out[rows, 10]).max() > 0.01  # without unmixing the pole's share is lost


# ----------------------------------------------------------------------------- point lamps (night fog)
_UP = np.array([0.0, -1.0, 0.0])  # world "up" in camera coordinates at pitch 0 (HeightFog's convention)
_R = np.stack([np.cross([0.0, 0.0, 1.0], _UP), [0.0, 0.0, 1.0], _UP])  # camera → model frame (x right, y fwd, z up)
_DARK = dict(sun=(30, 0), sun_irradiance=(0, 0, 0), sky_radiance=(0, 0, 0), ground_albedo=0.0, glow=False)


@pytest.mark.parametrize("falloff", [0.0, 0.06])
def test_lamp_inscatter_in_front_of_a_black_wall_equals_quadrature(falloff):
    """Black wall, one lamp, no other light, single scattering: L = ∫ ϖσ(t) T(0,t) I T_lamp(t)/(4π d²) dt."""
    cam = _camera()
    depth = np.full((18, 24), 30.0, np.float32)
    img = np.zeros((18, 24, 3), np.float32)
    sigma, alb, hc, top = 0.05, 0.9, 1.6, 25.0
    lamp, I = np.array([1.0, 12.0, 2.5]), np.array([50.0, 30.0, 10.0])
    out = physical_fog(img, depth, camera=cam, density_per_m=sigma, albedo=alb, camera_height_m=hc, layer_top_m=top,
                       height_falloff_per_m=falloff, multiple_scattering=False,
                       lights=[{"position_m": tuple(lamp), "intensity": tuple(I)}], **_DARK)
    dens = lambda h: sigma * (math.exp(-falloff * h) if falloff else 1.0) if h <= top else 0.0  # noqa: E731
    rays, D = cam.rays().astype(np.float64), cam.ray_distance(depth)
    c = np.array([0.0, 0.0, hc])

    def od(a, b):  # optical depth of the segment a → b by quadrature
        L = float(np.linalg.norm(b - a))
        return quad(lambda s: dens(a[2] + (b[2] - a[2]) * s / L), 0.0, L, limit=200)[0] if L > 0 else 0.0

    for (y, x) in [(0, 0), (9, 12), (17, 23), (3, 20), (5, 15)]:
        w = _R @ rays[y, x]
        tc = float((lamp - c) @ w)

        def g(t):
            q = c + w * t
            d = float(np.linalg.norm(q - lamp))
            return alb * dens(q[2]) * math.exp(-od(c, q) - od(q, lamp)) / (4 * math.pi * d * d)

        want = quad(g, 0.0, float(D[y, x]), points=[tc] if 0 < tc < D[y, x] else None, limit=200)[0] * I
        np.testing.assert_allclose(out[y, x], want, rtol=0.01)


def test_lamps_without_fog_return_the_clear_image():
    cam = _camera()
    rng = np.random.default_rng(3)
    img = rng.uniform(0.01, 0.3, (18, 24, 3)).astype(np.float32)
    depth = rng.uniform(4, 40, (18, 24)).astype(np.float32)
    lights = [{"position_m": (1.0, 8.0, 3.0), "intensity": (40, 30, 10)},
              {"position_m": (-2.0, 20.0, 4.5), "intensity": (5, 5, 8), "radius_m": 0.2}]
    out = physical_fog(img, depth, camera=cam, density_per_m=0.0, sun=(30, 0), sun_irradiance=(0, 0, 0),
                       sky_radiance=(0.004, 0.005, 0.01), lights=lights, glow=False)
    np.testing.assert_allclose(out, img, rtol=1e-5, atol=1e-6)


def test_lamp_lit_wall_is_dimmed_by_the_lamp_path_transmittance():
    """A wall lit only by one lamp at distance r from each point: its irradiance ratio is e^{−σr}
    (single scattering), e^{−(1−ϖ)σr} with absorption only, e^{−√(3(1−ϖ))σr} by default (the
    diffusion decay rate), and all agree for ϖ = 0 (no scattering)."""
    cam = _camera()
    img = np.full((18, 24, 3), 0.2, np.float32)
    depth = np.full((18, 24), 15.0, np.float32)
    lamp = np.array([0.5, 9.0, 2.0])
    sigma = 0.04
    kw = dict(camera=cam, density_per_m=sigma, camera_height_m=1.6, occlusion=False,
              lights=[{"position_m": tuple(lamp), "intensity": (30.0, 30.0, 30.0)}], return_info=True, **_DARK)
    pts = cam.rays().astype(np.float64) * cam.ray_distance(depth)[..., None].astype(np.float64)
    r = np.linalg.norm(pts @ _R.T + [0.0, 0.0, 1.6] - lamp, axis=-1)
    inner = (slice(2, 16), slice(2, 22))  # normals from central differences
    _, single = physical_fog(img, depth, albedo=0.9, multiple_scattering=False, **kw)
    np.testing.assert_allclose(single["irradiance_ratio"][inner][..., 0], np.exp(-sigma * r[inner]), rtol=1e-4)
    _, multi = physical_fog(img, depth, albedo=0.9, lamp_multiple="absorption", **kw)
    np.testing.assert_allclose(multi["irradiance_ratio"][inner][..., 0], np.exp(-0.1 * sigma * r[inner]), rtol=1e-4)
    # the surfaces: the diffusion decay rate κσ, κ = √(3(1 − ϖ)), between the two — in the default
    # ("orders") and in "diffusion"
    _, diff = physical_fog(img, depth, albedo=0.9, lamp_multiple="diffusion", **kw)
    _, orders = physical_fog(img, depth, albedo=0.9, **kw)
    for info in (diff, orders):
        np.testing.assert_allclose(info["irradiance_ratio"][inner][..., 0],
                                   np.exp(-math.sqrt(0.3) * sigma * r[inner]), rtol=1e-4)
    # the view rays' fog by the lamp's fluence order by order: more than single scattering everywhere, and
    # near this lamp (τ ≤ 0.4 to every point) more than e^{−κτ}, which undershoots the fluence there
    assert (orders["inscatter"] > single["inscatter"]).all()
    assert (orders["inscatter"] > diff["inscatter"]).all()
    # the transfer solver's higher orders: more light than single scattering, on the wall and in the fog
    solved, solved_info = physical_fog(img, depth, albedo=0.9, lamp_multiple="solver", **kw)
    assert (solved_info["irradiance_ratio"][inner] > single["irradiance_ratio"][inner]).all()
    assert (solved_info["inscatter"] >= single["inscatter"] - 1e-7).all()
    for mode in ("orders", "diffusion", "absorption", "solver"):  # ϖ = 0: nothing scatters, every mode is the single-scattering one
        _, a0s = physical_fog(img, depth, albedo=0.0, multiple_scattering=False, **kw)
        _, a0m = physical_fog(img, depth, albedo=0.0, lamp_multiple=mode, **kw)
        np.testing.assert_allclose(a0m["irradiance_ratio"], a0s["irradiance_ratio"], rtol=1e-6)
        np.testing.assert_allclose(a0m["inscatter"], a0s["inscatter"], rtol=1e-6, atol=1e-9)
    with pytest.raises(StereofxError, match="lamp_multiple"):
        physical_fog(img, depth, lamp_multiple="mc", **kw)
    # a wall between the lamp and the surface: the lamp is hidden, its light does not count
    depth2 = depth.copy()
    depth2[:, :6] = 5.0
    lit = physical_fog(img, depth2, lights=[{"position_m": (-3.0, 10.0, 1.6), "intensity": (30, 30, 30)}],
                       camera=cam, density_per_m=sigma, camera_height_m=1.6, occlusion=False, **_DARK)
    unseen = physical_fog(img, depth2, lights=[{"position_m": (-3.0, 10.0, 1.6), "intensity": (30, 30, 30)}],
                          camera=cam, density_per_m=sigma, camera_height_m=1.6, occlusion=False, lamp_shadows=False,
                          **_DARK)
    assert np.isfinite(lit).all() and (lit >= 0).all() and (unseen >= lit - 1e-6).all()


def test_lamp_pixels_are_emitters_and_lights_errors():
    cam = _camera()
    img = np.full((18, 24, 3), 0.1, np.float32)
    depth = np.full((18, 24), 20.0, np.float32)
    img[9, 12] = 500.0  # the lamp's disc, 2 m in front of the wall
    depth[9, 12] = 18.0
    centre = _R @ (cam.rays().astype(np.float64)[9, 12] * float(cam.ray_distance(depth)[9, 12])) + [0, 0, 1.6]
    _, info = physical_fog(img, depth, camera=cam, density_per_m=0.03, camera_height_m=1.6, return_info=True,
                           occlusion=False, multiple_scattering=False,
                           lights=[{"position_m": tuple(centre), "intensity": (90, 90, 90), "radius_m": 0.5}], **_DARK)
    np.testing.assert_allclose(info["irradiance_ratio"][9, 12], 1.0)  # its own light is not irradiance
    assert info["irradiance_ratio"][2, 2, 0] < 1.0
    # an estimated depth that puts the disc far in front of its lamp: still the lamp (it is above white)
    # (a sky lights every surface here: a surface's fogged ratio is below 1, an emitter's is 1)
    kw = dict(camera=cam, density_per_m=0.03, camera_height_m=1.6, return_info=True, occlusion=False,
              multiple_scattering=False, lights=[{"position_m": tuple(centre), "intensity": (90, 90, 90),
                                                 "radius_m": 0.5}],
              **dict(_DARK, sky_radiance=(0.2, 0.2, 0.2)))
    near = depth.copy()
    near[8:11, 11:14] = 8.0
    _, info_near = physical_fog(img, near, **kw)
    np.testing.assert_allclose(info_near["irradiance_ratio"][9, 12], 1.0)
    dim = img.copy()
    dim[9, 12] = 0.5  # a surface in front of the lamp
    _, info_dim = physical_fog(dim, near, **kw)
    assert info_dim["irradiance_ratio"][9, 12, 0] < 0.99
    # a view ray through the lamp's sphere ends on it: a depth behind the lamp adds no fog beyond it
    behind = depth.copy()
    behind[9, 12] = 40.0
    _, info_behind = physical_fog(img, behind, **dict(kw, sky_radiance=(0, 0, 0)))
    np.testing.assert_allclose(info_behind["inscatter"][9, 12], info["inscatter"][9, 12], rtol=0.05)
    for bad, word in (([{"position_m": (0, 1)}], "lights\\[0\\]"), ("lamp", "lights must be a list"),
                      ([{"position_m": (0, 1, 2), "intensity": (-1, 0, 0)}], "intensity"),
                      ([{"position_m": (0, 1, 2), "intensity": 1.0, "radius_m": -1}], "radius_m")):
        with pytest.raises(StereofxError, match=word):
            physical_fog(img, depth, camera=cam, lights=bad, **_DARK)


def test_lamps_from_image_finds_a_clipped_lamp_where_it_is():
    from reference.fog.physical import lamps_from_image

    cam = _camera(48, 36, 40.0)
    img = np.full((36, 48, 3), 0.05, np.float32)
    depth = np.full((36, 48), 30.0, np.float32)
    yy, xx = np.mgrid[0:36, 0:48]
    disc = (xx - 30) ** 2 + (yy - 10) ** 2 <= 2.0
    img[disc] = 1.0  # clipped
    depth[disc] = 12.0
    found = lamps_from_image(img, depth, camera=cam, camera_height_m=1.6)
    assert len(found) == 1
    lamp = found[0]
    zc = 12.0 + lamp["radius_m"]  # the sphere's centre, one radius behind its visible front
    want = _R @ (cam.rays().astype(np.float64)[10, 30] * zc / cam.rays()[10, 30, 2]) + [0.0, 0.0, 1.6]
    np.testing.assert_allclose(lamp["position_m"], want, atol=0.15)
    assert min(lamp["intensity"]) > 0 and lamp["radius_m"] > 0
    out = physical_fog(img, depth, camera=cam, density_per_m=0.03, lights=found, **_DARK)
    assert np.isfinite(out).all() and out[10, 20].mean() > 0  # its light in the fog around it


def test_realism_passes_the_scenes_true_lamps():
    """The night-street study gives physical_fog the scene's lamps: centre in the model's frame,
    intensity of a uniformly emitting sphere seen from outside, L·π r² (exposed units)."""
    from evaluation.realism.fog import physical_params

    desc = {"rig": {"position": (0.5, 0.0, 1.6)}, "environment": (0.004, 0.005, 0.012), "sun": None,
            "lights": [{"name": "lamp0", "center": (-4.5, 12.0, 4.7), "radius_m": 0.2, "radiance": (3000, 1500, 450)}]}
    params = {"density_per_m": 0.03, "albedo": 0.9, "camera_height_m": 1.6,
              "medium_box_m": [[-30.0, -5.0, -5.0], [30.0, 200.0, 40.0]]}
    pk = physical_params(params, desc, exposure=2.0)
    (lamp,) = pk["lights"]
    np.testing.assert_allclose(lamp["position_m"], (-5.0, 12.0, 4.7))
    np.testing.assert_allclose(lamp["intensity"], 2.0 * np.array([3000, 1500, 450]) * math.pi * 0.04)
    assert physical_params(params, {**desc, "lights": []}, exposure=2.0)["lights"] is None


# ----------------------------------------------------------------------------- prepared scene, coarse view rays (issue 23)
def _motorcycle_with_sky(w=96, h=72):
    """The Motorcycle pair's left view and ground-truth depth (holes filled), the top rows made sky."""
    import cv2

    from reference.data import motorcycle
    from reference.refine import refine

    s = motorcycle()
    depth = s.camera.depth(refine(s.disparity, s.left, method="scanline"))
    sx, sy = w / s.left.shape[1], h / s.left.shape[0]
    img = cv2.resize(s.left, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
    z = cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST).astype(np.float32)
    z[: h // 5] = np.inf
    cam = StereoCamera(focal_px=s.camera.focal_px * sx, baseline_m=s.camera.baseline_m, cx=(s.camera.cx + 0.5) * sx - 0.5,
                       cy=(s.camera.cy + 0.5) * sy - 0.5, width=w, height=h)
    return img, z, cam


def test_prepared_scene_re_renders_as_a_fresh_call():
    from reference.fog.physical import prepare_physical_fog

    img, z, cam = _motorcycle_with_sky()
    prep = prepare_physical_fog(img, z, camera=cam)
    kw = dict(sun=(35, 30), sky_radiance=(0.5, 0.6, 0.8))
    first = prep.render(visibility_m=60.0, **kw)
    again = prep.render(visibility_m=150.0, **kw)  # the shaft cache is reused, the fog is not
    np.testing.assert_allclose(again, physical_fog(img, z, camera=cam, visibility_m=150.0, **kw), rtol=1e-5, atol=1e-6)
    assert np.abs(first - again).mean() > 1e-3
    moved = prep.render(visibility_m=150.0, **dict(kw, sun=(60, -40)))
    np.testing.assert_allclose(moved, physical_fog(img, z, camera=cam, visibility_m=150.0,
                                                   **dict(kw, sun=(60, -40))), rtol=1e-5, atol=1e-6)


def test_coarse_view_rays_match_every_pixel_rays():
    """The quadrature on every 4th pixel, read at each pixel's own distance, against every pixel's
    own quadrature: the same image within 8-bit display noise, depth edges included."""
    from reference.color import linear_to_srgb

    img, z, cam = _motorcycle_with_sky()
    kw = dict(camera=cam, visibility_m=40.0, sun=(35, 30), sky_radiance=(0.5, 0.6, 0.8), glow=False)
    full = linear_to_srgb(np.clip(physical_fog(img, z, ray_stride_px=1, **kw), 0, 1))
    coarse = linear_to_srgb(np.clip(physical_fog(img, z, ray_stride_px=4, **kw), 0, 1))
    psnr = 10 * np.log10(1.0 / np.mean((full - coarse) ** 2))
    assert psnr > 40.0, psnr
    with pytest.raises(StereofxError, match="ray_stride_px"):
        physical_fog(img, z, ray_stride_px=0, **kw)


def test_recipe_with_the_physical_model_renders_physical_fog():
    """A recipe's fog.model = "physical" (the editor's choice) replays through physical_fog with its
    visibility, layer top and sun; the sky colour is the recipe's air where the depth has no sky."""
    from reference.color import luminance
    from reference.recipe import default_recipe, render_fog, validate_recipe
    from reference.stereo import SUBPIXEL_PRECISION_PX

    img, z, cam = _motorcycle_with_sky(48, 36)
    z_nosky = np.where(np.isfinite(z), z, 30.0).astype(np.float32)
    rec = default_recipe()
    rec["fog"].update(model="physical", visibility_m=80.0, layer_top_m=25.0, sun=[40.0, -20.0], exposure="keep")
    rec = validate_recipe(rec)
    got = render_fog(img, z_nosky, rec, camera=cam)
    kw = dict(camera=cam, visibility_m=80.0, layer_top_m=25.0, sun=(40.0, -20.0), sky_radiance=tuple(rec["fog"]["air"]))
    # the recipe's depth is matched from the pair (no disparity file): its normals are uncertain
    want = physical_fog(img, z_nosky, depth_precision_px=SUBPIXEL_PRECISION_PX, **kw)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    # read from a disparity file: taken as exact
    rec["depth"]["disparity"] = "given.pfm"
    np.testing.assert_allclose(render_fog(img, z_nosky, rec, camera=cam), physical_fog(img, z_nosky, **kw),
                               rtol=1e-6, atol=1e-7)
    assert not np.allclose(got, physical_fog(img, z_nosky, **kw), atol=1e-4)
    # the default exposure, "auto": the same image times one number, its median luminance the photo's
    rec["fog"]["exposure"], rec["depth"]["disparity"] = "auto", None
    auto = render_fog(img, z_nosky, rec, camera=cam)
    k = np.median(luminance(auto[::4, ::4])) / np.median(luminance(img[::4, ::4]))  # metered on every 4th pixel
    assert k == pytest.approx(1.0, rel=1e-4)
    s = auto[want > 1e-4] / want[want > 1e-4]
    assert s.std() < 1e-3 * s.mean()
    rec["fog"]["exposure"] = "bright"
    with pytest.raises(StereofxError, match="exposure"):
        validate_recipe(rec)
    with pytest.raises(StereofxError, match="calibrated"):
        render_fog(img, z_nosky, rec, camera=None)
    bad = default_recipe()
    bad["fog"]["sun"] = [40.0]
    with pytest.raises(StereofxError, match="fog.sun"):
        validate_recipe(bad)


def test_colour_sun_and_density_changes_equal_fresh_renders():
    """A prepared scene keeps what a light change does not touch (the layer's grid and view-ray tables,
    each pixel's place on the coarse rays): a colour change reads them, a density or sun change after it
    rebuilds what it must; every frame equals a fresh render of its parameters (float32 rounding),
    lamps, a fog box and the sky's edge included."""
    from reference.fog.physical import prepare_physical_fog

    img, z, cam = _motorcycle_with_sky(72, 54)
    box = ((-8.0, -1.0, -2.0), (8.0, 40.0, 12.0))
    lamp = [{"position_m": (1.0, 6.0, 2.5), "intensity": (0.6, 0.5, 0.4), "radius_m": 0.1}]
    # the box's 3-D grid with few directions and iterations: seconds, not a minute
    for extra in ({}, {"medium_box_m": box, "lights": lamp, "directions": 12, "iterations": 4}):
        prep = prepare_physical_fog(img, z, camera=cam, ray_stride_px=3)
        base = dict(visibility_m=60.0, sun=(35, 30), sky_radiance=(0.5, 0.6, 0.8), sun_irradiance=(2.0, 1.9, 1.6),
                    **extra)
        steps = [base, dict(base, sky_radiance=(0.3, 0.5, 0.9)),  # colour: the tables are read
                 dict(base, sky_radiance=(0.3, 0.5, 0.9), sun_irradiance=(1.0, 1.2, 1.5)),
                 dict(base, sky_radiance=(0.3, 0.5, 0.9), sun=(55, -20)),  # sun after a colour change
                 dict(base, sky_radiance=(0.3, 0.5, 0.9), sun=(55, -20), visibility_m=25.0),  # density
                 dict(base, sky_radiance=(0.7, 0.7, 0.7), sun=(55, -20), visibility_m=25.0),
                 base]  # back where it started
        tables = []
        frames = []
        for kw in steps:
            frames.append(prep.render(**kw))
            tables.append(prep.cache["gather"])
            fresh = physical_fog(img, z, camera=cam, ray_stride_px=3, **kw)
            scale = float(np.abs(fresh).max())
            assert np.abs(frames[-1] - fresh).max() <= 1e-6 * scale, (extra.keys(), kw)
        # the colour and sun changes took the kept tables; the density change made new ones
        assert tables[1] is tables[0] and tables[3] is tables[0] and tables[4][0] != tables[0][0]
        assert np.abs(frames[1] - frames[0]).mean() > 1e-3 and np.abs(frames[4] - frames[3]).mean() > 1e-3
        np.testing.assert_array_equal(frames[-1], frames[0])


def test_a_one_shot_render_keeps_no_per_pixel_tables():
    """physical_fog and the registry's one-shot render do not keep the re-render tables (memory)."""
    from reference.effects import prepare, render
    from reference.fog.physical import prepare_physical_fog
    from reference.params import PhysicalFogParams

    img, z, cam = _motorcycle_with_sky(48, 36)
    p = PhysicalFogParams(visibility_m=60.0, sun=(35.0, 30.0), sky_radiance=(0.5, 0.6, 0.8))
    prepared = prepare("fog", img, z, model="physical", camera=cam, params=p)
    a = prepared.render(p).image
    engine = prepared.engine
    assert "gather" in engine.cache and "layer" in engine.cache
    b = prepared.render(PhysicalFogParams(visibility_m=90.0, sun=(50.0, 10.0), sky_radiance=(0.4, 0.6, 0.9))).image
    assert prepared.engine is engine  # a visibility, sun or colour change keeps the prepared scene
    np.testing.assert_array_equal(render("fog", img, z, model="physical", camera=cam, params=p).image, a)
    assert np.abs(a - b).mean() > 1e-3
    scene = prepare_physical_fog(img, z, camera=cam)
    scene.keep_tables = False
    scene.render(visibility_m=60.0, sun=(35, 30), sky_radiance=(0.5, 0.6, 0.8))
    assert "gather" not in scene.cache and "layer" not in scene.cache


def test_layer_kernels_equal_their_numpy_forms():
    """The coarse rays' window maximum and the view rays' end bounds (numba, one pass) give numpy's
    numbers exactly: two maximum_filter1d passes (reflected border) and the min/max of float32 products."""
    from scipy.ndimage import maximum_filter1d

    from reference.fog import _physical_kernels as Kn

    img, z, cam = _motorcycle_with_sky(75, 52)
    d = np.where(np.isfinite(z), z, 1e6).astype(np.float32)
    for st in (2, 4, 30):
        ys = np.unique(np.append(np.arange(0, d.shape[0], st), d.shape[0] - 1)).astype(np.int64)
        xs = np.unique(np.append(np.arange(0, d.shape[1], st), d.shape[1] - 1)).astype(np.int64)
        want = maximum_filter1d(maximum_filter1d(d, 2 * st + 1, axis=0), 2 * st + 1, axis=1)[np.ix_(ys, xs)]
        np.testing.assert_array_equal(Kn.window_max_at(d, ys, xs, st), want)
    rw = np.ascontiguousarray(cam.rays().reshape(-1, 3), np.float32)
    lo, hi = Kn.ray_bounds(rw, d.ravel())
    assert list(lo) == [float(np.min(rw[:, a] * d.ravel())) for a in range(3)]
    assert list(hi) == [float(np.max(rw[:, a] * d.ravel())) for a in range(3)]


def test_preview_is_near_the_exact_render_and_leaves_it_exact():
    """render(preview=True): the light solved on every k-th pixel and upsampled with depth guidance,
    every pixel's transmittance exact; within 8-bit display noise of the exact render for a first
    frame and colour, sun and density changes (a fog box and a lamp included); the exact renders in
    the same scene stay a fresh render's; ``live_preview`` makes it the default."""
    from reference.color import linear_to_srgb
    from reference.fog.physical import prepare_physical_fog

    img, z, cam = _motorcycle_with_sky(128, 96)
    box = ((-8.0, -1.0, -2.0), (8.0, 40.0, 12.0))
    lamp = [{"position_m": (1.0, 6.0, 2.5), "intensity": (0.6, 0.5, 0.4), "radius_m": 0.1}]
    for extra in ({}, {"medium_box_m": box, "lights": lamp, "directions": 12, "iterations": 4}):
        prep = prepare_physical_fog(img, z, camera=cam)
        base = dict(visibility_m=60.0, sun=(35, 30), sky_radiance=(0.5, 0.6, 0.8), sun_irradiance="auto", **extra)
        for kw in (base, dict(base, sky_radiance=(0.3, 0.5, 0.9)), dict(base, sun=(55, -20)),
                   dict(base, visibility_m=25.0)):
            pv, info = prep.render(**kw, preview=True, return_info=True)
            ex, info_ex = prep.render(**kw, return_info=True)
            assert info["preview_stride_px"] == 2 and pv.shape == ex.shape
            np.testing.assert_array_equal(info["transmittance"], info_ex["transmittance"])
            a, b = (linear_to_srgb(np.clip(v, 0, 1)) for v in (pv, ex))
            psnr = 10 * np.log10(1.0 / np.mean((a - b) ** 2))
            assert 38.0 < psnr < 80.0, (extra.keys(), kw, psnr)  # near, and not the exact image itself
            fresh = physical_fog(img, z, camera=cam, **kw)
            assert np.abs(ex - fresh).max() <= 1e-6 * float(np.abs(fresh).max())
        prep.live_preview = True
        np.testing.assert_array_equal(prep.render(**base), prep.render(**base, preview=True))
        assert not np.array_equal(prep.render(**base), prep.render(**base, preview=False))
