"""A run's provenance is taken when it starts: a commit made while it runs (a long run, a
sweep) must not be recorded as the code that made it."""

from __future__ import annotations

from crover_opt.micro.controller import ControlConfig
from crover_opt.scenario import load_scenario
from crover_opt.sim import loop
from crover_opt.sim.loop import LoopConfig, SimulatedSwarm, run_closed_loop


def _commit_lands_once_robots_move(monkeypatch) -> list:
    """Make the provenance say ``git_commit: "after"`` once the robots have moved (as if a
    commit landed during the run), ``"before"`` until then; returns the list of moves."""
    import crover_opt.provenance

    moved = []
    advance = SimulatedSwarm.advance

    def advance_and_note(self, u):
        moved.append(1)
        advance(self, u)

    def provenance(command=None):
        return {"version": "test", "git_commit": "after" if moved else "before",
                "git_dirty": False, "command": ["from the loop"]}

    monkeypatch.setattr(SimulatedSwarm, "advance", advance_and_note)
    monkeypatch.setattr(loop, "provenance", provenance, raising=False)
    monkeypatch.setattr(crover_opt.provenance, "provenance", provenance)
    return moved


def test_run_records_the_provenance_of_its_start(monkeypatch):
    moved = _commit_lands_once_robots_move(monkeypatch)
    run = run_closed_loop(load_scenario("uav_lab", robots=3),
                          LoopConfig(max_macro_steps=1, control=ControlConfig(solver="fast")))
    assert moved and run.metrics["git_commit"] == "before"


def test_execute_keeps_the_start_provenance_and_records_its_command(monkeypatch):
    """``execute`` adds only the command line to what the closed loop took at its start."""
    from crover_opt.runspec import RunSpec, execute

    moved = _commit_lands_once_robots_move(monkeypatch)
    run = execute(RunSpec("uav_lab", robots=3, max_macro_steps=1, controller="fast"), None,
                  command=["crover", "run", "uav_lab"])
    assert moved and run.metrics["git_commit"] == "before"
    assert run.metrics["command"] == ["crover", "run", "uav_lab"]


def test_a_run_records_its_start_day_and_host():
    """metrics.json says when the run started (the machine's speed that day is in its t)
    and on which CPU and BLAS kernels (a run is the same to the bit only on one host)."""
    import re
    import time

    from crover_opt.provenance import host, provenance

    before = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    run = run_closed_loop(load_scenario("uav_lab", robots=3),
                          LoopConfig(max_macro_steps=1, control=ControlConfig(solver="fast")))
    started = run.metrics["started_utc"]
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", started) and started >= before
    assert run.metrics["host"] == host() == provenance()["host"]
    assert set(host()) == {"cpu", "blas"} and host()["blas"]
