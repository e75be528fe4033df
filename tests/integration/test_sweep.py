"""crover sweep: a grid on Dask, resumable, failures recorded, CSV and Parquet tables."""

from __future__ import annotations

import csv
import json
import math

import pytest

from crover_opt.cli import main
from crover_opt.sweep import load_sweep, read_table

SWEEP = """
name = "smoke"
[grid]
scenarios = ["uav_lab"]
robots = [4]
methods = ["crover", "pc", "fc"]
seeds = [0, 1]
[run]
max_macro_steps = 1
pictures = false
[cluster]
workers = 2
"""


@pytest.fixture(scope="module")
def failing_fc():
    """A scheduler whose workers are threads of this process, where ``fc`` runs raise (every
    method is implemented, so a failing run is simulated): its address."""
    from dask.distributed import LocalCluster

    import crover_opt.runspec as runspec

    real = runspec.execute

    def execute(spec, out, **kwargs):
        if spec.method == "fc":
            raise NotImplementedError("fc: a failure simulated by the test")
        return real(spec, out, **kwargs)

    with pytest.MonkeyPatch.context() as mp, \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                         dashboard_address=":0") as cluster:
        mp.setattr(runspec, "execute", execute)
        yield cluster.scheduler_address


@pytest.fixture(scope="module")
def swept(tmp_path_factory, failing_fc):
    root = tmp_path_factory.mktemp("sweep")
    spec = root / "smoke.toml"
    spec.write_text(SWEEP)
    out = root / "out"
    status = main(["sweep", str(spec), "--out", str(out), "--quiet", "--scheduler", failing_fc])
    return spec, out, status


def _csv_rows(out):
    with open(out / "table.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_grid_expands_and_failures_are_recorded(swept):
    spec, out, status = swept
    assert status == 3                                   # two runs raised
    rows = {r["run_id"]: r for r in _csv_rows(out)}
    assert len(rows) == 6
    failed = [r for r in rows.values() if r["status"] == "failed"]
    assert sorted(r["run_id"] for r in failed) == ["uav_lab-fc-n4-s0", "uav_lab-fc-n4-s1"]
    for r in failed:
        assert "NotImplementedError" in r["error"]
        record = json.loads((out / "runs" / r["run_id"] / "failed.json").read_text())
        assert "Traceback" in record["traceback"]
    done = [r for r in rows.values() if r["status"] == "done"]
    assert len(done) == 4
    for r in done:     # the table carries the run's own metrics.json
        metrics = json.loads((out / "runs" / r["run_id"] / "metrics.json").read_text())
        assert r["method"] == metrics["method"]
        assert float(r["t_s"]) == metrics["t_s"]
        assert r["stopped"] == "max_macro_steps"
        assert int(r["seed"]) == metrics["seed"]


def test_parquet_matches_csv(swept):
    _, out, _ = swept
    by_csv = {r["run_id"]: r for r in _csv_rows(out)}
    by_parquet = {r["run_id"]: r for r in read_table(out)}
    assert by_csv.keys() == by_parquet.keys()
    for rid, row in by_parquet.items():
        for key, value in row.items():
            text = by_csv[rid][key]
            if value is None:
                assert text == ""
            elif isinstance(value, bool):
                assert text == str(value)
            elif isinstance(value, float):
                assert (math.isnan(value) and text.lower() == "nan") or float(text) == value
            else:
                assert str(value) == text


def test_second_invocation_skips_finished_runs_and_retries_failed(swept, failing_fc):
    spec, out, _ = swept
    stamps = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("runs/*/metrics.json")}
    failed_stamp = (out / "runs" / "uav_lab-fc-n4-s0" / "failed.json").stat().st_mtime_ns
    assert main(["sweep", str(spec), "--out", str(out), "--quiet",
                 "--scheduler", failing_fc]) == 3
    again = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("runs/*/metrics.json")}
    assert again == stamps                                  # nothing finished was redone
    assert (out / "runs" / "uav_lab-fc-n4-s0" / "failed.json").stat().st_mtime_ns \
        > failed_stamp                                      # the failed runs were retried
    assert len(_csv_rows(out)) == 6


def test_existing_scheduler(tmp_path):
    from dask.distributed import LocalCluster

    spec = tmp_path / "one.toml"
    spec.write_text(SWEEP.replace('methods = ["crover", "pc", "fc"]', 'methods = ["pc"]')
                    .replace("seeds = [0, 1]", "seeds = [3]"))
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=":0") as cluster:
        status = main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet",
                       "--scheduler", cluster.scheduler_address])
    assert status == 0
    (row,) = _csv_rows(tmp_path / "o")
    assert row["run_id"] == "uav_lab-pc-n4-s3" and row["status"] == "done"


