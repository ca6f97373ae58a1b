"""Energy of clipped highlights: which clipped pixels are sources, and how bright they are.

Beyond the thesis (issue 11). The thesis' rule (5.32, :func:`reference.highlights.estimate_luminance`)
gives a highlight the energy ``V_S = C_intensity · C_color · d²`` — a few units of the clip
level at typical disparities — while a street lamp exposed for the street carries 10³–10⁴
times the clip level per pixel it covers. That energy is what a blurred lamp spreads into its
bokeh disc (and what a star's size follows), so a clipped photo renders dim, grey discs.

Footprint model (per clipped region, :func:`region_labels`: 8-connected, 8-bit/JPEG clipping read too):

* **Area of the source.** A pixel clips when a source of exposed radiance ``L ≫ 1`` covers
  more than ``1/L`` of it, i.e. essentially whenever the source touches it; the clipped
  region of a disc of radius ``r`` (px) is then its Minkowski sum with the pixel square,
  ``n = πr² + 4r + 1`` pixels. We invert this for ``r`` and take the source area
  ``A = πr²`` (``A = n`` with ``pixel_dilation=False``, e.g. for an image whose clipped
  regions are the sources themselves). Regions of one or two pixels are sub-pixel sources
  whose area is unknown below one pixel: ``A ≥ min_area_px``.
* **Radiance.** ``L = key_ratio · K``, ``K`` the image's key (log-average luminance of the
  unclipped pixels, Reinhard et al. 2002, "Photographic tone reproduction"): a lamp that
  lights a scene is a roughly fixed factor brighter than the surfaces it lights (street
  lamps ~10⁴ cd/m² over streets of ~1 cd/m², IES RP-8 and CIE 115 road-lighting figures).
  The factor is an explicit parameter; its default was fitted on synthetic night streets of
  seeds 500–501 (never on scored scenes; see ``docs/realism.md``).
* **Light cast on the surroundings** (with depth): a brighter source lights the surfaces
  around it more. ``G`` = the unclipped luminance within ``glow_window_m`` (3 m at the
  source's depth) of the region times ``(z/f_px)²`` (the surface area one pixel covers
  there), so ``G ∝`` the source's intensity for a given albedo and geometry; each flux is
  scaled by ``G / median(G)`` over the image's sources.
* **Depth bound.** No source is larger than ``source_radius_m`` at its nearest depth; the
  rest of a larger region (more than ``bound_above_px`` pixels) is clipped lit surface at
  ``surface_level`` clip units per pixel.
* **Colour.** The hue of the light in a ring around the region (minus the local
  background), normalised to luminance 1; white when nothing is coloured.

The recovered flux ``Φ = (L · A + surface_level · surplus pixels) · G / median(G)``
(luminance × px²) is spread uniformly over the region's
clipped pixels in the region's colour (never below their clipped value), which keeps both
the position and the shape of the source for bokeh and stars.

That is ``method="footprint"`` (the first model; the default without depth). With depth,
``method="layers"`` (the default there) decides **per pixel** which clipped pixels see the
source and which are lit surface, because where the energy sits matters as much as how much
there is (a lamp's light put on the façade it lights is blurred with the façade's circle of
confusion, not the lamp's). Per clipped region:

* **Depth layers.** Peel the region front to back: the pixels within ``layer_depth_m`` of
  the nearest remaining depth (a lamp globe's visible depth range) form a layer, split
  into 8-connected components.
* **Emitter or lit surface** (the physical difference: an emitter's whole visible surface
  clips and its silhouette ends where the clipping ends, while a lit surface fades out
  across *itself*). Each component's outer boundary is checked in 4-neighbour pairs
  ``p`` (inside) → ``q`` (outside): ``q`` *continues the surface* when its inverse depth is
  the planar extrapolation ``2/z_p − 1/z_p'`` (``p'`` the pixel behind ``p``) within
  ``continue_tol`` (planes, seen at any angle, have inverse depth affine in the image). A
  component with at most ``max_continue`` of its boundary continuing, round (second-moment
  elongation ≤ ``max_elongation``: lamp posts and edges are not) and physically at least
  ``min_source_radius_m`` (with ``focal_px``) is a **source**; small components touching
  a nearer source are its anti-aliased **rim** (pixels it covers partly, their centres on
  the background); the rest is **lit surface**.
* **Sources set into a surface** (car lamps, lit signs: not in front of it): a round
  lit-surface component of one layer with at least ``embed_min_px`` pixels holds a source
  of ``embed_radius_m`` at its centre (its central ``π(f·r/z)²`` pixels).
* **Area.** The source's pixels (their centres see the source), so ``A = n_source`` px².
* **Flux.** ``Φ = L · A + surface_level · n_surface``, ``L = key_ratio · K`` as above;
  source pixels are set to ``L``, surface pixels to ``surface_level`` (clip units), rim
  pixels keep their clipped value. Constants fitted on dev night streets (seeds 500–503,
  85 mm and 35 mm; docs/realism.md), never on scored scenes.


The package, by concept: :mod:`~reference.highlights_energy.energy` (sources and their flux,
the recovered radiance), :mod:`~reference.highlights_energy.evidence` (is a clipped region a
lamp: the checks that keep recovery and stars off lit surfaces) and
:mod:`~reference.highlights_energy.recovery` (the default, never-worse-than-none recovery);
everything is importable from here.
"""

