"""Depth-aware fog (thesis §4.4, SPEC §3) and what lies beyond it.

* :func:`fog` — one call: homogeneous (4.6–4.8) and heterogeneous (4.9–4.11) fog,
  ray or z distances, sky handling, height fog, linear or thesis (gamma) maths.
* :class:`FogRenderer` — prepare once (distances, blurred image), re-render any
  parameter change in one fused pass (for interactive editing).
* :class:`BezierArc` — the tone arc ``f_α`` on transmittance.
* :class:`Stroke`, :func:`paint_mask` — the depth-aware brush/eraser for the mask ``M``.
* :class:`HeightFog` — exponential height fog integrated in closed form along each ray.

The depth-free baselines (uniform and gradient haze) are in :mod:`reference.baselines.fog`.
"""

from .arc import BezierArc
from .brush import Stroke, paint_mask, stroke_coverage
from .height import HeightFog, effective_length
from .model import DEFAULTS, FogRenderer, default_sigma, fog, gaussian_blur, path_length
from .physical import FOG_MODELS, PhysicalFogScene, fog_model, physical_fog, prepare_physical_fog  # issues 11, 23

__all__ = ["fog", "FogRenderer", "BezierArc", "Stroke", "paint_mask", "stroke_coverage", "HeightFog",
           "effective_length", "path_length", "default_sigma", "gaussian_blur", "DEFAULTS", "physical_fog", "FOG_MODELS",
           "fog_model", "prepare_physical_fog", "PhysicalFogScene"]
