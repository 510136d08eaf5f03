"""Binomial success rates with their 95% Wilson interval: the one helper that `eval sim`, the
studies and the results tables share, so every reported rate carries its sample count and interval.

The Wilson score interval is used rather than the normal approximation p +- 1.96 sqrt(p(1-p)/n)
because at the episode counts of the embedded benchmark (5-50 per task) and rates near 0 or 1 the
normal interval collapses to zero width (3/3 gives [1, 1]) or leaves [0, 1]; Wilson stays inside
[0, 1] and is wide where the data are thin.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

Z95 = 1.959963984540054  # two-sided 95% normal quantile


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """(low, high) of the Wilson score interval for `successes` out of `n` trials; (0, 1) for n = 0."""
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    # Clamp rounding noise: at p = 0 the low end is exactly 0 (and 1 at p = 1).
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def rate_summary(outcomes: Iterable[bool], digits: int = 4) -> dict:
    """{"success", "successes", "episodes", "ci95": [low, high]} for a list of 0/1 outcomes."""
    values = [bool(v) for v in outcomes]
    n, k = len(values), sum(values)
    low, high = wilson_interval(k, n)
    return {
        "success": round(k / n, digits) if n else 0.0,
        "successes": k,
        "episodes": n,
        "ci95": [round(low, digits), round(high, digits)],
    }


def format_rate(successes: int, n: int) -> str:
    """'0.70 [0.40, 0.89] (7/10)': the cell format of the results tables."""
    low, high = wilson_interval(successes, n)
    p = successes / n if n else 0.0
    return f"{p:.2f} [{low:.2f}, {high:.2f}] ({successes}/{n})"
