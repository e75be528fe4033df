"""The reproduction's verdicts follow the runs' numbers: change a number, the verdict moves.

Synthetic run records (metrics.json and summary.json as dicts) on a small grid; the
paper's numbers as parsed from crover_opt/reproduce/paper.py against the paper's text.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from crover_opt.reproduce import paper
from crover_opt.reproduce.claims import FAILS, HOLDS, NO_DATA, PARTLY, check_claims
from crover_opt.reproduce.grid import (
    ALPHAS,
    COMPARISON_SCENARIOS,
    KAPPAS,
    LABS,
    TABLE_METHODS,
    Grid,
    Profile,
)
from crover_opt.reproduce.provenance import staleness
from crover_opt.reproduce.records import Results, RunRecord, stat

PROFILE = Profile("test", sizes=(10, 20, 40),
                  seeds={"crover": 3, "fc": 2, "tube": 2, "pc": 1, "cc-adoc": 1},
                  alpha_robots=40, alpha_seeds=2, kappa_robots=20, kappa_seeds=2,
                  lab_seeds=2, crosscheck_states=0)
GRID = Grid(PROFILE)


def _metrics(**kw) -> dict:
    m = {"success": True, "contact": False, "t_s": 100.0, "t_p_s": 10.0,
         "t_p_per_macro_step_s": 0.5, "D_mean_m": 200.0, "min_dij_m": 0.02,
         "min_dio_m": 0.01, "E_mean": 1000.0, "reached_fraction": 1.0, "stopped": "arrived",
         "macro_steps": 20, "control_steps": 2000, "n_robots": 10, "dt": 0.1, "t_c_s": 50.0,
         "control_time_shares": {"dmpc": 0.5}, "controller": "exact", "solver_failures": 0,
         "git_commit": "a" * 40, "git_dirty": False}
    m.update(kw)
    return m


def _summary(clearance) -> dict:
    return {"min_dio_per_robot_m": list(map(float, clearance))}


def _record(spec, **kw) -> RunRecord:
    summary = kw.pop("summary", _summary(np.linspace(0.5, 1.5, 11)))
    return RunRecord(spec, _metrics(**kw), summary)


def _baseline() -> Results:
    """A grid on which every claim holds."""
    res = Results()

    def put(spec, **kw):
        res.records[spec.run_id] = _record(spec, **kw)

    for sc in COMPARISON_SCENARIOS.values():
        for n in PROFILE.sizes:
            for m in TABLE_METHODS:
                for spec in GRID.comparison_cell(sc, m, n):
                    if m == "crover":
                        put(spec)
                    elif m in ("fc", "tube"):    # farther from obstacles, closer together
                        put(spec, t_s=500.0, D_mean_m=260.0, min_dio_m=1.0, min_dij_m=0.0)
                    elif m == "pc":              # touches; fails scenario2
                        put(spec, t_s=300.0, min_dij_m=-0.1, contact=True, success=False,
                            stopped="max_time")
                    else:                        # cc-adoc: longer; fails scenario2 at 40
                        fail = sc == "scenario2" and n == 40
                        put(spec, t_s=400.0, D_mean_m=230.0, success=not fail,
                            reached_fraction=0.8 if fail else 1.0)
    for a in ALPHAS:
        for spec in GRID.alpha_cell(a):
            lo = a == ALPHAS[0]
            put(spec, D_mean_m=181.0 if lo else 179.0,
                summary=_summary(np.linspace(1.0, 2.0, 11) + (0.3 if lo else 0.0)))
    for k in KAPPAS:
        for spec in GRID.kappa_cell(k):
            put(spec, success=k > 0, stopped="arrived" if k > 0 else "max_time",
                summary=_summary(np.linspace(0.1, 1.0, 11) + 0.1 * k))
    for lab in LABS:
        for spec in GRID.lab_cell(lab):
            put(spec, control_steps=1000, t_c_s=10.0, n_robots=10)   # 0.5 ms per robot step
    return res


def _verdicts(res: Results) -> dict[str, str]:
    return {c.claim: c.verdict for c in check_claims(GRID, res)}


def _find(verdicts: dict, words: str) -> str:
    keys = [k for k in verdicts if words in k]
    assert len(keys) == 1, (words, keys)
    return verdicts[keys[0]]


def _edit(res: Results, spec, **kw) -> None:
    rec = res.records[spec.run_id]
    rec.metrics.update(kw)


def test_every_claim_holds_on_the_baseline():
    verdicts = _verdicts(_baseline())
    assert set(verdicts.values()) == {HOLDS, NO_DATA}, verdicts
    assert _find(verdicts, "OptiGMM reaches") == NO_DATA   # no convergence data given


def test_tp_flat_moves_with_one_size():
    res = _baseline()
    spec = GRID.comparison_cell("scenario1", "crover", 40)[0]
    _edit(res, spec, t_p_per_macro_step_s=0.9)     # cell mean 0.633: ratio 1.27
    assert _find(_verdicts(res), "flat in N_r (scenario1") == HOLDS
    _edit(res, spec, t_p_per_macro_step_s=2.0)                    # cell mean 1.0: ratio 2
    v = _verdicts(res)
    assert _find(v, "flat in N_r (scenario1") == FAILS
    assert _find(v, "flat in N_r (scenario2") == HOLDS


def test_smallest_t_moves_when_a_baseline_is_faster():
    res = _baseline()
    for spec in GRID.comparison_cell("scenario2", "fc", PROFILE.large_sizes[-1]):
        _edit(res, spec, t_s=50.0)
    assert _find(_verdicts(res), "smallest t") == PARTLY
    for spec in GRID.comparison_cell("scenario2", "crover", PROFILE.large_sizes[-1]):
        _edit(res, spec, success=False)      # a failed C-ROVER cell has an infinite t
    assert _find(_verdicts(res), "smallest t") == PARTLY
    for sc in COMPARISON_SCENARIOS.values():
        for n in PROFILE.large_sizes:
            for spec in GRID.comparison_cell(sc, "crover", n):
                _edit(res, spec, success=False)
    assert _find(_verdicts(res), "smallest t") == FAILS


def test_smallest_t_names_the_sittings_when_its_runs_come_from_several():
    def evidence(res):
        (claim,) = [c for c in check_claims(GRID, res) if "smallest t" in c.claim]
        return claim.evidence

    res = _baseline()
    assert "sittings" not in evidence(res)           # one checkout: nothing to say
    n = PROFILE.large_sizes[-1]
    for spec in GRID.comparison_cell("scenario2", "tube", n):
        _edit(res, spec, git_commit="b" * 40)
    text = evidence(res)
    assert f"scenario2 N={n}: " in text
    mine = text.split(f"scenario2 N={n}: ")[1].split(";")[0]
    assert "runs of sittings aaaaaaa (crover, fc, pc, cc-adoc), bbbbbbb (tube)" in mine
    assert "1 of " in text and "different sittings" in text
    assert _find(_verdicts(res), "smallest t") == HOLDS      # the verdict is the times'


def test_a_sitting_is_the_checkout_and_the_start_day_where_recorded():
    """Records that say when they started (since 79decec) split one checkout's runs by
    day: the same code on two days is two sittings; the same day is one."""
    def evidence(res):
        (claim,) = [c for c in check_claims(GRID, res) if "smallest t" in c.claim]
        return claim.evidence

    res = _baseline()
    n = PROFILE.large_sizes[-1]
    for method in TABLE_METHODS:
        for spec in GRID.comparison_cell("scenario2", method, n):
            _edit(res, spec, started_utc="2026-12-24T13:00:00Z")
    assert "sittings" not in evidence(res)           # one checkout, one day
    for spec in GRID.comparison_cell("scenario2", "fc", n):
        _edit(res, spec, started_utc="2026-12-25T09:30:00Z")
    mine = evidence(res).split(f"scenario2 N={n}: ")[1].split(";")[0]
    assert ("runs of sittings aaaaaaa on 2026-12-24 (crover, pc, tube, cc-adoc), "
            "aaaaaaa on 2026-12-25 (fc)") in mine, mine


def test_safety_needs_pc_to_touch_and_crover_not_to():
    res = _baseline()
    for sc in COMPARISON_SCENARIOS.values():
        for n in PROFILE.sizes:
            for spec in GRID.comparison_cell(sc, "pc", n):
                _edit(res, spec, contact=False, min_dij_m=0.05)
    assert _find(_verdicts(res), "safe where PC") == FAILS
    res = _baseline()
    spec = GRID.comparison_cell("scenario1", "crover", 10)[1]
    _edit(res, spec, contact=True, min_dij_m=-0.01, success=False)
    v = _verdicts(res)
    assert _find(v, "safe where PC") == FAILS
    assert _find(v, "zero contacts") == FAILS


def test_pc_completing_scenario2_breaks_its_claim():
    res = _baseline()
    _edit(res, GRID.comparison_cell("scenario2", "pc", 10)[0], success=True, contact=False)
    assert _find(_verdicts(res), "PC does not complete") == FAILS


def test_formation_claim_counts_each_comparison():
    res = _baseline()
    for spec in GRID.comparison_cell("scenario1", "fc", 20):
        _edit(res, spec, min_dio_m=0.001)    # FC now closer to obstacles than C-ROVER
    claim = [c for c in check_claims(GRID, res) if c.claim.startswith("FC keeps")][0]
    assert claim.verdict == PARTLY
    assert claim.evidence.startswith("17 of 18 comparisons hold")
    assert _find(_verdicts(res), "TUBE keeps") == HOLDS


def test_cc_adoc_claims():
    res = _baseline()
    for spec in GRID.comparison_cell("scenario1", "cc-adoc", 10):
        _edit(res, spec, D_mean_m=150.0)
    assert _find(_verdicts(res), "CC-ADOC's paths are longer") == PARTLY
    _edit(res, GRID.comparison_cell("scenario2", "cc-adoc", 40)[0], success=True,
          reached_fraction=1.0)
    assert _find(_verdicts(res), "CC-ADOC fails scenario2") == FAILS


def test_alpha_claims_follow_the_clearances_and_D():
    res = _baseline()
    assert _find(_verdicts(res), "shifts outward") == HOLDS
    lo = GRID.alpha_cell(ALPHAS[0])
    res.records[lo[1].run_id].summary = _summary(np.linspace(0.0, 1.0, 11))   # one seed in
    assert _find(_verdicts(res), "shifts outward") == PARTLY
    for spec in lo:
        res.records[spec.run_id].summary = _summary(np.linspace(0.0, 1.0, 11))
    assert _find(_verdicts(res), "shifts outward") == FAILS
    for spec in lo:
        _edit(res, spec, D_mean_m=170.0)
    assert _find(_verdicts(res), "D grows") == FAILS
    for spec in lo:
        res.records[spec.run_id].summary = None
    assert _find(_verdicts(res), "shifts outward") == NO_DATA


def test_alpha_claims_at_two_swarm_sizes_follow_each_size():
    """Fig. 7 at the paper's size and a second one: a claim per size, from that size's runs
    only; the 20-robot alpha 0.05 cell is Table II/III's C-ROVER cell at 20 robots."""
    profile = dataclasses.replace(PROFILE, alpha_robots=(40, 20))
    grid = Grid(profile)
    assert profile.alpha_sizes == (40, 20)
    assert [s.robots for s in grid.alpha_cell(0.3)] == [40, 40]
    assert grid.alpha_cell(0.05, 20)[0] == grid.comparison_cell("scenario2", "crover", 20)[0]
    assert len(grid.part("fig7")) == 2 * len(ALPHAS) * 2
    res = _baseline()
    for a in ALPHAS:                     # at 20 robots the smaller alpha keeps robots closer
        for spec in grid.alpha_cell(a, 20):
            lo = a == ALPHAS[0]
            res.records[spec.run_id] = _record(
                spec, D_mean_m=179.0 if lo else 181.0,
                summary=_summary(np.linspace(1.0, 2.0, 11) + (0.0 if lo else 0.3)))
    verdicts = {c.claim: c.verdict for c in check_claims(grid, res)}
    assert _find(verdicts, "shifts outward against alpha 0.3 (scenario2, 40 robots)") == HOLDS
    assert _find(verdicts, "shifts outward against alpha 0.3 (scenario2, 20 robots)") == FAILS
    assert _find(verdicts, "D grows at the smaller alpha (0.05 vs 0.3, scenario2, 40") == HOLDS
    assert _find(verdicts, "D grows at the smaller alpha (0.05 vs 0.3, scenario2, 20") == FAILS


