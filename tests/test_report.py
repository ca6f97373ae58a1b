"""The HTML report: one self-contained page with rankings, plots, tables and image grids."""

from __future__ import annotations

import re

import numpy as np
import pytest

from evaluation.benchmark import available_refiners, run_benchmark
from evaluation.report import disparity_png, image_png, machine_text, write_report


@pytest.fixture(scope="module")
def bench_out(tmp_path_factory):
    from conftest import make_planes_pair
    from reference.camera import StereoCamera
    from reference.io import write_scene

    root = tmp_path_factory.mktemp("rep")
    left, right, disp, occ = make_planes_pair(width=80, height=56)
    cam = StereoCamera(focal_px=100.0, baseline_m=0.1, cx=39.5, cy=27.5, width=80, height=56)
    write_scene(root / "data" / "planes", left=left, right=right, camera=cam, ndisp=16, disparity=disp,
                mask_nocc=np.where(occ, 128, 255).astype(np.uint8))
    refiners = [r for r in ("gaussian", "scanline") if r in available_refiners()]
    run_benchmark(root / "data", out=root / "out", matchers=["opencv-sgbm"], refiners=refiners, workers=0)
    return root / "out", refiners


def test_report_is_one_self_contained_page(bench_out):
    out, refiners = bench_out
    path = write_report(out, perf_markdown="| stage | ours |\n|---|---|\n| match | sgm |")
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!doctype html>") and text.rstrip().endswith("</html>")
    # nothing fetched from elsewhere: every image is embedded
    srcs = re.findall(r"src='([^']*)'", text) + re.findall(r'src="([^"]*)"', text)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "<link" not in text and "<script" not in text
    for section in ("Rankings", "thesis' claims", "Effect error split", "Disparity metrics", "Image grids", "Timings",
                    "Skipped and failed", "How to read this page", "Speed against peers"):
        assert section in text
    # the image grid shows ground truth, the raw disparity and every refinement
    grid = text[text.index("Image grids"):]
    assert "ground truth" in grid and "none (raw)" in grid
    for r in refiners:
        assert f"<th>{r}</th>" in grid
    assert grid.count("<img") >= 2 * (len(refiners) + 1)


def test_report_from_table_with_failures(bench_out, tmp_path):
    import shutil

    import pandas as pd

    from evaluation.benchmark import COLUMNS, read_table

    out, _ = bench_out
    dst = tmp_path / "copy"
    shutil.copytree(out, dst)
    df = read_table(dst)
    extra = pd.DataFrame([{c: "" for c in COLUMNS} | dict(kind="effect", dataset="data", scene="planes",
                                                          matcher="opencv-sgbm", refiner="gaussian", effect="star",
                                                          metric="error", value=np.nan, noise_floor_db=np.nan,
                                                          status="error", note="star failed: boom")])
    text = write_report(dst, table=pd.concat([df, extra], ignore_index=True)).read_text()
    assert "star failed: boom" in text


def test_thumbnails_and_machine():
    d = np.array([[1.0, np.nan], [3.0, 4.0]], np.float32)
    png = disparity_png(d, vmin=0, vmax=4)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    import cv2

    a = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert a.shape[:2] == (2, 2) and (a[0, 1] == 0).all()  # invalid = black
    big = image_png(np.full((100, 500, 3), 0.5, np.float32), width=100)
    b = cv2.imdecode(np.frombuffer(big, np.uint8), cv2.IMREAD_COLOR)
    assert b.shape[:2] == (20, 100)
    assert abs(int(b[5, 5, 0]) - round(255 * 0.7354)) <= 1  # linear 0.5 shown as sRGB
    assert "×" in machine_text()
