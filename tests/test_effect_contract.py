"""One effect contract (issue 20): every registered (effect, model) takes the same inputs and
returns an :class:`EffectResult`; each parameter's bounds live in one params dataclass, which the
command line reads, and each default is written once, in the effect module's table that both the
dataclass and the effect function read (checked on their source). (That evaluation, study and synth
reach the effects only through the registry is an import rule: tests/test_architecture.py.)"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import textwrap
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from reference.camera import StereoCamera
from reference.effects import MODELS, EffectResult, depth_free_blur_px, model_of, render
from reference.errors import StereofxError
from reference.params import (DEFAULT_REFINE, BokehParams, FogParams, PhysicalFogParams, PhysicalStarParams,
                              StarParams, default_of, params_from_dict, params_to_dict)

H, W = 48, 64


@pytest.fixture(scope="module")
def tiny():
    """A 64×48 frame: textured surfaces from 4 to 20 m, sky rows, two small clipped lamps at 3 m
    (small enough for the energy star's lamp rule, radius under 3 % of the width)."""
    rng = np.random.default_rng(1)
    img = rng.uniform(0.05, 0.3, (H, W, 3)).astype(np.float32)
    depth = np.linspace(4, 20, H * W, dtype=np.float32).reshape(H, W)
    depth[:3] = np.inf
    for (y, x), s in zip(((10, 10), (30, 40)), (3, 2)):
        img[y:y + s, x:x + s] = 1.0
        depth[y:y + s, x:x + s] = 3.0
    cam = StereoCamera(focal_px=800.0, baseline_m=0.1, cx=W / 2, cy=H / 2, width=W, height=H, sensor_width_mm=6.0)
    alpha = (depth < 6).astype(np.float32)
    return img, depth, cam, alpha


@pytest.mark.parametrize("key", sorted(MODELS), ids=lambda k: "-".join(k))
def test_every_model_returns_the_contract(tiny, key):
    img, depth, cam, alpha = tiny
    effect, model = key
    out = render(effect, img, depth, model=model, camera=cam, rng=0, alpha=alpha)
    assert isinstance(out, EffectResult)
    assert out.image.dtype == np.float32 and out.image.shape == img.shape
    assert np.isfinite(out.image).all() and out.image.min() >= 0
    assert isinstance(out.info, Mapping) and out.info["effect"] == effect and out.info["model"] == model
    with pytest.raises(TypeError):
        out.info["x"] = 1  # read-only
    assert not np.array_equal(out.image, img)  # every model changes this frame
    # the model is also found from the params' class (models sharing the thesis' class are named)
    p = model_of(effect, model).params()
    if model == "thesis" or type(p) is not model_of(effect, "thesis").params:
        assert render(effect, img, depth, camera=cam, params=p, rng=0, alpha=alpha).info["model"] == model


def test_same_inputs_same_pixels_and_rng(tiny):
    img, depth, cam, alpha = tiny
    p = StarParams(variations=3)
    a = render("star", img, depth, camera=cam, params=p, rng=5).image
    b = render("star", img, depth, camera=cam, params=p, rng=5).image
    c = render("star", img, depth, camera=cam, params=p, rng=np.random.default_rng(5)).image
    assert np.array_equal(a, b) and c.shape == a.shape
    with pytest.raises(StereofxError, match="rng"):
        render("star", img, depth, camera=cam, rng="five")


def test_registry_equals_the_effect_functions_at_their_defaults(tiny):
    # the params' defaults are the functions' defaults: the registry adds no behaviour of its own
    from reference.bokeh import render_bokeh
    from reference.fog import fog, physical_fog
    from reference.star import star
    from reference.star_physical import default_psf_size, physical_star

    img, depth, cam, alpha = tiny
    disp = cam.disparity(depth)
    assert np.array_equal(render("fog", img, depth, camera=cam).image, fog(img, depth, camera=cam))
    assert np.array_equal(render("fog", img, depth, model="physical", camera=cam).image,
                          physical_fog(img, depth, camera=cam))
    f = default_of(BokehParams, "f_number")
    assert np.array_equal(render("bokeh", img, depth, camera=cam, alpha=alpha, rng=2).image,
                          render_bokeh(img, depth, f_number=f, camera=cam, alpha=alpha, seed=2).image)
    assert np.array_equal(render("star", img, depth, camera=cam, rng=0).image, star(img, disp))
    assert np.array_equal(render("star", img, depth, model="physical", camera=cam).image,
                          physical_star(img, depth=depth, camera=cam, psf_size=default_psf_size(W)))


# ----------------------------------------------------------------------------- each default written once
#: every function a params class' fields reach on the registry's way (``module:qualname``; a class
#: means its ``__init__``), with the fields it takes under another name (field → parameter)
PARAMS_FUNCTIONS = {
    FogParams: ["reference.fog.model:fog", "reference.fog.model:FogRenderer", "reference.fog.model:FogRenderer.render",
                "reference.fog.model:FogRenderer.render_srgb8", "reference.fog.model:FogRenderer.transmittance",
                "reference.fog.model:path_length"],
    PhysicalFogParams: ["reference.fog.physical:physical_fog", "reference.fog.physical:prepare_physical_fog",
                        "reference.fog.physical:PhysicalFogScene.render", "reference.fog.physical:estimate_lighting",
                        "reference.fog.physical:lamps_from_image"],
    BokehParams: ["reference.bokeh:render_bokeh", "reference.bokeh:bokeh",
                  "reference.bokeh.partial_occlusion:layered_bokeh", "reference.bokeh.coc:signed_coc_px",
                  "reference.bokeh.coc:f_number_for_max_blur", "reference.bokeh.coc:focus_depth",
                  "reference.bokeh:lens_from_camera",
                  ("reference.highlights:restore_highlights", {"highlight_strength": "strength"})],
    StarParams: ["reference.star:star", "reference.star:render_stars", "reference.star:get_texture",
                 "reference.star:tone_map", "reference.highlights:estimate_luminance"],
    PhysicalStarParams: ["reference.star_physical:physical_star", "reference.star_physical:physical_psf",
                         ("reference.highlights_energy.energy:estimate_energy", {"recovery": "method"}),
                         "reference.star:tone_map"],
}
#: deliberate differences between a field and the function parameter of its name, (params class,
#: field, function) → (the field's default, the parameter's default, why)
DIFFERENT = {
    ("BokehParams", "highlights", "render_bokeh"): (
        "thesis", True, "a choice of BOKEH_HIGHLIGHTS, the params' own; render_bokeh's bool switches its scatter's "
        "own thesis restoration (5.32), True being 'thesis' (any other choice restores first, then passes False)"),
    ("BokehParams", "highlights", "bokeh"): ("thesis", True, "as render_bokeh"),
    ("BokehParams", "highlights", "restore_highlights"): (
        "thesis", None, "another thing of the same name: the detected highlights to restore (None: detect them)"),
    ("PhysicalStarParams", "tone", "tone_map"): (
        "none", "clip", "the physical star stays linear HDR; tone_map's default is the thesis star's clip"),
}
#: function parameters whose ``None`` is resolved to the field's default inside (not a second value),
#: by (function or the class of its methods, parameter)
NONE_MEANS_THE_DEFAULT = {
    ("FogRenderer", "distance"): "a prepared renderer's frame: its own, FogParams.distance at construction",
    ("FogRenderer", "sky_distance_m"): "a prepared renderer's frame: its own",
    ("FogRenderer", "gamma_space"): "a prepared renderer's frame: its own",
    ("physical_fog", "visibility_m"): "PHYSICAL_DEFAULTS' visibility unless density_per_m is given instead",
    ("PhysicalFogScene", "visibility_m"): "as physical_fog",
}


def _func(spec: str):
    import importlib

    module, qualname = spec.split(":")
    obj = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    func = obj.__init__ if inspect.isclass(obj) else obj
    return func, func.__module__  # where its source is, and the names it reads


def _pairs(cls):
    for entry in PARAMS_FUNCTIONS[cls]:
        spec, renamed = entry if isinstance(entry, tuple) else (entry, {})
        yield spec, renamed


@functools.lru_cache(maxsize=None)
def _module_tree(module: str) -> ast.Module:
    import importlib

    return ast.parse(Path(importlib.import_module(module).__file__).read_text(encoding="utf-8"))


def _defaults_in_source(func) -> dict:
    """Parameter → the AST node of its default, parsed from the function's own source."""
    fn = ast.parse(textwrap.dedent(inspect.getsource(func))).body[0]
    a = fn.args
    positional = a.posonlyargs + a.args
    out = dict(zip((p.arg for p in positional[len(positional) - len(a.defaults):]), a.defaults))
    out.update({p.arg: d for p, d in zip(a.kwonlyargs, a.kw_defaults) if d is not None})
    return out


def _field_defaults_in_params_source(cls) -> dict:
    """Field → the AST node of its default, parsed from reference/params.py."""
    (node,) = [n for n in _module_tree("reference.params").body if isinstance(n, ast.ClassDef) and n.name == cls.__name__]
    return {s.target.id: s.value for s in node.body if isinstance(s, ast.AnnAssign) and s.value is not None}


def _definition(module: str, name: str):
    """``(module, name, node)``: where ``name`` of ``module`` is assigned, through ``from … import … as``."""
    import importlib

    for node in _module_tree(module).body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return module, name, node.value
        if isinstance(node, ast.ImportFrom):
            for alias in node.names:
                if (alias.asname or alias.name) == name:
                    package = importlib.import_module(module).__package__
                    source = importlib.util.resolve_name("." * node.level + (node.module or ""), package)
                    return _definition(source, alias.name)
    raise AssertionError(f"{name} is not assigned at module level in {module}")


def _reads_a_table(node) -> bool:
    """A default that reads a module's table (``DEFAULTS["x"]``, ``tuple(_FOG["air"])``) or named constant."""
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "tuple" and node.args:
        return _reads_a_table(node.args[0])
    return isinstance(node, ast.Name) or (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name)
                                          and isinstance(node.slice, ast.Constant))