def test_kappa_claims():
    res = _baseline()
    zero = GRID.kappa_cell(0.0)
    assert zero[0].method == "kappa0"
    for spec in zero:          # kappa 0 arrives, no slower: not "clearly worse"
        _edit(res, spec, success=True, stopped="arrived")
    assert _find(_verdicts(res), "kappa 0 fails") == FAILS
    _edit(res, zero[0], success=False)   # one seed fails: partly
    assert _find(_verdicts(res), "kappa 0 fails") == PARTLY
    for spec in zero:          # every seed arrives, but with 1.3x the path: clearly worse
        _edit(res, spec, D_mean_m=260.0, success=True)
    assert _find(_verdicts(res), "kappa 0 fails") == HOLDS
    _edit(res, GRID.kappa_cell(10.0)[1], success=False)
    assert _find(_verdicts(res), "kappa 5 and 10 both complete") == PARTLY
    for spec in GRID.kappa_cell(10.0):
        res.records[spec.run_id].summary = _summary(np.linspace(0.1, 1.0, 11))
    assert _find(_verdicts(res), "larger kappa keeps larger") == PARTLY


def test_lab_real_time_claim_uses_the_exact_controller_time():
    res = _baseline()
    spec = GRID.lab_cell(LABS[0])[0]
    _edit(res, spec, t_c_s=10000.0)            # 0.5 s per robot step, above dt = 0.1 s
    assert _find(_verdicts(res), "real time") == PARTLY
    res = _baseline()
    _edit(res, spec, controller="fast")
    assert _find(_verdicts(res), "real time") == PARTLY


