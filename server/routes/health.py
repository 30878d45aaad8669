"""Health, readiness, the bundled layouts and the web viewer."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from fastapi import APIRouter
from fastapi.responses import FileResponse, Response
from starlette.concurrency import run_in_threadpool

from hide.artifact import ArtifactError
from hide.server.errors import Redactor, error_response
from hide.server.respond import dumps
from hide.server.schemas import ErrorBody
from hide.server.state import ServerState, State

STATIC = Path(__file__).resolve().parents[1] / "static"
router = APIRouter()


@router.get("/healthz", tags=["health"])
async def healthz() -> dict[str, str]:
    """Liveness: the process answers (on the event loop, never behind the worker pool)."""
    return {"status": "ok"}


@router.get("/readyz", tags=["health"], responses={503: {"model": ErrorBody}})
async def readyz(state: State) -> Response:
    """Readiness: the registry is readable, the default planner loads, and a shared session store answers."""
    if state.shared is not None and not await state.shared.ping():
        return error_response(503, "not_ready", "the session store does not answer", "sessions")
    return await run_in_threadpool(_ready, state)  # reads the registry, may load the planner: off the loop


def redact(state: ServerState, message: str) -> str:
    """``message`` without the registry's path."""
    return Redactor.for_registry(state.registry.root, state.config.registry)(message)


def _ready(state: ServerState) -> Response:
    registry, config = state.registry, state.config
    try:
        entries = registry.list()
    except (OSError, ArtifactError) as exc:
        return error_response(503, "not_ready", redact(state, f"the registry is not readable: {exc}"))
    try:
        lp = state.models.planner(config.default_planner)
    except (OSError, ArtifactError) as exc:
        return error_response(503, "not_ready", redact(state, f"default planner {config.default_planner!r} does not "
                                                              f"load: {exc}"))
    # no paths (the registry's root): readiness says what serves, not where its files are
    return dumps({"status": "ready", "models": len(entries), "planner": lp.info,
                  "pid": os.getpid(), "sessions": state.session_mode,
                  "pools": {**{name: {"threads": p.workers, "admitted": p.admitted, "capacity": p.capacity}
                               for name, p in (("light", state.pool), ("heavy", state.heavy))},
                            **({"heavy_processes": {"processes": state.procs.workers, "admitted": state.procs.admitted,
                                                    "capacity": state.procs.capacity}} if state.procs else {})}})


@router.get("/v1/layouts", tags=["viewer"])
def layouts() -> Response:
    """The bundled maze suites (and the scaling series and a few random layouts) as grids."""
    return dumps({"layouts": _bundled_layouts(), "cell_size": 4.0})


@router.get("/", include_in_schema=False)
def index() -> Response:
    return FileResponse(STATIC / "index.html", media_type="text/html")


def _bundled_layouts() -> list[dict[str, Any]]:
    from hide.agents import layouts as bundled

    out = []
    for suite, variants in bundled.SUITES.items():
        for variant, lay in variants.items():
            out.append({"suite": suite, "variant": variant, "name": lay.name, "rows": list(lay.rows)})
    for lay in bundled.scaling_series():
        out.append({"suite": "scaling", "variant": lay.name, "name": lay.name, "rows": list(lay.rows)})
    for lay in bundled.complex_random()[:8]:
        out.append({"suite": "random", "variant": lay.name, "name": lay.name, "rows": list(lay.rows)})
    return out
