"""Request guards and security headers for the study server and the editor (see the package doc)."""

from __future__ import annotations

import hmac
import json

from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import JSONResponse

#: Headers every response of both applications carries; each adds its own content policy.
COMMON_HEADERS = (
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"cross-origin-resource-policy", b"same-origin"),
)


def security_headers(content_security_policy: bytes, *extra: tuple[bytes, bytes]) -> list[tuple[bytes, bytes]]:
    """The header list an application sends: its content security policy, the common headers
    (:data:`COMMON_HEADERS`) and its ``extra`` ones."""
    return [(b"content-security-policy", content_security_policy), *COMMON_HEADERS, *extra]


class ApiError(Exception):
    """A request the application refuses: HTTP ``status`` and a one-line ``message``."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


def error_response(status: int, message: str) -> JSONResponse:
    """The JSON body both applications answer a refused request with (never cached)."""
    return JSONResponse({"error": message}, status_code=status, headers={"cache-control": "no-store"})


async def _http_error(request: Request, exc: HTTPException) -> JSONResponse:
    return error_response(exc.status_code, exc.detail if isinstance(exc.detail, str) else "error")


async def _server_error(request: Request, exc: Exception) -> JSONResponse:
    # never a traceback or the framework's HTML page: one JSON line, details stay in the log
    return error_response(500, "internal server error")


#: Starlette ``exception_handlers``: every framework error (404, 405, …) and every crash
#: answers as :func:`error_response` does.
EXCEPTION_HANDLERS = {HTTPException: _http_error, 500: _server_error}


def tokens_match(given: str | None, expected: str) -> bool:
    """Whether a presented token equals the expected one, in constant time (no timing oracle)."""
    return bool(given) and hmac.compare_digest(given.encode(), expected.encode())


def _reject_constant(name):
    raise ValueError(f"{name} is not allowed in JSON")


def _bounded_int(text):
    # a 4000-digit number parses, then overflows every float comparison (a 500): refuse it here
    if len(text) > 20:
        raise ValueError(f"an integer of {len(text)} digits is not allowed")
    return int(text)


async def read_body(request: Request, max_bytes: int, *, what: str = "request body") -> bytes:
    """The raw body, refused with 413 past ``max_bytes`` — from its declared length when there is
    one (before reading anything), else while it streams in (400 for a malformed length)."""
    length = request.headers.get("content-length")
    if length is not None:
        if not length.isdigit():
            raise ApiError(400, "content-length must be a number")
        if int(length) > max_bytes:
            raise ApiError(413, f"{what} is {int(length)} bytes; the limit is {max_bytes}")
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
        if len(body) > max_bytes:
            raise ApiError(413, f"{what} exceeds the limit of {max_bytes} bytes")
    return bytes(body)


async def read_json(request: Request, max_bytes: int, allowed: set[str]) -> dict:
    """The request body as a JSON object with only ``allowed`` keys, or an ApiError (400/413/415)."""
    ctype = request.headers.get("content-type", "")
    if ctype.split(";")[0].strip().lower() != "application/json":
        raise ApiError(415, f"content-type must be application/json, got {ctype[:60]!r}")
    body = await read_body(request, max_bytes)
    try:
        data = json.loads(body.decode("utf-8"), parse_constant=_reject_constant, parse_int=_bounded_int)
    except (UnicodeDecodeError, ValueError) as exc:
        raise ApiError(400, f"request body is not valid JSON: {str(exc)[:100]}") from None
    except RecursionError:  # nested thousands deep
        raise ApiError(400, "request body is nested too deeply") from None
    if not isinstance(data, dict):
        raise ApiError(400, f"request body must be a JSON object, got {type(data).__name__}")
    extra = set(data) - allowed
    if extra:
        shown = sorted(str(k)[:30] for k in extra)[:5]
        raise ApiError(400, f"unknown field(s) {shown}; allowed: {sorted(allowed)}")
    return data


class SecurityHeaders:
    """Pure ASGI middleware adding ``headers`` to every HTTP response that does not set them itself."""

    def __init__(self, app, headers):
        self.app = app
        self.headers = list(headers)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                message["headers"] = list(message.get("headers", [])) + [
                    (k, v) for k, v in self.headers if k not in names]
            await send(message)

        await self.app(scope, receive, send_with_headers)
