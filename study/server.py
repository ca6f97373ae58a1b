"""The study server: an ASGI app (Starlette) made by :func:`create_app` from a :class:`ServerConfig`.

Routes
------
``GET  /``                              the participant page (jsPsych bundle, no CDN)
``GET  /static/{file}``                 the built front end (``study/web/dist``)
``GET  /img/{id}``                      a stimulus, by opaque id (file names never reveal conditions)
``GET  /api/study``                     public configuration, consent and instruction pages
``POST /api/sessions``                  start (``{"token"|"prolific_pid", "attempt"}``) or resume (``{"resume": id}``);
                                        a retried start with the same ``attempt`` id resumes (200), never 409
``GET  /api/sessions/{id}``             the session's trials and where it stands
``POST /api/sessions/{id}/responses``   one answer ``{"index", "side", "rt_ms"}``; idempotent
``GET  /api/sessions/{id}/results``     accumulated results of finished participants
``POST /api/sessions/{id}/return``      the participant leaves on purpose ``{"reason"}`` (declined consent, withdrew)
``GET  /admin/summary``, ``/admin/export.csv``, ``/admin/export.json``   behind ``Authorization: Bearer``
``GET  /healthz``

Every request is validated strictly (4xx with a JSON ``{"error": ...}`` naming the problem);
bodies are JSON objects with exactly the documented keys, at most ``max_body_bytes``. Every
response carries security headers (CSP without inline scripts, no framing, no referrer,
no sniffing). Nothing personal is stored: no IP address (uvicorn's access log is off), no
user agent; a Prolific ID is kept only as a keyed hash (HMAC-SHA-256 with a secret stored
in the database) so repeat participation can still be refused.
"""

from __future__ import annotations

import base64
import contextlib
import csv
import hashlib
import hmac
import io
import json
import math
import os
import re
import secrets
import sys
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Route

from reference.errors import StereofxError
from study.design import Study, load_study, prepare_catch_images, trial_plan
from study.storage import NotFound, Storage, StorageConflict, open_storage
from webapp import (EXCEPTION_HANDLERS, ApiError, SecurityHeaders, error_response, read_json, security_headers,
                    tokens_match)

WEB_DIST = Path(__file__).with_name("web") / "dist"
SID_RE = re.compile(r"^[A-Za-z0-9_-]{22,64}$")
TOKEN_RE = re.compile(r"^[A-Za-z0-9_-]{6,64}$")
PROLIFIC_RE = re.compile(r"^[A-Za-z0-9]{1,64}$")
MAX_RT_MS = 86_400_000.0
_MEDIA = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".webp": "image/webp", ".gif": "image/gif"}

SECURITY_HEADERS = security_headers(
    b"default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data:; font-src 'self' data:; "
    b"connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'",
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=(), interest-cohort=()"),
)


@dataclass
class ServerConfig:
    """Everything the app needs; tests build one directly (app factory pattern).

    Parameters
    ----------
    study_dir : Path
        The study folder (``study.json`` and images).
    db_url : str, optional
        ``sqlite:///file``, a path, or ``postgresql://...``; default ``STUDY_DIR/responses.sqlite``.
    admin_token : str, optional
        Bearer token of the admin endpoints; random when not given (see ``app.state.admin_token``).
    max_body_bytes : int
        Largest accepted request body.
    web_dist : Path
        The built front end.
    """

    study_dir: Path
    db_url: str | None = None
    admin_token: str | None = None
    max_body_bytes: int = 4096
    web_dist: Path = field(default_factory=lambda: WEB_DIST)
    storage_options: dict = field(default_factory=dict)

    def database(self) -> str:
        return self.db_url or f"sqlite:///{Path(self.study_dir) / 'responses.sqlite'}"


def _ok(data, status: int = 200) -> JSONResponse:
    return JSONResponse(data, status_code=status, headers={"cache-control": "no-store"})