def test_stale_runs_are_named_in_the_evidence():
    res = _baseline()
    spec = GRID.comparison_cell("scenario1", "crover", 10)[0]
    res.records[spec.run_id].stale = "crover_opt/ changed since aaaaaaa"
    claim = [c for c in check_claims(GRID, res) if "flat in N_r (scenario1" in c.claim][0]
    assert claim.evidence.endswith("[1 of these runs are stale]")


def test_staleness_reasons():
    ok = _metrics()
    assert staleness(ok, changed=lambda c: False) is None
    assert staleness(ok, changed=lambda c: True) == "crover_opt/ changed since aaaaaaa"
    assert "unknown" in staleness(ok, changed=lambda c: None)
    assert "uncommitted" in staleness({**ok, "git_dirty": True}, changed=lambda c: False)
    assert staleness({**ok, "git_commit": None}, changed=lambda c: False) == \
        "no commit recorded"


def test_stat_over_seeds():
    s = stat([1.0, 3.0, None, math.nan])
    assert (s.mean, s.n, s.lo, s.hi) == (2.0, 2, 1.0, 3.0)
    assert s.sd == pytest.approx(math.sqrt(2.0))
    assert stat([]).text() == "NaN" and stat([2.0]).text() == "2.00"


def test_paper_numbers_parse_as_printed():
    t2, t3 = paper.comparison(2), paper.comparison(3)
    assert t2[(25, "crover")] == {"t_min": 2.29, "t_p_min": 0.25, "D_m": 183.49,
                                  "min_dij_m": 0.65, "min_dio_m": 1.29, "E": 1207.72}
    assert t2[(250, "cc-adoc")]["t_p_min"] == 1.17 and math.isnan(t2[(25, "fc")]["t_p_min"])
    assert t2[(500, "pc")]["min_dio_m"] == -6.69 and math.isnan(t2[(1000, "pc")]["t_min"])
    assert t3[(1000, "crover")]["D_m"] == paper.FIG7_D[0.05]
    assert math.isnan(t3[(1000, "cc-adoc")]["D_m"]) and t3[(25, "tube")]["min_dio_m"] == 3.06
    assert paper.kappa_table()[10.0] == {"t_min": 8.70, "t_p_min": 0.30, "D_m": 16.76}
    assert paper.lab_table()["ddr_lab"]["t_cal_s"] == (0.021, 0.0006)


