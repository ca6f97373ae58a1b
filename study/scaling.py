"""JOD scaling of pairwise comparisons (Thurstone Case V in pwcmp's units), observer screening, exports.

The model (Thurstone 1927, Case V) gives each condition ``i`` a quality ``q_i``; an observer
prefers ``i`` over ``j`` with probability ``Φ((q_i − q_j) / σ)``. In **JOD** units
(just-objectionable differences, the unit of Mantiuk's *pwcmp*, Pérez-Ortiz & Mantiuk 2017)
``σ = 1 / Φ⁻¹(0.75) ≈ 1.4826``, so a difference of 1 JOD means that 75 % of observers prefer
the better condition. The scale is fitted by maximum likelihood on the comparison count
matrix (``C[i, j]`` = times ``i`` was chosen over ``j``), with the first condition fixed at 0
as pwcmp does (only differences are meaningful).

* :func:`jod_scale` — the maximum-likelihood fit (closed form for two conditions:
  ``q_1 − q_0 = σ Φ⁻¹(C[1, 0] / n)``);
* :func:`screen_observers` — pwcmp's leave-one-out outlier analysis: each observer's
  log-likelihood under the scale of all the others, and the distance below the first
  quartile in inter-quartile ranges (flagged above :data:`OUTLIER_IQR`);
* :func:`jod_bootstrap` — percentile intervals with observers resampled;
* :func:`to_pwcmp` / :func:`to_choix` — the input formats of pwcmp (a count matrix per
  scene, conditions as rows and columns) and of the Python package choix (a list of
  ``(winner, loser)`` index pairs).

References
----------
Thurstone, L. L. (1927). A law of comparative judgment. Psychol. Rev. 34.
Pérez-Ortiz, M., Mantiuk, R. K. (2017). A practical guide and software for analysing pairwise
comparison experiments. arXiv:1712.03686 (pwcmp).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special, stats

from reference.errors import StereofxError

#: σ of the observer's noise in JOD units: Φ(1 / σ) = 0.75
JOD_SIGMA = float(1.0 / special.ndtri(0.75))
#: an observer is flagged when its log-likelihood is this many inter-quartile ranges below the first quartile.
#: Tukey's far-out fence (3), not the 1.5 of pwcmp's examples: with 1.5, 11 of 80 (observer, part)
#: entries of 40 identical simulated observers were flagged in the README's pilot; with 3, 4.
OUTLIER_IQR = 3.0


def _counts(counts) -> np.ndarray:
    c = np.asarray(counts, dtype=float)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] < 2:
        raise StereofxError(f"comparison counts must be a square (K, K) matrix with K >= 2, got shape {c.shape}")
    if not np.isfinite(c).all() or (c < 0).any():
        raise StereofxError("comparison counts must be finite and >= 0")
    return c


def _connected(n: np.ndarray) -> bool:
    k = n.shape[0]
    seen, todo = {0}, [0]
    while todo:
        i = todo.pop()
        for j in np.nonzero(n[i] > 0)[0]:
            if j not in seen:
                seen.add(int(j))
                todo.append(int(j))
    return len(seen) == k


def jod_scale(counts, *, pseudo_count: float | None = None, sigma: float = JOD_SIGMA) -> np.ndarray:
    """Maximum-likelihood Thurstone Case V scale in JOD units, first condition at 0.

    Parameters
    ----------
    counts : (K, K) array
        ``counts[i, j]`` = times condition ``i`` was chosen over ``j`` (pwcmp's matrix).
    pseudo_count : float, optional
        Votes added in both directions of every compared pair. ``None`` (default): 0, unless
        some compared pair is unanimous (its maximum-likelihood distance is infinite), then 0.5
        (which makes a two-condition scale equal to Mosteller's ``(w + ½) / (n + 1)``).
    sigma : float
        Observer noise; the default makes 1 unit = 75 % preference (JOD).

    Returns
    -------
    (K,) float array
        Qualities in JOD, ``q[0] = 0``.

    Examples
    --------
    >>> round(float(jod_scale([[0, 15], [45, 0]])[1]), 6)   # 45 of 60 prefer condition 1
    1.0
    """
    c = _counts(counts)
    k = c.shape[0]
    np.fill_diagonal(c, 0.0)
    n = c + c.T
    if not _connected(n):
        raise StereofxError("the comparisons do not connect every condition; a common scale needs a connected design")
    compared = n > 0
    if pseudo_count is None:
        unanimous = compared & ((c == 0) | (c.T == 0))
        pseudo_count = 0.5 if unanimous.any() else 0.0
    c = c + pseudo_count * compared
    iu = np.triu_indices(k, 1)
    sel = compared[iu]
    ii, jj = iu[0][sel], iu[1][sel]
    wij, wji = c[ii, jj], c[jj, ii]
    if k == 2:  # closed form: Φ((q1 − q0)/σ) = share of votes for condition 1
        return np.array([0.0, sigma * special.ndtri(wji[0] / (wij[0] + wji[0]))])
    return sigma * _newton_probit(k, ii, jj, wij, wji)


def _newton_probit(k, ii, jj, wij, wji, *, iterations: int = 100, tol: float = 1e-12) -> np.ndarray:
    """Maximum-likelihood probit (Case V, unit noise) qualities, q[0] = 0, by damped Newton steps.

    The negative log-likelihood ``−Σ w_ij log Φ(q_i − q_j) + w_ji log Φ(q_j − q_i)`` is convex,
    so Newton's method with step halving converges from zero; with λ(x) = φ(x)/Φ(x) the
    derivative along a pair is ``−w_ij λ(d) + w_ji λ(−d)`` and the curvature
    ``w_ij λ(d)(d + λ(d)) + w_ji λ(−d)(λ(−d) − d)`` (positive).
    """
    def lam(x):
        return np.exp(-0.5 * x * x - 0.5 * np.log(2 * np.pi) - special.log_ndtr(x))

    def f(q):
        d = q[ii] - q[jj]
        return -(wij * special.log_ndtr(d) + wji * special.log_ndtr(-d)).sum()

    q = np.zeros(k)
    fq = f(q)
    for _ in range(iterations):
        d = q[ii] - q[jj]
        lp, lm = lam(d), lam(-d)
        gd = -wij * lp + wji * lm
        hd = wij * lp * (d + lp) + wji * lm * (lm - d)
        g = np.zeros(k)
        np.add.at(g, ii, gd)
        np.add.at(g, jj, -gd)
        h = np.zeros((k, k))
        np.add.at(h, (ii, ii), hd)
        np.add.at(h, (jj, jj), hd)
        np.add.at(h, (ii, jj), -hd)
        np.add.at(h, (jj, ii), -hd)
        step = np.zeros(k)
        step[1:] = np.linalg.solve(h[1:, 1:] + 1e-12 * np.eye(k - 1), g[1:])
        t = 1.0
        while True:
            new = q - t * step
            fn = f(new)
            if fn <= fq + 1e-15 or t < 1e-8:
                break
            t *= 0.5
        q, done = new, abs(fq - fn) < tol * max(1.0, abs(fq))
        fq = fn
        if done and np.max(np.abs(t * step)) < 1e-9:
            break
    return q


def _loglik(per_obs: np.ndarray, q: np.ndarray, sigma: float) -> tuple[float, int]:
    """Binomial log-likelihood (natural log) of one observer's count matrix under scale ``q``."""
    k = q.size
    iu = np.triu_indices(k, 1)
    a, b = per_obs[iu], per_obs.T[iu]
    n = a + b
    sel = n > 0
    d = (q[:, None] - q[None, :])[iu] / sigma
    ll = stats.binom.logpmf(a[sel], n[sel], special.ndtr(d[sel]))
    return float(np.maximum(ll, math.log(1e-200)).sum()), int(n[sel].sum())


def screen_observers(per_observer, *, threshold: float = OUTLIER_IQR, sigma: float = JOD_SIGMA) -> dict:
    """pwcmp's outlier analysis: leave-one-out log-likelihood of each observer.

    Parameters
    ----------
    per_observer : (P, K, K) array, or a list of them (one per scene, same observers)
        Each observer's comparison counts. With several scenes the log-likelihoods add up.
    threshold : float
        Flag observers whose mean log-likelihood per comparison is more than ``threshold``
        inter-quartile ranges below the first quartile (default :data:`OUTLIER_IQR` = 3; pwcmp's
        examples use 1.5).

    Returns
    -------
    dict
        ``loglik`` (P,) natural-log likelihood per comparison (pwcmp sums log10 likelihoods;
        the mean per comparison keeps observers with fewer answers comparable),
        ``dist`` (P,) distance below the first quartile in IQRs (0 above it), ``outlier`` (P,) bool.
    """
    if not (np.isfinite(threshold) and threshold > 0):
        raise StereofxError(f"outlier threshold must be a number of IQRs > 0, got {threshold}")
    scenes = per_observer if isinstance(per_observer, (list, tuple)) else [per_observer]
    scenes = [np.asarray(s, dtype=float) for s in scenes]
    p = scenes[0].shape[0]
    if p < 3 or any(s.ndim != 3 or s.shape[0] != p for s in scenes):
        raise StereofxError("observer screening needs (P, K, K) counts with the same P >= 3 observers per scene")
    ll, nn = np.zeros(p), np.zeros(p)
    for s in scenes:
        total = s.sum(axis=0)
        for o in range(p):
            own = s[o]
            if own.sum() == 0:
                continue
            rest = total - own
            try:
                q = jod_scale(rest, sigma=sigma)
            except StereofxError:  # the others alone do not connect the design: no verdict here
                continue
            l, n = _loglik(own, q, sigma)
            ll[o] += l
            nn[o] += n
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_ll = np.where(nn > 0, ll / np.where(nn > 0, nn, 1), np.nan)
    ok = np.isfinite(mean_ll)
    q1 = float(np.quantile(mean_ll[ok], 0.25)) if ok.any() else np.nan
    iqr = float(np.subtract(*np.quantile(mean_ll[ok], [0.75, 0.25]))) if ok.any() else np.nan
    dist = np.where(ok & (mean_ll < q1), (q1 - mean_ll) / max(iqr, 1e-12), 0.0)
    return {"loglik": mean_ll, "dist": dist, "outlier": dist > threshold}


def jod_bootstrap(per_observer, *, bootstrap: int = 1000, seed=0, confidence: float = 0.95,
                  sigma: float = JOD_SIGMA) -> dict:
    """JOD scale of the summed counts with percentile intervals, observers resampled.

    Parameters
    ----------
    per_observer : (P, K, K) array
    bootstrap : int
        Resamples (0: no intervals).
    seed : int, Generator or None
        Randomness of the resampling.

    Returns
    -------
    dict
        ``jod`` (K,), and with ``bootstrap > 0`` ``lo``, ``hi`` (K,) and ``samples`` (B, K).
    """
    per = np.asarray(per_observer, dtype=float)
    if per.ndim != 3:
        raise StereofxError(f"per-observer counts must be (P, K, K), got shape {per.shape}")
    q = jod_scale(per.sum(axis=0), sigma=sigma)
    out = {"jod": q}
    if bootstrap:
        rng = np.random.default_rng(seed)
        samples = []
        for _ in range(bootstrap):
            draw = per[rng.integers(0, per.shape[0], per.shape[0])].sum(axis=0)
            try:
                samples.append(jod_scale(draw, sigma=sigma))
            except StereofxError:  # a resample that lost a link of the design
                continue
        s = np.array(samples)
        a = (1 - confidence) / 2 * 100
        out.update({"samples": s, "lo": np.percentile(s, a, axis=0), "hi": np.percentile(s, 100 - a, axis=0)})
    return out


def to_pwcmp(conditions, counts) -> str:
    """pwcmp's input for one scene as CSV text: a header of condition names, then the K×K matrix.

    ``M(i, j)`` = times condition ``i`` was selected as better than ``j`` (pwcmp's ``pw_scale(M)``);
    put a reference condition first if there is one (pwcmp fixes the first at 0).
    """
    c = _counts(counts)
    if len(conditions) != c.shape[0]:
        raise StereofxError(f"{len(conditions)} condition names for a {c.shape[0]}×{c.shape[0]} matrix")
    lines = [",".join(str(x) for x in conditions)]
    lines += [",".join(str(int(v)) if float(v).is_integer() else repr(float(v)) for v in row) for row in c]
    return "\n".join(lines) + "\n"


def to_choix(conditions, counts) -> dict:
    """choix's input: ``{"items": [names], "n_items": K, "pairs": [[winner, loser], ...]}``.

    Pass ``pairs`` to e.g. ``choix.ilsr_pairwise(n_items, pairs)``; one pair per vote.
    """
    c = _counts(counts)
    if len(conditions) != c.shape[0] or not all(float(v).is_integer() for v in c.ravel()):
        raise StereofxError("choix pairs need integer counts and one name per condition")
    pairs = [[int(i), int(j)] for i in range(c.shape[0]) for j in range(c.shape[0]) if i != j
             for _ in range(int(c[i, j]))]
    return {"items": [str(x) for x in conditions], "n_items": int(c.shape[0]), "pairs": pairs}


def counts_from_pairs(n_items: int, pairs) -> np.ndarray:
    """The count matrix of a list of ``(winner, loser)`` pairs (the inverse of :func:`to_choix`)."""
    c = np.zeros((int(n_items), int(n_items)))
    for w, l in pairs:
        c[int(w), int(l)] += 1
    return c