def _home(module: str, node):
    """Where the value of default ``node`` (in ``module``) is written: follows table entries and imports to
    the one literal, ``(module, table, key)`` or ``(module, constant)``."""
    if isinstance(node, ast.Call):
        return _home(module, node.args[0])
    if isinstance(node, ast.Name):
        mod, name, value = _definition(module, node.id)
        return _home(mod, value) if _reads_a_table(value) else (mod, name)
    mod, table, value = _definition(module, node.value.id)
    assert isinstance(value, ast.Dict), f"{mod}.{table} is not a table"
    key = node.slice.value
    (entry,) = [v for k, v in zip(value.keys, value.values) if isinstance(k, ast.Constant) and k.value == key]
    return _home(mod, entry) if _reads_a_table(entry) else (mod, table, key)


def _is_none(node) -> bool:
    return isinstance(node, ast.Constant) and node.value is None


def _shared(cls, func, renamed):
    names = {f.name for f in dataclasses.fields(cls)}
    params = inspect.signature(func).parameters
    return {field: renamed.get(field, field) for field in names if renamed.get(field, field) in params}


@pytest.mark.parametrize("cls", list(PARAMS_FUNCTIONS), ids=lambda c: c.__name__)
def test_each_shared_default_is_written_once_in_its_effect_modules_table(cls):
    # by the source: for every field a params class shares with a function it reaches, neither the
    # dataclass' default nor the signature's is a literal (None, "not given", excepted); each reads
    # a table, and every side leads, through tables and imports, to the same one literal
    fields = _field_defaults_in_params_source(cls)
    for spec, renamed in _pairs(cls):
        func, module = _func(spec)
        shared = _shared(cls, func, renamed)
        assert shared, f"{spec} shares no field with {cls.__name__}: a stale entry"
        in_source = _defaults_in_source(func)
        name = spec.split(":")[1]
        for field, param in shared.items():
            ours, theirs = fields[field], in_source.get(param)
            if theirs is None:  # a required parameter (render_bokeh's f_number): the params' default is the one
                continue
            different = (cls.__name__, field, name) in DIFFERENT
            for where, node in ((f"{cls.__name__}.{field}", ours), (f"{name}({param}=…)", theirs)):
                if not _is_none(node) and not (different and node is ours):
                    assert _reads_a_table(node), f"{where} defaults to the literal {ast.unparse(node)}"
            if _is_none(ours) or _is_none(theirs) or different:
                continue
            ours_at, theirs_at = _home("reference.params", ours), _home(module, theirs)
            assert ours_at == theirs_at, f"{cls.__name__}.{field} is written at {ours_at}, {name}'s {param} at {theirs_at}"


