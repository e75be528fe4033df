"""Seed studies: two settings compared on the same start positions, seed by seed.

A cell of the reproduction has three seeds, too few to tell an effect of a few centimetres
from the spread the start positions make.  The seed studies (``results/alpha_seeds/``,
``results/kappa_seeds/``) run more seeds at both settings and compare the paired
differences with :func:`paired`.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

__all__ = ["paired", "paired_row", "p_text", "write_seed_table", "stale_sentence"]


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


def p_text(value: float) -> str:
    """A p-value to two decimals, or "< 0.01"."""
    return "< 0.01" if value < 0.005 else f"{value:.2f}"


def paired_row(label: str, first, second, digits: int) -> str:
    """One Markdown row comparing two settings over the same seeds: ``label``, each
    setting's mean, the mean difference ``first - second`` with its 95 % t interval, the
    seeds where ``first`` is larger, and the sign and Wilcoxon p-values (:func:`paired`)."""
    first, second = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    p = paired(first - second)
    return (f"| {label} | {first.mean():.{digits}f} | {second.mean():.{digits}f} | "
            f"{p['mean']:+.{digits}f} [{p['lo']:+.{digits}f}, {p['hi']:+.{digits}f}] | "
            f"{p['positive']} of {p['n']} | {p_text(p['sign_p'])} | "
            f"{p_text(p['wilcoxon_p'])} |")


def write_seed_table(path: Path, rows: list[dict]) -> None:
    """A seed study's rows (one per seed) as CSV; per-robot arrays (keys ending in
    ``_clearances``) are left out."""
    columns = [c for c in rows[0] if not c.endswith("_clearances")]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def stale_sentence(stale: list[str]) -> str:
    """The sentence a seed study's table gives on its runs' provenance: which runs are stale
    (each named with why, from :func:`crover_opt.reproduce.provenance.staleness`), or that
    none is."""
    if stale:
        return f"Stale runs (made by run code that differs from HEAD's): {'; '.join(stale)}."
    return "Every run was made by the run code at HEAD (none stale)."
