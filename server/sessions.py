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

Three stores, one per deployment: :class:`SessionStore` (one process, in memory, the default),
:class:`SignedSessions` (several workers without a shared store: the client carries the episode in a
signed token, which cannot be revoked) and :class:`RedisSessions` (several workers or hosts sharing a
Redis: revocable, expiring, the id stays the same for the whole episode).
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
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError


class SessionError(Exception):
    """A session problem with its HTTP status (404 unknown, 409 raced, 410 gone, 429 full, 503 store down)."""

    def __init__(self, status: int, code: str, message: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status, self.code, self.message, self.headers = status, code, message, headers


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
    owner: str | None = None
    """The client address that created it (per-client quota), or ``None``."""


class SessionStore:
    """A TTL + LRU bounded map of sessions (thread-safe)."""

    def __init__(self, *, ttl_s: float = 600.0, max_sessions: int = 64, min_idle_s: float = 5.0,
                 max_per_client: int = 0, clock: Callable[[], float] = time.monotonic) -> None:
        if ttl_s <= 0 or max_sessions < 1 or min_idle_s < 0 or max_per_client < 0:
            raise ValueError(f"bad session limits: ttl_s={ttl_s}, max_sessions={max_sessions}, "
                             f"min_idle_s={min_idle_s}, max_per_client={max_per_client}")
        self.ttl_s, self.max_sessions, self.min_idle_s = float(ttl_s), int(max_sessions), float(min_idle_s)
        self.max_per_client = int(max_per_client)
        """Live sessions one client address may hold (0: no per-client quota)."""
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

    def create(self, agent: Any, info: dict[str, Any], owner: str | None = None) -> Session:
        """Register a new session for client ``owner``; may evict an idle session; :class:`SessionError` 429 if the
        client's quota or the table is full of busy sessions.

        A client at its quota (``max_per_client``) makes room only among its **own** sessions (its least recently
        used one, if idle at least ``min_idle_s``): one client cannot fill the table and then evict everyone else.
        A full table evicts the least recently used idle session of any client; a session used in the last
        ``min_idle_s`` is never evicted."""
        with self._lock:
            now = self._clock()
            self._purge(now)
            if owner is not None and self.max_per_client:
                mine = [(sid, s) for sid, s in self._live.items() if s.owner == owner]  # least recently used first
                if len(mine) >= self.max_per_client:
                    sid, oldest = mine[0]
                    if now - oldest.last_used < self.min_idle_s:
                        raise SessionError(429, "too_many_sessions_for_client",
                                           f"your address holds {len(mine)} open sessions (the limit per client is "
                                           f"{self.max_per_client}), all used in the last {self.min_idle_s:g} s; "
                                           "delete finished sessions (DELETE /v1/sessions/{id}) or retry later",
                                           {"Retry-After": str(max(1, round(self.min_idle_s)))})
                    self._end(sid, "evicted")
            if len(self._live) >= self.max_sessions:
                sid, oldest = next(iter(self._live.items()))
                idle = now - oldest.last_used
                if idle < self.min_idle_s:
                    raise SessionError(429, "too_many_sessions",
                                       f"{len(self._live)} sessions are open (the limit is {self.max_sessions}) "
                                       f"and all were used in the last {self.min_idle_s:g} s; delete finished "
                                       "sessions (DELETE /v1/sessions/{id}) or retry later",
                                       {"Retry-After": str(max(1, round(self.min_idle_s)))})
                self._end(sid, "evicted")
            sess = Session(secrets.token_urlsafe(16), agent, info, now, now, owner=owner)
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


# --------------------------------------------------------------------------------------------------
# a shared store (Redis)
# --------------------------------------------------------------------------------------------------
SESSION_FORMAT = "hide-session/1"
"""Version tag of a stored session value (JSON); a value with another tag is refused (410 ``session_stale``)."""


class EpisodeRecord(BaseModel):
    """:meth:`HierarchicalAgent.episode_state` as stored."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    subgoal: Annotated[list[float], Field(min_length=2, max_length=2)] | None
    since_plan: Annotated[int, Field(ge=0)]
    steps: Annotated[int, Field(ge=0)]


class SessionRecord(BaseModel):
    """One session's value in the shared store: JSON bytes with a version tag, validated on every read
    (never a pickle: a store that others can write to must not be able to run code in the server)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    format: Literal["hide-session/1"]
    agent: Annotated[str, Field(min_length=1, max_length=200)]
    """The agent's exact reference (``agent/name@version``)."""
    sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}\z")]
    grid: Annotated[list[Annotated[str, Field(min_length=1, max_length=1024)]], Field(min_length=1, max_length=1024)]
    cell_size: Annotated[float, Field(gt=0.0)]
    episode: EpisodeRecord

    @classmethod
    def new(cls, agent: str, sha256: str, grid: list[str], cell_size: float, episode: dict[str, Any]) -> SessionRecord:
        """A record in this version's format."""
        return cls(format=SESSION_FORMAT, agent=agent, sha256=sha256, grid=grid, cell_size=cell_size,
                   episode=EpisodeRecord(**episode))

    def to_bytes(self) -> bytes:
        return self.model_dump_json().encode()

    @classmethod
    def from_bytes(cls, data: bytes, sid: str) -> SessionRecord:
        """Parse and validate a stored value; 410 ``session_stale`` for one this version cannot read."""
        try:
            return cls.model_validate_json(data)
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first.get("loc", ())) or "value"
            raise SessionError(410, "session_stale", f"session {sid!r} is stored in a form this server cannot read "
                               f"({where}: {first.get('msg')}; this server reads {SESSION_FORMAT}); create a new "
                               "one with POST /v1/sessions") from None


