"""Statistics over seeds: means with Student-t 95% confidence intervals, first-crossing epochs,
and medians of first crossings when some seeds never cross.

Epochs to a threshold over seeds when some seeds never reach it: a run of K epochs that has not
reached the threshold is *censored*: its first crossing lies beyond the last epoch, or never
comes. Its value is unknown, so the mean over the seeds that did reach it describes a subset
chosen by the outcome (the slow seeds are left out), and a Student-t interval around it is
meaningless ("59.5 ± 108.0 (2/3 seeds)"). The median needs no value for the censored seeds, only
that they are later than every observed one: order the seeds with the censored ones last, and
the median is known whenever the middle seed (both middle seeds, for an even count) reached the
threshold. Otherwise only a bound is known: more than half the seeds were still below the
threshold after K epochs (``censored_median``).

Epochs are counted as ``first_epoch_reaching`` counts them: 0 is the first epoch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

def incomplete_beta(x: float, a: float, b: float) -> float:
    """I_x(a, b), the regularized incomplete beta function, for 0 <= x <= 1 and a, b > 0.

    I_x(a, b) = x^a (1 - x)^b / (a B(a, b)) * 1 / (1 + d_1 / (1 + d_2 / (1 + ...))), the continued
    fraction with d_{2m+1} = -(a + m)(a + b + m) x / ((a + 2m)(a + 2m + 1)) and
    d_{2m} = m (b - m) x / ((a + 2m - 1)(a + 2m)), evaluated from the front (Lentz's method). It
    converges quickly for x < (a + 1) / (a + b + 2); above, I_x(a, b) = 1 - I_{1-x}(b, a).
    """
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    if x > (a + 1.0) / (a + b + 2.0):
        return 1.0 - incomplete_beta(1.0 - x, b, a)
    log_front = a * math.log(x) + b * math.log1p(-x) - (math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)) - math.log(a)
    tiny = 1e-300  # keeps Lentz's ratios away from a division by zero
    c, d, fraction = tiny, 0.0, tiny  # 0 + 1 / (1 + d_1 / (1 + ...)), built term by term
    for k in range(2000):
        m = k // 2
        if k == 0:
            term = 1.0  # the leading 1
        elif k % 2:
            term = -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))
        else:
            term = m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m))
        d = 1.0 + term * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + term / c
        c = c if abs(c) > tiny else tiny
        fraction *= c * d
        if k and abs(c * d - 1.0) < 1e-15:
            break
    return math.exp(log_front) * fraction


def t_cdf(t: float, df: float) -> float:
    """P(T <= t) for Student's t with ``df`` degrees of freedom: 1 - I_{df/(df+t^2)}(df/2, 1/2) / 2 for t >= 0."""
    tail = 0.5 * incomplete_beta(df / (df + t * t), df / 2.0, 0.5)
    return 1.0 - tail if t >= 0 else tail


def t_quantile(p: float, df: float) -> float:
    """t_{p, df}: the t with P(T <= t) = p, for any df > 0 (no table, no normal approximation).

    ``t_cdf`` is increasing in t: bracket the root, then halve the bracket until it is as narrow
    as a float allows. t_{1-p} = -t_p.

    >>> round(t_quantile(0.975, 31), 6)
    2.039513
    """
    if not (0.0 < p < 1.0):
        raise ValueError(f"a probability p in (0, 1) was expected; got {p!r}")
    if not df > 0:
        raise ValueError(f"degrees of freedom df > 0 were expected; got {df!r}")
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    if p == 0.5:
        return 0.0
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def t_critical_95(df: int) -> float:
    """t_{0.975, df}: the half-width multiplier of a two-sided 95% interval (NaN for df < 1)."""
    if df < 1:
        return float("nan")
    return t_quantile(0.975, df)


def mean_ci(values, axis: int = 0) -> tuple:
    """Mean and half-width of the 95% confidence interval of the mean, along ``axis``.

    half-width = t_{0.975, n-1} * s / sqrt(n), s the sample standard deviation (ddof = 1).
    With one value the half-width is NaN (no spread to estimate).

    >>> mean_ci([1.0, 2.0, 3.0])
    (2.0, 2.484...)
    """
    x = np.asarray(values, dtype=np.float64)
    n = x.shape[axis]
    mean = x.mean(axis=axis)
    if n < 2:
        half = np.full_like(mean, np.nan)
    else:
        half = t_critical_95(n - 1) * x.std(axis=axis, ddof=1) / math.sqrt(n)
    if np.ndim(mean) == 0:
        return float(mean), float(half)
    return mean, half


def first_epoch_reaching(curve: Sequence[float], threshold: float, window: int = 1) -> Optional[int]:
    """First epoch whose ``window``-epoch trailing mean is >= threshold; None if never."""
    c = np.asarray(curve, dtype=np.float64)
    if window > 1:
        c = np.convolve(c, np.ones(window) / window, mode="full")[: len(c)]
        c[: window - 1] = -np.inf  # not enough epochs yet for a full window
    hits = np.flatnonzero(c >= threshold)
    return int(hits[0]) if hits.size else None


def rate_ci(values, axis: int = 0) -> tuple:
    """(mean, low, high): the 95% Student-t interval of a mean rate over seeds, clipped to [0, 1].

    A rate (a share of episodes, a route completion) cannot leave [0, 1]; a t interval around the
    mean of a few seeds' rates can ("0.42 ± 1.10"). The interval is the t interval over seeds
    (each seed's rate one observation: the episodes of one seed share its policy, so they are not
    independent trials), with its ends clipped to [0, 1].

    >>> rate_ci([0.0, 1.0, 0.25])
    (0.41666..., 0.0, 1.0)
    """
    mean, half = mean_ci(values, axis)
    low, high = np.clip(mean - half, 0.0, 1.0), np.clip(mean + half, 0.0, 1.0)
    if np.ndim(mean) == 0:
        return float(mean), float(low), float(high)
    return mean, low, high


def format_rate(mean: float, low: float, high: float, digits: int = 2) -> str:
    """A rate and its clipped interval: ``0.42 [0.00, 1.00]`` (no interval: the mean alone)."""
    if mean is None or not np.isfinite(mean):
        return "n/a"
    if low is None or high is None or not (np.isfinite(low) and np.isfinite(high)):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def intervals_separate(a: tuple, b: tuple) -> bool:
    """True when two (mean, half-width) 95% intervals do not overlap."""
    (ma, ha), (mb, hb) = a, b
    if not (np.isfinite(ha) and np.isfinite(hb)):
        return False
    return ma + ha < mb - hb or mb + hb < ma - ha


def format_ci(mean: Optional[float], half: Optional[float], digits: int = 3) -> str:
    """"mean ± half"; "n/a" for no mean, and the mean alone for no half-width (None as NaN: JSON's null)."""
    if mean is None or not np.isfinite(mean):
        return "n/a"
    if half is None or not np.isfinite(half):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


# --------------------------------------------------------------------------- censored first crossings
@dataclass(frozen=True)
class CensoredMedian:
    """The median first-crossing epoch over seeds, and what it rests on."""

    median: Optional[float]  # None when the middle seed(s) had not reached the threshold
    reached: int  # seeds that reached the threshold within the run
    seeds: int  # seeds in all
    epochs: int  # K: epochs each run had (a censored seed's crossing is > K - 1)
    per_seed: tuple  # first-crossing epoch per seed, None where not reached

    def __str__(self) -> str:
        return format_censored(self)


def median_with_censored(per_seed: Sequence[Optional[float]]) -> Optional[float]:
    """The median over seeds, a seed that never crossed (None) counted as later than every other;
    None when a middle seed is censored (only a bound is known then). Any unit: epochs, env steps,
    expert labels.

    >>> median_with_censored([1000, None, 3000])
    3000.0
    >>> median_with_censored([1000, 2000, None, None]) is None
    True
    """
    median = float(np.median([np.inf if v is None else float(v) for v in per_seed]))
    return median if np.isfinite(median) else None


def censored_median(per_seed: Sequence[Optional[int]], epochs: int) -> CensoredMedian:
    """The median of first-crossing epochs, seeds that never crossed counted as later than all.

    Args:
        per_seed: the first epoch (0-based) that reached the threshold, per seed; None if never.
        epochs: K, the epochs every run had.

    >>> censored_median([12, None, 30], 75).median
    30.0
    >>> censored_median([12, None, None], 75).median is None
    True
    """
    values = list(per_seed)
    if not values:
        raise ValueError("per_seed must hold at least one seed")
    if isinstance(epochs, bool) or not isinstance(epochs, (int, np.integer)) or epochs < 1:
        raise ValueError(f"epochs must be an integer >= 1; got {epochs!r}")
    for v in values:
        if v is not None and not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 0 <= v < epochs):
            raise ValueError(f"each first-crossing epoch must be None or an integer in [0, {epochs - 1}]; got {v!r}")
    reached = sum(v is not None for v in values)
    return CensoredMedian(median_with_censored(values), reached, len(values), int(epochs),
                          tuple(None if v is None else int(v) for v in values))


def format_censored(c: CensoredMedian) -> str:
    """One line, e.g. ``median 30 (2/3 seeds reached it; per seed: 12, > 74, 30)``."""
    per_seed = ", ".join(f"> {c.epochs - 1}" if v is None else str(v) for v in c.per_seed)
    counts = f"{c.reached}/{c.seeds} seeds reached it within {c.epochs} epochs; per seed: {per_seed}"
    if c.median is None:
        return f"median not reached ({counts})"
    return f"median {c.median:g} ({counts})"


