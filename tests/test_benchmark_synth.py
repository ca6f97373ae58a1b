"""The error split on a real synthetic scene: physical references, noise floor, analytic fog twin."""

from __future__ import annotations

import numpy as np
import pytest

from evaluation.benchmark import available_refiners, run_benchmark


@pytest.fixture(scope="module")
def synth_scene(tmp_path_factory):
    from synth.dataset import generate_scene

    folder = tmp_path_factory.mktemp("synth") / "data" / "planes-00000"
    generate_scene(folder, family="planes", seed=0, width=64, height=48, spp=4)
    return folder


def test_error_split_on_synthetic_scene(synth_scene, tmp_path):
    from evaluation.effects import effect_jobs, error_split, gt_disparity, run_effect
    from reference.io import read_image, read_scene

    scene = read_scene(synth_scene)
    jobs = effect_jobs(scene, ["fog", "bokeh"])
    fog = [j for j in jobs if j.effect == "fog"]
    assert fog and all(j.reference_path for j in jobs)
    assert all(np.isfinite(j.noise_floor_db) for j in jobs)  # stochastic references carry their floor
    assert "analytic" in fog[0].extra_references
    # effect from ground truth vs itself: the depth part is perfect
    e_gt, notes = run_effect("fog", scene, gt_disparity(scene), fog[0].params)
    assert not [n for n in notes if "dropped" in n], notes
    ref = read_image(fog[0].reference_path)
    split = error_split(e_gt, e_gt, ref, metrics=("psnr", "ssim"))
    assert split["depth"]["psnr"] == float("inf") and split["model"] == split["total"]
    # a wrong depth costs in the depth part and usually in the total
    e_bad, _ = run_effect("fog", scene, gt_disparity(scene) * 0.5, fog[0].params)
    bad = error_split(e_bad, e_gt, ref, metrics=("psnr",))
    assert bad["depth"]["psnr"] < 40


def test_bench_on_synthetic_scene_has_every_part(synth_scene, tmp_path):
    refiners = [r for r in ("gaussian",) if r in available_refiners()]
    df = run_benchmark(synth_scene.parent, out=tmp_path, matchers=["opencv-sgbm"], refiners=refiners,
                       effects=["fog", "bokeh"], workers=0)
    eff = df[(df.kind == "effect") & (df.status == "ok")]
    fog = eff[eff.effect == "fog"]
    assert {"depth", "model", "total", "model-analytic", "total-analytic"} <= set(fog.part)
    assert np.isfinite(fog[fog.metric == "psnr"].noise_floor_db).all()
    assert "flip" not in set(fog[fog.part == "total-analytic"].metric)  # FLIP skipped for the extra reference
    bok = eff[eff.effect == "bokeh"]
    assert {"depth", "model", "total"} <= set(bok.part)
    # the model part does not depend on the refinement: identical across rows
    m = eff[(eff.part == "model") & (eff.metric == "psnr")]
    assert m.groupby(["effect", "reference"])["value"].nunique().max() == 1
    # the mask0nocc of a synthetic scene makes nonocc smaller than all
    d = df[(df.kind == "disparity") & (df.metric == "n") & (df.refiner == "none")]
    assert d[d.region == "nonocc"].value.iloc[0] < d[d.region == "all"].value.iloc[0]