def test_paper_rows_are_the_papers_text():
    source = Path(paper.SOURCE)
    if not source.is_file():
        pytest.skip("the paper is not on this machine")
    text = source.read_text()
    for row in paper.TABLE2_ROWS + paper.TABLE3_ROWS + tuple(paper.TABLE5_ROWS.values()):
        assert row in text, row
    for key, cells in paper.TABLE4_ROWS.items():
        assert "\t".join(cells) in text, key
    assert "D decreases from 180.28m to 179.06m" in text.replace("$", "").replace(
        "\\bar{D}", "D").replace("  ", " ")


def test_grid_seeds_and_parts():
    assert [s.seed for s in GRID.comparison_cell("scenario1", "fc", 10)] == [None, 1]
    assert len(GRID.comparison_cell("scenario1", "crover", 10)) == 3
    # alpha 0.05 is scenario2's own: the alpha cell's first run is Table III's C-ROVER run
    assert GRID.alpha_cell(0.05)[0] == GRID.comparison_cell("scenario2", "crover", 40)[0]
    assert all(s.controller == "exact" for lab in LABS for s in GRID.lab_cell(lab))
    only = GRID.runs(("table5",))
    assert {s.scenario for s in only} == set(LABS)
    assert all(s.robots <= 10 for s in GRID.runs(max_robots=10) if s.robots)


def _plan_with_share_inside(share: float, obstacle, free_point) -> dict:
    """plan.json with one planned mixture: ``share`` of its mass on an obstacle's centroid,
    the rest on a free point, both with tiny covariances (the Monte Carlo draws land there)."""
    tiny = (1e-6 * np.eye(2)).tolist()
    planned = {"weights": [share, 1.0 - share],
               "means": [np.mean(obstacle.vertices, axis=0).tolist(), list(free_point)],
               "covariances": [tiny, tiny]}
    return {"scenario": "scenario2", "macro_steps": [{"macro_step": 0, "planned": planned}]}