class StudyService:
    """Request-independent logic, shared by the routes (kept apart from HTTP for clarity)."""

    def __init__(self, study: Study, storage: Storage, *, secret: str):
        self.study = study
        self.storage = storage
        self.secret = secret.encode()
        self.n_trials = study.n_trials
        self.images: dict[str, Path] = {}
        self._image_ids: dict[str, str] = {}
        for t in trial_plan(study, seed=0) + self._all_catch_trials():
            for side in ("left", "right"):
                self._image_id(t[side]["image"])
        self._plan = lru_cache(maxsize=8192)(self._make_plan)
        self._results_cache: tuple[float, dict] | None = None
        self._participants: dict[str, dict] = {}
        # stimuli are small: keep them in memory (up to a budget) and serve them without file I/O
        self.image_bytes: dict[str, tuple[bytes, str]] = {}
        budget = 512 * 2**20
        for iid, f in self.images.items():
            if f.is_file() and f.stat().st_size <= budget:
                data = f.read_bytes()
                budget -= len(data)
                self.image_bytes[iid] = (data, '"' + hashlib.sha256(data).hexdigest()[:32] + '"')

    def _all_catch_trials(self) -> list[dict]:
        from study.design import catch_image_path

        if not self.study.manifest["catch_trials"]:
            return []
        return [{"left": {"image": catch_image_path(p["name"], it["id"])}, "right": {"image": catch_image_path(
            p["name"], it["id"])}} for p in self.study.parts for it in p["items"]]

    def _image_id(self, rel: str) -> str:
        iid = self._image_ids.get(rel)
        if iid is None:
            iid = hashlib.sha256(self.secret + rel.encode()).hexdigest()[:20] + Path(rel).suffix.lower()
            self._image_ids[rel] = iid
            self.images[iid] = (self.study.path / rel).resolve()
        return iid

    def _make_plan(self, seed: int) -> tuple[dict, ...]:
        return tuple(trial_plan(self.study, seed=seed))

    def plan(self, seed: int) -> tuple[dict, ...]:
        return self._plan(int(seed))

    def access_key(self, mode: str, token: str | None, prolific_pid: str | None) -> str:
        if mode == "prolific":
            if prolific_pid is None:
                raise ApiError(400, "this study needs a Prolific ID (prolific_pid)")
            if not isinstance(prolific_pid, str) or not PROLIFIC_RE.match(prolific_pid):
                raise ApiError(400, "prolific_pid must be 1-64 letters or digits")
            return "p:" + hmac.new(self.secret, prolific_pid.encode(), hashlib.sha256).hexdigest()
        if token is not None and (not isinstance(token, str) or not TOKEN_RE.match(token)):
            raise ApiError(400, "token must be 6-64 characters from A-Z a-z 0-9 _ -")
        if mode == "tokens":
            if token is None:
                raise ApiError(400, "this study needs an invitation token (token)")
            if not self.storage.token_exists(token):
                raise ApiError(403, "unknown invitation token")
            return "t:" + token
        return ("l:" + token) if token is not None else ("r:" + secrets.token_urlsafe(18))

    def state(self, participant: dict, *, answered: int | None = None) -> dict:
        plan = self.plan(participant["seed"])
        if answered is None:
            answered = len(self.storage.answered(participant["id"]))
        return {
            "session": participant["id"],
            "n_trials": len(plan),
            "next_index": answered,
            "done": participant["finished_at"] is not None or answered >= len(plan),
            "trials": [{"index": t["index"], "part": t["part"], "left": "/img/" + self._image_ids[t["left"]["image"]],
                        "right": "/img/" + self._image_ids[t["right"]["image"]]} for t in plan],
        }

    async def start(self, data: dict) -> tuple[dict, int]:
        resume = data.get("resume")
        if resume is not None:
            if not isinstance(resume, str) or not SID_RE.match(resume):
                raise ApiError(400, "resume must be a session id")
            p = await run_in_threadpool(self.storage.participant, resume)
            if p is None:
                raise ApiError(404, "no such session to resume")
            return await run_in_threadpool(self.state, p), 200
        viewing, reason = self.check_viewing(data.get("viewing"))
        if reason is not None:  # recorded without any identifier, so a token stays unused
            await run_in_threadpool(self.storage.record_exclusion, reason, viewing)
            raise ApiError(403, f"sorry, you cannot take part on this device: {reason}")
        mode = self.study.manifest["access"]
        if mode == "tokens":  # needs a database read
            key = await run_in_threadpool(self.access_key, mode, data.get("token"), data.get("prolific_pid"))
        else:
            key = self.access_key(mode, data.get("token"), data.get("prolific_pid"))
        attempt = data.get("attempt")
        if attempt is not None and (not isinstance(attempt, str) or not SID_RE.match(attempt)):
            raise ApiError(400, "attempt must be 22-64 characters from A-Z a-z 0-9 _ -")
        if attempt is not None and key.startswith("r:"):
            key = "r:" + self._start_id("open", attempt)  # an open link's retry is the same participation
        # With the browser's attempt id the session id is derived from it (keyed hash), so a retry
        # whose first reply was lost finds the session it created instead of a 409.
        sid = secrets.token_urlsafe(24) if attempt is None else self._start_id(key, attempt)
        seed = secrets.randbits(62)
        p, created = await self.storage.start_async(participant_id=sid, access_key=key, seed=seed,
                                                    n_trials=self.n_trials)
        if not created:
            if attempt is not None and p["id"] == sid:  # the same browser retrying: resume
                self._participants[sid] = {"seed": p["seed"], "n_trials": p["n_trials"]}
                if viewing is not None:  # the first try may have stopped before storing it (idempotent)
                    await run_in_threadpool(self.storage.record_viewing, sid, viewing)
                return await run_in_threadpool(self.state, p), 200
            raise ApiError(409, "this participation link or token has already been used; "
                                "each person may take part once")
        self._participants[sid] = {"seed": p["seed"], "n_trials": p["n_trials"]}
        if viewing is not None:
            await run_in_threadpool(self.storage.record_viewing, sid, viewing)
        return self.state(p, answered=0), 201

    def check_viewing(self, raw) -> tuple[dict | None, str | None]:
        """(the reported viewing conditions, validated; why the study's rules exclude them or None)."""
        from study.conditions import exclusion_reason, validate_viewing

        try:
            viewing = None if raw is None else validate_viewing(raw)
        except StereofxError as exc:
            raise ApiError(400, str(exc)) from None
        return viewing, exclusion_reason(self.study.manifest["viewing"], viewing)

    def _start_id(self, key: str, attempt: str) -> str:
        """Session id of the start ``attempt`` (a browser's random id) for access ``key``: a keyed hash,
        so only the browser that holds the attempt id can get it again."""
        digest = hmac.new(self.secret, f"start\0{key}\0{attempt}".encode(), hashlib.sha256).digest()
        return base64.urlsafe_b64encode(digest).decode().rstrip("=")

    def _seed_and_size(self, sid: str) -> dict | None:
        """A participant's (immutable) seed and trial count, cached after the first look-up."""
        p = self._participants.get(sid)
        if p is None:
            p = self.storage.participant(sid)
            if p is None:
                return None
            if len(self._participants) > 200_000:
                self._participants.clear()
            self._participants[sid] = p = {"seed": p["seed"], "n_trials": p["n_trials"]}
        return p

    async def submit(self, sid: str, data: dict) -> dict:
        p = self._participants.get(sid)
        if p is None:
            p = await run_in_threadpool(self._seed_and_size, sid)
            if p is None:
                raise ApiError(404, "no such session")
        index, side, rt = data.get("index"), data.get("side"), data.get("rt_ms")
        n = int(p["n_trials"])
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n:
            raise ApiError(400, f"index must be an integer in [0, {n - 1}], got {str(index)[:20]!r}")
        if side not in ("left", "right"):
            raise ApiError(400, f"side must be 'left' or 'right', got {str(side)[:20]!r}")
        if isinstance(rt, bool) or not isinstance(rt, (int, float)) or not math.isfinite(rt) or not 0 <= rt <= MAX_RT_MS:
            raise ApiError(400, f"rt_ms must be a number of milliseconds in [0, {MAX_RT_MS:.0f}], got {str(rt)[:20]!r}")
        trial = self.plan(p["seed"])[index]
        try:
            status = await self.storage.submit_async(sid, trial, side=side, rt_ms=float(rt), n_trials=n)
        except StorageConflict as exc:
            raise ApiError(409, str(exc)) from None
        except NotFound as exc:
            raise ApiError(404, str(exc)) from None
        nxt = index + 1 if status == "stored" else len(await run_in_threadpool(self.storage.answered, sid))
        return {"status": status, "next_index": nxt, "done": nxt >= n}

    def results(self) -> dict:
        now = time.monotonic()
        if self._results_cache is not None and now - self._results_cache[0] < 1.0:
            return self._results_cache[1]
        rows = self.storage.accumulated()
        finished = self.storage.summary()["participants_finished"]
        parts: dict[str, dict] = {}
        for part, item, cond, votes in rows:
            pr = parts.setdefault(part, {"name": part, "conditions": {}, "items": {}})
            pr["conditions"][cond] = pr["conditions"].get(cond, 0) + votes
            pr["items"].setdefault(item, {})[cond] = votes
        order = [p["name"] for p in self.study.parts]
        out = {"participants": finished, "method": self.study.manifest["method"],
               "parts": [{"name": n, "conditions": parts.get(n, {}).get("conditions", {}),
                          "items": [{"item": k, "votes": v} for k, v in parts.get(n, {}).get("items", {}).items()]}
                         for n in order]}
        self._results_cache = (now, out)
        return out


