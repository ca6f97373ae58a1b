"""Bokeh (thesis §5.4, SPEC §5): CoC, energy, focus, occlusion, swirl, fast path vs exact rule, highlights."""

import math

import numpy as np
import pytest

from reference import aperture as ap
from reference.bokeh import bokeh, coc_diameter_px, focus_depth, render_bokeh, signed_coc_px
from reference.errors import StereofxError

# A long lens on a tiny frame: CoCs of several pixels at f/1 on 20–60 px test images.
LENS = dict(equivalent_focal_length_mm=200.0, sensor_width_mm=36.0)
F, DF = 1.0, 2.0

# Fast path vs exact rule on random small scenes: measured by benchmarks/bokeh.py
# (see docs/bokeh.md) — mean |Δ| per scene and the 99th percentile of |Δ| per pixel.
TOL_MEAN = {"saturate": 0.01, "thesis": 0.03}
TOL_P99 = {"saturate": 0.08, "thesis": 0.2}


def depth_for(signed, width, f_number=F, focus=DF):
    """Depth (m) whose signed CoC is ``signed`` px (+ in front of focus)."""
    k = -float(signed_coc_px(np.inf, f_number=f_number, focus_depth_m=focus, width_px=width, **LENS))
    return (focus / (1.0 + np.asarray(signed, np.float64) / k)).astype(np.float32)


def random_scene(seed, h=20, w=24, slanted=False):
    rng = np.random.default_rng(seed)
    img = (rng.random((h, w, 3)) ** 2).astype(np.float32)
    s = np.full((h, w), rng.uniform(-6, 6))
    for _ in range(int(rng.integers(1, 4))):
        y0, x0 = int(rng.integers(0, h - 4)), int(rng.integers(0, w - 4))
        y1, x1 = y0 + int(rng.integers(3, h - y0 + 1)), x0 + int(rng.integers(3, w - x0 + 1))
        s[y0:y1, x0:x1] = rng.uniform(-7, 7)
    if slanted:
        s = s + rng.uniform(-0.3, 0.3) * (np.arange(w)[None, :] - w / 2)
    return img, depth_for(s, w)


def run(img, z, **kw):
    opts = dict(f_number=F, focus_depth_m=DF, highlights=False, **LENS)
    opts.update(kw)
    return render_bokeh(img, z, **opts)


# ----------------------------------------------------------------------------- circle of confusion
@pytest.mark.parametrize("f_real,w_ss,F_,Df,D", [(50, 36, 2.0, 2.0, 4.0), (4.2, 6.17, 1.8, 1.2, 0.5),
                                                  (85, 36, 1.4, 3.0, np.inf), (24, 23.5, 8.0, 10.0, 3.0)])
def test_coc_matches_thin_lens(f_real, w_ss, F_, Df, D):
    width = 1200
    got = float(coc_diameter_px(D, f_number=F_, focus_depth_m=Df, width_px=width, focal_length_mm=f_real,
                                sensor_width_mm=w_ss))
    fm, Dfm = f_real / 1000, Df
    # Thin lens: blur on the sensor = f²·|Df − D| / (F·D·(Df − f)) (→ f²/(F(Df − f)) at infinity).
    ratio = 1.0 if np.isinf(D) else abs(Dfm - D) / D
    sensor_m = fm * fm * ratio / (F_ * (Dfm - fm))
    assert got == pytest.approx(sensor_m * 1000 / w_ss * width, rel=1e-5)
    # Equivalent focal length gives the same answer; the thesis' printed form is w_SS times larger.
    eq = float(coc_diameter_px(D, f_number=F_, focus_depth_m=Df, width_px=width,
                               equivalent_focal_length_mm=f_real * 36 / w_ss, sensor_width_mm=w_ss))
    assert eq == pytest.approx(got, rel=1e-5)
    th = float(coc_diameter_px(D, f_number=F_, focus_depth_m=Df, width_px=width, focal_length_mm=f_real,
                               sensor_width_mm=w_ss, thesis_form=True))
    assert th == pytest.approx(got * w_ss, rel=1e-5)