from .energy import (NONE, RIM, SOURCE, SURFACE, DEFAULT_BOUND_ABOVE_PX, DEFAULT_CONTINUE_TOL,
                     DEFAULT_EMBED_MAX_ELONGATION, DEFAULT_EMBED_MIN_PX, DEFAULT_EMBED_RADIUS_M,
                     DEFAULT_GLOW_EXPONENT, DEFAULT_GLOW_WINDOW_M, DEFAULT_KEY_RATIO, DEFAULT_LAYER_DEPTH_M,
                     DEFAULT_LAYER_KEY_RATIO, DEFAULT_LAYER_SURFACE_LEVEL, DEFAULT_MAX_CONTINUE, DEFAULT_METHOD,
                     DEFAULT_MAX_ELONGATION, DEFAULT_MIN_SOURCE_RADIUS_M, DEFAULT_RIM_PX, DEFAULT_SOURCE_RADIUS_M,
                     DEFAULT_SURFACE_LEVEL, LampEstimate, METHODS, _luma, estimate_energy, image_key, recover_energy,
                     region_labels, source_area_px, source_layers)
from .evidence import (DEFAULT_MAX_SOURCE_RADIUS_M, DEFAULT_MIN_LAMP_PX, DEFAULT_MIN_PLANAR_SHARE,
                       DEFAULT_SPOT_SURROUND, DEFAULT_SURFACE_SPAN, dark_surround, explained_by_surfaces,
                       lamp_shaped, lamp_sources, planar_share, supported_sources)
from .recovery import recover_highlights

__all__ = ["LampEstimate", "DEFAULT_KEY_RATIO", "image_key", "source_area_px", "estimate_energy",
           "recover_energy", "region_labels", "DEFAULT_SOURCE_RADIUS_M", "DEFAULT_SURFACE_LEVEL", "source_layers",
           "METHODS", "DEFAULT_METHOD", "DEFAULT_LAYER_KEY_RATIO", "DEFAULT_LAYER_SURFACE_LEVEL",
           "DEFAULT_SURFACE_SPAN", "recover_highlights", "explained_by_surfaces", "lamp_shaped", "supported_sources",
           "DEFAULT_MIN_LAMP_PX", "DEFAULT_MAX_SOURCE_RADIUS_M", "planar_share", "dark_surround", "lamp_sources",
           "DEFAULT_MIN_PLANAR_SHARE", "DEFAULT_SPOT_SURROUND"]