@pytest.mark.parametrize("cls", list(PARAMS_FUNCTIONS), ids=lambda c: c.__name__)
def test_the_params_and_their_functions_agree_on_each_default_at_run_time(cls):
    params = cls()
    for spec, renamed in _pairs(cls):
        func, _ = _func(spec)
        name = spec.split(":")[1]
        sig = inspect.signature(func).parameters
        for field, param in _shared(cls, func, renamed).items():
            want, got = getattr(params, field), sig[param].default
            if got is inspect.Parameter.empty:
                continue
            if (cls.__name__, field, name) in DIFFERENT:
                field_default, param_default, _ = DIFFERENT[cls.__name__, field, name]
                assert (want, got) == (field_default, param_default), (cls.__name__, field, spec)
            elif got is None and want is not None:
                assert {(name, param), (name.split(".")[0], param)} & set(NONE_MEANS_THE_DEFAULT), (
                    cls.__name__, field, spec)
            else:
                assert want == (tuple(got) if isinstance(got, (list, tuple)) else got), (cls.__name__, field, spec)
    # the listed exceptions are still live (a stale entry would document nothing)
    for (cls_name, field, name) in DIFFERENT:
        if cls_name == cls.__name__:
            assert any(spec.endswith(":" + name) for spec, _ in _pairs(cls)), (cls_name, field, name)


