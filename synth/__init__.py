"""Synthetic stereo scenes with ground truth and physically rendered references (Mitsuba 3).

The only package that imports Mitsuba, and only inside the modules that render
(:mod:`synth.render` and what calls it); ``import synth`` itself stays light.

Main entry points
-----------------
* :func:`synth.scenes.build_scene` — seeded scene descriptions (plain dicts), one family per module.
* :func:`synth.dataset.generate_scene` — one scene folder with all ground truth and references.
* :func:`synth.dataset.generate` — batches on Dask (local cluster or ``scheduler=ADDRESS``), resumable.
* :func:`synth.variants.choose_variant` — ``cuda_ad_rgb`` → ``llvm_ad_rgb`` → ``scalar_rgb``.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
