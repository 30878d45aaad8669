"""The hide REST API and web viewer (FastAPI). Start it with ``hide serve``.

Endpoints (all JSON; every error is ``{"error": {"code", "message", "field"}}`` with a 4xx status):

Planning (contract)
    ``POST /v1/subgoal`` ``{"planner": "ball", "grid": ["#####", "#S..#", ...], "cell_size": 4.0,
    "pose": [x, y], "goal": [x, y], "return_value_map": false, "return_covariance": true}`` →
    ``{"subgoal": [dx, dy], "frame": "relative", "absolute": [x, y], "pixel": [r, c],
    "model": {"ref", "version", "sha256"}, "scale": {...}, "covariance": [[..], [..]], "value_map"?}``.
    World frame: metres, origin at the grid centre, +x east, +y north, ``cell_size`` metres per grid
    cell; the grid's first row is the north row; ``S``/``G`` are free cells. If ``cell_size`` differs
    from the planner's training cell size the server scales **explicitly** and says so in ``scale``:
    the planner sees ``pose·f`` and ``goal·f`` on its own cell size (``f = planner_cell / cell_size``)
    and the subgoal and covariance come back divided by ``f`` and ``f²``. ``covariance`` is the
    attention window's Σ in world ``x``/``y`` (m²).

    ``POST /v1/plan_path``: the chain of subgoals from ``pose`` (jump to each absolute subgoal, plan
    again) until the goal is within ``tolerance`` — what the viewer draws.

Acting (stateful, bounded)
    ``POST /v1/sessions`` ``{"agent": "agent/ball-ball", "grid": [...], "cell_size": 4.0}`` →
    ``201 {"session": id, "expires_in": s, "horizon": H, ...}``;
    ``POST /v1/act`` ``{"session": id, "observation": [...], "position": [x, y], "goal": [x, y]}`` →
    ``{"action": [...], "subgoal": [x, y], "subgoal_relative": [dx, dy], "replanned": bool, "steps": n}``;
    ``DELETE /v1/sessions/{id}`` → 204. The session's agent keeps its subgoal for up to ``H`` steps
    or until it is reached, exactly like ``hide eval`` (one code path: ``HierarchicalAgent``). Sessions
    expire after ``session_ttl_s`` without use and are capped in number (LRU eviction of idle ones;
    ``429`` when all are busy; ``410`` for an expired/evicted/deleted id). ``/v1/act`` without a
    session (``agent`` + ``grid`` instead) is stateless: it plans afresh on every call. With
    ``session_secret`` (``hide serve --workers N``) the session id is a signed token carrying the
    episode (``hide.server.sessions.SignedSessions``): every ``/v1/act`` answers with the next token.

Registry
    ``GET /v1/models[?kind=planner]``, ``GET /v1/models/{kind}/{name}`` (versions, aliases),
    ``GET /v1/models/{kind}/{name}/{version}`` (manifest; ``version`` may be a number or an alias such as
    ``latest``), ``GET .../{version}/files/{model.safetensors|manifest.json}`` (download; the weights
    carry ``X-Hide-Sha256``), ``POST /v1/models/{kind}/{name}`` (publish) with
    ``Authorization: Bearer <token>`` and JSON ``{"manifest": {...}, "weights_b64": "<base64 of
    model.safetensors>"}``: 401 without the header, 403 with a wrong token or when the server was started
    without one; the upload is size-limited (413), then verified exactly like a local load (safetensors
    framing — pickles refused —, sha256 against the manifest, schema, tensor table, the layer rebuilt
    from its config, an agent's layer references) before the registry's atomic publish makes it visible.
    Re-uploading bytes identical to an existing version returns that version (200, ``created: false``),
    also when identical uploads race. The token is checked before the body is read; the body is
    streamed with a size cap and a read timeout (408).

Bounded cost (``ServerConfig``)
    Bodies: JSON only (415), size-capped (413), read within ``read_timeout_s`` (408). Planning, acting
    and publishing run in bounded worker pools — small grids in the light one (``threads`` threads,
    ``queue_depth`` waiting), big grids (cells × planner calls above ``light_cells``) and publishing in
    the heavy one (``heavy_threads``, ``heavy_queue``), so big work cannot delay small; 503
    ``overloaded`` beyond — with a per-request time budget (503 ``time_budget_exceeded``);
    ``/v1/plan_path`` is refused (422 ``too_much_work``) when ``max_steps`` × pixels exceeds
    ``max_plan_work``. Caches are bounded in bytes (``hide.server.models``). ``/healthz`` never waits for
    the pool. Request numbers are strict (no strings or booleans for numbers) and finite, and so is
    every number in a response (a model output that overflows is a 422 ``non_finite_output``).

Health
    ``GET /healthz`` (process alive), ``GET /readyz`` (registry readable and the default planner loads;
    503 otherwise), ``GET /openapi.json``, ``GET /v1/layouts`` (the bundled maze suites), ``GET /`` (viewer).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
from collections.abc import AsyncIterator

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from hide.registry import Registry
from hide.server.errors import Redactor, install_error_handlers
from hide.server.guard import RequestGuard
from hide.server.models import GridCache, ModelCache, OccupancyCache, ValueCache
from hide.server.pool import Gate, WorkPool
from hide.server.routes import acting, health, planning, registry
from hide.server.sessions import RedisSessions, SessionStore, SignedSessions
from hide.server.state import ServerConfig, ServerState

__all__ = ["CONFIG_ENV", "CONFIG_FILE_ENV", "ServerConfig", "ServerState", "app_from_env", "create_app"]
CONFIG_ENV = "HIDE_SERVE_CONFIG"
"""Environment variable that may hold a worker's ServerConfig (JSON) itself (:func:`app_from_env`)."""
CONFIG_FILE_ENV = "HIDE_SERVE_CONFIG_FILE"
"""Environment variable naming the file (mode 600) through which ``hide serve --workers N`` hands its ServerConfig
(JSON) to each worker."""
log = logging.getLogger("hide.server")


