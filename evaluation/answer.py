"""The answer a benchmark run gives: which refinement to use for which effect, per kind of scene.

Computed from the results table only (never typed), in three steps:

1. **Vacuous pairs out** (:func:`changed_only`). A (scene, effect reference) pair whose effect,
   rendered from ground truth, changes no displayed pixel of the input (row ``part =
   "gt-vs-input"``, ``metric = "changed_fraction"`` = 0; older tables: the runner's "left
   the image unchanged" note) cannot tell refinements apart: every strategy scores 100 dB.
   Its effect rows are dropped before any ranking and the pairs are listed
   (:func:`excluded_pairs`) so the report can warn about them at the top.
2. **Per effect × scene family** (:func:`answer_table`): the strategies are ranked on the
   effect's *depth* part (effect(refined depth) vs effect(ground-truth depth): what the
   refinement decides; a real scene has no other part) with :func:`evaluation.stats.ranking`;
   the recommendation is the tier-1 set; the margins are mean paired differences of the
   leader over the thesis' own choice (:data:`THESIS_CHOICE`) and over the runner-up (rank 2),
   in dB and in FLIP, each with a percentile-bootstrap 95 % CI over blocks. "No measurable
   difference" when tier 1 holds every strategy.
3. **Effect sizes** (:func:`resolvable_db`): the smallest PSNR difference the references'
   noise floor can resolve. With ``F`` the floor (PSNR between two renders of the reference)
   and the leader at ``P`` dB, its error energy is ``m = 10^(−P/10)`` and the reference's
   render-to-render noise ``n = 10^(−F/10)``; a strategy whose error exceeds the leader's by
   less than ``n`` differs from it by less than a second render of the reference differs from
   the first, i.e. by less than ``δ = 10·log10(1 + 10^((P − F)/10))`` dB. Margins below
   ``δ`` are marked. Scenes without a physical reference (real photos) have no floor.
"""

from __future__ import annotations

import re

import numpy as np

from . import stats

__all__ = ["THESIS_CHOICE", "ANSWER_PART", "family_of", "excluded_pairs", "changed_only", "resolvable_db",
           "paired_margin", "answer_table"]

#: the refinement the thesis uses for each effect (§4.3, §5.3, §6.3)
THESIS_CHOICE = {"fog": "segment-median", "bokeh": "matting-layered", "star": "joint-bilateral"}
#: the part of the error split the answer ranks by
ANSWER_PART = "depth"
_PAIR = ["dataset", "scene", "effect", "reference"]
_SYNTH = re.compile(r"^(?P<family>[a-z_]+)-\d{3,}$")


def family_of(dataset: str, scene: str) -> str:
    """Scene family: a synthetic scene's family (``night_street-00003`` → ``night_street``);
    a real scene's data set, marked real (``middlebury (real)``)."""
    m = _SYNTH.match(str(scene))
    if m:
        return m.group("family")
    return f"{dataset or 'data'} (real)"


def _with_family(df):
    return df.assign(family=[family_of(d, s) for d, s in zip(df["dataset"], df["scene"])])


def excluded_pairs(df):
    """``(dataset, scene, effect, reference)`` pairs whose effect from ground truth changed
    nothing, as a DataFrame (with ``family``)."""
    import pandas as pd

    ch = df[(df["kind"] == "effect") & (df["metric"] == "changed_fraction") & (df["status"] == "ok")]
    bad = ch.groupby(_PAIR)["value"].max()
    bad = bad[bad <= 0.0].reset_index()[_PAIR]
    recorded = set(map(tuple, ch[_PAIR].drop_duplicates().to_numpy()))
    # tables written before the changed fraction was recorded: the runner's note
    nt = df[(df["kind"] == "note") & df["note"].astype(str).str.contains("left the image unchanged")]
    old = nt[_PAIR].drop_duplicates()
    old = old[[tuple(r) not in recorded for r in old.to_numpy()]]
    out = pd.concat([bad, old], ignore_index=True).drop_duplicates().sort_values(_PAIR).reset_index(drop=True)
    return _with_family(out) if len(out) else out.assign(family=[])


def changed_only(df):
    """``(table, excluded)``: the table without the effect rows of :func:`excluded_pairs`."""
    ex = excluded_pairs(df)
    if not len(ex):
        return df, ex
    keys = set(map(tuple, ex[_PAIR].to_numpy()))
    drop = (df["kind"] == "effect") & np.array([tuple(r) in keys for r in df[_PAIR].to_numpy()], dtype=bool)
    return df[~drop], ex


def resolvable_db(psnr_db: float, floor_db: float) -> float:
    """Smallest PSNR difference below a result at ``psnr_db`` that a reference with noise
    floor ``floor_db`` resolves (module doc, step 3); NaN without a floor."""
    if not (np.isfinite(psnr_db) and np.isfinite(floor_db)):
        return float("nan")
    return float(10.0 * np.log10(1.0 + 10.0 ** ((min(psnr_db, stats.PSNR_CAP) - floor_db) / 10.0)))


