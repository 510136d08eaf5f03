"""Planning figures (eval/power.py): the sample sizes at which a measured difference would separate."""

import statistics

import pytest

from futureduet.eval.compare import newcombe_diff, welch_seed_diff
from futureduet.eval.power import episodes_to_separate, seeds_to_separate_paired, seeds_to_separate_welch


def _seeds(mean: float, sd: float, n: int) -> list[float]:
    """n values with exactly this mean and sample sd."""
    z = [i - (n - 1) / 2 for i in range(n)]
    scale = sd / statistics.stdev(z)
    return [mean + scale * v for v in z]


@pytest.mark.parametrize("diff, sd_a, sd_b", [(0.062, 0.041, 0.025), (0.03, 0.02, 0.02), (0.1, 0.08, 0.01)])
def test_welch_seeds_are_where_scipys_welch_interval_first_excludes_zero(diff, sd_a, sd_b):
    n = seeds_to_separate_welch(diff, sd_a, sd_b)
    assert n is not None and n >= 2
    at = welch_seed_diff(_seeds(0.5 + diff, sd_a, n), _seeds(0.5, sd_b, n))
    assert at["mean_diff"] == pytest.approx(diff) and at["separated"]
    if n > 2:
        assert not welch_seed_diff(_seeds(0.5 + diff, sd_a, n - 1), _seeds(0.5, sd_b, n - 1))["separated"]


def test_welch_seeds_edges():
    assert seeds_to_separate_welch(0.0, 0.1, 0.1) is None  # no difference: no sample separates it
    assert seeds_to_separate_welch(0.01, 0.0, 0.0) == 2  # no spread at all
    assert seeds_to_separate_welch(0.001, 0.2, 0.2) is None  # beyond MAX_SEEDS
    assert seeds_to_separate_welch(-0.062, 0.041, 0.025) == seeds_to_separate_welch(0.062, 0.041, 0.025)


def test_paired_seeds_match_the_t_table():
    # d = sd: t(0.975, 5) / sqrt(6) = 2.571 / 2.449 > 1, t(0.975, 6) / sqrt(7) = 2.447 / 2.646 < 1.
    assert seeds_to_separate_paired(1.0, 1.0) == 7
    assert seeds_to_separate_paired(0.0, 1.0) is None and seeds_to_separate_paired(0.5, 0.0) == 2


def test_episodes_match_the_normal_formula_and_bracket_newcombe():
    # One task, 0.6 against 0.4: (0.24 + 0.24) (1.96 / 0.2)^2 = 46.1 -> 47.
    assert episodes_to_separate([0.6], [0.4]) == 47
    assert newcombe_diff(30, 50, 20, 50)[1] > 0 and newcombe_diff(24, 40, 16, 40)[1] < 0  # 50 separates, 40 not
    # Per-task rates give fewer episodes than their pooled means would (tasks at 0 or 1 add no variance).
    assert episodes_to_separate([1.0, 0.2], [1.0, 0.0]) < episodes_to_separate([0.6], [0.5])
    assert episodes_to_separate([0.5, 0.5], [0.5, 0.5]) is None
    assert episodes_to_separate([1.0, 1.0], [0.0, 0.0]) == 2  # one per task: nothing to beat
    with pytest.raises(ValueError, match="same non-zero number"):
        episodes_to_separate([0.5], [0.5, 0.4])
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        episodes_to_separate([1.5], [0.5])


def test_a_floating_point_tie_is_no_difference():
    # 0.3 + 0.6 - 0.9 is ~1e-16, not 0: a tie all the same, not a difference needing 10^30 episodes.
    assert episodes_to_separate([0.3, 0.6], [0.9, 0.0]) is None
    assert seeds_to_separate_welch(0.3 + 0.6 - 0.9, 0.1, 0.1) is None
    assert seeds_to_separate_paired(1e-17, 0.1) is None
