"""Response helpers shared by the routers: JSON bytes and the finite-number check on every output."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
from fastapi.responses import Response

from hide.server.errors import ApiError


def encode(data: Any) -> bytes:
    """JSON bytes (FastAPI's jsonable_encoder walk costs more than the planner on the hot path). Pool jobs
    encode in their worker thread: a value map of 512×512 pixels is ~0.1 s of encoding, off the event loop.

    ``allow_nan=False``: a non-finite number that slipped through would be a bug, never invalid JSON.
    """
    return json.dumps(data, allow_nan=False, separators=(",", ":")).encode()


def json_bytes(body: bytes, status: int = 200) -> Response:
    """A response of already encoded JSON."""
    return Response(body, status_code=status, media_type="application/json")


def dumps(data: Any, status: int = 200) -> Response:
    """``data`` as a JSON response (for small answers made on the event loop)."""
    return json_bytes(encode(data), status)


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


def value_map_json(vm: Any) -> bytes:
    """A value map as JSON rows (5 decimals; ``null`` where not finite — JSON has no infinities).

    Encoded row by row: ``json.dumps`` holds the GIL for the whole call, and one call over a 512×512 map
    (~0.1 s) would stall the event loop (``/healthz``) for as long; between rows other threads run.
    """
    arr = np.round(np.asarray(vm, dtype=np.float64), 5)
    parts = []
    for row in arr:
        values = row.tolist()
        if not np.isfinite(row).all():
            values = [v if math.isfinite(v) else None for v in values]
        parts.append(json.dumps(values, allow_nan=False, separators=(",", ":")))
    return ("[" + ",".join(parts) + "]").encode()


def encode_with(data: dict[str, Any], extra: dict[str, bytes]) -> bytes:
    """:func:`encode` of ``data`` with already encoded JSON values ``extra`` added as further keys."""
    head = encode(data)
    if not extra:
        return head
    tail = b",".join(json.dumps(k).encode() + b":" + v for k, v in extra.items())
    return head[:-1] + (b"," if data else b"") + tail + b"}"
