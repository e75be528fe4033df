"""crover reproduce: tables, figures and claims from the run folders, and ``--quick`` from
nothing (slow).

The fast tests fabricate run folders (straight-line trajectories with the metrics the
package computes from them) so that the tables, the compact summaries that replace the
trajectories in committed results, and the stale-run flags are checked without running a
closed loop.
"""

from __future__ import annotations

import csv
import json
import math
import shutil

import numpy as np
import pytest

from crover_opt.cli import main
from crover_opt.reproduce import QUICK, TABLE_METHODS, Grid, Profile, planned_runs, reproduce

FILES = ("README.md", "provenance.json", "table2_scenario1.md", "table2_scenario1.csv",
         "table3_scenario2.md", "table3_scenario2.csv", "fig6_trajectories.png",
         "fig7_alpha.png", "fig7_alpha.csv", "fig7_alpha.md", "table4_kappa.md",
         "table4_kappa.csv", "fig8_kappa.png", "table5_labs.md", "table5_labs.csv",
         "fig_convergence.png", "fig_convergence.csv", "sweep/table.csv",
         "sweep/table.parquet")

TINY = Profile("tiny", sizes=(6,), seeds={"crover": 2}, alpha_robots=6, alpha_seeds=1,
               kappa_robots=6, kappa_seeds=1, lab_robots={"ddr_lab": 3, "agv_lab": 3,
                                                          "uav_lab": 3},
               lab_seeds=1, crosscheck_states=0)


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _fabricate(out, spec, *, commit=None):
    """A finished run folder for ``spec``: every robot on a straight line from its start
    to the nearest target mean (through obstacles, maybe: the run is declared a success
    all the same, the tables are under test), metrics.json as the package computes them."""
    from crover_opt.provenance import source_commit
    from crover_opt.sim.metrics import trajectory_metrics
    from crover_opt.sim.record import atomic_savez, atomic_write_json

    commit = commit or source_commit()       # HEAD: not stale

    sc = spec.load_scenario()
    start = sc.start_positions
    goal = sc.swarm.target.means[np.argmin(
        np.linalg.norm(start[:, None] - sc.swarm.target.means[None], axis=2), axis=1)]
    s = np.linspace(0.0, 1.0, 201)[:, None, None]
    x = (1 - s) * start[None] + s * goal[None]
    dt, radius = 0.1, sc.swarm.robot.radius
    traj = trajectory_metrics(x, dt, radius, sc.obstacles, sc.swarm.target,
                              sc.swarm.reach_mahalanobis)
    metrics = {"scenario": sc.name, "method": spec.method, "n_robots": sc.n_robots,
               "success": True, "contact": False, "stopped": "arrived",
               "t_s": 12.0, "t_p_s": 2.0, "t_c_s": 10.0, "t_p_per_macro_step_s": 0.2,
               "macro_steps": 10, "control_steps": 200, "control_time_shares": {"dmpc": 0.5},
               "controller": spec.controller, "solver_failures": 0, "dt": dt,
               "git_commit": commit, "git_dirty": False, **traj}
    folder = out / "sweep" / "runs" / spec.run_id
    folder.mkdir(parents=True)
    atomic_savez(folder / "trajectories.npz", positions=x, dt=np.float64(dt),
                 radius=np.float64(radius))
    atomic_write_json(folder / "plan.json", {"scenario": sc.name, "macro_steps": []})
    atomic_write_json(folder / "metrics.json", metrics)
    return folder, metrics, x


OLD = "0" * 40     # a commit git does not know: its runs are stale


@pytest.fixture(scope="module")
def fabricated(tmp_path_factory):
    """A Fig. 6 run, a Table V run and a stale PC run on disk; the tables made from them."""
    out = tmp_path_factory.mktemp("fabricated") / "results"
    grid = Grid(TINY)
    runs = {"fig6": _fabricate(out, grid.comparison_cell("scenario1", "crover", 6)[0]),
            "lab": _fabricate(out, grid.lab_cell("ddr_lab")[0]),
            "stale": _fabricate(out, grid.comparison_cell("scenario2", "pc", 6)[0],
                                commit=OLD)}
    written = reproduce(out, TINY, run_missing=False, progress=False)
    return out, runs, written


def test_every_file_is_written_from_the_run_folders(fabricated):
    out, _, written = fabricated
    for name in FILES:
        assert (out / name).is_file(), name
    assert len(written["claims"]) > 10


def test_summaries_reproduce_the_runs_minima(fabricated):
    out, runs, _ = fabricated
    folder, metrics, x = runs["fig6"]
    summary = json.loads((folder / "summary.json").read_text())
    assert len(summary["min_dio_per_robot_m"]) == x.shape[1]
    assert min(summary["min_dio_per_robot_m"]) == pytest.approx(metrics["min_dio_m"], abs=1e-5)
    assert min(summary["min_dij_per_robot_m"]) == pytest.approx(metrics["min_dij_m"], abs=1e-5)
    with np.load(folder / "paths.npz") as p:
        assert p["positions"].shape[1:] == x.shape[1:] and len(p["positions"]) <= 150
    assert not (runs["lab"][0] / "paths.npz").exists()       # not a figure run


def test_tables_hold_the_runs_and_the_papers_numbers(fabricated):
    out, runs, _ = fabricated
    _, metrics, _ = runs["fig6"]
    row = [r for r in _rows(out / "table2_scenario1.csv") if r["method"] == "crover"][0]
    assert (row["planned runs"], row["finished runs"]) == ("2", "1")
    assert float(row["D (m)"]) == pytest.approx(metrics["D_mean_m"])
    assert float(row["min d_io worst (m)"]) == pytest.approx(metrics["min_dio_m"])
    assert row["paper D (m)"] == ""           # the paper has no row for 6 robots
    lab_row = _rows(out / "table5_labs.csv")[2]
    assert lab_row["scenario"] == "ddr_lab" and lab_row["controller"] == "exact"
    assert float(lab_row["t_cal (s)"]) == pytest.approx(0.5 * 10.0 / (200 * 3))
    assert float(lab_row["paper t_cal_s"]) == 0.021
    assert "paper: D (m)" in (out / "table4_kappa.md").read_text()


