"""What every experiment's report shares: statistics as JSON, CIs as text, comparisons, figures.

An experiment's ``summarise`` turns per-seed values into ``stat`` dicts (mean, 95% CI, the values
per seed; NaN and inf become None, which JSON can hold); its ``section`` writes them as text
(``format_ci`` of ``pair(stat)``) and compares two methods with ``compare``, which claims a
difference only when the 95% intervals over seeds do not overlap. Its figures draw learning
curves with ``band`` and are written with ``save_figure``.
"""
from __future__ import annotations

import os
import sys

import numpy as np

from igrl_edu.experiments.stats import censored_median, format_ci, format_rate, intervals_separate, mean_ci, rate_ci


# ---------------------------------------------------------------------------------------------
# summary.json
# ---------------------------------------------------------------------------------------------


def num(x):
    """``x`` as a float for JSON: None where it is NaN, infinite or already None (a NaN read back)."""
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def stat(values) -> dict:
    """Per-seed values as ``{"mean", "ci95" (the 95% half-width), "per_seed"}``."""
    m, h = mean_ci(values)
    return {"mean": num(m), "ci95": num(h), "per_seed": [num(v) for v in values]}


def rate_stat(values) -> dict:
    """A rate's per-seed values (shares of episodes, route completions) as ``stat`` does it, plus
    ``low`` and ``high``: the 95% interval clipped to [0, 1] (``stats.rate_ci``), which is what is printed."""
    _, low, high = rate_ci(values)
    return {**stat(values), "low": num(low), "high": num(high)}


def vec_stat(rows) -> dict:
    """Per-seed vectors (an action, a sigma per component) as ``stat`` does it, component by component."""
    m, h = mean_ci(np.asarray(rows, dtype=float), axis=0)
    return {"mean": [num(v) for v in m], "ci95": [num(v) for v in h], "per_seed": [[num(v) for v in r] for r in rows]}


# ---------------------------------------------------------------------------------------------
# report.md
# ---------------------------------------------------------------------------------------------


def pair(stat: dict) -> tuple:
    """A ``stat`` dict as (mean, half-width) for ``format_ci`` and ``intervals_separate`` (no CI: NaN)."""
    return (stat["mean"], float("nan") if stat["ci95"] is None else stat["ci95"])


def nan_for_none(values) -> list:
    """A list read back from JSON with its None (a NaN that was written) as NaN again."""
    return [float("nan") if v is None else v for v in values]


def text(stat: dict, digits: int = 3) -> str:
    """A ``stat`` dict as printed: a rate (``rate_stat``) as ``0.42 [0.00, 0.95]``, anything else as mean ± half-width."""
    if stat.get("mean") is None:
        return "n/a"
    if "low" in stat:
        return format_rate(stat["mean"], stat["low"], stat["high"], digits)
    return format_ci(*pair(stat), digits)


def compare(name_a: str, a: dict, name_b: str, b: dict, what: str, seeds: int, digits: int = 3) -> str:
    """One sentence comparing two ``stat`` dicts: which is higher when the 95% intervals do not overlap, else a tie."""
    pa, pb = pair(a), pair(b)
    if intervals_separate(pa, pb):
        (hi, shi), (lo, slo) = ((name_a, a), (name_b, b)) if pa[0] > pb[0] else ((name_b, b), (name_a, a))
        return (f"{hi} has the higher {what}: {text(shi, digits)} against {text(slo, digits)} for {lo} "
                "(the 95% intervals do not overlap).")
    return (f"the {what} of {name_a} ({text(a, digits)}) and {name_b} ({text(b, digits)}) cannot be "
            f"told apart with {seeds} seeds (the 95% intervals overlap).")


def epochs_to_threshold_cell(ett: dict, epochs: int) -> str:
    """Epochs to the threshold over seeds: mean ± 95% CI when every seed reached it; otherwise the
    median with the seeds that never did counted as later than all (``stats.censored_median``),
    with the counts and every seed's value: a mean over the seeds that reached it is biased."""
    if ett["reached"] == len(ett["per_seed"]):
        return f"{format_ci(ett['mean'], float('nan') if ett['ci95'] is None else ett['ci95'], 1)} ({ett['reached']}/{len(ett['per_seed'])} seeds)"
    return str(censored_median(ett["per_seed"], epochs))


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------


def pyplot():
    """matplotlib.pyplot, drawing off-screen in a fresh process (the CLI); a notebook keeps its backend."""
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def band(ax, curves, color, label, lo=-np.inf, hi=np.inf, x=None, marker=None, alpha=0.25):
    """Each seed's curve thin, their mean thick, the 95% CI of the mean as a band clipped to [lo, hi].

    ``curves``: (seeds, points); ``x``: the points' positions (default 0, 1, ...: epochs);
    ``alpha``: the band's opacity.
    """
    arr = np.asarray(curves, dtype=float)  # (seeds, points)
    x = np.arange(arr.shape[1]) if x is None else x
    mean, half = mean_ci(arr, axis=0)
    for c in arr:
        ax.plot(x, c, color=color, alpha=0.2, lw=0.7)
    ax.plot(x, mean, color=color, lw=2, marker=marker, ms=4, label=f"{label} (mean of {arr.shape[0]})")
    if arr.shape[0] > 1:
        ax.fill_between(x, np.maximum(mean - half, lo), np.minimum(mean + half, hi), color=color, alpha=alpha, lw=0)


def save_figure(fig, out_dir: str, name: str) -> str:
    """Write ``fig`` as ``out_dir/name`` (110 dpi); return the path."""
    path = os.path.join(out_dir, name)
    fig.savefig(path, dpi=110)
    return path
