"""All SQL of the study kit, for both back ends: SQLite (default) and PostgreSQL.

One schema file (``schema.sql``) serves both engines. Every write goes through one
transaction per request:

* SQLite: one file in WAL mode, ``synchronous=FULL`` by default, ``BEGIN IMMEDIATE``
  transactions; writers inside one process are serialised by a lock (so SQLite's
  sleeping busy handler is only needed between processes), readers run concurrently.
* PostgreSQL (psycopg 3): a small connection pool per process; the participant's row is
  locked (``SELECT ... FOR UPDATE``) so several server processes can share one database.

The invariants the server relies on live in the database itself: one participation per
access key (``UNIQUE``), one response per (participant, trial) (``PRIMARY KEY``), and
responses accepted strictly in trial order, so a retried submission is idempotent and a
different answer to an answered trial ("going back") is refused.

Examples
--------
>>> s = open_storage("sqlite:///:memory:")
>>> s.init(study_key="abc")
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
import queue
import sqlite3
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from reference.errors import StereofxError

SCHEMA_PATH = Path(__file__).with_name("schema.sql")

RESPONSE_COLUMNS = ("participant", "trial_index", "part", "item", "kind", "left_cond", "right_cond",
                    "chosen_side", "chosen_cond", "rt_ms", "received_at")


class StorageConflict(StereofxError):
    """A request that contradicts what is stored (a used token, an answered trial, a wrong order)."""


class NotFound(StereofxError):
    """No such participant session."""


def now_utc() -> str:
    """Current UTC time as ISO 8601 text with milliseconds."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def pseudonym(participant_id: str) -> str:
    """Export name of a participant: a hash of the session id, so exports never reveal the capability."""
    return hashlib.sha256(participant_id.encode()).hexdigest()[:12]


def _schema_statements() -> list[str]:
    text = "\n".join(line for line in SCHEMA_PATH.read_text().splitlines() if not line.strip().startswith("--"))
    return [s.strip() for s in text.split(";") if s.strip()]


