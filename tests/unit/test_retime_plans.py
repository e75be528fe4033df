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


def _run_folder(path, seed: int, steps: int):
    path.mkdir(parents=True)
    (path / "metrics.json").write_text(json.dumps({
        "scenario": "scenario1", "method": "crover", "n_robots": 25, "alpha": 0.05,
        "kappa": 5.0, "seed": seed}))
    state = {"weights": [0.5, 0.5], "means": [[1, 2], [3, 4]],
             "covariances": [[[1, 0], [0, 1]]] * 2}
    (path / "plan.json").write_text(json.dumps({"macro_steps": [
        {"state": state, "optigmm": {"time_s": 0.1 * k, "iterations": k}}
        for k in range(steps)]}))
    return path


def test_retime_runs_times_the_solve_alone_and_keeps_its_record_keys(tmp_path, monkeypatch):
    """retime_runs hands its runs to retime_records with optigmm_time, one record per
    folder (two sweeps' copies of one spec stay two), in the script's record keys; a run
    retime_records left out stops it with the run's name."""
    import scripts.retime_plans as rp
    from crover_opt.reproduce import retime as rt

    calls = {}

    def fake(records, rounds, *, timed):
        calls.update(rounds=rounds, timed=timed, ids=[r.run_id for r in records])
        return {r.run_id: {"code_commit": "0123456789abcdef", "rounds": rounds,
                           "in_run_optigmm_s": [0.5] * len(r.plans()),
                           "planning_s": [0.25] * len(r.plans()),
                           "iterations": [3] * len(r.plans())}
                for r in records if r.folder.name != "empty"}

    monkeypatch.setattr(rp, "retime_records", fake)
    a = _run_folder(tmp_path / "one" / "scenario1-crover-n25", 0, steps=2)
    b = _run_folder(tmp_path / "two" / "scenario1-crover-n25", 0, steps=3)
    out = rp.retime_runs([a, b, a], repeats=4)
    assert calls["timed"] is rt.optigmm_time and calls["rounds"] == 4
    assert len(calls["ids"]) == 2                        # a given twice: once
    assert [len(r["in_run_s"]) for r in out] == [2, 3]
    first = out[0]
    assert first == {"run": "scenario1-crover-n25", "commit": "0123456", "n_robots": 25,
                     "in_run_s": [0.5, 0.5], "in_run_iterations": [0, 1],
                     "components": [2, 2], "retimed_median_s": [0.25, 0.25],
                     "retimed_iterations": [3, 3], "rounds": 4}
    empty = _run_folder(tmp_path / "empty", 1, steps=0)
    with pytest.raises(ValueError, match="not re-timed: empty"):
        rp.retime_runs([a, empty], repeats=1)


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