def test_the_physical_fog_reads_none_as_its_tables_visibility():
    # physical_fog's visibility_m=None (density may be given instead) is PHYSICAL_DEFAULTS' visibility
    from reference.fog.physical import PHYSICAL_DEFAULTS, physical_fog

    assert inspect.signature(physical_fog).parameters["visibility_m"].default is None
    assert PhysicalFogParams().visibility_m == PHYSICAL_DEFAULTS["visibility_m"]


def _parsed(command: str) -> argparse.Namespace:
    import importlib

    module = importlib.import_module(f"reference.cli.{command}")
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser.parse_args(["L.png", "R.png", "-o", "out.png"])  # no options: every default


def test_the_command_line_defaults_are_the_params_defaults():
    fog = _parsed("fog")
    p = FogParams()
    assert fog.density == p.density_per_m and fog.omega == p.omega and fog.distance == p.distance
    assert tuple(float(v) for v in fog.air.split(",")) == p.air and fog.sky_distance == p.sky_distance_m
    assert fog.refine == DEFAULT_REFINE["fog"]
    bokeh = _parsed("bokeh")
    b = BokehParams()
    assert (bokeh.aperture, bokeh.swirl, bokeh.highlight_strength, bokeh.occlusion) == (
        b.aperture, b.swirl, b.highlight_strength, b.occlusion)
    from reference.cli import bokeh as bokeh_cli

    assert bokeh_cli.DEFAULT_F_NUMBER == b.f_number and bokeh_cli.DEFAULT_REFINE == DEFAULT_REFINE["bokeh"]
    star = _parsed("star")
    s = StarParams()
    assert (star.strength, star.variations, star.tone, star.fallback, star.luminance) == (
        s.strength, s.variations, s.tone, s.fallback, s.luminance)
    assert star.rotation == PhysicalStarParams().rotation_deg and star.refine == DEFAULT_REFINE["star"]
    # a switch can only turn its field away from the default: untyped, it must leave the default
    assert fog.gamma_space == p.gamma_space and star.gamma_space == s.gamma_space
    assert (not bokeh.no_hidden, bokeh.gamma_space, bokeh.thesis_coc) == (b.hidden, b.gamma_space, b.thesis_form)


#: effect-command options whose destination is a params field under another name
_OPTION_FIELDS = {"density": "density_per_m", "sky_distance": "sky_distance_m", "sigma": "sigma_px",
                  "rotation": "rotation_deg", "height_falloff": "height_falloff_per_m", "thesis_coc": "thesis_form",
                  "focus_distance_m": "focus_depth_m"}