def create_app(config: ServerConfig) -> Starlette:
    """Build the ASGI app: validates the study, opens and initialises the database.

    Raises
    ------
    StereofxError
        Invalid study, unreachable database, database of another design, front end not built.
    """
    study = load_study(config.study_dir)
    prepare_catch_images(study)
    dist = Path(config.web_dist)
    if not (dist / "study.js").is_file() or not (dist / "index.html").is_file():
        raise StereofxError(f"the study front end is not built ({dist} has no study.js/index.html); "
                            "run scripts/setup.sh or 'npm ci && node build.mjs' in study/web")
    storage = open_storage(config.database(), **config.storage_options)
    storage.init(study_key=study.key)
    secret = storage.meta("secret", default=secrets.token_hex(32))
    service = StudyService(study, storage, secret=secret)
    admin_token = config.admin_token or secrets.token_urlsafe(24)
    max_body = int(config.max_body_bytes)
    manifest = study.manifest
    pages = {"consent": (study.path / manifest["consent"]).read_text(encoding="utf-8") if manifest["consent"] else None,
             "instructions": [(study.path / p).read_text(encoding="utf-8") for p in manifest["instructions"]]}
    static_files = {p.name: p for p in dist.iterdir() if p.is_file()}

    def api(handler):
        async def endpoint(request: Request):
            try:
                return await handler(request)
            except ApiError as exc:
                return error_response(exc.status, exc.message)
        return endpoint

    async def index(request: Request):
        return FileResponse(dist / "index.html", headers={"cache-control": "no-cache"})

    async def static(request: Request):
        f = static_files.get(request.path_params["name"])
        if f is None:
            return error_response(404, "no such file")
        return FileResponse(f, headers={"cache-control": "no-cache"})

    async def image(request: Request):
        iid = request.path_params["iid"]
        cached = service.image_bytes.get(iid)
        if cached is not None:
            data, etag = cached
            headers = {"cache-control": "private, max-age=3600", "etag": etag}
            if request.headers.get("if-none-match") == etag:
                return Response(status_code=304, headers=headers)
            return Response(data, media_type=_MEDIA.get(Path(iid).suffix, "application/octet-stream"), headers=headers)
        f = service.images.get(iid)
        if f is None:
            return error_response(404, "no such image")
        return FileResponse(f, headers={"cache-control": "private, max-age=3600"})

    config_body = json.dumps({**study.public_config(), "n_trials": service.n_trials, **pages}).encode()

    async def study_config(request: Request):
        return Response(config_body, media_type="application/json", headers={"cache-control": "no-store"})

    @api
    async def sessions(request: Request):
        data = await read_json(request, max_body, {"token", "prolific_pid", "resume", "viewing", "attempt"})
        state, status = await service.start(data)
        return _ok(state, status)

    def _sid(request: Request) -> str:
        sid = request.path_params["sid"]
        if not SID_RE.match(sid):
            raise ApiError(404, "no such session")
        return sid

    @api
    async def session_state(request: Request):
        sid = _sid(request)
        p = await run_in_threadpool(storage.participant, sid)
        if p is None:
            raise ApiError(404, "no such session")
        return _ok(await run_in_threadpool(service.state, p))

    @api
    async def responses(request: Request):
        sid = _sid(request)
        data = await read_json(request, max_body, {"index", "side", "rt_ms"})
        return _ok(await service.submit(sid, data))

    @api
    async def return_session(request: Request):
        sid = _sid(request)
        data = await read_json(request, max_body, {"reason"})
        reason = data.get("reason")
        if reason not in ("declined-consent", "withdrew"):
            raise ApiError(400, f"reason must be 'declined-consent' or 'withdrew', got {str(reason)[:30]!r}")
        try:
            status = await run_in_threadpool(storage.record_return, sid, reason)
        except NotFound:
            raise ApiError(404, "no such session") from None
        except StorageConflict as exc:
            raise ApiError(409, str(exc)) from None
        return _ok({"status": status})

    @api
    async def results(request: Request):
        sid = _sid(request)
        p = await run_in_threadpool(storage.participant, sid)
        if p is None:
            raise ApiError(404, "no such session")
        if p["finished_at"] is None:
            raise ApiError(409, "results are shown once the study is complete")
        if not manifest["show_results"]:
            raise ApiError(403, "this study does not show results")
        return _ok(await run_in_threadpool(service.results))

    def _admin(request: Request) -> None:
        auth = request.headers.get("authorization", "")
        given = auth[7:] if auth.lower().startswith("bearer ") else ""
        if not tokens_match(given, admin_token):
            raise ApiError(401, "admin endpoints need 'Authorization: Bearer <admin token>'")

    @api
    async def admin_summary(request: Request):
        _admin(request)
        s = await run_in_threadpool(storage.summary)
        return _ok({**s, "study": study.manifest["title"], "design_key": study.key[:16], "n_trials": service.n_trials,
                    "database": config.database().split("://")[0]})

    @api
    async def admin_json(request: Request):
        _admin(request)
        return _ok({"responses": await run_in_threadpool(storage.responses)})

    @api
    async def admin_csv(request: Request):
        _admin(request)
        rows = await run_in_threadpool(storage.responses)
        buf = io.StringIO()
        from study.storage import RESPONSE_COLUMNS

        w = csv.DictWriter(buf, fieldnames=list(RESPONSE_COLUMNS))
        w.writeheader()
        w.writerows(rows)
        return Response(buf.getvalue(), media_type="text/csv",
                        headers={"cache-control": "no-store", "content-disposition": 'attachment; filename="responses.csv"'})

    async def healthz(request: Request):
        return PlainTextResponse("ok", headers={"cache-control": "no-store"})

    routes = [
        Route("/", index, methods=["GET"]),
        Route("/static/{name}", static, methods=["GET"]),
        Route("/img/{iid}", image, methods=["GET"]),
        Route("/api/study", study_config, methods=["GET"]),
        Route("/api/sessions", sessions, methods=["POST"]),
        Route("/api/sessions/{sid}", session_state, methods=["GET"]),
        Route("/api/sessions/{sid}/responses", responses, methods=["POST"]),
        Route("/api/sessions/{sid}/results", results, methods=["GET"]),
        Route("/api/sessions/{sid}/return", return_session, methods=["POST"]),
        Route("/admin/summary", admin_summary, methods=["GET"]),
        Route("/admin/export.json", admin_json, methods=["GET"]),
        Route("/admin/export.csv", admin_csv, methods=["GET"]),
        Route("/healthz", healthz, methods=["GET"]),
    ]
    @contextlib.asynccontextmanager
    async def lifespan(app):
        yield
        storage.close()

    app = Starlette(routes=routes, exception_handlers=EXCEPTION_HANDLERS,
                    lifespan=lifespan)
    app.add_middleware(SecurityHeaders, headers=SECURITY_HEADERS)
    app.state.service = service
    app.state.storage = storage
    app.state.admin_token = admin_token
    return app