def build_state(config: ServerConfig, *, worker: bool = False) -> ServerState:
    """What one server (or one of its heavy worker processes, ``worker=True``) holds. A worker does not clean
    the registry's staging folder: its server may be uploading into it."""
    if config.torch_threads:
        import torch

        torch.set_num_threads(config.torch_threads)
    reg = Registry(config.registry)
    if reg.root.is_dir() and not worker:
        reg.clean_staging()  # uploads of a killed predecessor
    procs = None
    if config.heavy_processes and not worker:
        from hide.server.procpool import ProcessPool

        # the heavy workers plan; they need neither the publish token nor the session secret (nor see them)
        plain = dataclasses.replace(config, token=None, session_secret=None)
        procs = ProcessPool(config.heavy_processes, config.heavy_queue, config.request_budget_s, plain.to_json())
    return ServerState(
        config, reg,
        ModelCache(reg, planners=config.planner_cache, agents=config.agent_cache, ref_ttl_s=config.ref_ttl_s),
        GridCache(config.grid_cache_bytes, config.max_grid_side),
        OccupancyCache(config.occupancy_cache_bytes),
        ValueCache(config.value_cache_bytes),
        SessionStore(ttl_s=config.session_ttl_s, max_sessions=config.max_sessions,
                     min_idle_s=config.session_min_idle_s, max_per_client=config.max_sessions_per_client),
        (SignedSessions(bytes.fromhex(config.session_secret), ttl_s=config.session_ttl_s)
         if config.session_secret and not config.session_store else None),
        (RedisSessions(config.session_store, ttl_s=config.session_ttl_s, max_sessions=config.max_sessions,
                       timeout_s=config.session_store_timeout_s, max_per_client=config.max_sessions_per_client)
         if config.session_store and not worker else None),
        WorkPool(config.threads, config.queue_depth, config.request_budget_s),
        WorkPool(config.heavy_threads, config.heavy_queue, config.request_budget_s, nice=config.heavy_nice),
        Gate(config.max_concurrent_uploads, 4 * config.max_concurrent_uploads, "uploads"),
        procs,
    )


def create_app(config: ServerConfig | None = None) -> FastAPI:
    """Build the FastAPI app for ``config`` (see the module docstring for the API)."""
    config = config or ServerConfig()
    state = build_state(config)

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        if state.procs is not None:
            await state.procs.start()  # before the first request: a worker takes seconds to load
        try:
            yield
        finally:
            if state.procs is not None:
                state.procs.shutdown()

    app = FastAPI(
        title="hide", version="1", docs_url=None, redoc_url=None,  # the Swagger UI needs a CDN
        description="HiDe planners and controllers as a service: subgoals from a grid and a pose, acting "
                    "with composed agents, the layer registry. Errors: {\"error\": {code, message, field}}.",
        lifespan=lifespan,
    )
    app.state.hide = state
    app.state.edge_limits = config.edge_limits()  # read by hide.server.edge's protocol, per worker process
    install_error_handlers(app, Redactor.for_registry(state.registry.root, config.registry))
    for module in (health, planning, acting, registry):
        app.include_router(module.router)
    if health.STATIC.is_dir():
        app.mount("/static", StaticFiles(directory=health.STATIC), name="static")
    app.add_middleware(RequestGuard, body_limit=config.max_body_bytes, read_timeout_s=config.read_timeout_s,
                       stream_paths=(registry.UPLOAD_PREFIX,), overloaded=state.overloaded)
    return app


def app_from_env() -> FastAPI:
    """The app for one of several uvicorn worker processes: its :class:`ServerConfig` comes as JSON in the file
    ``$HIDE_SERVE_CONFIG_FILE`` names (``hide serve --workers N``: the config holds the publish token and the
    session secret, which must not sit in every worker's environment), or in ``$HIDE_SERVE_CONFIG`` itself
    (``uvicorn.run("hide.server.app:app_from_env", factory=True, workers=N)``)."""
    path = os.environ.get(CONFIG_FILE_ENV)
    if path:
        with open(path, encoding="utf-8") as fh:
            return create_app(ServerConfig.from_json(fh.read()))
    return create_app(ServerConfig.from_json(os.environ[CONFIG_ENV]))