@dataclass(frozen=True)
class StoredSession:
    """A session read from the shared store: its record and the write sequence number it was read at."""

    id: str
    record: SessionRecord
    seq: int


# KEYS: session hash, marker, index, the client's index. ARGV: id, value, ttl ms, marker ttl ms, now ms, max sessions,
# max per client (0: none), owner. 1 created; 0 full (max sessions live); -1 the client holds its quota
_CREATE = """
redis.call('ZREMRANGEBYSCORE', KEYS[3], '-inf', ARGV[5])
local per_client = tonumber(ARGV[7])
if per_client > 0 then
  redis.call('ZREMRANGEBYSCORE', KEYS[4], '-inf', ARGV[5])
  if redis.call('ZCARD', KEYS[4]) >= per_client then return -1 end
end
if redis.call('ZCARD', KEYS[3]) >= tonumber(ARGV[6]) then return 0 end
redis.call('HSET', KEYS[1], 'value', ARGV[2], 'seq', '0', 'owner', ARGV[8])
redis.call('PEXPIRE', KEYS[1], ARGV[3])
redis.call('SET', KEYS[2], 'live', 'PX', ARGV[4])
redis.call('ZADD', KEYS[3], tonumber(ARGV[5]) + tonumber(ARGV[3]), ARGV[1])
if per_client > 0 then
  redis.call('ZADD', KEYS[4], tonumber(ARGV[5]) + tonumber(ARGV[3]), ARGV[1])
  redis.call('PEXPIRE', KEYS[4], ARGV[3])
end
return 1
"""
# KEYS: session hash, marker, index. ARGV: expected seq, new value, ttl ms, marker ttl ms, now ms, id, client index
# prefix. 1 written; 0 the session is gone (deleted or expired meanwhile: never resurrect it); -1 another write came
# first. The client's index ({prefix}c:{owner}) is named from the stored owner (one Redis, not a cluster).
_UPDATE = """
local seq = redis.call('HGET', KEYS[1], 'seq')
if not seq then return 0 end
if seq ~= ARGV[1] then return -1 end
redis.call('HSET', KEYS[1], 'value', ARGV[2], 'seq', tostring(tonumber(seq) + 1))
redis.call('PEXPIRE', KEYS[1], ARGV[3])
redis.call('SET', KEYS[2], 'live', 'PX', ARGV[4])
redis.call('ZADD', KEYS[3], tonumber(ARGV[5]) + tonumber(ARGV[3]), ARGV[6])
local owner = redis.call('HGET', KEYS[1], 'owner')
if owner and owner ~= '' then
  local client = ARGV[7] .. owner
  if redis.call('ZSCORE', client, ARGV[6]) then
    redis.call('ZADD', client, tonumber(ARGV[5]) + tonumber(ARGV[3]), ARGV[6])
    redis.call('PEXPIRE', client, ARGV[3])
  end
end
return 1
"""
# KEYS: session hash, marker, index. ARGV: marker ttl ms, id, client index prefix. 1 deleted; else the marker's
# value (or false)
_DELETE = """
local owner = redis.call('HGET', KEYS[1], 'owner')
if redis.call('DEL', KEYS[1]) == 1 then
  redis.call('SET', KEYS[2], 'deleted', 'PX', ARGV[1])
  redis.call('ZREM', KEYS[3], ARGV[2])
  if owner and owner ~= '' then redis.call('ZREM', ARGV[3] .. owner, ARGV[2]) end
  return 1
end
return redis.call('GET', KEYS[2])
"""


