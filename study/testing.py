"""Helpers to run the real thing locally: a throw-away PostgreSQL server and a study server process.

Used by the tests and the load benchmark; everything listens on 127.0.0.1 only.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

from reference.errors import StereofxError

PG_BIN_CANDIDATES = ("/usr/lib/postgresql/17/bin", "/usr/lib/postgresql/16/bin", "/usr/lib/postgresql/15/bin")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pg_bin() -> Path:
    """Folder of PostgreSQL's server binaries (initdb, pg_ctl) from Debian's packages."""
    env = os.environ.get("STEREOFX_PG_BIN")
    for c in ([env] if env else []) + list(PG_BIN_CANDIDATES):
        if c and (Path(c) / "initdb").is_file():
            return Path(c)
    found = shutil.which("initdb")
    if found:
        return Path(found).parent
    raise StereofxError("PostgreSQL server binaries not found (Debian package 'postgresql'; scripts/setup.sh installs it)")


class PostgresServer:
    """A private PostgreSQL cluster in a temporary folder on a free port (trust auth, loopback only).

    As root it runs as the ``postgres`` user (PostgreSQL refuses to run as root).
    """

    def __init__(self):
        self.bin = pg_bin()
        self.port = free_port()
        self.dir = Path(tempfile.mkdtemp(prefix="stereofx-pg-"))
        self.data = self.dir / "data"
        self._as_root = os.geteuid() == 0
        if self._as_root:
            import pwd

            pw = pwd.getpwnam("postgres")
            os.chown(self.dir, pw.pw_uid, pw.pw_gid)
        self._run(["initdb", "-D", str(self.data), "-A", "trust", "-U", "postgres", "-E", "UTF8", "--no-sync"])
        opts = (f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1 -c max_connections=200 "
                "-c shared_buffers=64MB")
        self._run(["pg_ctl", "-D", str(self.data), "-o", opts, "-l", str(self.dir / "log.txt"), "-w", "-t", "60", "start"])
        self.url = f"postgresql://postgres@127.0.0.1:{self.port}/postgres"

    def _run(self, cmd: list[str]) -> None:
        full = [str(self.bin / cmd[0])] + cmd[1:]
        if self._as_root:
            full = ["runuser", "-u", "postgres", "--"] + full
        r = subprocess.run(full, capture_output=True, text=True, cwd=self.dir, timeout=120)
        if r.returncode != 0:
            raise StereofxError(f"{cmd[0]} failed ({r.returncode}): {r.stderr.strip()[-500:]}")

    def create_database(self, name: str) -> str:
        """Create database ``name`` (letters, digits, _) and return its URL."""
        import psycopg

        if not name.replace("_", "").isalnum():
            raise StereofxError(f"database name must be letters, digits and _, got {name!r}")
        with psycopg.connect(self.url, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}"')
            conn.execute(f'CREATE DATABASE "{name}"')
        return f"postgresql://postgres@127.0.0.1:{self.port}/{name}"

    def stop(self) -> None:
        try:
            self._run(["pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop"])
        except (StereofxError, subprocess.TimeoutExpired):
            pass
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


class ServerProcess:
    """``stereofx study serve`` as a subprocess on 127.0.0.1, polled until it answers.

    Parameters
    ----------
    study_dir : path
    db_url : str, optional
    port : int, optional
        Default: a free port; pass the same port to restart on the same address.
    """

    def __init__(self, study_dir, *, db_url: str | None = None, port: int | None = None,
                 admin_token: str = "test-admin-token-0123456789", workers: int = 1, timeout: float = 60.0):
        self.study_dir = Path(study_dir)
        self.db_url = db_url
        self.port = port or free_port()
        self.admin_token = admin_token
        self.base = f"http://127.0.0.1:{self.port}"
        cmd = [sys.executable, "-m", "stereofx.cli", "study", "serve", str(self.study_dir), "--host", "127.0.0.1",
               "--port", str(self.port), "--admin-token", admin_token, "--workers", str(workers)]
        if db_url:
            cmd += ["--db", db_url]
        env = {**os.environ, "STEREOFX_QUIET": "1", "PYTHONUNBUFFERED": "1"}
        self.log = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        deadline = time.monotonic() + timeout
        while True:
            if self.proc.poll() is not None:
                raise StereofxError(f"study server exited with {self.proc.returncode}: {self.output()[-2000:]}")
            try:
                if httpx.get(self.base + "/healthz", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                self.kill()
                raise StereofxError(f"study server did not answer within {timeout} s: {self.output()[-2000:]}")
            time.sleep(0.1)

    def output(self) -> str:
        self.log.seek(0)
        return self.log.read().decode(errors="replace")

    @property
    def admin_headers(self) -> dict:
        return {"authorization": f"Bearer {self.admin_token}"}

    def kill(self, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to the server's process group (SIGKILL by default: no clean shutdown)."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)
            self.proc.wait(timeout=30)

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.kill()
        self.log.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def simulate_responses(study, n_participants: int, *, preference: dict | None = None, seed: int = 0,
                       side_bias: dict | None = None, fast: set | None = None, random_chooser: set | None = None):
    """Simulated responses (server export format) of ``n_participants`` following their trial plans.

    Parameters
    ----------
    study : Study or normalised manifest
    preference : dict, optional
        ``{condition: logit strength}`` (Bradley–Terry); default ``{"ours": 1.0}``, others 0.
        Catch trials: the degraded image is always avoided, except by ``random_chooser``.
    side_bias : dict, optional
        ``{participant_number: probability of choosing left}`` (overrides preferences).
    fast : set, optional
        Participant numbers answering in ~200 ms instead of ~2 s.
    random_chooser : set, optional
        Participant numbers choosing at random (inconsistent across repeats).
    """
    import numpy as np

    from study.design import trial_plan

    pref = {"ours": 1.0} if preference is None else preference
    side_bias, fast, random_chooser = side_bias or {}, fast or set(), random_chooser or set()
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(n_participants):
        name = f"p{p:04d}"
        u = rng.normal(0, 0.3)  # participant-specific tendency
        for t in trial_plan(study, seed=1000 + p):
            lc, rc = t["left"]["cond"], t["right"]["cond"]
            if p in side_bias:
                left = rng.random() < side_bias[p]
            elif p in random_chooser:
                left = rng.random() < 0.5
            elif t["kind"] == "catch":
                left = rc == "degraded"
            else:
                d = pref.get(lc, 0.0) - pref.get(rc, 0.0) + (u if lc in pref else -u if rc in pref else 0.0)
                left = rng.random() < 1 / (1 + np.exp(-d))
            rt = float(rng.lognormal(np.log(200 if p in fast else 2000), 0.3))
            rows.append({"participant": name, "trial_index": t["index"], "part": t["part"], "item": t["item"],
                         "kind": t["kind"], "left_cond": lc, "right_cond": rc,
                         "chosen_side": "left" if left else "right", "chosen_cond": lc if left else rc,
                         "rt_ms": rt, "received_at": ""})
    return rows