def test_stale_runs_are_flagged_listed_and_set_aside(fabricated, capsys):
    out, runs, _ = fabricated
    run_id = runs["stale"][0].name
    why = "commit 0000000 unknown to git"
    meta = json.loads((out / "provenance.json").read_text())
    assert meta["stale_runs"] == {run_id: why}
    assert "(1 stale)" in (out / "table3_scenario2.md").read_text()
    assert "[1 of these runs are stale]" in (out / "README.md").read_text()
    assert main(["reproduce", "--quick", "--list", "--only", "table3", "--out", str(out)]) == 0
    assert f"stale  {run_id}  ({why})" in capsys.readouterr().out
    from crover_opt.reproduce.pipeline import set_aside

    copy = out.parent / "copy"
    shutil.copytree(out, copy)
    moved = set_aside(copy, run_id)       # what --rerun-stale does before the sweep
    assert moved.name == f"{run_id}@0000000" and (moved / "metrics.json").is_file()
    assert not (copy / "sweep" / "runs" / run_id).exists()


def test_tables_regenerate_without_the_trajectories(fabricated):
    out, _, _ = fabricated
    copy = out.parent / "committed"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("trajectories.npz"))
    reproduce(copy, TINY, run_missing=False, progress=False)
    for stem in ("table2_scenario1", "table3_scenario2", "table5_labs"):
        assert (copy / f"{stem}.csv").read_text() == (out / f"{stem}.csv").read_text()
    assert (copy / "fig6_trajectories.png").stat().st_size > 0


# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "results"
    status = main(["reproduce", "--quick", "--out", str(out), "--quiet"])
    return out, status


@pytest.mark.slow
def test_quick_writes_every_output(quick):
    out, status = quick
    assert status == 0
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    meta = json.loads((out / "provenance.json").read_text())
    assert meta["profile"] == "quick" and meta["command"].startswith("crover reproduce --quick")
    assert meta["runs"] == len(planned_runs(QUICK)) and meta["failed_runs"] == []
    for run in (out / "sweep" / "runs").iterdir():
        assert (run / "summary.json").is_file(), run.name


@pytest.mark.slow
def test_quick_tables_match_the_runs(quick):
    out, _ = quick
    for stem, scenario in (("table2_scenario1", "scenario1"), ("table3_scenario2", "scenario2")):
        rows = _rows(out / f"{stem}.csv")
        assert {r["method"] for r in rows} == set(TABLE_METHODS)
        for r in rows:
            specs = Grid(QUICK).comparison_cell(scenario, r["method"], int(r["N_r"]))
            runs = [json.loads((out / "sweep" / "runs" / s.run_id / "metrics.json")
                               .read_text()) for s in specs]
            assert int(r["finished runs"]) == len(runs)
            assert float(r["min d_ij worst (m)"]) == min(m["min_dij_m"] for m in runs)
            ok = [m for m in runs if m["success"]]
            if ok:
                assert float(r["t (min)"]) == pytest.approx(np.mean([m["t_s"] / 60
                                                                     for m in ok]))
            else:   # the paper's convention: no t, t_p, D, E for a failed task
                assert math.isnan(float(r["t (min)"])) and math.isnan(float(r["D (m)"]))


@pytest.mark.slow
def test_quick_readme_states_every_claim(quick):
    out, _ = quick
    text = (out / "README.md").read_text()
    for claim in ("zero contacts", "shifts outward", "kappa 0 fails", "OptiGMM reaches",
                  "CC-ADOC's paths are longer", "smallest t", "safe where PC"):
        assert claim in text
    assert "| section | claim | verdict | evidence |" in text


@pytest.mark.slow
def test_quick_convergence_is_monotone_and_feasible(quick):
    out, _ = quick
    rows = _rows(out / "fig_convergence.csv")
    assert rows
    states = {(r["scenario"], r["macro step"]) for r in rows}
    for state in states:
        objective = [float(r["objective"]) for r in rows
                     if (r["scenario"], r["macro step"]) == state]
        # OptiGMM's iterates never increase the objective (section VI-C) and stay feasible
        assert all(b <= a + 1e-9 * max(1.0, abs(a))
                   for a, b in zip(objective, objective[1:], strict=False))
    assert all(float(r["max exact CVaR (m)"]) <= 0.0 for r in rows)   # epsilon = 0


@pytest.mark.slow
def test_quick_second_reproduce_reuses_the_runs_and_regenerates_without_trajectories(
        quick, tmp_path):
    out, _ = quick
    stamps = {p: p.stat().st_mtime_ns for p in (out / "sweep" / "runs").glob("*/metrics.json")}
    assert main(["reproduce", "--quick", "--out", str(out), "--quiet"]) == 0
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    # the committed layout: no trajectories; --tables-only gives the same tables
    copy = tmp_path / "committed"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("trajectories.npz"))
    assert main(["reproduce", "--quick", "--tables-only", "--out", str(copy), "--quiet"]) == 0
    for stem in ("table2_scenario1", "table3_scenario2", "table4_kappa", "fig7_alpha",
                 "table5_labs"):
        assert (copy / f"{stem}.csv").read_text() == (out / f"{stem}.csv").read_text(), stem
