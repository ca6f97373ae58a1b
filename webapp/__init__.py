"""Web plumbing shared by stereofx's two local web applications.

The 2AFC study server (:mod:`study.server`) and the effect editor (:mod:`editor.server`)
are different applications, but they guard their requests the same way; this package is
the one home of that code (it imports no stereofx package, so both may use it):

* :class:`ApiError`, :func:`read_body` and :func:`read_json` — a bounded body, strictly parsed JSON;
* :class:`SecurityHeaders` and :func:`security_headers` — the response headers both send;
* :func:`tokens_match` — constant-time comparison of a presented token;
* :data:`EXCEPTION_HANDLERS` — framework errors and crashes as one JSON error line.
"""

from .plumbing import (EXCEPTION_HANDLERS, ApiError, SecurityHeaders, error_response, read_body, read_json,
                       security_headers, tokens_match)

__all__ = ["EXCEPTION_HANDLERS", "ApiError", "SecurityHeaders", "error_response", "read_body", "read_json",
           "security_headers", "tokens_match"]
