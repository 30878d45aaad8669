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
    session (``agent`` + ``grid`` instead) is stateless: it plans afresh on every call.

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
    Re-uploading bytes identical to an existing version returns that version (200, ``created: false``).

Health
    ``GET /healthz`` (process alive), ``GET /readyz`` (registry readable and the default planner loads;
    503 otherwise), ``GET /openapi.json``, ``GET /v1/layouts`` (the bundled maze suites), ``GET /`` (viewer).
"""

from __future__ import annotations

import base64
import binascii
import hmac
import json
import logging
import math
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.security import HTTPBearer
from fastapi.staticfiles import StaticFiles
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from agents.grid import GridFrame
from hide_registry.artifact import KINDS, MANIFEST, WEIGHTS, ArtifactError, load_artifact
from hide_registry.refs import RefError, validate_name
from hide_registry.store import NotFoundError, Registry
from server.models import GridCache, InputError, LoadedPlanner, ModelCache, ParsedGrid
from server.schemas import (
    ERROR_RESPONSES,
    ActRequest,
    ActResponse,
    ErrorBody,
    PlanPathRequest,
    PlanPathResponse,
    PublishRequest,
    PublishResponse,
    SessionRequest,
    SessionResponse,
    SubgoalRequest,
    SubgoalResponse,
)
from server.sessions import SessionError, SessionStore

log = logging.getLogger("hide.server")
STATIC = Path(__file__).resolve().parent / "static"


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
    max_body_bytes: int = 1 << 20
    """Request body limit for every endpoint except publishing (413 above it)."""
    max_upload_bytes: int = 64 << 20
    """Request body limit for ``POST /v1/models/{kind}/{name}`` (base64 inflates the weights by 4/3)."""
    planner_cache: int = 8
    agent_cache: int = 8
    grid_cache: int = 256
    ref_ttl_s: float = 2.0
    session_ttl_s: float = 600.0
    max_sessions: int = 64
    session_min_idle_s: float = 5.0
    torch_threads: int | None = 1
    """Intra-op threads for torch in the server process (1: requests, not ops, are the parallelism)."""


@dataclass
class ServerState:
    config: ServerConfig
    registry: Registry
    models: ModelCache
    grids: GridCache
    sessions: SessionStore
    extra: dict[str, Any] = field(default_factory=dict)


class ApiError(Exception):
    """An error answer: HTTP status, stable code, message naming the bad value, offending field."""

    def __init__(self, status: int, code: str, message: str, field: str | None = None,
                 headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status, self.code, self.message, self.field, self.headers = status, code, message, field, headers


def error_response(status: int, code: str, message: str, field: str | None = None,
                   headers: dict[str, str] | None = None) -> JSONResponse:
    """The one error shape."""
    return JSONResponse({"error": {"code": code, "message": message, "field": field}}, status_code=status,
                        headers=headers)


def _dumps(data: Any, status: int = 200) -> Response:
    # json.dumps straight to bytes: FastAPI's jsonable_encoder walk costs more than the planner on the hot path.
    return Response(json.dumps(data, allow_nan=False, separators=(",", ":")), status_code=status,
                    media_type="application/json")


# --------------------------------------------------------------------------------------------------
# body size limit (pure ASGI, runs before any parsing)
# --------------------------------------------------------------------------------------------------
class BodyLimit:
    """Refuse request bodies above a limit with 413 — from ``Content-Length`` at once, or while streaming."""

    def __init__(self, app: Any, default_limit: int, upload_limit: int) -> None:
        self.app, self.default_limit, self.upload_limit = app, default_limit, upload_limit

    def _limit(self, scope: dict[str, Any]) -> int:
        if scope.get("method") == "POST" and scope.get("path", "").startswith("/v1/models/"):
            return self.upload_limit
        return self.default_limit

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http" or scope.get("method") in ("GET", "HEAD", "OPTIONS", "DELETE"):
            await self.app(scope, receive, send)
            return
        limit = self._limit(scope)
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    await self._reject(send, 400, "bad_request", f"invalid Content-Length {value!r}")
                    return
                if declared > limit:
                    await self._too_large(send, declared, limit)
                    return
        # Read the whole body here (it is bounded), then replay it: a body without Content-Length
        # (chunked) is checked as it streams in.
        chunks, size, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body = message.get("body", b"")
            size += len(body)
            if size > limit:
                await self._too_large(send, size, limit)
                return
            chunks.append(body)
            more = message.get("more_body", False)
        payload = b"".join(chunks)
        sent = False

        async def replay() -> dict[str, Any]:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": payload, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _too_large(self, send: Any, size: int, limit: int) -> None:
        await self._reject(send, 413, "body_too_large",
                           f"request body of {size} bytes (or more) exceeds this endpoint's limit of {limit} bytes")

    @staticmethod
    async def _reject(send: Any, status: int, code: str, message: str) -> None:
        body = json.dumps({"error": {"code": code, "message": message, "field": None}}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})


# --------------------------------------------------------------------------------------------------
# helpers shared by the endpoints
# --------------------------------------------------------------------------------------------------
def _field_of(loc: tuple[Any, ...]) -> str | None:
    parts = [p for p in loc if p not in ("body", "query", "path")]
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or None


def _validation_error(errors: list[dict[str, Any]]) -> JSONResponse:
    first = errors[0]
    if first.get("type") == "json_invalid":
        ctx = first.get("ctx", {}) or {}
        return error_response(400, "malformed_json", f"the request body is not valid JSON: "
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
    return error_response(422, "invalid_request", f"{where}{msg}{more}", field_name)


def _model_error(exc: Exception, field_name: str) -> ApiError:
    """Map a registry exception for a requested reference onto a 4xx."""
    if isinstance(exc, RefError):
        return ApiError(422, "invalid_ref", str(exc), field_name)
    if isinstance(exc, NotFoundError):
        return ApiError(404, "unknown_model", str(exc), field_name)
    # The artifact exists but cannot be used (corrupt, incompatible): the caller named a broken model.
    return ApiError(422, "model_unusable", str(exc), field_name)


def _finite_list(values: Any, what: str) -> list[float]:
    out = [float(v) for v in np.asarray(values, dtype=np.float64).ravel()]
    if not all(math.isfinite(v) for v in out):
        raise ApiError(500, "model_error", f"the model produced a non-finite {what}: {out}")
    return out


def _world_covariance(cov_px: Any, metres_per_pixel: float) -> list[list[float]]:
    """Σ in pixel (row, col) units² → world (x, y) m². x = col·m, y = −row·m, so Σxy = J Σrc Jᵀ."""
    cov = np.asarray(cov_px, dtype=np.float64).reshape(2, 2)
    jac = metres_per_pixel * np.array([[0.0, 1.0], [-1.0, 0.0]])
    out = jac @ cov @ jac.T
    return [_finite_list(row, "covariance") for row in out]


def _value_map(vm: Any) -> list[list[float | None]]:
    arr = np.asarray(vm, dtype=np.float64)
    arr = np.round(arr, 5)
    rows = arr.tolist()
    if not np.isfinite(arr).all():  # e.g. −inf outside the window: JSON has no infinities
        rows = [[v if math.isfinite(v) else None for v in row] for row in rows]
    return rows


@dataclass
class _Plan:
    absolute: np.ndarray
    pixel: list[int]
    covariance: list[list[float]] | None
    value_map: Any


def _plan_once(lp: LoadedPlanner, grid: ParsedGrid, cell_size: float, pose: np.ndarray, goal: np.ndarray,
               want_cov: bool) -> _Plan:
    """One planner decision in the caller's world (explicit scaling to the planner's cell size).

    The same computation as ``HiDePlanner.plan`` (value map → window at the pose → Q → first argmax),
    built from the planner's public batched methods so that the value map — which depends only on the
    grid and the goal pixel, not on the pose — is computed once per (planner, grid, goal pixel) and
    reused by later requests (an agent walking to a fixed goal asks exactly that). ``tests/test_server.py``
    checks the result against ``HiDePlanner.plan``.
    """
    import torch

    ppc = lp.pixels_per_cell
    factor = lp.cell_size / cell_size
    frame = GridFrame(grid.n_rows * ppc, grid.n_cols * ppc, lp.cell_size / ppc)
    pos_p, goal_p = pose * factor, goal * factor
    pos_rc = frame.world_to_pixel(pos_p)
    goal_rc = frame.pixel_index(goal_p)
    h, w = frame.height, frame.width
    if not (0 <= pos_rc[0] < h and 0 <= pos_rc[1] < w and 0 <= goal_rc[0] < h and 0 <= goal_rc[1] < w):
        # locate() accepted it in the caller's units; rounding in the scaled frame can still fall off an edge
        raise InputError(f"pose {pose.tolist()} or goal {goal.tolist()} lies on the grid's outer edge; move it "
                         "inside", "pose", "outside_grid")
    planner = lp.planner
    with torch.inference_mode():
        occ = grid.tensor(ppc)
        key = (lp.key, int(goal_rc[0]), int(goal_rc[1]))
        value = grid.values.get(key)
        if value is None:
            value = planner.value_map(occ, torch.from_numpy(goal_rc)[None])
            grid.values.put(key, value)
        win = planner.window(occ, value, torch.from_numpy(pos_rc).float()[None])
        q = planner.q_from(value, win.mask)
        pix, _ = planner.choose_pixel(q, occ, value[0].numpy(), np.floor(pos_rc).astype(np.int64), goal_rc)
        cov_px = win.covariance[0].double().numpy() if want_cov else None
    absolute = np.asarray(_finite_list(frame.pixel_center(pix), "subgoal"), dtype=np.float64) / factor
    cov = _world_covariance(cov_px, cell_size / ppc) if cov_px is not None else None
    return _Plan(absolute, [int(pix[0]), int(pix[1])], cov, value[0])


def _scale_info(lp: LoadedPlanner, cell_size: float) -> dict[str, float]:
    return {"request_cell_size": float(cell_size), "planner_cell_size": lp.cell_size,
            "factor": lp.cell_size / float(cell_size)}


# --------------------------------------------------------------------------------------------------
# the app
# --------------------------------------------------------------------------------------------------
def create_app(config: ServerConfig | None = None) -> FastAPI:
    """Build the FastAPI app for ``config`` (see the module docstring for the API)."""
    config = config or ServerConfig()
    if config.torch_threads:
        import torch

        torch.set_num_threads(config.torch_threads)
    registry = Registry(config.registry)
    state = ServerState(
        config, registry,
        ModelCache(registry, planners=config.planner_cache, agents=config.agent_cache, ref_ttl_s=config.ref_ttl_s),
        GridCache(config.grid_cache, config.max_grid_side),
        SessionStore(ttl_s=config.session_ttl_s, max_sessions=config.max_sessions,
                     min_idle_s=config.session_min_idle_s),
    )
    app = FastAPI(
        title="hide", version="1", docs_url=None, redoc_url=None,  # the Swagger UI needs a CDN
        description="HiDe planners and controllers as a service: subgoals from a grid and a pose, acting "
                    "with composed agents, the layer registry. Errors: {\"error\": {code, message, field}}.",
    )
    app.state.hide = state
    # auto_error=False: the dependency only documents the scheme in /openapi.json; _check_token decides,
    # so that a missing header is a 401 and a wrong token a 403 in our error format.
    bearer = HTTPBearer(auto_error=False, description="the token given to `hide serve --token-env`")

    # ---------------------------------------------------------------- error handlers
    @app.exception_handler(ApiError)
    async def _api_error(_: Request, exc: ApiError) -> JSONResponse:
        return error_response(exc.status, exc.code, exc.message, exc.field, exc.headers)

    @app.exception_handler(InputError)
    async def _input_error(_: Request, exc: InputError) -> JSONResponse:
        return error_response(exc.status, exc.code, exc.message, exc.field)

    @app.exception_handler(SessionError)
    async def _session_error(_: Request, exc: SessionError) -> JSONResponse:
        return error_response(exc.status, exc.code, exc.message, "session")

    @app.exception_handler(RequestValidationError)
    async def _request_validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        return _validation_error(list(exc.errors()))

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        return error_response(exc.status_code, code, str(exc.detail), None, getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _internal(_: Request, exc: Exception) -> JSONResponse:  # pragma: no cover - a bug if reached
        log.exception("unhandled error")
        return error_response(500, "internal", f"internal error ({type(exc).__name__}); see the server log")

    # ---------------------------------------------------------------- health
    @app.get("/healthz", tags=["health"])
    async def healthz() -> dict[str, str]:
        """Liveness: the process answers."""
        return {"status": "ok"}

    @app.get("/readyz", tags=["health"], responses={503: {"model": ErrorBody}})
    def readyz() -> Response:
        """Readiness: the registry is readable and the default planner loads."""
        try:
            entries = registry.list()
        except (OSError, ArtifactError) as exc:
            return error_response(503, "not_ready", f"registry {registry.root} is not readable: {exc}")
        try:
            lp = state.models.planner(config.default_planner)
        except (OSError, ArtifactError) as exc:
            return error_response(503, "not_ready", f"default planner {config.default_planner!r} does not load: "
                                  f"{exc}")
        return _dumps({"status": "ready", "registry": str(registry.root), "models": len(entries),
                       "planner": lp.info})

    # ---------------------------------------------------------------- planning
    def _planner(ref: str) -> LoadedPlanner:
        try:
            return state.models.planner(ref)
        except (ArtifactError, OSError) as exc:
            raise _model_error(exc, "planner") from exc

    @app.post("/v1/subgoal", tags=["planning"], response_model=SubgoalResponse, responses=ERROR_RESPONSES)
    async def subgoal(req: SubgoalRequest) -> Response:
        """The planner's next subgoal for ``pose`` toward ``goal`` on ``grid`` (contract)."""
        # async and inline: the planner call is ~1 ms of numba/numpy; a thread hop would cost as much.
        grid = state.grids.get(req.grid)
        grid.locate(req.pose, req.cell_size, "pose")
        grid.locate(req.goal, req.cell_size, "goal")
        lp = _planner(req.planner)
        pose, goal = np.asarray(req.pose, dtype=np.float64), np.asarray(req.goal, dtype=np.float64)
        plan = _plan_once(lp, grid, req.cell_size, pose, goal, req.return_covariance)
        out: dict[str, Any] = {
            "subgoal": [float(v) for v in plan.absolute - pose], "frame": "relative",
            "absolute": [float(v) for v in plan.absolute], "pixel": plan.pixel, "model": lp.info,
            "scale": _scale_info(lp, req.cell_size), "pixels_per_cell": lp.pixels_per_cell,
        }
        if req.return_covariance:
            out["covariance"] = plan.covariance
        if req.return_value_map:
            out["value_map"] = None if plan.value_map is None else _value_map(plan.value_map)
        return _dumps(out)

    @app.post("/v1/plan_path", tags=["planning"], response_model=PlanPathResponse, responses=ERROR_RESPONSES)
    async def plan_path(req: PlanPathRequest) -> Response:
        """The chain of subgoals from ``pose`` to ``goal``: plan, jump to the absolute subgoal, repeat."""
        grid = state.grids.get(req.grid)
        grid.locate(req.pose, req.cell_size, "pose")
        grid.locate(req.goal, req.cell_size, "goal")
        lp = _planner(req.planner)
        tol = req.tolerance if req.tolerance is not None else req.cell_size / 4
        pose, goal = np.asarray(req.pose, dtype=np.float64), np.asarray(req.goal, dtype=np.float64)
        steps: list[dict[str, Any]] = []
        value_map = None
        stop: Literal["reached", "max_steps", "stalled"] = "max_steps"
        if float(np.max(np.abs(goal - pose))) <= tol:
            stop = "reached"
        else:
            for _ in range(req.max_steps):
                plan = _plan_once(lp, grid, req.cell_size, pose, goal, True)
                if value_map is None and req.return_value_map and plan.value_map is not None:
                    value_map = _value_map(plan.value_map)
                steps.append({"pose": [float(v) for v in pose], "subgoal": [float(v) for v in plan.absolute - pose],
                              "absolute": [float(v) for v in plan.absolute],
                              "covariance": plan.covariance or [[0.0, 0.0], [0.0, 0.0]]})
                moved = float(np.max(np.abs(plan.absolute - pose)))
                pose = plan.absolute
                if float(np.max(np.abs(goal - pose))) <= tol:
                    stop = "reached"
                    break
                if moved < 1e-9:
                    stop = "stalled"
                    break
        return _dumps({"steps": steps, "reached": stop == "reached", "stop": stop, "model": lp.info,
                       "scale": _scale_info(lp, req.cell_size), "value_map": value_map,
                       "pixels_per_cell": lp.pixels_per_cell})

    # ---------------------------------------------------------------- acting
    def _agent(ref: str) -> Any:
        try:
            return state.models.agent(ref)
        except (ArtifactError, OSError) as exc:
            raise _model_error(exc, "agent") from exc

    @app.post("/v1/sessions", tags=["acting"], status_code=201, response_model=SessionResponse,
              responses={**ERROR_RESPONSES, 429: {"model": ErrorBody, "description": "too many active sessions"}})
    async def create_session(req: SessionRequest) -> Response:
        """Open an episode of a composed agent on a grid; use the id with ``/v1/act``."""
        la = _agent(req.agent)
        grid = state.grids.get(req.grid)
        agent = la.new_agent()
        agent.reset(grid.layout, req.cell_size)
        sess = state.sessions.create(agent, {"loaded": la, "grid": grid, "cell_size": req.cell_size})
        return _dumps({"session": sess.id, "expires_in": state.sessions.expires_in(sess), "agent": la.info,
                       "horizon": agent.horizon, "observation_dim": la.observation_dim,
                       "action_dim": la.action_dim}, status=201)

    @app.delete("/v1/sessions/{session_id}", tags=["acting"], status_code=204,
                responses={404: {"model": ErrorBody}, 410: {"model": ErrorBody}})
    async def delete_session(session_id: str) -> Response:
        """End a session (its id then answers 410)."""
        state.sessions.delete(session_id)
        return Response(status_code=204)

    @app.post("/v1/act", tags=["acting"], response_model=ActResponse,
              responses={**ERROR_RESPONSES, 410: {"model": ErrorBody, "description": "session gone"}})
    async def act(req: ActRequest) -> Response:
        """The primitive action for one control step (see the module docstring for sessions)."""
        sess = None
        if req.session is not None:
            if req.agent is not None or req.grid is not None:
                raise ApiError(422, "invalid_request", "give either 'session' or 'agent' + 'grid', not both "
                               "(the session already fixes the agent and the grid)", "session")
            sess = state.sessions.get(req.session)
            la, grid, cell_size = sess.info["loaded"], sess.info["grid"], sess.info["cell_size"]
            if "cell_size" in req.model_fields_set and req.cell_size != cell_size:
                raise ApiError(422, "invalid_request", f"cell_size {req.cell_size:g} differs from the session's "
                               f"{cell_size:g}; open a new session for another maze", "cell_size")
            agent = sess.agent
        else:
            if req.agent is None or req.grid is None:
                missing = "agent" if req.agent is None else "grid"
                raise ApiError(422, "invalid_request", f"'{missing}' is required without a 'session' (stateless "
                               "act: agent + grid + cell_size, plans on every call)", missing)
            la = _agent(req.agent)
            grid = state.grids.get(req.grid)
            cell_size = req.cell_size
            agent = None
        if len(req.observation) != la.observation_dim:
            layout = ", ".join(f"{n} ({s})" for n, s in la.observation_fields) or "nothing"
            raise ApiError(422, "invalid_observation", f"observation has {len(req.observation)} values; "
                           f"{la.info['ref']}'s controller expects {la.observation_dim}: {layout}", "observation")
        grid.locate(req.position, cell_size, "position")
        grid.locate(req.goal, cell_size, "goal")
        obs = {"observation": np.asarray(req.observation, dtype=np.float64),
               "achieved_goal": np.asarray(req.position, dtype=np.float64),
               "desired_goal": np.asarray(req.goal, dtype=np.float64)}
        import torch

        if sess is None:
            agent = la.new_agent()
            agent.reset(grid.layout, cell_size)
            with torch.inference_mode():
                action = agent.act(obs)
            replanned, steps = True, 1
        else:
            with sess.lock, torch.inference_mode():
                before = len(agent.plans)
                action = agent.act(obs)
                sess.steps += 1
                replanned, steps = len(agent.plans) > before, sess.steps
        sub = np.asarray(agent.subgoal, dtype=np.float64)
        return _dumps({"action": _finite_list(action, "action"), "subgoal": _finite_list(sub, "subgoal"),
                       "subgoal_relative": [float(v) for v in sub - obs["achieved_goal"]],
                       "replanned": bool(replanned), "steps": steps,
                       "session": None if sess is None else sess.id,
                       "expires_in": None if sess is None else state.sessions.expires_in(sess)})

    # ---------------------------------------------------------------- registry
    def _kind(kind: str) -> str:
        if kind not in KINDS:
            raise ApiError(404, "unknown_kind", f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}", "kind")
        return kind

    def _name(name: str) -> str:
        try:
            return validate_name(name)
        except RefError as exc:
            raise ApiError(404, "not_found", str(exc), "name") from exc

    def _resolve(kind: str, name: str, version: str) -> Any:
        _kind(kind)
        _name(name)
        try:
            return registry.resolve(f"{kind}/{name}@{version}")
        except RefError as exc:
            raise ApiError(404, "not_found", str(exc), "version") from exc
        except NotFoundError as exc:
            raise ApiError(404, "unknown_model", str(exc), "version") from exc

    @app.get("/v1/models", tags=["registry"], responses={404: {"model": ErrorBody}})
    def list_models(kind: str | None = None) -> Response:
        """Every kind/name with its versions and aliases; ``?kind=planner`` filters."""
        if kind is not None:
            _kind(kind)
        entries = registry.list(kind)
        return _dumps({"models": [{"kind": e.kind, "name": e.name, "versions": e.versions,
                                   "aliases": {**e.aliases, "latest": e.latest}, "latest": e.latest}
                                  for e in entries]})

    @app.get("/v1/models/{kind}/{name}", tags=["registry"], responses={404: {"model": ErrorBody}})
    def show_model(kind: str, name: str) -> Response:
        """Versions (with sha256, layer type, creation time) and aliases of one name."""
        _kind(kind)
        _name(name)
        versions = registry.versions(kind, name)
        if not versions:
            raise ApiError(404, "unknown_model", f"{kind}/{name} not found in this registry", "name")
        items = []
        for v in versions:
            res = registry.resolve(f"{kind}/{name}@{v}")
            m = res.manifest
            items.append({"version": v, "ref": str(res.ref), "sha256": m.get("sha256"),
                          "layer_type": m.get("layer_type"), "created": m.get("created"),
                          "body": (m.get("interface") or {}).get("body") if kind != "agent" else None})
        return _dumps({"kind": kind, "name": name, "versions": items,
                       "aliases": {**registry.aliases(kind, name), "latest": versions[-1]}})

    @app.get("/v1/models/{kind}/{name}/{version}", tags=["registry"], responses={404: {"model": ErrorBody}})
    def get_manifest(kind: str, name: str, version: str) -> Response:
        """The manifest of one version (``version``: a number or an alias such as ``latest``)."""
        res = _resolve(kind, name, version)
        return _dumps({"ref": str(res.ref), "manifest": res.manifest})

    @app.get("/v1/models/{kind}/{name}/{version}/files/{filename}", tags=["registry"],
             responses={404: {"model": ErrorBody}})
    def download(kind: str, name: str, version: str, filename: str) -> Response:
        """Download ``model.safetensors`` or ``manifest.json`` of one version."""
        if filename not in (WEIGHTS, MANIFEST):
            raise ApiError(404, "not_found", f"no file {filename!r}; an artifact has {WEIGHTS} and {MANIFEST}",
                           "filename")
        res = _resolve(kind, name, version)
        headers = {"X-Hide-Ref": str(res.ref), "X-Hide-Sha256": res.sha256}
        media = "application/json" if filename == MANIFEST else "application/octet-stream"
        return FileResponse(res.path / filename, media_type=media, headers=headers, filename=filename)

    publish_schema = PublishRequest.model_json_schema()

    @app.post("/v1/models/{kind}/{name}", tags=["registry"], status_code=201, response_model=PublishResponse,
              dependencies=[Depends(bearer)], responses={**ERROR_RESPONSES, 401: {"model": ErrorBody},
                                          403: {"model": ErrorBody}, 200: {"model": PublishResponse}},
              openapi_extra={"requestBody": {"required": True,
                                             "content": {"application/json": {"schema": publish_schema}}}})
    async def publish(kind: str, name: str, request: Request) -> Response:
        """Publish a new version (bearer token required). Body: ``{"manifest", "weights_b64"}``."""
        _check_token(request)  # before the body is even parsed: no work for unauthenticated callers
        _kind(kind)
        try:
            validate_name(name)
        except RefError as exc:
            raise ApiError(422, "invalid_name", str(exc), "name") from exc
        body = await request.body()
        try:
            req = PublishRequest.model_validate_json(body)
        except ValidationError as exc:
            resp = _validation_error([dict(e, loc=("body", *e["loc"])) for e in exc.errors()])
            raise ApiError(resp.status_code, *_unpack(resp)) from exc
        from starlette.concurrency import run_in_threadpool

        # Disk and torch work (verify, rebuild, publish) in a worker thread: /v1/subgoal stays responsive.
        out, created = await run_in_threadpool(_publish_upload, state, kind, name, req)
        return _dumps(out, status=201 if created else 200)

    def _check_token(request: Request) -> None:
        if config.token is None:
            raise ApiError(403, "publish_disabled", "this server accepts no uploads: it was started without a "
                           "publish token (hide serve --token-env VAR)")
        header = request.headers.get("authorization")
        if not header:
            raise ApiError(401, "unauthorized", "publishing needs 'Authorization: Bearer <token>'",
                           headers={"WWW-Authenticate": "Bearer"})
        scheme, _, token = header.partition(" ")
        if scheme.lower() != "bearer" or not token:
            raise ApiError(401, "unauthorized", "the Authorization header must be 'Bearer <token>'",
                           headers={"WWW-Authenticate": "Bearer"})
        if not hmac.compare_digest(token.strip().encode(), config.token.encode()):
            raise ApiError(403, "forbidden", "wrong publish token")

    # ---------------------------------------------------------------- layouts + viewer
    @app.get("/v1/layouts", tags=["viewer"])
    def layouts() -> Response:
        """The bundled maze suites (and the scaling series and a few random layouts) as grids."""
        return _dumps({"layouts": _bundled_layouts(), "cell_size": 4.0})

    @app.get("/", include_in_schema=False)
    def index() -> Response:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    if STATIC.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC), name="static")

    app.add_middleware(BodyLimit, default_limit=config.max_body_bytes, upload_limit=config.max_upload_bytes)
    return app


