"""JOD scaling (Thurstone Case V in pwcmp's units): closed forms, the thesis' Table 7.1, screening, exports."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from reference.errors import StereofxError
from study.analysis import analyze, jod_analysis, thesis_table, thurstone
from study.scaling import (
    JOD_SIGMA,
    counts_from_pairs,
    jod_bootstrap,
    jod_scale,
    screen_observers,
    to_choix,
    to_pwcmp,
)


def test_one_jod_is_75_percent():
    assert stats.norm.cdf(1 / JOD_SIGMA) == pytest.approx(0.75, abs=1e-12)
    assert JOD_SIGMA == pytest.approx(1.4826, abs=1e-4)  # pwcmp's sigma_cdf


@pytest.mark.parametrize("k,n", [(45, 60), (30, 60), (12, 40), (59, 60), (1, 7)])
def test_two_conditions_closed_form(k, n):
    """Two conditions, k of n votes for the second: q1 − q0 = σ Φ⁻¹(k / n), in JOD."""
    q = jod_scale([[0, n - k], [k, 0]])
    assert q[0] == 0.0
    assert q[1] == pytest.approx(JOD_SIGMA * stats.norm.ppf(k / n), abs=1e-9)
    if k == 45 and n == 60:
        assert q[1] == pytest.approx(1.0, abs=1e-9)  # 75 % prefer: exactly one JOD


def test_maximum_likelihood_beats_any_other_scale():
    """Three or more conditions: the fitted scale maximises the Case V likelihood (checked against perturbations)."""
    c = np.array([[0, 12, 20, 5], [18, 0, 25, 9], [10, 5, 0, 3], [25, 21, 27, 0]], float)
    q = jod_scale(c)

    def ll(q):
        d = (q[:, None] - q[None, :]) / JOD_SIGMA
        return float((c * stats.norm.logcdf(d)).sum())

    best = ll(q)
    rng = np.random.default_rng(3)
    for _ in range(50):
        p = q + np.concatenate([[0], rng.normal(0, 0.05, 3)])
        assert ll(p) < best
    # the gradient vanishes: a finite-difference check of optimality
    for i in range(1, 4):
        e = np.zeros(4)
        e[i] = 1e-5
        assert abs(ll(q + e) - ll(q - e)) / 2e-5 < 1e-3


def test_recovers_known_qualities_from_simulated_votes():
    rng = np.random.default_rng(0)
    truth = np.array([0.0, 1.0, 2.5, -0.5])
    c = np.zeros((4, 4))
    for i in range(4):
        for j in range(i + 1, 4):
            k = rng.binomial(4000, stats.norm.cdf((truth[i] - truth[j]) / JOD_SIGMA))
            c[i, j], c[j, i] = k, 4000 - k
    assert np.allclose(jod_scale(c), truth, atol=0.05)


def test_table_7_1_against_the_existing_thurstone_scale():
    """On the thesis' Table 7.1 the JOD scale is the Mosteller Thurstone scale of the kit in other units.

    Per item (two conditions, pseudo-count ½ like Mosteller's (w + ½)/(n + 1)): identical after
    dividing by σ. Per part, pooled over the ten items (no unanimous pair, so no pseudo-count):
    equal up to Mosteller's continuity correction.
    """
    t = thesis_table()
    for r in t.itertuples(index=False):
        wins = np.array([[0, r.votes_a], [r.votes_b, 0]], float)  # condition 0 = ours
        jod = jod_scale(wins, pseudo_count=0.5)
        th = thurstone(wins)
        assert (jod[0] - jod[1]) / JOD_SIGMA == pytest.approx(th[0] - th[1], abs=1e-9)
    a = analyze(t, bootstrap=200, seed=0)
    for part in ("bokeh", "fog", "star"):
        s = a.scaling[a.scaling["part"] == part].set_index("condition")
        j = a.jod[a.jod["part"] == part].set_index("condition")
        d_jod = j.loc["ours", "jod"] - j.loc["baseline", "jod"]
        d_th = s.loc["ours", "thurstone"] - s.loc["baseline", "thurstone"]
        assert d_jod / JOD_SIGMA == pytest.approx(d_th, abs=0.005)
        x, n = t[t.part == part].votes_a.sum(), 590
        assert d_jod == pytest.approx(JOD_SIGMA * stats.norm.ppf(x / n), abs=1e-9)
        assert j.loc["baseline", "jod"] == 0.0  # sorted first: pwcmp's fixed condition
        assert j.loc["ours", "jod_lo"] < d_jod < j.loc["ours", "jod_hi"]
    # the order of the parts' effects agrees with the thesis' mean deltas (bokeh 40.2 > fog 27.0 > star 19.4)
    diffs = {p: float(a.jod[(a.jod.part == p) & (a.jod.condition == "ours")].jod.iloc[0]
                      - a.jod[(a.jod.part == p) & (a.jod.condition == "baseline")].jod.iloc[0])
             for p in ("bokeh", "fog", "star")}
    assert diffs["bokeh"] > diffs["fog"] > diffs["star"] > 0


def _simulate_observers(n_obs, truth, *, reps, outliers=(), seed=0):
    rng = np.random.default_rng(seed)
    k = truth.size
    per = np.zeros((n_obs, k, k))
    for o in range(n_obs):
        q = -truth if o in outliers else truth  # an outlier answers the other way round
        for i in range(k):
            for j in range(i + 1, k):
                w = rng.binomial(reps, stats.norm.cdf((q[i] - q[j]) / JOD_SIGMA))
                per[o, i, j], per[o, j, i] = w, reps - w
    return per


def test_screening_flags_the_observer_who_answers_the_other_way():
    per = _simulate_observers(20, np.array([0.0, 1.0, 2.0, 3.0]), reps=2, outliers={7})
    s = screen_observers(per)
    assert s["outlier"][7] and s["dist"][7] == s["dist"].max() and s["dist"][7] > 3
    assert s["outlier"].sum() <= 3
    # several scenes with the same observers: likelihoods add up and the verdict sharpens
    scenes = [_simulate_observers(20, np.array([0.0, 1.0, 2.0, 3.0]), reps=2, outliers={7}, seed=s0)
              for s0 in range(3)]
    s3 = screen_observers(scenes)
    assert s3["outlier"][7] and s3["dist"][7] > s["dist"][7] * 0.8


def test_bootstrap_interval_covers_the_truth():
    truth = np.array([0.0, 0.8, 1.6])
    per = _simulate_observers(40, truth, reps=3, seed=1)
    b = jod_bootstrap(per, bootstrap=300, seed=2)
    assert np.all(b["lo"][1:] < truth[1:]) and np.all(truth[1:] < b["hi"][1:])
    assert np.all(b["lo"] <= b["jod"]) and np.all(b["jod"] <= b["hi"])
    again = jod_bootstrap(per, bootstrap=300, seed=2)
    assert np.array_equal(again["lo"], b["lo"])  # same seed, same interval


def test_screening_in_the_analysis_removes_the_outlier():
    from study.design import normalise_manifest
    from study.testing import simulate_responses

    m = normalise_manifest({"parts": [{"name": "fog", "items": [
        {"id": str(i), "conditions": {"a": f"{i}a.png", "b": f"{i}b.png", "c": f"{i}c.png"}} for i in range(8)]}]})
    rows = simulate_responses(m, 16, preference={"a": 2.0, "b": 1.0, "c": 0.0}, seed=4)
    # participant p0003 answers the opposite of what they would have (an outlier)
    for r in rows:
        if r["participant"] == "p0003":
            r["chosen_cond"] = r["right_cond"] if r["chosen_cond"] == r["left_cond"] else r["left_cond"]
            r["chosen_side"] = "right" if r["chosen_side"] == "left" else "left"
    import pandas as pd

    jod, obs = jod_analysis(pd.DataFrame(rows), bootstrap=50)
    assert obs.set_index("participant").loc["p0003", "outlier"]
    assert jod["outliers_removed"].iloc[0] == 1 and jod["observers"].iloc[0] == 15
    q = jod.set_index("condition")["jod"]
    assert q["a"] > q["b"] > q["c"]


def test_exports_pwcmp_and_choix_round_trip():
    c = np.array([[0, 3, 5], [7, 0, 2], [1, 8, 0]], float)
    text = to_pwcmp(["ref", "x", "y"], c)
    lines = text.strip().splitlines()
    assert lines[0] == "ref,x,y"
    assert np.array_equal(np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]]), c)
    ch = to_choix(["ref", "x", "y"], c)
    assert ch["n_items"] == 3 and len(ch["pairs"]) == int(c.sum())
    assert np.array_equal(counts_from_pairs(3, ch["pairs"]), c)
    json.dumps(ch)  # plain JSON
    with pytest.raises(StereofxError, match="square"):
        jod_scale(np.zeros((2, 3)))
    with pytest.raises(StereofxError, match="connect"):
        jod_scale(np.array([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 2], [0, 0, 1, 0]]))
