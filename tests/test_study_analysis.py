"""Study design (manifest, randomised plans, catch images) and analysis (Table 7.1, per-item
tests, models, quality checks, power), checked against independent computations."""

from __future__ import annotations

import json
import math
import sqlite3
from collections import Counter

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from reference.errors import StereofxError
from stereofx.cli import main
from study import analysis
from study.design import load_study, normalise_manifest, prepare_catch_images, trial_plan
from study.stimuli import make_demo_study
from study.testing import simulate_responses


def _manifest(items=4, conditions=("ours", "baseline"), **options):
    return normalise_manifest({
        "method": "ours",
        "parts": [{"name": part, "items": [{"id": str(i), "conditions": {c: f"{part}/{i}_{c}.png" for c in conditions}}
                                           for i in range(items)]} for part in ("bokeh", "fog", "star")],
        **options})


# ----------------------------------------------------------------------------- Table 7.1
def test_cli_analyze_thesis_table_prints_the_thesis_t_values(capsys):
    assert main(["study", "analyze", str(analysis.THESIS_TABLE), "--bootstrap", "50"]) == 0
    out = capsys.readouterr().out
    for line in ("t = 9.94 (fog)", "t = 4.84 (bokeh)", "t = 4.44 (star)"):
        assert line in out
    assert "bokeh item 0 (15:44)" in out  # the item significantly worse for the method is named
    assert out.count("cond_a better") + out.count("n.s.") + out.count("cond_a WORSE") == 30


def test_thesis_part_tests_match_spec():
    a = analysis.analyze(analysis.thesis_table(), bootstrap=0)
    by = {t.part: t for t in a.parts}
    assert [t.part for t in a.parts] == ["bokeh", "fog", "star"]
    # SPEC.md §8: means of delta 27.0, 40.2, 19.4; t (ddof=1) 9.94, 4.84, 4.44; ddof=0 10.48, 5.10, 4.68
    for part, mean, t1, t0 in (("fog", 27.0, 9.94, 10.48), ("bokeh", 40.2, 4.84, 5.10), ("star", 19.4, 4.44, 4.68)):
        assert by[part].mean_delta == pytest.approx(mean)
        assert round(by[part].t, 2) == t1
        assert round(by[part].t_population_sd, 2) == t0
        assert by[part].df == 9 and round(by[part].t_critical, 2) == 3.25 and by[part].reject
    # independent recomputation of the t statistic from the raw table
    fog = np.array([48, 42, 44, 40, 41, 43, 50, 37, 38, 47])
    d = fog - (59 - fog)
    assert by["fog"].t == pytest.approx(d.mean() / (d.std(ddof=1) / math.sqrt(10)))
    assert by["fog"].sign_p == pytest.approx(0.5 ** 10)  # all ten deltas positive


def test_per_item_exact_tests_holm_and_wilson_against_independent_code():
    from statsmodels.stats.multitest import multipletests
    from statsmodels.stats.proportion import proportion_confint

    items = analysis.item_table(analysis.thesis_table())
    x, n = items["x"].to_numpy(), items["n"].to_numpy()
    for xi, ni, p in zip(x, n, items["p_binom"]):  # two-sided exact binomial from first principles
        pmf = [math.comb(int(ni), k) / 2 ** int(ni) for k in range(int(ni) + 1)]
        expected = sum(q for q in pmf if q <= pmf[int(xi)] * (1 + 1e-9))
        assert p == pytest.approx(min(1.0, expected), rel=1e-9)
    assert np.allclose(items["p_holm"], multipletests(items["p_binom"], method="holm")[1])
    lo, hi = proportion_confint(x, n, method="wilson")
    assert np.allclose(items["wilson_lo"], lo) and np.allclose(items["wilson_hi"], hi)
    worse = items[items["verdict"] == "cond_a WORSE"]
    assert list(zip(worse["part"], worse["item"])) == [("bokeh", "0")]
    assert (items["delta"] == items["x"] - items["y"]).all()


def test_decisions_as_samples_view():
    t, p = analysis.decisions_t(40, 19)
    sample = np.array([1.0] * 40 + [-1.0] * 19)
    ref = stats.ttest_1samp(sample, 0.0, alternative="greater")
    assert t == pytest.approx(ref.statistic) and p == pytest.approx(ref.pvalue)


