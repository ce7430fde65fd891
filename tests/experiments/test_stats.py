"""Statistics over seeds by hand: means and 95% intervals, first crossings, medians with censored seeds."""
import math

import pytest

from igrl_edu.experiments.stats import (
    censored_median,
    first_epoch_reaching,
    format_censored,
    intervals_separate,
    mean_ci,
    t_critical_95,
    t_quantile,
)


def test_mean_ci_by_hand():
    # mean 2, s = 1, n = 3: half-width = t_{0.975,2} * 1 / sqrt(3) = 4.303 / 1.732 = 2.484
    m, h = mean_ci([1.0, 2.0, 3.0])
    assert m == 2.0 and h == pytest.approx(4.302653 / 3**0.5, rel=1e-6)
    assert first_epoch_reaching([0.1, 0.95, 0.2, 0.96, 0.97], 0.9) == 1
    assert first_epoch_reaching([0.1, 0.95, 0.2, 0.96, 0.97], 0.9, window=2) == 4
    assert first_epoch_reaching([0.1], 0.9) is None
    assert intervals_separate((1.0, 0.1), (2.0, 0.1)) and not intervals_separate((1.0, 0.6), (2.0, 0.6))


def test_t_quantile_in_closed_form_for_one_and_two_degrees_of_freedom():
    # df = 1 is the Cauchy distribution: F(t) = 1/2 + atan(t)/pi, so t_p = tan(pi (p - 1/2)).
    # df = 2: F(t) = 1/2 + t / (2 sqrt(2 + t^2)), so t_p = (2p - 1) sqrt(2 / (4 p (1 - p))):
    # p = 0.975: 0.95 * sqrt(2 / 0.0975) = 0.95 * 4.529108 = 4.302653.
    assert t_quantile(0.975, 1) == pytest.approx(math.tan(0.475 * math.pi), rel=1e-10)  # 12.706205
    assert t_quantile(0.975, 2) == pytest.approx(0.95 * math.sqrt(2 / 0.0975), rel=1e-10)
    assert t_quantile(0.9, 2) == pytest.approx(0.8 * math.sqrt(2 / 0.36), rel=1e-10)  # 1.885618
    assert t_quantile(0.5, 7) == 0.0
    assert t_quantile(0.025, 5) == pytest.approx(-t_quantile(0.975, 5), rel=1e-12)  # symmetric about 0


@pytest.mark.parametrize("df, published", [(3, 3.182446), (4, 2.776445), (10, 2.228139), (30, 2.042272),
                                           (31, 2.039513), (40, 2.021075), (99, 1.984217), (1000, 1.962339),
                                           (10**7, 1.959964)])
def test_t_critical_95_matches_published_values_past_30_degrees_of_freedom(df, published):
    # the old table stopped at df = 30 and used 1.96 beyond: 2-4 % too narrow from 31 to 99 seeds
    assert t_critical_95(df) == pytest.approx(published, abs=2e-6)


@pytest.mark.parametrize("p, df", [(0.0, 3), (1.0, 3), (0.5, 0), (0.5, -1), (float("nan"), 3)])
def test_t_quantile_refuses_what_has_no_quantile(p, df):
    with pytest.raises(ValueError, match="expected"):
        t_quantile(p, df)


def test_median_when_the_middle_seed_reached():
    # ordered 12, 30, (censored): the middle seed is 30
    c = censored_median([12, None, 30], 75)
    assert c.median == 30.0 and c.reached == 2 and c.seeds == 3 and c.per_seed == (12, None, 30)
    assert format_censored(c) == "median 30 (2/3 seeds reached it within 75 epochs; per seed: 12, > 74, 30)"


def test_median_unknown_when_a_middle_seed_is_censored():
    assert censored_median([12, None, None], 75).median is None
    assert str(censored_median([12, None, None], 75)).startswith("median not reached (1/3 seeds")
    # even count: both middle seeds are needed; 10, 20 | 30, censored -> (20 + 30) / 2
    assert censored_median([30, None, 10, 20], 50).median == 25.0
    assert censored_median([30, None, 10, None], 50).median is None


def test_no_censoring_is_the_ordinary_median():
    assert censored_median([0, 0, 0], 75).median == 0.0
    assert censored_median([5, 1, 9, 3, 7], 20).median == 5.0


@pytest.mark.parametrize("per_seed, epochs", [([], 10), ([10], 10), ([-1], 10), ([1.5], 10), ([True], 10), ([1], 0)])
def test_bad_input_is_refused(per_seed, epochs):
    with pytest.raises(ValueError):
        censored_median(per_seed, epochs)


def test_the_report_uses_the_censored_median_when_a_seed_never_reached():
    from igrl_edu.experiments.reporting import epochs_to_threshold_cell

    censored = {"per_seed": [68, 51, None], "reached": 2, "mean": 59.5, "ci95": 108.0}
    assert epochs_to_threshold_cell(censored, 75) == "median 68 (2/3 seeds reached it within 75 epochs; per seed: 68, 51, > 74)"
    every = {"per_seed": [20, 22, 24], "reached": 3, "mean": 22.0, "ci95": 4.97}
    assert epochs_to_threshold_cell(every, 75) == "22.0 ± 5.0 (3/3 seeds)"
