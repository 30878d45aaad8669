"""A heavy-planning worker process (:mod:`hide.server.procpool`): ``python -m hide.server.worker``.

Reads its :class:`ServerConfig` from ``$HIDE_HEAVY_WORKER_CONFIG``, builds the same server state as
``hide serve`` (registry, model and grid caches), says ``ready`` and answers frames from stdin on stdout
until stdin closes (its server ended). It runs the server's own route functions, so an answer is
byte-for-byte what the thread pool would have given. Anything a library prints goes to stderr: stdout
carries frames only.
"""

from __future__ import annotations

import json
import os
import sys
import traceback
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel, ValidationError


def _routes() -> dict[str, tuple[type[BaseModel], Callable[..., bytes]]]:
    from hide.server.routes import planning
    from hide.server.schemas import MapSubgoalRequest, PlanPathRequest, SubgoalRequest

    return {"subgoal": (SubgoalRequest, planning._subgoal), "plan_path": (PlanPathRequest, planning._plan_path),
            "subgoal_map": (MapSubgoalRequest, planning._map_subgoal)}


def _error(status: int, code: str, message: str, field: str | None = None,
           headers: dict[str, str] | None = None) -> bytes:
    return b"1" + json.dumps({"status": status, "code": code, "message": message, "field": field,
                              "headers": headers}).encode()


def answer(state: Any, routes: dict[str, Any], frame: bytes, *, test_pause: bool = True) -> bytes:
    """The answer frame for one request frame (``test_pause``: honour ``HIDE_TEST_WORKER_PAUSE``)."""
    from hide.faults import worker_job_pause
    from hide.server.errors import ApiError, validation_error
    from hide.server.models import InputError
    from hide.server.pool import BudgetExceeded, Deadline, budget_error

    head, _, body = frame.partition(b"\n")
    meta = json.loads(head)
    route = routes.get(meta.get("route"))
    if route is None:
        return _error(500, "internal_error", f"unknown worker route {meta.get('route')!r}")
    model, fn = route
    try:
        req = model.model_validate_json(body)
        if test_pause:
            worker_job_pause()
        return b"0" + fn(state, req, Deadline(float(meta["budget_s"])))
    except ValidationError as exc:
        err = validation_error(list(exc.errors()))
        return _error(err.status, err.code, err.message, err.field)
    except ApiError as exc:
        return _error(exc.status, exc.code, exc.message, exc.field, exc.headers)
    except InputError as exc:
        return _error(exc.status, exc.code, exc.message, exc.field)
    except BudgetExceeded:
        exc2 = budget_error(float(meta["budget_s"]))
        return _error(exc2.status, exc2.code, exc2.message, exc2.field, exc2.headers)
    except Exception as exc:  # a bug: the server answers 500 and the worker goes on
        traceback.print_exc(file=sys.stderr)
        return _error(500, "internal_error", f"{type(exc).__name__} in a heavy worker (see the server log)")


WARM_UP = {"grid": ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"], "pose": [-6.0, 6.0],
           "goal": [2.0, 6.0], "max_steps": 2}


def warm_up(state: Any, routes: dict[str, Any], planner: str) -> None:
    """Load the default planner and run each planning path once before saying ``ready``: a first request
    must not spend its budget on loading and compiling (seconds), or a short budget would kill every new
    worker on its first job."""
    for route in ("subgoal", "plan_path"):
        body = {k: v for k, v in WARM_UP.items() if route == "plan_path" or k != "max_steps"}
        reply = answer(state, routes, json.dumps({"route": route, "budget_s": 120.0}).encode() + b"\n"
                       + json.dumps({**body, "planner": planner}).encode(), test_pause=False)
        if reply[:1] != b"0":  # a registry without it still serves the others; the request will say why
            print(f"hide worker: warm-up {route} on {planner}: {reply[1:200]!r}", file=sys.stderr)


def main() -> None:
    frames_out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # stray prints to stdout would corrupt the frames
    sys.stdout = sys.stderr
    from hide.server.app import build_state
    from hide.server.procpool import WORKER_CONFIG_ENV, read_frame, write_frame
    from hide.server.state import ServerConfig

    config = ServerConfig.from_json(os.environ[WORKER_CONFIG_ENV])
    if config.heavy_nice > 0 and hasattr(os, "nice"):
        os.nice(config.heavy_nice)  # the event loop and light requests get the CPU first, as with heavy threads
    state = build_state(config, worker=True)
    routes = _routes()
    warm_up(state, routes, config.default_planner)
    write_frame(frames_out, b"ready")
    stdin = sys.stdin.buffer
    while (frame := read_frame(stdin)) is not None:
        write_frame(frames_out, answer(state, routes, frame))


if __name__ == "__main__":
    main()
