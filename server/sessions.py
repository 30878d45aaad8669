"""Bounded server-side state for ``/v1/act``: one :class:`Session` per running episode.

A composed agent is stateful: its planner keeps a subgoal for up to ``H`` primitive steps (or until it
is reached) while the controller acts toward it. A caller that wants those semantics over HTTP opens a
session (``POST /v1/sessions`` with the agent, the grid and the cell size), sends one ``/v1/act`` per
control step, and deletes it at the end (``DELETE /v1/sessions/{id}``).

Bounds, so that no client can grow the server without limit:

* **lifetime**: a session expires ``ttl_s`` seconds after its last use (sliding; every act renews it);
* **count**: at most ``max_sessions`` live at once. When a new session would exceed it, the least
  recently used session is evicted — but only if it has been idle for at least ``min_idle_s``
  seconds, so an actively driven episode is never dropped under load; otherwise the create fails with
  ``429 too_many_sessions`` (retry later or delete finished sessions).

A session that was evicted, expired or deleted answers ``410 Gone`` saying which of the three happened
(the server remembers the last ``4 × max_sessions`` ended ids for that); an id it never issued is a
``404``.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import json
import secrets
import threading
import time
import zlib
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


class SessionError(Exception):
    """A session problem with its HTTP status (404 unknown, 410 gone, 429 full)."""

    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(message)
        self.status, self.code, self.message = status, code, message


@dataclass
class Session:
    """One episode's state: the agent (with its current subgoal) and what it runs on."""

    id: str
    agent: Any
    """A ``HierarchicalAgent`` private to this session (layers are shared, episode state is not)."""
    info: dict[str, Any]
    created: float
    last_used: float
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)


