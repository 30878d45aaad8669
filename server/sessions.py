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

import secrets
import threading
import time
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
    steps: int = 0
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