class RedisSessions:
    """Sessions in a Redis (``hide serve --sessions redis://HOST:PORT/DB``), shared by every worker and host.

    A session is a hash ``{prefix}s:{id}`` with the :class:`SessionRecord` (``value``) and a write counter
    (``seq``), expiring ``ttl_s`` after its last act (sliding, by Redis itself). At most ``max_sessions`` are
    live at once across all workers (a sorted set ``{prefix}live`` of ids by expiry; a create beyond is a 429
    ``too_many_sessions``, no eviction), so the store's memory is bounded (a record holds its grid: ≤ 16 KiB at
    128×128). Beside the hash a marker ``{prefix}m:{id}`` (``live`` or ``deleted``) lives ``4 × ttl_s``, so
    that an id that ended answers 410 — ``session_deleted`` or ``session_expired`` — and one never issued 404.
    ``DELETE`` revokes at once: any worker's next act is a 410. An act writes its new episode state only if
    nobody wrote since it read (a Lua compare-and-set on ``seq``): a concurrent act on the same session is a
    409 ``session_busy`` and a delete that came meanwhile is never undone.

    The client is asynchronous (``redis.asyncio``), used on the event loop, with ``timeout_s`` for
    connecting and for every reply and a single immediate retry (a pooled connection that a Redis restart
    broke): an unreachable Redis is a 503 ``session_store_unavailable`` within about ``2 × timeout_s``,
    never a hang and never a 500. Needs the ``redis`` extra (``pip install 'hide[redis]'``).
    """

    def __init__(self, url: str, *, ttl_s: float = 600.0, max_sessions: int = 64, timeout_s: float = 1.0,
                 prefix: str = "hide:", max_per_client: int = 0, clock: Callable[[], float] = time.time) -> None:
        try:
            import redis.asyncio as aredis
            from redis.asyncio.retry import Retry
            from redis.backoff import NoBackoff
        except ImportError as exc:
            raise ValueError("a Redis session store needs the redis client: pip install 'hide[redis]'") from exc
        if ttl_s <= 0 or timeout_s <= 0 or max_sessions < 1 or max_per_client < 0:
            raise ValueError("ttl_s and timeout_s must be > 0, max_sessions >= 1 and max_per_client >= 0")
        self.max_per_client = int(max_per_client)
        if not url.startswith(("redis://", "rediss://", "unix://")):
            raise ValueError(f"not a Redis URL: {url!r} (redis://HOST:PORT/DB)")
        self.url, self.ttl_s, self.prefix, self.max_sessions = url, float(ttl_s), prefix, int(max_sessions)
        self._clock = clock
        self._client = aredis.Redis.from_url(url, socket_timeout=timeout_s, socket_connect_timeout=timeout_s,
                                             retry=Retry(NoBackoff(), 1), health_check_interval=0)
        self._create = self._client.register_script(_CREATE)
        self._update = self._client.register_script(_UPDATE)
        self._delete = self._client.register_script(_DELETE)
        self._ttl_ms, self._marker_ms = int(self.ttl_s * 1000), int(4 * self.ttl_s * 1000)

    def __repr__(self) -> str:
        return f"RedisSessions({self.url!r}, ttl_s={self.ttl_s:g})"

    def _keys(self, sid: str) -> list[str]:
        return [f"{self.prefix}s:{sid}", f"{self.prefix}m:{sid}", f"{self.prefix}live"]

    def _now_ms(self) -> int:
        return int(self._clock() * 1000)

    async def _call(self, coro: Any) -> Any:
        from redis.exceptions import RedisError

        try:
            return await coro
        except RedisError as exc:
            raise SessionError(503, "session_store_unavailable", f"the session store does not answer "
                               f"({type(exc).__name__}: {exc}); retry shortly", {"Retry-After": "1"}) from None

    async def create(self, record: SessionRecord, owner: str | None = None) -> str:
        """Store a new session for client ``owner``; its id. 429 when the store holds ``max_sessions`` or the client
        ``max_per_client`` live sessions (no eviction: a session ends by delete or expiry)."""
        sid = secrets.token_urlsafe(16)
        per_client = self.max_per_client if owner else 0
        done = await self._call(self._create(keys=[*self._keys(sid), f"{self.prefix}c:{owner or ''}"],
                                             args=[sid, record.to_bytes(), self._ttl_ms, self._marker_ms,
                                                   self._now_ms(), self.max_sessions, per_client, owner or ""]))
        if done == -1:
            raise SessionError(429, "too_many_sessions_for_client",
                               f"your address holds {self.max_per_client} open sessions (the limit per client); "
                               "delete finished sessions (DELETE /v1/sessions/{id}) or retry when some expire",
                               {"Retry-After": "5"})
        if done != 1:
            raise SessionError(429, "too_many_sessions", f"{self.max_sessions} sessions are open (the limit); "
                               "delete finished sessions (DELETE /v1/sessions/{id}) or retry when some expire")
        return sid

    def _gone(self, sid: str, marker: bytes | None) -> SessionError:
        if marker is None:
            return SessionError(404, "unknown_session", f"no session {sid!r}; create one with POST /v1/sessions")
        if marker == b"deleted":
            return SessionError(410, "session_deleted", f"session {sid!r} is gone: it was deleted; create a new "
                                "one with POST /v1/sessions")
        return SessionError(410, "session_expired", f"session {sid!r} is gone: it expired after {self.ttl_s:g} s "
                            "without use; create a new one with POST /v1/sessions")

    async def read(self, sid: str) -> StoredSession:
        """The live session ``sid``; 404 never issued, 410 ended or unreadable, 503 store down."""
        key, marker, _ = self._keys(sid)
        pipe = self._client.pipeline(transaction=False)
        pipe.hmget(key, ["value", "seq"])
        pipe.get(marker)
        (value, seq), mark = await self._call(pipe.execute())
        if value is None or seq is None:
            raise self._gone(sid, mark)
        return StoredSession(sid, SessionRecord.from_bytes(value, sid), int(seq))

    async def update(self, stored: StoredSession, record: SessionRecord) -> None:
        """Write the episode's next state (compare-and-set on the sequence number read with it)."""
        done = await self._call(self._update(keys=self._keys(stored.id),
                                             args=[str(stored.seq), record.to_bytes(), self._ttl_ms, self._marker_ms,
                                                   self._now_ms(), stored.id, f"{self.prefix}c:"]))
        if done == 0:
            raise self._gone(stored.id, (await self._call(self._client.get(self._keys(stored.id)[1]))))
        if done == -1:
            raise SessionError(409, "session_busy", f"another /v1/act on session {stored.id!r} ran at the same time "
                               "and was recorded first; this step was not recorded (send one act at a time per "
                               "session)")

    async def delete(self, sid: str) -> None:
        """Revoke ``sid`` at once (every worker's next act on it is a 410); 404/410 for ids that are not live."""
        done = await self._call(self._delete(keys=self._keys(sid), args=[self._marker_ms, sid, f"{self.prefix}c:"]))
        if done != 1:
            raise self._gone(sid, done)

    async def ping(self) -> bool:
        """Whether the store answers."""
        try:
            return bool(await self._call(self._client.ping()))
        except SessionError:
            return False

    async def aclose(self) -> None:
        await self._client.aclose()
