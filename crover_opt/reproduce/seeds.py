"""Seed studies: two settings compared on the same start positions, seed by seed.

A cell of the reproduction has three seeds, too few to tell an effect of a few centimetres
from the spread the start positions make.  The seed studies (``results/alpha_seeds/``,
``results/kappa_seeds/``) run more seeds at both settings and compare the paired
differences with :func:`paired`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["paired"]


def paired(diff) -> dict:
    """Paired differences (one per seed): their mean with a 95 % t interval, how many are
    positive, and the two-sided p-values of the sign test (zeros left out) and of
    Wilcoxon's signed-rank test.

    Returns ``{"n", "mean", "lo", "hi", "positive", "sign_p", "wilcoxon_p"}``; the interval
    is NaN for fewer than two seeds, the p-values when every difference is zero.
    """
    from scipy import stats

    diff = np.asarray(diff, dtype=float)
    n = diff.size
    mean = float(diff.mean()) if n else math.nan
    sd = float(diff.std(ddof=1)) if n > 1 else math.nan
    half = float(stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n)) if n > 1 else math.nan
    positive = int((diff > 0).sum())
    nonzero = int((diff != 0).sum())
    sign_p = float(stats.binomtest(positive, nonzero, 0.5).pvalue) if nonzero else math.nan
    wilcoxon_p = float(stats.wilcoxon(diff).pvalue) if nonzero else math.nan
    return {"n": n, "mean": mean, "lo": mean - half, "hi": mean + half, "positive": positive,
            "sign_p": sign_p, "wilcoxon_p": wilcoxon_p}
