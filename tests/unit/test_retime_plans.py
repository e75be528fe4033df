"""scripts/retime_plans.py: the summary's figures from hand-made records, and re-planning a
recorded run's states gives the run's own SCP iteration counts (the same problems)."""

from __future__ import annotations

import json
import re

import pytest

from scripts.retime_plans import retime, summary


def _record(run: str, n: int, in_run, again, k, iterations):
    return {"run": run, "commit": "abc1234", "n_robots": n, "in_run_s": in_run,
            "in_run_iterations": iterations, "components": k,
            "retimed_median_s": again, "retimed_iterations": iterations}


def test_summary_means_and_ratios():
    records = [
        _record("scenario1-crover-n25", 25, [0.02, 0.04], [0.01, 0.03], [2, 4], [2, 3]),
        _record("scenario1-crover-n25-s1", 25, [0.03, 0.03], [0.02, 0.02], [2, 2], [2, 2]),
        _record("scenario1-crover-n1000", 1000, [0.09, 0.09], [0.04, 0.04], [4, 4], [4, 2]),
    ]
    text = summary(records, repeats=3, command="x")
    # n25: in-run mean of run means (0.03 + 0.03) / 2 = 30 ms, re-timed (0.02 + 0.02) / 2;
    # iterations (2.5 + 2) / 2 = 2.25.
    assert "| scenario1 | 25 | 2 | 2.5 | 2.2 | 30.0 | 20.0 |" in text
    assert "| scenario1 | 1000 | 1 | 4.0 | 3.0 | 90.0 | 40.0 |" in text
    assert "scenario1: in-run 3.00, re-timed 2.00" in text
    # K = 2: per-iteration times 0.01/2, 0.02/2, 0.02/2 -> 8.3 ms; K = 4: 0.03/3, 0.04/4,
    # 0.04/2 -> 13.3 ms.
    assert re.search(r"\| 2 \| 3 \| 8\.3 \|", text)
    assert re.search(r"\| 4 \| 3 \| 13\.3 \|", text)
    assert "abc1234" in text


@pytest.mark.slow
def test_retime_replays_a_recorded_run(tmp_path):
    from crover_opt.cli import main

    out = tmp_path / "run"
    rc = main(["run", "scenario1", "--robots", "25", "--max-macro-steps", "3",
               "--out", str(out), "--quiet"])
    assert rc == 3                      # stopped early: a partial run (INTERFACE.md)
    rec = retime(out, repeats=1)
    plan = json.loads((out / "plan.json").read_text())
    assert rec["retimed_iterations"] == [s["optigmm"]["iterations"]
                                         for s in plan["macro_steps"]]
