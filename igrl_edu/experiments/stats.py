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

# Two-sided 95% Student-t critical values t_{0.975, df} for df = 1..30 (beyond: ~normal).
_T975 = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
]


def t_critical_95(df: int) -> float:
    """t_{0.975, df}: the half-width multiplier of a two-sided 95% interval."""
    if df < 1:
        return float("nan")
    return _T975[df - 1] if df <= len(_T975) else 1.96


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


def format_ci(mean: float, half: float, digits: int = 3) -> str:
    if not np.isfinite(mean):
        return "n/a"
    if not np.isfinite(half):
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


