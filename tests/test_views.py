"""Both views (issue 22): right-view depth, maps carried through the disparity, one star per
lamp in both views, the output forms (side-by-side, anaglyph, MPO), synth's right-view
references and ``--views both`` on the command line."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from reference import io, views
from reference.errors import StereofxError


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def planes_scene(tmp_path_factory):
    """A tiny synth scene (real renderer): planes at several depths, both disparities exact."""
    from synth.dataset import generate_scene

    folder = tmp_path_factory.mktemp("views") / "planes"
    generate_scene(folder, family="planes", seed=5, width=96, height=72, spp=4, ss=2, references=[],
                   noise_floor=False)
    return io.read_scene(folder)


def _lamp_pair(motorcycle_half, x=120, y=60, r=4.0):
    """The real Motorcycle pair (half size) with one clipped lamp, placed in both views by the
    ground-truth disparity of the surface it sits on."""
    sc = motorcycle_half
    d = float(np.round(sc.disparity[y, x]))
    left, right = sc.left.copy(), sc.right.copy()
    yy, xx = np.mgrid[: left.shape[0], : left.shape[1]]
    for img, cx in ((left, x), (right, x - d)):
        disc = (xx - cx) ** 2 + (yy - y) ** 2 <= r * r
        ring = ((xx - cx) ** 2 + (yy - y) ** 2 <= (r + 1.5) ** 2) & ~disc
        img[ring] = (1.0, 0.55, 0.15)  # an orange fringe: the lamp's colour
        img[disc] = 1.0
    return left, right, sc.disparity, d


def _added(out, image, x, y, half):
    return (out - image)[y - half:y + half + 1, x - half:x + half + 1]


# ----------------------------------------------------------------------------- geometry
def test_right_disparity_from_the_left_matches_the_right_ground_truth(planes_scene):
    sc = planes_scene
    dr = views.right_disparity(sc.disparity)
    gt = sc.disparity_right
    assert np.isfinite(dr).all()
    err = np.abs(dr - gt)
    assert float(np.mean(err <= 1.0)) > 0.97
    assert float(np.median(err)) < 0.05
    # holes of the forward warp are exactly what the left camera cannot see (plus 1-px cracks)
    holes = np.isnan(views.forward_warp_disparity(sc.disparity))
    assert holes.any()


def test_right_disparity_keeps_a_matched_value_only_where_the_left_view_is_blocked(planes_scene):
    sc = planes_scene
    wrong = np.full_like(sc.disparity, 50.0)  # nonsense everywhere: it fails the left-right check
    dr = views.right_disparity(sc.disparity, matched_right=wrong)
    assert not np.any(dr == 50.0)
    good = views.right_disparity(sc.disparity, matched_right=sc.disparity_right)
    assert float(np.mean(np.abs(good - sc.disparity_right) <= 1.0)) >= float(
        np.mean(np.abs(views.right_disparity(sc.disparity) - sc.disparity_right) <= 1.0))


def test_brush_stroke_painted_on_the_left_covers_the_same_surface_in_the_right(planes_scene):
    sc = planes_scene
    h, w = sc.disparity.shape
    ys, xs = np.nonzero(sc.disparity >= np.nanpercentile(sc.disparity, 90))  # the nearest plane
    cy, cx = int(np.median(ys)), int(np.median(xs))
    stroke = {"points": [[cx - 10, cy], [cx + 10, cy]], "radius_px": 9, "depth_tolerance": 0.05}
    kw = dict(camera=sc.camera, density_per_m=0.2, air=(0.8, 0.8, 0.85), omega=0.0, strokes=[stroke])
    both = views.fog_views(sc.left, sc.right, sc.disparity, mode="both", **kw)
    indep = views.fog_views(sc.left, sc.right, sc.disparity, disparity_right=sc.disparity_right,
                            mode="independent", **kw)
    from reference.fog import paint_mask

    m_left = paint_mask((h, w), sc.camera.depth(sc.disparity), [stroke])
    assert (m_left > 0.5).sum() > 100

    def agreement(m_right):
        # every right pixel the stroke covers sees (ground truth) a left pixel the stroke covers, and back
        yr, xr = np.nonzero(m_right > 0.5)
        xl = np.rint(xr + sc.disparity_right[yr, xr]).astype(int)
        ok = (xl >= 0) & (xl < w)
        fwd = float(np.mean(m_left[yr[ok], xl[ok]] > 0.5))
        yl, xl2 = np.nonzero((m_left > 0.5) & (sc.mask_nocc == 255))
        xr2 = np.rint(xl2 - sc.disparity[yl, xl2]).astype(int)
        back = float(np.mean(m_right[yl, xr2] > 0.5))
        return fwd, back

    fwd, back = agreement(both.info["mask_right"])
    assert fwd > 0.97 and back > 0.97
    # the same stroke painted at the same pixels of the right view covers a shifted patch
    fwd_i, back_i = agreement(indep.info["mask_right"])
    assert min(fwd_i, back_i) < min(fwd, back) - 0.05
    # and the fog itself agrees: the right result warped to the left matches it on the stroke
    from evaluation.consistency import consistency

    c_both = consistency(both.left, both.right, sc.disparity, mask_nocc=sc.mask_nocc, left_input=sc.left,
                         right_input=sc.right)
    c_ind = consistency(indep.left, indep.right, sc.disparity, mask_nocc=sc.mask_nocc, left_input=sc.left,
                        right_input=sc.right)
    assert c_both["effect_rmse"] < c_ind["effect_rmse"]


def test_carry_to_right_fills_hidden_pixels_from_their_own_surface():
    # a near square (d = 8) over a far plane (d = 2): a map that is 1 on the far plane only
    h, w = 20, 60
    d = np.full((h, w), 2.0, np.float32)
    d[5:15, 20:35] = 8.0
    m = (d == 2.0).astype(np.float32)
    dr = views.right_disparity(d)
    mr = views.carry_to_right(m, d, dr)
    far_right = dr < 5
    assert np.allclose(mr[far_right], 1.0)  # the background the right camera sees beside the square
    assert np.allclose(mr[~far_right], 0.0)


# ----------------------------------------------------------------------------- stars
def test_a_lamp_seen_by_both_views_gets_one_star_pattern_in_both(motorcycle_half):
    x, y = 120, 60
    left, right, disp, d = _lamp_pair(motorcycle_half, x, y)
    # a right disparity matched from the pair, for the left-right check: the real path of --views both
    matched = views.match_right(left, right, max_disparity=40)
    v = views.star_views(left, right, disp, disparity_right=matched, texture="blades:6", strength=4.0,
                         variations=2, seed=3, tone="none")
    hs_l, hs_r = v.info["highlights"]
    k = min(range(len(hs_l)), key=lambda i: np.hypot(hs_l[i].x - x, hs_l[i].y - y))
    hl, hr = hs_l[k], hs_r[k]
    assert abs(hl.x - x) < 0.5 and abs(hr.x - (x - d)) < 0.5 and abs(hr.y - y) < 0.5
    assert hr.luminance == hl.luminance and hr.luminance > 0  # same size
    assert hr.color == hl.color and hl.color_class == "yellow"  # same colour
    half = int(np.sqrt(hl.luminance) * 2.0) // 2 + 2
    a = _added(v.left, left, x, y, half)
    b = _added(v.right, right, int(x - d), y, half)
    assert a.max() > 0.5  # a star was drawn
    # same pattern, size and colour: the light added around the lamp is the same in both views
    assert np.abs(a - b).max() < 0.02 * a.max()
    # each view on its own sizes the star from its own (matched) disparity: they differ
    ind = views.star_views(left, right, disp, disparity_right=matched, mode="independent", texture="blades:6",
                           strength=4.0, variations=2, seed=3, tone="none")
    ai = _added(ind.left, left, x, y, half)
    bi = _added(ind.right, right, int(x - d), y, half)
    assert np.abs(ai - bi).max() > np.abs(a - b).max()


def test_a_lamp_hidden_in_the_right_view_gets_no_star_there():
    left = np.full((40, 120, 3), 0.05, np.float32)
    right = left.copy()
    yy, xx = np.mgrid[:40, :120]
    left[(xx - 60) ** 2 + (yy - 20) ** 2 <= 9] = 1.0  # a far lamp (d = 2) at x = 60
    d = np.full((40, 120), 2.0, np.float32)
    d[:, 50:75] = 2.0
    # in the right view a near wall (d = 20) covers x_right 50..65: the lamp (x_right 58) is behind it
    d[:, 70:86] = 20.0
    v = views.star_views(left, right, d, texture="filter:4", strength=20.0, tone="none")
    hs_l, hs_r = v.info["highlights"]
    assert len(hs_l) == len(hs_r) == 1
    assert hs_l[0].luminance > 0 and not np.isfinite(hs_r[0].luminance)
    assert v.info["matching"]["hidden"] == 1
    assert np.array_equal(v.right, right)


# ----------------------------------------------------------------------------- bokeh
def test_bokeh_both_views_share_the_focus_and_carry_the_matte(planes_scene):
    sc = planes_scene
    near = (sc.disparity >= np.nanpercentile(sc.disparity, 90)).astype(np.float32)
    v = views.bokeh_views(sc.left, sc.right, sc.disparity, camera=sc.camera, f_number=1.4, alpha=near)
    assert np.isfinite(v.info["focus_depth_m"])
    ar = v.info["alpha_right"]
    # the matte in the right view covers the same surface (ground-truth right disparity)
    yr, xr = np.nonzero(ar > 0.5)
    xl = np.rint(xr + sc.disparity_right[yr, xr]).astype(int)
    ok = (xl >= 0) & (xl < near.shape[1])
    assert float(np.mean(near[yr[ok], xl[ok]] > 0.5)) > 0.97
    ind = views.bokeh_views(sc.left, sc.right, sc.disparity, disparity_right=sc.disparity_right,
                            camera=sc.camera, f_number=1.4, alpha=near, mode="independent")
    # the matte at the same pixels of the right view straddles the subject: another focus distance
    fl, fr = ind.info["focus_depth_m"]
    assert fl == pytest.approx(v.info["focus_depth_m"]) and fr != pytest.approx(fl, rel=1e-3)


# ----------------------------------------------------------------------------- output forms
def test_mpo_opens_with_pillow_as_two_frames(tmp_path):
    from PIL import Image

    yy, xx = np.mgrid[:24, :32].astype(np.float32)
    left = np.stack([xx / 31, yy / 23, np.full_like(xx, 0.2)], -1)  # smooth: JPEG keeps it well
    right = np.stack([np.full_like(xx, 0.7), xx / 62, yy / 23], -1)
    paths = io.write_views(tmp_path / "pair.mpo", left, right)
    assert paths == [tmp_path / "pair.mpo"]
    with Image.open(paths[0]) as im:
        assert im.format == "MPO"
        assert im.n_frames == 2
        frames = []
        for k in range(2):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), np.float32) / 255.0)
    from reference.color import linear_to_srgb

    for got, want in zip(frames, (left, right)):
        assert got.shape == want.shape
        assert np.abs(got - linear_to_srgb(want)).mean() < 0.03  # JPEG frames of the two views, in order


def test_side_by_side_anaglyph_and_pair(tmp_path, rng):
    left = rng.random((10, 14, 3)).astype(np.float32)
    right = rng.random((10, 14, 3)).astype(np.float32)
    sbs = io.side_by_side(left, right)
    assert sbs.shape == (10, 28, 3) and np.array_equal(sbs[:, :14], left) and np.array_equal(sbs[:, 14:], right)
    an = io.anaglyph(left, right)
    assert np.array_equal(an[..., 0], left[..., 0]) and np.array_equal(an[..., 1:], right[..., 1:])
    paths = io.write_views(tmp_path / "out.png", left, right)
    assert [p.name for p in paths] == ["out_left.png", "out_right.png"]
    assert np.abs(io.read_image(paths[1]) - right).max() < 0.01
    assert io.read_image(io.write_views(tmp_path / "a.png", left, right, form="anaglyph")[0]).shape == (10, 14, 3)
    assert io.read_image(io.write_views(tmp_path / "s.png", left, right, form="sbs")[0]).shape == (10, 28, 3)
    with pytest.raises(StereofxError, match="MPO"):
        io.write_views(tmp_path / "x.png", left, right, form="mpo")
    with pytest.raises(StereofxError, match="one size"):
        io.write_views(tmp_path / "y.png", left, right[:5])
    assert not (tmp_path / "y_left.png").exists()


# ----------------------------------------------------------------------------- synth
def test_synth_renders_right_view_references_without_changing_the_left(tmp_path):
    from synth.dataset import generate_scene

    refs = [{"id": "star_0", "effect": "star", "params": {"blades": 6, "f_number": 22.0}},
            {"id": "bokeh_0", "effect": "bokeh", "params": {"f_number": 2.0}}]
    a = generate_scene(tmp_path / "a", family="planes", seed=3, width=40, height=30, spp=4, ss=2, references=refs,
                       noise_floor=False, scene_options={"emissive": True})
    b = generate_scene(tmp_path / "b", family="planes", seed=3, width=40, height=30, spp=4, ss=2, references=refs,
                       noise_floor=False, scene_options={"emissive": True}, right_view=True)
    for ra, rb in zip(a["references"], b["references"]):
        assert "right" not in ra and rb["right"]["file"] == f"gt/{rb['id']}_right.exr"
        assert np.array_equal(io.read_exr(tmp_path / "a" / ra["file"]), io.read_exr(tmp_path / "b" / rb["file"]))
        right = io.read_exr(tmp_path / "b" / rb["right"]["file"])
        assert right.shape == (30, 40, 3) and not np.array_equal(right, io.read_exr(tmp_path / "b" / rb["file"]))
    assert (tmp_path / "b" / "mask1nocc.png").exists()
    meta = io.read_json(tmp_path / "b" / "meta.json")
    assert "gt/bokeh_0_right.exr" in meta["files"] and "mask1nocc.png" in meta["files"]


# ----------------------------------------------------------------------------- command line
def _cli(*args):
    return subprocess.run([sys.executable, "-m", "stereofx", *map(str, args)], capture_output=True, text=True,
                          env={**__import__("os").environ, "STEREOFX_QUIET": "1"})


def test_cli_views_both_writes_mpo_sbs_and_refuses_bad_options(tmp_path, motorcycle_half):
    left, right, disp, _ = _lamp_pair(motorcycle_half)
    # a 160×100 crop around the lamp keeps the five runs quick
    left, right, disp = left[20:120, 40:200], right[20:120, 40:200], disp[20:120, 40:200]
    io.write_image(tmp_path / "im0.png", left)
    io.write_image(tmp_path / "im1.png", right)
    io.write_disparity(tmp_path / "d.pfm", disp)
    r = _cli("star", tmp_path / "im0.png", tmp_path / "im1.png", "-o", tmp_path / "s.mpo", "--views", "both",
             "--disparity", tmp_path / "d.pfm", "--refine", "none", "--strength", "4")
    assert r.returncode == 0, r.stderr
    from PIL import Image

    with Image.open(tmp_path / "s.mpo") as im:
        assert im.n_frames == 2
    r = _cli("fog", tmp_path / "im0.png", tmp_path / "im1.png", "-o", tmp_path / "f.png", "--views", "both",
             "--views-format", "sbs", "--disparity", tmp_path / "d.pfm", "--refine", "none", "--density", "0.5")
    assert r.returncode == 0, r.stderr
    assert io.read_image(tmp_path / "f.png").shape == (left.shape[0], 2 * left.shape[1], 3)
    r = _cli("bokeh", tmp_path / "im0.png", tmp_path / "im1.png", "-o", tmp_path / "b.png", "--views", "both",
             "--disparity", tmp_path / "d.pfm", "--refine", "none", "--f-number", "2", "--focus-point", "80,40")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "b_left.png").exists() and (tmp_path / "b_right.png").exists()
    r = _cli("star", tmp_path / "im0.png", tmp_path / "im1.png", "-o", tmp_path / "p.png", "--views", "both",
             "--model", "physical", "--disparity", tmp_path / "d.pfm")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--model physical" in r.stderr
    assert not (tmp_path / "p_left.png").exists()
    r = _cli("fog", tmp_path / "im0.png", tmp_path / "im1.png", "-o", tmp_path / "q.png", "--views-format", "mpo",
             "--disparity", tmp_path / "d.pfm")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_largest_star_size_sets_one_strength_for_both_views(motorcycle_half):
    left, right, disp, _ = _lamp_pair(motorcycle_half)
    v = views.star_views(left, right, disp, texture="filter:4", largest_star_px=30.0, tone="none")
    hs_l, hs_r = v.info["highlights"]
    lum = [h.luminance for h in hs_l + hs_r if np.isfinite(h.luminance) and h.luminance > 0]
    assert np.sqrt(max(lum)) == pytest.approx(30.0, rel=1e-4)
    assert [h.luminance for h in hs_l[:3]] == [h.luminance for h in hs_r[:3]]
    ind = views.star_views(left, right, disp, mode="independent", disparity_right=views.right_disparity(disp),
                           texture="filter:4", largest_star_px=30.0, tone="none")
    for hs in ind.info["highlights"]:  # each view scaled on its own
        assert np.sqrt(max(h.luminance for h in hs if np.isfinite(h.luminance))) == pytest.approx(30.0, rel=1e-4)


def test_star_consistency_compares_the_light_around_each_lamp():
    from evaluation.consistency import star_consistency
    from reference.star import star

    base = np.full((60, 120, 3), 0.02, np.float32)
    yy, xx = np.mgrid[:60, :120]
    lamp_l, lamp_r = base.copy(), base.copy()
    lamp_l[(xx - 60) ** 2 + (yy - 30) ** 2 <= 9] = 1.0
    lamp_r[(xx - 52) ** 2 + (yy - 30) ** 2 <= 9] = 1.0
    lamps = [((60.0, 30.0), (52.0, 30.0))]
    a = star(lamp_l, np.full((60, 120), 8.0, np.float32), texture="filter:4", strength=4.0, tone="none")
    b = star(lamp_r, np.full((60, 120), 8.0, np.float32), texture="filter:4", strength=4.0, tone="none")
    same = star_consistency(a, b, lamp_l, lamp_r, lamps, half_px=12)
    assert same["lamps"] == 1 and same["rmse"] < 1e-3  # one star, drawn at the lamp in each view
    c = star(lamp_r, np.full((60, 120), 8.0, np.float32), texture="filter:4", strength=9.0, tone="none")
    assert star_consistency(a, c, lamp_l, lamp_r, lamps, half_px=12)["rmse"] > 1.0  # a bigger star in one view


# ----------------------------------------------------------------------------- consistency metric
def _halo_pair(rng, h=40, w=90, d_bg=2, d_fg=8, halo_px=4):
    """A textured background at ``d_bg`` px behind a textured square at ``d_fg`` px, seen by
    both cameras (integer shifts, so the pair agrees exactly), and a left estimate whose
    foreground spills ``halo_px`` over the background to the square's right, as an aggregated
    matcher's does."""
    bg = rng.uniform(0.05, 0.9, (h, w + 40, 3)).astype(np.float32)
    fg = rng.uniform(0.05, 0.9, (h, w + 40, 3)).astype(np.float32)
    x0, x1, y0, y1 = 40, 60, 10, 30
    left = bg[:, :w].copy()
    left[y0:y1, x0:x1] = fg[y0:y1, x0:x1]
    right = np.empty_like(left)
    right[:] = bg[:, d_bg:w + d_bg]  # right x shows the background point of left x + d_bg
    right[y0:y1, x0 - d_fg:x1 - d_fg] = fg[y0:y1, x0:x1]
    gt = np.full((h, w), float(d_bg), np.float32)
    gt[y0:y1, x0:x1] = d_fg
    est = gt.copy()
    # the halo: background pixels right of the square (seen by both cameras) given the foreground's disparity
    est[y0:y1, x1:x1 + halo_px] = d_fg
    return left, right, gt, est, (x0, x1, y0, y1)