class SessionStore:
    """A TTL + LRU bounded map of sessions (thread-safe)."""

    def __init__(self, *, ttl_s: float = 600.0, max_sessions: int = 64, min_idle_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if ttl_s <= 0 or max_sessions < 1 or min_idle_s < 0:
            raise ValueError(f"bad session limits: ttl_s={ttl_s}, max_sessions={max_sessions}, "
                             f"min_idle_s={min_idle_s}")
        self.ttl_s, self.max_sessions, self.min_idle_s = float(ttl_s), int(max_sessions), float(min_idle_s)
        self._clock = clock
        self._live: OrderedDict[str, Session] = OrderedDict()  # least recently used first
        self._ended: OrderedDict[str, str] = OrderedDict()  # id -> why it ended
        self._lock = threading.Lock()

    def __len__(self) -> int:
        with self._lock:
            self._purge(self._clock())
            return len(self._live)

    def _end(self, sid: str, why: str) -> None:
        self._live.pop(sid, None)
        self._ended[sid] = why
        while len(self._ended) > 4 * self.max_sessions:
            self._ended.popitem(last=False)

    def _purge(self, now: float) -> None:
        # LRU order is also expiry order (expiry is last_used + ttl), so stop at the first live one.
        while self._live:
            sid, sess = next(iter(self._live.items()))
            if now - sess.last_used < self.ttl_s:
                break
            self._end(sid, "expired")

    def create(self, agent: Any, info: dict[str, Any]) -> Session:
        """Register a new session; may evict the LRU idle session; :class:`SessionError` 429 if all are busy."""
        with self._lock:
            now = self._clock()
            self._purge(now)
            if len(self._live) >= self.max_sessions:
                sid, oldest = next(iter(self._live.items()))
                idle = now - oldest.last_used
                if idle < self.min_idle_s:
                    raise SessionError(429, "too_many_sessions",
                                       f"{len(self._live)} sessions are open (the limit is {self.max_sessions}) "
                                       f"and all were used in the last {self.min_idle_s:g} s; delete finished "
                                       "sessions (DELETE /v1/sessions/{id}) or retry later")
                self._end(sid, "evicted")
            sess = Session(secrets.token_urlsafe(16), agent, info, now, now)
            self._live[sess.id] = sess
            return sess

    def get(self, sid: str) -> Session:
        """The live session ``sid`` (marked as used now); 404 if never issued, 410 if it ended."""
        with self._lock:
            now = self._clock()
            self._purge(now)
            sess = self._live.get(sid)
            if sess is None:
                why = self._ended.get(sid)
                if why is None:
                    raise SessionError(404, "unknown_session",
                                       f"no session {sid!r}; create one with POST /v1/sessions")
                reason = {"expired": f"it expired after {self.ttl_s:g} s without use",
                          "evicted": f"it was evicted to make room (at most {self.max_sessions} sessions; "
                                     "the least recently used idle one goes first)",
                          "deleted": "it was deleted"}[why]
                raise SessionError(410, f"session_{why}", f"session {sid!r} is gone: {reason}; "
                                   "create a new one with POST /v1/sessions")
            sess.last_used = now
            self._live.move_to_end(sid)
            return sess

    def delete(self, sid: str) -> None:
        """End a session; same errors as :meth:`get` for ids that are not live."""
        self.get(sid)
        with self._lock:
            self._end(sid, "deleted")

    def expires_in(self, sess: Session) -> float:
        """Seconds until ``sess`` expires if it is not used again."""
        return max(0.0, self.ttl_s - (self._clock() - sess.last_used))


class SignedSessions:
    """Sessions carried by the client (``hide serve --workers N``): the session id is a signed token.

    With several worker processes a request may land on any of them, so no worker can hold the
    episode. The token holds what the episode needs — the agent's exact version, the grid, the cell
    size, :meth:`HierarchicalAgent.episode_state` and an expiry — compressed, with an HMAC-SHA256 under a
    secret that every worker shares. Every ``/v1/act`` answers with the **next** token (the state moves
    on each step; send the latest one). A token is checked before anything else: a bad signature is
    404 ``unknown_session``, an old one 410 ``session_expired``. Tokens cannot be revoked:
    ``DELETE /v1/sessions/{id}`` is accepted and the token simply expires ``ttl_s`` after its last use.
    """

    PREFIX = "s1."

    def __init__(self, secret: bytes, *, ttl_s: float = 600.0, clock: Callable[[], float] = time.time) -> None:
        if len(secret) < 16 or ttl_s <= 0:
            raise ValueError("the session secret needs at least 16 bytes and ttl_s must be > 0")
        self._secret, self.ttl_s, self._clock = secret, float(ttl_s), clock

    def _sign(self, body: bytes) -> bytes:
        return hmac.new(self._secret, body, hashlib.sha256).digest()

    def issue(self, payload: dict[str, Any]) -> str:
        """A token for ``payload`` (JSON values), valid ``ttl_s`` from now."""
        data = dict(payload, exp=self._clock() + self.ttl_s)
        body = base64.urlsafe_b64encode(zlib.compress(json.dumps(data, separators=(",", ":")).encode(), 6))
        sig = base64.urlsafe_b64encode(self._sign(body))
        return self.PREFIX + body.decode() + "." + sig.decode()

    def read(self, token: str) -> dict[str, Any]:
        """The payload of a token this server issued; :class:`SessionError` 404 (not ours) or 410 (expired)."""
        unknown = SessionError(404, "unknown_session", "not a session this server issued (bad or truncated "
                               "token); create one with POST /v1/sessions")
        if not token.startswith(self.PREFIX) or token.count(".") != 2:
            raise unknown
        body, _, sig = token[len(self.PREFIX):].partition(".")
        try:
            given = base64.urlsafe_b64decode(sig.encode("ascii"))
        except (binascii.Error, ValueError, UnicodeEncodeError):
            raise unknown from None
        if not hmac.compare_digest(given, self._sign(body.encode("ascii", "replace"))):
            raise unknown
        # signed by us, so well-formed; the size is bounded by the request body limit
        data = json.loads(zlib.decompress(base64.urlsafe_b64decode(body.encode("ascii"))))
        if self._clock() > float(data["exp"]):
            raise SessionError(410, "session_expired", f"the session expired {self.ttl_s:g} s after its last use; "
                               "create a new one with POST /v1/sessions")
        return data

    def expires_in(self, payload: dict[str, Any]) -> float:
        return max(0.0, float(payload["exp"]) - self._clock())
