"""Scene families: seeded builders that return plain scene-description dicts.

One family per module (:mod:`.planes`, :mod:`.landscape`, :mod:`.portrait`,
:mod:`.night_street`), each with ``build(*, seed, width, height, **options) -> dict``.
A description holds only numbers, strings, lists and numpy arrays (no Mitsuba objects,
so it pickles to Dask workers and can be inspected in tests):

``family``, ``seed``
    Family name and the seed that produced it.
``rig``
    :class:`synth.rig.Rig` fields as a dict.
``shapes``
    list of ``{"name", "kind": "mesh"|"sphere", geometry…, "material", "emission", "subject"}``
    (see :mod:`._procedural`); ``subject`` marks the main object (alpha matte, focus).
``environment``
    uniform sky radiance, linear RGB; ``sun``: ``{"direction", "irradiance"}`` or ``None``.
``lights``
    spherical lamps (also present as emitting spheres in ``shapes``), for ``lights.json``.
``fog``
    the fog medium: ``density_per_m``, ``albedo``, ``height_falloff_per_m``,
    ``fog_base_height_m`` and the medium ``box`` (world AABB the medium fills).
``references``
    the reference renders this family asks for by default (see :mod:`synth.references`).
"""

from __future__ import annotations

import importlib

from reference.errors import StereofxError

__all__ = ["FAMILIES", "build_scene"]

#: family name → module (imported on first use)
FAMILIES = {
    "planes": "synth.scenes.planes",
    "landscape": "synth.scenes.landscape",
    "portrait": "synth.scenes.portrait",
    "night_street": "synth.scenes.night_street",
}


def build_scene(family: str, *, seed: int = 0, width: int = 320, height: int = 240, **options) -> dict:
    """Build the scene description of ``family`` (one of :data:`FAMILIES`) for ``seed``.

    Same ``(family, seed, width, height, options)`` → identical description.
    """
    if family not in FAMILIES:
        raise StereofxError(f"unknown scene family {family!r}; choose from {', '.join(FAMILIES)}")
    if int(width) < 8 or int(height) < 8:
        raise StereofxError(f"scene size must be at least 8×8, got {width}×{height}")
    module = importlib.import_module(FAMILIES[family])
    desc = module.build(seed=int(seed), width=int(width), height=int(height), **options)
    desc.setdefault("family", family)
    desc.setdefault("seed", int(seed))
    return desc
