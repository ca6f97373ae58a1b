"""The fog-control arc f_α of thesis (4.10): a cubic Bézier tone curve on transmittance τ.

The arc lives in the unit square of the ``(τ, f(τ))`` plane. Its points are given in
order of increasing τ: ``p0`` is the *far* end (small τ, much fog), ``p3`` the *near*
end (τ near 1, little fog). With the optional horizontal end segments
(``extend=True``, thesis Fig. 4.8) the curve is continued by ``f = y0`` for ``τ < x0``
and ``f = y3`` for ``τ > x3``. In the thesis' words (SPEC §3):

* moving the near end point (``p3``) left makes everything with ``τ > x3`` — that is,
  nearer than ``−ln(x3)/ρ`` — keep ``f = y3`` (with ``y3 = 1``: no fog): it sets the
  depth where the fog begins;
* raising the far end point (``y0 > 0``) caps the fog: ``f`` never drops below ``y0``,
  so the densest fog lets ``y0`` of the scene through (the maximal density);
* the control points ``p1``, ``p2`` shape how fast the fog grows with depth.

The identity ``f(τ) = τ`` is the arc with control points at 1/3 and 2/3 on the
diagonal (:meth:`BezierArc.identity`), and is exact.

Evaluation: the Bézier curve ``B(t) = (x(t), y(t))`` is a function of τ only when
``x(t)`` never decreases; the constructor checks that (``x'(t) ≥ 0`` on ``[0, 1]``)
and raises :class:`~reference.errors.StereofxError` naming the offending points
otherwise. ``f`` is then found by solving ``x(t) = τ`` (bisection, exact to float64
rounding). ``f`` is monotone (non-decreasing in τ, i.e. fog never *decreases* with
depth) exactly when ``y'(t) ≥ 0`` on ``[0, 1]``, which holds whenever
``y0 ≤ y1 ≤ y2 ≤ y3``; non-monotone arcs are allowed (an artistic choice) unless
``require_monotone=True``; :attr:`BezierArc.monotone` reports it.

Reference: Bézier curves as in Farin, *Curves and Surfaces for CAGD* (cited in the
thesis as [103]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import StereofxError

__all__ = ["BezierArc"]


def _derivative_min(c0: float, c1: float, c2: float, c3: float) -> float:
    """Minimum over t ∈ [0, 1] of B'(t)/3 for the 1-D cubic with coefficients c0..c3.

    ``B'(t)/3 = a(1−t)² + 2b(1−t)t + c t²`` with ``a = c1−c0``, ``b = c2−c1``, ``c = c3−c2``
    (a quadratic Bernstein polynomial); its minimum is at an end or at the vertex.
    """
    a, b, c = c1 - c0, c2 - c1, c3 - c2
    cand = [a, c]
    den = a - 2 * b + c  # q(t) = a + 2(b−a)t + (a−2b+c)t²
    if den != 0:
        t = (a - b) / den
        if 0 < t < 1:
            cand.append(a * (1 - t) ** 2 + 2 * b * (1 - t) * t + c * t * t)
    return float(min(cand))


def _as_point(p, name: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in p)
    except (TypeError, ValueError):
        raise StereofxError(f"arc point {name} must be a pair (tau, f), got {p!r}") from None
    if not (np.isfinite(x) and np.isfinite(y) and 0 <= x <= 1 and 0 <= y <= 1):
        raise StereofxError(f"arc point {name} must lie in the unit square [0, 1]², got ({x:g}, {y:g})")
    return (x, y)


@dataclass(frozen=True)
class BezierArc:
    """Cubic Bézier tone arc ``f_α`` on transmittance τ (thesis (4.10), Fig. 4.8).

    Parameters
    ----------
    p0, p1, p2, p3 : (float, float)
        End point, control point, control point, end point as ``(τ, f)`` pairs in
        ``[0, 1]²``, ordered by increasing τ (``x0 < x3``).
    extend : bool or (bool, bool)
        Horizontal end segments on the (low-τ, high-τ) side: ``f = y0`` below ``x0``
        and ``f = y3`` above ``x3``. Without a segment on a side, the arc must reach
        that edge of the square (``x0 = 0`` or ``x3 = 1``).
    require_monotone : bool
        Raise unless ``f`` is non-decreasing in τ.

    Raises
    ------
    StereofxError
        Points outside the unit square, ``x0 ≥ x3``, a curve that folds back in τ (not a
        function of τ), a missing end segment where the arc does not reach the edge, or
        a non-monotone arc with ``require_monotone``.

    Examples
    --------
    >>> arc = BezierArc((0.0, 0.2), (0.3, 0.2), (0.6, 1.0), (0.8, 1.0))
    >>> float(arc(0.9)), float(arc(0.0))
    (1.0, 0.2)
    """

    p0: tuple[float, float]
    p1: tuple[float, float]
    p2: tuple[float, float]
    p3: tuple[float, float]
    extend: tuple[bool, bool] = (True, True)
    require_monotone: bool = False

    def __post_init__(self):
        for name in ("p0", "p1", "p2", "p3"):
            object.__setattr__(self, name, _as_point(getattr(self, name), name))
        ext = self.extend
        if isinstance(ext, (bool, np.bool_, int)):
            ext = (bool(ext), bool(ext))
        else:
            ext = tuple(bool(e) for e in ext)
            if len(ext) != 2:
                raise StereofxError(f"extend must be a bool or a pair of bools, got {self.extend!r}")
        object.__setattr__(self, "extend", ext)
        xs = [p[0] for p in self.points]
        if not xs[0] < xs[3]:
            raise StereofxError(f"arc end points must satisfy x0 < x3 (ordered by increasing tau), got x0={xs[0]:g}, "
                                f"x3={xs[3]:g}")
        if _derivative_min(*xs) < -1e-12:
            raise StereofxError(
                "arc is not a function of tau: its tau coordinate runs backwards somewhere; keep the control "
                f"points' tau between the end points' (x0 ≤ x1, x2 ≤ x3); got x = {tuple(round(x, 6) for x in xs)}")
        if not ext[0] and xs[0] > 0:
            raise StereofxError(f"arc starts at tau={xs[0]:g} > 0 without a horizontal segment; set extend or x0=0")
        if not ext[1] and xs[3] < 1:
            raise StereofxError(f"arc ends at tau={xs[3]:g} < 1 without a horizontal segment; set extend or x3=1")
        if self.require_monotone and not self.monotone:
            raise StereofxError("arc is not monotone in tau (fog would thin out with depth somewhere); "
                                "order the f values y0 ≤ y1 ≤ y2 ≤ y3, got y = "
                                f"{tuple(p[1] for p in self.points)}")

    # -- construction -------------------------------------------------------------
    @classmethod
    def identity(cls) -> "BezierArc":
        """``f(τ) = τ`` exactly (the thesis' default)."""
        return cls((0.0, 0.0), (1 / 3, 1 / 3), (2 / 3, 2 / 3), (1.0, 1.0))

    @classmethod
    def from_flat(cls, values, **kwargs) -> "BezierArc":
        """From ``x0, y0, x1, y1, x2, y2, x3, y3`` (the CLI's ``--arc``)."""
        v = [float(x) for x in values]
        if len(v) != 8:
            raise StereofxError(f"arc needs 8 numbers x0,y0,x1,y1,x2,y2,x3,y3, got {len(v)}")
        return cls((v[0], v[1]), (v[2], v[3]), (v[4], v[5]), (v[6], v[7]), **kwargs)

    def to_dict(self) -> dict:
        """JSON-serialisable form (for recipes); :meth:`from_dict` reverses it."""
        return {"points": [list(p) for p in self.points], "extend": list(self.extend),
                "require_monotone": self.require_monotone}

    @classmethod
    def from_dict(cls, data: dict) -> "BezierArc":
        try:
            pts = data["points"]
            return cls(*pts, extend=tuple(data.get("extend", (True, True))),
                       require_monotone=bool(data.get("require_monotone", False)))
        except (KeyError, TypeError) as exc:
            raise StereofxError(f"arc recipe must be {{'points': [[x, y] × 4], 'extend': [bool, bool]}}, got {data!r}"
                                ) from exc

    # -- properties ---------------------------------------------------------------
    @property
    def points(self) -> tuple[tuple[float, float], ...]:
        return (self.p0, self.p1, self.p2, self.p3)

    @property
    def monotone(self) -> bool:
        """Whether ``f`` is non-decreasing in τ (fog never thins out with depth)."""
        ys = [p[1] for p in self.points]
        return _derivative_min(*ys) >= -1e-12

    @property
    def is_identity(self) -> bool:
        """True when ``f(τ) = τ`` exactly (the renderer then skips the arc)."""
        pts = np.array(self.points)
        return bool(np.allclose(pts[:, 0], pts[:, 1], atol=1e-12, rtol=0) and pts[0, 0] == 0 and pts[3, 0] == 1
                    and np.allclose(pts[:, 0], [0, 1 / 3, 2 / 3, 1], atol=1e-12, rtol=0))

    # -- evaluation ---------------------------------------------------------------
    def curve(self, t) -> tuple[np.ndarray, np.ndarray]:
        """The Bézier curve ``(x(t), y(t))`` for parameters ``t ∈ [0, 1]``."""
        t = np.asarray(t, dtype=np.float64)
        s = 1.0 - t
        b = (s ** 3, 3 * s * s * t, 3 * s * t * t, t ** 3)
        x = sum(w * p[0] for w, p in zip(b, self.points))
        y = sum(w * p[1] for w, p in zip(b, self.points))
        return x, y

    def __call__(self, tau) -> np.ndarray:
        """``f_α(τ)`` for transmittances ``τ`` (any shape; values are clipped to ``[0, 1]``).

        Returns float64 of the same shape. Exact (bisection on ``x(t) = τ`` to float64
        rounding); for whole images use :meth:`lut`.
        """
        tau = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
        (x0, y0), _, _, (x3, y3) = self.points
        lo = np.zeros_like(tau)
        hi = np.ones_like(tau)
        for _ in range(60):  # 2^-60 < float64 resolution on [0, 1]
            mid = 0.5 * (lo + hi)
            xm, _ = self.curve(mid)
            below = xm < tau
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
        _, y = self.curve(0.5 * (lo + hi))
        y = np.where(tau <= x0, y0, np.where(tau >= x3, y3, y))
        return np.clip(y, 0.0, 1.0)

    def lut(self, n: int = 4096) -> np.ndarray:
        """``f_α`` sampled at ``n`` evenly spaced τ in ``[0, 1]`` (float32), for linear interpolation.

        Built from the curve sampled at ``4·n`` parameters (``x(t)`` is monotone, so
        interpolating ``t ↦ (x, y)`` inverts it); cached per arc. Together with the
        renderer's linear interpolation the error is below ~1e-5 for typical arcs at
        the default ``n`` (the tests check it against :meth:`__call__`).
        """
        n = int(n)
        if n < 2:
            raise StereofxError(f"lut size must be ≥ 2, got {n}")
        cached = _LUTS.get((self, n))
        if cached is not None:
            return cached
        t = np.linspace(0.0, 1.0, 4 * n + 1)
        x, y = self.curve(t)
        x = np.maximum.accumulate(x)  # guard against rounding at flat spots
        tau = np.linspace(0.0, 1.0, n)
        (x0, y0), _, _, (x3, y3) = self.points
        f = np.interp(tau, x, y)
        f = np.where(tau <= x0, y0, np.where(tau >= x3, y3, f))
        out = np.clip(f, 0.0, 1.0).astype(np.float32)
        out.flags.writeable = False
        if len(_LUTS) > 64:
            _LUTS.clear()
        _LUTS[(self, n)] = out
        return out


_LUTS: dict = {}
