"""The closed loop (Alg. 3) end to end: arrival, safety, metrics, determinism, faults.

The metrics of metrics.json are recomputed here from trajectories.npz by brute force and
independent geometry (shapely distances, all pairs, explicit loops), not by the package's
own metric code.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import shapely

from crover_opt.cli import main
from crover_opt.scenario import load_scenario
from crover_opt.sim.loop import Faults, LoopConfig, run_closed_loop
from tests.conftest import base_scenario


def brute_force_metrics(positions, dt, radius, scenario) -> dict:
    """INTERFACE.md section 4's trajectory metrics, the slow obvious way."""
    t1, n = positions.shape[:2]
    steps = np.diff(positions, axis=0)
    target = scenario.swarm.target

    def inside(p):
        maha = [np.sqrt((p - m) @ np.linalg.solve(c, p - m))
                for m, c in zip(target.means, target.covariances, strict=True)]
        return min(maha) <= scenario.swarm.reach_mahalanobis

    # the row at which each robot first is in the target (the last row if never)
    first_or_none = [next((t for t in range(t1) if inside(positions[t, i])), None)
                     for i in range(n)]
    first = [t1 - 1 if t is None else t for t in first_or_none]
    t_dest = None if None in first_or_none else float(np.mean(first)) * dt
    lengths = [sum(float(np.hypot(*steps[t, i])) for t in range(first[i])) for i in range(n)]
    whole = [sum(float(np.hypot(*steps[t, i])) for t in range(t1 - 1)) for i in range(n)]
    min_dij = np.inf
    for frame in positions:
        d = np.linalg.norm(frame[:, None] - frame[None], axis=2)
        d[np.diag_indices(n)] = np.inf
        min_dij = min(min_dij, d.min() - 2 * radius)
    polygons = [shapely.Polygon(o.vertices) for o in scenario.obstacles]
    min_dio = np.inf
    points = shapely.points(positions.reshape(-1, 2))
    for poly in polygons:
        dist = shapely.distance(poly.exterior, points)
        inside_poly = shapely.contains(poly, points)
        min_dio = min(min_dio, float(np.where(inside_poly, -dist, dist).min()) - radius)
    energy = sum(float(np.sum(steps[t, i] ** 2)) / dt**2
                 for i in range(n) for t in range(first[i])) / (2 * n)
    energy_whole = sum(float(np.sum(steps[t, i] ** 2)) / dt**2
                       for t in range(t1 - 1) for i in range(n)) / (2 * n)
    reached = [inside(p) for p in positions[-1]]
    return {"D_mean_m": float(np.mean(lengths)), "min_dij_m": float(min_dij),
            "min_dio_m": float(min_dio), "E_mean": energy,
            "D_whole_run_m": float(np.mean(whole)), "E_whole_run": energy_whole,
            "t_dest_s": t_dest,
            "reached_fraction": float(np.mean(reached))}


