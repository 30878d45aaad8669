"""Small statistics for results tables: Wilson score intervals for success rates, mean ± std over seeds."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

Z95 = 1.959963984540054
"""Two-sided 95 % normal quantile."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval (default 95 %) for ``successes`` of ``n`` Bernoulli trials, as rates in [0, 1].

    Unlike the normal approximation it stays inside [0, 1] and is not degenerate at 0 or n successes
    (Wilson 1927; Brown, Cai & DasGupta 2001 recommend it for small n). No trials: ``(0, 1)``, nothing known."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if n == 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, {n}], got {successes}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # exact at the ends (the formula gives 0 and 1 there; floating point can miss them by an ulp)
    return (0.0 if successes == 0 else max(0.0, centre - half)), (1.0 if successes == n else min(1.0, centre + half))


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and population std (0 for one value) — the paper's "mean ± std over seeds"."""
    if not values:
        raise ValueError("mean_std needs at least one value")
    return statistics.fmean(values), statistics.pstdev(values) if len(values) > 1 else 0.0
