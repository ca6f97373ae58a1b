"""Scales from paired comparisons: Bradley–Terry (MM algorithm) and Thurstone Case V with bootstrap
intervals, and the JOD scale with observer screening (:mod:`study.scaling`)."""

from __future__ import annotations

from scipy import stats
import numpy as np
import pandas as pd

from .tables import is_responses
from reference.errors import StereofxError


def bradley_terry(wins: np.ndarray, *, iterations: int = 1000, tol: float = 1e-10, prior: float = 0.5) -> np.ndarray:
    """Bradley–Terry strengths by Hunter's (2004) MM algorithm; returns log-strengths, mean 0.

    Parameters
    ----------
    wins : (K, K) array
        ``wins[i, j]`` = times condition i was chosen over j.
    prior : float
        Pseudo-wins added in both directions of every compared pair (0 = plain maximum likelihood,
        which diverges when a condition always wins).
    """
    w = np.asarray(wins, dtype=float).copy()
    k = w.shape[0]
    compared = (w + w.T) > 0
    np.fill_diagonal(compared, False)
    w[compared] += prior  # a symmetric pseudo-count keeps a never-beaten condition finite
    n = w + w.T
    total = w.sum(axis=1)
    p = np.ones(k)
    for _ in range(iterations):
        den = (n / (p[:, None] + p[None, :]) * compared).sum(axis=1)
        new = np.where(den > 0, total / np.where(den > 0, den, 1), p)
        new /= np.exp(np.mean(np.log(new)))
        if np.max(np.abs(new - p)) < tol:
            p = new
            break
        p = new
    lg = np.log(p)
    return lg - lg.mean()


def thurstone(wins: np.ndarray) -> np.ndarray:
    """Thurstone Case V scale by Mosteller's method: mean of probit(P[i beats j]); mean 0."""
    w = np.asarray(wins, dtype=float)
    n = w + w.T
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(n > 0, (w + 0.5) / (n + 1.0), 0.5)
    np.fill_diagonal(p, 0.5)
    z = stats.norm.ppf(p)
    s = z.mean(axis=1)
    return s - s.mean()


def _vote_wins(g: pd.DataFrame) -> tuple[list[str], list[tuple[int, int, int, int]], np.ndarray]:
    """A vote table's conditions, its pairs as ``(i, j, votes_i, votes_j)`` and the win matrix
    (``wins[i, j]``: times ``i`` was chosen over ``j``)."""
    conds = sorted(set(g["cond_a"]) | set(g["cond_b"]))
    ix = {c: i for i, c in enumerate(conds)}
    pairs = [(ix[a], ix[b], int(va), int(vb)) for a, b, va, vb in
             zip(g["cond_a"], g["cond_b"], g["votes_a"], g["votes_b"])]
    wins = np.zeros((len(conds), len(conds)))
    for i, j, va, vb in pairs:
        wins[i, j] += va
        wins[j, i] += vb
    return conds, pairs, wins


def _resampled_wins(pairs, n: int, rng: np.random.Generator) -> np.ndarray:
    """One bootstrap draw of a vote table's win matrix: each pair's votes resampled binomially
    (a vote table has no observers to resample)."""
    w = np.zeros((n, n))
    for i, j, va, vb in pairs:
        k = rng.binomial(va + vb, va / (va + vb)) if va + vb else 0
        w[i, j] += k
        w[j, i] += va + vb - k
    return w


def scaling(df: pd.DataFrame, *, bootstrap: int = 1000, seed: int = 0, confidence: float = 0.95) -> pd.DataFrame:
    """Bradley–Terry and Thurstone scales per part with bootstrap percentile intervals.

    ``df`` is responses (bootstrap resamples participants) or a vote table (bootstrap
    resamples each pair's votes binomially).
    """
    rng = np.random.default_rng(seed)
    rows = []
    if is_responses(df):
        d = df[df["kind"] == "main"] if "kind" in df.columns else df
        groups = d.groupby("part", sort=False)
    else:
        groups = df.groupby("part", sort=False)
    for part, g in groups:
        if is_responses(df):
            conds = sorted(set(g["left_cond"]) | set(g["right_cond"]))
            ix = {c: i for i, c in enumerate(conds)}
            loser = np.where(g["chosen_cond"] == g["left_cond"], g["right_cond"], g["left_cond"])
            wi = g["chosen_cond"].map(ix).to_numpy()
            li = pd.Series(loser).map(ix).to_numpy()
            parts = g["participant"].to_numpy()
            uniq, inv = np.unique(parts, return_inverse=True)
            per = np.zeros((uniq.size, len(conds), len(conds)))
            np.add.at(per, (inv, wi, li), 1)
            wins = per.sum(axis=0)

            def draw():
                return per[rng.integers(0, uniq.size, uniq.size)].sum(axis=0)
        else:
            conds, pairs, wins = _vote_wins(g)

            def draw():
                return _resampled_wins(pairs, len(conds), rng)
        bt, th = bradley_terry(wins), thurstone(wins)
        boots_bt = np.array([bradley_terry(draw(), iterations=200, tol=1e-8) for _ in range(bootstrap)]) if bootstrap else None
        q = [(1 - confidence) / 2 * 100, (1 + confidence) / 2 * 100]
        for i, c in enumerate(conds):
            row = {"part": part, "condition": c, "bt_log_strength": bt[i], "thurstone": th[i]}
            if boots_bt is not None:
                lo, hi = np.percentile(boots_bt[:, i], q)
                row.update({"bt_lo": lo, "bt_hi": hi})
            rows.append(row)
    return pd.DataFrame(rows)