def test_a_worker_runs_numba_on_its_own_threads():
    """Numba's parallel loops keep to a worker's threads (Dask limits OMP/BLAS, not
    numba): 1 in a one-thread worker process, 2 in a two-thread one; outside a worker
    numba keeps what it had."""
    import numba
    from dask.distributed import Client, LocalCluster

    from crover_opt.sweep import worker_threads

    assert worker_threads() == numba.get_num_threads()
    for threads in (1, 2):
        with LocalCluster(n_workers=1, threads_per_worker=threads, dashboard_address=":0",
                          processes=True) as cluster, Client(cluster) as client:
            assert client.submit(worker_threads, pure=False).result() == min(
                threads, numba.config.NUMBA_NUM_THREADS)


@pytest.mark.parametrize("text, field", [
    ('[grid]\nscenarios = ["uav_lab"]\nmethods = ["magic"]\n', "grid.methods"),
    ('[grid]\nrobots = [4]\n', "grid.scenarios"),
    ('[grid]\nscenarios = ["no_such_map"]\n', "no_such_map"),
    ('[grid]\nscenarios = ["uav_lab"]\nrobots = ["many"]\n', "grid.robots"),
    ('[grid]\nscenarios = ["uav_lab"]\n[run]\nmax_time = -1\n', "run.max_time"),
    ('grid = [', "toml"),
])
def test_bad_sweep_files_are_refused(tmp_path, capsys, text, field):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and field in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_missing_sweep_file(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_load_sweep_run_ids_are_unique(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[grid]\nscenarios = ["uav_lab"]\nrobots = [4, 5]\nalpha = [0.05, 0.3]\n'
                    'kappa = [0, 5]\nseeds = [0, 1]\nmethods = ["crover", "kappa0"]\n')
    sweep = load_sweep(spec)
    ids = [r.run_id for r in sweep.runs]
    assert len(ids) == 32 == len(set(ids))


def test_interrupted_sweep_keeps_finished_runs_and_resumes(tmp_path):
    """A real SIGINT in the middle of a sweep: the finished runs and a consistent table stay,
    no temporary files are left, and the next invocation runs only what is missing."""
    import signal
    import subprocess
    import sys
    import time

    spec = tmp_path / "long.toml"
    spec.write_text('[grid]\nscenarios = ["uav_lab"]\nrobots = [4]\nmethods = ["pc"]\n'
                    'seeds = [0, 1, 2, 3]\n[run]\nmax_time = 10\npictures = false\n'
                    '[cluster]\nworkers = 1\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "crover_opt.cli", "sweep", str(spec),
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while time.time() < deadline and not list(out.glob("runs/*/metrics.json")):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr[-2000:]
    finished = {p.parent.name for p in out.glob("runs/*/metrics.json")}
    assert 1 <= len(finished) < 4
    table = {r["run_id"] for r in _csv_rows(out)}
    assert finished <= table
    assert not list(out.rglob(".*.tmp"))
    assert main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 0
    assert len(_csv_rows(out)) == 4


def test_relative_scenario_paths_resolve_against_the_sweep_file(tmp_path, monkeypatch):
    import shutil

    from crover_opt.scenario import MODELS_DIR

    (tmp_path / "maps" / "a").mkdir(parents=True)
    (tmp_path / "maps" / "b").mkdir()
    (tmp_path / "sweeps").mkdir()
    for folder in ("a", "b"):
        shutil.copy(MODELS_DIR / "scenarios" / "uav_lab.toml", tmp_path / "maps" / folder /
                    "lab.toml")
    spec = tmp_path / "sweeps" / "s.toml"
    spec.write_text('[grid]\nscenarios = ["../maps/a/lab.toml", "../maps/b/lab.toml", '
                    '"uav_lab"]\nrobots = [4]\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)                  # not the sweep file's folder
    sweep = load_sweep(spec)
    scenarios = [r.scenario for r in sweep.runs]
    assert scenarios == [str(tmp_path / "maps" / "a" / "lab.toml"),
                         str(tmp_path / "maps" / "b" / "lab.toml"), "uav_lab"]
    # two files named lab.toml: their run ids tell them apart by folder
    assert [r.run_id for r in sweep.runs] == ["a-lab-crover-n4", "b-lab-crover-n4",
                                              "uav_lab-crover-n4"]


def test_a_missing_relative_scenario_names_the_resolved_path(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('[grid]\nscenarios = ["maps/none.toml"]\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "maps" / "none.toml") in err and "no such file" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text, message", [
    ('[grid]\nscenarios = ["uav_lab"]\nseed = [1]\n', "grid.seed: unknown key; did you mean "
                                                       "'seeds'?"),
    ('[grid]\nscenarios = ["uav_lab"]\n[runs]\nmax_time = 5\n', "runs: unknown key; did you "
                                                                "mean 'run'?"),
    ('[grid]\nscenarios = ["uav_lab"]\n[run]\nmax_steps = 5\n', "run.max_steps: unknown key"),
])
def test_unknown_sweep_keys_are_refused(tmp_path, capsys, text, message):
    spec = tmp_path / "s.toml"
    spec.write_text(text)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
