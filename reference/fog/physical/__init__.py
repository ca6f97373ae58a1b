"""Physically grounded fog from depth: a fog layer lit by the sun and the sky (issue 11).

The thesis model (4.6)–(4.8) (:func:`reference.fog.fog`, kept as the named option
``"thesis"``) mixes each pixel with one fog colour by Koschmieder's law. A real fog layer
does more: it dims the sun and sky light that reaches every surface (softer sun, weaker
shadows, darker under a thick layer), and its in-scattered light depends on how much sun
reaches each point of the view ray (brighter high up in the layer, darker low down). This
module models that from the depth map, per pixel ``p`` with viewing ray ``r`` and distance
``D`` to the surface (the layer's top for the sky)::

    L(p)   = T(0, D) · I(p) · E_fog(x_D) / E_clear(x_D)  +  ∫₀^D ϖ σ(h(t)) T(0, t) J(h(t)) dt

* **Layer geometry.** Extinction ``σ(h) = σ₀`` (homogeneous) or ``σ₀·e^{−k h}`` (height
  fog) for heights ``h`` (m above the fog base, the ground) below the layer's top
  ``layer_top_m``, 0 above. The column depth ``C(h) = ∫_h^top σ`` is closed form, and the
  optical depth of any straight segment is ``|C(h₁) − C(h₂)| / |u|`` (``u`` = cosine between
  the segment and "up"), so every transmittance ``T = e^{−OD}`` is exact.
* **Light reaching a point** at height ``h``: the sun through ``C(h)/μ_s`` (``μ_s`` the
  sine of the sun's elevation), the sky (radiance ``L_sky`` from the upper hemisphere)
  averaged over directions: mean radiance ``L_sky·E₂(C)/2`` and horizontal irradiance
  ``2π·L_sky·E₃(C)`` (``Eₙ`` the exponential integrals; Chandrasekhar 1960, *Radiative
  Transfer*, §I.3), light reflected by the ground below, and — for the surface — a
  screen-space shadow test toward the sun.
* **The fog's light field** (``solver="transfer"``, the default). The fog fills a box
  (``medium_box_m``; default: a layer unbounded sideways), over a Lambertian ground at the
  fog base (``ground_extent_m``: its horizontal extent, default unbounded; beyond it, and
  outside the box, the environment's radiance ``L_sky`` arrives from every direction, as
  from a uniform environment map). The source function ``S = ϖ(E_sun·T_sun/4π + J)``
  (isotropic phase function; ``J`` the mean diffuse radiance) is solved on a grid by
  **discrete ordinates with source iteration** (Chandrasekhar 1960, ch. I; Lewis & Miller
  1984, *Computational Methods of Neutron Transport*, ch. 3–4): along ``directions``
  Fibonacci-lattice directions from every node, the radiance is the background (sky,
  ground or an object, below) times the exact transmittance to the box's wall, plus the
  segment integrals ``∫σe^{−τ}S dt`` of the current ``S``; each iteration adds one
  scattering order, until it stops changing (``iterations`` at most; 1 =
  ``multiple_scattering=False``, single scattering). The ground reflects what reaches it
  (ρ_g/π times its irradiance, updated each iteration at a probe point under the scene).
  **Screen-space occlusion**: the scene in the depth map blocks the light field — a march
  point in the view frustum just behind a visible surface is inside that object, the ray
  ends there with that surface's clear radiance — and casts sun shadows into the fog
  (light shafts), as screen-space ambient occlusion does (Bavoil & Sainz 2008);
  ``occlusion=False`` turns it off. The view ray then integrates ``S`` (the sun's part
  exact at every point, ``J`` trilinear from the grid).
* ``solver="diffusion"`` (the earlier model, kept): a horizontally unbounded layer whose
  total downward flux of sun and sky decays with the diffusion eigenvalue,
  ``F(h) = F₀·e^{−κ C(h)}``, ``κ = √(3(1 − ϖ))`` (Ishimaru 1978, *Wave Propagation and
  Scattering in Random Media*, §9; the ``σ_tr = √(3σ_a σ_t')`` of Jensen et al. 2001); what is
  not in the direct beam any more is diffuse light, ``F − μ_s E_sun e^{−C/μ_s}``, arriving
  from above with radiance ``F_d/π`` and from below with ``ρ_g`` of that. The view ray then
  scatters the direct beam and this diffuse field once (quadrature with ``steps``
  segments). ``multiple_scattering=False`` keeps single scattering of the sun and the
  directly transmitted sky only.
* **Surfaces**: the clear image ``I`` is divided by its clear-day irradiance and multiplied
  by the fogged one (normals from the depth map), so each surface keeps its own
  reflectance. Transfer solver: both irradiances from the order-2 spherical-harmonic
  projection of the radiance at the grid's nodes (fog; clear: the same geometry with
  σ = 0), convolved with the clamped cosine (Ramamoorthi & Hanrahan 2001), plus the sun
  through ``T_sun``. Diffusion solver:
  ``E_clear = E_sun·max(n·s, 0)·V + π L_sky·(1 + n·up)/2``.
* **Glow** around light sources (pixels far brighter than the sky, e.g. lamps): their
  light scattered once towards the camera, ``(1 − T)·ϖ`` of it spread with the radial
  kernel of a point source in a homogeneous medium (the small-angle form of Sun et al.
  2005, "A practical analytic single scattering model for real time rendering",
  ``∝ 1/(γ² + γ₀²)``), energy-normalised.

* **Point lamps** (``lights=[…]``, night fog): each lamp's single scattering along every view
  ray (Sun et al. 2005's angle substitution, Gauss–Legendre, exact transmittances) lit by the
  lamp's fluence order by order of scattering (``point_fluence.py``: an infinite fog's orders,
  those beyond the first weighted by the probability of scattering again before the light leaves
  the street), its irradiance on the surfaces dimmed along lamp → surface (at the diffusion decay
  rate, or absorption only, or single scattering, or the lamps' higher orders from the transfer
  solver: ``lamp_multiple``), its
  disc in the image an emitter; :func:`lamps_from_image` recovers the lamps in view from a
  clipped photo and its depth. See :func:`_lamp_light`.

**Speed** (issue 23): :func:`prepare_physical_fog` keeps what no fog or light parameter changes
(rays, distances, normals, the sky's edge, the lighting fits' samples, the "auto" ground albedo's
samples); the grid's problem (nodes × directions, numpy) does not grow with the image, the
per-pixel and per-ray work runs in numba kernels (:mod:`._physical_kernels`). The view-ray
quadrature runs on every ``ray_stride_px``-th pixel only: each pixel reads the cumulative
in-scattered light of the four coarse rays around it *at its own distance*, inside the segment
through that ray's exact transmittance, leaving out rays that a nearer surface stops short of it
(depth guidance); its own transmittance stays exact. A prepared scene that is re-rendered keeps,
for the latest value of what they depend on, exactly what a change leaves alone — per **layer**
(density, top, falloff, box, ground extent): the view rays' extent and transmittance, the grid, its
march and interpolation matrix, the coarse rays' nodes and each pixel's place on its four coarse
rays (segment and transmittance fraction, 24 B a pixel); per layer and **sun**: the light shafts,
the coarse rays' segment weights and sun factors, each surface pixel's sun term (16 B a pixel) —
so a colour change re-solves only the grid (resolution-independent) and reads the tables, a sun
change recomputes its sun-dependent parts, a density change everything but the geometry. The
output is a fresh render's (float32 rounding; tested). Light transport is linear in the sources,
but this model's colour change is not a few multiply-adds: the occluding surfaces' fogged radiance
``I·E_fog/E_clear`` feeds back into the grid, the "auto" ground albedo is ``π I/E_clear``, and the
source iteration's stopping test and geometric tail depend on the sources, so the grid is solved
again and the per-pixel irradiance ratio (the SH at each pixel) recomputed. ``physical_fog`` and the
registry's one-shot render keep no per-pixel tables (``keep_tables``).

**Preview** (``render(..., preview=True)``, or a scene's ``live_preview``: the editor's live slider
updates; the transfer solver): the light is solved on a scene of every ``k``-th pixel (about 120 000
samples, ``k ≥ 2``; this scene's normals; about 2 500 coarse view rays, each on at most 16 nodes; the given sun's irradiance fit
on about 50 000 samples; an "auto" ground albedo from the samples) with this scene's sun, sun
irradiance, sky and the same keywords, and one pass
upsamples it to every pixel with depth guidance and composites (:func:`._physical_kernels.upsample_preview`:
the in-scattered light as its mean source times each pixel's own exact ``1 − T``); every pixel's
transmittance is exact, the sky's edge is unmixed at full resolution. It is not the exact image
(8-bit PSNR against it: 2 Mpx Motorcycle 48–50 dB; the dev scenes, 160×120, 33–46 dB, where it saves
nothing: their fog box's 3-D grid solve dominates); a render without it is exact as before.

Photographer's parameters: ``visibility_m`` (meteorological visibility, ``σ₀ = 3.912/V``,
Koschmieder's 2 % contrast threshold), ``layer_top_m`` (how high the fog reaches),
``height_falloff_per_m`` (0 = a flat-topped layer), the sun as ``(elevation°, azimuth°)``
with azimuth measured from the view direction, positive to the right, or ``"auto"``
(estimated from the shading of the depth map's normals), and the sun irradiance and sky
radiance in the image's linear units or ``"auto"`` (sky: the median of the sky pixels;
sun: from the lit/unlit contrast).

The package, by concept: :mod:`~reference.fog.physical.medium` (the layer, optical depths,
geometry, occlusion), :mod:`~reference.fog.physical.lighting` (sun and sky from the photo),
:mod:`~reference.fog.physical.lamps` (point lamps in night fog),
:mod:`~reference.fog.physical.normals` (an estimated depth's normals as a distribution),
:mod:`~reference.fog.physical.transfer` (the multiple-scattering solvers),
:mod:`~reference.fog.physical.scene` (the prepared scene and :func:`physical_fog`) and
:mod:`~reference.fog.physical.models` (models by name); everything is importable from here.
"""

from .lamps import lamps_from_image
from .lighting import estimate_lighting
from .medium import (KOSCHMIEDER, LAMP_MULTIPLE, PHYSICAL_DEFAULTS, SOLVERS, _depth_occluder, column_depth,
                     sun_vector)
from .models import FOG_MODELS, fog_model
from .scene import PhysicalFogScene, _unmix_sky_edges, physical_fog, prepare_physical_fog

# _depth_occluder and _unmix_sky_edges: the tests check them on their own
__all__ = ["physical_fog", "prepare_physical_fog", "PhysicalFogScene", "PHYSICAL_DEFAULTS", "SOLVERS", "column_depth", "estimate_lighting", "FOG_MODELS",
           "fog_model", "lamps_from_image"]