def test_local_correspondence_finds_a_shifted_texture_and_refuses_a_flat_one(rng):
    tex = rng.uniform(0.0, 1.0, (30, 80, 3)).astype(np.float32)
    left, right = tex[:, :74], tex[:, 3:77]  # right x shows left x + 3
    d, sure = views.local_correspondence(left, right, max_disparity=10)
    assert float(np.mean(sure[:, :-3])) > 0.95  # (the last 3 columns have no correspondent)
    assert np.all(d[:, :-3][sure[:, :-3]] == 3.0)
    flat = np.full((30, 60, 3), 0.4, np.float32)
    _, sure_flat = views.local_correspondence(flat, flat, max_disparity=10)
    assert not sure_flat.any()  # every disparity matches equally: nothing is distinct


def test_right_disparity_carries_a_left_halo_with_the_background_it_lies_on(rng):
    left, right, gt, est, (x0, x1, y0, y1) = _halo_pair(rng)
    # the halo's background points are seen by the right camera at x − d_bg
    halo_r = (slice(y0 + 2, y1 - 2), slice(x1 - 2, x1 + 4 - 2))
    carried = views.right_disparity(est, images=(left, right))
    warped = views.right_disparity(est)  # forward warp only: the halo moves with the foreground
    assert float(np.mean(carried[halo_r] == 8.0)) > 0.9
    assert float(np.mean(warped[halo_r] == 8.0)) < 0.5


