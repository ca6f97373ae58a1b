"""Standard data-set layouts (Middlebury 2001–2006 and 2014, KITTI 2012/2015), generated from
the real Motorcycle pair in each layout as distributed, read back with their scale factors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from evaluation.benchmark import describe_layouts, discover_scenes, load_scene
from evaluation.datasets import detect_layout, disparity_scale, find_scenes, read_layout_scene
from reference.errors import StereofxError
from stereofx.cli import main


def _motorcycle(width):
    """Motorcycle resized to ``width`` (area for the images, nearest for the disparity), 8-bit
    sRGB images as the data sets store them and the disparity scaled with the width."""
    import skimage.data

    left, right, disp = skimage.data.stereo_motorcycle()
    h, w = left.shape[:2]
    size = (width, round(h * width / w))
    d = np.array(disp, np.float32)
    d[~np.isfinite(d)] = np.nan
    d = cv2.resize(d, size, interpolation=cv2.INTER_NEAREST) * (width / w)
    return (cv2.resize(left, size, interpolation=cv2.INTER_AREA), cv2.resize(right, size, interpolation=cv2.INTER_AREA),
            d.astype(np.float32))


def _write_rgb(path, rgb8):
    assert cv2.imwrite(str(path), np.ascontiguousarray(rgb8[..., ::-1]))


def _encode_8bit(d, scale):
    v = np.where(np.isfinite(d), np.round(d * scale), 0)
    assert v.max() <= 255, "test disparity does not fit the 8-bit encoding"
    return v.astype(np.uint8)


def _check(scene, d, scale):
    got = scene.disparity
    assert got.shape == d.shape and got.dtype == np.float32
    known = np.isfinite(d) & (np.round(d * scale) > 0)
    assert np.isfinite(got[known]).all() and np.isnan(got[~np.isfinite(d)]).all()
    # the stored value is round(d × scale): read back within half a step of 1/scale
    assert np.abs(got[known] - d[known]).max() <= 0.5 / scale + 1e-4  # float32 rounding
    assert scene.left.dtype == np.float32 and scene.left.shape == (*d.shape, 3)


@pytest.fixture(scope="module")
def layouts(tmp_path_factory):
    root = tmp_path_factory.mktemp("layouts")
    made = {}
    # Middlebury 2014: im0/im1, calib.txt, disp0.pfm
    from reference.data import write_motorcycle

    mb14 = root / "mb2014" / "Motorcycle-perfect"
    write_motorcycle(mb14)
    (mb14 / "disp0GT.pfm").rename(mb14 / "disp0.pfm")
    made["middlebury-2014"] = mb14
    # Middlebury 2001–2006: (folder, width, left name, right name, ground-truth name, scale)
    old_layouts = (("2001", "mb2001/sawtooth", 185, "im2.ppm", "im6.ppm", "disp2.pgm", 8),
                   ("tsukuba", "mb2001/tsukuba", 185, "im2.ppm", "im6.ppm", "truedisp.row3.col3.pgm", 16),
                   ("2003", "mb2003/teddy", 450, "im2.png", "im6.png", "disp2.png", 4),  # quarter size
                   ("2006", "mb2006/Aloe", 463, "view1.png", "view5.png", "disp1.png", 3),  # third size
                   ("2006-half", "mb2006/Baby1", 700, "view1.png", "view5.png", "disp1.png", 2))
    for key, folder, width, left_name, right_name, gt_name, scale in old_layouts:
        left, right, d = _motorcycle(width)
        if scale == 2:
            d = np.minimum(d, 127.0)  # 8 bits at × 2
        f = root / folder
        f.mkdir(parents=True)
        _write_rgb(f / left_name, left)
        _write_rgb(f / right_name, right)
        cv2.imwrite(str(f / gt_name), _encode_8bit(d, scale))
        if key == "2006":
            (f / "dmin.txt").write_text("240\n")
        made[key] = (f, d, float(scale))
    # KITTI 2012 / 2015: 16-bit disparity × 256, projection matrices
    left, right, d = _motorcycle(200)
    fx, tx = 721.5, 0.54
    for name, sub in (("kitti-2012", ("colored_0", "colored_1", "disp_occ", "disp_noc", "calib")),
                      ("kitti-2015", ("image_2", "image_3", "disp_occ_0", "disp_noc_0", "calib_cam_to_cam"))):
        t = root / name / "training"
        for s in sub:
            (t / s).mkdir(parents=True)
        for frame in ("000000", "000001"):
            _write_rgb(t / sub[0] / f"{frame}_10.png", left)
            _write_rgb(t / sub[1] / f"{frame}_10.png", right)
            occ = np.where(np.isfinite(d), np.round(d * 256), 0).astype(np.uint16)
            noc = occ.copy()
            noc[:, :20] = 0  # the left border is occluded
            cv2.imwrite(str(t / sub[2] / f"{frame}_10.png"), occ)
            cv2.imwrite(str(t / sub[3] / f"{frame}_10.png"), noc)
            p2 = [fx, 0, 100.0, 45.0 * fx, 0, fx, 60.0, 0.2, 0, 0, 1, 0.003]
            p3 = [fx, 0, 100.0, 45.0 * fx - tx * fx, 0, fx, 60.0, 0.2, 0, 0, 1, 0.003]
            row = lambda v: " ".join(f"{x:.6e}" for x in v)  # noqa: E731
            if name == "kitti-2012":
                text = "".join(f"P{k}: {row(v)}\n" for k, v in enumerate([p2, p3, p2, p3]))
            else:
                text = f"calib_time: 09-Jan-2012 13:57:47\nP_rect_02: {row(p2)}\nP_rect_03: {row(p3)}\n"
            (t / sub[4] / f"{frame}.txt").write_text(text)
        made[name] = (t, d, 256.0, fx, tx)
    return root, made


def test_middlebury_2001_to_2006_with_scale_factors(layouts):
    _, made = layouts
    for key, layout in (("2001", "middlebury-2001-2003"), ("tsukuba", "middlebury-2001-2003"),
                        ("2003", "middlebury-2001-2003"), ("2006", "middlebury-2005-2006"),
                        ("2006-half", "middlebury-2005-2006")):
        folder, d, scale = made[key]
        assert detect_layout(folder) == layout, key
        gt = next(folder.glob("*disp*")) if key != "tsukuba" else folder / "truedisp.row3.col3.pgm"
        assert disparity_scale(folder, layout, d.shape[1], gt) == scale, key
        s = read_layout_scene(folder, layout)
        _check(s, d, scale)
        assert s.meta["disparity_scale"] == scale and s.calib["ndisp"] == int(np.ceil(255 / scale))
    # dmin.txt (at full size) becomes the camera's doffs at this size
    s = read_layout_scene(made["2006"][0], "middlebury-2005-2006")
    assert s.camera.doffs == pytest.approx(80.0)


def test_dispscale_file_overrides_the_layout_factor(layouts, tmp_path):
    import shutil

    folder, d, _ = layouts[1]["2003"]
    f = tmp_path / "teddy"
    shutil.copytree(folder, f)
    cv2.imwrite(str(f / "disp2.png"), _encode_8bit(d, 2))
    (f / "dispscale.txt").write_text("2\n")
    _check(read_layout_scene(f, "middlebury-2001-2003"), d, 2.0)
    (f / "dispscale.txt").write_text("zero\n")
    with pytest.raises(StereofxError, match="one number"):
        read_layout_scene(f, "middlebury-2001-2003")


def test_middlebury_2014_and_kitti(layouts):
    root, made = layouts
    assert detect_layout(made["middlebury-2014"]) == "middlebury-2014"
    s = read_layout_scene(made["middlebury-2014"], "middlebury-2014")
    assert s.disparity is not None and s.camera.focal_px == pytest.approx(994.978)
    for layout in ("kitti-2012", "kitti-2015"):
        t, d, _, fx, tx = made[layout]
        assert detect_layout(t) == layout
        found = find_scenes(t.parent)
        assert [(f.dataset, f.name, f.layout) for f in found] == [(layout, "000000_10", layout),
                                                                   (layout, "000001_10", layout)]
        s = read_layout_scene(t, layout, "000001")
        known = np.isfinite(d)
        assert np.abs(s.disparity[known] - d[known]).max() <= 1 / 512 + 1e-6
        assert np.isnan(s.disparity[~known]).all()
        assert s.camera.focal_px == pytest.approx(fx) and s.camera.baseline_m == pytest.approx(tx)
        assert s.camera.cx == pytest.approx(100.0) and s.camera.cy == pytest.approx(60.0)
        # disp_noc → the occlusion mask: 255 non-occluded, 128 occluded but known
        assert (s.mask_nocc[:, :20][known[:, :20]] == 128).all()
        assert (s.mask_nocc[:, 20:][known[:, 20:]] == 255).all()


def test_discovery_names_every_layout(layouts):
    root, _ = layouts
    refs = discover_scenes([root / n for n in ("mb2001", "mb2003", "mb2006", "mb2014", "kitti-2012", "kitti-2015")])
    got = {(r.dataset, r.name): r.layout for r in refs}
    assert got[("mb2001", "sawtooth")] == got[("mb2001", "tsukuba")] == "middlebury-2001-2003"
    assert got[("mb2006", "Aloe")] == "middlebury-2005-2006"
    assert got[("mb2014", "Motorcycle-perfect")] == "middlebury-2014"
    assert got[("kitti-2015", "000000_10")] == "kitti-2015"
    lines = describe_layouts(refs)
    assert any(ln.startswith("kitti-2012: 2 scene(s) in layout kitti-2012") for ln in lines)
    assert any("mb2006: 2 scene(s) in layout middlebury-2005-2006" in ln for ln in lines)
    # the runner loads every layout, resized by its scale with the disparity scaled too
    r = next(r for r in refs if r.name == "teddy")
    import dataclasses

    half = load_scene(dataclasses.replace(r, scale=0.5))
    full = load_scene(r)
    assert half.left.shape[1] == 225
    assert np.nanmax(half.disparity) == pytest.approx(np.nanmax(full.disparity) * 0.5, rel=0.02)


def test_bench_data_says_which_layout(layouts, tmp_path, capsys):
    root, made = layouts
    out = tmp_path / "out"
    rc = main(["bench", "--data", str(made["kitti-2015"][0]), str(made["2003"][0]), "--matchers", "opencv-sgbm",
               "--methods", "gaussian", "--effects", "fog", "--workers", "0", "--out", str(out), "--no-report"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "recognised kitti-2015: 2 scene(s) in layout kitti-2015" in err
    assert "in layout middlebury-2001-2003" in err
    assert "bench: estimate:" in err and "the benchmark took" in err
    from evaluation.benchmark import read_table

    df = read_table(out)
    ok = df[(df.kind == "disparity") & (df.status == "ok") & (df.metric == "total_bad-2") & (df.region == "nonocc")]
    assert set(ok.scene) == {"000000_10", "000001_10", "teddy"}
    with pytest.raises(StereofxError, match="no scene folders found"):
        discover_scenes(tmp_path / "out" / "cache")
