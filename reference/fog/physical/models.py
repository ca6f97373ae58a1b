"""The named fog models (``thesis`` and ``physical``) for callers that pick one by name; new code
goes through :mod:`reference.effects`."""

from __future__ import annotations

from ...errors import StereofxError

from .scene import physical_fog


def _thesis(image, depth, **kw):
    from ..model import fog

    return fog(image, depth, **kw)


#: the named fog models: "thesis" (reference.fog.fog, (4.6)–(4.11)) and "physical"
FOG_MODELS = {"thesis": _thesis, "physical": physical_fog}


def fog_model(name: str):
    """The fog function registered as ``name`` (:data:`FOG_MODELS`)."""
    if name not in FOG_MODELS:
        raise StereofxError(f"unknown fog model {name!r}; choose from {', '.join(FOG_MODELS)}")
    return FOG_MODELS[name]