def test_coc_sign_orders_depth_and_is_zero_at_focus():
    s = signed_coc_px(np.array([1.0, 2.0, 4.0, np.inf]), f_number=2, focus_depth_m=2.0, width_px=800,
                      focal_length_mm=50)
    assert s[0] > 0 and s[1] == 0 and s[2] < 0 and s[3] < s[2]
    assert np.isnan(coc_diameter_px(np.nan, f_number=2, focus_depth_m=2.0, width_px=800, focal_length_mm=50))


def test_rendered_disc_has_the_thin_lens_diameter():
    h = w = 61
    img = np.zeros((h, w, 3), np.float32)
    img[30, 30] = 1.0
    z = np.full((h, w), depth_for(-16.0, w), np.float32)
    r = run(img, z, hidden=False)
    phi = float(r.coc_px[30, 30])
    assert phi == pytest.approx(16.0, rel=1e-4)
    lum = r.image[..., 0]
    lit = (lum / lum.max()).sum()  # area of the flat-topped disc
    assert lit == pytest.approx(math.pi * phi ** 2 / 4, rel=0.05)
    assert lum.sum() == pytest.approx(1.0, rel=1e-4)


# ----------------------------------------------------------------------------- basic properties
@pytest.mark.parametrize("exact", [False, True])
def test_in_focus_plane_is_unchanged(exact):
    rng = np.random.default_rng(1)
    img = rng.random((18, 22, 3)).astype(np.float32)
    out = bokeh(img, np.full((18, 22), DF, np.float32), f_number=F, focus_depth_m=DF, highlights=False,
                exact=exact, **LENS)
    assert np.allclose(out, img, atol=1e-6)


@pytest.mark.parametrize("aperture", ["circle", "blades:6", "heart"])
@pytest.mark.parametrize("signed", [-9.0, 7.5])
def test_energy_is_conserved_away_from_borders(aperture, signed):
    rng = np.random.default_rng(2)
    h, w = 64, 72
    img = np.zeros((h, w, 3), np.float32)
    img[20:44, 22:50] = rng.random((24, 28, 3)) * 3.0  # light well inside the frame
    z = np.full((h, w), depth_for(signed, w), np.float32)
    for rule in ("saturate", "thesis"):
        out = run(img, z, aperture=aperture, occlusion=rule).image
        assert out.sum(axis=(0, 1)) == pytest.approx(img.sum(axis=(0, 1)), rel=1e-4)
        assert not np.allclose(out, img, atol=1e-2)  # it did blur


def test_sharp_foreground_gets_no_light_from_behind():
    h, w = 32, 40
    img = np.full((h, w, 3), 4.0, np.float32)  # bright background
    img[10:22, 14:26] = 0.05  # dark object in focus
    s = np.full((h, w), -9.0)
    s[10:22, 14:26] = 0.0
    z = depth_for(s, w)
    for rule in ("saturate", "thesis"):
        for hidden in (False, True):
            for exact in (False, True) if not hidden else (False,):
                out = run(img, z, occlusion=rule, hidden=hidden, exact=exact).image
                assert np.allclose(out[10:22, 14:26], 0.05, atol=1e-6), (rule, hidden, exact)
    # Without the occlusion rule (a plain 2-D scatter) it would leak: check the scene is a real test.
    from scipy.signal import fftconvolve

    k = ap.scale_to_coc(ap.disc(192), 9.0)
    plain = fftconvolve(img[..., 0], k, mode="same")
    assert plain[10:22, 14:26].max() > 0.5


