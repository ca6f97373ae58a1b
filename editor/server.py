"""The editor's web app: a Starlette app made by :func:`create_app` around one :class:`EditSession`.

Same framework and request guards as the study server (both use :mod:`webapp`): strict JSON
bodies with only the documented keys (4xx with ``{"error": ...}`` naming the problem),
security headers on every response (CSP ``default-src 'self'``, no framing, no
referrer), loopback by default, no access log.

Session token: :func:`create_app` is given (or makes) a random token; the printed URL
carries it as ``/?token=...``; that first page load sets an ``HttpOnly; SameSite=Strict``
cookie. Every other route (API, previews) needs the cookie or an ``X-Stereofx-Token``
header and answers 403 otherwise; requests whose ``Host`` is not the server's own
loopback name (DNS rebinding) or whose ``Origin`` is another site are refused too.
Nothing is fetched from or sent to other machines; an uploaded texture is written only
into the session's output folder.

Routes (all ``/api/*`` answer JSON unless noted)
------------------------------------------------
``GET  /``  ``GET /static/{app.js,style.css}``     the page
``GET  /api/state``                             recipe, jobs, highlights, undo/redo availability
``POST /api/fog``          ``{"values", "commit"}``   fog parameters → the re-rendered preview (JPEG;
                                                ``X-Render-Ms`` header: server render time)
``GET  /api/preview/{original,fog,mask,matte,bokeh,star}``   images of the preview
``GET  /api/preview/depth?kind=raw|refined``    colour-mapped disparity (PNG)
``GET  /api/curve``                             fog amount vs distance (the plot beside the arc)
``POST /api/strokes``      ``{"stroke"}`` | ``{"clear": true}``   depth-aware brush/eraser stroke (full-res px)
``POST /api/texture``      raw PNG/JPEG body (``image/png``, ``image/jpeg``); ``POST /api/texture/clear``
``POST /api/bokeh``        ``{"values", "commit", "render"}``   bokeh parameters; starts the preview job
``POST /api/scribbles``    ``{"scribble"}`` | ``{"clear": true}``  fg/bg matting scribble; starts the matte job
``POST /api/star``         ``{"values", "commit", "render"}``   star parameters (``disabled`` toggles highlights)
``POST /api/refine``       ``{"method"}``           refinement strategy of the depth (job)
``POST /api/undo``, ``POST /api/redo``
``POST /api/export``       ``{"effect"}``           full-resolution result + recipe (job)
``GET  /api/jobs/{name}``                        a job's stage, fraction and result
"""

from __future__ import annotations

import functools
import secrets
from pathlib import Path

import anyio
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Route

from reference.errors import StereofxError
from webapp import (EXCEPTION_HANDLERS, ApiError, SecurityHeaders, error_response, read_body, read_json,
                    security_headers, tokens_match)

from .session import EditSession

STATIC = Path(__file__).with_name("static")
COOKIE = "stereofx_edit"
HEADER = "x-stereofx-token"
_STATIC_FILES = {"app.js": "text/javascript", "style.css": "text/css"}
_PREVIEWS = ("original", "fog", "mask", "matte", "bokeh", "star", "depth")

SECURITY_HEADERS = security_headers(
    b"default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; connect-src 'self'; "
    b"object-src 'none'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'",
    (b"cache-control", b"no-store"),
)


def _bool(data: dict, key: str, default: bool = False) -> bool:
    v = data.get(key, default)
    if not isinstance(v, bool):
        raise ApiError(400, f"{key} must be true or false, got {v!r}")
    return v


def _obj(data: dict, key: str) -> dict:
    v = data.get(key)
    if not isinstance(v, dict):
        raise ApiError(400, f"{key} must be a JSON object, got {type(v).__name__}")
    return v