@pytest.mark.parametrize("command, classes", [("fog", (FogParams, PhysicalFogParams)), ("bokeh", (BokehParams,)),
                                              ("star", (StarParams, PhysicalStarParams))])
def test_the_effect_commands_write_no_default_of_a_params_field(command, classes):
    # by the source of reference/cli/<command>.py: an option that sets a params field defaults to
    # None (the params decide) or to a value read from the dataclass (default_of), never a literal
    fields = {f.name for cls in classes for f in dataclasses.fields(cls)}
    tree = _module_tree(f"reference.cli.{command}")
    checked = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add_argument"):
            continue
        longs = [a.value for a in node.args if isinstance(a, ast.Constant) and str(a.value).startswith("--")]
        kw = {k.arg: k.value for k in node.keywords}
        dest = kw["dest"].value if "dest" in kw else longs[0][2:].replace("-", "_") if longs else None
        if _OPTION_FIELDS.get(dest, dest) not in fields or "default" not in kw:
            continue
        checked.append(dest)
        try:
            value = ast.literal_eval(kw["default"])
        except ValueError:  # not a literal: read from somewhere
            continue
        assert value is None, f"{command} {longs[0]} writes the default {value!r} of a params field"
    assert len(checked) >= 4, checked


def test_the_bokeh_f_number_default_is_written_once():
    # the literal lives in reference/params.py; the library, synth's scenes, evaluation, study and
    # the editor read BokehParams (benchmark scripts may state their own run's lens)
    from test_architecture import ROOT, _sources

    pattern = ('"f_number": 2.0', "F_NUMBER = 2.0", "f_number = 2.0", "f_number: float = 2.0")
    found = [str(p.relative_to(ROOT)) for p in _sources()
             if p.relative_to(ROOT).parts[0] in ("reference", "synth", "evaluation", "study", "editor")
             and any(t in p.read_text(encoding="utf-8") for t in pattern)]
    assert found == ["reference/params.py"], found


@pytest.mark.parametrize("cls, kw, field", [
    (FogParams, {"density_per_m": -1.0}, "density_per_m"), (FogParams, {"distance": "x"}, "distance"),
    (FogParams, {"air": (1, 2)}, "air"), (FogParams, {"sky_distance_m": 0.0}, "sky_distance_m"),
    (PhysicalFogParams, {"visibility_m": 0.0}, "visibility_m"), (PhysicalFogParams, {"sun": (95, 0)}, "sun"),
    (PhysicalFogParams, {"albedo": 1.5}, "albedo"), (PhysicalFogParams, {"sky_radiance": (1, 2)}, "sky_radiance"),
    (BokehParams, {"f_number": 0.3}, "f_number"), (BokehParams, {"f_number": float("nan")}, "f_number"),
    (BokehParams, {"highlights": "bright"}, "highlights"), (BokehParams, {"focus_point": (1,)}, "focus_point"),
    (StarParams, {"variations": 65}, "variations"), (StarParams, {"strength": -1.0}, "strength"),
    (StarParams, {"tone": "hdr"}, "tone"), (PhysicalStarParams, {"blades": 2}, "blades"),
    (PhysicalStarParams, {"psf_size": 1}, "psf_size")])
def test_a_bad_value_is_one_line_naming_the_field(cls, kw, field):
    with pytest.raises(StereofxError) as exc:
        cls(**kw)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"{cls.__name__}.{field} must be"), msg