def test_blurred_foreground_leaves_no_dark_or_sharp_halo():
    """Partial occlusion: a near, blurred bar over a sharp background."""
    h, w = 40, 64
    img = np.full((h, w, 3), 1.0, np.float32)
    img[:, :32] = 0.1  # dark foreground on the left half, bright sharp background on the right
    s = np.zeros((h, w))
    s[:, :32] = 12.0
    z = depth_for(s, w)
    row = {}
    for hidden in (False, True):
        row[hidden] = run(img, z, hidden=hidden).image[h // 2, :, 0]
    out = row[True]
    # No dark halo: never darker than the foreground, never brighter than the background.
    assert out.min() >= 0.1 - 1e-4 and out.max() <= 1.0 + 1e-4
    # Monotone transition across the edge (no ring).
    assert np.all(np.diff(out[20:44]) >= -1e-4)
    # The blurred foreground is see-through at its rim: the hidden background shows inside the
    # silhouette (pixels 27–31), which the thesis' rule alone leaves at the foreground colour.
    assert out[29] > 0.2
    assert out[29] > row[False][29] + 0.1
    # ... and the foreground's blur spreads onto the background outside (pixels 32–37).
    assert out[33] < 0.9


def test_focus_choices():
    z = np.full((10, 12), 5.0, np.float32)
    z[3:7, 4:8] = 2.0
    a = np.zeros((10, 12), np.float32)
    a[3:7, 4:8] = 1.0
    assert focus_depth(z, alpha=a) == pytest.approx(2.0)
    assert focus_depth(z, focus_point=(5, 5)) == pytest.approx(2.0)
    assert focus_depth(z, focus_point=(0, 0)) == pytest.approx(5.0)
    assert focus_depth(z, focus_depth_m=3.5) == 3.5
    assert focus_depth(z) == pytest.approx(2.0)  # centre of the frame
    with pytest.raises(StereofxError):
        focus_depth(z, focus_point=(50, 5))
    zi = z.copy()
    zi[:] = np.inf
    with pytest.raises(StereofxError):
        focus_depth(zi, focus_point=(3, 3))
    # With a matte, render_bokeh focuses on the object: it stays sharp.
    rng = np.random.default_rng(3)
    img = rng.random((10, 12, 3)).astype(np.float32)
    r = render_bokeh(img, z, f_number=1.0, alpha=a, highlights=False, **LENS)
    assert r.focus_depth_m == pytest.approx(2.0)
    assert np.allclose(r.image[4:6, 5:7], img[4:6, 5:7], atol=1e-5)


# ----------------------------------------------------------------------------- swirl
def _moments(img):
    lum = img.sum(axis=2).astype(np.float64)
    ys, xs = np.mgrid[0:lum.shape[0], 0:lum.shape[1]]
    m = lum.sum()
    cy, cx = (lum * ys).sum() / m, (lum * xs).sum() / m
    cov = np.array([[(lum * (xs - cx) ** 2).sum(), (lum * (xs - cx) * (ys - cy)).sum()],
                    [(lum * (xs - cx) * (ys - cy)).sum(), (lum * (ys - cy) ** 2).sum()]]) / m
    return cx, cy, cov


@pytest.mark.parametrize("exact", [False, True])
def test_swirly_kernel_near_a_corner_is_elongated_tangentially(exact):
    h, w = 27, 39
    z = np.full((h, w), depth_for(-10.0, w), np.float32)
    img = np.zeros((h, w, 3), np.float32)
    py, px = 5, 33  # near the top-right corner
    img[py, px] = 1.0
    out = run(img, z, swirl=0.9, secondary_scale=1.0, exact=exact, hidden=False).image
    cx, cy, cov = _moments(out)
    radial = np.array([px - (w - 1) / 2, py - (h - 1) / 2])
    radial /= np.linalg.norm(radial)
    tangential = np.array([-radial[1], radial[0]])
    var_r = radial @ cov @ radial
    var_t = tangential @ cov @ tangential
    assert var_t > 1.5 * var_r
    # At the centre of the frame the same lens gives a round disc.
    img2 = np.zeros_like(img)
    img2[13, 19] = 1.0
    _, _, cov2 = _moments(run(img2, z, swirl=0.9, secondary_scale=1.0, exact=exact, hidden=False).image)
    ev = np.linalg.eigvalsh(cov2)
    assert ev[1] < 1.1 * ev[0]


# ----------------------------------------------------------------------------- fast path vs exact rule
@pytest.mark.parametrize("rule", ["saturate", "thesis"])
@pytest.mark.parametrize("hidden", [False, True])
def test_fast_path_within_tolerance_of_exact_rule(rule, hidden):
    worst_mean, worst_p99 = 0.0, 0.0
    for seed in range(4):
        img, z = random_scene(seed, slanted=seed % 2 == 1)
        a = run(img, z, occlusion=rule, hidden=hidden).image
        b = run(img, z, occlusion=rule, hidden=hidden, exact=True).image
        d = np.abs(a - b)
        worst_mean = max(worst_mean, float(d.mean()))
        worst_p99 = max(worst_p99, float(np.percentile(d, 99)))
    assert worst_mean < TOL_MEAN[rule]
    assert worst_p99 < TOL_P99[rule]


def test_fast_path_on_textured_aperture_matches_exact():
    img, z = random_scene(11)
    a = run(img, z, aperture="star").image
    b = run(img, z, aperture="star", exact=True).image
    assert np.abs(a - b).mean() < TOL_MEAN["saturate"]


# ----------------------------------------------------------------------------- highlights
@pytest.mark.parametrize("spec", ["blades:5", "heart"])
def test_clipped_lamp_becomes_bright_coloured_disc_of_aperture_shape(spec):
    h, w = 64, 160  # the shape filter keeps highlights with radius < 0.03·width (5.27)
    cy, cx = 32, 80
    img = np.full((h, w, 3), 0.02, np.float32)
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(yy - cy, xx - cx)
    img[r < 5.5] = (1.0, 0.45, 0.1)  # an orange lamp ...
    img[r < 3.5] = 1.0  # ... whose core is clipped to white
    s = np.full((h, w), -26.0)  # far behind the focus plane
    z = depth_for(s, w)
    disp = np.full((h, w), 30.0, np.float32)
    res = run(img, z, aperture=spec, highlights=True, disparity=disp, seed=4, hidden=False)
    assert len(res.highlights) == 1
    out = res.image
    flat = run(img, z, aperture=spec, highlights=False, hidden=False).image
    # Bright: far above what the clipped pixels alone give, and above 1 (HDR).
    assert out[cy, cx].max() > 3.0 * flat[cy, cx].max() and out[cy, cx].max() > 1.0
    # Coloured: the disc takes the lamp's hue (R > G > B), not clipped white.
    c = out[cy - 4:cy + 5, cx - 4:cx + 5].mean(axis=(0, 1))
    assert c[0] > 1.5 * c[1] > 1.5 * 1.5 * c[2]
    # Shaped: the bright disc matches the aperture's kernel.
    lum = out.sum(axis=2)
    mask = lum > 0.5 * lum.max()
    k = ap.scale_to_coc(ap.get_aperture(spec, 192), 26.0)
    kk = np.zeros((h, w), bool)
    half = k.shape[0] // 2
    kk[cy - half:cy + half + 1, cx - half:cx + half + 1] = k > 0.5 * k.max()
    iou = (mask & kk).sum() / (mask | kk).sum()
    assert iou > 0.75
    # Same seed → identical output.
    again = run(img, z, aperture=spec, highlights=True, disparity=disp, seed=4, hidden=False).image
    assert np.array_equal(again, out)


# ----------------------------------------------------------------------------- switches and errors
def test_gamma_space_switch_blurs_encoded_values():
    img = np.zeros((30, 40, 3), np.float32)
    img[:, 20:] = 1.0
    z = np.full((30, 40), depth_for(-8.0, 40), np.float32)
    lin = run(img, z).image[15, 19:21, 0].mean()  # the edge lies between columns 19 and 20
    gam = run(img, z, gamma_space=True).image[15, 19:21, 0].mean()
    assert lin == pytest.approx(0.5, abs=0.02)
    assert gam < lin - 0.1  # averaging encoded values darkens an edge (the thesis' flaw)


def test_nan_depth_takes_nearest_and_bad_input_raises():
    img = np.full((12, 14, 3), 0.3, np.float32)
    z = np.full((12, 14), 3.0, np.float32)
    z[5, 5] = np.nan
    out = run(img, z)
    assert np.isfinite(out.image).all()
    with pytest.raises(StereofxError, match="depth is"):
        run(img, z[:10])
    with pytest.raises(StereofxError, match="f_number"):
        run(img, z, f_number=0)
    with pytest.raises(StereofxError, match="occlusion"):
        run(img, z, occlusion="none")
    with pytest.raises(StereofxError, match="aperture"):
        run(img, z, aperture="square")
    with pytest.raises(StereofxError, match="swirl"):
        run(img, z, swirl=-1)
    with pytest.raises(StereofxError, match="focus_depth_m"):
        run(img, z, focus_depth_m=0.0001)


def test_depth_free_baseline_blurs_all_but_the_object():
    from reference.baselines.bokeh import BASELINES, baseline

    rng = np.random.default_rng(5)
    img = rng.random((30, 40, 3)).astype(np.float32)
    a = np.zeros((30, 40), np.float32)
    a[10:20, 10:20] = 1.0
    out = baseline(img, method="depth-free", alpha=a, coc_px=6.0)
    assert np.allclose(out[10:20, 10:20], img[10:20, 10:20])
    assert out[:, 25:].std() < 0.5 * img[:, 25:].std()
    assert "depth-free" in BASELINES
    with pytest.raises(StereofxError, match="valid"):
        baseline(img, method="photoshop", alpha=a, coc_px=6.0)


def test_motorcycle_focus_on_object_keeps_it_sharp(motorcycle_half):
    s = motorcycle_half
    d = s.disparity.copy()
    z = s.camera.depth(d)
    r = render_bokeh(s.left, z, f_number=1.0, focus_point=(185, 125), camera=s.camera, disparity=d,
                     equivalent_focal_length_mm=100.0, seed=0)
    assert r.image.shape == s.left.shape and np.isfinite(r.image).all()
    assert r.coc_px.max() > 5
    zf = r.focus_depth_m
    sharp = np.isfinite(z) & (np.abs(z - zf) < 0.01 * zf)
    assert np.abs(r.image[sharp] - s.left[sharp]).mean() < 0.05


def test_cat_eye_dict_maps_to_swirl():
    from reference.camera import StereoCamera

    h, w = 27, 39
    cam = StereoCamera(focal_px=50.0, baseline_m=0.1, cx=19.0, cy=13.0, width=w, height=h)
    img = np.zeros((h, w, 3), np.float32)
    img[5, 33] = 1.0
    z = np.full((h, w), depth_for(-10.0, w), np.float32)
    ce = {"offset_per_tan_theta": 1.2, "secondary_scale": 1.0}
    a = run(img, z, camera=cam, cat_eye=ce, hidden=False).image
    swirl = 1.2 * math.hypot((w - 1) / 2, (h - 1) / 2) / cam.focal_px
    b = run(img, z, camera=cam, swirl=swirl, secondary_scale=1.0, hidden=False).image
    # same cat's-eye kernel; the physical stop also dims the source by the open share of its pupil
    from reference.bokeh.kernels import disc_overlap

    off = swirl * math.hypot(33 - (w - 1) / 2, 5 - (h - 1) / 2) / math.hypot((w - 1) / 2, (h - 1) / 2)
    v = float(disc_overlap(off, 1.0))
    assert 0.2 < v < 0.95
    assert np.allclose(a, b * v, rtol=1e-4, atol=1e-6)
    c = run(img, z, camera=cam, cat_eye=dict(ce, vignetting=False), hidden=False).image
    assert np.array_equal(c, b)
    with pytest.raises(StereofxError, match="not both"):
        run(img, z, camera=cam, cat_eye=ce, swirl=0.3)
    with pytest.raises(StereofxError, match="offset_per_tan_theta"):
        run(img, z, cat_eye={"secondary_scale": 1.0})


def test_disc_overlap_closed_form():
    from reference.bokeh.kernels import disc_overlap

    assert float(disc_overlap(0.0, 1.25)) == 1.0 and float(disc_overlap(0.1, 1.25)) == 1.0  # stop still covers
    assert float(disc_overlap(1.2, 1.0)) == 0.0
    # equal discs half a diameter apart: 2·acos(1/2)/π − sin(2·acos(1/2))/π of the disc
    t = 2 * math.acos(0.5)
    assert abs(float(disc_overlap(0.5, 1.0)) - (t - math.sin(t)) / math.pi) < 1e-9
    # Monte Carlo check of a general case
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.5, 0.5, (400000, 2))
    p = p[(p ** 2).sum(1) <= 0.25]
    inside = ((p[:, 0] - 0.4) ** 2 + p[:, 1] ** 2) <= (0.5 * 1.25) ** 2
    assert abs(float(disc_overlap(0.4, 1.25)) - inside.mean()) < 0.005
