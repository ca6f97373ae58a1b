"""synth with the real renderer (Mitsuba 3, LLVM variant on CPU) at tiny sizes."""

from __future__ import annotations

import filecmp
import math
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def planes_desc():
    from synth.scenes import build_scene

    return build_scene("planes", seed=3, width=64, height=48)


@pytest.fixture(scope="module")
def planes_ms(planes_desc):
    from synth.render import load_scene

    return load_scene(planes_desc)


@pytest.fixture(scope="module")
def family_folders(tmp_path_factory):
    """One tiny scene per family with all its default references."""
    from synth.dataset import generate_scene

    root = tmp_path_factory.mktemp("families")
    out = {}
    for i, fam in enumerate(["planes", "landscape", "portrait", "night_street"]):
        folder = root / fam
        refs = None
        if fam == "night_street":  # the default stars at a finer pitch: a cheaper PSF at this tiny size
            from synth.scenes import build_scene

            refs = build_scene(fam, seed=11 + i, width=48, height=36)["references"]
            refs = [dict(r, params=dict(r["params"], pixel_pitch_um=20.0)) if r["effect"] == "star" else r
                    for r in refs]
        generate_scene(folder, family=fam, seed=11 + i, width=48, height=36, spp=4, ss=2, references=refs)
        out[fam] = folder
    return out


def test_variant_is_chosen_and_reported():
    import os

    from synth.variants import PREFERENCE, choose_variant, find_libllvm

    v = choose_variant()
    assert v in PREFERENCE
    assert v in ("cuda_ad_rgb", "llvm_ad_rgb")  # a JIT variant: libLLVM ≥ 16 is installed by the set-up
    lib = os.environ["DRJIT_LIBLLVM_PATH"]
    assert Path(lib).exists() and find_libllvm() is not None


def test_planes_disparity_is_f_b_over_z(planes_desc, planes_ms):
    from synth.ground_truth import view_geometry

    g = view_geometry(planes_ms, 0)
    rig = planes_ms.rig
    depths = np.array(planes_desc["plane_depths_m"])
    expected = rig.focal_px * rig.baseline_m / depths
    d = g["disparity"]
    assert np.isfinite(d).all()
    err = np.min(np.abs(d[..., None] - expected[None, None, :]), axis=-1)
    assert err.max() < 1e-3
    # every plane is seen, and nearer planes have larger disparity
    which = np.argmin(np.abs(d[..., None] - expected[None, None, :]), axis=-1)
    assert set(np.unique(which)) == set(range(len(depths)))
    gz = g["z"][which == 0]
    assert np.allclose(gz, depths[0], rtol=1e-5)
    # the right view: its disparity maps back onto the left one (x_left = x_right + d1)
    g1 = view_geometry(planes_ms, 1)
    err1 = np.min(np.abs(g1["disparity"][..., None] - expected[None, None, :]), axis=-1)
    assert err1.max() < 1e-3


