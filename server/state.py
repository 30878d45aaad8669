"""What one server holds (limits, registry, caches, sessions, the worker pool) and the FastAPI
dependencies through which the routers get at it."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

from fastapi import Depends, Request
from pydantic import BaseModel

from hide.registry import Registry
from hide.server.edge import EdgeLimits
from hide.server.models import CompatCache, GridCache, ModelCache, OccupancyCache, ValueCache
from hide.server.pool import Deadline, Gate, WorkPool
from hide.server.sessions import RedisSessions, SessionStore, SignedSessions

if TYPE_CHECKING:
    from hide.server.procpool import ProcessPool


@dataclass
class ServerConfig:
    """Limits and settings of one server (``hide serve`` options map onto these)."""

    registry: str | Path | None = None
    """Registry root (default: ``$HIDE_REGISTRY`` or the bundled ``models/``)."""
    token: str | None = None
    """Bearer token that allows publishing; ``None`` disables ``POST /v1/models/...`` (403)."""
    default_planner: str = "ball"
    max_grid_side: int = 128
    """Largest accepted grid side in cells."""
    max_voxels: int = 32_768
    """Largest accepted 3-D grid in voxels (32³; ``hide.agents.voxels.MAX_VOXELS`` is the planners' own cap)."""
    max_plan_work: int = 1 << 22
    """``/v1/plan_path``: ``max_steps`` × planner pixels at most (422 above; 16 steps on a 128×128 grid at 4 px
    per cell, 256 on 32×32)."""
    max_body_bytes: int = 1 << 20
    """Request body limit for every endpoint except publishing (413 above it)."""
    max_upload_bytes: int = 64 << 20
    """Request body limit for ``POST /v1/models/{kind}/{name}`` (base64 inflates the weights by 4/3)."""
    read_timeout_s: float = 10.0
    """A request body must arrive within this (408 otherwise)."""
    upload_timeout_s: float = 60.0
    """An upload body must arrive within this (408 otherwise)."""
    max_concurrent_uploads: int = 2
    """Uploads being read or verified at once (each may hold ``max_upload_bytes``); 4× as many may wait,
    503 beyond."""
    threads: int = 2
    """Threads for CPU work (planning, acting, publishing) in this process (``hide serve --threads``)."""
    queue_depth: int = 32
    """Jobs that may wait for a thread; beyond ``threads + queue_depth`` a request gets 503 at once."""
    heavy_threads: int = 1
    """Threads for heavy requests (see ``light_cells``): big grids run there, so they cannot delay small ones."""
    heavy_queue: int = 8
    """Heavy jobs that may wait for a heavy thread (503 beyond)."""
    heavy_processes: int = 0
    """Heavy planning (``/v1/subgoal``, ``/v1/plan_path``, ``/v1/subgoal/map`` above ``light_cells``) in this many
    worker processes instead of the heavy threads (:mod:`hide.server.procpool`): no GIL shared with the event
    loop, and a job past its budget is killed. 0: heavy threads. Acting and publishing stay in threads."""
    heavy_nice: int = 10
    """Scheduling priority (Linux ``nice``) of the heavy threads: the event loop and light requests go first."""
    light_cells: int = 4096
    """A request whose grid cells × planner calls is at most this runs in the light pool (``threads``), else in
    the heavy one (64×64 cells for one subgoal, 16×16 cells for 16 plan_path steps)."""
    inline_cells: int = 64
    """A 2-D ``/v1/subgoal`` on at most this many cells, for a planner already in memory, is answered on the
    event loop instead of in the light pool, while both pools are idle (:meth:`ServerState.may_run_inline`): its
    work is bounded (one plan on an 8×8 maze at most, about 1-6 ms) and the two thread hand-offs it saves cost
    about as much again. 0: every request goes to a pool."""
    request_budget_s: float = 10.0
    """Time budget of one request's CPU work (503 ``time_budget_exceeded`` beyond)."""
    planner_cache: int = 8
    agent_cache: int = 8
    grid_cache_bytes: int = 32 << 20
    """Parsed grids (their rows) kept, in bytes."""
    occupancy_cache_bytes: int = 64 << 20
    """Occupancy images (float32, one per grid and pixels-per-cell) kept, in bytes."""
    value_cache_bytes: int = 256 << 20
    """Value maps (float32, one per planner × grid × goal pixel) kept, in bytes."""
    ref_ttl_s: float = 2.0
    session_ttl_s: float = 600.0
    max_sessions: int = 64
    session_min_idle_s: float = 5.0
    max_sessions_per_client: int = 8
    """Live sessions one client address may hold (in memory and in Redis; 429 beyond, after evicting only that
    client's own idle sessions); 0: no per-client quota (behind a reverse proxy every client has its address)."""
    session_secret: str | None = None
    """Hex secret (>= 16 bytes) for signed session tokens: set, sessions live in the client's token instead of
    this process (``hide serve --workers N`` sets it, shared by every worker); unset, in memory."""
    session_store: str | None = None
    """A Redis URL (``redis://HOST:PORT/DB``, ``hide serve --sessions``): sessions live there, shared by every worker
    and host, revocable; takes precedence over ``session_secret``."""
    session_store_timeout_s: float = 1.0
    """Connect and reply timeout towards the session store (an outage is a 503 after about twice this)."""
    torch_threads: int | None = 1
    """Intra-op threads for torch in the server process (1: requests, not ops, are the parallelism)."""
    max_header_bytes: int = 32 * 1024
    """The request line and headers of one request at most (431 beyond; :mod:`hide.server.edge`)."""
    max_headers: int = 100
    """Header fields of one request at most (431 beyond)."""
    header_timeout_s: float = 10.0
    """A request's head must arrive within this (from its first byte, or from the connection's opening for the
    first request): a partial head then gets 408, a silent connection is closed."""
    keep_alive_s: float = 5.0
    """An idle keep-alive connection is closed after this."""
    max_connections: int = 1000
    """Open connections at most (a connection beyond gets 503 and is closed)."""
    max_connections_per_client: int = 100
    """Open connections from one client address at most (503 beyond); 0: no per-client cap (behind a reverse
    proxy every connection comes from the proxy)."""

    def edge_limits(self) -> EdgeLimits:
        """The connection limits :class:`hide.server.edge.GuardedHttpToolsProtocol` applies."""
        return EdgeLimits(self.max_header_bytes, self.max_headers, self.header_timeout_s, self.keep_alive_s,
                          self.max_connections, self.max_connections_per_client)

    def to_json(self) -> str:
        """This config as JSON, for the processes that rebuild it (``hide serve --workers``, heavy workers)."""
        return json.dumps({k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(self).items()})

    @classmethod
    def from_json(cls, text: str) -> ServerConfig:
        return cls(**json.loads(text))


@dataclass
class ServerState:
    """Everything the routers share; one per app (``app.state.hide``)."""

    config: ServerConfig
    registry: Registry
    models: ModelCache
    grids: GridCache
    occupancy: OccupancyCache
    values: ValueCache
    sessions: SessionStore
    signed: SignedSessions | None
    """Set when sessions are signed tokens (``session_secret``); then ``sessions`` stays empty."""
    shared: RedisSessions | None
    """Set when sessions live in a shared store (``session_store``); then ``sessions`` stays empty and
    ``signed`` is ``None``."""
    pool: WorkPool
    """Light requests (small grids); see :meth:`pool_for`."""
    heavy: WorkPool
    """Heavy requests and publishing."""
    uploads: Gate
    """Uploads being read or verified (``max_concurrent_uploads``) or waiting for that."""
    procs: ProcessPool | None = None
    """Heavy planning in worker processes (``heavy_processes``), or ``None``: in the ``heavy`` threads."""
    compat: CompatCache = dataclasses.field(default_factory=CompatCache)
    """``GET /v1/compat``'s answer, computed once per registry listing."""

    async def run_planning(self, route: str, req: BaseModel, fn: Callable[[Deadline], bytes], cells: int,
                           calls: int = 1) -> bytes:
        """A planning job (``fn``, the route function bound to this state and ``req``) in its pool; a heavy one
        in the worker processes when there are some (they run the same function on ``req``'s JSON)."""
        pool = self.pool_for(cells, calls)
        if pool is self.heavy and self.procs is not None:
            return await self.procs.run(route, req.model_dump_json().encode())
        return await pool.run(fn)

    @property
    def session_mode(self) -> str:
        """Where ``/v1/act`` sessions live, in words (``/readyz``)."""
        if self.shared is not None:
            return "redis"
        return "signed tokens" if self.signed is not None else "in memory"

    def may_run_inline(self, cells: int) -> bool:
        """Whether a small request (``cells`` ≤ ``inline_cells``) may run on the event loop now: only while
        both pools are idle. A worker thread holding the GIL would stretch the inline work, and ``/healthz``
        and every other request on the loop would wait for it."""
        return cells <= self.config.inline_cells and self.pool.admitted == 0 and self.heavy.admitted == 0

    def pool_for(self, cells: int, calls: int = 1) -> WorkPool:
        """The pool for a request on a grid of ``cells`` cells making ``calls`` planner calls."""
        return self.pool if cells * calls <= self.config.light_cells else self.heavy

    def overloaded(self, content_length: int | None) -> bool:
        """Whether the pool a request of this body size would most likely use is full (then it is refused
        before its body is read). Grids dominate the bodies: above ``light_cells`` + 2 KiB bytes the grid
        is taken to be heavy; a wrong guess only means the request is parsed before its 503."""
        if content_length is not None and content_length > self.config.light_cells + 2048:
            return self.heavy.full()
        return self.pool.full() and self.heavy.full()


async def get_state(request: Request) -> ServerState:
    """The app's :class:`ServerState` (a FastAPI dependency). ``async`` so that FastAPI calls it on the event
    loop: FastAPI runs a plain ``def`` dependency in its thread pool, a thread hand-off (and a wait for the GIL)
    for every request."""
    state: ServerState = request.app.state.hide
    return state


State = Annotated[ServerState, Depends(get_state)]
"""Parameter annotation that injects the server state into an endpoint."""
