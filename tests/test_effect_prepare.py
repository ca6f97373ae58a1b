"""Prepared effects (issue 20): :func:`reference.effects.prepare` once, :meth:`Prepared.render`
per frame — what the editor's previews, the thesis fog CLI and the realism fit use — gives the
frames :func:`reference.effects.render` gives; and the optional inputs (``texture``,
``highlights``, ``emitters``) reach the models that read them."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from reference.camera import StereoCamera
from reference.color import linear_to_srgb8
from reference.effects import INPUTS, MODELS, Prepared, prepare, render
from reference.errors import StereofxError
from reference.params import BokehParams, FogParams, PhysicalFogParams, PhysicalStarParams, StarParams

H, W = 40, 56


@pytest.fixture(scope="module")
def scene():
    """Textured surfaces 4–20 m, three sky rows, one clipped 3×3 lamp at 3 m."""
    rng = np.random.default_rng(7)
    img = rng.uniform(0.05, 0.3, (H, W, 3)).astype(np.float32)
    depth = np.linspace(4, 20, H * W, dtype=np.float32).reshape(H, W)
    depth[:3] = np.inf
    img[20:23, 30:33] = 1.0
    depth[20:23, 30:33] = 3.0
    cam = StereoCamera(focal_px=700.0, baseline_m=0.1, cx=W / 2, cy=H / 2, width=W, height=H, sensor_width_mm=6.0)
    return img, depth, cam


def test_thesis_fog_frames_equal_one_shot_renders(scene):
    img, depth, cam = scene
    base = FogParams()
    fog = prepare("fog", img, depth, camera=cam, params=base)
    engine = fog.engine
    for p in (base, replace(base, density_per_m=0.2, omega=0.5, sigma_px=3.0),
              replace(base, air=(0.3, 0.4, 0.9), gamma_space=True), replace(base, density_per_m=0.0)):
        assert np.array_equal(fog.render(p).image, render("fog", img, depth, camera=cam, params=p).image)
    assert fog.engine is engine  # per-frame fields never prepare again
    # a field the renderer is built from prepares again, and the frame is still the one-shot one
    p = replace(base, soft_edges=False, density_per_m=0.1)
    assert np.array_equal(fog.render(p).image, render("fog", img, depth, camera=cam, params=p).image)
    assert fog.engine is not engine
    # a blur left to its default is the default, whatever blur the renderer was prepared with
    blurred = prepare("fog", img, depth, camera=cam, params=replace(base, sigma_px=9.0, omega=0.5))
    p = replace(base, omega=0.5)
    assert np.array_equal(blurred.render(p).image, render("fog", img, depth, camera=cam, params=p).image)


def test_physical_fog_frames_equal_one_shot_renders(scene):
    img, depth, cam = scene
    base = PhysicalFogParams(visibility_m=80.0, sun=(30.0, 20.0), sky_radiance=(0.5, 0.6, 0.8))
    fog = prepare("fog", img, depth, model="physical", camera=cam, params=base)
    for p in (base, replace(base, visibility_m=30.0), replace(base, sun=(50.0, -40.0), albedo=0.7)):
        got = fog.render(p).image
        assert np.array_equal(got, render("fog", img, depth, camera=cam, params=p).image)
    # thicker fog hides more of the scene's texture
    assert fog.render(replace(base, visibility_m=30.0)).image[3:].std() < fog.render(base).image[3:].std()
    with pytest.raises(StereofxError, match="metric depth"):
        prepare("fog", img, depth, model="physical", params=base)  # no camera


def test_frames_take_new_inputs_and_none_removes_one(scene):
    img, depth, cam = scene
    mask = np.zeros((H, W), np.float32)
    mask[:, : W // 2] = 1.0
    texture = np.linspace(0.5, 2.0, H * W, dtype=np.float32).reshape(H, W)
    p = FogParams(density_per_m=0.15)
    fog = prepare("fog", img, depth, camera=cam, params=p, mask=mask)
    one_shot = render("fog", img, depth, camera=cam, params=p, mask=mask).image
    assert np.array_equal(fog.render().image, one_shot)
    assert np.array_equal(fog.render(mask=None).image, render("fog", img, depth, camera=cam, params=p).image)
    with_tex = render("fog", img, depth, camera=cam, params=p, mask=mask, texture=texture).image
    assert np.array_equal(fog.render(texture=texture).image, with_tex)
    assert not np.array_equal(with_tex, one_shot)
    assert np.array_equal(fog.render().image, one_shot)  # a frame's input does not stick
    # outside the mask there is no fog
    np.testing.assert_allclose(fog.render().image[:, W // 2:], img[:, W // 2:], atol=1e-6)
    with pytest.raises(StereofxError, match="unknown effect input 'maks'"):
        fog.render(maks=mask)
    with pytest.raises(StereofxError, match="unknown effect input"):
        render("fog", img, depth, params=p, strokes=[])


def test_display_frames_are_the_linear_frames_encoded(scene):
    img, depth, cam = scene
    p = FogParams(density_per_m=0.2, omega=0.3)
    fog = prepare("fog", img, depth, camera=cam, params=p)
    out = np.empty(img.shape, np.uint8)
    fused = fog.render_srgb8(p, out=out)
    assert fused is out
    # the fused pass encodes by a table: within one code value of encoding the linear frame
    assert np.abs(fused.astype(int) - linear_to_srgb8(fog.render(p).image).astype(int)).max() <= 1
    # a model without a fused pass encodes its linear frame exactly
    bokeh = prepare("bokeh", img, depth, camera=cam, params=BokehParams(f_number=1.4, focus_depth_m=5.0), rng=0)
    assert np.array_equal(bokeh.render_srgb8(), linear_to_srgb8(bokeh.render().image))


def test_a_model_without_a_preparation_renders_every_frame(scene):
    img, depth, cam = scene
    b = prepare("bokeh", img, depth, camera=cam, params=BokehParams(focus_depth_m=5.0), rng=3)
    assert isinstance(b, Prepared) and b.engine is None
    for p in (BokehParams(focus_depth_m=5.0), BokehParams(f_number=1.2, focus_depth_m=15.0)):
        assert np.array_equal(b.render(p).image, render("bokeh", img, depth, camera=cam, params=p, rng=3).image)
    assert b.render(BokehParams(f_number=1.2, focus_depth_m=15.0)).info["model"] == "thesis"
    with pytest.raises(StereofxError, match="takes BokehParams, got FogParams"):
        b.render(FogParams())
    assert {m.name for m in MODELS.values() if m.prepare is not None} == {"thesis", "physical"}


def test_the_star_uses_the_highlights_it_is_given(scene):
    img, depth, cam = scene
    p = StarParams(texture="filter:4", tone="none")
    full = render("star", img, depth, camera=cam, params=p, rng=0)
    assert len(full.info["highlights"]) == 1 and not np.array_equal(full.image, img)
    none = render("star", img, depth, camera=cam, params=p, rng=0, highlights=[])
    assert np.array_equal(none.image, img)  # no highlight kept: no star
    again = render("star", img, depth, camera=cam, params=p, rng=0, highlights=full.info["highlights"])
    assert np.array_equal(again.image, full.image)


def test_the_physical_star_spreads_given_emitters(scene):
    img, depth, cam = scene
    p = PhysicalStarParams(psf_size=21)
    emit = np.zeros_like(img)
    emit[20:23, 30:33] = 20.0
    one = render("star", img, depth, model="physical", camera=cam, params=p, emitters=emit).image
    two = render("star", img, depth, model="physical", camera=cam, params=p, emitters=2 * emit).image
    lamp = np.zeros((H, W), bool)
    lamp[20:23, 30:33] = True
    base = np.where(lamp[..., None], 0.0, img)  # the clipped pixels are replaced by the spread light
    # the spread light is linear in the emitted light, and keeps (nearly) all of it
    np.testing.assert_allclose(two - base, 2 * (one - base), rtol=1e-4, atol=1e-5)
    assert abs(float((one - base).sum()) / float(emit.sum()) - 1.0) < 0.1
    with pytest.raises(StereofxError, match="emitters"):
        render("star", img, depth, model="physical", camera=cam, params=p, emitters=emit[:10])


def test_the_inputs_are_named_once():
    assert INPUTS == ("alpha", "disparity", "mask", "texture", "highlights", "emitters")
