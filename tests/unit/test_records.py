"""crover_opt.reproduce.records.plan_steps: the macro steps of a run folder's plan.json; a
folder without one raises, or gives none when asked (RunRecord.plans)."""

from __future__ import annotations

import json

import pytest

from crover_opt.reproduce.records import RunRecord, plan_steps
from crover_opt.runspec import RunSpec


def test_plan_steps_reads_the_macro_steps_in_order(tmp_path):
    steps = [{"k": 0, "binding_cvar_rows": 2}, {"k": 1, "binding_cvar_rows": 0}]
    (tmp_path / "plan.json").write_text(json.dumps({"scenario": "s", "macro_steps": steps}))
    assert plan_steps(tmp_path) == steps
    assert plan_steps(str(tmp_path)) == steps


def test_plan_steps_of_a_folder_without_a_plan_raises_unless_missing_ok(tmp_path):
    with pytest.raises(FileNotFoundError):
        plan_steps(tmp_path)
    assert plan_steps(tmp_path, missing_ok=True) == []
    (tmp_path / "plan.json").write_text(json.dumps({"scenario": "s"}))
    with pytest.raises(KeyError):
        plan_steps(tmp_path)
    assert plan_steps(tmp_path, missing_ok=True) == []


def test_run_record_plans_go_through_plan_steps(tmp_path):
    steps = [{"k": 0}]
    (tmp_path / "plan.json").write_text(json.dumps({"macro_steps": steps}))
    spec = RunSpec("scenario1", "crover", 25)
    assert RunRecord(spec, {}, None, None, tmp_path).plans() == steps
    assert RunRecord(spec, {}, None, None, None).plans() == []