def test_effect_consistency_is_zero_for_one_edit_and_high_for_two(planes_scene):
    from evaluation.consistency import consistency, consistent_right, round_trip
    from reference.fog import fog

    sc = planes_scene
    h, w = sc.disparity.shape
    xl = np.clip(np.rint(np.arange(w)[None, :] + sc.disparity_right).astype(int), 0, w - 1)
    vis = np.abs(sc.disparity[np.arange(h)[:, None], xl] - sc.disparity_right) <= 1.0  # left-right check
    same = consistent_right(sc.left, sc.right, sc.disparity_right, visible=vis)
    zl = views._depth(sc.camera, sc.disparity)
    zr = views._depth(sc.camera, sc.disparity_right)
    kw = dict(camera=sc.camera, air=(0.8, 0.8, 0.85), omega=0.0)
    a = fog(sc.left, zl, density_per_m=0.3, **kw)

    def score(b):
        rt = round_trip(a, sc.disparity, sc.disparity_right, fill_right=b, visible=vis)
        return consistency(rt, b, sc.disparity, mask_nocc=sc.mask_nocc,
                           left_input=views.warp_to_left(same, sc.disparity), right_input=same)

    good = score(fog(same, zr, density_per_m=0.3, **kw))  # one fog, each view with its own exact depth
    assert good["input_rmse"] < 1e-3  # the inputs agree exactly on the compared pixels
    assert good["effect_rmse"] < 0.3
    bad = score(fog(same, zr, density_per_m=0.6, **kw))  # the right view twice as thick
    assert bad["effect_rmse"] > 10 * max(good["effect_rmse"], 0.1)
    # the rendered pair's own difference (two path-traced images) is not in the first number
    raw = consistency(a, fog(sc.right, zr, density_per_m=0.3, **kw), sc.disparity, mask_nocc=sc.mask_nocc,
                      left_input=sc.left, right_input=sc.right)
    assert raw["input_rmse"] > good["input_rmse"]