def _per_observer(g: pd.DataFrame, conds: list[str], observers: list[str]) -> np.ndarray:
    """(P, K, K) counts: ``[p, i, j]`` = times observer p chose condition i over j in ``g``."""
    ix = {c: i for i, c in enumerate(conds)}
    ox = {o: i for i, o in enumerate(observers)}
    per = np.zeros((len(observers), len(conds), len(conds)))
    loser = np.where(g["chosen_cond"] == g["left_cond"], g["right_cond"], g["left_cond"])
    np.add.at(per, (g["participant"].map(ox).to_numpy(), g["chosen_cond"].map(ix).to_numpy(),
                    pd.Series(loser).map(ix).to_numpy()), 1)
    return per


def jod_analysis(df: pd.DataFrame, *, bootstrap: int = 1000, seed: int = 0, confidence: float = 0.95,
                 screen: bool = True, outlier_iqr: float | None = None) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """JOD scale per part (conditions pooled over items) with observer screening and bootstrap intervals.

    From responses: pwcmp's outlier analysis (:func:`study.scaling.screen_observers`, the
    part's items as scenes) flags observers; the scale is fitted on the others, with percentile
    intervals over resampled observers. From a vote table: no screening; each pair's votes
    are resampled binomially. Returns ``(jod, observers)``: columns part, condition, jod, jod_lo,
    jod_hi, observers, outliers_removed; and per participant and part their mean log-likelihood,
    distance and outlier flag (None for a vote table).
    """
    from study.scaling import jod_bootstrap, jod_scale, screen_observers

    rng = np.random.default_rng(seed)
    rows, obs_rows = [], []
    q = [(1 - confidence) / 2 * 100, (1 + confidence) / 2 * 100]
    resp = is_responses(df)
    d = (df[df["kind"] == "main"] if "kind" in df.columns else df) if resp else df
    for part, g in d.groupby("part", sort=False):
        if resp:
            conds = sorted(set(g["left_cond"]) | set(g["right_cond"]))
            observers = sorted(g["participant"].unique())
            per = _per_observer(g, conds, observers)
            keep = np.ones(len(observers), bool)
            if screen and len(observers) >= 3:
                scenes = [_per_observer(gi, conds, observers) for _, gi in g.groupby("item", sort=False)]
                scr = screen_observers(scenes) if outlier_iqr is None else screen_observers(scenes,
                                                                                             threshold=outlier_iqr)
                keep = ~scr["outlier"]
                obs_rows += [{"part": part, "participant": o, "loglik_per_comparison": scr["loglik"][i],
                              "dist_iqr": scr["dist"][i], "outlier": bool(scr["outlier"][i])}
                             for i, o in enumerate(observers)]
            try:
                res = jod_bootstrap(per[keep], bootstrap=bootstrap, seed=rng, confidence=confidence)
            except StereofxError:
                continue
            lo, hi = res.get("lo"), res.get("hi")
            n_obs, removed = int(keep.sum()), int((~keep).sum())
        else:
            conds, pairs, wins = _vote_wins(g)
            res = {"jod": jod_scale(wins)}
            lo = hi = None
            if bootstrap:
                samples = [jod_scale(_resampled_wins(pairs, len(conds), rng)) for _ in range(bootstrap)]
                lo, hi = np.percentile(samples, q[0], axis=0), np.percentile(samples, q[1], axis=0)
            n_obs, removed = None, 0
        for c, i in zip(conds, range(len(conds))):
            rows.append({"part": part, "condition": c, "jod": float(res["jod"][i]),
                         "jod_lo": float(lo[i]) if lo is not None else np.nan,
                         "jod_hi": float(hi[i]) if hi is not None else np.nan,
                         "observers": n_obs, "outliers_removed": removed})
    return pd.DataFrame(rows), (pd.DataFrame(obs_rows) if resp and obs_rows else None)
