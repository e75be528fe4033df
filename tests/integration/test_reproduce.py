"""crover reproduce --quick: every table and figure from nothing, consistent with its runs."""

from __future__ import annotations

import csv
import json
import math

import pytest

from crover_opt.cli import main
from crover_opt.reproduce import QUICK, TABLE_METHODS, planned_runs

FILES = ("README.md", "provenance.json", "table2_scenario1.md", "table2_scenario1.csv",
         "table3_scenario2.md", "table3_scenario2.csv", "fig6_trajectories.png",
         "fig7_alpha.png", "fig7_alpha.csv", "table4_kappa.md", "table4_kappa.csv",
         "fig8_kappa.png", "table5_labs.md", "table5_labs.csv", "fig_convergence.png",
         "fig_convergence.csv", "sweep/table.csv", "sweep/table.parquet")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "results"
    status = main(["reproduce", "--quick", "--out", str(out), "--quiet"])
    return out, status


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_every_output_is_written(quick):
    out, status = quick
    assert status == 0
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    meta = json.loads((out / "provenance.json").read_text())
    assert meta["profile"] == "quick" and meta["command"].startswith("crover reproduce --quick")
    assert meta["runs"] == len(planned_runs(QUICK)) and meta["failed_runs"] == []


def test_tables_match_the_runs(quick):
    out, _ = quick
    for stem, scenario in (("table2_scenario1", "scenario1"), ("table3_scenario2", "scenario2")):
        rows = _rows(out / f"{stem}.csv")
        assert {r["method"] for r in rows} == set(TABLE_METHODS)
        for r in rows:
            run_id = f"{scenario}-{r['method']}-n{r['N_r']}"
            metrics = json.loads((out / "sweep" / "runs" / run_id / "metrics.json").read_text())
            assert float(r["min d_ij (m)"]) == metrics["min_dij_m"]
            assert float(r["reached (%)"]) == pytest.approx(100 * metrics["reached_fraction"])
            if metrics["success"]:
                assert float(r["t (min)"]) == pytest.approx(metrics["t_s"] / 60)
                assert float(r["D (m)"]) == metrics["D_mean_m"]
            else:   # the paper's convention: no t, t_p, D, E for a failed task
                assert math.isnan(float(r["t (min)"])) and math.isnan(float(r["D (m)"]))


def test_readme_states_the_claims(quick):
    out, _ = quick
    text = (out / "README.md").read_text()
    for claim in ("zero contacts", "smaller alpha keeps robots farther",
                  "kappa > 0 succeeds", "OptiGMM converges to Ipopt",
                  "C-ROVER's paths shorter than CC-ADOC's"):
        assert claim in text
    assert "| claim | verdict | evidence |" in text


def test_convergence_data_is_monotone_and_feasible(quick):
    out, _ = quick
    rows = _rows(out / "fig_convergence.csv")
    assert rows
    objective = [float(r["objective"]) for r in rows]
    # OptiGMM's iterates never increase the objective (section VI-C) and stay feasible
    assert all(b <= a + 1e-9 * max(1.0, abs(a)) for a, b in zip(objective, objective[1:],
                                                                  strict=False))
    assert all(float(r["max exact CVaR (m)"]) <= 0.0 for r in rows)   # epsilon = 0


def test_second_reproduce_reuses_the_runs(quick):
    out, _ = quick
    stamps = {p: p.stat().st_mtime_ns for p in (out / "sweep" / "runs").glob("*/metrics.json")}
    assert main(["reproduce", "--quick", "--out", str(out), "--quiet"]) == 0
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
