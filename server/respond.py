"""Response helpers shared by the routers: JSON bytes and the finite-number check on every output."""

from __future__ import annotations

import json
import math
from typing import Any

import numba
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


FIXED5_LIMIT = 1e12
"""Magnitude below which :func:`value_map_json` writes numbers with its compiled encoder (value maps lie in
[−1, 0]; anything larger takes the ``json`` path)."""


@numba.njit(cache=True, nogil=True)
def _fixed5_rows(arr: np.ndarray, out: np.ndarray) -> int:  # pragma: no cover - compiled
    """Write ``arr`` (H, W) as JSON rows of numbers rounded to 5 decimals into ``out`` (uint8); return the length.

    ``q = round(v·1e5)`` is written as ``[-]q // 1e5 . (q % 1e5 without trailing zeros, at least one digit)``,
    the decimal that ``np.round(v, 5)`` is the nearest double to, so a JSON parser reads the same value back.
    Not finite: ``null``. Runs without the GIL (``nogil``): a worker thread encoding a 512×512 map no
    longer holds up the event loop and the other workers, as ``json.dumps`` did (most of the GIL time of a
    heavy ``/v1/plan_path`` in the load test's hostile mix).
    """
    h, w = arr.shape
    digits = np.empty(20, np.uint8)
    n = 0
    out[n] = 91  # [
    n += 1
    for i in range(h):
        if i:
            out[n] = 44  # ,
            n += 1
        out[n] = 91
        n += 1
        for j in range(w):
            if j:
                out[n] = 44
                n += 1
            v = arr[i, j]
            if not np.isfinite(v):
                for c in (110, 117, 108, 108):  # null
                    out[n] = c
                    n += 1
                continue
            q = np.int64(np.round(v * 1e5))
            if q < 0:
                out[n] = 45  # -
                n += 1
                q = -q
            ip, fp = q // 100000, q % 100000
            k = 0
            while True:
                digits[k] = 48 + ip % 10
                k += 1
                ip //= 10
                if ip == 0:
                    break
            while k:
                k -= 1
                out[n] = digits[k]
                n += 1
            out[n] = 46  # .
            n += 1
            if fp == 0:
                out[n] = 48
                n += 1
                continue
            last = 5
            while fp % 10 == 0:
                fp //= 10
                last -= 1
            for k in range(last - 1, -1, -1):
                digits[k] = 48 + fp % 10
                fp //= 10
            for k in range(last):
                out[n] = digits[k]
                n += 1
        out[n] = 93  # ]
        n += 1
    out[n] = 93
    n += 1
    return n


def value_map_json(vm: Any) -> bytes:
    """A value map as JSON rows (5 decimals; ``null`` where not finite — JSON has no infinities).

    Written by a compiled encoder that releases the GIL (:func:`_fixed5_rows`; ``json.dumps`` of a 512×512
    map is ~0.1 s with the GIL held). Maps with a magnitude of :data:`FIXED5_LIMIT` or more are encoded row
    by row with ``json`` instead (other threads run between rows).
    """
    raw = np.asarray(vm, dtype=np.float64)
    if raw.ndim == 2 and raw.size:
        finite = raw[np.isfinite(raw)]
        if not finite.size or float(np.abs(finite).max()) < FIXED5_LIMIT:
            out = np.empty(raw.size * 24 + 2 * raw.shape[0] + 2, np.uint8)
            return out[: _fixed5_rows(np.ascontiguousarray(raw), out)].tobytes()
    arr = np.round(raw, 5)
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