def test_valid_pixels_drop_left_pixels_covered_in_the_right_view(rng):
    from evaluation.consistency import valid_pixels

    _, _, gt, _, (x0, x1, y0, y1) = _halo_pair(rng)
    ok = valid_pixels(gt)
    # background just left of the square is hidden behind it in the right view (x − 2 lands on it)
    assert not ok[y0 + 3:y1 - 3, x0 - 5:x0 - 1].any()
    assert ok[y0 + 3:y1 - 3, 70:80].all() and ok[:5, 10:80].all()


def test_apply_to_changes_the_image_not_the_decisions(motorcycle_half):
    left, right, disp, _ = _lamp_pair(motorcycle_half)
    dr = views.right_disparity(disp)
    kw = dict(camera=motorcycle_half.camera, f_number=2.0, focus_depth_m=2.0)
    for mode in views.MODES:
        plain = views.bokeh_views(left, right, disp, disparity_right=dr, mode=mode, **kw)
        same = views.bokeh_views(left, right, disp, disparity_right=dr, mode=mode, apply_to=(left, right), **kw)
        np.testing.assert_allclose(same.right, plain.right, atol=1e-5)
        np.testing.assert_allclose(same.left, plain.left, atol=1e-5)
    f_kw = dict(camera=motorcycle_half.camera, density_per_m=0.2, air=(0.7, 0.7, 0.7), omega=0.3)
    a = views.fog_views(left, right, disp, disparity_right=dr, **f_kw)
    b = views.fog_views(left, right, disp, disparity_right=dr, apply_to=(left, left), **f_kw)
    np.testing.assert_array_equal(a.left, b.left)
    assert np.array_equal(a.disparity_right, b.disparity_right) and not np.allclose(a.right, b.right)
    with pytest.raises(StereofxError):
        views.fog_views(left, right, disp, disparity_right=dr, apply_to=(left,), **f_kw)


