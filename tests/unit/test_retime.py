"""crover_opt.reproduce.retime: the cache of re-timed runs (re-timed once; all of them
again, together, when one was made again) and the re-timed t_p per macro step."""

from __future__ import annotations

import json
import math

import pytest

from crover_opt.reproduce import retime as rt
from crover_opt.reproduce.records import RunRecord
from crover_opt.runspec import RunSpec


def _record(tmp_path, name: str, t_s: float) -> RunRecord:
    folder = tmp_path / name
    folder.mkdir(exist_ok=True)
    metrics = {"git_commit": "a" * 40, "t_s": t_s, "macro_steps": 4, "t_p_estimation_s": 0.2}
    return RunRecord(RunSpec("scenario1", robots=25, seed=int(t_s)), metrics, folder=folder)


@pytest.fixture
def calls(monkeypatch):
    made, code = [], {"commit": "c" * 40}

    def fake(records, rounds=rt.ROUNDS, *, progress=False):
        made.append(sorted(r.run_id for r in records))
        return {r.run_id: {"run": rt._identity(r, code["commit"]),
                           "planning_s": [0.1, 0.2, 0.3, 0.4]} for r in records}

    monkeypatch.setattr(rt, "retime_records", fake)
    monkeypatch.setattr("crover_opt.reproduce.provenance.last_code_commit",
                        lambda: code["commit"])
    return made, code


def test_runs_are_re_timed_once_and_all_again_when_one_is_made_again(tmp_path, calls):
    calls, code = calls
    a, b = _record(tmp_path, "a", 1.0), _record(tmp_path, "b", 2.0)
    path = tmp_path / rt.RETIMED_FILE
    first = rt.load_or_retime(tmp_path, [a, b])
    assert calls == [sorted([a.run_id, b.run_id])]
    assert json.loads(path.read_text()) == first
    written = path.stat().st_mtime_ns
    assert rt.load_or_retime(tmp_path, [a, b]) == first and len(calls) == 1
    assert path.stat().st_mtime_ns == written            # unchanged: not rewritten
    again = _record(tmp_path, "b", 2.0)
    again.metrics["t_s"] = 3.0                         # the same run id, made again
    # One run made again: every run re-timed again, in one sitting (the sizes a claim
    # compares are timed on the same day of the machine).
    rt.load_or_retime(tmp_path, [a, again])
    assert calls[-1] == sorted([a.run_id, again.run_id])
    again.metrics["git_commit"] = "b" * 40             # made again by other code
    rt.load_or_retime(tmp_path, [a, again])
    assert calls[-1] == sorted([a.run_id, again.run_id]) and len(calls) == 3
    rt.load_or_retime(tmp_path, [a, again])            # nothing new: nothing timed
    assert len(calls) == 3
    kept = rt.load_or_retime(tmp_path, [a])            # b left the grid: dropped
    assert set(kept) == {a.run_id}
    assert set(json.loads(path.read_text())) == {a.run_id}
    code["commit"] = "d" * 40                          # the run code changed: all again
    rt.load_or_retime(tmp_path, [a])
    assert calls[-1] == [a.run_id]


def test_without_compute_the_current_records_are_read_and_nothing_timed(tmp_path, calls):
    calls, _ = calls
    a, b = _record(tmp_path, "a", 1.0), _record(tmp_path, "b", 2.0)
    assert rt.load_or_retime(tmp_path, [a], compute=False) == {}
    assert calls == [] and not (tmp_path / rt.RETIMED_FILE).exists()
    rt.load_or_retime(tmp_path, [a])
    b.metrics["t_s"] = 5.0
    assert set(rt.load_or_retime(tmp_path, [a, b], compute=False)) == {a.run_id}
    assert len(calls) == 1


def test_an_unreadable_cache_is_made_again(tmp_path, calls):
    calls, _ = calls
    a = _record(tmp_path, "a", 1.0)
    for junk in ("{not json", "[1, 2]"):
        (tmp_path / rt.RETIMED_FILE).write_text(junk)
        assert set(rt.load_or_retime(tmp_path, [a])) == {a.run_id}
        assert set(json.loads((tmp_path / rt.RETIMED_FILE).read_text())) == {a.run_id}


def test_retimed_tp_adds_the_runs_estimation(tmp_path):
    a = _record(tmp_path, "a", 1.0)
    entry = {a.run_id: {"planning_s": [0.1, 0.2, 0.3, 0.4]}}
    assert rt.retimed_tp(a, entry) == pytest.approx((1.0 + 0.2) / 4)
    # an interrupted run: planned a 5th step it did not finish; t_p per macro step is
    # over the finished steps, as metrics.json's t_p_per_macro_step_s
    entry[a.run_id]["planning_s"].append(0.5)
    assert rt.retimed_tp(a, entry) == pytest.approx((1.5 + 0.2) / 4)
    assert math.isnan(rt.retimed_tp(a, {}))


