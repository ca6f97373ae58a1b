"""Load benchmark of the study server: N simulated concurrent participants over loopback.

Each simulated participant does what the browser does: GET /api/study, POST /api/sessions,
then for every trial GET both images, "think", and POST the answer; 5 % of answers are sent
twice (a retry after a lost reply). Afterwards the admin export is checked against what the
clients were told was stored: zero lost and zero duplicated responses is the requirement.

Back ends compared in the same run: SQLite (one process, the default), PostgreSQL (one
process) and PostgreSQL with two worker processes. Only 127.0.0.1 is contacted; the number
of requests is bounded (participants x trials) and every run has a time limit.

Run: .venv/bin/python benchmarks/study_load.py [--participants 200] [--think-ms 1000]
Writes benchmarks/results/study_load.md.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import json
import os
import platform
import random
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402

from study.stimuli import make_demo_study  # noqa: E402
from study.storage import pseudonym  # noqa: E402
from study.testing import PostgresServer, ServerProcess  # noqa: E402


def cpu_model() -> str:
    """The machine, described as every benchmark describes it (:mod:`evaluation.machine`)."""
    from evaluation.machine import cpu_model

    return cpu_model()


def pct(values, q):
    if not values:
        return float("nan")
    v = sorted(values)
    k = min(len(v) - 1, max(0, int(round(q / 100 * (len(v) - 1)))))
    return v[k]


class Conn:
    """A minimal HTTP/1.1 keep-alive client: one connection per simulated participant (like a
    browser tab), far cheaper per request than a general client, so that the load generator
    does not eat the cores the server is measured on."""

    def __init__(self, host, port):
        self.host, self.port = host, port
        self.reader = self.writer = None

    async def _open(self):
        self.reader, self.writer = await asyncio.open_connection(self.host, self.port)

    async def request(self, method, path, body=None):
        if self.writer is None:
            await self._open()
        data = b"" if body is None else json.dumps(body).encode()
        head = f"{method} {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
        if body is not None:
            head += f"Content-Type: application/json\r\nContent-Length: {len(data)}\r\n"
        try:
            self.writer.write(head.encode() + b"\r\n" + data)
            await self.writer.drain()
            status_line = await self.reader.readline()
            if not status_line:
                raise ConnectionError("connection closed")
            status = int(status_line.split()[1])
            length = 0
            while True:
                line = await self.reader.readline()
                if line in (b"\r\n", b"\n", b""):
                    break
                k, _, v = line.decode("latin-1").partition(":")
                if k.strip().lower() == "content-length":
                    length = int(v.strip())
            payload = await self.reader.readexactly(length) if length else b""
        except (OSError, ConnectionError, asyncio.IncompleteReadError, ValueError, IndexError):
            self.close()
            raise
        return status, payload

    def close(self):
        if self.writer is not None:
            self.writer.close()
        self.reader = self.writer = None


async def participant(host, port, number, think_s, ramp_s, lat, told, errors, rng, retry_share):
    conn = Conn(host, port)

    async def timed(kind, method, path, body=None):
        t0 = time.perf_counter()
        try:
            r = await asyncio.wait_for(conn.request(method, path, body), timeout=30)
        except (OSError, ConnectionError, asyncio.IncompleteReadError, ValueError, IndexError,
                asyncio.TimeoutError) as exc:
            errors[kind] += 1
            errors[f"{kind}: {type(exc).__name__}"] += 1
            conn.close()
            return None
        lat[kind].append((time.perf_counter() - t0) * 1000)
        return r

    try:
        await asyncio.sleep(rng.random() * ramp_s)  # arrivals spread uniformly over the ramp
        await timed("GET /api/study", "GET", "/api/study")
        r = await timed("POST /api/sessions", "POST", "/api/sessions", {"token": f"load-{number:06d}"})
        if r is None or r[0] != 201:
            errors["start refused"] += 1
            return
        st = json.loads(r[1])
        sid = st["session"]
        told[sid] = {}
        for t in st["trials"]:
            for side in ("left", "right"):
                await timed("GET /img", "GET", t[side])
            await asyncio.sleep(think_s * (0.5 + rng.random()))
            side = "left" if rng.random() < 0.5 else "right"
            body = {"index": t["index"], "side": side, "rt_ms": round(1000 * think_s, 1)}
            sends = 2 if rng.random() < retry_share else 1
            for _ in range(sends):
                for attempt in range(5):  # what the front end's retry queue does
                    r = await timed("POST responses", "POST", f"/api/sessions/{sid}/responses", body)
                    if r is not None and r[0] < 500:
                        break
                    await asyncio.sleep(0.2 * 2 ** attempt)
                if r is not None and r[0] == 200:
                    told[sid][t["index"]] = side
                elif r is not None:
                    errors[f"responses HTTP {r[0]}"] += 1
    finally:
        conn.close()


async def load(base, n, think_s, ramp_s, seed, time_limit_s, retry_share=0.05):
    lat = defaultdict(list)
    errors = defaultdict(int)
    told: dict[str, dict[int, str]] = {}
    rng = random.Random(seed)
    host, port = base.split("//")[1].split(":")
    t0 = time.perf_counter()
    tasks = [participant(host, int(port), i, think_s, ramp_s, lat, told, errors, random.Random(rng.random()),
                         retry_share)
             for i in range(n)]
    await asyncio.wait_for(asyncio.gather(*tasks), timeout=time_limit_s)
    wall = time.perf_counter() - t0
    return lat, errors, told, wall


def check(server, told, n_trials):
    rows = httpx.get(server.base + "/admin/export.json", headers=server.admin_headers, timeout=60).json()["responses"]
    stored = defaultdict(dict)
    duplicated = 0
    for r in rows:
        d = stored[r["participant"]]
        if r["trial_index"] in d:
            duplicated += 1
        d[r["trial_index"]] = r["chosen_side"]
    lost = mismatched = 0
    for sid, answers in told.items():
        got = stored.get(pseudonym(sid), {})
        for i, side in answers.items():
            if i not in got:
                lost += 1
            elif got[i] != side:
                mismatched += 1
    complete = sum(1 for sid, a in told.items() if len(stored.get(pseudonym(sid), {})) == n_trials)
    return {"rows": len(rows), "lost": lost, "duplicated": duplicated, "mismatched": mismatched,
            "extra": len(rows) - sum(len(a) for a in told.values()), "complete": complete}


def run_config(name, study, db_url, workers, args, ramp_s=None):
    ramp_s = args.ramp_s if ramp_s is None else ramp_s
    load_before = os.getloadavg()[0]
    server = ServerProcess(study, db_url=db_url, workers=workers)
    try:
        n_trials = httpx.get(server.base + "/api/study").json()["n_trials"]
        lat, errors, told, wall = asyncio.run(load(server.base, args.participants, args.think_ms / 1000, ramp_s, args.seed,
                                                   args.time_limit))
        res = check(server, told, n_trials)
    finally:
        server.stop()
    total = sum(len(v) for v in lat.values())
    res.update({"name": name, "workers": workers, "ramp_s": ramp_s, "wall_s": wall, "requests": total, "rps": total / wall,
                "lat": {k: (pct(v, 50), pct(v, 99), len(v)) for k, v in lat.items()},
                "all_p50": pct([x for v in lat.values() for x in v], 50),
                "all_p99": pct([x for v in lat.values() for x in v], 99),
                "errors": dict(errors), "n_trials": n_trials, "loadavg": (load_before, os.getloadavg()[0])})
    print(f"{name}: {total} requests in {wall:.1f} s ({res['rps']:.0f}/s), p50 {res['all_p50']:.1f} ms, "
          f"p99 {res['all_p99']:.1f} ms, lost {res['lost']}, duplicated {res['duplicated']}, errors {dict(errors)}",
          flush=True)
    return res


def markdown(results, args, command):
    base = results[0]
    lines = [
        "# Study server load benchmark",
        "",
        f"- date: {dt.datetime.now(dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- machine: {os.cpu_count()} cores (`nproc` {subprocess.run(['nproc'], capture_output=True, text=True).stdout.strip()}), "
        f"{cpu_model()}; Python {platform.python_version()}; load generator (asyncio, raw HTTP/1.1 keep-alive, one connection per participant) on the same cores",
        f"- command: `{command}`",
        f"- workload: {args.participants} concurrent simulated participants, {base['n_trials']} trials each "
        f"(3 parts x 10 pairs, the thesis' design), arrivals spread uniformly over the ramp given per row (all "
        f"participants are active together for most of the run); per trial 2 image GETs, a think time of "
        f"{args.think_ms:.0f} ms x U(0.5, 1.5), one answer POST; 5 % of answers sent twice (retry after a lost reply); "
        "loopback (127.0.0.1) only",
        "- checked after each run against the admin export: every answer the server acknowledged is stored once "
        "with the side sent",
        "- the machine is shared: the 1-minute load average (other jobs on the same 2 cores) is given per row; "
        "latencies rise with it",
        "",
        "| back end | processes | arrivals over s | requests | wall s | req/s | p50 ms (all) | p99 ms (all) "
        "| p50 / p99 ms answer POST | p50 / p99 ms session start | p50 / p99 ms GET /api/study | p50 / p99 ms image "
        "| errors | lost | duplicated | complete participants | p99 (all) vs SQLite | load avg before / after |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        L = r["lat"]

        def pp(k):
            return f"{L[k][0]:.1f} / {L[k][1]:.1f}" if k in L else "-"

        errs = sum(v for k, v in r["errors"].items() if ":" not in k)
        lines.append(f"| {r['name']} | {r['workers']} | {r['ramp_s']:g} | {r['requests']} | {r['wall_s']:.1f} | "
                     f"{r['rps']:.0f} | {r['all_p50']:.1f} | {r['all_p99']:.1f} | {pp('POST responses')} | "
                     f"{pp('POST /api/sessions')} | {pp('GET /api/study')} | {pp('GET /img')} | {errs} | {r['lost']} | "
                     f"{r['duplicated']} | "
                     f"{r['complete']}/{args.participants} | {r['all_p99'] / base['all_p99']:.2f} | "
                     f"{r['loadavg'][0]:.1f} / {r['loadavg'][1]:.1f} |")
    ok = results[0]
    worst_kind, worst = max(((k, v[1]) for k, v in ok["lat"].items()), key=lambda kv: kv[1])
    goal = worst < 100 and ok["lost"] == 0 and ok["duplicated"] == 0 and ok["mismatched"] == 0
    lines += ["",
              f"Goal (issue 9: {args.participants} concurrent participants on SQLite, p99 < 100 ms for every kind of "
              f"request, zero lost or duplicated responses): **{'met' if goal else 'NOT met'}** on this run "
              f"(slowest p99: {worst_kind} {worst:.1f} ms; lost {ok['lost']}, duplicated {ok['duplicated']}, "
              f"wrong side {ok['mismatched']}).", ""]
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--participants", type=int, default=200)
    p.add_argument("--think-ms", type=float, default=1000.0, help="mean think time per trial")
    p.add_argument("--backends", default="sqlite,postgres,postgres-2", help="comma list: sqlite, postgres, postgres-2")
    p.add_argument("--ramp-s", type=float, default=10.0, help="arrivals spread uniformly over this many seconds")
    p.add_argument("--burst", action="store_true", help="also run SQLite with every participant arriving within 1 s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--time-limit", type=float, default=300.0, help="seconds per configuration")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "study_load.md")
    args = p.parse_args(argv)
    if not 1 <= args.participants <= 2000:
        p.error("--participants must be in [1, 2000]")
    command = "python benchmarks/study_load.py " + " ".join(argv if argv is not None else sys.argv[1:])
    os.environ.setdefault("STEREOFX_QUIET", "1")
    wanted = [b.strip() for b in args.backends.split(",") if b.strip()]
    results = []
    with tempfile.TemporaryDirectory(prefix="stereofx-load-") as tmp:
        study = make_demo_study(Path(tmp) / "study", items=10, width=64, seed=1)
        pg = PostgresServer() if any(b.startswith("postgres") for b in wanted) else None
        try:
            for b in wanted:
                if b == "sqlite":
                    results.append(run_config("SQLite (WAL, synchronous=FULL)", study,
                                              f"sqlite:///{Path(tmp) / 'load.sqlite'}", 1, args))
                elif b == "postgres":
                    results.append(run_config("PostgreSQL 15", study, pg.create_database("load1"), 1, args))
                elif b == "postgres-2":
                    results.append(run_config("PostgreSQL 15", study, pg.create_database("load2"), 2, args))
                else:
                    p.error(f"unknown back end {b!r}")
            if args.burst:
                results.append(run_config("SQLite, burst arrival", study, f"sqlite:///{Path(tmp) / 'burst.sqlite'}", 1,
                                          args, ramp_s=1.0))
        finally:
            if pg is not None:
                pg.stop()
    text = markdown(results, args, command)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
