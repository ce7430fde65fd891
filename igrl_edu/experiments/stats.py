"""Statistics over seeds: means with Student-t 95% confidence intervals, first-crossing epochs."""
from __future__ import annotations

import math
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