def _unpack(resp: JSONResponse) -> tuple[str, str, str | None]:
    err = json.loads(resp.body)["error"]
    return err["code"], err["message"], err["field"]


def _bundled_layouts() -> list[dict[str, Any]]:
    try:
        from agents import layouts as bundled
    except ImportError:  # pragma: no cover - the module ships with hide
        return []
    out = []
    for suite, variants in bundled.SUITES.items():
        for variant, lay in variants.items():
            out.append({"suite": suite, "variant": variant, "name": lay.name, "rows": list(lay.rows)})
    for lay in bundled.scaling_series():
        out.append({"suite": "scaling", "variant": lay.name, "name": lay.name, "rows": list(lay.rows)})
    for lay in bundled.complex_random()[:8]:
        out.append({"suite": "random", "variant": lay.name, "name": lay.name, "rows": list(lay.rows)})
    return out


def _publish_upload(state: ServerState, kind: str, name: str, req: PublishRequest) -> tuple[dict[str, Any], bool]:
    """Verify an upload completely in a private directory, then publish it atomically (or find its twin)."""
    try:
        blob = base64.b64decode(req.weights_b64, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise ApiError(422, "invalid_upload", f"weights_b64 is not valid base64: {exc}", "weights_b64") from exc
    manifest = dict(req.manifest)
    if manifest.get("kind") != kind:
        raise ApiError(422, "invalid_upload", f"the manifest's kind is {manifest.get('kind')!r} but the upload "
                       f"goes to {kind}/{name}", "manifest.kind")
    tmp = Path(tempfile.mkdtemp(prefix="hide-upload-"))
    try:
        (tmp / WEIGHTS).write_bytes(blob)
        try:
            (tmp / MANIFEST).write_text(json.dumps(manifest, allow_nan=False), encoding="utf-8")
        except (TypeError, ValueError) as exc:
            raise ApiError(422, "invalid_upload", f"manifest is not plain JSON: {exc}", "manifest") from exc
        try:
            artifact = load_artifact(tmp)  # framing (no pickle), schema, sha256, tensor table
            if kind == "agent":
                from hide_registry.composer import verify_agent

                verify_agent(state.registry, artifact, build=True)
            else:
                from hide_registry.layers import build_layer

                build_layer(artifact)  # known layer type, config accepted, weights fit strictly
        except ArtifactError as exc:
            msg = str(exc).replace(str(tmp / WEIGHTS), "the uploaded weights").replace(str(tmp), "the upload")
            raise ApiError(422, "invalid_artifact", msg, "manifest") from exc
        sha = artifact.sha256
        for v in state.registry.versions(kind, name):
            res = state.registry.resolve(f"{kind}/{name}@{v}")
            if res.sha256 == sha:  # identical bytes already published: idempotent re-upload
                return {"ref": str(res.ref), "kind": kind, "name": name, "version": v, "sha256": sha,
                        "created": False}, False
        res = state.registry.import_artifact(tmp, kind, name)
        state.models.invalidate(kind, name)
        return {"ref": str(res.ref), "kind": kind, "name": name, "version": res.version, "sha256": res.sha256,
                "created": True}, True
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