# ----------------------------------------------------------------------------- editor
def _editor_pair(d, rng, w=96, h=64, d_bg=4, d_fg=12):
    """A rectified pair that agrees exactly (integer shifts): a textured wall at ``d_bg`` px
    behind a textured square at ``d_fg`` px, and its left disparity file."""
    bg = rng.uniform(0.1, 0.8, (h, w + 32, 3)).astype(np.float32)
    fg = rng.uniform(0.1, 0.8, (h, w + 32, 3)).astype(np.float32)
    y0, y1, x0, x1 = 16, 48, 40, 70
    left = bg[:, :w].copy()
    left[y0:y1, x0:x1] = fg[y0:y1, x0:x1]
    right = bg[:, d_bg:w + d_bg].copy()
    right[y0:y1, x0 - d_fg:x1 - d_fg] = fg[y0:y1, x0:x1]
    disp = np.full((h, w), float(d_bg), np.float32)
    disp[y0:y1, x0:x1] = d_fg
    io.write_image(d / "L.png", left)
    io.write_image(d / "R.png", right)
    io.write_disparity(d / "d.pfm", disp)
    return disp


def _edit(d, out, **kw):
    from editor.session import EditSession

    s = EditSession(d / "L.png", d / "R.png", out_dir=out, disparity=d / "d.pfm", refine=None, **kw)
    s.start_depth()
    s.jobs["depth"].wait(60)
    assert s.ready, s.jobs["depth"].status()
    s.set_section("fog", {"density_per_m": 0.8, "omega": 0.3, "air": [0.85, 0.85, 0.9]}, commit=True)
    s.add_stroke({"points": [[45, 30], [65, 30]], "radius_px": 6})  # brush on the square, in the left view
    s.start_export("fog")
    s.jobs["export"].wait(120)
    assert s.jobs["export"].state == "done", s.jobs["export"].status()
    return s


