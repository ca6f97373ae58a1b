"""Fast scattering with occlusion: depth-binned, sparse-derivative kernels, per-row prefix sums.

Sources are sorted into bins of signed circle of confusion (affine in inverse depth,
so bins are depth slices, nearest first). For each bin, every source adds its
kernel's horizontal derivative (a few entries per kernel row) to a padded buffer; a
prefix sum along each row turns the buffer into the bin's scattered light and weight;
the bin is then composited under the nearer bins with the occlusion rule (5.22–5.25):

- ``"thesis"``: a bin is added in full while the accumulated weight is below 1, and
  dropped once it has reached 1 (the thesis' "stop once the weights reach 1", with a
  bin's discs treated as one depth);
- ``"saturate"``: the last bin is added only in the fraction that brings the
  accumulated weight to 1 (Porter–Duff's *saturate*), so a sharp background behind a
  half-covering blurred foreground edge keeps the share it physically has.

The result is the weight-normalised sum. Cost: ``O(sources × kernel rows)`` for the
scatter plus ``O(bins × touched area)`` for the prefix sums; memory: one padded
4-channel float64 buffer plus the accumulator, whatever the radius.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["scatter_binned", "RULES"]

RULES = ("thesis", "saturate")


@njit(cache=True)
def _render(h, w, ys, xs, rgb, kidx, bin_starts, kstart, kdy, kdx, kval, khalf, pad, saturate):
    hp = h + 2 * pad
    wp = w + 2 * pad + 2
    buf = np.zeros((hp, wp, 4))
    acc = np.zeros((h, w, 4))
    row_lo = np.full(hp, wp, np.int64)
    row_hi = np.full(hp, -1, np.int64)
    n_bins = bin_starts.size - 1
    for b in range(n_bins):
        s0 = bin_starts[b]
        s1 = bin_starts[b + 1]
        if s1 <= s0:
            continue
        y0 = hp
        y1 = -1
        for s in range(s0, s1):
            k = kidx[s]
            hk = khalf[k]
            yc = ys[s] + pad
            xc = xs[s] + pad
            if yc - hk < y0:
                y0 = yc - hk
            if yc + hk > y1:
                y1 = yc + hk
            for yy in range(yc - hk, yc + hk + 1):
                if xc - hk < row_lo[yy]:
                    row_lo[yy] = xc - hk
                if xc + hk + 1 > row_hi[yy]:
                    row_hi[yy] = xc + hk + 1
            r = rgb[s, 0]
            g = rgb[s, 1]
            bl = rgb[s, 2]
            for e in range(kstart[k], kstart[k + 1]):
                yy = yc + kdy[e]
                xx = xc + kdx[e]
                v = kval[e]
                buf[yy, xx, 0] += v * r
                buf[yy, xx, 1] += v * g
                buf[yy, xx, 2] += v * bl
                buf[yy, xx, 3] += v
        # Prefix sums along each touched row (rows are independent), composite, clear.
        for yy in range(y0, y1 + 1):
            lo = row_lo[yy]
            hi = row_hi[yy]
            if hi < lo:
                continue
            row_lo[yy] = wp
            row_hi[yy] = -1
            c0 = 0.0
            c1 = 0.0
            c2 = 0.0
            c3 = 0.0
            y = yy - pad
            inside_y = 0 <= y < h
            for xx in range(lo, hi + 1):
                c0 += buf[yy, xx, 0]
                c1 += buf[yy, xx, 1]
                c2 += buf[yy, xx, 2]
                c3 += buf[yy, xx, 3]
                buf[yy, xx, 0] = 0.0
                buf[yy, xx, 1] = 0.0
                buf[yy, xx, 2] = 0.0
                buf[yy, xx, 3] = 0.0
                x = xx - pad
                if inside_y and 0 <= x < w and c3 > 1e-9:
                    wacc = acc[y, x, 3]
                    if wacc < 1.0:
                        f = 1.0
                        if saturate and wacc + c3 > 1.0:
                            f = (1.0 - wacc) / c3
                        acc[y, x, 0] += f * c0
                        acc[y, x, 1] += f * c1
                        acc[y, x, 2] += f * c2
                        acc[y, x, 3] += f * c3
    return acc


def scatter_binned(ys, xs, rgb, kidx, bin_starts, bank, *, shape, rule: str):
    """Composite sources (already sorted by bin, nearest bin first).

    Parameters
    ----------
    ys, xs : (S,) int
        Source pixel positions.
    rgb : (S, 3) float
        Source light.
    kidx : (S,) int
        Kernel index in ``bank`` (a :class:`reference.bokeh.kernels.KernelBank`).
    bin_starts : (B + 1,) int
        Sources of bin ``b`` are ``bin_starts[b]:bin_starts[b + 1]``.
    shape : (M, N)
    rule : {"thesis", "saturate"}

    Returns
    -------
    (M, N, 4) float64: accumulated light (RGB) and weight.
    """
    h, w = int(shape[0]), int(shape[1])
    pad = int(bank.half.max()) + 2 if bank.half.size else 2
    # int32 positions/indices are kept as they are (no int64 copy of every source at 12 MP)
    idx = np.int32 if all(np.asarray(a).dtype == np.int32 for a in (ys, xs, kidx)) else np.int64
    return _render(h, w, np.ascontiguousarray(ys, idx), np.ascontiguousarray(xs, idx),
                   np.ascontiguousarray(rgb, np.float32 if np.asarray(rgb).dtype == np.float32 else np.float64),
                   np.ascontiguousarray(kidx, idx),
                   np.ascontiguousarray(bin_starts, np.int64), bank.start.astype(np.int64),
                   bank.dy.astype(np.int64), bank.dx.astype(np.int64), bank.val.astype(np.float64),
                   bank.half.astype(np.int64), pad, rule == "saturate")
