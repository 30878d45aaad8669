"""Response helpers shared by the routers: JSON bytes and the finite-number check on every output."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
from fastapi.responses import Response

from server.errors import ApiError


def dumps(data: Any, status: int = 200) -> Response:
    """JSON straight to bytes (FastAPI's jsonable_encoder walk costs more than the planner on the hot path).

    ``allow_nan=False``: a non-finite number that slipped through would be a bug, never invalid JSON.
    """
    return Response(json.dumps(data, allow_nan=False, separators=(",", ":")), status_code=status,
                    media_type="application/json")


def finite_list(values: Any, what: str, field: str | None = None) -> list[float]:
    """``values`` as a flat list of finite floats; 422 ``non_finite_output`` naming ``field`` otherwise.

    A model output that overflows comes from an input the model cannot handle (``observation: [1e308]*4``),
    so it is the caller's 4xx, not a 500.
    """
    out = [float(v) for v in np.asarray(values, dtype=np.float64).ravel()]
    if not all(math.isfinite(v) for v in out):
        raise ApiError(422, "non_finite_output", f"the model produced a non-finite {what} ({out}) for this "
                       f"input; check the magnitudes of {field or 'the request'}", field)
    return out


def value_map_rows(vm: Any) -> list[list[float | None]]:
    """A value map as JSON rows (5 decimals); ``None`` where it is not finite (JSON has no infinities)."""
    arr = np.round(np.asarray(vm, dtype=np.float64), 5)
    rows = arr.tolist()
    if not np.isfinite(arr).all():
        rows = [[v if math.isfinite(v) else None for v in row] for row in rows]
    return rows