def paired_margin(df, a: str, b: str, *, effect: str, metric: str, part: str = ANSWER_PART, seed: int = 0):
    """How much better ``a`` is than ``b`` (positive = better, in the metric's unit: dB for
    PSNR, FLIP units for FLIP), as ``(mean, ci_low, ci_high, n)`` over their shared blocks."""
    wide = stats.blocks(df, kind="effect", metric=metric, effect=effect, part=part)
    if wide.empty or a not in wide or b not in wide:
        return float("nan"), float("nan"), float("nan"), 0
    pair = wide[[a, b]].dropna()
    d = (pair[a] - pair[b]).to_numpy() if stats.higher_is_better(metric) else (pair[b] - pair[a]).to_numpy()
    if not d.size:
        return float("nan"), float("nan"), float("nan"), 0
    lo, hi = stats.bootstrap_ci(d, seed=seed)
    return float(d.mean()), lo, hi, int(d.size)


def _floor(df, effect: str) -> float:
    f = df[(df["kind"] == "effect") & (df["effect"] == effect) & (df["metric"] == "psnr")
           & (df["status"] == "ok")]["noise_floor_db"].astype(float)
    f = f[np.isfinite(f)]
    return float(f.mean()) if len(f) else float("nan")


def answer_table(df, *, metric: str = "psnr", alpha: float = 0.05, seed: int = 0):
    """One row per effect × scene family (and per effect over all scenes when there are
    several families): the recommendation and its margins (module doc). Vacuous pairs are
    excluded first."""
    import pandas as pd

    cols = ["effect", "family", "scenes", "blocks", "recommended", "verdict", "leader", "leader_mean",
            "thesis_choice", "thesis_tier", "vs_thesis", "vs_thesis_ci_low", "vs_thesis_ci_high", "vs_thesis_flip",
            "runner_up", "vs_runner_up", "vs_runner_up_ci_low", "vs_runner_up_ci_high", "vs_runner_up_flip",
            "noise_floor_db", "resolvable_db", "below_floor", "unit"]
    if "kind" not in df or not len(df):
        return pd.DataFrame(columns=cols)
    kept, _ = changed_only(df)
    eff = kept[(kept["kind"] == "effect") & (kept["status"] == "ok") & (kept["part"] == ANSWER_PART)
               & (kept["metric"] == metric)]
    if eff.empty:
        return pd.DataFrame(columns=cols)
    kept = _with_family(kept)
    rows = []
    for effect in sorted(set(eff["effect"]) - {""}):
        fams = sorted(set(_with_family(eff[eff["effect"] == effect])["family"]))
        groups = [(f, kept[kept["family"] == f]) for f in fams]
        if len(fams) > 1:
            groups.append(("all scenes", kept))
        for fam, sub in groups:
            r = stats.ranking(sub, kind="effect", metric=metric, effect=effect, part=ANSWER_PART, alpha=alpha,
                              seed=seed)
            if not len(r):
                continue
            scored = sub[(sub["kind"] == "effect") & (sub["effect"] == effect) & (sub["part"] == ANSWER_PART)
                         & (sub["metric"] == metric) & (sub["status"] == "ok")]
            leader = str(r["refiner"].iloc[0])
            tier1 = [str(m) for m in r.loc[r["tier"] == 1, "refiner"]]
            everything = len(tier1) == len(r)
            thesis = THESIS_CHOICE.get(effect, "")
            t_tier = int(r.loc[r["refiner"] == thesis, "tier"].iloc[0]) if (r["refiner"] == thesis).any() else None
            vt = paired_margin(sub, leader, thesis, effect=effect, metric=metric, seed=seed) if t_tier else (np.nan,) * 3
            vt_f = paired_margin(sub, leader, thesis, effect=effect, metric="flip", seed=seed) if t_tier else (np.nan,)
            runner = str(r["refiner"].iloc[1]) if len(r) > 1 else ""
            vr = paired_margin(sub, leader, runner, effect=effect, metric=metric, seed=seed) if runner else (np.nan,) * 3
            vr_f = paired_margin(sub, leader, runner, effect=effect, metric="flip", seed=seed) if runner else (np.nan,)
            floor = _floor(sub, effect)
            lead_mean = float(r["mean"].iloc[0])
            delta = resolvable_db(lead_mean, floor) if metric == "psnr" else float("nan")
            below = [name for name, m in (("thesis", vt[0]), ("runner-up", vr[0]))
                     if np.isfinite(delta) and np.isfinite(m) and abs(m) < delta]
            rows.append({
                "effect": effect, "family": fam,
                "scenes": int(scored[["dataset", "scene"]].drop_duplicates().shape[0]),
                "blocks": int(r["n"].max()),
                "recommended": ", ".join(tier1),
                "verdict": "no measurable difference" if everything else f"use {' or '.join(tier1)}",
                "leader": leader, "leader_mean": lead_mean,
                "thesis_choice": thesis, "thesis_tier": t_tier if t_tier is not None else np.nan,
                "vs_thesis": vt[0], "vs_thesis_ci_low": vt[1], "vs_thesis_ci_high": vt[2], "vs_thesis_flip": vt_f[0],
                "runner_up": runner, "vs_runner_up": vr[0], "vs_runner_up_ci_low": vr[1],
                "vs_runner_up_ci_high": vr[2], "vs_runner_up_flip": vr_f[0],
                "noise_floor_db": floor, "resolvable_db": delta, "below_floor": ", ".join(below),
                "unit": "dB" if metric == "psnr" else metric,
            })
    return pd.DataFrame(rows, columns=cols)
