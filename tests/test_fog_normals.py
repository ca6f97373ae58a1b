"""The physical fog's normals from an estimated depth, as a distribution (issue 23, eighth pass):
reference/fog/physical/normals.py, PhysicalFogParams.depth_precision_px and who sets it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from reference import io
from reference.errors import StereofxError
from reference.fog.physical.medium import at_ground_height
from reference.fog.physical.normals import PRIOR_KAPPA, expected_clamped_cosine, mean_resultant_length, normal_posterior
from reference.params import PhysicalFogParams
from reference.stereo import SUBPIXEL_PRECISION_PX


def _vmf_samples(mean, kappa, n, rng):
    """Wood (1994)'s sampler of the von Mises–Fisher distribution on S², around ``mean``."""
    u = rng.random(n)
    w = 1.0 + np.log(u + (1.0 - u) * np.exp(-2.0 * kappa)) / kappa  # the cosine to the mean, exact for S²
    phi = rng.random(n) * 2 * math.pi
    s = np.sqrt(np.maximum(1.0 - w * w, 0.0))
    local = np.stack([s * np.cos(phi), s * np.sin(phi), w], -1)
    m = np.asarray(mean, np.float64) / np.linalg.norm(mean)
    a = np.array([1.0, 0.0, 0.0]) if abs(m[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(m, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(m, e1)
    return local[:, :1] * e1 + local[:, 1:2] * e2 + local[:, 2:] * m


@pytest.mark.parametrize("kappa", [0.5, 2.9, 12.0])
def test_the_expected_clamped_cosine_matches_sampled_normals(kappa):
    """E[max(n·s, 0)] for n ~ vMF(m, κ), against 200 000 sampled normals, for sun directions from
    facing to behind; and the mean resultant length is the samples' mean cosine."""
    rng = np.random.default_rng(3)
    m = np.array([0.0, -1.0, 0.2])
    m /= np.linalg.norm(m)
    n = _vmf_samples(m, kappa, 200_000, rng)
    g1 = float(mean_resultant_length(kappa))
    assert g1 == pytest.approx(float(np.mean(n @ m)), abs=0.01)
    for angle in (0, 45, 80, 110, 150):
        t = math.radians(angle)
        # a sun direction at `angle` degrees from m, in the plane of m and x
        s = math.cos(t) * m + math.sin(t) * np.array([1.0, 0.0, 0.0])
        want = float(np.mean(np.maximum(n @ s, 0.0)))
        got = float(expected_clamped_cosine(math.cos(t), g1))
        assert got == pytest.approx(want, abs=0.03), (kappa, angle, got, want)
    # a sharp lobe is the clamped cosine itself
    c = np.linspace(-1, 1, 9)
    np.testing.assert_array_equal(expected_clamped_cosine(c, np.ones_like(c)), np.maximum(c, 0.0))


def _plane_scene(z_m):
    """A wall at z_m in front of a 20×16 camera, and the ground's height test's inputs."""
    h, w = 16, 20
    rays = np.zeros((h * w, 3), np.float32)
    yy, xx = np.mgrid[0:h, 0:w]
    d = np.stack([(xx - w / 2) / 30.0, np.ones((h, w)), -(yy - h / 2) / 30.0], -1).reshape(-1, 3)  # world x, y fwd, z up
    rays[:] = d / np.linalg.norm(d, axis=1, keepdims=True)
    z = np.full((h, w), z_m, np.float32)
    dist = (z.ravel() / rays[:, 1]).reshape(h, w).astype(np.float32)
    sky = np.zeros((h, w), bool)
    tilted = np.tile(np.array([0.6, -0.8, 0.0], np.float32), (h * w, 1))  # the depth's (noisy) normal
    return rays, dist, sky, z, tilted


def test_a_resolved_normal_is_kept_and_an_unresolved_one_falls_to_the_prior():
    rays, dist, sky, z, tilted = _plane_scene(1.0)
    ground = np.zeros(z.size, bool)
    # a precise depth close by: the depth's normal, a sharp lobe
    m, g1 = normal_posterior(tilted, rays, dist, sky, z, baseline_m=0.5, precision_px=1e-4, radius_px=2,
                             ground=ground)
    np.testing.assert_allclose(m, tilted, atol=1e-4)
    assert g1.min() > 0.999
    # a phone's baseline at 10 m: the prior (facing the viewer), with its spread
    rays, dist, sky, z, tilted = _plane_scene(10.0)
    m, g1 = normal_posterior(tilted, rays, dist, sky, z, baseline_m=0.065, precision_px=SUBPIXEL_PRECISION_PX,
                             radius_px=2, ground=ground)
    assert float(np.min(np.sum(m * -rays, axis=1))) > 0.99
    np.testing.assert_allclose(g1, float(mean_resultant_length(PRIOR_KAPPA)), atol=0.01)
    # at the ground's height the prior faces up
    up = np.ones(z.size, bool)
    m, _ = normal_posterior(tilted, rays, dist, sky, z, baseline_m=0.065, precision_px=SUBPIXEL_PRECISION_PX,
                            radius_px=2, ground=up)
    assert float(np.min(m[:, 2])) > 0.99
    # the prior's κ₀: the mean resultant length of p(n) ∝ max(n·v, 0) is 2/3
    assert float(mean_resultant_length(PRIOR_KAPPA)) == pytest.approx(2 / 3, abs=0.01)


def test_at_ground_height():
    rays = np.array([[0, 1, 0], [0, 0.8, -0.6], [0, 0.8, 0.6]], np.float64)
    dist = np.array([[5.0, 2.5, 2.5]])
    got = at_ground_height(rays, dist, np.zeros((1, 3), bool), 1.5)
    np.testing.assert_array_equal(got, [False, True, False])  # 1.5 m up, 0 m (the ground), 3 m up


@pytest.mark.parametrize("bad", [0, -0.1, float("nan"), float("inf"), "0.2", True])
def test_depth_precision_must_be_a_positive_number(bad):
    with pytest.raises(StereofxError, match="depth_precision_px"):
        PhysicalFogParams(depth_precision_px=bad)


def test_exact_depth_is_unchanged_and_a_matched_one_is_marked(motorcycle_half, tmp_path):
    """`stereofx fog --model physical` on a pair it matches renders with the matcher's precision (the
    same image as the registry with depth_precision_px = SUBPIXEL_PRECISION_PX on the depth it computes);
    with the precision unset the image differs, and a given disparity file is taken as exact."""
    from reference.effects import render
    from reference.fog.physical import KOSCHMIEDER
    from reference.pipeline import fog_refine_options, load_pair
    from reference.refine import refine
    from stereofx.cli import main

    s = motorcycle_half
    left, right = tmp_path / "im0.png", tmp_path / "im1.png"
    io.write_image(left, s.left)
    io.write_image(right, s.right)
    io.write_calib(tmp_path / "calib.txt", io.calib_from_camera(s.camera, ndisp=32))
    opts = ["--model", "physical", "--visibility-m", "30", "--sun", "40,30", "--sun-irradiance", "3,3,3",
            "--sky-radiance", "0.5,0.6,0.8", "--exposure", "keep", "--quiet"]
    assert main(["fog", str(left), str(right), "-o", str(tmp_path / "cli.exr"), *opts]) == 0
    cli = io.read_image(tmp_path / "cli.exr")

    pair = load_pair(str(left), str(right), refine="none")
    cam = pair.result.camera
    d = refine(pair.result.raw, pair.left, method="fog-transmittance", right=pair.right,
               **fog_refine_options(cam, KOSCHMIEDER / 30.0))
    depth = cam.depth(d)
    kw = dict(visibility_m=30.0, sun=(40.0, 30.0), sun_irradiance=(3.0, 3.0, 3.0), sky_radiance=(0.5, 0.6, 0.8))
    marked = render("fog", pair.left, depth, model="physical", camera=cam,
                    params=PhysicalFogParams(depth_precision_px=SUBPIXEL_PRECISION_PX, **kw)).image
    exact = render("fog", pair.left, depth, model="physical", camera=cam, params=PhysicalFogParams(**kw)).image
    np.testing.assert_allclose(cli, marked, atol=2e-3)
    assert float(np.mean(np.abs(cli - exact))) > 10 * float(np.mean(np.abs(cli - marked)))

    # a disparity file: the command does not know its precision and keeps its normals
    io.write_disparity(tmp_path / "d.pfm", d.astype(np.float32))
    assert main(["fog", str(left), str(right), "-o", str(tmp_path / "given.exr"), "--disparity",
                 str(tmp_path / "d.pfm"), "--refine", "none", *opts]) == 0
    given = io.read_image(tmp_path / "given.exr")
    np.testing.assert_allclose(given, exact, atol=2e-3)
    # ... unless told its precision
    assert main(["fog", str(left), str(right), "-o", str(tmp_path / "told.exr"), "--disparity",
                 str(tmp_path / "d.pfm"), "--refine", "none", "--depth-precision", str(SUBPIXEL_PRECISION_PX),
                 *opts]) == 0
    np.testing.assert_allclose(io.read_image(tmp_path / "told.exr"), marked, atol=2e-3)


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_a_bad_depth_precision_is_one_line_and_exit_2(fog_pair, tmp_path, capsys, value):
    from stereofx.cli import main

    left, right = fog_pair
    out = tmp_path / "o.png"
    assert main(["fog", str(left), str(right), "-o", str(out), "--model", "physical", "--depth-precision", value,
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--depth-precision" in err[0], err
    assert not out.exists()


@pytest.fixture
def fog_pair(tmp_path, motorcycle_half):
    s = motorcycle_half
    left, right = tmp_path / "im0.png", tmp_path / "im1.png"
    io.write_image(left, s.left[:40, :60])
    io.write_image(right, s.right[:40, :60])
    io.write_calib(tmp_path / "calib.txt", io.calib_from_camera(s.camera, ndisp=32))
    return left, right


def test_the_help_names_the_matchers_precision(capsys):
    """`stereofx fog --help` states the default --depth-precision: the constant it uses."""
    from stereofx.cli import main

    with pytest.raises(SystemExit):
        main(["fog", "--help"])
    said = " ".join(capsys.readouterr().out.split())
    assert f"the matcher's, {SUBPIXEL_PRECISION_PX:g}, when the pair is matched here" in said
    assert "--exposure" in said
