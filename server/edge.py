"""Limits at the edge: what a connection may cost before a request reaches the app (``hide serve``'s HTTP protocol).

uvicorn's ``httptools`` protocol accepts a request head of any size (httptools concatenates a header's pieces as
they arrive: one 128 MiB header froze the server for 75 s), any number of headers, any time to send them, and any
number of connections that never send a byte. :class:`GuardedHttpToolsProtocol` is that protocol with
:class:`EdgeLimits`:

* ``max_header_bytes``: the request line and headers together; beyond, ``431`` and the connection is closed
  (counted as the bytes arrive, so the buffer never grows past the limit plus one read);
* ``max_headers``: header fields per request; beyond, ``431``;
* ``header_timeout_s``: a request's head must be complete this long after its first byte — or, for a
  connection's first request, after the connection opened; a partial head then gets ``408``, a connection that
  sent nothing is closed (slowloris);
* ``keep_alive_s``: an idle keep-alive connection is closed after this (uvicorn's ``timeout_keep_alive``);
* ``max_connections`` and ``max_connections_per_client``: open connections at most, in all and per client
  address (0: no per-client cap — set it so behind a reverse proxy, where every request comes from the
  proxy); a connection beyond gets ``503`` at once and is closed, so one client's idle sockets cannot take
  the others' place.

The app's :class:`EdgeLimits` (``app.state.edge_limits``, set by :func:`hide.server.app.create_app` from its
:class:`ServerConfig`) are found through uvicorn's loaded app, so each worker process of ``hide serve --workers
N`` applies its own config; without one the defaults apply. Use it with ``uvicorn.run(app,
http=GuardedHttpToolsProtocol)`` or ``http="hide.server.edge:GuardedHttpToolsProtocol"``.
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass
from typing import Any

import httptools
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

__all__ = ["EdgeLimits", "GuardedHttpToolsProtocol", "PROTOCOL"]
PROTOCOL = "hide.server.edge:GuardedHttpToolsProtocol"
"""The import string of the protocol, for ``uvicorn.run(..., http=PROTOCOL)`` (picklable for worker processes)."""


@dataclass(frozen=True)
class EdgeLimits:
    """See the module docstring; :meth:`hide.server.state.ServerConfig.edge_limits` builds them."""

    max_header_bytes: int = 32 * 1024
    max_headers: int = 100
    header_timeout_s: float = 10.0
    keep_alive_s: float = 5.0
    max_connections: int = 1000
    max_connections_per_client: int = 100

    def __post_init__(self) -> None:
        if (self.max_header_bytes < 256 or self.max_headers < 1 or self.header_timeout_s <= 0
                or self.keep_alive_s <= 0 or self.max_connections < 1 or self.max_connections_per_client < 0):
            raise ValueError(f"bad edge limits: {self}")


class _Refused(Exception):
    """Raised from a parser callback: stop parsing and answer ``status`` (the connection is then closed)."""

    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(message)
        self.status, self.code, self.message = status, code, message


_REASONS = {408: b"Request Timeout", 431: b"Request Header Fields Too Large", 503: b"Service Unavailable"}


def limits_of(config: Any) -> EdgeLimits:
    """The :class:`EdgeLimits` of the app uvicorn loaded (through its middleware wrappers), else the defaults;
    looked up once per uvicorn config."""
    cached = getattr(config, "_hide_edge_limits", None)
    if isinstance(cached, EdgeLimits):
        return cached
    app, found = getattr(config, "loaded_app", None), EdgeLimits()
    for _ in range(16):
        if app is None:
            break
        state = getattr(app, "state", None)
        limits = getattr(state, "edge_limits", None) if state is not None else None
        if isinstance(limits, EdgeLimits):
            found = limits
            break
        app = getattr(app, "app", None)
    config._hide_edge_limits = found
    return found


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with :class:`EdgeLimits` (see the module docstring)."""

    def __init__(self, config: Any, server_state: Any, app_state: dict[str, Any],
                 _loop: asyncio.AbstractEventLoop | None = None) -> None:
        super().__init__(config, server_state, app_state, _loop)
        self.limits = limits_of(config)
        self.timeout_keep_alive = self.limits.keep_alive_s
        self._in_head = False
        self._head_read = self._head_parsed = self._head_fields = 0
        self._head_timer: asyncio.TimerHandle | None = None
        self._closed_by_us = False

    # ------------------------------------------------------------------------------------------ connections
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        limits = self.limits
        if len(self.connections) > limits.max_connections:
            self._refuse(503, "too_many_connections", f"this server holds {limits.max_connections} connections "
                         "at most and all are open; retry shortly")
            return
        if limits.max_connections_per_client and self.client is not None:
            host = self.client[0]
            mine = sum(1 for c in self.connections if getattr(c, "client", None) and c.client[0] == host)
            if mine > limits.max_connections_per_client:
                self._refuse(503, "too_many_connections", f"{mine - 1} connections from your address are open (at "
                             f"most {limits.max_connections_per_client}); reuse them or close some")
                return
        self._arm_head_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_head_timer()
        super().connection_lost(exc)

    # ------------------------------------------------------------------------------------------ the head
    def data_received(self, data: bytes) -> None:
        if self._closed_by_us:
            return
        began_inside = not self._in_head
        self._unset_keepalive_if_required()
        try:
            self.parser.feed_data(data)
        except httptools.HttpParserUpgrade:  # as uvicorn's own protocol
            if self._should_upgrade():
                self.handle_websocket_upgrade()
            else:
                self._unsupported_upgrade_warning()
            return
        except httptools.HttpParserError as exc:
            refused = exc.__context__
            if isinstance(refused, _Refused):
                self._refuse(refused.status, refused.code, refused.message)
                return
            self.logger.warning("Invalid HTTP request received.")
            self.send_400_response("Invalid HTTP request received.")
            return
        if self._in_head and not began_inside:
            # The bytes of a head that began in an earlier read: a single huge header reaches no callback until it
            # ends. The read it began in is not counted, so a pipelined request is never charged for the one
            # before it; the parser's buffer stays within the limit plus one read.
            self._head_read += len(data)
            if self._head_read > self.limits.max_header_bytes:
                self._refuse(431, "headers_too_large", f"the request line and headers exceed this server's limit "
                             f"of {self.limits.max_header_bytes} bytes")

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._in_head, self._head_read, self._head_parsed, self._head_fields = True, 0, 0, 0
        if self._head_timer is None:
            self._arm_head_timer()

    def _count(self, n: int) -> None:
        self._head_parsed += n
        if self._head_parsed > self.limits.max_header_bytes:
            raise _Refused(431, "headers_too_large", f"the request line and headers exceed this server's limit of "
                           f"{self.limits.max_header_bytes} bytes")

    def on_url(self, url: bytes) -> None:
        self._count(len(url))
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        self._head_fields += 1
        if self._head_fields > self.limits.max_headers:
            raise _Refused(431, "too_many_headers", f"more than {self.limits.max_headers} header fields")
        self._count(len(name) + len(value) + 4)
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._in_head = False
        self._cancel_head_timer()
        super().on_headers_complete()

    # ------------------------------------------------------------------------------------------ timers
    def _arm_head_timer(self) -> None:
        self._cancel_head_timer()
        self._head_timer = self.loop.call_later(self.limits.header_timeout_s, self._head_timed_out)

    def _cancel_head_timer(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_timed_out(self) -> None:
        self._head_timer = None
        if self.transport is None or self.transport.is_closing():
            return
        if self._in_head:
            self._refuse(408, "header_timeout", f"the request headers did not arrive within "
                         f"{self.limits.header_timeout_s:g} s")
        elif self.cycle is None:  # a connection that never sent a request
            self._closed_by_us = True
            self.transport.close()

    # ------------------------------------------------------------------------------------------ refusing
    def _refuse(self, status: int, code: str, message: str) -> None:
        """Answer ``status`` in the API's error shape and close the connection (nothing more is read)."""
        self._closed_by_us = True
        self._cancel_head_timer()
        self._unset_keepalive_if_required()
        if self.transport is None or self.transport.is_closing():
            return
        body = json.dumps({"error": {"code": code, "message": message, "field": None}}).encode()
        head = [b"HTTP/1.1 %d %s\r\n" % (status, _REASONS.get(status, b"Error")),
                b"content-type: application/json\r\n", b"content-length: %d\r\n" % len(body),
                b"connection: close\r\n"]
        if status == 503:
            head.append(b"retry-after: 1\r\n")
        self.transport.write(b"".join([*head, b"\r\n", body]))
        self.transport.close()
        if self.cycle is not None and not self.cycle.response_complete:
            self.cycle.disconnected = True
            self.cycle.message_event.set()
