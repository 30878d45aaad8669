"""The value-map encoder of the REST answers (``hide.server.respond.value_map_json``): a compiled writer that
releases the GIL, checked number for number against ``json`` on random maps, including the values it must
not get wrong (non-finite, zeros, whole numbers, tiny and large magnitudes, the fallback above its limit)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hide.server.respond import FIXED5_LIMIT, value_map_json


def _reference(a: np.ndarray) -> list[list[float | None]]:
    return [[float(v) if np.isfinite(v) else None for v in row] for row in np.round(a, 5)]


@pytest.mark.parametrize("scale", [1.0, 1e-4, 1e-6, 3.0, 1e5, 1e11, 1e13])
def test_reads_back_as_the_rounded_map(scale: float) -> None:
    rng = np.random.default_rng(int(scale * 7) % 1000)
    for _ in range(40):
        h, w = (int(x) for x in rng.integers(1, 30, 2))
        a = (rng.random((h, w)) - 0.8) * scale
        for value, share in ((np.nan, 0.05), (-np.inf, 0.02), (np.inf, 0.02), (0.0, 0.05), (-0.0, 0.05),
                             (-1.0, 0.05), (-0.5, 0.03), (-0.000015, 0.03), (0.999995, 0.02)):
            a[rng.random((h, w)) < share] = value
        text = value_map_json(a)
        assert json.loads(text) == _reference(a)
        assert b"NaN" not in text and b"Infinity" not in text


def test_big_values_take_the_json_path_and_empty_maps_work() -> None:
    a = np.array([[FIXED5_LIMIT * 2, -1.25], [np.nan, 3.0]])
    assert json.loads(value_map_json(a)) == _reference(a)
    assert json.loads(value_map_json(np.zeros((0, 0)))) == []
    assert json.loads(value_map_json(np.full((2, 3), np.nan))) == [[None] * 3] * 2


def test_the_encoder_is_compiled_to_release_the_gil() -> None:
    """The point of the compiled encoder: a worker thread writing a 512×512 map does not hold the GIL (the load
    test measures what that buys, ``bench/bench_server.py``; a timing check here would be flaky on 2 cores)."""
    from hide.server.respond import _fixed5_rows

    assert _fixed5_rows.targetoptions.get("nogil") is True