def test_the_params_are_frozen_and_read_plain_data():
    p = BokehParams(f_number=4)
    assert p.f_number == 4.0 and isinstance(p.f_number, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.f_number = 2.0
    q, unknown = params_from_dict(FogParams, {"density_per_m": 0.2, "air": [0.7, 0.8, 0.9], "albedo": 0.9})
    assert q == FogParams(density_per_m=0.2, air=(0.7, 0.8, 0.9)) and unknown == ["albedo"]


def test_wrong_params_or_names_are_refused(tiny):
    img, depth, cam, _ = tiny
    with pytest.raises(StereofxError, match="takes PhysicalFogParams, got FogParams"):
        render("fog", img, depth, model="physical", camera=cam, params=FogParams())
    with pytest.raises(StereofxError, match="choose from thesis, physical"):
        render("fog", img, depth, model="mist")
    with pytest.raises(StereofxError, match="unknown effect"):
        render("haze", img, depth)
    with pytest.raises(StereofxError, match="needs metric depth"):
        render("fog", img, depth, model="physical")
    with pytest.raises(StereofxError, match="matte"):
        render("bokeh", img, depth, model="layered", camera=cam)
    with pytest.raises(StereofxError, match="depth is"):
        render("fog", img, depth[:-1])


def test_the_depth_free_blur_grows_as_the_lens_opens(tiny):
    _, depth, cam, alpha = tiny
    wide = depth_free_blur_px(depth, camera=cam, params=BokehParams(f_number=1.0), alpha=alpha)
    narrow = depth_free_blur_px(depth, camera=cam, params=BokehParams(f_number=8.0), alpha=alpha)
    assert wide > narrow > 0 and wide == pytest.approx(8 * narrow, rel=1e-4)  # CoC ∝ 1/N
    assert depth_free_blur_px(depth, camera=cam, alpha=np.ones_like(alpha)) == 0.0  # no background


def test_the_command_line_reports_a_params_check_by_its_option(tmp_path, capsys, planes_pair):
    from reference import io
    from stereofx.cli import main

    left, right, disp, _ = planes_pair
    io.write_image(tmp_path / "im0.png", left)
    io.write_image(tmp_path / "im1.png", right)
    io.write_disparity(tmp_path / "d.pfm", disp)
    out = tmp_path / "out.png"
    code = main(["star", str(tmp_path / "im0.png"), str(tmp_path / "im1.png"), "-o", str(out), "--uncalibrated",
                 "--disparity", str(tmp_path / "d.pfm"), "--variations", "99", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and not out.exists() and len(err) == 1
    assert "--variations must be an integer in [0, 64], got 99" in err[0]


# ----------------------------------------------------------------------------- refinement registry
def test_each_refinement_lists_exactly_the_options_its_function_takes():
    from reference.refine import REFINERS, _implementation, options_of

    for name in REFINERS:
        params = inspect.signature(_implementation(name)).parameters
        assert not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()), name
        assert set(options_of(name)) == set(params) - {"disparity", "image"}, name


def test_a_refinement_refuses_an_option_it_does_not_list():
    from reference.refine import refine

    d = np.array([[2, np.nan, np.nan, 7]], np.float32)
    img = np.ones((1, 4, 3), np.float32)
    with pytest.raises(StereofxError, match="has no option 'sigma'; valid options: .*alpha"):
        refine(d, img, method="scanline", sigma=2.0)
    # a shared extra the strategy has no use for is ignored
    assert np.array_equal(refine(d, img, method="scanline", alpha=np.ones((1, 4), np.float32)),
                          refine(d, img, method="scanline"))


def test_each_fog_baseline_lists_exactly_the_options_its_function_takes():
    from reference.baselines.fog import BASELINES, OPTIONS, baseline

    for name, func in BASELINES.items():
        assert list(OPTIONS[name]) == [p for p in inspect.signature(func).parameters if p != "image"], name
    with pytest.raises(StereofxError, match="has no option"):
        baseline(np.ones((4, 4, 3), np.float32), method="uniform", top=0.5)


@pytest.mark.parametrize("params", [
    FogParams(), FogParams(density_per_m=0.4, air=(0.6, 0.7, 0.9), sky_distance_m=500.0, distance="z",
                           height_fog={"falloff_per_m": 0.5, "camera_height_m": 1.6}),
    PhysicalFogParams(), PhysicalFogParams(visibility_m=80.0, sun=(30.0, -20.0), sky_radiance=(1.0, 1.1, 1.3)),
    BokehParams(), BokehParams(f_number=1.4, focus_point=(10.0, 20.0), aperture="blades:6", highlights="energy",
                               cat_eye={"offset_per_tan_theta": 0.3}),
    StarParams(), StarParams(texture="filter:4", strength=3.0, variations=2, tone="none"),
    PhysicalStarParams(), PhysicalStarParams(f_number=8.0, blades=5, psf_size=31)], ids=lambda p: type(p).__name__)
def test_params_survive_a_json_round_trip(params):
    import json

    text = json.dumps(params_to_dict(params), allow_nan=False)  # plain data: no NaN/Infinity tokens
    back, unknown = params_from_dict(type(params), json.loads(text))
    assert back == params and unknown == []


def test_params_refuse_to_serialise_an_array():
    with pytest.raises(StereofxError, match="StarParams.texture holds a ndarray"):
        params_to_dict(StarParams(texture=np.ones((3, 3), np.float32)))


def test_the_realism_variants_are_params_fields(tiny):
    # the realism studies' model variants (issue 20) are params of the registry, each passed through
    from reference.bokeh.partial_occlusion import layered_bokeh
    from reference.fog import physical_fog
    from reference.star_physical import default_psf_size, physical_star

    img, depth, cam, alpha = tiny
    lit = img.copy()
    lit[20:23, 30:33] = 1.0  # a clipped lamp for the star
    p = PhysicalFogParams(solver="diffusion", scattering_orders=2, lamp_multiple="absorption",
                          lights=[{"position_m": (0.5, 4.0, 1.5), "intensity": (2.0, 2.0, 1.5)}])
    assert np.array_equal(render("fog", img, depth, camera=cam, params=p).image,
                          physical_fog(img, depth, camera=cam, solver="diffusion", scattering_orders=2,
                                       lamp_multiple="absorption", lights=[dict(p.lights[0])]))
    box = PhysicalFogParams(medium_box_m=[[-20, -1, -5], [20, 80, 30]], ground_extent_m=[[-20, 0], [20, 60]])
    assert box.medium_box_m == ((-20.0, -1.0, -5.0), (20.0, 80.0, 30.0)) and box.ground_extent_m[1] == (20.0, 60.0)
    assert np.array_equal(render("fog", img, depth, camera=cam, params=box).image,
                          physical_fog(img, depth, camera=cam, medium_box_m=box.medium_box_m,
                                       ground_extent_m=box.ground_extent_m))
    for bad, field in ((dict(solver="exact"), "solver"), (dict(scattering_orders=0), "scattering_orders"),
                       (dict(lamp_multiple="x"), "lamp_multiple"), (dict(medium_box_m=[[0, 0], [1, 1]]), "medium_box_m"),
                       (dict(ground_extent_m=[[0, 0, 0]]), "ground_extent_m"),
                       (dict(lights=[{"position_m": (1, 2)}]), "lights")):
        with pytest.raises(StereofxError, match=f"PhysicalFogParams.{field} "):
            PhysicalFogParams(**bad)
    s = PhysicalStarParams(recovery="footprint")
    assert np.array_equal(render("star", lit, depth, model="physical", camera=cam, params=s).image,
                          physical_star(lit, depth=depth, camera=cam, psf_size=default_psf_size(W), method="footprint"))
    with pytest.raises(StereofxError, match="PhysicalStarParams.recovery "):
        PhysicalStarParams(recovery="oracle")
    ce = {"offset_per_tan_theta": 0.3, "secondary_scale": 1.25}
    b = BokehParams(f_number=1.4, focus_depth_m=2.0, cat_eye=ce, highlights="none")
    assert np.array_equal(render("bokeh", img, depth, model="layered", camera=cam, params=b, alpha=alpha).image,
                          layered_bokeh(img, depth, alpha=alpha, camera=cam, f_number=1.4, focus_depth_m=2.0,
                                        cat_eye=ce))


def test_the_bokeh_commands_highlight_default_is_named_once():
    # the command's photo default (issue 17) differs from the library's thesis rule on purpose; both are named
    from reference.cli import bokeh as bokeh_cli
    from reference.params import BOKEH_HIGHLIGHTS, COMMAND_BOKEH_HIGHLIGHTS

    assert COMMAND_BOKEH_HIGHLIGHTS in BOKEH_HIGHLIGHTS and BokehParams().highlights == "thesis"
    assert bokeh_cli._highlight_mode(_parsed("bokeh")) == COMMAND_BOKEH_HIGHLIGHTS
