"""The exact per-pixel occlusion rule (5.22–5.25), written for clarity, not speed.

For every output pixel ``q``: collect every source disc covering it with its weight
``α_c · α_t(q − p)`` (the kernel value), sort near to far, accumulate the weights and
keep the discs up to and including the first depth at which the running sum reaches
1; the output is the weight-normalised sum of the kept light. Discs at exactly the
same depth are one group (so a plane is never split in arbitrary order). With
``rule="saturate"`` the last group is kept only in the fraction that brings the sum to
exactly 1. Use it on tiny images (tests, tolerance measurements).
"""

from __future__ import annotations

import numpy as np

__all__ = ["scatter_exact"]


def scatter_exact(ys, xs, rgb, nearness, kernels, *, shape, rule: str):
    """Reference compositing.

    Parameters
    ----------
    ys, xs : (S,) int
        Source positions.
    rgb : (S, 3) float
        Source light.
    nearness : (S,) float
        Larger = nearer (signed CoC).
    kernels : sequence of S odd-sized square arrays
        Each source's weights, centred on the source.
    shape : (M, N)
    rule : {"thesis", "saturate"}

    Returns
    -------
    (M, N, 4) float64: kept light (RGB) and kept weight.
    """
    h, w = int(shape[0]), int(shape[1])
    rgb = np.asarray(rgb, dtype=np.float64)
    lists: list[list[tuple[float, float, int]]] = [[] for _ in range(h * w)]
    for s in range(len(ys)):
        k = np.asarray(kernels[s], dtype=np.float64)
        half = k.shape[0] // 2
        for r, c in zip(*np.nonzero(k > 0)):
            ty = int(ys[s]) + int(r) - half
            tx = int(xs[s]) + int(c) - half
            if 0 <= ty < h and 0 <= tx < w:
                lists[ty * w + tx].append((-float(nearness[s]), float(k[r, c]), s))
    out = np.zeros((h, w, 4))
    for t, entries in enumerate(lists):
        entries.sort()
        acc_w = 0.0
        acc_c = np.zeros(3)
        i = 0
        while i < len(entries) and acc_w < 1.0:
            j = i
            gw = 0.0
            gc = np.zeros(3)
            while j < len(entries) and entries[j][0] == entries[i][0]:
                _, wt, s = entries[j]
                gw += wt
                gc += wt * rgb[s]
                j += 1
            f = 1.0
            if rule == "saturate" and acc_w + gw > 1.0:
                f = (1.0 - acc_w) / gw
            acc_w += f * gw
            acc_c += f * gc
            i = j
        out[t // w, t % w, :3] = acc_c
        out[t // w, t % w, 3] = acc_w
    return out