def app_from_env() -> Starlette:
    """App factory for several worker processes (``uvicorn --factory``): config from environment.

    ``STEREOFX_STUDY_DIR``, ``STEREOFX_STUDY_DB``, ``STEREOFX_ADMIN_TOKEN``.
    """
    sys.setswitchinterval(0.001)
    return create_app(ServerConfig(study_dir=Path(os.environ["STEREOFX_STUDY_DIR"]),
                                   db_url=os.environ.get("STEREOFX_STUDY_DB") or None,
                                   admin_token=os.environ.get("STEREOFX_ADMIN_TOKEN") or None))


def serve(config: ServerConfig, *, host: str = "127.0.0.1", port: int = 8000, workers: int = 1,
          announce=print) -> None:
    """Run the server with uvicorn until interrupted (access log off: no IP addresses are kept)."""
    import uvicorn

    if workers > 1:
        if not config.database().startswith(("postgresql://", "postgres://")):
            announce("note: several workers share one SQLite file; PostgreSQL is meant for that")
        token = config.admin_token or secrets.token_urlsafe(24)
        os.environ.update({"STEREOFX_STUDY_DIR": str(config.study_dir), "STEREOFX_STUDY_DB": config.database(),
                           "STEREOFX_ADMIN_TOKEN": token})
        create_app(ServerConfig(study_dir=config.study_dir, db_url=config.database(), admin_token=token,
                                web_dist=config.web_dist))  # validate once, report errors before forking
        announce(f"study server on http://{host}:{port}/ ({workers} workers); admin token: {token}")
        uvicorn.run("study.server:app_from_env", factory=True, host=host, port=port, workers=workers,
                    access_log=False, log_level="warning")
        return
    sys.setswitchinterval(0.001)  # the group-commit thread gets the GIL back quickly after each fsync
    app = create_app(config)
    announce(f"study server on http://{host}:{port}/ ; database {config.database().split('://')[0]}; "
             f"admin token: {app.state.admin_token}")
    uvicorn.run(app, host=host, port=port, access_log=False, log_level="warning", timeout_graceful_shutdown=5)