def test_a_run_that_cannot_be_re_planned_is_left_out_with_a_warning(tmp_path):
    a = _record(tmp_path, "a", 1.0)
    (a.folder / "plan.json").write_text(json.dumps({"macro_steps": [{"state": {}}]}))
    with pytest.warns(UserWarning, match="not re-timed"):
        assert rt.retime_records([a], rounds=1) == {}


def test_each_state_keeps_the_fastest_round_of_what_timed_returns(tmp_path, monkeypatch):
    """``timed`` is what is timed: its seconds, the minimum over the rounds per state; its SCP
    iterations, those of the first round; states replayed in order by a fresh planner each
    round."""
    monkeypatch.setattr("crover_opt.macro.planner.MacroPlanner", lambda scenario: object())
    a = _record(tmp_path, "a", 1.0)
    states = [{"weights": [1.0], "means": [[x, 5.0]], "covariances": [[[1.0, 0], [0, 1.0]]]}
              for x in (5.0, 6.0)]
    steps = [{"state": s, "optigmm": {"time_s": 0.5 + k}} for k, s in enumerate(states)]
    (a.folder / "plan.json").write_text(json.dumps({"macro_steps": steps}))
    # round by round, state by state: the minimum [1, 10], the median [3, 11], the mean
    # [18, 17], the last round [50, 11]
    seconds = iter([3.0, 30.0, 1.0, 10.0, 50.0, 11.0])
    seen = []

    def timed(planner, state):
        seen.append((planner, float(state.means[0, 0])))   # kept alive: ids not reused
        return next(seconds), 7 + len(seen)

    entry = rt.retime_records([a], rounds=3, timed=timed)[a.run_id]
    assert entry["planning_s"] == [1.0, 10.0]
    assert entry["statistic"] == rt.STATISTIC == "minimum"
    assert entry["iterations"] == [8, 9]
    assert entry["in_run_optigmm_s"] == [0.5, 1.5]
    assert [x for _, x in seen] == [5.0, 6.0] * 3
    assert len({id(p) for p, _ in seen}) == 3             # a fresh planner per round


def test_a_run_without_macro_steps_is_left_out_with_a_warning(tmp_path):
    a = _record(tmp_path, "a", 1.0)
    (a.folder / "plan.json").write_text(json.dumps({"macro_steps": []}))
    with pytest.warns(UserWarning, match="no macro step"):
        assert rt.retime_records([a], rounds=1) == {}


def test_optigmm_time_times_the_solve_alone():
    """The solve and its iterations, nothing after it (no arrival test, no transport)."""
    class Planner:
        def plan(self, state):
            assert state == "state"
            return "problem", type("Result", (), {"iterations": 4})()

        def at_target(self, planned):
            raise AssertionError("optigmm_time must not test arrival")

    seconds, iterations = rt.optigmm_time(Planner(), "state")
    assert iterations == 4 and 0 <= seconds < 1


def test_rounds_must_be_positive():
    with pytest.raises(ValueError, match="rounds"):
        rt.retime_records([], rounds=0)


@pytest.mark.slow
def test_re_planning_a_recorded_run_takes_its_own_scp_iterations(tmp_path):
    """The states of plan.json planned again give the run's own SCP iteration counts: the
    same problems, warm-started in the same order."""
    from crover_opt.cli import main
    from crover_opt.reproduce.provenance import last_code_commit
    from crover_opt.reproduce.records import load_record

    out = tmp_path / "run"
    assert main(["run", "scenario1", "--robots", "25", "--max-macro-steps", "3",
                 "--out", str(out), "--quiet"]) == 3        # stopped early (INTERFACE.md)
    record = load_record(out, RunSpec("scenario1", robots=25))
    entry = rt.retime_records([record], rounds=2)[record.run_id]
    plan = json.loads((out / "plan.json").read_text())["macro_steps"]
    assert entry["iterations"] == [s["optigmm"]["iterations"] for s in plan]
    assert len(entry["planning_s"]) == len(plan) and min(entry["planning_s"]) > 0
    assert entry["rounds"] == 2
    assert entry["run"] == [record.metrics["git_commit"], record.metrics["t_s"],
                            last_code_commit(), rt.STATISTIC]


def test_records_of_another_statistic_are_re_timed(tmp_path, calls):
    """A tp_retimed.json written before the minimum was kept (its key without the
    statistic, its planning_s a median) is not reused."""
    calls, code = calls
    a = _record(tmp_path, "a", 1.0)
    old = {a.run_id: {"run": [a.metrics.get("git_commit"), a.metrics.get("t_s"),
                              code["commit"]], "planning_s": [9.0]}}
    (tmp_path / rt.RETIMED_FILE).write_text(json.dumps(old))
    kept = rt.load_or_retime(tmp_path, [a])
    assert calls == [[a.run_id]] and kept[a.run_id]["planning_s"] != [9.0]