def create_app(session: EditSession, *, token: str | None = None, allowed_hosts=("127.0.0.1", "localhost"),
               max_body_bytes: int = 2_000_000, max_upload_bytes: int = 50_000_000,
               max_heavy_requests: int = 4) -> Starlette:
    """The editor app for ``session``; ``app.state.token`` is the session token.

    Work a request does (renders, strokes, uploads) runs off the event loop on at most
    ``max_heavy_requests`` threads at once; the state and job polls have their own, so a slow
    request never holds up the page's progress display."""
    token = token or secrets.token_urlsafe(24)
    heavy = anyio.CapacityLimiter(int(max_heavy_requests))

    async def work(fn, *args, **kwargs):
        return await anyio.to_thread.run_sync(functools.partial(fn, *args, **kwargs), limiter=heavy)
    index_html = (STATIC / "index.html").read_bytes()
    hosts = None if allowed_hosts is None else {h.lower() for h in allowed_hosts}

    def _host_ok(request: Request) -> bool:
        if hosts is None:  # listening on every interface: the user chose to be reachable by any name
            return True
        host = request.headers.get("host", "")
        name = host.rsplit(":", 1)[0] if not host.startswith("[") else host.split("]")[0] + "]"
        return name.lower() in hosts

    def _authorised(request: Request) -> bool:
        given = request.headers.get(HEADER) or request.cookies.get(COOKIE) or ""
        return tokens_match(given, token)

    def guard(handler):
        async def wrapped(request: Request):
            if not _host_ok(request):
                return error_response(403, "requests must be addressed to this machine's loopback name")
            origin = request.headers.get("origin")
            if origin is not None and request.method != "GET":
                own = f"{request.url.scheme}://{request.headers.get('host', '')}"
                if origin != own:
                    return error_response(403, f"cross-origin request from {origin[:80]!r} refused")
            if not _authorised(request):
                return error_response(403, "this editor session needs its token: open the URL printed by 'stereofx edit'")
            try:
                return await handler(request)
            except ApiError as exc:
                return error_response(exc.status, exc.message)
            except StereofxError as exc:
                return error_response(422, str(exc))
        return wrapped

    async def index(request: Request):
        if not _host_ok(request):
            return error_response(403, "requests must be addressed to this machine's loopback name")
        given = request.query_params.get("token", "")
        if tokens_match(given, token):
            resp = Response(index_html, media_type="text/html; charset=utf-8")
            resp.set_cookie(COOKIE, token, httponly=True, samesite="strict", path="/")
            return resp
        if _authorised(request):
            return Response(index_html, media_type="text/html; charset=utf-8")
        return error_response(403, "this editor session needs its token: open the URL printed by 'stereofx edit'")

    async def static(request: Request):
        name = request.path_params["name"]
        if name not in _STATIC_FILES:
            return error_response(404, "no such file")
        return FileResponse(STATIC / name, media_type=_STATIC_FILES[name])

    async def json_body(request: Request, allowed: set[str]) -> dict:
        return await read_json(request, max_body_bytes, allowed)

    @guard
    async def state(request: Request):
        return JSONResponse(await run_in_threadpool(session.state))

    @guard
    async def fog(request: Request):
        data = await json_body(request, {"values", "commit"})
        values = _obj(data, "values")
        commit = _bool(data, "commit")
        await work(session.set_section, "fog", values, commit=commit)
        jpeg, ms = await work(session.render_fog_preview)
        return Response(jpeg, media_type="image/jpeg", headers={"x-render-ms": f"{ms:.2f}"})

    @guard
    async def preview(request: Request):
        kind = request.path_params["kind"]
        if kind not in _PREVIEWS:
            raise ApiError(404, f"no preview {kind!r}; valid: {', '.join(_PREVIEWS)}")
        if kind == "original":
            return Response(session.original_jpeg, media_type="image/jpeg")
        if not session.ready:
            raise ApiError(409, "depth is not ready yet")
        if kind == "fog":
            jpeg, ms = await work(session.render_fog_preview)
            return Response(jpeg, media_type="image/jpeg", headers={"x-render-ms": f"{ms:.2f}"})
        if kind == "mask":
            import numpy as np

            from .session import encode_png

            def mask_png():
                m = session.mask_preview()
                h, w = session.left_p.shape[:2]
                rgba = np.zeros((h, w, 4), np.uint8)
                if m is not None:
                    rgba[..., 0], rgba[..., 1], rgba[..., 2] = 255, 120, 0
                    rgba[..., 3] = np.round(np.clip(m, 0, 1) * 110).astype(np.uint8)
                return encode_png(rgba)
            return Response(await work(mask_png), media_type="image/png")
        if kind == "matte":
            return Response(await work(session.matte_png), media_type="image/png")
        if kind == "depth":
            k = request.query_params.get("kind", "refined")
            return Response(await work(session.depth_png, k), media_type="image/png")
        data = session.bokeh_preview if kind == "bokeh" else session.star_preview
        if data is None:
            raise ApiError(404, f"no {kind} preview yet")
        return Response(data, media_type="image/jpeg")

    @guard
    async def curve(request: Request):
        return JSONResponse(await work(session.curve))

    @guard
    async def strokes(request: Request):
        data = await json_body(request, {"stroke", "clear"})
        if _bool(data, "clear"):
            await work(session.clear_strokes)
        else:
            await work(session.add_stroke, _obj(data, "stroke"))
        return JSONResponse({"strokes": len(session.recipe["fog"]["strokes"])})

    @guard
    async def texture(request: Request):
        ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
        suffix = {"image/png": ".png", "image/jpeg": ".jpg"}.get(ctype)
        if suffix is None:
            raise ApiError(415, f"texture must be sent as image/png or image/jpeg, got {ctype[:40]!r}")
        body = await read_body(request, max_upload_bytes, what="texture")
        await work(session.set_texture, body, suffix)
        return JSONResponse({"texture": session.recipe["fog"]["texture"]})

    @guard
    async def texture_clear(request: Request):
        await json_body(request, set())
        await work(session.clear_texture)
        return JSONResponse({"texture": None})

    def _effect_route(section: str, start):
        @guard
        async def route(request: Request):
            data = await json_body(request, {"values", "commit", "render"})
            values = _obj(data, "values") if "values" in data else {}
            await work(session.set_section, section, values, commit=_bool(data, "commit"))
            if _bool(data, "render", True):
                await work(start)
            return JSONResponse({"ok": True})
        return route

    @guard
    async def scribbles(request: Request):
        data = await json_body(request, {"scribble", "clear"})
        if _bool(data, "clear"):
            await work(session.clear_scribbles)
        else:
            await work(session.add_scribble, _obj(data, "scribble"))
        await work(session.start_matte)
        return JSONResponse({"scribbles": len(session.recipe["bokeh"]["scribbles"])})

    @guard
    async def refine(request: Request):
        data = await json_body(request, {"method"})
        method = data.get("method")
        if method is not None and not isinstance(method, str):
            raise ApiError(400, f"method must be a string or null, got {method!r}")
        await work(session.start_refine, None if method in (None, "none") else method)
        return JSONResponse({"ok": True})

    def _history(step):
        @guard
        async def route(request: Request):
            await json_body(request, set())
            moved = await work(step)
            return JSONResponse({"moved": moved})
        return route

    @guard
    async def export(request: Request):
        data = await json_body(request, {"effect"})
        effect = data.get("effect", "fog")
        if not isinstance(effect, str):
            raise ApiError(400, f"effect must be a string, got {effect!r}")
        await work(session.start_export, effect)
        return JSONResponse({"ok": True})

    @guard
    async def job(request: Request):
        name = request.path_params["name"]
        if name not in session.jobs:
            raise ApiError(404, f"no job {name!r}; valid: {', '.join(session.jobs)}")
        return JSONResponse(session.jobs[name].status())

    routes = [
        Route("/", index, methods=["GET"]),
        Route("/static/{name}", static, methods=["GET"]),
        Route("/favicon.ico", lambda request: Response(status_code=204), methods=["GET"]),
        Route("/api/state", state, methods=["GET"]),
        Route("/api/fog", fog, methods=["POST"]),
        Route("/api/preview/{kind}", preview, methods=["GET"]),
        Route("/api/curve", curve, methods=["GET"]),
        Route("/api/strokes", strokes, methods=["POST"]),
        Route("/api/texture", texture, methods=["POST"]),
        Route("/api/texture/clear", texture_clear, methods=["POST"]),
        Route("/api/bokeh", _effect_route("bokeh", session.start_bokeh), methods=["POST"]),
        Route("/api/scribbles", scribbles, methods=["POST"]),
        Route("/api/star", _effect_route("star", session.start_star), methods=["POST"]),
        Route("/api/refine", refine, methods=["POST"]),
        Route("/api/undo", _history(session.undo), methods=["POST"]),
        Route("/api/redo", _history(session.redo), methods=["POST"]),
        Route("/api/export", export, methods=["POST"]),
        Route("/api/jobs/{name}", job, methods=["GET"]),
    ]
    app = Starlette(routes=routes, exception_handlers=EXCEPTION_HANDLERS)
    app.add_middleware(SecurityHeaders, headers=SECURITY_HEADERS)
    app.state.token = token
    app.state.session = session
    return app


def serve(session: EditSession, *, host: str = "127.0.0.1", port: int = 8765, token: str | None = None,
          announce=print) -> None:
    """Compute depth in the background and serve the editor until interrupted."""
    import uvicorn

    if host in ("127.0.0.1", "localhost", "::1"):
        hosts = ("127.0.0.1", "localhost", "[::1]")
    elif host in ("0.0.0.0", "::", ""):
        hosts = None
        announce("note: listening on every interface; anyone who can reach this machine and has the token can edit")
    else:
        hosts = (host if ":" not in host else f"[{host}]",)
    app = create_app(session, token=token, allowed_hosts=hosts)
    session.start_depth()
    shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
    announce(f"stereofx editor: http://{shown}:{port}/?token={app.state.token}", flush=True)
    uvicorn.run(app, host=host, port=port, access_log=False, log_level="warning", timeout_graceful_shutdown=3)