class Storage:
    """Common logic; subclasses provide ``_tx`` (a cursor inside one transaction) and ``_read``."""

    url: str
    placeholder = "?"

    # --- subclass hooks -----------------------------------------------------------------
    @contextmanager
    def _tx(self, lock_participant: str | None = None, exclusive: bool = False) -> Iterator[Any]:  # pragma: no cover
        raise NotImplementedError
        yield

    @contextmanager
    def _read(self) -> Iterator[Any]:  # pragma: no cover - abstract
        raise NotImplementedError
        yield

    def close(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _q(self, sql: str) -> str:
        return sql if self.placeholder == "?" else sql.replace("?", self.placeholder)

    # --- schema and meta ----------------------------------------------------------------
    def init(self, *, study_key: str | None = None) -> None:
        """Create the schema (idempotent) and bind the database to one study design.

        Parameters
        ----------
        study_key : str, optional
            Hash of the study design. A database that already holds participants of a
            different design is refused (their stored seeds would map to other trials).
        """
        self._create_schema()
        if study_key is None:
            return
        with self._tx(exclusive=True) as cur:
            cur.execute(self._q("SELECT value FROM meta WHERE key = ?"), ("study_key",))
            row = cur.fetchone()
            if row is None:
                cur.execute(self._q("INSERT INTO meta (key, value) VALUES (?, ?) ON CONFLICT (key) DO NOTHING"),
                            ("study_key", study_key))
            elif row[0] != study_key:
                cur.execute("SELECT COUNT(*) FROM participants")
                if cur.fetchone()[0] > 0:
                    raise StereofxError(
                        f"database {self.url} holds participants of a different study design "
                        f"(stored design key {row[0]}, this study's is {study_key}); use a new database")
                cur.execute(self._q("UPDATE meta SET value = ? WHERE key = ?"), (study_key, "study_key"))

    def meta(self, key: str, default: str | None = None) -> str | None:
        """Get a meta value, storing ``default`` first if the key is absent (atomic between processes)."""
        with self._tx(exclusive=default is not None) as cur:
            if default is not None:
                cur.execute(self._q("INSERT INTO meta (key, value) VALUES (?, ?) ON CONFLICT (key) DO NOTHING"),
                            (key, default))
            cur.execute(self._q("SELECT value FROM meta WHERE key = ?"), (key,))
            row = cur.fetchone()
        return None if row is None else row[0]

    def _create_schema(self) -> None:
        with self._tx(exclusive=True) as cur:
            for stmt in _schema_statements():
                cur.execute(stmt)

    # --- tokens -------------------------------------------------------------------------
    def add_tokens(self, tokens: list[str]) -> int:
        """Store invitation tokens; returns how many were new."""
        added = 0
        with self._tx() as cur:
            for t in tokens:
                cur.execute(self._q("INSERT INTO tokens (token, created_at) VALUES (?, ?) ON CONFLICT (token) DO NOTHING"),
                            (t, now_utc()))
                added += max(cur.rowcount, 0)
        return added

    def token_exists(self, token: str) -> bool:
        with self._read() as cur:
            cur.execute(self._q("SELECT 1 FROM tokens WHERE token = ?"), (token,))
            return cur.fetchone() is not None

    # --- participation ------------------------------------------------------------------
    def start(self, *, participant_id: str, access_key: str, seed: int, n_trials: int) -> tuple[dict, bool]:
        """Create a participation for ``access_key`` unless one exists.

        Returns
        -------
        (participant, created) : (dict, bool)
            The stored participant row, and whether this call inserted it (a retry with the
            same ``participant_id`` finds the row and gets ``False``).
        """
        with self._tx() as cur:
            return self._start_in(cur, participant_id, access_key, seed, n_trials)

    def _start_in(self, cur, participant_id: str, access_key: str, seed: int, n_trials: int) -> tuple[dict, bool]:
        cur.execute(self._q("INSERT INTO participants (id, access_key, seed, n_trials, started_at) "
                            "VALUES (?, ?, ?, ?, ?) ON CONFLICT (access_key) DO NOTHING"),
                    (participant_id, access_key, int(seed), int(n_trials), now_utc()))
        inserted = cur.rowcount == 1  # 0 when the access key was taken (ON CONFLICT DO NOTHING)
        cur.execute(self._q("SELECT id, access_key, seed, n_trials, started_at, finished_at "
                            "FROM participants WHERE access_key = ?"), (access_key,))
        row = self._participant(cur.fetchone())
        return row, inserted and row["id"] == participant_id

    @staticmethod
    def _participant(row) -> dict:
        keys = ("id", "access_key", "seed", "n_trials", "started_at", "finished_at")
        return dict(zip(keys, row))

    def participant(self, participant_id: str) -> dict | None:
        with self._read() as cur:
            cur.execute(self._q("SELECT id, access_key, seed, n_trials, started_at, finished_at "
                                "FROM participants WHERE id = ?"), (participant_id,))
            row = cur.fetchone()
        return None if row is None else self._participant(row)

    def answered(self, participant_id: str) -> list[tuple[int, str]]:
        """(trial_index, chosen_side) of a participant's stored responses, in order."""
        with self._read() as cur:
            cur.execute(self._q("SELECT trial_index, chosen_side FROM responses WHERE participant_id = ? "
                                "ORDER BY trial_index"), (participant_id,))
            return [(int(a), b) for a, b in cur.fetchall()]

    def submit(self, participant_id: str, trial: dict, *, side: str, rt_ms: float, n_trials: int | None = None) -> str:
        """Store one response in its own transaction; idempotent.

        Parameters
        ----------
        participant_id : str
        trial : dict
            The trial of the participant's plan (``index``, ``part``, ``item``, ``kind``,
            ``left``/``right`` with ``cond``); the client never names conditions itself.
        side : {"left", "right"}
        rt_ms : float
            Response time in milliseconds.
        n_trials : int, optional
            The participant's number of trials, if the caller knows it (saves a statement
            on every trial but the last).

        Returns
        -------
        str
            ``"stored"`` or ``"duplicate"`` (the same answer was already stored).

        Raises
        ------
        NotFound
            Unknown participant.
        StorageConflict
            A different answer to an answered trial, or a trial out of order.
        """
        with self._tx(lock_participant=participant_id) as cur:
            return self._submit_in(cur, participant_id, trial, side, rt_ms, n_trials)

    async def _in_thread(self, fn):
        import asyncio

        if getattr(self, "_executor", None) is None:
            from concurrent.futures import ThreadPoolExecutor

            self._executor = ThreadPoolExecutor(max_workers=32, thread_name_prefix="storage")
        return await asyncio.get_running_loop().run_in_executor(self._executor, fn)

    async def submit_async(self, participant_id: str, trial: dict, *, side: str, rt_ms: float,
                           n_trials: int | None = None) -> str:
        """:meth:`submit` for async callers (runs it on this storage's own worker threads)."""
        return await self._in_thread(lambda: self.submit(participant_id, trial, side=side, rt_ms=rt_ms,
                                                         n_trials=n_trials))

    async def start_async(self, **kw) -> tuple[dict, bool]:
        """:meth:`start` for async callers."""
        return await self._in_thread(lambda: self.start(**kw))

    def _submit_in(self, cur, participant_id: str, trial: dict, side: str, rt_ms: float,
                   n_trials: int | None = None) -> str:
        """The statements of :meth:`submit`, inside an open transaction.

        The common case is one statement: an INSERT that only inserts when the participant
        exists, the trial is the next one, and it is not answered yet (the primary key); the
        reason for a refusal is looked up only when nothing was inserted.
        """
        index = int(trial["index"])
        chosen = trial["left"]["cond"] if side == "left" else trial["right"]["cond"]
        cur.execute(self._q(
            "INSERT INTO responses (participant_id, trial_index, part, item, kind, left_cond, right_cond, "
            "chosen_side, chosen_cond, rt_ms, received_at) "
            "SELECT ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ? "
            "WHERE EXISTS (SELECT 1 FROM participants WHERE id = ?) "
            "AND (SELECT COUNT(*) FROM responses WHERE participant_id = ?) = ? "
            "ON CONFLICT (participant_id, trial_index) DO NOTHING"),
            (participant_id, index, trial["part"], trial["item"], trial["kind"], trial["left"]["cond"],
             trial["right"]["cond"], side, chosen, float(rt_ms), now_utc(), participant_id, participant_id, index))
        if cur.rowcount == 1:
            if n_trials is None or index + 1 >= n_trials:  # maybe the last trial: mark the participation finished
                cur.execute(self._q("UPDATE participants SET finished_at = ? WHERE id = ? AND finished_at IS NULL "
                                    "AND n_trials <= (SELECT COUNT(*) FROM responses WHERE participant_id = ?)"),
                            (now_utc(), participant_id, participant_id))
            return "stored"
        cur.execute(self._q("SELECT chosen_side FROM responses WHERE participant_id = ? AND trial_index = ?"),
                    (participant_id, index))
        prev = cur.fetchone()
        if prev is not None:
            if prev[0] == side:
                return "duplicate"
            raise StorageConflict(f"trial {index} was already answered ({prev[0]}); answers cannot be changed")
        cur.execute(self._q("SELECT COUNT(*) FROM participants WHERE id = ?"), (participant_id,))
        if int(cur.fetchone()[0]) == 0:
            raise NotFound(f"no participant session {participant_id[:8]}…")
        cur.execute(self._q("SELECT COUNT(*) FROM responses WHERE participant_id = ?"), (participant_id,))
        count = int(cur.fetchone()[0])
        raise StorageConflict(f"trial {index} is out of order: the next trial to answer is {count}")

    # --- reading for results, admin and analysis ----------------------------------------
    def accumulated(self) -> list[tuple[str, str, str, int]]:
        """(part, item, chosen_cond, votes) over finished participants' main trials."""
        with self._read() as cur:
            cur.execute("SELECT r.part, r.item, r.chosen_cond, COUNT(*) FROM responses r "
                        "JOIN participants p ON p.id = r.participant_id "
                        "WHERE p.finished_at IS NOT NULL AND r.kind = 'main' "
                        "GROUP BY r.part, r.item, r.chosen_cond ORDER BY r.part, r.item, r.chosen_cond")
            return [(a, b, c, int(n)) for a, b, c, n in cur.fetchall()]

    def summary(self) -> dict:
        """Live counts for the admin page."""
        with self._read() as cur:
            cur.execute("SELECT COUNT(*), COUNT(finished_at) FROM participants")
            started, finished = (int(v) for v in cur.fetchone())
            cur.execute("SELECT COUNT(*) FROM responses")
            n_resp = int(cur.fetchone()[0])
            cur.execute("SELECT COUNT(*) FROM tokens")
            n_tokens = int(cur.fetchone()[0])
            cur.execute("SELECT part, COUNT(*) FROM responses GROUP BY part ORDER BY part")
            per_part = {p: int(n) for p, n in cur.fetchall()}
        return {"participants_started": started, "participants_finished": finished, "responses": n_resp,
                "tokens": n_tokens, "responses_per_part": per_part}

    def responses(self) -> list[dict]:
        """Every stored response, pseudonymised, in (participant, trial) order."""
        with self._read() as cur:
            cur.execute("SELECT participant_id, trial_index, part, item, kind, left_cond, right_cond, chosen_side, "
                        "chosen_cond, rt_ms, received_at FROM responses ORDER BY participant_id, trial_index")
            rows = cur.fetchall()
        out = []
        for r in rows:
            d = dict(zip(RESPONSE_COLUMNS, r))
            d["participant"] = pseudonym(r[0])
            d["trial_index"] = int(d["trial_index"])
            d["rt_ms"] = float(d["rt_ms"])
            out.append(d)
        return out

    # --- viewing conditions, exclusions, returns (issue 21) -----------------------------
    def record_viewing(self, participant_id: str, viewing: dict) -> None:
        """Store the viewing conditions reported at a participant's start (once; a resume keeps the first)."""
        from study.conditions import VIEWING_KEYS

        cols = ", ".join(VIEWING_KEYS)
        with self._tx() as cur:
            cur.execute(self._q(f"INSERT INTO viewing (participant_id, {cols}) VALUES (?, {', '.join('?' * len(VIEWING_KEYS))}) "
                                "ON CONFLICT (participant_id) DO NOTHING"),
                        (participant_id, *(viewing[k] for k in VIEWING_KEYS)))

    def record_exclusion(self, reason: str, viewing: dict | None) -> None:
        """Store one start refused by the viewing rules (no participant, no token, no identifier)."""
        import secrets

        from study.conditions import VIEWING_KEYS

        v = viewing or {}
        with self._tx() as cur:
            cur.execute(self._q(f"INSERT INTO exclusions (id, reason, {', '.join(VIEWING_KEYS)}, recorded_at) "
                                f"VALUES (?, ?, {', '.join('?' * len(VIEWING_KEYS))}, ?)"),
                        (secrets.token_hex(12), reason, *(v.get(k) for k in VIEWING_KEYS), now_utc()))

    def record_return(self, participant_id: str, reason: str) -> str:
        """Mark a participant as returned (left on purpose); ``"stored"`` or ``"duplicate"``."""
        with self._tx(lock_participant=participant_id) as cur:
            cur.execute(self._q("SELECT finished_at FROM participants WHERE id = ?"), (participant_id,))
            row = cur.fetchone()
            if row is None:
                raise NotFound(f"no participant session {participant_id[:8]}…")
            if row[0] is not None:
                raise StorageConflict("this participation is complete; it cannot be returned")
            cur.execute(self._q("INSERT INTO returns (participant_id, reason, returned_at) VALUES (?, ?, ?) "
                                "ON CONFLICT (participant_id) DO NOTHING"), (participant_id, reason, now_utc()))
            return "stored" if cur.rowcount == 1 else "duplicate"

    def participation(self) -> dict:
        """Every participation (pseudonymised) with its answers, return and viewing conditions, and the exclusions.

        Returns ``{"participants": [...], "exclusions": [...]}``; a participant's ``status`` is
        ``complete``, ``returned`` or ``incomplete``.
        """
        from study.conditions import VIEWING_KEYS

        vcols = ", ".join(f"v.{k}" for k in VIEWING_KEYS)
        with self._read() as cur:
            cur.execute(f"SELECT p.id, p.n_trials, p.started_at, p.finished_at, "
                        f"(SELECT COUNT(*) FROM responses r WHERE r.participant_id = p.id), "
                        f"t.reason, {vcols} FROM participants p "
                        f"LEFT JOIN returns t ON t.participant_id = p.id "
                        f"LEFT JOIN viewing v ON v.participant_id = p.id ORDER BY p.started_at, p.id")
            rows = cur.fetchall()
            cur.execute(f"SELECT reason, {', '.join(VIEWING_KEYS)}, recorded_at FROM exclusions ORDER BY recorded_at, id")
            exc = cur.fetchall()
        parts = []
        for r in rows:
            d = {"participant": pseudonym(r[0]), "n_trials": int(r[1]), "started_at": r[2], "finished_at": r[3],
                 "answered": int(r[4]), "return_reason": r[5],
                 **{k: v for k, v in zip(VIEWING_KEYS, r[6:])}}
            d["status"] = "complete" if r[3] is not None else ("returned" if r[5] is not None else "incomplete")
            parts.append(d)
        exclusions = [dict(zip(("reason", *VIEWING_KEYS, "recorded_at"), e)) for e in exc]
        return {"participants": parts, "exclusions": exclusions}


class _Job:
    """One submission waiting for the group commit; completion via an Event or an asyncio future."""

    __slots__ = ("args", "done", "result", "error", "loop", "future")

    def __init__(self, args, loop=None, future=None):
        self.args = args
        self.done = threading.Event()
        self.result = None
        self.error: BaseException | None = None
        self.loop, self.future = loop, future

    def finish(self) -> None:
        self.done.set()
        if self.future is not None:
            self.loop.call_soon_threadsafe(self._resolve)

    def _resolve(self) -> None:
        if self.future.done():
            return
        if self.error is not None:
            self.future.set_exception(self.error)
        else:
            self.future.set_result(self.result)


class SQLiteStorage(Storage):
    """SQLite back end: one file, WAL, ``BEGIN IMMEDIATE`` writes, one connection per thread.

    Submissions use *group commit*: one writer thread takes every submission waiting at that
    moment into one ``BEGIN IMMEDIATE … COMMIT`` transaction and acknowledges them only after
    the commit. Each submission writes with one INSERT (atomic by itself) and refuses with
    SELECTs only, so one refused answer never undoes another.
    With ``synchronous=FULL`` each commit costs one fsync, so batching is what lets a single
    file keep up with hundreds of concurrent participants without giving up durability.
    """

    placeholder = "?"

    def __init__(self, path: str | os.PathLike, *, synchronous: str = "FULL"):
        self.path = str(path)
        self.url = f"sqlite:///{self.path}"
        if synchronous.upper() not in ("OFF", "NORMAL", "FULL", "EXTRA"):
            raise StereofxError(f"synchronous must be OFF, NORMAL, FULL or EXTRA, got {synchronous!r}")
        self.synchronous = synchronous.upper()
        if self.path != ":memory:":
            parent = Path(self.path).parent
            if not parent.is_dir():
                raise StereofxError(f"database folder {parent} does not exist")
        self._local = threading.local()
        self._write_lock = threading.Lock()
        self._all: list[sqlite3.Connection] = []
        self._all_lock = threading.Lock()
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._writer: threading.Thread | None = None
        self._writer_lock = threading.Lock()
        self.max_batch = 256

    def _ensure_writer(self) -> None:
        if self._writer is None:
            with self._writer_lock:
                if self._writer is None:
                    self._writer = threading.Thread(target=self._write_loop, name="sqlite-group-commit", daemon=True)
                    self._writer.start()

    def _run_job(self, fn, *args):
        self._ensure_writer()
        job = _Job((fn, args))
        self._jobs.put(job)
        job.done.wait()
        if job.error is not None:
            raise job.error
        return job.result

    def submit(self, participant_id: str, trial: dict, *, side: str, rt_ms: float, n_trials: int | None = None) -> str:
        return self._run_job(self._submit_in, participant_id, trial, side, rt_ms, n_trials)

    def start(self, *, participant_id: str, access_key: str, seed: int, n_trials: int) -> tuple[dict, bool]:
        return self._run_job(self._start_in, participant_id, access_key, seed, n_trials)

    async def _job_async(self, fn, *args):
        import asyncio

        self._ensure_writer()
        loop = asyncio.get_running_loop()
        job = _Job((fn, args), loop, loop.create_future())
        self._jobs.put(job)
        return await job.future

    async def submit_async(self, participant_id: str, trial: dict, *, side: str, rt_ms: float,
                           n_trials: int | None = None) -> str:
        return await self._job_async(self._submit_in, participant_id, trial, side, rt_ms, n_trials)

    async def start_async(self, *, participant_id: str, access_key: str, seed: int, n_trials: int):
        return await self._job_async(self._start_in, participant_id, access_key, seed, n_trials)

    def _write_loop(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            batch = [job]
            while len(batch) < self.max_batch:
                try:
                    nxt = self._jobs.get_nowait()
                except queue.Empty:
                    break
                if nxt is None:
                    self._jobs.put(None)
                    break
                batch.append(nxt)
            self._commit_batch(batch)

    def _commit_batch(self, batch: list[_Job]) -> None:
        try:
            c = self._conn()
            with self._write_lock:
                cur = c.cursor()
                cur.execute("BEGIN IMMEDIATE")
                try:
                    for job in batch:
                        # each job writes with single statements (atomic on their own) and refuses with
                        # SELECTs only, so a refused job leaves nothing to undo: no savepoint needed
                        try:
                            fn, args = job.args
                            job.result = fn(cur, *args)
                        except StereofxError as exc:
                            job.error = exc
                    cur.execute("COMMIT")
                except BaseException:
                    if c.in_transaction:
                        cur.execute("ROLLBACK")
                    raise
                finally:
                    cur.close()
        except BaseException as exc:  # nothing of this batch was stored: tell every waiting request
            for job in batch:
                job.result, job.error = None, exc
        finally:
            for job in batch:
                job.finish()

    def _conn(self) -> sqlite3.Connection:
        c = getattr(self._local, "conn", None)
        if c is None:
            c = sqlite3.connect(self.path, isolation_level=None, timeout=30.0, check_same_thread=False)
            c.execute("PRAGMA journal_mode=WAL")
            c.execute(f"PRAGMA synchronous={self.synchronous}")
            c.execute("PRAGMA foreign_keys=ON")
            c.execute("PRAGMA busy_timeout=30000")
            self._local.conn = c
            with self._all_lock:
                self._all.append(c)
        return c

    @contextmanager
    def _tx(self, lock_participant: str | None = None, exclusive: bool = False):
        c = self._conn()
        with self._write_lock:
            cur = c.cursor()
            cur.execute("BEGIN IMMEDIATE")
            try:
                yield cur
            except BaseException:
                cur.execute("ROLLBACK")
                raise
            else:
                cur.execute("COMMIT")
            finally:
                cur.close()

    @contextmanager
    def _read(self):
        cur = self._conn().cursor()
        try:
            yield cur
        finally:
            cur.close()

    def close(self) -> None:
        if self._writer is not None:
            self._jobs.put(None)
            self._writer.join(timeout=30)
            self._writer = None
        with self._all_lock:
            for c in self._all:
                try:
                    c.close()
                except sqlite3.ProgrammingError:  # closed from another thread's perspective
                    pass
            self._all.clear()
        self._local = threading.local()


class PostgresStorage(Storage):
    """PostgreSQL back end (psycopg 3): a small LIFO connection pool, one transaction per call."""

    placeholder = "%s"

    def __init__(self, url: str, *, max_connections: int = 16):
        import psycopg  # only needed for this back end

        self._psycopg = psycopg
        self.url = url
        self._max = int(max_connections)
        self._pool: queue.LifoQueue = queue.LifoQueue()
        self._sem = threading.BoundedSemaphore(self._max)
        self._lock = threading.Lock()
        self._all: list[Any] = []
        try:
            self._pool.put(self._connect())
        except psycopg.OperationalError as exc:
            raise StereofxError(f"cannot connect to PostgreSQL at {_redact(url)}: {' '.join(str(exc).split())}") from None

    def _connect(self):
        conn = self._psycopg.connect(self.url, autocommit=True)
        with self._lock:
            self._all.append(conn)
        return conn

    def _acquire(self):
        self._sem.acquire()
        try:
            conn = self._pool.get_nowait()
            if conn.closed or conn.broken:
                conn = self._connect()
        except queue.Empty:
            try:
                conn = self._connect()
            except BaseException:
                self._sem.release()
                raise
        return conn

    def _release(self, conn) -> None:
        self._pool.put(conn)
        self._sem.release()

    @contextmanager
    def _tx(self, lock_participant: str | None = None, exclusive: bool = False):
        conn = self._acquire()
        try:
            with conn.transaction():
                cur = conn.cursor()
                if lock_participant is not None:
                    cur.execute("SELECT id FROM participants WHERE id = %s FOR UPDATE", (lock_participant,))
                if exclusive:
                    # serialise schema creation between processes (CREATE ... IF NOT EXISTS can race)
                    cur.execute("SELECT pg_advisory_xact_lock(7242011)")
                yield cur
        finally:
            self._release(conn)

    @contextmanager
    def _read(self):
        conn = self._acquire()
        try:
            with conn.transaction():
                yield conn.cursor()
        finally:
            self._release(conn)

    def close(self) -> None:
        with self._lock:
            for c in self._all:
                c.close()
            self._all.clear()


def _redact(url: str) -> str:
    """A database URL with its password replaced by ``***``."""
    if "@" in url and "://" in url:
        scheme, rest = url.split("://", 1)
        cred, host = rest.rsplit("@", 1)
        user = cred.split(":", 1)[0]
        return f"{scheme}://{user}:***@{host}" if ":" in cred else url
    return url


def open_storage(url: str | os.PathLike, **options) -> Storage:
    """Open a study database from a URL or a path.

    Parameters
    ----------
    url : str or path
        ``sqlite:///path/to/file.sqlite`` or a plain path (SQLite), or
        ``postgresql://user@host:port/dbname`` (PostgreSQL).
    **options
        ``synchronous`` for SQLite, ``max_connections`` for PostgreSQL.
    """
    text = str(url)
    if text.startswith(("postgresql://", "postgres://")):
        return PostgresStorage(text, **options)
    if text.startswith("sqlite:///"):
        text = text[len("sqlite:///"):]
    elif "://" in text:
        raise StereofxError(f"database URL must start with sqlite:/// or postgresql://, got {_redact(text)!r}")
    return SQLiteStorage(text, **options)
