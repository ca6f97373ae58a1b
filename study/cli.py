"""2AFC perceptual studies: make stimuli, serve the study, hand out tokens, export and analyse.

Commands: ``stimuli`` (render ours vs the depth-free baseline for every input, or take a
benchmark run's images with ``--from-bench``), ``demo`` (a small synthetic study to try the kit),
``scores`` (metrics of every image against its item's reference), ``serve``, ``simulate``
(metric-driven observers over HTTP), ``tokens``, ``export``, ``analyze``, ``power``.
"""

from __future__ import annotations

import argparse
import json
import secrets
import sys
from pathlib import Path

from reference.errors import StereofxError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="study_command", metavar="ACTION", required=True)

    p = sub.add_parser("stimuli", help="render ours vs the depth-free baseline for every input scene, or build "
                                       "a study from a benchmark run's images (--from-bench)")
    p.add_argument("--effect", choices=["fog", "bokeh", "star"], action="append",
                   help="effect of one study part (repeat for several parts, e.g. --effect bokeh --effect fog); "
                        "required with --inputs, default with --from-bench: the run's effects")
    p.add_argument("--inputs", type=Path, help="folder of scene folders (or one scene folder)")
    p.add_argument("--from-bench", type=Path, metavar="RUN_DIR", default=None,
                   help="a 'stereofx bench' output folder: conditions are its refiners' effect images, gt-depth "
                        "and the physical reference where present")
    p.add_argument("--refiners", nargs="+", default=None, help="--from-bench: strategies to compare (default all)")
    p.add_argument("--matcher", default=None, help="--from-bench: whose disparities (default the run's first)")
    p.add_argument("--max-scenes", type=int, default=None, help="--from-bench: use the first N scenes")
    p.add_argument("--viewing", default=None, metavar="JSON",
                   help='viewing rules, e.g. \'{"min_viewport_width_px": 1000, "exclude_touch": true}\'')
    p.add_argument("--out", required=True, type=Path, help="study folder to write (study.json and images)")
    p.add_argument("--seed", type=int, default=0, help="seed of randomised effect variations")
    p.add_argument("--max-size", type=int, default=1024, help="longest image side of the stimuli (pixels)")
    p.add_argument("--catch-trials", type=int, default=0, help="catch trials per part")
    p.add_argument("--repeats", type=int, default=0, help="pairs repeated with sides swapped, per part")

    p = sub.add_parser("demo", help="write a small synthetic study (no effects needed) to try the kit")
    p.add_argument("out", type=Path)
    p.add_argument("--items", type=int, default=3, help="items per part")
    p.add_argument("--conditions", type=int, default=2, help="conditions per item (>2: every pair is shown)")
    p.add_argument("--size", type=int, default=160, help="image width in pixels")
    p.add_argument("--catch-trials", type=int, default=0)
    p.add_argument("--repeats", type=int, default=0)
    p.add_argument("--access", choices=["open", "tokens", "prolific"], default="open")
    p.add_argument("--seed", type=int, default=0)

    p = sub.add_parser("scores", help="score every image against its item's reference (writes scores.json)")
    p.add_argument("study_dir", type=Path)
    p.add_argument("--reference", default=None,
                   help="condition to score against (default: 'reference', else 'gt-depth')")
    p.add_argument("--metrics", nargs="+", default=None, help="psnr ssim ciede2000 flip (default all)")

    p = sub.add_parser("simulate", help="answer a served study with simulated observers driven by an image metric")
    p.add_argument("url", metavar="STUDY_URL", help="the study server, loopback only (http://127.0.0.1:PORT)")
    p.add_argument("--observer", required=True, metavar="METRIC", help="psnr, ssim, ciede2000 or flip")
    p.add_argument("--participants", type=int, required=True, help="how many simulated participants (1-10000)")
    p.add_argument("--scores", type=Path, required=True,
                   help="the served study's scores.json (or its folder): how each image scores")
    p.add_argument("--noise", type=float, default=0.5,
                   help="decision noise in units of the part's SD of the metric (default 0.5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-seconds", type=float, default=600.0, help="stop after this long (default 600)")
    p.add_argument("--max-requests", type=int, default=200000)

    p = sub.add_parser("serve", help="serve a study (SQLite by default, PostgreSQL with --db postgresql://)")
    p.add_argument("study_dir", type=Path)
    p.add_argument("--db", default=None, help="database URL (default sqlite:///STUDY_DIR/responses.sqlite)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=1, help="server processes (use PostgreSQL for more than one)")
    p.add_argument("--admin-token", default=None, help="bearer token of /admin/* (default: random, printed)")

    p = sub.add_parser("tokens", help="create invitation tokens and print participant links")
    p.add_argument("study_dir", type=Path)
    p.add_argument("-n", type=int, required=True, help="how many tokens")
    p.add_argument("--db", default=None)
    p.add_argument("--base-url", default="http://127.0.0.1:8000/", help="server address for the printed links")

    p = sub.add_parser("export", help="export all responses (pseudonymised) as CSV or JSON, or counts for pwcmp/choix")
    p.add_argument("study_dir", type=Path, nargs="?")
    p.add_argument("--db", default=None)
    p.add_argument("--out", type=Path, required=True,
                   help="file to write (.csv or .json; a folder for --format pwcmp, a .json for choix)")
    p.add_argument("--format", choices=["responses", "pwcmp", "choix"], default="responses",
                   help="responses (default); pwcmp: one count-matrix CSV per part and item; choix: (winner, loser) pairs")

    p = sub.add_parser("analyze", help="per-item table, the thesis' t-tests and more; optional HTML report")
    p.add_argument("source", nargs="?", help="a study folder, a responses CSV or a vote-table CSV "
                   "(default with --db: that database; 'thesis' = the thesis' Table 7.1)")
    p.add_argument("--db", default=None, help="database URL to analyse")
    p.add_argument("--method", default=None, help="the method's condition label (default: the study's 'method')")
    p.add_argument("--alpha", type=float, default=0.005, help="level of the one-sided t-test (thesis: 0.005)")
    p.add_argument("--bootstrap", type=int, default=1000, help="bootstrap resamples for the scaling intervals")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fast-ms", type=float, default=500.0, help="median RT below which a participant is 'fast'")
    p.add_argument("--report", type=Path, default=None, help="write an HTML report with plots here")
    p.add_argument("--json", type=Path, default=None, help="write the tables as JSON here")
    p.add_argument("--scores", type=Path, default=None,
                   help="scores.json for the metric-vs-vote analysis (default: the study folder's, if any)")
    p.add_argument("--no-screen", action="store_true", help="keep every observer in the JOD scale")
    p.add_argument("--outlier-iqr", type=float, default=None,
                   help="observer screening: flag log-likelihoods this many IQRs below the first quartile (default 3)")
    p.add_argument("--plot", type=Path, default=None, help="write the metric-vs-vote plot (PNG) here")

    p = sub.add_parser("power", help="plan sample sizes: votes per item, items per part")
    p.add_argument("--p", type=float, default=0.65, help="expected share of votes for the method on an item")
    p.add_argument("--alpha", type=float, default=0.05)
    p.add_argument("--power", type=float, default=0.8)
    p.add_argument("--one-sided", action="store_true")
    p.add_argument("--effect-size", type=float, default=None, help="Cohen's d of delta for the per-part t-test")
    p.add_argument("--t-alpha", type=float, default=0.005, help="level of the per-part t-test")


def _storage_for(study_dir: Path | None, db: str | None):
    from study.storage import open_storage

    if db is None:
        if study_dir is None:
            raise StereofxError("give a study folder or --db URL")
        f = Path(study_dir) / "responses.sqlite"
        if not f.is_file():
            raise StereofxError(f"{study_dir} has no responses.sqlite; give --db URL if the study used another database")
        db = f"sqlite:///{f}"
    s = open_storage(db)
    s.init()
    return s


def run(args: argparse.Namespace) -> int:
    cmd = args.study_command
    if cmd == "serve":
        from study.server import ServerConfig, serve

        if not 1 <= args.workers <= 64:
            raise StereofxError(f"--workers must be in [1, 64], got {args.workers}")
        serve(ServerConfig(study_dir=args.study_dir, db_url=args.db, admin_token=args.admin_token),
              host=args.host, port=args.port, workers=args.workers,
              announce=lambda m: print(m, file=sys.stderr, flush=True))
        return 0
    if cmd == "demo":
        from study.stimuli import make_demo_study

        out = make_demo_study(args.out, items=args.items, conditions=args.conditions, width=args.size,
                              seed=args.seed, catch_trials=args.catch_trials, repeats=args.repeats, access=args.access)
        print(out)
        return 0
    if cmd == "stimuli":
        opts = {"catch_trials": args.catch_trials, "repeats": args.repeats}
        if args.viewing is not None:
            try:
                opts["viewing"] = json.loads(args.viewing)
            except json.JSONDecodeError as exc:
                raise StereofxError(f"--viewing must be a JSON object: {exc}") from None
        if (args.from_bench is None) == (args.inputs is None):
            raise StereofxError("give exactly one of --inputs SCENES or --from-bench RUN_DIR")
        if args.from_bench is not None:
            from study.bench_stimuli import make_bench_study

            out = make_bench_study(args.from_bench, args.out, effects=args.effect, refiners=args.refiners,
                                   matcher=args.matcher, max_scenes=args.max_scenes, **opts)
        else:
            from study.stimuli import make_effect_study

            if not args.effect:
                raise StereofxError("--inputs needs at least one --effect")
            out = make_effect_study(args.inputs, args.out, effects=args.effect, seed=args.seed,
                                    max_size=args.max_size, **opts)
        print(out)
        return 0
    if cmd == "scores":
        from study.metrics import write_scores

        print(write_scores(args.study_dir, metrics=args.metrics, reference=args.reference))
        return 0
    if cmd == "simulate":
        from study.metrics import read_scores
        from study.simulate import simulate

        r = simulate(args.url, read_scores(args.scores), observer=args.observer, participants=args.participants,
                     noise=args.noise, seed=args.seed, max_seconds=args.max_seconds, max_requests=args.max_requests)
        print(f"{r['participants']} simulated participant(s) ({args.observer} observer, noise {args.noise:g}) answered "
              f"{r['answers']} trials in {r['seconds']:.1f} s ({r['requests']} requests); {r['refused']} refused")
        return 0
    if cmd == "tokens":
        from study.design import load_study

        if not 1 <= args.n <= 100000:
            raise StereofxError(f"-n must be in [1, 100000], got {args.n}")
        study = load_study(args.study_dir)
        if study.manifest["access"] != "tokens":
            print(f"note: {args.study_dir} has access {study.manifest['access']!r}; tokens are enforced with "
                  "\"access\": \"tokens\" (with 'open' they still make one-use links)", file=sys.stderr)
        db = args.db or f"sqlite:///{Path(args.study_dir) / 'responses.sqlite'}"
        from study.storage import open_storage

        s = open_storage(db)
        s.init(study_key=study.key)
        toks = [secrets.token_urlsafe(12) for _ in range(args.n)]
        s.add_tokens(toks)
        s.close()
        base = args.base_url if args.base_url.endswith("/") else args.base_url + "/"
        for t in toks:
            print(f"{base}?token={t}")
        return 0
    if cmd == "export":
        s = _storage_for(args.study_dir, args.db)
        rows = s.responses()
        s.close()
        from reference.io import atomic_path

        if args.format != "responses":
            return _export_counts(rows, args.out, args.format)
        suffix = args.out.suffix.lower()
        if suffix not in (".csv", ".json"):
            raise StereofxError(f"--out must end in .csv or .json, got {args.out.name!r}")
        with atomic_path(args.out) as tmp:
            if suffix == ".json":
                Path(tmp).write_text(json.dumps({"responses": rows}, indent=1))
            else:
                import csv

                from study.storage import RESPONSE_COLUMNS

                with open(tmp, "w", newline="") as fh:
                    w = csv.DictWriter(fh, fieldnames=list(RESPONSE_COLUMNS))
                    w.writeheader()
                    w.writerows(rows)
        print(f"{len(rows)} responses -> {args.out}")
        return 0
    if cmd == "analyze":
        return _analyze(args)
    if cmd == "power":
        from study.analysis import power_binomial, power_items

        alt = "greater" if args.one_sided else "two-sided"
        n = power_binomial(args.p, alpha=args.alpha, power=args.power, alternative=alt)
        print(f"votes per item for an exact binomial test ({alt}, alpha {args.alpha}, power {args.power}) "
              f"at an expected share of {args.p}: {n}")
        if args.effect_size is not None:
            k = power_items(args.effect_size, alpha=args.t_alpha, power=args.power)
            print(f"items per part for the one-sided t-test on delta (alpha {args.t_alpha}, d = {args.effect_size}): {k}")
        return 0
    raise StereofxError(f"unknown study action {cmd!r}")  # pragma: no cover - argparse checks


def _export_counts(rows: list[dict], out: Path, fmt: str) -> int:
    """pwcmp (a count-matrix CSV per part and item) or choix ((winner, loser) pairs) from main trials."""
    import pandas as pd

    from reference.io import atomic_path, write_json
    from study.scaling import to_choix, to_pwcmp

    d = pd.DataFrame(rows)
    if d.empty or not (d["kind"] == "main").any():
        raise StereofxError("the database holds no main-trial responses to export")
    d = d[d["kind"] == "main"]
    groups = []
    for (part, item), g in d.groupby(["part", "item"], sort=False):
        conds = sorted(set(g["left_cond"]) | set(g["right_cond"]))
        for first in ("reference", "gt-depth"):  # pwcmp fixes its first condition at 0: put a reference first
            if first in conds:
                conds.remove(first)
                conds.insert(0, first)
                break
        ix = {c: i for i, c in enumerate(conds)}
        import numpy as np

        c = np.zeros((len(conds), len(conds)))
        for r in g.itertuples(index=False):
            loser = r.right_cond if r.chosen_cond == r.left_cond else r.left_cond
            c[ix[r.chosen_cond], ix[loser]] += 1
        groups.append((str(part), str(item), conds, c))
    if fmt == "pwcmp":
        out.mkdir(parents=True, exist_ok=True)
        for part, item, conds, c in groups:
            safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in f"{part}__{item}")
            with atomic_path(out / f"{safe}.csv") as tmp:
                Path(tmp).write_text(to_pwcmp(conds, c))
        print(f"{len(groups)} comparison matrices (pwcmp: M(i, j) = times i chosen over j) -> {out}/")
        return 0
    write_json(out, {"format": "choix: pairs (winner, loser) of item indices, one per vote",
                     "groups": [{"part": p, "item": i, **to_choix(conds, c)} for p, i, conds, c in groups]})
    print(f"{len(groups)} groups of (winner, loser) pairs (choix) -> {out}")
    return 0


