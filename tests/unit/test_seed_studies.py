"""The seed studies' paired statistics (crover_opt.reproduce.seeds) against references
computed here independently: a t table, and the sign and signed-rank tests by enumeration."""

import itertools
import math

import numpy as np
import pytest

from crover_opt.reproduce.seeds import (
    p_text,
    paired,
    paired_row,
    stale_sentence,
    write_seed_table,
)


def test_mean_and_t_interval_match_the_closed_form():
    diff = [1.0, 2.0, 3.0, 4.0]
    out = paired(diff)
    sd = math.sqrt(sum((d - 2.5) ** 2 for d in diff) / 3)
    half = 3.182446305284263 * sd / 2          # t(0.975, 3 degrees of freedom), from a table
    assert out["n"] == 4 and out["mean"] == pytest.approx(2.5)
    assert out["lo"] == pytest.approx(2.5 - half, rel=1e-12)
    assert out["hi"] == pytest.approx(2.5 + half, rel=1e-12)
    assert out["positive"] == 4


def _sign_p(positive: int, nonzero: int) -> float:
    tail = min(positive, nonzero - positive)
    return min(1.0, 2 * sum(math.comb(nonzero, i) for i in range(tail + 1)) / 2 ** nonzero)


def _signed_rank_p(diff) -> float:
    """Exact two-sided p of Wilcoxon's test (no ties, no zeros): every sign pattern of the
    ranks is equally likely under the null; count those at least as extreme."""
    ranks = np.argsort(np.argsort(np.abs(diff))) + 1
    total = ranks.sum()
    observed = ranks[np.asarray(diff) > 0].sum()
    extreme = min(observed, total - observed)
    hits = 0
    for signs in itertools.product((0, 1), repeat=len(diff)):
        w = int(np.dot(signs, ranks))
        hits += min(w, total - w) <= extreme
    return hits / 2 ** len(diff)


@pytest.mark.parametrize("diff", [
    [0.3, -0.1, 0.25, 0.4, -0.05, 0.6, 0.11, 0.9],
    [-0.2, -0.35, 0.01, -0.7, -0.45, -0.12, 0.08, -0.9, -0.33],
])
def test_sign_and_signed_rank_tests_match_enumeration(diff):
    out = paired(diff)
    positive = sum(d > 0 for d in diff)
    assert out["positive"] == positive
    assert out["sign_p"] == pytest.approx(_sign_p(positive, len(diff)), rel=1e-12)
    assert out["wilcoxon_p"] == pytest.approx(_signed_rank_p(diff), rel=1e-9)


def test_zero_differences_leave_the_sign_test_and_give_nan_when_all_zero():
    out = paired([0.0, 0.2, 0.0, 0.5, -0.1])
    assert out["positive"] == 2
    assert out["sign_p"] == pytest.approx(_sign_p(2, 3))
    flat = paired([0.0, 0.0, 0.0])
    assert flat["mean"] == 0.0 and math.isnan(flat["sign_p"]) and math.isnan(flat["wilcoxon_p"])
    one = paired([0.4])
    assert one["mean"] == pytest.approx(0.4) and math.isnan(one["lo"]) and math.isnan(one["hi"])


def test_p_text_rounds_and_floors():
    assert p_text(0.0049) == "< 0.01"
    assert p_text(0.005) == "0.01"
    assert p_text(0.731) == "0.73"


def test_paired_row_reports_the_means_and_the_paired_statistics():
    first = [0.30, 0.12, 0.50, 0.41, 0.22]
    second = [0.10, 0.15, 0.20, 0.40, 0.02]
    cells = [c.strip() for c in paired_row("x (m)", first, second, 3).strip("|").split("|")]
    ref = paired(np.subtract(first, second))
    assert cells[0] == "x (m)"
    assert cells[1] == f"{np.mean(first):.3f}" and cells[2] == f"{np.mean(second):.3f}"
    assert cells[3] == f"{ref['mean']:+.3f} [{ref['lo']:+.3f}, {ref['hi']:+.3f}]"
    assert cells[4] == "4 of 5"
    assert cells[5] == p_text(ref["sign_p"]) and cells[6] == p_text(ref["wilcoxon_p"])


def test_seed_table_keeps_the_scalars_and_leaves_the_per_robot_arrays(tmp_path):
    import csv

    rows = [{"seed": "file", "k5_median_m": 0.16, "k5_clearances": np.zeros(3)},
            {"seed": 3, "k5_median_m": 0.18, "k5_clearances": np.ones(3)}]
    write_seed_table(tmp_path / "t.csv", rows)
    with open(tmp_path / "t.csv", newline="") as f:
        read = list(csv.DictReader(f))
    assert read == [{"seed": "file", "k5_median_m": "0.16"}, {"seed": "3", "k5_median_m": "0.18"}]


def test_stale_sentence_names_each_stale_run_or_says_none():
    assert stale_sentence([]) == "Every run was made by the run code at HEAD (none stale)."
    text = stale_sentence(["3 at kappa 5 (made at abc1234)", "4 at kappa 10 (unknown commit)"])
    assert text == ("Stale runs (made by run code that differs from HEAD's): 3 at kappa 5 "
                    "(made at abc1234); 4 at kappa 10 (unknown commit).")