def test_alpha_plan_claim_follows_the_planned_mass_near_obstacles(tmp_path):
    import json

    from crover_opt.geometry import signed_distances
    from crover_opt.reproduce.records import NEAR_OBSTACLE_M
    from crover_opt.scenario import load_scenario

    sc = load_scenario("scenario2", robots=25)
    obstacle, free_point = sc.convex_obstacles[0], sc.swarm.target.means[0]
    sd, _ = signed_distances(free_point[None], sc.convex_obstacles)
    assert sd.min() > NEAR_OBSTACLE_M + 0.1        # the free point is far from every obstacle
    res = _baseline()
    assert _find(_verdicts(res), "the plans") == NO_DATA      # no plan.json on disk

    def put_plans(alpha_index: int, shares) -> None:
        for spec, share in zip(GRID.alpha_cell(ALPHAS[alpha_index]), shares, strict=True):
            folder = tmp_path / spec.run_id
            folder.mkdir(exist_ok=True)
            (folder / "plan.json").write_text(json.dumps(
                _plan_with_share_inside(share, obstacle, free_point)))
            res.records[spec.run_id].folder = folder

    put_plans(0, [0.2, 0.2])            # alpha 0.05: 20 % of the plan on an obstacle
    put_plans(1, [0.5, 0.5])            # alpha 0.3: 50 %
    assert _find(_verdicts(res), "the plans") == HOLDS
    put_plans(1, [0.5, 0.1])            # one seed the other way
    assert _find(_verdicts(res), "the plans") == PARTLY
    put_plans(1, [0.1, 0.1])
    assert _find(_verdicts(res), "the plans") == FAILS


def test_binding_steps_count_the_macro_steps_with_a_binding_cvar_row(tmp_path):
    import json

    from crover_opt.reproduce.tables import binding_steps

    res = _baseline()
    cell = [res.records[s.run_id] for s in GRID.alpha_cell(ALPHAS[0])]
    assert binding_steps(cell) == (0, 0)                       # no plan.json on disk
    rows = ([0, 2, 1, 0], [0, 0, None, 3])   # None: a step without the key (not counted)
    for record, per_step in zip(cell, rows, strict=False):
        record.folder = tmp_path / record.run_id
        record.folder.mkdir()
        (record.folder / "plan.json").write_text(json.dumps(
            {"macro_steps": [{"macro_step": k, "binding_cvar_rows": b}
                             for k, b in enumerate(per_step)]}))
    assert binding_steps(cell) == (3, 7)


def test_tp_flat_retimed_alone_replaces_the_runs_planning_and_keeps_their_estimation():
    res = _baseline()
    slow = GRID.comparison_cell("scenario1", "crover", 40)[0]
    _edit(res, slow, t_p_per_macro_step_s=2.0)      # in the run, beside a busy neighbour
    crover = [res.records[spec.run_id] for sc in COMPARISON_SCENARIOS.values()
              for n in PROFILE.sizes for spec in GRID.comparison_cell(sc, "crover", n)]
    retimed = {}
    for rec in crover:
        rec.metrics["t_p_estimation_s"] = 2.0        # 0.1 s per macro step of 20
        retimed[rec.run_id] = {"planning_s": [0.4] * 20}
    claims = {c.claim: c for c in check_claims(GRID, res, retimed=retimed)}
    in_run = [c for k, c in claims.items() if "flat in N_r (scenario1; max" in k]
    alone = [c for k, c in claims.items() if "flat in N_r (scenario1; planning re-timed" in k]
    assert len(in_run) == 1 and len(alone) == 1
    assert in_run[0].verdict == FAILS
    # (20 x 0.4 + 2.0) / 20 = 0.5 s per macro step at every size
    assert alone[0].verdict == HOLDS and "N=40: 0.500 s" in alone[0].evidence
    retimed[slow.run_id]["planning_s"] = [1.9] * 20  # (38 + 2) / 20 = 2.0: cell mean 1.0
    claims = {c.claim: c for c in check_claims(GRID, res, retimed=retimed)}
    alone = [c for k, c in claims.items() if "flat in N_r (scenario1; planning re-timed" in k]
    assert alone[0].verdict == FAILS and "max / min 2.00" in alone[0].evidence
    del retimed[slow.run_id]                          # not re-timed: left out, not zero
    claims = {c.claim: c for c in check_claims(GRID, res, retimed=retimed)}
    alone = [c for k, c in claims.items() if "flat in N_r (scenario1; planning re-timed" in k]
    assert alone[0].verdict == HOLDS
