"""The one error shape of the API and the handlers that produce it.

Every error answer is ``{"error": {"code", "message", "field"}}`` with a 4xx (or a 503 when the
server is overloaded); a 500 means a bug and is produced only by :class:`hide.server.guard.RequestGuard`.
"""

from __future__ import annotations

import json
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from hide.refs import RefError
from hide.server.models import InputError
from hide.server.schemas import GRID_TAGS
from hide.server.sessions import SessionError
from hide.store import NotFoundError


class ApiError(Exception):
    """An error answer: HTTP status, stable code, message naming the bad value, offending field."""

    def __init__(self, status: int, code: str, message: str, field: str | None = None,
                 headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status, self.code, self.message, self.field, self.headers = status, code, message, field, headers


def error_body(code: str, message: str, field: str | None = None) -> bytes:
    """The JSON bytes of one error (for the pure-ASGI layers that cannot use a Response class)."""
    return json.dumps({"error": {"code": code, "message": message, "field": field}}).encode()


def error_response(status: int, code: str, message: str, field: str | None = None,
                   headers: dict[str, str] | None = None) -> JSONResponse:
    """The one error shape."""
    return JSONResponse({"error": {"code": code, "message": message, "field": field}}, status_code=status,
                        headers=headers)


def _field_of(loc: tuple[Any, ...]) -> str | None:
    parts = [p for p in loc if p not in ("body", "query", "path") and p not in GRID_TAGS]
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or None


def validation_error(errors: list[dict[str, Any]]) -> ApiError:
    """The first pydantic error as an :class:`ApiError` naming its field (400 for unparsable JSON)."""
    first = errors[0]
    if first.get("type") == "json_invalid":
        ctx = first.get("ctx", {}) or {}
        return ApiError(400, "malformed_json", f"the request body is not valid JSON: "
                        f"{ctx.get('error', first.get('msg'))}")
    field_name = _field_of(tuple(first.get("loc", ())))
    msg = first.get("msg", "invalid value")
    if first.get("type") == "missing":
        msg = "field required" if field_name else "a JSON request body is required"
    elif first.get("type") == "extra_forbidden":
        msg = f"unknown field {field_name!r} (check its spelling; the schema is at /openapi.json)"
    else:
        shown = repr(first.get("input"))
        if len(shown) > 80:
            shown = shown[:77] + "..."
        msg = f"{msg} (got {shown})"
    more = f" (+{len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})" if len(errors) > 1 else ""
    where = f"{field_name}: " if field_name else ""
    return ApiError(422, "invalid_request", f"{where}{msg}{more}", field_name)


def model_error(exc: Exception, field_name: str) -> ApiError:
    """Map a registry exception for a requested reference onto a 4xx."""
    if isinstance(exc, RefError):
        return ApiError(422, "invalid_ref", str(exc), field_name)
    if isinstance(exc, NotFoundError):
        return ApiError(404, "unknown_model", str(exc), field_name)
    # The artifact exists but cannot be used (corrupt, incompatible): the caller named a broken model.
    return ApiError(422, "model_unusable", str(exc), field_name)


class Redactor:
    """Replaces the server's own filesystem paths (the registry root, as given and resolved) in error messages
    with ``<registry>``: a client learns what is wrong, not where the server keeps its files."""

    def __init__(self, paths: tuple[str, ...] = ()) -> None:
        # longest first: a resolved root may contain the configured one as a prefix
        self.paths = tuple(sorted({p for p in paths if p and p not in (".", "/")}, key=len, reverse=True))

    @classmethod
    def for_registry(cls, root: Any, configured: Any = None) -> Redactor:
        """The paths of a registry ``root`` (a Path: as is, absolute, resolved) and the one it was configured as."""
        return cls((str(root), str(root.absolute()), str(root.resolve()), str(configured or "")))

    def __call__(self, message: str) -> str:
        for path in self.paths:
            if path in message:
                message = message.replace(path, "<registry>")
        return message


def install_error_handlers(app: FastAPI, redact: Redactor | None = None) -> None:
    """Route every known exception type to the one error shape (unknown ones: see RequestGuard); ``redact``
    takes the server's paths out of every message."""
    clean = redact or Redactor()

    @app.exception_handler(ApiError)
    async def _api_error(_: Request, exc: ApiError) -> JSONResponse:
        return error_response(exc.status, exc.code, clean(exc.message), exc.field, exc.headers)

    @app.exception_handler(InputError)
    async def _input_error(_: Request, exc: InputError) -> JSONResponse:
        return error_response(exc.status, exc.code, clean(exc.message), exc.field)

    @app.exception_handler(SessionError)
    async def _session_error(_: Request, exc: SessionError) -> JSONResponse:
        return error_response(exc.status, exc.code, clean(exc.message), "session", exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _request_validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        err = validation_error(list(exc.errors()))
        return error_response(err.status, err.code, err.message, err.field)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        return error_response(exc.status_code, code, str(exc.detail), None, getattr(exc, "headers", None))
