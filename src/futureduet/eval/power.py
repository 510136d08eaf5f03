"""How many training seeds or evaluation episodes would separate an observed difference.

Planning figures for the next run, not results: each takes the difference and spread measured so
far as if they were the truth, and finds the smallest sample whose 95% interval would then exclude
0. With few seeds the measured sd is itself noisy, so read a figure as "about this many", and run
more where the figure is at the edge.

* `seeds_to_separate_welch`: n training seeds per model (the same n for both) at which Welch's t
  interval of `eval compare`'s `over_seeds` (independent seeds per model) would exclude 0, with the
  Welch-Satterthwaite degrees of freedom that n would give.
* `seeds_to_separate_paired`: n seeds at which the one-sample t interval of the per-seed
  differences (a study's `ci95_over_seeds`: every arm ran every seed) would exclude 0.
* `episodes_to_separate`: evaluation episodes per model (over all tasks) at which a
  normal-approximation interval for the difference of mean success over tasks would exclude 0;
  the Newcombe interval `eval compare` reports is close to it away from rates of 0 and 1.
"""

from __future__ import annotations

import math

MAX_SEEDS = 100  # beyond this a figure says "more than 100": no study here runs that many
TIE = 1e-12  # equal success counts can differ by ~1e-17 in floating point: a tie, not a difference


def seeds_to_separate_welch(diff: float, sd_a: float, sd_b: float, max_seeds: int = MAX_SEEDS) -> int | None:
    """Smallest n in [2, max_seeds] whose Welch interval at this diff and these seed sds excludes 0;
    None if none does (or diff is 0). Zero spread in both models separates any non-zero diff at 2."""
    from scipy.stats import t

    if abs(diff) < TIE:
        return None
    va, vb = sd_a**2, sd_b**2
    if va + vb == 0:
        return 2
    for n in range(2, max_seeds + 1):
        df = (va + vb) ** 2 * (n - 1) / (va**2 + vb**2)
        if t.ppf(0.975, df) * math.sqrt((va + vb) / n) < abs(diff):
            return n
    return None


def seeds_to_separate_paired(diff: float, sd: float, max_seeds: int = MAX_SEEDS) -> int | None:
    """Smallest n in [2, max_seeds] whose one-sample t interval of the mean per-seed difference
    excludes 0 at this mean and sd; None if none does (or diff is 0)."""
    from scipy.stats import t

    if abs(diff) < TIE:
        return None
    if sd == 0:
        return 2
    for n in range(2, max_seeds + 1):
        if t.ppf(0.975, n - 1) * sd / math.sqrt(n) < abs(diff):
            return n
    return None


def episodes_to_separate(rates_a: list[float], rates_b: list[float]) -> int | None:
    """Episodes per model, over all tasks (the same count per task), for a normal-approximation 95%
    interval of the mean-over-tasks difference to exclude 0, at these per-task success rates; None
    if the means are equal. With T tasks and N episodes per model, the variance of the difference is
    sum_t (p_a,t (1 - p_a,t) + p_b,t (1 - p_b,t)) / (T N): the per-task combination `eval compare`
    uses, tighter than pooling the rates. No variance left to beat (every rate 0 or 1): one episode
    per task."""
    if len(rates_a) != len(rates_b) or not rates_a:
        raise ValueError(f"need the same non-zero number of tasks per model, got {len(rates_a)} and {len(rates_b)}")
    for p in (*rates_a, *rates_b):
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"success rates must be in [0, 1], got {p}")
    tasks = len(rates_a)
    d = (sum(rates_a) - sum(rates_b)) / tasks
    if abs(d) < TIE:
        return None
    var = sum(p * (1 - p) for p in (*rates_a, *rates_b)) / tasks
    return max(tasks, tasks * math.ceil(var * (1.959964 / d) ** 2 / tasks))