def _analyze(args) -> int:
    from study import analysis

    method = args.method
    scores_path, participation = args.scores, None
    if args.source is None and args.db is None:
        raise StereofxError("give a study folder, a CSV file, 'thesis', or --db URL")
    if args.db is not None or (args.source and Path(args.source).is_dir()):
        study_dir = Path(args.source) if args.source else None
        if study_dir is not None and method is None and (study_dir / "study.json").is_file():
            from study.design import load_study

            method = load_study(study_dir, check_images=False).manifest["method"]
        s = _storage_for(study_dir, args.db)
        rows = s.responses()
        participation = s.participation()
        s.close()
        data = analysis.responses_frame(rows)
        if scores_path is None and study_dir is not None and (study_dir / "scores.json").is_file():
            scores_path = study_dir / "scores.json"
    elif args.source == "thesis":
        data = analysis.thesis_table()
    else:
        data = analysis.read_table(args.source)
    if args.bootstrap < 0:
        raise StereofxError(f"--bootstrap must be >= 0, got {args.bootstrap}")
    if not 0 < args.alpha < 1:
        raise StereofxError(f"--alpha must be in (0, 1), got {args.alpha}")
    scores = None
    if scores_path is not None:
        from study.metrics import read_scores

        scores = read_scores(scores_path)
    a = analysis.analyze(data, method=method, alpha=args.alpha, bootstrap=args.bootstrap, seed=args.seed,
                         fast_ms=args.fast_ms, scores=scores, participation=participation, screen=not args.no_screen,
                         outlier_iqr=args.outlier_iqr)
    if args.plot is not None:
        if a.metrics is None:
            raise StereofxError("--plot needs scores (a study folder with scores.json, or --scores) and responses")
        from reference.io import atomic_path
        from study.metrics import plot_metric_vs_votes

        with atomic_path(args.plot) as tmp:
            plot_metric_vs_votes(a.metrics, tmp)
    print(analysis.format_text(a), end="")
    if args.json is not None:
        from reference.io import write_json

        write_json(args.json, analysis.to_json(a))
        print(f"tables -> {args.json}")
    if args.report is not None:
        from study.report import write_report

        write_report(a, args.report)
        print(f"report -> {args.report}")
    if args.plot is not None:
        print(f"plot -> {args.plot}")
    return 0
