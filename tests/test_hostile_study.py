"""Hostile and careless requests to the real study server (issue 19): a uvicorn subprocess on
loopback with a SQLite file, killed for real where the test says so.

* A start whose reply is lost (the server is SIGKILLed right after the row is stored) is
  retried by the same browser (same attempt id) and resumes the stored session; another
  browser with the same one-use link is still refused (409).
* Malformed bodies are 400/413/415, never 500: JSON nested 2000 deep, a 4000-digit rt_ms.
"""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import time

import httpx
import pytest

from study.stimuli import make_demo_study
from study.testing import ServerProcess


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    return make_demo_study(tmp_path_factory.mktemp("hostile-study"), items=2, width=32, catch_trials=1, repeats=1)


@pytest.fixture(scope="module")
def server(study_dir, tmp_path_factory):
    db = tmp_path_factory.mktemp("hostile-db") / "responses.sqlite"
    with ServerProcess(study_dir, db_url=f"sqlite:///{db}") as s:
        yield s


def _peak_rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmHWM")


def _server_pid(s: ServerProcess) -> int:
    return s.proc.pid


def test_lost_start_reply_is_resumed_by_the_same_browser_after_a_real_kill(study_dir, tmp_path):
    db = tmp_path / "responses.sqlite"
    url = f"sqlite:///{db}"
    link = "hostile-lost-reply-01"
    attempt = "A" * 10 + "b1c2d3e4f5g6h7i8j9"  # the browser's attempt id (22+ url-safe characters)
    body = ('{"token": "%s", "attempt": "%s"}' % (link, attempt)).encode()
    s = ServerProcess(study_dir, db_url=url)
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        sock = socket.create_connection(("127.0.0.1", s.port), timeout=10)
        sock.sendall(b"POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                     b"Content-Length: %d\r\nConnection: close\r\n\r\n" % len(body) + body)
        deadline = time.monotonic() + 20
        stored = None
        while stored is None and time.monotonic() < deadline:
            stored = con.execute("SELECT id FROM participants WHERE access_key = ?", ("l:" + link,)).fetchone()
        assert stored is not None, "the server never stored the start"
        os.killpg(s.proc.pid, signal.SIGSTOP)  # freeze it the moment the row is there, then kill it for real
        s.kill()
        assert s.proc.returncode == -signal.SIGKILL
        sock.close()  # whatever reply was on its way is never read: the browser saw a network error
        con.close()
        s2 = ServerProcess(study_dir, db_url=url, port=s.port)
        try:
            r = httpx.post(s2.base + "/api/sessions", content=body,
                           headers={"content-type": "application/json"}, timeout=10)
            assert r.status_code == 200, r.text  # resumed, not "you have already taken part"
            assert r.json()["session"] == stored[0] and r.json()["next_index"] == 0
            ans = httpx.post(f"{s2.base}/api/sessions/{stored[0]}/responses",
                             json={"index": 0, "side": "left", "rt_ms": 800.0}, timeout=10)
            assert ans.status_code == 200
            again = httpx.post(s2.base + "/api/sessions", content=body,
                               headers={"content-type": "application/json"}, timeout=10)
            assert again.status_code == 200 and again.json()["next_index"] == 1  # resumes where it was
            other = httpx.post(s2.base + "/api/sessions", json={"token": link, "attempt": "Z" * 24}, timeout=10)
            assert other.status_code == 409  # another browser with the used link is still refused
            plain = httpx.post(s2.base + "/api/sessions", json={"token": link}, timeout=10)
            assert plain.status_code == 409
            summary = httpx.get(s2.base + "/admin/summary", headers=s2.admin_headers, timeout=10).json()
            assert summary["participants_started"] == 1
        finally:
            s2.stop()
    finally:
        s.stop()


def test_open_link_retry_with_the_same_attempt_is_one_participation(server):
    body = {"attempt": "open-attempt-0123456789abc"}
    a = httpx.post(server.base + "/api/sessions", json=body, timeout=10)
    b = httpx.post(server.base + "/api/sessions", json=body, timeout=10)
    assert a.status_code == 201 and b.status_code == 200
    assert a.json()["session"] == b.json()["session"]
    bad = httpx.post(server.base + "/api/sessions", json={"attempt": "short"}, timeout=10)
    assert bad.status_code == 400 and "attempt" in bad.json()["error"]


def _post(server, path, content, ctype="application/json"):
    return httpx.post(server.base + path, content=content, headers={"content-type": ctype}, timeout=10)


@pytest.mark.parametrize("case", ["deep-array", "deep-object", "digits-rt", "digits-index", "nan", "not-utf8",
                                  "not-object", "truncated", "empty"])
def test_malformed_bodies_are_400_never_500(server, case):
    sid = httpx.post(server.base + "/api/sessions", json={"token": f"hostile-{case}"}, timeout=10).json()["session"]
    path = f"/api/sessions/{sid}/responses"
    body = {
        "deep-array": b"[" * 2000 + b"]" * 2000,
        "deep-object": b'{"index": ' + b"[" * 1900 + b"]" * 1900 + b"}",  # under the 4096-byte limit
        "digits-rt": b'{"index": 0, "side": "left", "rt_ms": ' + b"9" * 4000 + b"}",
        "digits-index": b'{"index": ' + b"1" * 4000 + b', "side": "left", "rt_ms": 5}',
        "nan": b'{"index": 0, "side": "left", "rt_ms": NaN}',
        "not-utf8": b'{"index": 0, "side": "\xff\xfe"}',
        "not-object": b"[1, 2, 3]",
        "truncated": b'{"index": 0, "side": "le',
        "empty": b"",
    }[case]
    r = _post(server, path, body)
    assert r.status_code == 400, (r.status_code, r.text)
    assert r.json()["error"] and "\n" not in r.json()["error"]
    s = _post(server, "/api/sessions", body)
    assert s.status_code == 400, (s.status_code, s.text)


def test_oversized_and_wrong_type_bodies(server):
    big = b'{"token": "' + b"x" * 10_000 + b'"}'
    assert _post(server, "/api/sessions", big).status_code == 413
    assert _post(server, "/api/sessions", b'{"token": "abcdefg"}', "text/plain").status_code == 415
    assert _post(server, "/api/sessions", b'{"token": "abcdefg"}', "application/x-www-form-urlencoded").status_code == 415
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as sock:  # httpx won't send this
        sock.sendall(b"POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                     b"Content-Length: abc\r\nConnection: close\r\n\r\n{}")
        reply = sock.recv(200)
    assert reply.startswith(b"HTTP/1.1 400"), reply
    # after all of that the server still answers, within a modest memory bound
    assert httpx.get(server.base + "/healthz", timeout=10).status_code == 200
    assert _peak_rss_mb(_server_pid(server)) < 1024


@pytest.mark.browser
@pytest.mark.slow
def test_participant_whose_start_reply_was_lost_resumes_in_chromium(study_dir, tmp_path):
    """The real front end in headless Chromium: the start reaches the server and is stored, then the
    server is SIGKILLed and the reply never reaches the page; the page's retry goes to the restarted
    server with the same attempt id and the participant goes on instead of "already taken part"."""
    import shutil

    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium must be installed (scripts/setup.sh)"
    args = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run", "--disable-quic"]
    url = f"sqlite:///{tmp_path / 'responses.sqlite'}"
    link = "hostile-browser-lost-01"
    servers = [ServerProcess(study_dir, db_url=url)]
    seen = {"starts": 0}
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=args, headless=True)
            try:
                page = browser.new_page()

                def lose_first_reply(route):
                    seen["starts"] += 1
                    if seen["starts"] == 1:
                        seen["first"] = route.fetch().status  # the server stores the start (201) ...
                        servers[0].kill()  # ... and dies before the page hears back
                        servers.append(ServerProcess(study_dir, db_url=url, port=servers[0].port))
                        route.abort("connectionreset")
                    else:
                        route.continue_()

                page.route("**/api/sessions", lose_first_reply)
                page.goto(f"{servers[0].base}/?token={link}")
                page.wait_for_function("() => window.__stereofx && (window.__stereofx.state || window.__stereofx.refused)",
                                       timeout=60_000)
                refused = page.evaluate("() => window.__stereofx.refused || null")
                state = page.evaluate("() => window.__stereofx.state")
                assert refused is None, page.inner_text("body")
                assert seen["first"] == 201 and seen["starts"] >= 2
                assert "already taken part" not in page.inner_text("body")
                assert state["next_index"] == 0 and state["n_trials"] > 0
                summary = httpx.get(servers[-1].base + "/admin/summary", headers=servers[-1].admin_headers,
                                    timeout=10).json()
                assert summary["participants_started"] == 1
            finally:
                browser.close()
    finally:
        for s in servers:
            s.stop()


@pytest.mark.postgres
def test_retried_start_resumes_on_postgresql_too(study_dir):
    from study.testing import PostgresServer

    with PostgresServer() as pg, ServerProcess(study_dir, db_url=pg.create_database("hostile_attempt")) as s:
        body = {"token": "hostile-pg-link-01", "attempt": "pg-attempt-0123456789abcdef"}
        first = httpx.post(s.base + "/api/sessions", json=body, timeout=10)
        retry = httpx.post(s.base + "/api/sessions", json=body, timeout=10)
        other = httpx.post(s.base + "/api/sessions", json={**body, "attempt": "Y" * 24}, timeout=10)
        assert (first.status_code, retry.status_code, other.status_code) == (201, 200, 409)
        assert first.json()["session"] == retry.json()["session"]
        r = httpx.post(s.base + "/api/sessions", content=b"[" * 2000 + b"]" * 2000,
                       headers={"content-type": "application/json"}, timeout=10)
        assert r.status_code == 400
