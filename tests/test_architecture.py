"""Import rules between the layers (docs/architecture.md), checked on the source with ``ast``.

* ``reference`` (the library) imports no higher layer: not synth, evaluation, study,
  benchmarks or the ``stereofx`` front end; more generally each of reference → synth →
  evaluation → study imports only the layers before it.
* ``argparse`` and ``reference.cli`` belong to the command-line front ends only:
  ``reference/cli/``, the ``stereofx`` package, the ``cli.py`` entry modules of the
  higher packages (evaluation, study, editor) and the scripts in benchmarks/ and
  scripts/. Library modules (recipes, the editor's session, evaluation, synth) never
  build or read an argparse namespace.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("reference", "synth", "evaluation", "study", "editor", "webapp", "stereofx", "benchmarks", "scripts")
HIGHER = ("synth", "evaluation", "study", "editor", "webapp", "benchmarks", "stereofx")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path, *, from_module: bool = True):
    """``(module, line)`` for every import in ``path``, lazy ones inside functions included;
    relative imports resolved, ``from a import b`` reported as ``a.b`` (and as ``a`` too unless
    ``from_module=False``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            if from_module:
                yield module, node.lineno
            for alias in node.names:
                yield f"{module}.{alias.name}", node.lineno


def _sources():
    for package in PACKAGES:
        yield from sorted((ROOT / package).rglob("*.py"))


def _is_front_end(path: Path) -> bool:
    rel = path.relative_to(ROOT).parts
    return (rel[:2] == ("reference", "cli") or rel[0] in ("stereofx", "benchmarks", "scripts")
            or rel[-1] == "cli.py")


def _violations(rule):
    found = []
    for path in _sources():
        for module, line in imported_modules(path):
            if rule(path, module):
                found.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    return sorted(set(found))


def _cli_rule(path, module):
    return not _is_front_end(path) and (module == "argparse" or module == "reference.cli"
                                        or module.startswith("reference.cli."))


def _layer_rule(path, module):
    return path.relative_to(ROOT).parts[0] == "reference" and module.split(".")[0] in HIGHER


def test_only_front_ends_import_argparse_or_the_cli():
    assert _violations(_cli_rule) == []


def test_reference_imports_no_higher_layer():
    assert _violations(_layer_rule) == []


#: The library layers, lowest first; each may import only the ones before it. The front
#: ends (``stereofx``, benchmarks/, scripts/) sit above all of them and nothing imports them.
LAYERS = ("reference", "synth", "evaluation", "study")


def _upward_rule(path, module):
    top, target = path.relative_to(ROOT).parts[0], module.split(".")[0]
    if top not in LAYERS:
        return False
    if target in ("stereofx", "benchmarks", "scripts"):
        return True
    return target in LAYERS and LAYERS.index(target) > LAYERS.index(top)


def test_layers_import_only_downwards():
    assert _violations(_upward_rule) == []


#: What the two web applications and their shared plumbing may import of ours: the editor is
#: an application of the effects (reference only), not part of the 2AFC kit; what both
#: servers guard the same way lives in ``webapp``, which imports no stereofx package.
APP_IMPORTS = {"editor": {"reference", "webapp", "editor"}, "webapp": {"webapp"}}
OURS = {"reference", "synth", "evaluation", "study", "editor", "webapp", "stereofx", "benchmarks", "scripts"}


def _app_rule(path, module):
    top, target = path.relative_to(ROOT).parts[0], module.split(".")[0]
    if top == "study":
        return target == "editor"
    return top in APP_IMPORTS and target in OURS and target not in APP_IMPORTS[top]


def test_the_editor_and_the_study_share_only_webapp():
    assert _violations(_app_rule) == []
    assert not (ROOT / "study" / "editor").exists()


def test_the_checker_sees_lazy_and_relative_imports(tmp_path, monkeypatch):
    # The rules above are only as good as the import scan: a lazy relative import of the
    # CLI inside a function, and a lazy import of a higher layer, must both be reported.
    pkg = tmp_path / "reference"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    bad = pkg / "bad.py"
    bad.write_text("def f():\n    from .cli.common import load_pair\n    import synth.scene\n"
                   "    from argparse import Namespace\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    found = dict(((m, line) for m, line in imported_modules(bad)))
    assert found["reference.cli.common"] == 2 and found["synth.scene"] == 3 and found["argparse"] == 4
    assert _cli_rule(bad, "reference.cli.common") and _cli_rule(bad, "argparse")
    assert _layer_rule(bad, "synth.scene") and not _layer_rule(bad, "reference.io")
    assert _upward_rule(bad, "synth.scene") and not _upward_rule(bad, "reference.io")
    assert _upward_rule(ROOT / "synth" / "x.py", "evaluation.metrics")
    assert not _upward_rule(ROOT / "study" / "x.py", "evaluation.metrics")


def test_the_editor_recipe_shim_is_gone():
    # One home for the recipe format: reference.recipe (the editor imports it directly).
    assert not (ROOT / "study" / "editor" / "recipe.py").exists()


def test_benchmarks_describe_the_machine_one_way():
    # One reader of /proc/cpuinfo (evaluation.machine): a recorded timing names its machine
    # the same way whichever benchmark wrote it.
    readers = sorted(str(p.relative_to(ROOT)) for p in _sources() if "/proc/cpuinfo" in p.read_text(encoding="utf-8"))
    assert readers == ["evaluation/machine.py"]
    from evaluation.machine import machine_info, machine_text

    info = machine_info()
    assert info["nproc"] >= 1 and info["cpu"] and f"({info['nproc']} usable)" in machine_text()


#: Effect modules the higher layers reach only through the registry (``reference.effects``,
#: docs/architecture.md). Not effect modules, so never flagged: ``reference.baselines`` (the
#: depth-free variants, SPEC §7) and ``reference.highlights`` (the highlight finder and the
#: thesis restoration the benchmark's star strength and the realism studies read).
EFFECT_MODULES = ("reference.fog", "reference.bokeh", "reference.star", "reference.star_physical",
                  "reference.highlights_energy")

#: Names inside the effect modules that are no effect call, imported by name (``from m import n``)
#: anywhere in evaluation, study and synth, each with why.
HELPERS = {
    "reference.highlights_energy.recover_energy": "highlight recovery, compared as a preprocessing stage "
                                                  "(the bokeh then runs with highlights='none')",
    "reference.highlights_energy.recover_highlights": "the same, the bokeh CLI's default recovery",
    "reference.highlights_energy.region_labels": "the one definition of a clipped region, for measuring lamps",
    "reference.highlights_energy.estimate_energy": "the per-lamp energy estimate, scored against lights.json",
    "reference.star.auto_strength": "the star CLI's default-strength rule, applied to the registry's info",
    "reference.star_physical.default_psf_size": "the PSF window edge synth's reference uses",
    "reference.fog.physical.lamps_from_image": "light estimation from the clipped image, scored as such",
    "reference.fog.physical.KOSCHMIEDER": "the visibility constant 3.912, to state a recorded extinction as visibility",
}

#: Direct effect calls that remain, per file, each with why the registry cannot express them.
DIRECT_CALLS: dict = {}  # (file, name) → why it may call an effect module directly; none left


def _effect_imports(path):
    """``(name, line)`` per imported name: ``import m`` gives ``m``, ``from m import n`` gives
    ``m.n`` only (so a helper can be imported by name from an effect module)."""
    return imported_modules(path, from_module=False)


def _registry_rule(path, name):
    """True when ``name`` (a module or ``module.attribute``) imported in ``path`` reaches an effect
    module outside the registry, the helpers and the listed direct calls."""
    rel = path.relative_to(ROOT)
    if rel.parts[0] not in ("evaluation", "study", "synth"):
        return False
    if name in HELPERS or (rel.as_posix(), name) in DIRECT_CALLS:
        return False
    return any(name == m or name.startswith(m + ".") for m in EFFECT_MODULES)


def test_evaluation_study_and_synth_reach_effects_only_through_the_registry():
    found = sorted({f"{p.relative_to(ROOT)}:{line} imports {name}" for p in _sources()
                    for name, line in _effect_imports(p) if _registry_rule(p, name)})
    assert found == []
    # the rule sees an effect module's submodule and its functions, and lets the registry and the helpers pass
    assert _registry_rule(ROOT / "study" / "x.py", "reference.bokeh.partial_occlusion")
    assert _registry_rule(ROOT / "synth" / "x.py", "reference.star")
    assert _registry_rule(ROOT / "evaluation" / "realism" / "x.py", "reference.fog.fog")
    assert _registry_rule(ROOT / "evaluation" / "realism" / "bokeh.py", "reference.star_physical.physical_star")
    assert not _registry_rule(ROOT / "study" / "x.py", "reference.effects")
    assert not _registry_rule(ROOT / "study" / "x.py", "reference.baselines.bokeh")
    assert not _registry_rule(ROOT / "evaluation" / "realism" / "x.py", "reference.highlights_energy.region_labels")
    # every exemption names something that exists and is still imported (a stale entry is removed)
    used = {(p.relative_to(ROOT).as_posix(), name) for p in _sources() for name, _ in _effect_imports(p)}
    for rel, name in DIRECT_CALLS:
        assert (rel, name) in used, f"stale DIRECT_CALLS entry {rel}: {name}"
    for name in HELPERS:
        assert any(n == name for _, n in used), f"stale HELPERS entry {name}"
        module, attr = name.rsplit(".", 1)
        import importlib

        assert hasattr(importlib.import_module(module), attr), name
