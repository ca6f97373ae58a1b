"""stereofx reference: stereo pair → disparity → refined disparity → fog | bokeh | star.

numpy in, numpy out. Images are float32 ``(M, N, 3)`` linear RGB; disparities float32
``(M, N)`` with NaN for invalid; depths in metres with ``+inf`` for the sky. Submodules
are imported on demand so ``import reference`` stays fast.
"""

from .errors import StereofxError

__all__ = ["StereofxError"]
__version__ = "0.1.0"
