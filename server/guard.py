"""The outermost layer of the app (pure ASGI): content type, body size and read time, and the 500 of last resort.

Before any parsing, :class:`RequestGuard`

* answers ``415`` to a request with a body that is not ``application/json`` (or ``*/*+json``);
* answers ``413`` to a ``Content-Length`` above the limit at once, and to a streamed (chunked) body as
  soon as it passes the limit;
* answers ``408`` when the body has not fully arrived within ``read_timeout_s`` (slow senders cannot
  hold a socket and a buffer open for ever);
* answers ``503 overloaded`` before reading the body when ``overloaded(content_length)`` says the pool
  the request would go to is full (load shedding: a refused request costs no parsing);
* reads and replays the (bounded) body, except for upload paths: those check the publish token first
  and then stream their body themselves with :func:`read_body` (``hide.server.routes.registry``), so an
  unauthenticated caller costs nothing;
* turns an exception that escapes the app (a bug) into a ``500`` in the error shape **without**
  letting it reach uvicorn, so the keep-alive connection stays usable.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

from hide.server.errors import error_body

log = logging.getLogger("hide.server")

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

BODY_METHODS = frozenset({"POST", "PUT", "PATCH"})


class BodyError(Exception):
    """A request body that cannot be accepted (status, code, message) — or ``status=0``: the client left."""

    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(message)
        self.status, self.code, self.message = status, code, message


def _header(scope: Scope, name: bytes) -> bytes | None:
    for key, value in scope.get("headers", []):
        if key == name:
            return bytes(value)
    return None


def is_json_content_type(value: bytes | None) -> bool:
    """``application/json`` or a ``+json`` type, parameters (``; charset=utf-8``) allowed."""
    if value is None:
        return False
    media = value.split(b";", 1)[0].strip().lower()
    return media == b"application/json" or (media.startswith(b"application/") and media.endswith(b"+json"))


def declared_length(scope: Scope, limit: int) -> int | None:
    """``Content-Length`` as an int (None if absent); :class:`BodyError` if malformed or above ``limit``."""
    raw = _header(scope, b"content-length")
    if raw is None:
        return None
    if not raw.strip().isdigit() or not raw.strip().isascii():
        raise BodyError(400, "bad_request", f"invalid Content-Length {raw!r}")
    n = int(raw)
    if n > limit:
        raise BodyError(413, "body_too_large", f"request body of {n} bytes exceeds this endpoint's limit of "
                        f"{limit} bytes")
    return n


async def read_body(scope: Scope, receive: Receive, limit: int, timeout_s: float) -> bytes:
    """The whole request body, at most ``limit`` bytes, within ``timeout_s`` seconds (else :class:`BodyError`)."""
    declared_length(scope, limit)
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    chunks: list[bytes] = []
    size, more = 0, True
    while more:
        remaining = deadline - loop.time()
        try:
            if remaining <= 0:
                raise TimeoutError
            message = await asyncio.wait_for(receive(), remaining)
        except TimeoutError:
            raise BodyError(408, "body_timeout", f"the request body did not arrive within {timeout_s:g} s "
                            f"({size} bytes received)") from None
        if message["type"] == "http.disconnect":
            raise BodyError(0, "disconnected", "the client closed the connection")
        body = message.get("body", b"")
        size += len(body)
        if size > limit:
            raise BodyError(413, "body_too_large", f"request body of {size} bytes (or more) exceeds this "
                            f"endpoint's limit of {limit} bytes")
        chunks.append(body)
        more = message.get("more_body", False)
    return b"".join(chunks)


async def send_error(send: Send, status: int, code: str, message: str, *, close: bool = True) -> None:
    """Answer with the error shape from pure ASGI (``Connection: close`` when the body was not consumed)."""
    body = error_body(code, message)
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if close:
        headers.append((b"connection", b"close"))
    if status == 503:
        headers.append((b"retry-after", b"1"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class RequestGuard:
    """See the module docstring. ``stream_paths``: path prefixes whose POST bodies the endpoint reads itself."""

    def __init__(self, app: ASGIApp, *, body_limit: int, read_timeout_s: float,
                 stream_paths: tuple[str, ...] = (), overloaded: Callable[[int | None], bool] | None = None) -> None:
        self.app, self.body_limit, self.read_timeout_s = app, body_limit, read_timeout_s
        self.stream_paths, self.overloaded = stream_paths, overloaded

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracked_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self._guarded(scope, receive, tracked_send)
        except BodyError as exc:
            if exc.status and not started:
                await send_error(send, exc.status, exc.code, exc.message)
        except Exception as exc:  # a bug: answer in the error shape, keep the connection usable
            log.exception("unhandled error on %s %s", scope.get("method"), scope.get("path"))
            if started:
                raise
            await send_error(send, 500, "internal", f"internal error ({type(exc).__name__}); see the server log",
                             close=False)

    async def _guarded(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope.get("method") not in BODY_METHODS:
            await self.app(scope, receive, send)
            return
        if not is_json_content_type(_header(scope, b"content-type")):
            got = _header(scope, b"content-type")
            raise BodyError(415, "unsupported_media_type", "send the request body as JSON with 'Content-Type: "
                            f"application/json' (got {got.decode('latin-1') if got else 'no content type'})")
        if scope.get("path", "").startswith(self.stream_paths):
            await self.app(scope, receive, send)
            return
        if self.overloaded is not None and self.overloaded(declared_length(scope, self.body_limit)):
            raise BodyError(503, "overloaded", "the server is busy (every worker and queue slot for this kind of "
                            "request is taken); retry shortly")
        payload = await read_body(scope, receive, self.body_limit, self.read_timeout_s)
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": payload, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)