# ----------------------------------------------------------------------------- scaling
def test_bradley_terry_closed_form_for_two_conditions_and_recovery_for_four():
    wins = np.array([[0, 45], [14, 0]])
    s = analysis.bradley_terry(wins, prior=0.0)
    assert s[0] - s[1] == pytest.approx(math.log(45 / 14), rel=1e-6)
    rng = np.random.default_rng(3)
    true = np.array([1.0, 0.3, -0.2, -1.1])
    w = np.zeros((4, 4))
    for i in range(4):
        for j in range(i + 1, 4):
            k = rng.binomial(400, 1 / (1 + math.exp(-(true[i] - true[j]))))
            w[i, j], w[j, i] = k, 400 - k
    est = analysis.bradley_terry(w)
    assert np.allclose(est, true - true.mean(), atol=0.15)
    assert list(np.argsort(-analysis.thurstone(w))) == [0, 1, 2, 3]


def test_scaling_with_more_than_two_conditions_has_bootstrap_intervals():
    m = _manifest(items=3, conditions=("ours", "baseline", "alt2"))
    rows = simulate_responses(m, 30, preference={"ours": 1.2, "baseline": 0.0, "alt2": -0.8}, seed=1)
    df = analysis.responses_frame(rows)
    sc = analysis.scaling(df, bootstrap=100, seed=0)
    for part, g in sc.groupby("part"):
        g = g.set_index("condition")
        assert g.loc["ours", "bt_log_strength"] > g.loc["baseline", "bt_log_strength"] > g.loc["alt2", "bt_log_strength"]
        assert (g["bt_lo"] <= g["bt_log_strength"]).all() and (g["bt_log_strength"] <= g["bt_hi"]).all()
    again = analysis.scaling(df, bootstrap=100, seed=0)
    pd.testing.assert_frame_equal(sc, again)  # same seed, same intervals


# ----------------------------------------------------------------------------- responses
@pytest.fixture(scope="module")
def simulated():
    m = _manifest(items=5, repeats=2, catch_trials=1)
    rows = simulate_responses(m, 40, preference={"ours": 1.0}, seed=2, side_bias={3: 0.97}, fast={5},
                              random_chooser={7, 8})
    return m, analysis.responses_frame(rows)


def test_quality_flags_side_bias_fast_and_inconsistent(simulated):
    _, df = simulated
    q = analysis.quality(df, fast_ms=500)
    assert "p0003" in set(q["side_biased"]["participant"])
    assert list(q["fast"]["participant"]) == ["p0005"]
    assert 0.5 < q["consistency"] <= 1.0
    assert set(q["catch_failed"]["participant"]) <= {"p0003", "p0007", "p0008"}
    assert q["catch_pass_rate"] < 1.0


def test_participant_view_and_mixed_model(simulated):
    m, df = simulated
    pv = analysis.participant_view(df, method="ours")
    assert list(pv["part"]) == ["bokeh", "fog", "star"] and (pv["participants"] == 40).all()
    assert (pv["mean_share"] > 0.55).all()
    mx = analysis.mixed_logit(df, method="ours")
    assert len(mx) == 3
    assert (mx["beta0"] > 0.3).all() and (mx["odds_ratio"] > 1).all() and (mx["or_lo"] < mx["odds_ratio"]).all()
    null = analysis.responses_frame(simulate_responses(m, 40, preference={"ours": 0.0}, seed=9))
    mx0 = analysis.mixed_logit(null, method="ours")
    assert (mx0["beta0"].abs() < 0.5).all()


def test_vote_table_from_responses_counts_main_trials_only(simulated):
    _, df = simulated
    votes = analysis.votes_from_responses(df, method="ours")
    main_rows = df[df["kind"] == "main"]
    assert (votes["votes_a"] + votes["votes_b"]).sum() == len(main_rows)
    c = Counter(main_rows["chosen_cond"])
    assert votes["votes_a"].sum() == c["ours"]
    assert (votes["cond_a"] == "ours").all()