def test_editor_views_both_exports_the_same_edit_on_both_views(tmp_path, rng):
    from PIL import Image

    from evaluation.consistency import consistency

    disp = _editor_pair(tmp_path, rng)
    _edit(tmp_path, tmp_path / "one")
    s = _edit(tmp_path, tmp_path / "both", views="both")
    assert sorted(s.jobs["export"].status()["result"]["files"]["views"]) == ["fog_left.png", "fog_right.png"]
    single = io.read_image(tmp_path / "one" / "fog.png")
    left = io.read_image(tmp_path / "both" / "fog_left.png")
    right = io.read_image(tmp_path / "both" / "fog_right.png")
    np.testing.assert_allclose(left, single, atol=1.5 / 255)  # the left view is the editor's usual export
    c = consistency(left, right, disp, left_input=io.read_image(tmp_path / "L.png"),
                    right_input=io.read_image(tmp_path / "R.png"))
    assert c["input_rmse"] < 0.5 and c["effect_rmse"] < 1.0  # the same fog and stroke on the same surfaces
    assert float(np.abs(right - io.read_image(tmp_path / "R.png")).max()) > 0.05  # and it is fogged
    s2 = _edit(tmp_path, tmp_path / "mpo", views="both", views_format="mpo")
    with Image.open(tmp_path / "mpo" / "fog.mpo") as im:
        assert im.n_frames == 2
    assert s2.jobs["export"].status()["result"]["files"]["views"] == ["fog.mpo"]