def test_warp_right_to_left_matches_except_occlusions(planes_ms):
    import cv2

    from synth.ground_truth import occlusion_mask, view_geometry
    from synth.render import render_view

    g = view_geometry(planes_ms, 0)
    occ = occlusion_mask(planes_ms, g)
    assert (occ == 128).sum() > 20 and (occ == 255).sum() > 1000
    left = render_view(planes_ms, 0, spp=32, seed=1)
    right = render_view(planes_ms, 1, spp=32, seed=2)
    h, w = g["z"].shape
    xx, yy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    warped = cv2.remap(right, xx - g["disparity"], yy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    err = np.abs(warped - left).mean(axis=-1)
    nocc = (occ == 255)
    nocc[:, :2] = nocc[:, -2:] = False
    e_nocc, e_occ = float(np.median(err[nocc])), float(np.median(err[occ == 128]))
    assert e_nocc < 0.25 * e_occ
    # the wrong sign (x_right = x_left + d) does not match
    wrong = cv2.remap(right, xx + g["disparity"], yy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    assert float(np.median(np.abs(wrong - left).mean(axis=-1)[nocc])) > 3 * e_nocc


def test_own_camera_rays_match_plain_mitsuba_render(planes_ms):
    from synth.render import render_plain, render_view

    ours = render_view(planes_ms, 0, spp=64, seed=0)
    plain = render_plain(planes_ms, spp=64, seed=0)
    assert ours.shape == plain.shape
    assert abs(float(ours.mean() - plain.mean())) < 0.01 * float(plain.mean())
    blur = lambda a: a.reshape(12, 4, 16, 4, 3).mean(axis=(1, 3))  # noqa: E731 - compare 4×4 block means
    assert np.abs(blur(ours) - blur(plain)).mean() < 0.02


def _second_moment_diameter(img, cx, cy):
    lum = img.mean(axis=-1).astype(np.float64)
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    r2 = (xx - cx) ** 2 + (yy - cy) ** 2
    return math.sqrt(8.0 * float((lum * r2).sum() / lum.sum())), float(lum.sum())


def test_circle_of_confusion_of_small_light_matches_formula():
    from synth.references import bokeh_render
    from synth.render import load_scene
    from synth.scenes import build_scene

    z_light, focus, N, f_mm = 1.2, 4.0, 2.0, 100.0
    desc = build_scene("planes", seed=0, width=64, height=48, focal_length_mm=f_mm, background_only=True,
                       lights=[(0.0, z_light, 1.5, 0.01, (1.0, 1.0, 1.0))])
    ms = load_scene(desc)
    rig = ms.rig
    (cx, cy), _ = rig.project(np.array([0.0, z_light, 1.5]))
    params = {"f_number": N, "focus_depth_m": focus, "focal_length_mm": f_mm, "aperture": "circle"}
    img = bokeh_render(ms, params, spp=1024, seed=0)
    f = f_mm / 1000.0
    expected = rig.focal_px * f * abs(focus - z_light) / (N * z_light * (focus - f))  # SPEC (5.20)
    # second moment of a uniform disc: <r²> = φ²/8; remove the pixel box (1/6 px²) and the lamp's own disc
    lamp_r = rig.focal_px * 0.01 / z_light
    lum = img.mean(axis=-1).astype(np.float64)
    yy, xx = np.mgrid[0:48, 0:64]
    m2 = float((lum * ((xx - cx) ** 2 + (yy - cy) ** 2)).sum() / lum.sum()) - 1.0 / 6.0 - lamp_r**2 / 2
    measured = math.sqrt(8.0 * m2)
    assert 5.0 < expected < 20.0
    assert measured == pytest.approx(expected, rel=0.03)
    # a 6-blade aperture of the same light-carrying area passes the same energy
    hexa = bokeh_render(ms, dict(params, aperture="blades:6"), spp=1024, seed=0)
    assert float(hexa.sum()) == pytest.approx(float(img.sum()), rel=0.03)
    # in focus, the light stays a point
    sharp = bokeh_render(ms, dict(params, focus_depth_m=z_light), spp=64, seed=0)
    assert _second_moment_diameter(sharp, cx, cy)[0] < 2 * lamp_r + 1.0


@pytest.mark.parametrize("falloff", [0.0, 0.15])
def test_rendered_transmittance_matches_exp_minus_optical_depth(falloff):
    from synth.ground_truth import view_geometry
    from synth.references import fog_render, optical_depth
    from synth.render import load_scene, render_view
    from synth.scenes import build_scene

    desc = build_scene("planes", seed=5, width=48, height=36, emissive=True)
    clear_ms = load_scene(desc)
    clear = render_view(clear_ms, 0, spp=16, seed=0)
    fog = dict(desc["fog"], density_per_m=0.12, albedo=0.0, height_falloff_per_m=falloff, fog_base_height_m=1.0)
    fogged = fog_render(desc, fog, spp=256, seed=3)
    g = view_geometry(clear_ms, 0)
    t = np.linalg.norm(g["p"] - clear_ms.rig.centre(0), axis=-1)
    tau = np.exp(-optical_depth(fog, clear_ms.rig.centre(0), g["directions"].reshape(-1, 3), t.ravel())).reshape(t.shape)
    if falloff == 0:
        assert np.allclose(tau, np.exp(-0.12 * t))
    ok = clear.mean(axis=-1) > 0.05
    ratio = fogged.mean(axis=-1)[ok].sum() / (tau * clear.mean(axis=-1))[ok].sum()
    assert ratio == pytest.approx(1.0, abs=0.02)
    # per depth layer too (different distances, different τ)
    which = np.round(g["z"], 3)
    for z in np.unique(which):
        m = ok & (which == z)
        if m.sum() > 100:
            r = fogged.mean(axis=-1)[m].sum() / (tau * clear.mean(axis=-1))[m].sum()
            assert r == pytest.approx(1.0, abs=0.04)


def _angular_peaks(img, cx, cy, radii):
    from scipy.ndimage import map_coordinates

    th = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    lum = img.mean(axis=-1)
    prof = np.zeros_like(th)
    for r in radii:
        prof += map_coordinates(lum, [cy + r * np.sin(th), cx + r * np.cos(th)], order=1)
    prof = np.convolve(np.r_[prof[-3:], prof, prof[:3]], np.ones(7) / 7, mode="valid")
    thr = np.median(prof) + 0.5 * (prof.max() - np.median(prof))
    above = prof > thr
    return int(np.sum(above & ~np.roll(above, 1)))


def test_star_references_have_the_right_spike_count(tmp_path):
    from reference.io import read_exr, read_json
    from synth.dataset import generate_scene

    refs = [{"id": "star_0", "effect": "star", "params": {"blades": 6, "f_number": 16.0, "pixel_pitch_um": 6.0,
                                                          "psf_size": 61}},
            {"id": "star_1", "effect": "star", "params": {"blades": 5, "f_number": 16.0, "pixel_pitch_um": 6.0,
                                                          "psf_size": 61, "rotation_deg": 10.0}}]
    folder = tmp_path / "lamp"
    generate_scene(folder, family="planes", seed=2, width=80, height=64, spp=4, references=refs,
                   scene_options={"background_only": True, "lights": [(0.0, 5.0, 1.5, 0.01, (4e3, 4e3, 4e3))]})
    light = read_json(folder / "lights.json")[0]
    assert light["visible"] and light["color_name"] == "white"
    cx, cy = light["centroid_px"]
    assert read_json(folder / "meta.json")["references"][0]["params"]["blades"] == 6
    for rid, spikes in (("star_0", 6), ("star_1", 10)):
        img = read_exr(folder / "gt" / f"{rid}.exr")
        assert _angular_peaks(img, cx, cy, radii=(10, 13, 16, 19)) == spikes


def test_same_seed_gives_identical_files(tmp_path):
    from synth.dataset import generate_scene

    kw = dict(family="planes", seed=4, width=40, height=30, spp=2, ss=2,
              references=[{"id": "bokeh_0", "effect": "bokeh", "params": {"f_number": 2.0}},
                          {"id": "fog_0", "effect": "fog", "params": {}}])
    generate_scene(tmp_path / "a", **kw)
    generate_scene(tmp_path / "b", **kw)
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len(files) > 15
    for rel in files:
        if rel.name == "timings.json":
            continue
        assert filecmp.cmp(tmp_path / "a" / rel, tmp_path / "b" / rel, shallow=False), rel
    generate_scene(tmp_path / "c", **dict(kw, seed=5))
    assert not filecmp.cmp(tmp_path / "a" / "im0.png", tmp_path / "c" / "im0.png", shallow=False)


def test_every_family_folder_reads_back_through_reference_io(family_folders):
    from reference.io import read_scene

    for fam, folder in family_folders.items():
        s = read_scene(folder)
        h, w = s.left.shape[:2]
        assert (w, h) == (48, 36)
        for name in ("disparity", "mask_nocc", "disparity_right", "depth", "hdr_left", "hdr_right"):
            assert getattr(s, name) is not None, (fam, name)
        assert s.alpha is not None and s.alpha.dtype == np.uint16, fam
        assert s.scribbles is not None and set(np.unique(s.scribbles)) <= {0, 128, 255}
        assert set(np.unique(s.mask_nocc)) <= {128, 255}
        assert np.isfinite(s.disparity).all()
        z = s.depth
        finite = np.isfinite(z)
        # depth and disparity agree through the camera
        assert np.allclose(s.camera.disparity(z[finite]), s.disparity[finite], rtol=1e-4, atol=1e-4)
        assert np.all(s.disparity[~finite] == 0)
        m = s.meta
        assert m["family"] == fam and m["generator"].startswith("stereofx-synth")
        assert {"sensor_width_mm", "focal_length_mm", "exposure", "baseline_m"} <= set(m["camera"])
        assert s.camera.sensor_width_mm == pytest.approx(m["camera"]["sensor_width_mm"])
        assert s.camera.focal_length_mm == pytest.approx(m["camera"]["focal_length_mm"])
        ids = {r["id"] for r in m["references"]}
        assert ids == set(s.references), fam
        for r in m["references"]:
            assert (folder / r["file"]).exists() and (folder / r["file"]).with_suffix(".png").exists()
            assert r["effect"] in ("fog", "fog-analytic", "bokeh", "star")
            if r["effect"] in ("fog", "bokeh"):
                assert r["noise_floor_db"] > 5
        assert isinstance(s.lights, list)
    night = read_scene(family_folders["night_street"])
    assert len(night.lights) >= 5
    assert len({l["color_name"] for l in night.lights}) >= 3
    assert len({round(l["depth_m"]) for l in night.lights}) >= 4
    for l in night.lights:
        assert {"centroid_px", "depth_m", "radiance", "radius_m", "radius_px", "color_name"} <= set(l)
    # the lamps that are seen clip in the 8-bit image
    seen = [l for l in night.lights if l["visible"] and l["radius_px"] >= 0.5]
    assert seen
    for l in seen:
        x, y = (int(round(v)) for v in l["centroid_px"])
        assert night.left[y, x].min() == 1.0
    land = read_scene(family_folders["landscape"])
    assert {r["effect"] for r in land.meta["references"]} >= {"fog", "fog-analytic"}
    assert any(r["params"]["height_falloff_per_m"] > 0 for r in land.meta["references"] if r["effect"] == "fog")
    assert np.isinf(land.depth).any()  # sky
    portrait = read_scene(family_folders["portrait"])
    a = portrait.alpha.astype(np.float64) / 65535
    assert ((a > 0.02) & (a < 0.98)).sum() > 10  # hair gives fractional alpha
    assert {r["params"]["aperture"] for r in portrait.meta["references"] if r["effect"] == "bokeh"} >= \
        {"circle", "blades:6"}
    assert any(r["params"].get("cat_eye") for r in portrait.meta["references"] if r["effect"] == "bokeh")


def test_fog_twin_is_koschmieder_on_the_clear_image(family_folders):
    from reference.io import read_exr, read_scene

    s = read_scene(family_folders["landscape"])
    m = s.meta
    twin = next(r for r in m["references"] if r["effect"] == "fog-analytic" and r["params"]["height_falloff_per_m"] == 0)
    img = read_exr(family_folders["landscape"] / twin["file"])
    clear = s.hdr_left * m["camera"]["exposure"]
    sigma = twin["params"]["density_per_m"]
    dist = s.camera.ray_distance(s.depth)
    ground = np.isfinite(dist)
    tau = np.exp(-sigma * dist[ground])
    air = np.asarray(twin["params"]["air"])
    expect = tau[:, None] * clear[ground] + (1 - tau[:, None]) * air
    assert np.allclose(img[ground], expect, rtol=2e-3, atol=2e-3)


def test_scribbles_follow_the_matte():
    from synth.ground_truth import scribbles_from_alpha

    a = np.zeros((60, 80), np.float32)
    yy, xx = np.mgrid[0:60, 0:80]
    a[(xx - 40) ** 2 + (yy - 30) ** 2 < 15**2] = 1.0
    s = scribbles_from_alpha(a)
    assert (s == 255).any() and (s == 0).any()
    assert np.all(a[s == 255] == 1.0) and np.all(a[s == 0] == 0.0)


def test_bad_inputs_raise_stereofx_error():
    from reference.errors import StereofxError
    from synth.dataset import plan
    from synth.scenes import build_scene

    with pytest.raises(StereofxError, match="unknown scene family 'castle'"):
        build_scene("castle")
    with pytest.raises(StereofxError, match="count"):
        plan(["planes"], 0)
    assert plan(["planes", "portrait"], 3, seed=7) == [("planes", 7), ("portrait", 8), ("planes", 9)]
    from synth.render import load_scene

    d = build_scene("planes", seed=0, width=16, height=12)
    with pytest.raises(StereofxError, match="must contain both cameras"):
        load_scene(d, fog=dict(d["fog"], box=[[0, 1, 0], [1, 2, 1]]))
    with pytest.raises(StereofxError, match="aperture"):
        from synth.render import aperture_samples

        aperture_samples(np.zeros((8, 8)))


def test_scalar_variant_fallback_renders_a_scene(tmp_path):
    """The last fallback (scalar_rgb) in a fresh process: same geometry, Mitsuba's own sensors."""
    import subprocess
    import sys

    code = f"""
import json, numpy as np
from synth.variants import choose_variant
v = choose_variant(("scalar_rgb",))
from synth.dataset import generate_scene
from reference.io import read_scene
m = generate_scene({str(tmp_path / 's')!r}, family="planes", seed=0, width=20, height=14, spp=2, ss=1,
                   references=[{{"id": "bokeh_0", "effect": "bokeh", "params": {{"f_number": 2.0}}}}])
s = read_scene({str(tmp_path / 's')!r})
z = s.camera.focal_px * s.camera.baseline_m / s.disparity
err = np.min(np.abs(z[..., None] - np.array(m["plane_depths_m"])[None, None]), axis=-1).max()
print(json.dumps({{"variant": m["variant"], "err": float(err), "refs": sorted(s.references)}}))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env=dict(__import__("os").environ, STEREOFX_QUIET="1"))
    assert r.returncode == 0, r.stderr
    import json

    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["variant"] == "scalar_rgb" and res["err"] < 1e-4 and res["refs"] == ["bokeh_0"]


def _moments(img, cx, cy, r):
    lum = img.mean(axis=-1).astype(np.float64)
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    m = (xx - cx) ** 2 + (yy - cy) ** 2 < r * r
    w = lum * m
    mx, my = (w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()  # moments about the blur's own centroid
    dx, dy = xx - mx, yy - my
    c = np.array([[(w * dx * dx).sum(), (w * dx * dy).sum()], [(w * dx * dy).sum(), (w * dy * dy).sum()]]) / w.sum()
    vals, vecs = np.linalg.eigh(c)
    return vals, vecs, float(w.sum())


def test_secondary_stop_gives_cat_eyes_towards_the_corners():
    from synth.references import bokeh_render
    from synth.render import load_scene
    from synth.scenes import build_scene

    f_mm, z = 100.0, 1.2
    desc = build_scene("planes", seed=0, width=64, height=48, focal_length_mm=f_mm, background_only=True,
                       lights=[(0.0, z, 1.5, 0.01, (1.0, 1.0, 1.0)), (0.15, z, 1.5 - 0.1, 0.01, (1.0, 1.0, 1.0))])
    ms = load_scene(desc)
    (c0, _), (c1, _) = ms.rig.project(np.array([0.0, z, 1.5])), ms.rig.project(np.array([0.15, z, 1.5 - 0.1]))
    base = {"f_number": 2.0, "focus_depth_m": 4.0, "focal_length_mm": f_mm, "aperture": "circle"}
    plain = bokeh_render(ms, base, spp=512, seed=0)
    eye = bokeh_render(ms, dict(base, cat_eye={"stop_distance_mm": 150.0, "secondary_scale": 1.1}), spp=512, seed=0)
    r = 7.0
    v0, _, e0 = _moments(eye, *c0, r)
    v1, vec1, e1 = _moments(eye, *c1, r)
    p1 = _moments(plain, *c1, r)
    assert v0[0] / v0[1] > 0.85  # the centre stays round
    assert v1[0] / v1[1] < 0.75  # the corner light becomes a cat's eye ...
    radial = (c1 - np.array([31.5, 23.5])) / np.linalg.norm(c1 - np.array([31.5, 23.5]))
    assert abs(float(vec1[:, 0] @ radial)) > 0.8  # ... squeezed along the radial direction
    assert e1 < 0.9 * p1[2] and e0 == pytest.approx(_moments(plain, *c0, r)[2], rel=0.05)  # vignetting off-axis only


def test_fog_twin_equals_reference_fog_on_ground_truth_depth(family_folders):
    """The contract with reference.fog: the twin's params fed to ``reference.fog.fog`` with the
    GT depth reproduce the twin (up to 8-bit quantisation of im0) wherever im0 is not clipped."""
    from reference.fog import fog
    from reference.io import read_exr, read_scene

    s = read_scene(family_folders["landscape"])
    twin = next(r for r in s.meta["references"] if r["effect"] == "fog-analytic"
                and r["params"]["height_falloff_per_m"] == 0)
    p = twin["params"]
    out = fog(s.left, s.depth, camera=s.camera, density_per_m=p["density_per_m"], air=p["air"], omega=p["omega"],
              distance=p["distance"])
    ref = read_exr(family_folders["landscape"] / twin["file"])
    ok = np.isfinite(s.depth) & (s.left.max(axis=-1) < 0.99)
    assert ok.mean() > 0.3
    assert np.abs(out[ok] - ref[ok]).max() < 0.01


def test_stratified_sampler_is_unbiased_and_cleaner(planes_ms):
    """ldsampler (default) and independent agree in expectation; ldsampler has less noise, also
    when the image is split into several passes per pixel (chunk) or into row blocks."""
    from synth.references import psnr_8bit
    from synth.render import SAMPLERS, render_view

    assert SAMPLERS[0] == "ldsampler"
    ind = [render_view(planes_ms, 0, spp=16, seed=s, sampler="independent") for s in (1, 2)]
    lds = [render_view(planes_ms, 0, spp=16, seed=s) for s in (1, 2)]
    npix = ind[0].shape[0] * ind[0].shape[1]
    split = render_view(planes_ms, 0, spp=16, seed=1, chunk=npix * 4)      # 4 passes of 4 spp
    rows = render_view(planes_ms, 0, spp=16, seed=1, chunk=npix // 3)      # row blocks, 1 spp each
    floor_ind, floor_lds = psnr_8bit(*ind), psnr_8bit(*lds)
    assert floor_lds > floor_ind + 1.0
    assert psnr_8bit(split, lds[1]) > floor_ind + 1.0 and psnr_8bit(rows, lds[1]) > floor_ind + 1.0
    blur = lambda a: a.reshape(12, 4, 16, 4, 3).mean(axis=(1, 3))  # noqa: E731 - 4×4 block means
    mean_ind, mean_lds = 0.5 * (ind[0] + ind[1]), 0.5 * (lds[0] + lds[1])
    assert abs(float(mean_lds.mean() - mean_ind.mean())) < 0.01 * float(mean_ind.mean())
    assert np.abs(blur(mean_lds) - blur(mean_ind)).mean() < 0.02
    assert np.array_equal(split, render_view(planes_ms, 0, spp=16, seed=1, chunk=npix * 4))


def test_unknown_sampler_is_a_clear_error(planes_ms):
    from reference.errors import StereofxError
    from synth.render import render_view

    with pytest.raises(StereofxError, match="unknown sampler"):
        render_view(planes_ms, 0, spp=4, sampler="sobol")


def test_tele_night_street_defocuses_the_lamps_behind_the_subject(tmp_path):
    """lens="tele": 85 mm, f/1.4, subject 5–6 m — lamp discs of several px (SPEC 5.20) where the
    default 35 mm view keeps them below a pixel; the option is recorded so the scene rebuilds."""
    import json

    from reference.errors import StereofxError
    from synth.dataset import generate_scene
    from synth.references import coc_px
    from synth.scenes import build_scene
    from synth.scenes.night_street import TELE

    wide = build_scene("night_street", seed=3, width=160, height=120)
    tele = build_scene("night_street", seed=3, width=160, height=120, lens="tele")
    assert tele["rig"]["focal_length_mm"] == TELE["focal_length_mm"] and wide["rig"]["focal_length_mm"] == 35.0
    assert {r["params"]["f_number"] for r in tele["references"] if r["effect"] == "bokeh"} == {TELE["f_number"]}
    subject = [s for s in tele["shapes"] if s.get("subject")][0]
    assert TELE["car_distance_m"][0] <= subject["vertices"][:, 1].min() <= TELE["car_distance_m"][1]

    def far_lamp_coc(desc, f_number, focus):
        rig = desc["rig"]
        f_px = rig["width"] * rig["focal_length_mm"] / rig["sensor_width_mm"]
        return float(coc_px(40.0, focal_px=f_px, focal_length_mm=rig["focal_length_mm"], f_number=f_number,
                            focus_depth_m=focus))

    assert far_lamp_coc(wide, 2.0, 8.5) < 1.0 < 3.0 < far_lamp_coc(tele, TELE["f_number"], 5.5)
    with pytest.raises(StereofxError, match="lens"):
        build_scene("night_street", seed=3, width=160, height=120, lens="fisheye")
    refs = [r for r in tele["references"] if r["effect"] == "star"][:1]
    generate_scene(tmp_path / "s", family="night_street", seed=3, width=48, height=36, spp=4, ss=1, references=refs,
                   scene_options={"lens": "tele"}, noise_floor=False)
    meta = json.loads((tmp_path / "s" / "meta.json").read_text())
    assert meta["scene_options"] == {"lens": "tele"} and meta["camera"]["focal_length_mm"] == TELE["focal_length_mm"]
