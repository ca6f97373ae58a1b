"""The study server against real processes: uvicorn subprocesses on loopback, SQLite files and a
PostgreSQL cluster started here (initdb/pg_ctl from Debian's packages). Every test runs on both
back ends."""

from __future__ import annotations

import json
import sqlite3
import threading
from urllib.parse import quote

import httpx
import pytest

from study.stimuli import make_demo_study
from study.testing import PostgresServer, ServerProcess

BACKENDS = ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)]
_counter = iter(range(10**6))


@pytest.fixture(scope="session")
def pg():
    with PostgresServer() as server:
        yield server


@pytest.fixture(scope="session")
def open_study(tmp_path_factory):
    return make_demo_study(tmp_path_factory.mktemp("open-study"), items=2, width=32, catch_trials=1, repeats=1)


@pytest.fixture(scope="session")
def token_study(tmp_path_factory):
    return make_demo_study(tmp_path_factory.mktemp("token-study"), parts=("fog",), items=2, width=32, access="tokens")


@pytest.fixture(scope="session")
def prolific_study(tmp_path_factory):
    return make_demo_study(tmp_path_factory.mktemp("prolific-study"), parts=("star",), items=2, width=32,
                           access="prolific")


def _db_url(backend, pg, tmp_path_factory):
    if backend == "postgres":
        return pg.create_database(f"t{next(_counter)}")
    return f"sqlite:///{tmp_path_factory.mktemp('db') / 'responses.sqlite'}"


@pytest.fixture(scope="module", params=BACKENDS)
def backend(request):
    return request.param


@pytest.fixture(scope="module")
def pg_if_needed(backend, request):
    return request.getfixturevalue("pg") if backend == "postgres" else None


@pytest.fixture(scope="module")
def server(backend, pg_if_needed, open_study, tmp_path_factory):
    with ServerProcess(open_study, db_url=_db_url(backend, pg_if_needed, tmp_path_factory)) as s:
        yield s


def _link():
    return f"link-{next(_counter):06d}"


def start(base, **body):
    return httpx.post(base + "/api/sessions", json=body, timeout=10)


def answer(base, sid, index, side="left", rt_ms=900.0):
    return httpx.post(f"{base}/api/sessions/{sid}/responses", json={"index": index, "side": side, "rt_ms": rt_ms},
                      timeout=10)


def export(server):
    r = httpx.get(server.base + "/admin/export.json", headers=server.admin_headers, timeout=10)
    assert r.status_code == 200
    return r.json()["responses"]


def mine(server, sid):
    from study.storage import pseudonym

    return [r for r in export(server) if r["participant"] == pseudonym(sid)]


def test_full_participation_is_stored_exactly(server):
    r = start(server.base, token=_link())
    assert r.status_code == 201
    st = r.json()
    n = st["n_trials"]
    assert st["next_index"] == 0 and not st["done"] and len(st["trials"]) == n == 12  # 3 parts x (2 pairs + 1 catch + 1 repeat)
    sides = ["left" if i % 3 else "right" for i in range(n)]
    for i, side in enumerate(sides):
        r = answer(server.base, st["session"], i, side, rt_ms=500 + i)
        assert r.status_code == 200 and r.json()["status"] == "stored"
    assert r.json()["done"]
    rows = mine(server, st["session"])
    assert [x["trial_index"] for x in rows] == list(range(n))
    assert [x["chosen_side"] for x in rows] == sides
    assert [x["rt_ms"] for x in rows] == [500.0 + i for i in range(n)]
    kinds = [x["kind"] for x in rows]
    assert kinds.count("catch") == 3 and kinds.count("repeat") == 3
    for x in rows:  # the chosen condition follows from the side and the server's own plan
        assert x["chosen_cond"] == (x["left_cond"] if x["chosen_side"] == "left" else x["right_cond"])
    res = httpx.get(f"{server.base}/api/sessions/{st['session']}/results").json()
    assert res["participants"] >= 1 and [p["name"] for p in res["parts"]] == ["bokeh", "fog", "star"]


def test_trial_plans_are_randomised_per_participant(server):
    a = start(server.base, token=_link()).json()["trials"]
    b = start(server.base, token=_link()).json()["trials"]
    assert [t["part"] for t in a] == [t["part"] for t in b]  # parts in order, as in the thesis
    assert [(t["left"], t["right"]) for t in a] != [(t["left"], t["right"]) for t in b]