def test_editor_views_options_are_checked(tmp_path):
    _editor_pair(tmp_path, np.random.default_rng(0))
    r = subprocess.run([sys.executable, "-m", "stereofx.cli", "edit", str(tmp_path / "L.png"), str(tmp_path / "R.png"),
                        "--views-format", "sbs", "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "--views both" in r.stderr
    from editor.session import EditSession

    with pytest.raises(StereofxError):
        EditSession(tmp_path / "L.png", tmp_path / "R.png", out_dir=tmp_path / "o2", views="three")


def test_star_views_leaves_an_excluded_lamp_unstarred_in_both(motorcycle_half):
    from reference.highlights import find_highlights

    left, right, disp, _ = _lamp_pair(motorcycle_half)
    kw = dict(disparity_right=views.right_disparity(disp), texture="filter:4", strength=2.0, tone="none")
    on = views.star_views(left, right, disp, **kw)
    lamp = min(range(len(find_highlights(left))), key=lambda k: abs(find_highlights(left)[k].x - 120))
    off = views.star_views(left, right, disp, exclude=[lamp], **kw)
    for a, b, img in ((on.left, off.left, left), (on.right, off.right, right)):
        assert float(np.abs(a - img).max()) > 0.1  # the lamp's star is there when enabled
        assert float(np.abs(b - img).max()) < float(np.abs(a - img).max()) / 4  # and gone from both views