def check_run_folder(out, scenario) -> dict:
    metrics = json.loads((out / "metrics.json").read_text())
    with np.load(out / "trajectories.npz") as data:
        positions, dt, radius = data["positions"], float(data["dt"]), float(data["radius"])
    assert positions.dtype == np.float64 and positions.ndim == 3
    assert positions.shape[1] == metrics["n_robots"]
    reference = brute_force_metrics(positions, dt, radius, scenario)
    for key, value in reference.items():
        if value is None:
            assert metrics[key] is None, key
        else:
            assert metrics[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
    assert metrics["sim_time_s"] == pytest.approx((len(positions) - 1) * dt)
    plan = json.loads((out / "plan.json").read_text())
    # one record per planned step (an interrupted step was planned but not finished)
    assert len(plan["macro_steps"]) - metrics["macro_steps"] in (0, 1)
    # each step's EM / EstGMM time is a part of t_p's estimation share (the last EstGMM,
    # after the last step, plans nothing and has no record)
    estimation = [step["estimation_time_s"] for step in plan["macro_steps"]]
    assert all(t > 0 for t in estimation)
    if metrics["stopped"] == "max_macro_steps":     # an EstGMM after the last step
        assert sum(estimation) < metrics["t_p_estimation_s"]
    elif metrics["stopped"] == "interrupted":       # with or without one
        assert sum(estimation) <= metrics["t_p_estimation_s"] * (1 + 1e-12)
    else:
        assert sum(estimation) == pytest.approx(metrics["t_p_estimation_s"], rel=1e-12)
    assert (out / "trajectories.png").stat().st_size > 10_000
    return metrics


@pytest.fixture(scope="module")
def tiny_path(tmp_path_factory):
    from tests.conftest import dump_toml

    path = tmp_path_factory.mktemp("scen") / "tiny.toml"
    path.write_text(dump_toml(base_scenario()))
    return path


def test_tiny_scenario_arrives_without_contact_and_metrics_match(tiny_path, tmp_path, capsys):
    out = tmp_path / "run"
    status = main(["run", str(tiny_path), "--out", str(out), "--quiet"])
    printed = capsys.readouterr().out
    assert status == 0, printed
    assert str(out) in printed
    metrics = check_run_folder(out, load_scenario(tiny_path))
    assert metrics["success"] and metrics["stopped"] == "arrived"
    assert metrics["reached_fraction"] == 1.0
    assert metrics["min_dij_m"] >= 0 and metrics["min_dio_m"] >= 0
    assert metrics["t_s"] >= metrics["t_p_s"] + metrics["t_c_s"] > 0
    for key in ("scenario", "n_robots", "seed", "alpha", "kappa", "macro_steps",
                "solver_failures"):
        assert key in metrics


def test_same_scenario_and_seed_give_identical_trajectories(tiny_path):
    scenario = load_scenario(tiny_path)
    runs = [run_closed_loop(scenario, LoopConfig(max_macro_steps=3)) for _ in range(2)]
    assert runs[0].positions.shape == runs[1].positions.shape
    assert np.array_equal(runs[0].positions, runs[1].positions)
    other = run_closed_loop(load_scenario(tiny_path, seed=4), LoopConfig(max_macro_steps=1))
    assert not np.array_equal(other.positions[0], runs[0].positions[0])


def test_stuck_robots_are_outliers_and_the_others_arrive(write_scenario):
    data = base_scenario()
    data["swarm"]["robots"] = 20
    scenario = load_scenario(write_scenario(data))
    faults = Faults(stuck_fraction=0.05)        # 1 of 20 robots never moves
    run = run_closed_loop(scenario, LoopConfig(faults=faults, arrival_fraction=0.95))
    m = run.metrics
    assert m["stuck_robots"] == 1
    assert m["stopped"] == "arrived" and m["reached_fraction"] >= 0.95
    assert m["min_dij_m"] >= 0 and m["min_dio_m"] >= 0
    stuck = np.nonzero(run.stuck)[0]
    assert np.array_equal(run.positions[-1, stuck], run.positions[0, stuck])
    assert m["faults"]["stuck"] == stuck.tolist()   # the drawn robots, not only given ones
    assert m["estgmm_outliers_max"] >= 1          # EstGMM saw the robot left behind


def test_injected_solver_failures_are_counted_and_recovered(tiny_path):
    scenario = load_scenario(tiny_path)
    run = run_closed_loop(scenario, LoopConfig(faults=Faults(solver_failure_rate=0.05,
                                                             position_noise=0.02)))
    m = run.metrics
    assert m["solver_failures"] > 0
    assert m["stopped"] == "arrived"
    assert m["min_dij_m"] >= 0 and m["min_dio_m"] >= 0


def test_wall_time_bound_writes_a_partial_run(tiny_path, tmp_path):
    scenario = load_scenario(tiny_path)
    # A bound no run meets (its first macro step's planning alone takes longer): with 1 s
    # the tiny swarm arrived first on an idle machine at 861f77d, so the test depended on
    # the machine's speed.
    run = run_closed_loop(scenario, LoopConfig(max_wall_time=1e-3))
    assert run.metrics["stopped"] == "max_wall_time" and not run.metrics["success"]
    assert len(run.positions) >= 2


def test_sim_time_bound_is_a_failed_task(tiny_path, tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(tiny_path), "--out", str(out), "--quiet", "--max-time", "3"]) == 3
    metrics = check_run_folder(out, load_scenario(tiny_path))
    assert metrics["stopped"] == "max_time" and metrics["success"] is False
    assert metrics["sim_time_s"] == pytest.approx(3.0)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_loop_even_where_its_exception_would_be_lost(tiny_path,
                                                                          monkeypatch, sig):
    """The signal arrives at the 5th control step inside code that drops exceptions (as
    Python does in a finaliser, and as a compiled kernel turned it into a SystemError):
    the run still stops there as interrupted and returns its partial result."""
    from crover_opt.micro.controller import SwarmController

    real_step, calls = SwarmController.step, []

    def step(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 5:
            try:
                os.kill(os.getpid(), sig)
                time.sleep(0.05)         # the handler runs here
            except BaseException:        # noqa: BLE001 - a finaliser's swallow, on purpose
                pass
        return real_step(self, *args, **kwargs)

    monkeypatch.setattr(SwarmController, "step", step)
    before = signal.getsignal(sig)
    run = run_closed_loop(load_scenario(tiny_path), LoopConfig())
    assert run.metrics["stopped"] == "interrupted" and run.metrics["control_steps"] == 5
    assert len(calls) == 5 and signal.getsignal(sig) == before    # handler restored


def test_ctrl_c_writes_the_partial_run(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "crover_opt.cli", "run", "scenario1",
                             "--out", str(out), "--progress"], stderr=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=env)
    # Wait until the loop runs (the progress bar shows a macro step), then interrupt.
    deadline = time.time() + 120
    seen = ""
    while time.time() < deadline:
        chunk = proc.stderr.read(200)
        seen += chunk
        if "macro step" in seen or not chunk:
            break
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 3, stderr[-2000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stopped"] == "interrupted" and metrics["success"] is False
    assert not [p for p in out.iterdir() if p.name.startswith(".")]   # no temporary files
    check_run_folder(out, load_scenario("scenario1"))


@pytest.mark.parametrize("method", ["crover", "kappa0", "fc", "pc", "tube", "cc-adoc"])
def test_every_method_writes_the_plan_entries_of_the_contract(method, tiny_path, tmp_path):
    """INTERFACE.md section 4: per macro step the estimated and planned GMM, sim_time_s,
    control_step (the row of trajectories.npz where the step starts) and
    binding_cvar_rows, whatever the planner; and the robots stay in the workspace."""
    import json

    from crover_opt.cli import main
    from crover_opt.gmm import GaussianMixture

    out = tmp_path / method
    assert main(["run", str(tiny_path), "--method", method, "--max-macro-steps", "2",
                 "--out", str(out), "--quiet"]) == 3
    steps = json.loads((out / "plan.json").read_text())["macro_steps"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(steps) == metrics["macro_steps"] == 2
    for k, step in enumerate(steps):
        for key in ("estimated", "planned"):
            mixture = GaussianMixture.from_dict(step[key])
            assert mixture.means.shape[1] == 2
        assert step["control_step"] * metrics["dt"] == pytest.approx(step["sim_time_s"])
        assert isinstance(step["binding_cvar_rows"], int) and step["macro_step"] == k
    assert metrics["workspace_exits"] == 0 and metrics["min_diw_m"] > 0