def test_power_calculations():
    n = analysis.power_binomial(0.65, alpha=0.05, power=0.8)
    z = stats.norm.ppf
    approx = ((z(0.975) * 0.5 + z(0.8) * math.sqrt(0.65 * 0.35)) / 0.15) ** 2  # normal approximation
    assert abs(n - approx) / approx < 0.15
    k = np.arange(n + 1)
    lo, hi = stats.binom.cdf(k, n, 0.5), stats.binom.sf(k - 1, n, 0.5)
    reject = np.minimum(1, 2 * np.minimum(lo, hi)) <= 0.05
    assert stats.binom.pmf(k[reject], n, 0.65).sum() >= 0.8
    assert analysis.power_binomial(0.65, alternative="greater") < n
    assert analysis.power_items(1.5) < analysis.power_items(0.8)
    with pytest.raises(StereofxError, match="p1"):
        analysis.power_binomial(0.5)


def test_cli_power(capsys):
    assert main(["study", "power", "--p", "0.7", "--effect-size", "1.2"]) == 0
    out = capsys.readouterr().out
    assert f": {analysis.power_binomial(0.7)}" in out and "items per part" in out


# ----------------------------------------------------------------------------- from a study's database
def test_analyze_study_folder_from_database_with_report(tmp_path, capsys):
    d = make_demo_study(tmp_path / "s", items=3, width=24, repeats=1)
    study = load_study(d)
    from study.storage import open_storage

    st = open_storage(d / "responses.sqlite")
    st.init(study_key=study.key)
    sim = simulate_responses(study, 12, seed=4)
    by_p = {}
    for r in sim:
        by_p.setdefault(r["participant"], []).append(r)
    for pi, (name, rows) in enumerate(by_p.items()):
        sid = f"session-{pi:04d}-abcdefghijklmnop"
        st.start(participant_id=sid, access_key=f"r:{name}", seed=1000 + pi, n_trials=study.n_trials)
        plan = trial_plan(study, seed=1000 + pi)
        for r in rows:
            assert st.submit(sid, plan[r["trial_index"]], side=r["chosen_side"], rt_ms=r["rt_ms"]) == "stored"
    st.close()
    out_html, out_json = tmp_path / "report.html", tmp_path / "tables.json"
    assert main(["study", "analyze", str(d), "--report", str(out_html), "--json", str(out_json),
                 "--bootstrap", "50"]) == 0
    text = capsys.readouterr().out
    assert "Participant as a sample" in text and "Mixed-effects logistic model" in text and "Side bias" in text
    page = out_html.read_text()
    assert page.count("data:image/png;base64,") >= 3 and "http://" not in page and "<script" not in page
    tables = json.loads(out_json.read_text())
    assert sum(r["n"] for r in tables["items"]) == 12 * 9
    # export through the CLI: one row per stored response; the CSV and --db give the same analysis
    assert main(["study", "export", str(d), "--out", str(tmp_path / "r.csv")]) == 0
    assert len(pd.read_csv(tmp_path / "r.csv")) == 12 * study.n_trials
    capsys.readouterr()
    assert main(["study", "analyze", str(tmp_path / "r.csv"), "--method", "ours", "--bootstrap", "0"]) == 0
    from_csv = capsys.readouterr().out
    assert main(["study", "analyze", "--db", f"sqlite:///{d / 'responses.sqlite'}", "--method", "ours",
                 "--bootstrap", "0"]) == 0
    from_db = capsys.readouterr().out
    assert from_csv.split("Scaling")[0] == from_db.split("Scaling")[0] and "t = " in from_db
    with sqlite3.connect(d / "responses.sqlite") as c:
        assert c.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_analyze_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    assert main(["study", "analyze", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "expected a vote table" in err and "Traceback" not in err
    assert main(["study", "analyze", str(tmp_path / "missing.csv")]) == 2


# ----------------------------------------------------------------------------- design
def test_plans_are_seeded_complete_and_randomised():
    m = _manifest(items=6, repeats=2, catch_trials=1)
    a, b = trial_plan(m, seed=11), trial_plan(m, seed=11)
    assert a == b
    assert trial_plan(m, seed=12) != a
    assert [t["index"] for t in a] == list(range(len(a))) == list(range(3 * (6 + 2 + 1)))
    assert [t["part"] for t in a] == ["bokeh"] * 9 + ["fog"] * 9 + ["star"] * 9  # thesis order of parts
    for part in ("bokeh", "fog", "star"):
        main_items = [t["item"] for t in a if t["part"] == part and t["kind"] == "main"]
        assert sorted(main_items) == [str(i) for i in range(6)]
        for r in (t for t in a if t["part"] == part and t["kind"] == "repeat"):
            first = next(t for t in a if t["kind"] == "main" and t["part"] == part and t["item"] == r["item"])
            assert (r["left"], r["right"]) == (first["right"], first["left"])  # sides swapped
        catch = [t for t in a if t["part"] == part and t["kind"] == "catch"]
        assert len(catch) == 1 and {catch[0]["left"]["cond"], catch[0]["right"]["cond"]} == {"original", "degraded"}
    lefts = Counter(trial_plan(m, seed=s)[0]["left"]["cond"] for s in range(400))
    assert 150 < lefts["ours"] < 250  # left/right placement randomised
    orders = {tuple(t["item"] for t in trial_plan(m, seed=s)[:6]) for s in range(50)}
    assert len(orders) > 40  # question order randomised


def test_more_than_two_conditions_show_every_pair_and_pair_form_items():
    m = _manifest(items=2, conditions=("ours", "baseline", "alt2", "alt3"))
    plan = trial_plan(m, seed=0)
    assert len(plan) == 3 * 2 * 6
    m2 = normalise_manifest({"parts": [{"name": "fog", "items": [
        {"id": "a", "pair": [{"image": "x.png", "label": "ours"}, {"image": "y.png", "label": "tutorial"}]}]}]})
    assert m2["parts"][0]["items"][0]["conditions"] == {"ours": "x.png", "tutorial": "y.png"}
    assert m2["question"] == "Which photo is more natural-looking? Click on it!"


@pytest.mark.parametrize("raw,message", [
    ({"parts": []}, "non-empty list"),
    ({"parts": [{"name": "fog", "items": [{"conditions": {"a": "../etc/passwd.png", "b": "x.png"}}]}]}, "inside the study"),
    ({"parts": [{"name": "fog", "items": [{"conditions": {"a": "/abs.png", "b": "x.png"}}]}]}, "relative path"),
    ({"parts": [{"name": "fog", "items": [{"conditions": {"a": "x.png"}}]}]}, "at least two"),
    ({"parts": [{"name": "fog", "items": [{"id": 1, "conditions": {"a": "x.png", "b": "y.png"}},
                                          {"id": 1, "conditions": {"a": "x.png", "b": "y.png"}}]}]}, "used twice"),
    ({"parts": [{"name": "f", "items": [{"conditions": {"a": "x", "b": "y"}}]}], "colour": 1}, "unknown manifest keys"),
    ({"parts": [{"name": "f", "items": [{"conditions": {"a": "x", "b": "y"}}]}], "access": "all"}, "access"),
    ({"parts": [{"name": "f", "items": [{"conditions": {"a": "x", "b": "y"}}]}], "repeats": -1}, "repeats"),
    ({"parts": [{"name": "f", "items": [{"conditions": {"a": "x", "b": "y"}}]}], "method": "ours"}, "method"),
])
def test_manifest_errors_name_the_problem(raw, message):
    with pytest.raises(StereofxError, match=message):
        normalise_manifest(raw)


def test_missing_images_and_catch_images(tmp_path):
    d = make_demo_study(tmp_path / "s", parts=("fog",), items=2, width=40, catch_trials=1)
    study = load_study(d)
    written = prepare_catch_images(study)
    assert len(written) == 2 and prepare_catch_images(study) == []  # made once
    from reference.io import read_image

    src = read_image(d / "fog/0_ours.png")
    bad = read_image(written[0])
    assert bad.shape == src.shape and np.abs(bad - src).mean() > 0.02
    (d / "fog/1_baseline.png").unlink()
    with pytest.raises(StereofxError, match="missing"):
        load_study(d)