def test_submission_is_idempotent_and_answers_cannot_change(server):
    sid = start(server.base, token=_link()).json()["session"]
    results = []

    def send():
        results.append(answer(server.base, sid, 0, "right").json()["status"])

    threads = [threading.Thread(target=send) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(results) == ["duplicate"] * 5 + ["stored"]
    r = answer(server.base, sid, 0, "left")
    assert r.status_code == 409 and "already answered" in r.json()["error"]
    r = answer(server.base, sid, 2, "left")
    assert r.status_code == 409 and "out of order" in r.json()["error"]
    assert [(x["trial_index"], x["chosen_side"]) for x in mine(server, sid)] == [(0, "right")]


def test_second_participation_with_the_same_link_is_refused(server):
    link = _link()
    first = start(server.base, token=link)
    assert first.status_code == 201
    again = start(server.base, token=link)
    assert again.status_code == 409 and "already been used" in again.json()["error"]


def test_reload_resumes_where_the_participant_was(server):
    st = start(server.base, token=_link()).json()
    for i in range(4):
        assert answer(server.base, st["session"], i).status_code == 200
    again = start(server.base, resume=st["session"])
    assert again.status_code == 200
    got = again.json()
    assert got["next_index"] == 4 and got["trials"] == st["trials"] and not got["done"]
    assert httpx.get(f"{server.base}/api/sessions/{st['session']}").json()["next_index"] == 4


HOSTILE = [
    "'; DROP TABLE responses; --",
    "1 OR 1=1",
    "<script>alert(1)</script>",
    "<img src=x onerror=alert(1)>",
    "\u0000\u202e",
    "x" * 300,
]


@pytest.mark.parametrize("bad", HOSTILE)
def test_hostile_strings_are_rejected_harmlessly(server, bad):
    r = start(server.base, token=bad)
    assert r.status_code == 400 and r.headers["content-type"].startswith("application/json")
    assert r.headers["x-content-type-options"] == "nosniff"
    r = start(server.base, resume=bad)
    assert r.status_code == 400
    sid = start(server.base, token=_link()).json()["session"]
    r = answer(server.base, sid, 0, side=bad)
    assert r.status_code == 400 and "side must be" in r.json()["error"]
    r = httpx.post(server.base + "/api/sessions/" + quote(bad, safe="") + "/responses",
                   json={"index": 0, "side": "left", "rt_ms": 1})
    assert r.status_code in (404, 400)
    assert mine(server, sid) == []
    # the tables are intact and still answer
    summary = httpx.get(server.base + "/admin/summary", headers=server.admin_headers).json()
    assert summary["participants_started"] >= 1


MALFORMED = [
    (b"not json", 400),
    (b"[1, 2]", 400),
    (b'{"index": 0, "side": "left"}', 400),                               # rt_ms missing
    (b'{"index": "0", "side": "left", "rt_ms": 1}', 400),                 # wrong type
    (b'{"index": true, "side": "left", "rt_ms": 1}', 400),
    (b'{"index": 0.5, "side": "left", "rt_ms": 1}', 400),
    (b'{"index": 99999, "side": "left", "rt_ms": 1}', 400),               # out of range
    (b'{"index": -1, "side": "left", "rt_ms": 1}', 400),
    (b'{"index": 0, "side": "left", "rt_ms": NaN}', 400),
    (b'{"index": 0, "side": "left", "rt_ms": -5}', 400),
    (b'{"index": 0, "side": "left", "rt_ms": 1e300}', 400),
    (b'{"index": 0, "side": "left", "rt_ms": 1, "chosen_cond": "ours"}', 400),  # clients never name conditions
    (b'\xff\xfe', 400),
]


@pytest.mark.parametrize("body,status", MALFORMED)
def test_malformed_responses_are_rejected(server, body, status):
    sid = start(server.base, token=_link()).json()["session"]
    r = httpx.post(f"{server.base}/api/sessions/{sid}/responses", content=body,
                   headers={"content-type": "application/json"})
    assert r.status_code == status, r.text
    assert isinstance(r.json()["error"], str) and r.json()["error"]
    assert mine(server, sid) == []


def test_wrong_content_type_and_oversized_bodies(server):
    sid = start(server.base, token=_link()).json()["session"]
    url = f"{server.base}/api/sessions/{sid}/responses"
    r = httpx.post(url, content=b'{"index": 0, "side": "left", "rt_ms": 1}', headers={"content-type": "text/plain"})
    assert r.status_code == 415
    big = json.dumps({"index": 0, "side": "left", "rt_ms": 1, "pad": "x" * 100_000}).encode()
    r = httpx.post(url, content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413

    def chunks():  # no content-length: the limit holds while streaming
        for _ in range(100):
            yield b" " * 1000

    r = httpx.post(url, content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert mine(server, sid) == []


def test_admin_needs_the_token_and_exports(server):
    for path in ("/admin/summary", "/admin/export.csv", "/admin/export.json"):
        assert httpx.get(server.base + path).status_code == 401
        assert httpx.get(server.base + path, headers={"authorization": "Bearer wrong"}).status_code == 401
    r = httpx.get(server.base + "/admin/export.csv", headers=server.admin_headers)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    header = r.text.splitlines()[0].split(",")
    assert header[:3] == ["participant", "trial_index", "part"]


def test_security_headers_and_offline_page(server):
    r = httpx.get(server.base + "/")
    assert r.status_code == 200
    csp = r.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "frame-ancestors 'none'" in csp
    assert r.headers["x-frame-options"] == "DENY" and r.headers["referrer-policy"] == "no-referrer"
    assert "/static/study.js" in r.text and "http" not in r.text.replace("http-equiv", "")
    js = httpx.get(server.base + "/static/study.js")
    assert js.status_code == 200 and "jsPsych" in js.text
    assert httpx.get(server.base + "/static/../study.json").status_code == 404
    assert httpx.get(server.base + "/img/study.json").status_code == 404
    img = start(server.base, token=_link()).json()["trials"][0]["left"]
    got = httpx.get(server.base + img)
    assert got.status_code == 200 and got.content[:4] == b"\x89PNG"
    assert "ours" not in img and "baseline" not in img  # image ids never reveal conditions


def test_sigkill_mid_study_loses_no_accepted_response(backend, pg_if_needed, open_study, tmp_path_factory):
    url = _db_url(backend, pg_if_needed, tmp_path_factory)
    s = ServerProcess(open_study, db_url=url)
    st = start(s.base, token=_link()).json()
    accepted = []
    for i in range(7):
        side = "right" if i % 2 else "left"
        if answer(s.base, st["session"], i, side).status_code == 200:
            accepted.append((i, side))
    s.kill()  # SIGKILL: no shutdown hooks, no checkpoint
    assert s.proc.returncode == -9
    s2 = ServerProcess(open_study, db_url=url, port=s.port)
    try:
        resumed = start(s2.base, resume=st["session"]).json()
        assert resumed["next_index"] == len(accepted) == 7
        assert [(x["trial_index"], x["chosen_side"]) for x in mine(s2, st["session"])] == accepted
        for i in range(7, st["n_trials"]):
            assert answer(s2.base, st["session"], i).status_code == 200
        assert len(mine(s2, st["session"])) == st["n_trials"]
    finally:
        s2.stop()
        s.stop()


def test_tokens_mode(backend, pg_if_needed, token_study, tmp_path_factory, capsys):
    url = _db_url(backend, pg_if_needed, tmp_path_factory)
    from stereofx.cli import main

    assert main(["study", "tokens", str(token_study), "-n", "2", "--db", url, "--base-url", "http://example.org/s"]) == 0
    links = capsys.readouterr().out.split()
    assert len(links) == 2 and all(x.startswith("http://example.org/s/?token=") for x in links)
    tok_a, tok_b = (x.split("=", 1)[1] for x in links)
    with ServerProcess(token_study, db_url=url) as s:
        assert start(s.base).status_code == 400
        assert start(s.base, token="invite-unknown").status_code == 403
        assert start(s.base, token=tok_a).status_code == 201
        assert start(s.base, token=tok_a).status_code == 409
        assert start(s.base, token=tok_b).status_code == 201


def test_prolific_ids_are_never_stored(backend, pg_if_needed, prolific_study, tmp_path_factory):
    url = _db_url(backend, pg_if_needed, tmp_path_factory)
    pid = "5f1a2b3c4d5e6f7a8b9c0d1e"
    with ServerProcess(prolific_study, db_url=url) as s:
        assert start(s.base).status_code == 400
        r = start(s.base, prolific_pid=pid)
        assert r.status_code == 201
        assert answer(s.base, r.json()["session"], 0).status_code == 200
        assert start(s.base, prolific_pid=pid).status_code == 409
        dump = json.dumps(export(s))
    assert pid not in dump
    if backend == "sqlite":
        path = url[len("sqlite:///"):]
        with sqlite3.connect(path) as c:
            text = "\n".join(str(row) for t in ("participants", "responses", "meta", "tokens")
                             for row in c.execute(f"SELECT * FROM {t}"))
        assert pid not in text
        raw = b"".join(open(p, "rb").read() for p in (path, path + "-wal") if __import__("os").path.exists(p))
        assert pid.encode() not in raw
    else:
        import psycopg

        with psycopg.connect(url) as c:
            text = "\n".join(str(row) for t in ("participants", "responses", "meta", "tokens")
                             for row in c.execute(f"SELECT * FROM {t}").fetchall())
        assert pid not in text


def test_database_of_another_design_is_refused(backend, pg_if_needed, open_study, token_study, tmp_path_factory):
    from reference.errors import StereofxError

    url = _db_url(backend, pg_if_needed, tmp_path_factory)
    with ServerProcess(open_study, db_url=url) as s:
        assert start(s.base, token=_link()).status_code == 201
    with pytest.raises(StereofxError, match="different study design"):
        ServerProcess(token_study, db_url=url)


def test_two_server_processes_share_one_database(backend, pg_if_needed, open_study, tmp_path_factory):
    """A deployment with several server processes: a participant may hit either; the invariants hold."""
    url = _db_url(backend, pg_if_needed, tmp_path_factory)
    with ServerProcess(open_study, db_url=url) as a, ServerProcess(open_study, db_url=url) as b:
        link = _link()
        st = start(a.base, token=link).json()
        assert start(b.base, token=link).status_code == 409  # the other process knows the link is used
        results = {}

        def send(server, i):
            results[(server.port, i)] = answer(server.base, st["session"], i, "right").status_code

        for i in range(st["n_trials"]):  # alternate processes, and send each answer to both at once
            ts = [threading.Thread(target=send, args=(s, i)) for s in (a, b)]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
        assert set(results.values()) == {200}
        rows = mine(b, st["session"])
        assert [r["trial_index"] for r in rows] == list(range(st["n_trials"]))
        assert start(b.base, resume=st["session"]).json()["done"]


def test_sigkill_under_concurrent_load_keeps_every_acknowledged_answer(backend, pg_if_needed, open_study,
                                                                       tmp_path_factory):
    url = _db_url(backend, pg_if_needed, tmp_path_factory)
    s = ServerProcess(open_study, db_url=url)
    sessions = [start(s.base, token=_link()).json() for _ in range(8)]
    acked: dict[str, list[int]] = {st["session"]: [] for st in sessions}
    stop = threading.Event()

    def participant(st):
        with httpx.Client(timeout=5) as c:
            for i in range(st["n_trials"]):
                if stop.is_set():
                    return
                try:
                    r = c.post(f"{s.base}/api/sessions/{st['session']}/responses",
                               json={"index": i, "side": "left", "rt_ms": 10})
                except httpx.HTTPError:
                    return  # the server died under us: this answer was never acknowledged
                if r.status_code != 200:
                    return
                acked[st["session"]].append(i)

    threads = [threading.Thread(target=participant, args=(st,)) for st in sessions]
    for t in threads:
        t.start()
    import time

    deadline = time.monotonic() + 20
    while sum(map(len, acked.values())) < 20 and time.monotonic() < deadline:
        time.sleep(0.01)
    s.kill()  # mid-flight: some answers are being committed right now
    stop.set()
    for t in threads:
        t.join()
    assert sum(map(len, acked.values())) >= 20
    s2 = ServerProcess(open_study, db_url=url, port=s.port)
    try:
        for st in sessions:
            stored = [r["trial_index"] for r in mine(s2, st["session"])]
            assert stored[:len(acked[st["session"]])] == acked[st["session"]]  # nothing acknowledged is lost
            assert stored == list(range(len(stored)))  # and what is stored is a clean prefix
            assert len(stored) <= len(acked[st["session"]]) + 1  # at most the one in flight
    finally:
        s2.stop()
        s.stop()
